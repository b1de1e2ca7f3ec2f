//! A bounds-checked little-endian cursor over a payload.

use crate::NatNetError;

pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }

    pub(crate) fn left(&self) -> usize {
        self.bytes.len()
    }

    pub(crate) fn bytes(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], NatNetError> {
        if n > self.bytes.len() {
            return Err(NatNetError::Truncated {
                what,
                needed: n,
                left: self.bytes.len(),
            });
        }
        let (head, tail) = self.bytes.split_at(n);
        self.bytes = tail;
        Ok(head)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], NatNetError> {
        let b = self.bytes(N, what)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }

    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, NatNetError> {
        self.array(what).map(u16::from_le_bytes)
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, NatNetError> {
        self.array(what).map(u32::from_le_bytes)
    }

    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32, NatNetError> {
        self.array(what).map(i32::from_le_bytes)
    }

    pub(crate) fn u64(&mut self, what: &'static str) -> Result<u64, NatNetError> {
        self.array(what).map(u64::from_le_bytes)
    }

    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32, NatNetError> {
        self.array(what).map(f32::from_le_bytes)
    }

    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, NatNetError> {
        self.array(what).map(f64::from_le_bytes)
    }

    pub(crate) fn f32s<const N: usize>(
        &mut self,
        what: &'static str,
    ) -> Result<[f32; N], NatNetError> {
        let mut out = [0f32; N];
        for v in &mut out {
            *v = self.f32(what)?;
        }
        Ok(out)
    }

    /// A count of elements of at least `min_size` bytes each, refused when they cannot
    /// all fit in what is left (so that nothing is sized by an untrusted count).
    pub(crate) fn count(
        &mut self,
        min_size: usize,
        what: &'static str,
    ) -> Result<u32, NatNetError> {
        let count = self.u32(what)?;
        let fits = (count as usize)
            .checked_mul(min_size)
            .is_some_and(|n| n <= self.bytes.len());
        if fits {
            Ok(count)
        } else {
            Err(NatNetError::CountTooLarge {
                what,
                count,
                left: self.bytes.len(),
            })
        }
    }

    /// A NUL-terminated string (the NUL consumed, not returned).
    pub(crate) fn c_string(&mut self, what: &'static str) -> Result<&'a [u8], NatNetError> {
        let end = self
            .bytes
            .iter()
            .position(|&b| b == 0)
            .ok_or(NatNetError::UnterminatedString { what })?;
        let s = self.bytes(end, what)?;
        self.bytes(1, what)?;
        Ok(s)
    }
}

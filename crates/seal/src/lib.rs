//! What an agent believes: every radio envelope and every setpoint travels as a sealed
//! [`frame`], signed with its sender's ed25519 key, numbered, and stamped with the
//! sender's swarm time. A receiver believes a frame only if
//!
//! 1. it is laid out as a frame of the expected [`Channel`] and of its swarm;
//! 2. it came from where its sender could have sent it (the key it arrived on, when the
//!    transport says, see [`Opener::open`]);
//! 3. its sender is in the receiver's keyring;
//! 4. it is fresh: sent at most [`Freshness::max_age`] ago and not from the future
//!    beyond [`Freshness::max_ahead`];
//! 5. it is new: its `(boot, seq)` is not in the sender's [`ReplayWindow`];
//! 6. its sender is within its [`RateLimit`];
//! 7. its signature verifies (strictly: no malleable signatures, no weak keys).
//!
//! The cheap checks come first, so a flood or a replay costs a header read, not a
//! verification; the window is moved only by a frame that passed all seven, so a forger
//! cannot silence a sender. Everything refused is a typed [`SealError`] with a
//! [`SealError::reason`] to count it by.
//!
//! The keys themselves (who holds which, where they are stored) are the `access`
//! crate's; this crate only takes them. Sealing and opening allocate nothing per frame:
//! [`Sealer::seal_into`] writes into a buffer the caller reuses and [`Opener::open`]
//! returns the payload as a slice of the received bytes.

pub mod frame;
pub mod limit;
pub mod window;

use std::collections::BTreeMap;

use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};
use thiserror::Error;

pub use frame::{Channel, Frame, Header, OVERHEAD};
pub use limit::{RateLimit, RateLimiter};
pub use window::{ReplayWindow, Verdict};

/// Why a frame is not believed (or could not be sealed).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SealError {
    #[error("{len} bytes are too short for a sealed frame")]
    Truncated { len: usize },
    #[error("not a sealed frame")]
    NotSealed,
    #[error("unknown channel {0}")]
    UnknownChannel(u8),
    #[error("a {got:?} frame where a {expected:?} frame was expected")]
    WrongChannel { got: Channel, expected: Channel },
    #[error("swarm {got}, expected {expected}")]
    WrongSwarm { got: u32, expected: u32 },
    #[error("non-finite time")]
    NonFiniteTime,
    #[error("sealed by {sender} but arrived from {origin}")]
    SenderMismatch { sender: u32, origin: u32 },
    #[error("sender {0} is not in the keyring")]
    UnknownSender(u32),
    #[error("sent {age:.3} s ago, older than {max_age} s")]
    Stale { age: f64, max_age: f64 },
    #[error("sent {ahead:.3} s in the future")]
    FromFuture { ahead: f64 },
    #[error("already seen: boot {boot}, number {seq}")]
    Replayed { boot: u64, seq: u64 },
    #[error("sender {0} is over its rate")]
    RateLimited(u32),
    #[error("the signature does not verify")]
    BadSignature,
}

impl SealError {
    /// The counter a refused frame is counted by.
    pub fn reason(&self) -> &'static str {
        match self {
            SealError::Truncated { .. } | SealError::NotSealed | SealError::UnknownChannel(_) => {
                "unsealed"
            }
            SealError::WrongChannel { .. } => "wrong_channel",
            SealError::WrongSwarm { .. } => "wrong_swarm",
            SealError::NonFiniteTime => "non_finite_time",
            SealError::SenderMismatch { .. } => "sender_mismatch",
            SealError::UnknownSender(_) => "unknown_sender",
            SealError::Stale { .. } => "stale",
            SealError::FromFuture { .. } => "from_future",
            SealError::Replayed { .. } => "replayed",
            SealError::RateLimited(_) => "rate_limited",
            SealError::BadSignature => "bad_signature",
        }
    }
}

/// A sender's `boot` from the system clock: microseconds since the Unix epoch, so that it
/// grows across restarts of a drone whose clock is set. (A drone without a set clock
/// should keep a counter on disk instead.)
pub fn boot_from_system_clock() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
}

/// Seals one sender's frames.
pub struct Sealer {
    swarm: u32,
    sender: u32,
    boot: u64,
    seq: u64,
    key: SigningKey,
}

impl std::fmt::Debug for Sealer {
    /// Never the key.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sealer")
            .field("swarm", &self.swarm)
            .field("sender", &self.sender)
            .field("boot", &self.boot)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

impl Sealer {
    /// `boot` must grow across the sender's restarts (e.g. [`boot_from_system_clock`]).
    pub fn new(swarm: u32, sender: u32, boot: u64, key: SigningKey) -> Self {
        Self {
            swarm,
            sender,
            boot,
            seq: 0,
            key,
        }
    }

    pub fn sender(&self) -> u32 {
        self.sender
    }

    pub fn verifying_key(&self) -> VerifyingKey {
        self.key.verifying_key()
    }

    /// Frames sealed so far.
    pub fn sealed(&self) -> u64 {
        self.seq
    }

    /// Replaces `out` with `payload` sealed on `channel` at swarm time `sent_at`.
    pub fn seal_into(
        &mut self,
        channel: Channel,
        sent_at: f64,
        payload: &[u8],
        out: &mut Vec<u8>,
    ) -> Result<(), SealError> {
        if !sent_at.is_finite() {
            return Err(SealError::NonFiniteTime);
        }
        self.seq += 1;
        out.clear();
        out.reserve(payload.len() + OVERHEAD);
        Header {
            channel,
            swarm: self.swarm,
            sender: self.sender,
            boot: self.boot,
            seq: self.seq,
            sent_at,
        }
        .write(out);
        out.extend_from_slice(payload);
        let signature = self.key.sign(out);
        out.extend_from_slice(&signature.to_bytes());
        Ok(())
    }

    /// [`Self::seal_into`] a new buffer.
    pub fn seal(
        &mut self,
        channel: Channel,
        sent_at: f64,
        payload: &[u8],
    ) -> Result<Vec<u8>, SealError> {
        let mut out = Vec::new();
        self.seal_into(channel, sent_at, payload, &mut out)?;
        Ok(out)
    }
}

/// How old a frame may be, on the receiver's swarm clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Freshness {
    /// Older frames are stale (s). Longer than any delay the radio may add, shorter than
    /// the time a replay needs to matter: the protocol's own rounds are far shorter.
    pub max_age: f64,
    /// Frames from further ahead are refused (s): the clocks of sender and receiver may
    /// differ by this much.
    pub max_ahead: f64,
}

impl Default for Freshness {
    fn default() -> Self {
        Self {
            max_age: 2.0,
            max_ahead: 0.5,
        }
    }
}

/// What a receiver that may or may not be in a closed swarm takes from `bytes`: the
/// payload of a believed frame with an opener, the bytes as they are without one.
pub fn open_if_sealed<'a>(
    opener: Option<&mut Opener>,
    bytes: &'a [u8],
    now: f64,
    origin: Option<u32>,
) -> Result<&'a [u8], SealError> {
    match opener {
        None => Ok(bytes),
        Some(opener) => opener.open(bytes, now, origin).map(|o| o.payload),
    }
}

/// A frame that was believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opened<'a> {
    pub header: Header,
    pub payload: &'a [u8],
}

/// Frames believed and refused, by [`SealError::reason`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OpenerStats {
    pub believed: u64,
    pub refused: BTreeMap<&'static str, u64>,
}

/// Opens the frames of one channel for one receiver (crate documentation).
#[derive(Debug)]
pub struct Opener {
    swarm: u32,
    channel: Channel,
    freshness: Freshness,
    keys: BTreeMap<u32, VerifyingKey>,
    windows: BTreeMap<u32, ReplayWindow>,
    limiter: RateLimiter,
    stats: OpenerStats,
}

impl Opener {
    /// Believes frames of `channel` in `swarm` from the senders of `keys`.
    pub fn new(
        swarm: u32,
        channel: Channel,
        keys: impl IntoIterator<Item = (u32, VerifyingKey)>,
        freshness: Freshness,
        limit: RateLimit,
    ) -> Self {
        Self {
            swarm,
            channel,
            freshness,
            keys: keys.into_iter().collect(),
            windows: BTreeMap::new(),
            limiter: RateLimiter::new(limit),
            stats: OpenerStats::default(),
        }
    }

    pub fn stats(&self) -> &OpenerStats {
        &self.stats
    }

    /// Opens `bytes` received at swarm time `now`. `origin` is the sender the transport
    /// vouches for (the agent of the key it came on, where access control lets only that
    /// agent publish it), `None` where it vouches for nobody.
    pub fn open<'a>(
        &mut self,
        bytes: &'a [u8],
        now: f64,
        origin: Option<u32>,
    ) -> Result<Opened<'a>, SealError> {
        let result = self.check(bytes, now, origin);
        match &result {
            Ok(_) => self.stats.believed += 1,
            Err(e) => *self.stats.refused.entry(e.reason()).or_default() += 1,
        }
        result
    }

    fn check<'a>(
        &mut self,
        bytes: &'a [u8],
        now: f64,
        origin: Option<u32>,
    ) -> Result<Opened<'a>, SealError> {
        let frame = frame::parse(bytes)?;
        let h = frame.header;
        if h.channel != self.channel {
            return Err(SealError::WrongChannel {
                got: h.channel,
                expected: self.channel,
            });
        }
        if h.swarm != self.swarm {
            return Err(SealError::WrongSwarm {
                got: h.swarm,
                expected: self.swarm,
            });
        }
        if let Some(origin) = origin
            && origin != h.sender
        {
            return Err(SealError::SenderMismatch {
                sender: h.sender,
                origin,
            });
        }
        let key = self
            .keys
            .get(&h.sender)
            .ok_or(SealError::UnknownSender(h.sender))?;
        if !now.is_finite() {
            return Err(SealError::NonFiniteTime);
        }
        let age = now - h.sent_at;
        if age > self.freshness.max_age {
            return Err(SealError::Stale {
                age,
                max_age: self.freshness.max_age,
            });
        }
        if -age > self.freshness.max_ahead {
            return Err(SealError::FromFuture { ahead: -age });
        }
        let window = self.windows.entry(h.sender).or_default();
        if window.check(h.boot, h.seq) == Verdict::Replay {
            return Err(SealError::Replayed {
                boot: h.boot,
                seq: h.seq,
            });
        }
        if !self.limiter.try_take(h.sender, now) {
            return Err(SealError::RateLimited(h.sender));
        }
        key.verify_strict(frame.signed, &Signature::from_bytes(frame.signature))
            .map_err(|_| SealError::BadSignature)?;
        window.accept(h.boot, h.seq);
        Ok(Opened {
            header: h,
            payload: frame.payload,
        })
    }
}

#[cfg(test)]
mod tests;

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::GeomError;

/// A convex polyhedron `{x in R^D : a_i . x <= b_i for all i}` (thesis (2-8)).
///
/// Normals are kept at unit length so that `b_i - a_i . x` is the Euclidean distance of
/// `x` to face `i`; this makes tolerances mean the same thing on every face. The set may
/// be unbounded or empty: both are legitimate results of intersections, and callers that
/// need boundedness (the MVIE) check for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HPolytope<const D: usize> {
    normals: Vec<SVector<f64, D>>,
    offsets: Vec<f64>,
}

impl<const D: usize> Default for HPolytope<D> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const D: usize> HPolytope<D> {
    /// The whole space (no faces).
    pub fn new() -> Self {
        Self {
            normals: Vec::new(),
            offsets: Vec::new(),
        }
    }

    /// An empty polytope with room for `n` faces, for reuse in hot loops.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            normals: Vec::with_capacity(n),
            offsets: Vec::with_capacity(n),
        }
    }

    /// From rows `a_i . x <= b_i`; rows are normalised. Rejects non-finite entries and
    /// zero normals.
    pub fn from_rows(
        rows: impl IntoIterator<Item = (SVector<f64, D>, f64)>,
    ) -> Result<Self, GeomError> {
        let mut p = Self::new();
        for (a, b) in rows {
            p.try_push(a, b)?;
        }
        Ok(p)
    }

    /// The axis-aligned box `lo <= x <= hi`.
    pub fn from_box(lo: SVector<f64, D>, hi: SVector<f64, D>) -> Result<Self, GeomError> {
        let mut p = Self::with_capacity(2 * D);
        for k in 0..D {
            let mut e = SVector::<f64, D>::zeros();
            e[k] = 1.0;
            p.try_push(e, hi[k])?;
            p.try_push(-e, -lo[k])?;
        }
        Ok(p)
    }

    /// Adds the half-space `a . x <= b`, normalising it.
    pub fn try_push(&mut self, a: SVector<f64, D>, b: f64) -> Result<(), GeomError> {
        if !a.iter().all(|v| v.is_finite()) || !b.is_finite() {
            return Err(GeomError::NonFinite { what: "half-space" });
        }
        let n = a.norm();
        if n <= f64::EPSILON {
            return Err(GeomError::ZeroNormal { face: self.len() });
        }
        self.normals.push(a / n);
        self.offsets.push(b / n);
        Ok(())
    }

    /// Adds a half-space whose normal is already of unit length (hot path).
    pub fn push_unit(&mut self, a: SVector<f64, D>, b: f64) {
        debug_assert!(
            (a.norm() - 1.0).abs() < 1e-9,
            "normal not unit: {}",
            a.norm()
        );
        self.normals.push(a);
        self.offsets.push(b);
    }

    /// Removes all faces, keeping the allocation.
    pub fn clear(&mut self) {
        self.normals.clear();
        self.offsets.clear();
    }

    /// The number of faces. There is deliberately no `is_empty`: it would read as "the
    /// set is empty", while no faces means the whole space (see
    /// [`Self::is_empty_description`]).
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        self.normals.len()
    }

    pub fn is_empty_description(&self) -> bool {
        self.normals.is_empty()
    }

    pub fn normals(&self) -> &[SVector<f64, D>] {
        &self.normals
    }

    pub fn offsets(&self) -> &[f64] {
        &self.offsets
    }

    /// Faces as `(a_i, b_i)` pairs.
    pub fn faces(&self) -> impl ExactSizeIterator<Item = (&SVector<f64, D>, f64)> + '_ {
        self.normals.iter().zip(self.offsets.iter().copied())
    }

    /// The largest signed violation `max_i (a_i . x - b_i)`: negative inside, the
    /// distance outside the nearest violated face. `-inf` for the whole space.
    pub fn max_violation(&self, x: &SVector<f64, D>) -> f64 {
        self.faces()
            .map(|(a, b)| a.dot(x) - b)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Whether `x` satisfies every face to within `tol` (a distance).
    pub fn contains(&self, x: &SVector<f64, D>, tol: f64) -> bool {
        self.faces().all(|(a, b)| a.dot(x) - b <= tol)
    }

    /// Appends all faces of `other` (set intersection).
    pub fn extend_from(&mut self, other: &Self) {
        self.normals.extend_from_slice(&other.normals);
        self.offsets.extend_from_slice(&other.offsets);
    }

    /// The intersection of two polytopes as a new description.
    pub fn intersection(&self, other: &Self) -> Self {
        let mut p = Self::with_capacity(self.len() + other.len());
        p.extend_from(self);
        p.extend_from(other);
        p
    }

    /// Row-major `A` (one `Vec` per face) and `b`, for reports and JSON.
    pub fn to_rows(&self) -> (Vec<Vec<f64>>, Vec<f64>) {
        (
            self.normals
                .iter()
                .map(|a| a.iter().copied().collect())
                .collect(),
            self.offsets.clone(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn box_contains_its_centre_and_not_outside_points() {
        let p =
            HPolytope::from_box(Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 2.0, 3.0)).unwrap();
        assert_eq!(p.len(), 6);
        assert!(p.contains(&Vector3::new(0.5, 1.0, 1.5), 0.0));
        assert!(!p.contains(&Vector3::new(1.5, 1.0, 1.5), 1e-9));
        assert!((p.max_violation(&Vector3::new(1.5, 1.0, 1.5)) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn rows_are_normalised_and_bad_rows_rejected() {
        let p = HPolytope::from_rows([(Vector3::new(2.0, 0.0, 0.0), 4.0)]).unwrap();
        assert!((p.offsets()[0] - 2.0).abs() < 1e-15);
        assert!(matches!(
            HPolytope::from_rows([(Vector3::zeros(), 1.0)]),
            Err(GeomError::ZeroNormal { face: 0 })
        ));
        assert!(matches!(
            HPolytope::from_rows([(Vector3::new(f64::NAN, 0.0, 0.0), 1.0)]),
            Err(GeomError::NonFinite { .. })
        ));
    }
}

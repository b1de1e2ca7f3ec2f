use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// The ellipsoid `{C u + d : ||u|| <= 1}` with `C` symmetric positive definite
/// (thesis 2-1-2, "Obstacle Free Convex Space"). Its volume is proportional to
/// `det C`, which the thesis uses as the size of a region.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ellipsoid<const D: usize> {
    pub c: SMatrix<f64, D, D>,
    pub d: SVector<f64, D>,
}

impl<const D: usize> Ellipsoid<D> {
    /// A ball of radius `r` around `centre`.
    pub fn ball(centre: SVector<f64, D>, r: f64) -> Self {
        Self {
            c: SMatrix::<f64, D, D>::identity() * r,
            d: centre,
        }
    }

    /// `det C`, the thesis's size measure; 0 if `C` is not positive definite.
    pub fn det(&self) -> f64 {
        self.log_det().map_or(0.0, f64::exp)
    }

    /// `log det C`, or `None` if `C` is not positive definite.
    pub fn log_det(&self) -> Option<f64> {
        let chol = self.c.cholesky()?;
        Some(
            2.0 * chol
                .l_dirty()
                .diagonal()
                .iter()
                .map(|v| v.ln())
                .sum::<f64>(),
        )
    }

    /// Whether `x` lies in the ellipsoid, with `tol` on the normalised radius.
    pub fn contains(&self, x: &SVector<f64, D>, tol: f64) -> bool {
        // C is symmetric positive definite, so C^{-1}(x - d) comes from its Cholesky factor.
        match self.c.cholesky() {
            Some(chol) => chol.solve(&(x - self.d)).norm() <= 1.0 + tol,
            None => false,
        }
    }

    /// The support value `max_{y in E} a . y = a . d + ||C a||`.
    pub fn support(&self, a: &SVector<f64, D>) -> f64 {
        a.dot(&self.d) + (self.c * a).norm()
    }
}

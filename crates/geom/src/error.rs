use thiserror::Error;

/// Why a geometric construction was refused. Each variant carries the offending value
/// so that callers can report it without re-deriving it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeomError {
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    #[error("{what} is empty")]
    Empty { what: &'static str },
    #[error("{what} is flat: its points span only {rank} of {dim} dimensions")]
    Flat {
        what: &'static str,
        rank: usize,
        dim: usize,
    },
    #[error("zero-length normal in face {face}")]
    ZeroNormal { face: usize },
    #[error("{what} must be positive, got {value}")]
    NotPositive { what: &'static str, value: f64 },
    #[error("{what} must be at least {min}, got {value}")]
    TooSmall {
        what: &'static str,
        value: f64,
        min: f64,
    },
    #[error("{what} did not converge within {iterations} iterations")]
    NoConvergence {
        what: &'static str,
        iterations: usize,
    },
    #[error("convex hull computation failed: {0}")]
    Hull(String),
}

use std::sync::Arc;

use parry3d_f64::transformation::ConvexHullError;
use thiserror::Error;

/// Why a geometric construction was refused. Each variant carries the offending value
/// so that callers can report it without re-deriving it; one that wraps another error
/// returns it from `source()` and leaves it out of its own message, so that a printer of
/// the chain (anyhow's `{:#}`) shows it once.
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
    /// The hull of the points is inconsistent: the message says which check failed.
    #[error("convex hull computation failed: {0}")]
    Hull(String),
    /// parry's hull algorithm refused the points (shared, so that the error stays
    /// `Clone`).
    #[error("convex hull computation failed")]
    HullAlgorithm(#[source] Arc<ConvexHullError>),
}

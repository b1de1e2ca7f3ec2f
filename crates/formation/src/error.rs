use thiserror::Error;

/// Why a formation computation was refused. Infeasibility of a well-posed problem is
/// not an error: it is reported as [`crate::Infeasibility`] inside a result. A variant
/// that wraps another error returns it from `source()` and leaves it out of its own
/// message, so that a printer of the chain (anyhow's `{:#}`) shows it once.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FormationError {
    /// A configuration value is wrong; `path` names the key (`weights.scale`).
    #[error("{path}: {message}")]
    Config { path: String, message: String },
    /// A TOML document did not parse into the expected shape.
    #[error("templates TOML")]
    Toml(#[from] TomlError),
    /// A non-finite number reached the solver.
    #[error("{what} is not finite: {value}")]
    NonFinite { what: &'static str, value: f64 },
    /// `tau` must be non-negative and finite.
    #[error("time horizon tau must be finite and >= 0, got {0}")]
    BadHorizon(f64),
    /// The caller asked for a team size the library has no template for.
    #[error("no template for a team of {0} robots (supported: 1 to {max})", max = crate::MAX_TEAM_SIZE)]
    NoTemplates(usize),
    /// The solver was given no template to try.
    #[error("no templates given")]
    EmptyTemplateList,
    /// A template handed to the solver is not for this team.
    #[error("template {name} has {slots} slots but the team has {robots} robots")]
    SizeMismatch {
        name: String,
        slots: usize,
        robots: usize,
    },
    /// Two robots share an id; the canonical order would be ambiguous.
    #[error("duplicate robot id {0}")]
    DuplicateRobot(u64),
    /// The assignment needs as many slots as robots.
    #[error("{robots} robots cannot be assigned to {slots} slots")]
    AssignmentSize { robots: usize, slots: usize },
    /// The QP Hessian is not positive definite (a weight is zero or negative).
    #[error("QP Hessian is not positive definite")]
    QpNotPositiveDefinite,
    /// The active-set QP exceeded its iteration bound (numerical cycling).
    #[error("QP solver did not converge within {iterations} iterations")]
    QpNotConverged { iterations: usize },
}

/// A TOML document that did not parse, shown by toml's message alone: toml's own display
/// spans several lines and quotes the document, where an error chain wants one line.
/// [`TomlError::inner`] has the whole error, with the span.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{}", .0.message())]
pub struct TomlError(toml::de::Error);

impl TomlError {
    /// toml's error, with the span of the offending text.
    pub fn inner(&self) -> &toml::de::Error {
        &self.0
    }
}

impl From<toml::de::Error> for TomlError {
    fn from(e: toml::de::Error) -> Self {
        Self(e)
    }
}

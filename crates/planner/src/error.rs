use thiserror::Error;

/// Why the planner refused its configuration. The field is named by its key path in a
/// scenario file (`planner.<field>`), with the value that was wrong.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlannerError {
    #[error("planner.{field}: {value} {reason}")]
    InvalidParameter {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
}

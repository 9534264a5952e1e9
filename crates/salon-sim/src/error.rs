//! Errors of the simulator; each names the offending field.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    #[error("invalid simulator configuration `{field}`: {reason}")]
    Config { field: String, reason: String },
}

pub type Result<T> = std::result::Result<T, SimError>;

pub(crate) fn config_error(field: &str, reason: impl Into<String>) -> SimError {
    SimError::Config { field: field.to_string(), reason: reason.into() }
}

pub(crate) fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(config_error(field, format!("must be a positive number, got {v}")))
    }
}

//! The one error type of `salon-core`. Every variant names what was wrong, so a
//! user can find the offending field, sample or row without a debugger.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoreError {
    /// A configuration value is outside its allowed range.
    #[error("invalid configuration `{field}`: {reason}")]
    Config { field: String, reason: String },

    /// A sample carries NaN or infinity.
    #[error("non-finite value in {what} at index {index}")]
    NonFinite { what: String, index: usize },

    /// Timestamps must not decrease.
    #[error("timestamp goes backwards in {what}: {previous_ns} ns then {stamp_ns} ns")]
    TimeBackwards { what: String, previous_ns: i64, stamp_ns: i64 },

    /// A vector has the wrong number of entries.
    #[error("{what} has length {got}, expected {expected}")]
    Dimension { what: String, expected: usize, got: usize },

    /// Not enough samples for the requested operation.
    #[error("{what}: need at least {needed} samples, got {got}")]
    TooShort { what: String, needed: usize, got: usize },

    /// The kernel matrix stayed non-positive-definite after every jitter step.
    #[error("kernel matrix is singular even with jitter {jitter:e} (size {size})")]
    SingularKernel { size: usize, jitter: f64 },

    /// An operation needs data that is not there yet.
    #[error("{0}")]
    Empty(String),

    /// A serialised file is not what it claims to be.
    #[error("cannot decode {what}: {reason}")]
    Decode { what: String, reason: String },
}

pub type Result<T> = std::result::Result<T, CoreError>;

impl CoreError {
    pub(crate) fn config(field: &str, reason: impl Into<String>) -> Self {
        CoreError::Config { field: field.to_string(), reason: reason.into() }
    }
    pub(crate) fn decode(what: &str, reason: impl Into<String>) -> Self {
        CoreError::Decode { what: what.to_string(), reason: reason.into() }
    }
}

/// Returns an error naming `what` and the index of the first non-finite value.
pub(crate) fn check_finite(what: &str, values: impl IntoIterator<Item = f64>) -> Result<()> {
    for (index, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(CoreError::NonFinite { what: what.to_string(), index });
        }
    }
    Ok(())
}

pub(crate) fn check_positive(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(CoreError::config(field, format!("must be a positive number, got {value}")))
    }
}

pub(crate) fn check_unit_interval(field: &str, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(CoreError::config(field, format!("must lie in [0, 1], got {value}")))
    }
}

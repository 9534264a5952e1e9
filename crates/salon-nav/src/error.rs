//! Errors of `salon-nav`; each names the offending field or input.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum NavError {
    #[error("invalid navigation configuration `{field}`: {reason}")]
    Config { field: String, reason: String },
    #[error("{what} has length {got}, expected {expected}")]
    Dimension { what: String, expected: usize, got: usize },
    #[error(transparent)]
    Core(#[from] salon_core::CoreError),
}

pub type Result<T> = std::result::Result<T, NavError>;

pub(crate) fn config_error(field: &str, reason: impl Into<String>) -> NavError {
    NavError::Config { field: field.to_string(), reason: reason.into() }
}

pub(crate) fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(config_error(field, format!("must be a positive number, got {v}")))
    }
}

pub(crate) fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(config_error(field, format!("must be a finite number ≥ 0, got {v}")))
    }
}

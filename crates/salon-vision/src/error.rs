use thiserror::Error;

#[derive(Debug, Error)]
pub enum VisionError {
    #[error("invalid {field}: {reason}")]
    Invalid { field: String, reason: String },
    #[error(transparent)]
    Core(#[from] salon_core::CoreError),
}

pub type Result<T> = std::result::Result<T, VisionError>;

pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> VisionError {
    VisionError::Invalid { field: field.to_string(), reason: reason.into() }
}

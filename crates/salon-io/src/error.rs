//! The one error type of `salon-io`. Every variant says what was wrong and where
//! (file offset, topic, field), so a user can find the bad record.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum IoError {
    #[error("cannot read {path}: {source}")]
    File { path: String, source: std::io::Error },
    #[error("cannot write {path}: {source}")]
    Write { path: String, source: std::io::Error },
    /// The file is not a recording we can read (bad magic, unknown version).
    #[error("{path}: {reason}")]
    Format { path: String, reason: String },
    /// A record is cut off or malformed; everything before `offset` was read.
    #[error("{what} at byte {offset}: {reason}")]
    Corrupt { what: String, offset: u64, reason: String },
    /// A message definition (schema) cannot be parsed.
    #[error("schema of {type_name}: {reason}")]
    Schema { type_name: String, reason: String },
    /// A message does not fit its schema.
    #[error("cannot decode {type_name}: {reason}")]
    Decode { type_name: String, reason: String },
    /// A message decodes but its content is unusable (a field missing, an unsupported encoding).
    #[error("{what}: {reason}")]
    Message { what: String, reason: String },
    #[error("invalid {field}: {reason}")]
    Invalid { field: String, reason: String },
    #[error(transparent)]
    Core(#[from] salon_core::CoreError),
}

pub type Result<T> = std::result::Result<T, IoError>;

pub(crate) fn decode_error(type_name: &str, reason: impl Into<String>) -> IoError {
    IoError::Decode { type_name: type_name.to_string(), reason: reason.into() }
}

pub(crate) fn message_error(what: &str, reason: impl Into<String>) -> IoError {
    IoError::Message { what: what.to_string(), reason: reason.into() }
}

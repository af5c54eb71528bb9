//! The error body every farsight endpoint answers with, over HTTP (JSON) and Zenoh (CBOR).

use serde::{Deserialize, Serialize};

/// `{"error": {"code": "...", "message": "..."}}`: the body of every refused request.
///
/// `code` is a stable snake_case word (`undecodable`, `payload_too_large`,
/// `unsupported_media_type`, `unprocessable`, `unauthorized`, `overloaded`, `timeout`,
/// `internal`, `not_found`, `method_not_allowed`); `message` is for people and may change.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ErrorBody {
    /// The error itself.
    pub error: ErrorDetail,
}

/// The code and message of an [`ErrorBody`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ErrorDetail {
    /// Machine-readable code, e.g. `payload_too_large`.
    pub code: String,
    /// Human-readable detail.
    pub message: String,
}

impl ErrorBody {
    /// A body with `code` and `message`.
    pub fn new(code: impl Into<String>, message: impl Into<String>) -> Self {
        ErrorBody {
            error: ErrorDetail {
                code: code.into(),
                message: message.into(),
            },
        }
    }
}

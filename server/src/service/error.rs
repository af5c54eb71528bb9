//! [`ApiError`]: every refusal of the service, with its code and HTTP status, written once
//! as the `{"error": {"code", "message"}}` body (JSON over HTTP, CBOR over Zenoh); and
//! [`ServiceError`], why the service itself could not start or stop.

use std::time::Duration;

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use farsight_proto::ErrorBody;
use farsight_proto::pixels::PixelError;

use farsight_zenoh_config::ZenohConfigError;

use super::config::ConfigError;
use farsight_core::pipeline::FrameError;

/// How long a refused client should wait before retrying.
pub const RETRY_AFTER: Duration = Duration::from_secs(1);

/// Why the service could not start or stop cleanly.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The configuration is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The shutdown took longer than its deadline (`shutdown_timeout_ms`).
    #[error("shutdown did not finish within {0:?}")]
    ShutdownTimeout(std::time::Duration),
    /// The HTTP address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: std::net::SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// The Zenoh configuration is unusable.
    #[error(transparent)]
    ZenohConfig(#[from] ZenohConfigError),
    /// The Zenoh session failed to open, declare or close.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Another live server has this server's id (Zenoh refuses a second session with
    /// an id already on the network, so this one could not join).
    #[error(
        "another farsight server already runs with Zenoh id {id} (its fleet token `{token}` is \
         live): ids must be unique; give each server its own `id` or leave it unset for a \
         random one"
    )]
    DuplicateId {
        /// The id.
        id: String,
        /// The other server's liveliness token.
        token: String,
    },
    /// The worker threads could not be started, or serving failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The recording could not be created or finished.
    #[error(transparent)]
    Record(#[from] farsight_record::RecordError),
}

/// What kind of refusal; decides the status code and the `code` word of the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorCode {
    /// 400: the body or an image could not be decoded.
    Undecodable,
    /// 401: missing or wrong bearer token.
    Unauthorized,
    /// 404: no such route.
    NotFound,
    /// 405: the route exists, not with this method.
    MethodNotAllowed,
    /// 413: the body or an image is over the limits.
    PayloadTooLarge,
    /// 414: the URL is longer than the server reads.
    UriTooLong,
    /// 431: the request head has too many headers or is too large.
    HeadersTooLarge,
    /// 415: a content type the endpoint does not take.
    UnsupportedMediaType,
    /// 422: well-formed but unusable: missing parts, mismatched sizes, bad parameters.
    Unprocessable,
    /// 503: the queue is full; retry after the `Retry-After` delay.
    Overloaded,
    /// 504: the frame was not done within the request time limit.
    Timeout,
    /// 500: a bug, e.g. a panic while processing the frame.
    Internal,
}

impl ErrorCode {
    /// Every code, for metrics.
    pub const ALL: [ErrorCode; 12] = [
        ErrorCode::Undecodable,
        ErrorCode::Unauthorized,
        ErrorCode::NotFound,
        ErrorCode::MethodNotAllowed,
        ErrorCode::PayloadTooLarge,
        ErrorCode::UriTooLong,
        ErrorCode::HeadersTooLarge,
        ErrorCode::UnsupportedMediaType,
        ErrorCode::Unprocessable,
        ErrorCode::Overloaded,
        ErrorCode::Timeout,
        ErrorCode::Internal,
    ];

    /// The stable word of the error body.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::Undecodable => "undecodable",
            ErrorCode::Unauthorized => "unauthorized",
            ErrorCode::NotFound => "not_found",
            ErrorCode::MethodNotAllowed => "method_not_allowed",
            ErrorCode::PayloadTooLarge => "payload_too_large",
            ErrorCode::UriTooLong => "uri_too_long",
            ErrorCode::HeadersTooLarge => "headers_too_large",
            ErrorCode::UnsupportedMediaType => "unsupported_media_type",
            ErrorCode::Unprocessable => "unprocessable",
            ErrorCode::Overloaded => "overloaded",
            ErrorCode::Timeout => "timeout",
            ErrorCode::Internal => "internal",
        }
    }

    /// The HTTP status.
    pub fn status(self) -> StatusCode {
        match self {
            ErrorCode::Undecodable => StatusCode::BAD_REQUEST,
            ErrorCode::Unauthorized => StatusCode::UNAUTHORIZED,
            ErrorCode::NotFound => StatusCode::NOT_FOUND,
            ErrorCode::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ErrorCode::PayloadTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            ErrorCode::UriTooLong => StatusCode::URI_TOO_LONG,
            ErrorCode::HeadersTooLarge => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            ErrorCode::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ErrorCode::Unprocessable => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorCode::Overloaded => StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::Timeout => StatusCode::GATEWAY_TIMEOUT,
            ErrorCode::Internal => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

/// A refused request: a code and a message for people.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: {message}", code.as_str())]
pub struct ApiError {
    /// The kind of refusal.
    pub code: ErrorCode,
    /// What was wrong, naming the part or limit.
    pub message: String,
    /// For [`ErrorCode::Overloaded`]: when to retry.
    pub retry_after: Option<Duration>,
}

impl ApiError {
    /// An error of `code` with `message`.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        ApiError {
            code,
            message: message.into(),
            retry_after: None,
        }
    }

    /// The queue is full: 503 with `Retry-After`.
    pub fn overloaded(retry_after: Duration) -> Self {
        ApiError {
            code: ErrorCode::Overloaded,
            message: "the frame queue is full; retry later".into(),
            retry_after: Some(retry_after),
        }
    }

    /// The wire body.
    pub fn body(&self) -> ErrorBody {
        ErrorBody::new(self.code.as_str(), self.message.clone())
    }

    /// The wire body as CBOR (the Zenoh error replies).
    pub fn to_cbor(&self) -> Vec<u8> {
        let mut out = Vec::new();
        ciborium::into_writer(&self.body(), &mut out).expect("CBOR encoding to memory cannot fail");
        out
    }
}

impl From<FrameError> for ApiError {
    fn from(e: FrameError) -> Self {
        let code = match &e {
            FrameError::Image {
                source: PixelError::TooLarge { .. },
                ..
            } => ErrorCode::PayloadTooLarge,
            FrameError::OverBudget { .. } => ErrorCode::PayloadTooLarge,
            FrameError::Image { .. } => ErrorCode::Undecodable,
            FrameError::Abandoned { .. } => ErrorCode::Timeout,
            FrameError::SizeMismatch { .. }
            | FrameError::Params(_)
            | FrameError::Camera(_)
            | FrameError::BufferLength { .. }
            | FrameError::Stereo(_) => ErrorCode::Unprocessable,
            FrameError::Svm(_) => ErrorCode::Internal,
        };
        ApiError::new(code, e.to_string())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut response = (self.code.status(), axum::Json(self.body())).into_response();
        // For the layers that count refusals (`http::count_refusals`).
        response.extensions_mut().insert(self.code);
        if let Some(after) = self.retry_after {
            let secs = after.as_secs().max(1);
            response.headers_mut().insert(
                header::RETRY_AFTER,
                HeaderValue::from_str(&secs.to_string()).expect("digits are a valid header"),
            );
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use farsight_proto::ParamError;

    #[test]
    fn frame_errors_map_to_the_documented_codes() {
        let image = |source| FrameError::Image {
            part: "left",
            source,
        };
        let cases = [
            (
                image(PixelError::TooLarge {
                    width: 9,
                    height: 9,
                    limit: 1,
                }),
                413,
            ),
            (image(PixelError::Empty), 400),
            (
                FrameError::SizeMismatch {
                    part: "right",
                    width: 2,
                    height: 2,
                    got_width: 3,
                    got_height: 2,
                },
                422,
            ),
            (FrameError::Params(ParamError::Unknown("x".into())), 422),
            (FrameError::Camera("focal".into()), 422),
            (
                FrameError::OverBudget {
                    needed: 3 << 30,
                    limit: 2 << 30,
                },
                413,
            ),
            (FrameError::Abandoned { stage: "svm" }, 504),
        ];
        for (error, status) in cases {
            assert_eq!(
                ApiError::from(error.clone()).code.status().as_u16(),
                status,
                "{error}"
            );
        }
    }

    #[test]
    fn overloaded_sets_retry_after() {
        let response = ApiError::overloaded(Duration::from_millis(200)).into_response();
        assert_eq!(response.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(response.headers()[header::RETRY_AFTER], "1");
    }
}

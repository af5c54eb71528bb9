//! `POST /v1/frames` in axum's terms: [`FrameUpload`], the extractor of a frame (CBOR or
//! multipart body, within `max_body_bytes` and the request time limit), [`Encoding`], the
//! answer's encoding negotiated from `Accept`, and [`Encoded`], the responder of a result
//! in it.
//!
//! Every refusal here is an [`ApiError`] (the extractor's rejection), so a bad body gets
//! the same JSON error body as every other refusal.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use farsight_proto::{Frame, FrameResult};

use super::CBOR;
use crate::service::codec::{
    frame_from_cbor, frame_from_multipart, off_runtime, result_to_cbor, result_to_json,
};
use crate::service::error::{ApiError, ErrorCode};
use crate::service::state::{ServiceState, refused};
use crate::service::workers::Refused;

/// A frame read from the request body: `application/cbor` (a `Frame`) or
/// `multipart/form-data` (`meta` + image parts), and when its request arrived.
#[derive(Debug)]
pub struct FrameUpload {
    /// The decoded frame.
    pub frame: Frame,
    /// When the request reached the handler (the request time limit counts from here).
    pub arrived: Instant,
}

/// The longest a refused request's body is read (and dropped) before its early answer.
const EARLY_ANSWER_DRAIN: Duration = Duration::from_secs(2);

impl FromRequest<Arc<ServiceState>> for FrameUpload {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &Arc<ServiceState>) -> Result<Self, ApiError> {
        let arrived = Instant::now();
        let (parts, body) = request.into_parts();
        let content_type = media_type(&parts.headers, header::CONTENT_TYPE).unwrap_or_default();
        if content_type != CBOR && content_type != "multipart/form-data" {
            return Err(ApiError::new(
                ErrorCode::UnsupportedMediaType,
                format!("content type `{content_type}`: send multipart/form-data or {CBOR}"),
            ));
        }
        let limit = state.config.max_body_bytes;
        let too_large = || {
            ApiError::new(
                ErrorCode::PayloadTooLarge,
                format!("request body over the limit of {limit} bytes"),
            )
        };
        let declared = parts
            .headers
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<usize>().ok());
        if let Some(n) = declared.filter(|&n| n > limit) {
            // A client still writing the body would see a reset connection instead of the
            // 413 if the server answered and closed at once: read and discard a body of up
            // to twice the limit first (streamed, not buffered); past that, answer at once.
            if n <= limit.saturating_mul(2) {
                discard(body, state.config.request_timeout).await;
            }
            return Err(too_large());
        }
        // A full queue refuses before the body is read: no reason to keep megabytes that
        // cannot be queued. A client that asked `Expect: 100-continue` is answered at once
        // (it sends nothing more); one already writing its body would see a broken pipe
        // instead of the 503 if the connection closed under it, so that body is read and
        // discarded first, streamed, for at most `EARLY_ANSWER_DRAIN`.
        if state.pool.queue_depth() >= state.pool.capacity() {
            let waits_for_continue = parts
                .headers
                .get(header::EXPECT)
                .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
            if !waits_for_continue {
                discard(body, EARLY_ANSWER_DRAIN).await;
            }
            return Err(refused(Refused::QueueFull));
        }
        let read = tokio::time::timeout(
            state.config.request_timeout,
            axum::body::to_bytes(body, limit),
        );
        let bytes = match read.await {
            Err(_) => {
                return Err(ApiError::new(
                    ErrorCode::Timeout,
                    "request body not received in time",
                ));
            }
            Ok(Err(e)) => {
                let over = std::error::Error::source(&e)
                    .is_some_and(|s| s.is::<http_body_util::LengthLimitError>());
                return Err(if over {
                    too_large()
                } else {
                    ApiError::new(ErrorCode::Undecodable, format!("request body: {e}"))
                });
            }
            Ok(Ok(bytes)) => bytes,
        };
        let frame = if content_type == CBOR {
            // Decoding up to `max_body_bytes` of CBOR is CPU work: off the async threads.
            off_runtime(move || frame_from_cbor(&bytes[..])).await??
        } else {
            frame_from_multipart(parts, bytes).await?
        };
        Ok(FrameUpload { frame, arrived })
    }
}

/// The media type of header `name` without parameters, lower case.
fn media_type(headers: &HeaderMap, name: header::HeaderName) -> Option<String> {
    let value = headers.get(name)?.to_str().ok()?;
    Some(value.split(';').next()?.trim().to_ascii_lowercase())
}

/// Reads `body` to its end, or for at most `timeout`, keeping nothing.
async fn discard(mut body: Body, timeout: Duration) {
    use http_body_util::BodyExt;
    let drain = async { while let Some(Ok(_)) = body.frame().await {} };
    let _ = tokio::time::timeout(timeout, drain).await;
}

/// The encoding of a frame's answer, from the request's `Accept`.
///
/// CBOR when `Accept` names `application/cbor` with a quality above 0 and at least that
/// of JSON (`application/json`, else `application/*`, else `*/*`); JSON otherwise — also
/// when neither is acceptable, as before content negotiation: the answer is never a 406.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// `application/json`, the mask as `mask_png_base64`.
    Json,
    /// `application/cbor`, the `FrameResult` as is.
    Cbor,
}

impl Encoding {
    /// The encoding an `Accept` header value asks for.
    pub fn negotiate(accept: Option<&str>) -> Encoding {
        let Some(accept) = accept else {
            return Encoding::Json;
        };
        let mut cbor = 0.0_f32;
        // The quality of the most specific range that takes JSON: (specificity, q).
        let mut json: Option<(u8, f32)> = None;
        for range in accept.split(',') {
            let mut fields = range.split(';');
            let media = fields
                .next()
                .unwrap_or_default()
                .trim()
                .to_ascii_lowercase();
            let q = fields
                .filter_map(|p| p.split_once('='))
                .find(|(key, _)| key.trim().eq_ignore_ascii_case("q"))
                .map_or(1.0, |(_, value)| {
                    value
                        .trim()
                        .parse::<f32>()
                        .map_or(1.0, |q| q.clamp(0.0, 1.0))
                });
            let specificity = match media.as_str() {
                CBOR => {
                    cbor = cbor.max(q);
                    continue;
                }
                "application/json" => 3,
                "application/*" => 2,
                "*/*" => 1,
                _ => continue,
            };
            match json {
                Some((s, _)) if s > specificity => {}
                Some((s, best)) if s == specificity => json = Some((s, best.max(q))),
                _ => json = Some((specificity, q)),
            }
        }
        let json = json.map_or(0.0, |(_, q)| q);
        if cbor > 0.0 && cbor >= json {
            Encoding::Cbor
        } else {
            Encoding::Json
        }
    }

    /// Encodes `result` on tokio's blocking threads (the mask's PNG, base64, JSON or
    /// CBOR are CPU work).
    pub async fn encode(self, result: FrameResult) -> Result<Encoded, ApiError> {
        off_runtime(move || match self {
            Encoding::Cbor => Encoded {
                content_type: CBOR,
                body: result_to_cbor(&result),
            },
            Encoding::Json => Encoded {
                content_type: "application/json",
                body: serde_json::to_vec(&result_to_json(&result))
                    .expect("results serialise to JSON"),
            },
        })
        .await
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Encoding {
    type Rejection = Infallible;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Infallible> {
        let accept = parts
            .headers
            .get(header::ACCEPT)
            .and_then(|v| v.to_str().ok());
        Ok(Encoding::negotiate(accept))
    }
}

/// A frame's answer, encoded: 200 with its content type.
#[derive(Debug)]
pub struct Encoded {
    content_type: &'static str,
    body: Vec<u8>,
}

impl IntoResponse for Encoded {
    fn into_response(self) -> Response {
        (
            StatusCode::OK,
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static(self.content_type),
            )],
            self.body,
        )
            .into_response()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accept_picks_cbor_only_when_it_is_acceptable_and_preferred() {
        for (accept, expected) in [
            (None, Encoding::Json),
            (Some("application/cbor"), Encoding::Cbor),
            (Some("application/json"), Encoding::Json),
            (Some("*/*"), Encoding::Json),
            (Some("image/png"), Encoding::Json),
            // Named alike: CBOR, as before negotiation.
            (Some("application/json, application/cbor"), Encoding::Cbor),
            (Some("Application/CBOR; charset=x"), Encoding::Cbor),
            // q=0 is "not acceptable".
            (
                Some("application/cbor;q=0, application/json"),
                Encoding::Json,
            ),
            (Some("application/cbor; q=0"), Encoding::Json),
            (
                Some("application/cbor;q=0.5, application/json"),
                Encoding::Json,
            ),
            (Some("application/cbor;q=0.5, */*;q=0.1"), Encoding::Cbor),
            (
                Some("application/cbor, application/json;q=0.9"),
                Encoding::Cbor,
            ),
            (
                Some("application/json;q=0.2, application/*;q=1, application/cbor;q=0.5"),
                Encoding::Cbor,
            ),
        ] {
            assert_eq!(Encoding::negotiate(accept), expected, "{accept:?}");
        }
    }
}

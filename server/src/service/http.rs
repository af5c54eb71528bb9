//! The HTTP API (axum): [`app`] builds the router.
//!
//! | route | answer |
//! |---|---|
//! | `POST /v1/frames` | the `FrameResult`: JSON (mask as `mask_png_base64`) or CBOR by `Accept` |
//! | `GET /v1/params` | the base `Params` (defaults with the server's `[params]` and `--set`) |
//! | `GET /v1/openapi.json` | the OpenAPI 3.1 description |
//! | `GET /metrics` | Prometheus text |
//! | `GET /` | the live page for teleoperators ([`viewer`](super::viewer)) |
//! | `GET /v1/viewer/vehicles` | the vehicles seen, with their counters (JSON) |
//! | `GET /v1/viewer/stream?vehicle=V` | Server-Sent Events: `V`'s live updates |
//! | `GET /healthz` | 200 while the process serves |
//! | `GET /readyz` | 200 while frames are accepted, 503 during shutdown |
//!
//! With API tokens configured, `/v1/*` and `/metrics` need `Authorization: Bearer TOKEN`;
//! the health probes and the page's shell (`GET /`, which holds no data) never do. Every refusal is a JSON [`ApiError`] body, an unknown
//! route's 404 and a wrong method's 405 included. Every body, multipart ones included, is
//! bounded by `max_body_bytes` (413 above).

use std::sync::Arc;
use std::time::Instant;

use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router, middleware};

use super::auth::{Tokens, require_token};
use super::codec::{
    frame_from_cbor, frame_from_multipart, off_runtime, result_to_cbor, result_to_json,
};
use super::error::{ApiError, ErrorCode};
use super::metrics::{Metrics, Transport};
use super::openapi;
use super::state::ServiceState;
use super::state::refused;
use super::viewer;
use super::workers::Refused;

/// The CBOR media type.
pub const CBOR: &str = "application/cbor";

/// The router of the whole HTTP API over `state`.
pub fn app(state: Arc<ServiceState>) -> Router {
    let tokens = Tokens::new(state.config.api_tokens.clone());
    let protected = Router::new()
        .route("/v1/frames", post(post_frame))
        .route("/v1/params", get(get_params))
        .route("/v1/openapi.json", get(get_openapi))
        .route("/metrics", get(get_metrics))
        .route("/v1/viewer/vehicles", get(viewer::stream::vehicles))
        .route("/v1/viewer/stream", get(viewer::stream::stream))
        .route_layer(middleware::from_fn_with_state(tokens, require_token));
    // The body is read whole, up to `max_body_bytes`, in `frame_response`; the multipart
    // parser then gets the same limit instead of axum's default of 2 MiB.
    let body_limit = DefaultBodyLimit::max(state.config.max_body_bytes);
    Router::new()
        .merge(protected)
        .route("/", get(viewer::page::page))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .method_not_allowed_fallback(method_not_allowed)
        .fallback(not_found)
        .layer(body_limit)
        .with_state(state)
}

async fn not_found() -> ApiError {
    ApiError::new(ErrorCode::NotFound, "no such route")
}

async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        ErrorCode::MethodNotAllowed,
        format!("method {method} is not allowed on {}", uri.path()),
    )
}

async fn healthz() -> Json<serde_json::Value> {
    Json(serde_json::json!({ "status": "ok" }))
}

async fn readyz(State(state): State<Arc<ServiceState>>) -> Response {
    if state.is_ready() {
        Json(serde_json::json!({ "status": "ready" })).into_response()
    } else {
        ApiError::new(ErrorCode::Overloaded, "shutting down").into_response()
    }
}

async fn get_params(State(state): State<Arc<ServiceState>>) -> Json<farsight_proto::Params> {
    Json(state.params().clone())
}

async fn get_openapi() -> Json<serde_json::Value> {
    Json(openapi::document())
}

async fn get_metrics(State(state): State<Arc<ServiceState>>) -> impl IntoResponse {
    let mut text = state.metrics.render(
        state.pool.queue_depth(),
        state.pool.in_flight(),
        state.pool.workers(),
    );
    Metrics::render_memory(&mut text, state.memory.usage());
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
}

/// The media type without parameters, lower case.
fn media_type(headers: &HeaderMap, name: header::HeaderName) -> Option<String> {
    let value = headers.get(name)?.to_str().ok()?;
    Some(value.split(';').next()?.trim().to_ascii_lowercase())
}

fn wants_cbor(headers: &HeaderMap) -> bool {
    headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|accept| {
            accept
                .split(',')
                .any(|m| m.split(';').next().is_some_and(|t| t.trim() == CBOR))
        })
}

async fn post_frame(State(state): State<Arc<ServiceState>>, request: Request) -> Response {
    let arrived = Instant::now();
    match frame_response(&state, request, arrived).await {
        Ok(response) => response,
        Err(e) => {
            state.metrics.error(Transport::Http, e.code);
            e.into_response()
        }
    }
}

/// Reads, decodes and processes a frame; errors of the frame itself are counted by
/// [`ServiceState::process`], those before it by the caller.
async fn frame_response(
    state: &ServiceState,
    request: Request,
    arrived: Instant,
) -> Result<Response, ApiError> {
    let (parts, body) = request.into_parts();
    let cbor_answer = wants_cbor(&parts.headers);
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
            discard(Body::new(body), state.config.request_timeout).await;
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
            discard(Body::new(body), EARLY_ANSWER_DRAIN).await;
        }
        return Err(refused(Refused::QueueFull));
    }
    let read = tokio::time::timeout(
        state.config.request_timeout,
        axum::body::to_bytes(Body::new(body), limit),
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
    let result = match state.process(frame, Transport::Http, arrived).await {
        Ok(result) => result,
        // Already counted by `process`.
        Err(e) => return Ok(e.into_response()),
    };
    // So is encoding the answer (the mask's PNG, base64, JSON).
    let (content_type, body) = off_runtime(move || {
        if cbor_answer {
            (CBOR, result_to_cbor(&result))
        } else {
            let json = serde_json::to_vec(&result_to_json(&result));
            ("application/json", json.expect("results serialise to JSON"))
        }
    })
    .await?;
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, HeaderValue::from_static(content_type))],
        body,
    )
        .into_response())
}

/// The longest a refused request's body is read (and dropped) before its early answer.
const EARLY_ANSWER_DRAIN: std::time::Duration = std::time::Duration::from_secs(2);

/// Reads `body` to its end, or for at most `timeout`, keeping nothing.
async fn discard(mut body: Body, timeout: std::time::Duration) {
    use http_body_util::BodyExt;
    let drain = async { while let Some(Ok(_)) = body.frame().await {} };
    let _ = tokio::time::timeout(timeout, drain).await;
}

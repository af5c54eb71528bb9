//! The HTTP API (axum): [`app`] builds the router.
//!
//! | route | answer |
//! |---|---|
//! | `POST /v1/frames` | the `FrameResult`: JSON (mask as `mask_png_base64`) or CBOR by `Accept` |
//! | `GET /v1/params` | the base `Params` (defaults with the server's `[params]` and `--set`) |
//! | `GET /v1/openapi.json` | the OpenAPI 3.1 description |
//! | `GET /metrics` | Prometheus text |
//! | `GET /` | the live page for teleoperators ([`viewer`]) |
//! | `GET /v1/viewer/vehicles` | the vehicles seen, with their counters (JSON) |
//! | `GET /v1/viewer/stream?vehicle=V` | Server-Sent Events: `V`'s live updates |
//! | `GET /healthz` | 200 while the process serves |
//! | `GET /readyz` | 200 while frames are accepted, 503 during shutdown or once the recording failed |
//!
//! With API tokens configured, `/v1/*` and `/metrics` need `Authorization: Bearer TOKEN`;
//! the health probes and the page's shell (`GET /`, which holds no data) never do. Every refusal is a JSON [`ApiError`] body, an unknown
//! route's 404, a wrong method's 405 and the heads hyper refuses before routing
//! ([`refusals`]: 400, 413, 414, 431) included. Every body, multipart ones included, is
//! bounded by `max_body_bytes` (413 above).
//!
//! `POST /v1/frames` is written in axum's terms ([`frame`]): the extractor
//! [`FrameUpload`] reads and decodes the body, [`Encoding`] is the answer's encoding
//! negotiated from `Accept` (`q=0` refuses one), and [`Encoded`] answers in it. Its
//! refusals are counted in the metrics by one layer, `count_refusals`.

use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::header;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};

use super::auth::{Tokens, require_token};
use super::error::{ApiError, ErrorCode};
use super::metrics::{Metrics, Transport};
use super::openapi;
use super::state::ServiceState;
use super::viewer;

pub mod frame;
pub mod refusals;

use frame::{Encoded, Encoding, FrameUpload};

/// The CBOR media type.
pub const CBOR: &str = "application/cbor";

/// The router of the whole HTTP API over `state`.
pub fn app(state: Arc<ServiceState>) -> Router {
    let tokens = Tokens::new(state.config.api_tokens.clone());
    let protected = Router::new()
        .route(
            "/v1/frames",
            post(post_frame).route_layer(middleware::from_fn_with_state(
                Arc::clone(&state),
                count_refusals,
            )),
        )
        .route("/v1/params", get(get_params))
        .route("/v1/openapi.json", get(get_openapi))
        .route("/metrics", get(get_metrics))
        .route("/v1/viewer/vehicles", get(viewer::stream::vehicles))
        .route("/v1/viewer/stream", get(viewer::stream::stream))
        .route_layer(middleware::from_fn_with_state(tokens, require_token));
    // The body is read whole, up to `max_body_bytes`, by `FrameUpload`; the multipart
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
    match state.unready() {
        None => Json(serde_json::json!({ "status": "ready" })).into_response(),
        Some(why) => ApiError::new(ErrorCode::Overloaded, why).into_response(),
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
    if state.config.record.is_some() {
        Metrics::render_recording(&mut text, state.recording_failure().is_some());
    }
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
}

/// `POST /v1/frames`: a frame in, its result out in the encoding `Accept` asks for.
async fn post_frame(
    State(state): State<Arc<ServiceState>>,
    encoding: Encoding,
    upload: FrameUpload,
) -> Result<Encoded, FrameRefusal> {
    let result = state
        .process(upload.frame, Transport::Http, upload.arrived)
        .await
        .map_err(FrameRefusal::Processing)?;
    Ok(encoding.encode(result).await?)
}

/// Why `POST /v1/frames` was refused.
enum FrameRefusal {
    /// Refused by [`ServiceState::process`], which counted it (as for every transport).
    Processing(ApiError),
    /// Refused here: the answer could not be encoded.
    Http(ApiError),
}

impl From<ApiError> for FrameRefusal {
    fn from(e: ApiError) -> Self {
        FrameRefusal::Http(e)
    }
}

/// Marks a response whose refusal is counted already.
#[derive(Debug, Clone, Copy)]
struct Counted;

impl IntoResponse for FrameRefusal {
    fn into_response(self) -> Response {
        match self {
            FrameRefusal::Processing(e) => {
                let mut response = e.into_response();
                response.extensions_mut().insert(Counted);
                response
            }
            FrameRefusal::Http(e) => e.into_response(),
        }
    }
}

/// The metrics of `POST /v1/frames`, in one layer: every refusal (its [`ErrorCode`], which
/// each [`ApiError`] response carries) is counted as an HTTP error, unless
/// [`ServiceState::process`] counted it already; `process` also counts the frames done
/// and their request durations. The refusals of the extractor [`FrameUpload`] (media
/// type, body size, full queue, decoding) pass here like the handler's own.
async fn count_refusals(
    State(state): State<Arc<ServiceState>>,
    request: Request,
    next: Next,
) -> Response {
    let response = next.run(request).await;
    if let Some(&code) = response.extensions().get::<ErrorCode>()
        && response.extensions().get::<Counted>().is_none()
    {
        state.metrics.error(Transport::Http, code);
    }
    response
}

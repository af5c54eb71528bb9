//! [`ServiceState`]: what the HTTP and Zenoh front ends share — the worker pool, the
//! metrics, the limits — and the way a request/reply frame takes through them (the
//! end of which, for every transport, is [`super::finish`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use farsight_proto::{Frame, FrameResult, Params};

use super::codec::check_pixels;
use super::config::ServiceConfig;
pub use super::error::RETRY_AFTER;
use super::error::{ApiError, ErrorCode, ServiceError};
use super::finish::{Caller, finish, processing_error};
use super::metrics::{Metrics, Transport};
use super::viewer::{Streams, Viewer, ViewerConfig};
use super::workers::{Processed, ProcessorFactory, Refused, Tap, WorkerPool};
use farsight_core::model_bank::ModelBank;
use farsight_record::{RecordError, RecordOptions, RecordSummary, Recorder};

/// The shared core of the service.
#[derive(Debug)]
pub struct ServiceState {
    /// The worker pool.
    pub pool: WorkerPool,
    /// The metrics.
    pub metrics: Arc<Metrics>,
    /// Every vehicle's past models (parameter `memory`).
    pub memory: Arc<ModelBank>,
    /// The resolved configuration.
    pub config: ServiceConfig,
    /// The live page's source of updates (a tap of the pool).
    pub viewer: Viewer,
    /// The recording (`record`), until it is finished.
    recorder: Mutex<Option<Recorder>>,
    draining: AtomicBool,
}

impl ServiceState {
    /// Starts the viewer, the recording (when `config.record` names a file) and the
    /// worker pool of `config` with processors from `factory`.
    pub fn new(
        config: ServiceConfig,
        factory: ProcessorFactory,
    ) -> Result<Arc<Self>, ServiceError> {
        let metrics = Arc::new(Metrics::default());
        let memory = Arc::new(ModelBank::new(config.memory));
        let viewer = Viewer::start(ViewerConfig {
            viewer_max: config.viewer_max,
            jpeg_quality: config.viewer_jpeg_quality,
            max_pixels: config.max_pixels,
        })?;
        let recorder = match &config.record {
            Some(path) => Some(Recorder::create(
                path,
                RecordOptions {
                    jpeg_quality: config.viewer_jpeg_quality,
                    max_pixels: config.max_pixels,
                },
            )?),
            None => None,
        };
        let mut taps = vec![viewer.tap()];
        taps.extend(
            recorder
                .as_ref()
                .map(|r| Arc::new(r.handle()) as Arc<dyn Tap>),
        );
        let pool = WorkerPool::with_taps(
            config.workers,
            config.queue_capacity,
            config.params.clone(),
            Arc::clone(&memory),
            factory,
            Arc::clone(&metrics),
            taps,
        )?;
        Ok(Arc::new(ServiceState {
            pool,
            metrics,
            memory,
            config,
            viewer,
            recorder: Mutex::new(recorder),
            draining: AtomicBool::new(false),
        }))
    }

    /// Finishes the recording, if there is one (after the workers have stopped, so that
    /// it holds every frame). Blocking.
    pub fn finish_recording(&self) -> Option<Result<RecordSummary, RecordError>> {
        let recorder = self
            .recorder
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()?;
        Some(recorder.finish())
    }

    /// Marks the service as shutting down (`GET /readyz` answers 503 from then on).
    pub fn begin_drain(&self) {
        self.draining.store(true, Ordering::SeqCst);
    }

    /// True while new frames are welcome and, with a recording, recorded.
    pub fn is_ready(&self) -> bool {
        self.unready().is_none()
    }

    /// Why the service is not ready (`GET /readyz` answers 503 with it): shutting down,
    /// or the recording stopped at a failed write.
    pub fn unready(&self) -> Option<String> {
        if self.draining.load(Ordering::SeqCst) || !self.pool.is_accepting() {
            return Some("shutting down".into());
        }
        self.recording_failure()
            .map(|cause| format!("the recording stopped, frames are no longer recorded: {cause}"))
    }

    /// Why the recording stopped, once one of its writes failed.
    pub fn recording_failure(&self) -> Option<String> {
        let recorder = self.recorder.lock().unwrap_or_else(|e| e.into_inner());
        recorder.as_ref()?.failure().map(str::to_owned)
    }

    /// The base parameters (the `GET /v1/params` answer).
    pub fn params(&self) -> &Params {
        &self.config.params
    }

    /// Checks what can be checked of `frame` before it takes a place in the queue: its
    /// vehicle name (422), its overrides against `client_overrides` and the parameter
    /// ranges (422), its image sizes against `max_pixels` and its working memory against
    /// `frame_memory_mib` (413, headers only).
    pub fn admit(&self, frame: &Frame) -> Result<(), ApiError> {
        let unprocessable = |message: String| ApiError::new(ErrorCode::Unprocessable, message);
        farsight_proto::validate_vehicle(&frame.vehicle)
            .map_err(|e| unprocessable(e.to_string()))?;
        if let Some(key) = frame
            .overrides
            .keys()
            .find(|key| !self.config.client_overrides.contains(key))
        {
            return Err(unprocessable(if Params::NAMES.contains(&key.as_str()) {
                format!("parameter `{key}` may not be overridden by clients of this server")
            } else {
                format!("unknown parameter `{key}`")
            }));
        }
        let mut params = self.config.params.clone();
        params
            .apply_overrides(&frame.overrides)
            .map_err(|e| unprocessable(format!("invalid parameters: {e}")))?;
        check_pixels(frame, self.config.max_pixels)?;
        farsight_core::wire::check_limits(frame, &params, self.config.frame_limits())?;
        Ok(())
    }

    /// Runs one request/reply frame: [`Self::admit`], queue (or 503), worker, time limit
    /// (504); the outcome is counted and handed back by [`finish`],
    /// the path every finished frame takes.
    pub async fn process(
        &self,
        frame: Frame,
        transport: Transport,
        arrived: Instant,
    ) -> Result<FrameResult, ApiError> {
        let outcome = self.process_inner(frame, arrived).await;
        finish(&self.metrics, transport, arrived, outcome, Caller).await
    }

    async fn process_inner(&self, frame: Frame, arrived: Instant) -> Result<Processed, ApiError> {
        self.admit(&frame)?;
        let receiver = self.pool.submit(frame).map_err(refused)?;
        let remaining = self
            .config
            .request_timeout
            .saturating_sub(arrived.elapsed());
        let outcome = tokio::time::timeout(remaining, receiver)
            .await
            .map_err(|_| {
                ApiError::new(
                    ErrorCode::Timeout,
                    format!(
                        "the frame was not done within {} ms",
                        self.config.request_timeout.as_millis()
                    ),
                )
            })?
            .map_err(|_| ApiError::new(ErrorCode::Internal, "the worker pool stopped"))?;
        outcome.map_err(processing_error)
    }
}

/// A queue refusal as an API error.
pub fn refused(refused: Refused) -> ApiError {
    match refused {
        Refused::QueueFull => ApiError::overloaded(RETRY_AFTER),
        Refused::ShuttingDown => ApiError {
            retry_after: Some(RETRY_AFTER),
            ..ApiError::new(ErrorCode::Overloaded, "the service is shutting down")
        },
    }
}

/// The live page's handlers ([`super::viewer::stream`]) take the viewer's streams out of
/// the router's state.
impl axum::extract::FromRef<Arc<ServiceState>> for Streams {
    fn from_ref(state: &Arc<ServiceState>) -> Streams {
        state.viewer.streams()
    }
}

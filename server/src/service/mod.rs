//! The farsight service: HTTP (axum) and Zenoh front ends over one worker pool.
//!
//! One module per idea:
//! - [`settings`]: the one table of `serve`'s settings (flags, `FARSIGHT_*` environment,
//!   TOML keys, defaults, ranges); [`config`]: what they mean, resolved into a
//!   [`ServiceConfig`].
//! - [`http`]: the axum router, served by [`listener`] (connection limit, header and idle
//!   timeouts); [`codec`]: multipart/CBOR bodies in, JSON/CBOR results out.
//! - [`zenoh`]: subscriber, publisher and queryable; [`fleet`]: which server of many
//!   owns a vehicle (liveliness tokens, rendezvous hashing; the keys are
//!   `farsight_proto::keys`', the `zenoh_vehicles` filter [`vehicles`]'); [`ros2`]: the ROS 2 node
//!   over rmw_zenoh on the same session (camera topics in, cost grid and mask out).
//! - [`workers`]: the bounded queue and the worker threads (latest-wins per vehicle for
//!   pub/sub, panics caught per frame); [`finish`]: what happens when a frame is done,
//!   for every transport (metrics, answer or publication, the log of unanswered ones).
//! - [`viewer`]: the live page `GET /` and its push channel (a tap of the pool; see
//!   also [`farsight_record`], the other tap, for `record = FILE.mcap`).
//! - [`state`]: what the front ends share; [`error`]: every refusal, written once;
//!   [`auth`]: bearer tokens; [`metrics`]: Prometheus text; [`openapi`]: the API document.
//!
//! **Architecture invariant:** the service knows the algorithm only through
//! `Pipeline::run`, called on worker threads, never on the async runtime.
//!
//! [`RunningService::start`] binds and starts everything and reports the bound HTTP
//! address; [`RunningService::shutdown`] stops accepting, finishes frames in flight
//! (queued ones included), closes the Zenoh session and joins the workers.
//!
//! ```no_run
//! # async fn demo() -> Result<(), farsight_server::service::ServiceError> {
//! use farsight_server::service::{RunningService, ServiceConfig, workers::pipeline_factory};
//!
//! let config = ServiceConfig::loopback(2);
//! let factory = pipeline_factory(config.frame_limits());
//! let service = RunningService::start(config, factory).await?;
//! println!("serving on http://{}", service.http_addr());
//! service.shutdown().await
//! # }
//! ```

pub mod auth;
pub mod codec;
pub mod config;
pub mod error;
pub mod finish;
pub mod fleet;
pub mod http;
pub mod listener;
pub mod metrics;
pub mod openapi;
pub mod ros2;
pub mod ros2_inbox;
mod ros2_publish;
pub mod ros2_slots;
pub mod settings;
pub mod state;
pub mod vehicles;
pub mod viewer;
pub mod workers;
pub mod zenoh;

use std::net::SocketAddr;
use std::sync::Arc;

use farsight_zenoh_config::{ZenohMode, build_config};
use tokio::sync::watch;
use tokio::task::JoinHandle;

pub use config::{ConfigError, ConfigLayer, ServiceConfig};
pub use error::{ApiError, ErrorCode, ServiceError};
pub use state::ServiceState;

use self::ros2::Ros2FrontEnd;
use self::zenoh::ZenohFrontEnd;
use workers::ProcessorFactory;

/// A started service.
#[derive(Debug)]
pub struct RunningService {
    http_addr: SocketAddr,
    state: Arc<ServiceState>,
    stop: watch::Sender<bool>,
    http: JoinHandle<std::io::Result<()>>,
    zenoh: Option<ZenohFrontEnd>,
    ros2: Option<Ros2FrontEnd>,
}

impl RunningService {
    /// Starts the worker pool, binds HTTP and opens the Zenoh session (unless disabled),
    /// with processors from `factory` ([`workers::pipeline_factory`] for the real one).
    pub async fn start(
        config: ServiceConfig,
        factory: ProcessorFactory,
    ) -> Result<Self, ServiceError> {
        let zenoh_args = config.zenoh.clone();
        let ros2_config = config.ros2.clone();
        let addr = config.http_addr;
        let state = ServiceState::new(config, factory)?;
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|source| ServiceError::Bind { addr, source })?;
        let http_addr = listener.local_addr()?;
        let (stop, stopped) = watch::channel(false);
        let zenoh_error = |e: ::zenoh::Error| ServiceError::Zenoh(e.to_string());
        let (zenoh, ros2) = match zenoh_args {
            Some(args) => {
                let zenoh_config = build_config(&args, ZenohMode::Peer, &[])?;
                // A live server of the same id first (issue 24, item 6): zenoh would merge
                // or refuse the two sessions, with the cause only in a WARN line.
                if let Some((id, token)) = fleet::token_of_same_id(&zenoh_config).await {
                    return Err(ServiceError::DuplicateId { id, token });
                }
                let session = ::zenoh::open(zenoh_config).await.map_err(zenoh_error)?;
                let front =
                    ZenohFrontEnd::start(session.clone(), Arc::clone(&state), stopped.clone())
                        .await
                        .map_err(zenoh_error)?;
                let ros2 = match ros2_config {
                    Some(config) => Some(
                        Ros2FrontEnd::start(
                            session,
                            config,
                            Arc::clone(&state),
                            Arc::clone(front.fleet()),
                            stopped.clone(),
                        )
                        .await
                        .map_err(zenoh_error)?,
                    ),
                    None => None,
                };
                (Some(front), ros2)
            }
            None => (None, None),
        };
        let app = http::app(Arc::clone(&state));
        let limits = state.config.connections;
        let metrics = Arc::clone(&state.metrics);
        let wrap = move |stream| http::refusals::RefusalBodies::new(stream, Arc::clone(&metrics));
        let http = tokio::spawn(listener::serve(listener, app, limits, stopped, wrap));
        tracing::info!(%http_addr, zenoh = zenoh.is_some(), "farsight service started");
        Ok(RunningService {
            http_addr,
            state,
            stop,
            http,
            zenoh,
            ros2,
        })
    }

    /// The bound HTTP address (the real port when the configuration asked for port 0).
    pub fn http_addr(&self) -> SocketAddr {
        self.http_addr
    }

    /// The shared state (metrics, pool).
    pub fn state(&self) -> &Arc<ServiceState> {
        &self.state
    }

    /// This server's view of the fleet, when Zenoh is on.
    pub fn fleet(&self) -> Option<&Arc<fleet::Fleet>> {
        self.zenoh.as_ref().map(ZenohFrontEnd::fleet)
    }

    /// Marks the service as draining: `GET /readyz` answers 503 from now on, while
    /// everything else goes on serving (a load balancer's cue before [`Self::shutdown`]).
    pub fn begin_drain(&self) {
        self.state.begin_drain();
    }

    /// [`Self::shutdown`], given at most `deadline`: past it the error
    /// [`ServiceError::ShutdownTimeout`] comes back and frames still in the workers are
    /// abandoned (the process is to exit).
    pub async fn shutdown_within(self, deadline: std::time::Duration) -> Result<(), ServiceError> {
        match tokio::time::timeout(deadline, self.shutdown()).await {
            Ok(outcome) => outcome,
            Err(_) => {
                tracing::error!(
                    deadline_ms = deadline.as_millis() as u64,
                    "shutdown did not finish within its deadline; exiting with frames unfinished"
                );
                Err(ServiceError::ShutdownTimeout(deadline))
            }
        }
    }

    /// Graceful shutdown: stop accepting (HTTP and Zenoh), end the live page's streams,
    /// answer every frame already accepted, close the Zenoh session, join the workers,
    /// finish the recording.
    pub async fn shutdown(self) -> Result<(), ServiceError> {
        self.state.begin_drain();
        // Open streams would hold the HTTP server's graceful shutdown forever.
        self.state.viewer.close();
        // Nobody may be listening any more; that is fine.
        let _ = self.stop.send(true);
        let served = self
            .http
            .await
            .map_err(|e| ServiceError::Io(std::io::Error::other(e)))?;
        if let Some(ros2) = self.ros2 {
            ros2.close().await;
        }
        let closed = match self.zenoh {
            Some(front) => front
                .close()
                .await
                .map_err(|e| ServiceError::Zenoh(e.to_string())),
            None => Ok(()),
        };
        let state = Arc::clone(&self.state);
        let recorded = tokio::task::spawn_blocking(move || {
            state.pool.shutdown();
            state.finish_recording()
        })
        .await
        .map_err(|e| ServiceError::Io(std::io::Error::other(e)))?;
        match &recorded {
            Some(Ok(summary)) => tracing::info!(
                frames = summary.frames,
                messages = summary.messages,
                unrecorded = summary.unrecorded,
                "recording finished"
            ),
            Some(Err(e)) => tracing::error!("recording: {e}"),
            None => {}
        }
        tracing::info!("farsight service stopped");
        served?;
        closed?;
        recorded.transpose()?;
        Ok(())
    }
}

/// Resolves on SIGINT (Ctrl-C) or, on Unix, SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut sigterm) => {
                sigterm.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = terminate => {}
    }
}

//! [`ZenohClient`]: frames to farsight over Zenoh — publish and subscribe, or
//! request/reply. Payloads are CBOR (see `proto/README.md`).
//!
//! ```no_run
//! # async fn demo(frame: farsight_proto::Frame) -> Result<(), farsight_client::zenoh::ZenohError> {
//! use farsight_client::zenoh::ZenohClient;
//! use farsight_zenoh_config::ZenohArgs;
//!
//! let args = ZenohArgs { connect: vec!["tcp/127.0.0.1:7447".into()], ..ZenohArgs::default() };
//! let client = ZenohClient::open(&args).await?;
//! let result = client.process(&frame).await?; // request/reply
//! let results = client.subscribe(&frame.vehicle).await?;
//! client.publish(&frame).await?; // pub/sub: the result arrives on `results`
//! let published = results.recv().await?;
//! # let _ = (result, published);
//! client.close().await
//! # }
//! ```

use std::time::Duration;

use farsight_proto::keys::Channel;
use farsight_proto::{ErrorBody, Frame, FrameResult};
use farsight_zenoh_config::{ZenohArgs, ZenohConfigError, ZenohMode, build_config};
use zenoh::Session;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::Sample;

/// The endpoint a client connects to when none is named: the server's default.
pub const DEFAULT_CONNECT: &str = "tcp/127.0.0.1:7447";

/// The pause before asking again when no server answered a query.
const NO_OWNER_RETRY: Duration = Duration::from_millis(20);

/// Why a Zenoh exchange failed.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    /// The configuration could not be built.
    #[error(transparent)]
    Config(#[from] ZenohConfigError),
    /// Zenoh itself failed (opening, declaring, sending).
    #[error("zenoh: {0}")]
    Session(String),
    /// No reply, or no result, within the timeout.
    #[error("no answer within {0:?}")]
    Timeout(Duration),
    /// The server replied with an error body.
    #[error("server refused the frame: {code}: {message}")]
    Api {
        /// The error body's `code`, e.g. `unprocessable`.
        code: String,
        /// The error body's `message`.
        message: String,
    },
    /// The server stayed overloaded through every retry.
    #[error("server overloaded after {attempts} attempts")]
    Overloaded {
        /// Queries sent.
        attempts: u32,
    },
    /// A frame of a stream that may lose frames (ROS 2 topics) got no answer: it was
    /// sent again and again within `waited`, and `missing` never came.
    #[error("frame lost: no answer within {waited:?} ({missing})")]
    Lost {
        /// How long the frame was sent and waited for.
        waited: Duration,
        /// What of the answer never came, e.g. `the stats and the mask`.
        missing: String,
    },
    /// A payload that does not decode.
    #[error("undecodable payload: {0}")]
    Decode(String),
    /// The frame's vehicle name is not one plain key chunk; nothing was sent.
    #[error(transparent)]
    Vehicle(#[from] farsight_proto::VehicleNameError),
}

impl ZenohError {
    /// The error body's code, for [`ZenohError::Api`].
    pub fn code(&self) -> Option<&str> {
        match self {
            ZenohError::Api { code, .. } => Some(code),
            _ => None,
        }
    }
}

fn session_error(e: impl std::fmt::Display) -> ZenohError {
    ZenohError::Session(e.to_string())
}

fn decode_result(sample: &Sample) -> Result<FrameResult, ZenohError> {
    // Read in place: a large payload arrives in fragments that `to_bytes` would copy.
    ciborium::from_reader(sample.payload().reader()).map_err(|e| ZenohError::Decode(e.to_string()))
}

/// A client session.
#[derive(Debug, Clone)]
pub struct ZenohClient {
    session: Session,
    timeout: Duration,
    retries: u32,
}

impl ZenohClient {
    /// Opens a session from `args` (defaults: client mode connecting to
    /// [`DEFAULT_CONNECT`], no listener, scouting off), with a 30 s timeout and 3 retries
    /// of overloaded queries.
    pub async fn open(args: &ZenohArgs) -> Result<Self, ZenohError> {
        let mut args = args.clone();
        if args.connect.is_empty() && args.config_file.is_none() {
            args.connect = vec![DEFAULT_CONNECT.to_owned()];
        }
        let config = build_config(&args, ZenohMode::Client, &[])?;
        Self::from_session(zenoh::open(config).await.map_err(session_error)?)
    }

    /// Wraps an already open session.
    pub fn from_session(session: Session) -> Result<Self, ZenohError> {
        Ok(ZenohClient {
            session,
            timeout: Duration::from_secs(30),
            retries: 3,
        })
    }

    /// Time limit of each query and of [`ResultSubscriber::recv`].
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// Retries of a query refused as `overloaded` (0 = none).
    pub fn with_retries(mut self, retries: u32) -> Self {
        self.retries = retries;
        self
    }

    /// The underlying session.
    pub fn session(&self) -> &Session {
        &self.session
    }

    fn encode(frame: &Frame) -> Result<Vec<u8>, ZenohError> {
        let mut out = Vec::new();
        ciborium::into_writer(frame, &mut out).map_err(|e| ZenohError::Decode(e.to_string()))?;
        Ok(out)
    }

    /// Publishes `frame` on `farsight/<vehicle>/frame`; its result comes out on
    /// `farsight/<vehicle>/traversability` (see [`ZenohClient::subscribe`]). A vehicle
    /// name that is not one plain key chunk is refused here ([`ZenohError::Vehicle`]).
    pub async fn publish(&self, frame: &Frame) -> Result<(), ZenohError> {
        farsight_proto::validate_vehicle(&frame.vehicle)?;
        self.session
            .put(Channel::Frame.key(&frame.vehicle), Self::encode(frame)?)
            .encoding(Encoding::APPLICATION_CBOR)
            .await
            .map_err(session_error)
    }

    /// Subscribes to the results of `vehicle` (`*` for every vehicle).
    pub async fn subscribe(&self, vehicle: &str) -> Result<ResultSubscriber, ZenohError> {
        let subscriber = self
            .session
            .declare_subscriber(Channel::Traversability.key(vehicle))
            .await
            .map_err(session_error)?;
        Ok(ResultSubscriber {
            subscriber,
            timeout: self.timeout,
        })
    }

    /// Runs `frame` by request/reply on `farsight/<vehicle>/process` (a bad vehicle name
    /// is refused here, as by [`ZenohClient::publish`]).
    ///
    /// In a fleet of servers only the vehicle's owner answers: the query goes to every
    /// queryable and the first answer is taken (a second one, possible only while a
    /// server joins, is ignored). A query that no server answered (the owner just died
    /// and the others do not know yet) is sent again until the timeout.
    pub async fn process(&self, frame: &Frame) -> Result<FrameResult, ZenohError> {
        farsight_proto::validate_vehicle(&frame.vehicle)?;
        // Shared, not copied, by each attempt.
        let payload = ZBytes::from(Self::encode(frame)?);
        let key = Channel::Process.key(&frame.vehicle);
        let mut attempts = 0;
        loop {
            attempts += 1;
            match self.query_once(&key, payload.clone()).await {
                Err(ZenohError::Api { code, .. })
                    if code == "overloaded" && attempts <= self.retries =>
                {
                    tokio::time::sleep(Duration::from_millis(200 * attempts as u64)).await;
                }
                Err(ZenohError::Api { code, .. }) if code == "overloaded" => {
                    return Err(ZenohError::Overloaded { attempts });
                }
                other => return other,
            }
        }
    }

    async fn query_once(&self, key: &str, payload: ZBytes) -> Result<FrameResult, ZenohError> {
        let deadline = tokio::time::Instant::now() + self.timeout;
        let reply = loop {
            let remaining = deadline.saturating_duration_since(tokio::time::Instant::now());
            if remaining.is_zero() {
                return Err(ZenohError::Timeout(self.timeout));
            }
            let replies = self
                .session
                .get(key)
                .payload(payload.clone())
                .encoding(Encoding::APPLICATION_CBOR)
                // Every server sees the query; the vehicle's owner alone answers.
                .target(QueryTarget::All)
                // Take the reply as it comes, without waiting for the query's final
                // message (what consolidation would wait for).
                .consolidation(ConsolidationMode::None)
                .timeout(remaining)
                .await
                .map_err(session_error)?;
            match tokio::time::timeout(remaining + Duration::from_secs(1), replies.recv_async())
                .await
            {
                Ok(Ok(reply)) => break reply,
                // Every queryable finished without answering: nobody owns the vehicle
                // for the moment (a membership change); ask again shortly.
                Ok(Err(_)) => tokio::time::sleep(NO_OWNER_RETRY.min(remaining)).await,
                Err(_) => return Err(ZenohError::Timeout(self.timeout)),
            }
        };
        match reply.into_result() {
            Ok(sample) => decode_result(&sample),
            Err(error) => {
                let body: ErrorBody = ciborium::from_reader(error.payload().reader())
                    .map_err(|e| ZenohError::Decode(format!("error reply: {e}")))?;
                Err(ZenohError::Api {
                    code: body.error.code,
                    message: body.error.message,
                })
            }
        }
    }

    /// Closes the session.
    pub async fn close(self) -> Result<(), ZenohError> {
        self.session.close().await.map_err(session_error)
    }
}

/// Results published by the server for one vehicle (or all).
#[derive(Debug)]
pub struct ResultSubscriber {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    timeout: Duration,
}

impl ResultSubscriber {
    /// The next result, or [`ZenohError::Timeout`].
    pub async fn recv(&self) -> Result<FrameResult, ZenohError> {
        let sample = tokio::time::timeout(self.timeout, self.subscriber.recv_async())
            .await
            .map_err(|_| ZenohError::Timeout(self.timeout))?
            .map_err(session_error)?;
        decode_result(&sample)
    }
}

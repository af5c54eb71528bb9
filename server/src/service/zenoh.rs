//! The Zenoh front end: a subscriber on `farsight/*/frame` that publishes each result on
//! `farsight/<vehicle>/traversability` (and its cost grid, when it has one, on
//! `farsight/<vehicle>/costmap`), and a queryable on `farsight/*/process` that answers
//! request/reply. Payloads are CBOR (`proto/README.md`).
//!
//! - Pub/sub frames go latest-wins per vehicle ([`WorkerPool::submit_latest`]); a dropped
//!   frame is counted in the metrics and in the next result's `skipped_frames`. A frame
//!   that cannot be processed is logged with its error code (there is nobody to answer).
//! - Queries are queued or refused at once with an error reply (`{"error": {"code",
//!   "message"}}` in CBOR), never left unanswered.
//! - The vehicle of the key expression is authoritative: a frame whose `vehicle` differs
//!   is refused as `unprocessable`, and so is a vehicle name that is not one plain key
//!   chunk (`farsight_proto::validate_vehicle`: a put on `farsight/*/frame` must not
//!   publish on every vehicle's results key). Refused pub/sub frames are logged and
//!   counted in the metrics' errors.
//! - A payload over `max_body_bytes` is refused (`payload_too_large`) before decoding.
//! - Decoding and encoding run on blocking threads, off the async runtime. Pub/sub frames
//!   are decoded up to [`DECODE_AHEAD`] at a time but queued in the order they arrived,
//!   so a vehicle's latest frame still wins.
//! - In a fleet of servers ([`fleet`]) a frame or query of a vehicle this
//!   server does not own is dropped unanswered before it is decoded: its owner answers.
//!
//! [`WorkerPool::submit_latest`]: super::workers::WorkerPool::submit_latest

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use farsight_proto::keys::{Channel, vehicle_of};
use farsight_proto::{Frame, FrameResult};
use tokio::sync::watch;
use tokio::task::JoinSet;
use zenoh::Session;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::query::Query;
use zenoh::sample::Sample;

use super::codec::{check_payload, costmap_to_cbor, frame_from_cbor, off_runtime, result_to_cbor};
use super::error::{ApiError, ErrorCode};
use super::finish::{Latency, Recipient, finish_latest, unanswered};
use super::fleet::{self, Fleet, Member};
use super::metrics::Transport;
use super::state::{ServiceState, refused};

/// Pub/sub frames decoded at once, ahead of the oldest one not yet queued.
pub const DECODE_AHEAD: usize = 4;

/// Decodes a CBOR frame of at most `max_bytes` (413 above, as over HTTP) and checks it
/// against its key expression (the vehicle name, overrides and pixel limit are checked
/// where the frame is queued, by `ServiceState::admit`). CPU work: call it off the
/// runtime.
fn decode(key: &str, payload: &ZBytes, max_bytes: usize) -> Result<Frame, ApiError> {
    check_payload(payload.len(), max_bytes)?;
    let frame = frame_from_cbor(payload.reader())?;
    let vehicle = vehicle_of(key).unwrap_or_default();
    if frame.vehicle != vehicle {
        return Err(ApiError::new(
            ErrorCode::Unprocessable,
            format!("frame of vehicle `{}` sent on `{key}`", frame.vehicle),
        ));
    }
    Ok(frame)
}

/// The running subscriber and queryable loops.
pub struct ZenohFrontEnd {
    session: Session,
    fleet: Arc<Fleet>,
    loops: JoinSet<()>,
}

impl std::fmt::Debug for ZenohFrontEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohFrontEnd")
            .field("zid", &self.session.zid())
            .finish_non_exhaustive()
    }
}

impl ZenohFrontEnd {
    /// Joins the fleet, declares the subscriber and the queryable on `session` and starts
    /// their loops; they stop taking new frames when `stop` turns true.
    pub async fn start(
        session: Session,
        state: Arc<ServiceState>,
        stop: watch::Receiver<bool>,
    ) -> zenoh::Result<Self> {
        let me = Member {
            id: session.zid().to_string(),
            workers: u32::try_from(state.config.workers).unwrap_or(u32::MAX),
            vehicles: state.config.zenoh_vehicles.clone(),
        };
        let fleet = Arc::new(Fleet::new(
            me,
            Arc::clone(&state.metrics),
            Arc::clone(&state.memory),
        ));
        let membership = fleet::join(&session, Arc::clone(&fleet), stop.clone()).await?;
        let subscriber = session.declare_subscriber(fleet.frame_keys()).await?;
        let queryable = session.declare_queryable(fleet.process_keys()).await?;
        let mut loops = JoinSet::new();
        loops.spawn(async move {
            if let Err(e) = membership.await {
                tracing::error!("the fleet watcher failed: {e}");
            }
        });
        loops.spawn(watch_routers(
            session.clone(),
            Arc::clone(&state.metrics),
            stop.clone(),
        ));
        {
            let fleet = Arc::clone(&fleet);
            let state = Arc::clone(&state);
            let session = session.clone();
            let mut stop = stop.clone();
            loops.spawn(async move {
                let mut publishing = JoinSet::new();
                // Decodes in arrival order, the oldest first.
                let mut decoding: VecDeque<tokio::task::JoinHandle<Decoded>> = VecDeque::new();
                loop {
                    tokio::select! {
                        _ = stop.wait_for(|s| *s) => break,
                        decoded = async {
                            decoding.front_mut().expect("guarded: not empty").await
                        }, if !decoding.is_empty() => {
                            decoding.pop_front();
                            on_decoded(&state, &session, decoded, &mut publishing);
                        }
                        sample = subscriber.recv_async(), if decoding.len() < DECODE_AHEAD => {
                            match sample {
                                Ok(sample) if !fleet.admits(sample.key_expr().as_str()) => {}
                                Ok(sample) => {
                                    let state = Arc::clone(&state);
                                    decoding.push_back(tokio::task::spawn_blocking(move || {
                                        decode_frame(&state, &sample)
                                    }));
                                }
                                Err(_) => break,
                            }
                        }
                    }
                    // Reap finished publications so the set holds only pending ones (at
                    // most one per queued or in-flight frame).
                    while publishing.try_join_next().is_some() {}
                }
                // Frames already received are still decoded, processed and published.
                while let Some(decoded) = decoding.pop_front() {
                    on_decoded(&state, &session, decoded.await, &mut publishing);
                }
                while publishing.join_next().await.is_some() {}
            });
        }
        {
            let fleet = Arc::clone(&fleet);
            let mut stop = stop;
            loops.spawn(async move {
                let mut replying = JoinSet::new();
                loop {
                    tokio::select! {
                        _ = stop.wait_for(|s| *s) => break,
                        query = queryable.recv_async() => match query {
                            // Dropped unanswered: the owner answers.
                            Ok(query) if !fleet.admits(query.key_expr().as_str()) => {}
                            Ok(query) => {
                                let state = Arc::clone(&state);
                                replying.spawn(on_query(state, query));
                            }
                            Err(_) => break,
                        },
                    }
                    // Reap finished replies so the set stays small.
                    while replying.try_join_next().is_some() {}
                }
                while replying.join_next().await.is_some() {}
            });
        }
        Ok(ZenohFrontEnd {
            session,
            fleet,
            loops,
        })
    }

    /// This server's view of the fleet.
    pub fn fleet(&self) -> &Arc<Fleet> {
        &self.fleet
    }

    /// Waits for the loops (after `stop`) and their pending answers, then closes the
    /// session.
    pub async fn close(mut self) -> zenoh::Result<()> {
        while self.loops.join_next().await.is_some() {}
        self.session.close().await
    }
}

/// How often the router watcher looks.
const ROUTER_CHECK: std::time::Duration = std::time::Duration::from_secs(1);

/// Counts the routers the session is connected to into the metrics
/// (`farsight_zenoh_routers`) every [`ROUTER_CHECK`], and logs when the last one is lost
/// (an error: frames through it stop) and when one is back.
async fn watch_routers(
    session: Session,
    metrics: Arc<super::metrics::Metrics>,
    mut stop: watch::Receiver<bool>,
) {
    let mut had = 0;
    loop {
        let routers = session.info().routers_zid().await.count();
        metrics.zenoh_routers(routers);
        if had > 0 && routers == 0 {
            tracing::error!("lost the connection to every Zenoh router; reconnecting");
        } else if had == 0 && routers > 0 {
            tracing::info!(routers, "connected to the Zenoh router");
        }
        had = routers;
        tokio::select! {
            _ = stop.wait_for(|s| *s) => return,
            () = tokio::time::sleep(ROUTER_CHECK) => {}
        }
    }
}

/// A pub/sub frame decoded and admitted, or why not, with its key and arrival time.
struct Decoded {
    key: String,
    arrived: Instant,
    frame: Result<Frame, ApiError>,
}

/// Decodes and admits the frame of `sample` (blocking: CPU work).
fn decode_frame(state: &ServiceState, sample: &Sample) -> Decoded {
    let arrived = Instant::now();
    let key = sample.key_expr().as_str().to_owned();
    let frame = decode(&key, sample.payload(), state.config.max_body_bytes)
        .and_then(|frame| state.admit(&frame).map(|()| frame));
    Decoded {
        key,
        arrived,
        frame,
    }
}

/// Queues a decoded pub/sub frame latest-wins; its result is published when it comes
/// ([`finish_latest`] with a [`Published`] recipient).
fn on_decoded(
    state: &Arc<ServiceState>,
    session: &Session,
    decoded: Result<Decoded, tokio::task::JoinError>,
    publishing: &mut JoinSet<()>,
) {
    let Decoded {
        key,
        arrived,
        frame,
    } = match decoded {
        Ok(decoded) => decoded,
        Err(e) => {
            tracing::error!("decoding a pub/sub frame failed: {e}");
            return;
        }
    };
    let frame = match frame {
        Ok(frame) => frame,
        Err(e) => {
            unanswered(
                &state.metrics,
                Transport::ZenohPubSub,
                &key,
                "frame refused",
                &e,
            );
            return;
        }
    };
    let vehicle = frame.vehicle.clone();
    let receiver = match state.pool.submit_latest(frame) {
        Ok(receiver) => receiver,
        Err(e) => {
            let e = refused(e);
            unanswered(
                &state.metrics,
                Transport::ZenohPubSub,
                &key,
                "frame dropped",
                &e,
            );
            return;
        }
    };
    let state = Arc::clone(state);
    let published = Published {
        session: session.clone(),
        vehicle,
    };
    publishing.spawn(async move {
        let metrics = &state.metrics;
        finish_latest(
            metrics,
            Transport::ZenohPubSub,
            arrived,
            receiver,
            published,
        )
        .await;
    });
}

/// A pub/sub frame's recipients: the subscribers of its vehicle's results and grids.
struct Published {
    session: Session,
    vehicle: String,
}

impl Recipient for Published {
    type Answer = ();

    fn unanswered_key(&self) -> Option<&str> {
        Some(&self.vehicle)
    }

    /// Publishes the result on `farsight/<vehicle>/traversability` and its grid, when it
    /// has one, on `farsight/<vehicle>/costmap`, both encoded off the runtime; the answer
    /// is out once the result is.
    async fn deliver(self, result: FrameResult, latency: Latency<'_>) {
        let Published { session, vehicle } = self;
        let encoded = off_runtime(move || {
            (
                result_to_cbor(&result),
                result.costmap.as_ref().map(costmap_to_cbor),
            )
        })
        .await;
        let Ok((result, costmap)) = encoded else {
            return;
        };
        let put = session
            .put(Channel::Traversability.key(&vehicle), result)
            .encoding(Encoding::APPLICATION_CBOR)
            .await;
        match put {
            Ok(()) => latency.delivered(),
            Err(e) => tracing::error!(vehicle, "publishing a result failed: {e}"),
        }
        if let Some(costmap) = costmap {
            let put = session
                .put(Channel::Costmap.key(&vehicle), costmap)
                .encoding(Encoding::APPLICATION_CBOR)
                .await;
            if let Err(e) = put {
                tracing::error!(vehicle, "publishing a cost grid failed: {e}");
            }
        }
    }
}

async fn on_query(state: Arc<ServiceState>, query: Query) {
    let arrived = Instant::now();
    let key = query.key_expr().as_str().to_owned();
    let answer = match query.payload() {
        None => Err(ApiError::new(
            ErrorCode::Unprocessable,
            "query without a frame payload",
        )),
        Some(payload) => {
            let (key, payload) = (key.clone(), payload.clone());
            let max_bytes = state.config.max_body_bytes;
            off_runtime(move || decode(&key, &payload, max_bytes))
                .await
                .and_then(|decoded| decoded)
        }
    };
    let answer = match answer {
        Ok(frame) => state.process(frame, Transport::ZenohQuery, arrived).await,
        Err(e) => {
            state.metrics.error(Transport::ZenohQuery, e.code);
            Err(e)
        }
    };
    let sent = match answer {
        Ok(result) => match off_runtime(move || result_to_cbor(&result)).await {
            Ok(encoded) => {
                query
                    .reply(query.key_expr().clone(), encoded)
                    .encoding(Encoding::APPLICATION_CBOR)
                    .await
            }
            Err(e) => {
                query
                    .reply_err(e.to_cbor())
                    .encoding(Encoding::APPLICATION_CBOR)
                    .await
            }
        },
        Err(e) => {
            tracing::warn!(key, code = e.code.as_str(), "query refused: {}", e.message);
            query
                .reply_err(e.to_cbor())
                .encoding(Encoding::APPLICATION_CBOR)
                .await
        }
    };
    if let Err(e) = sent {
        tracing::error!(key, "replying failed: {e}");
    }
}

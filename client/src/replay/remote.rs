//! A [`FrameProcessor`] that sends frames to a running farsight service, over HTTP or
//! Zenoh, and records the latency of every frame.
//!
//! The replay loop is synchronous, so the processor owns a small tokio runtime and
//! blocks on each request. Parameters travel as the frame's overrides: every parameter
//! whose value differs from the built-in default is sent, so the server's answer is the
//! one the same parameters give in-process (the server's own configured defaults are
//! overridden only where the replay's differ from the built-in ones).
//!
//! **Concurrency.** [`FrameProcessor::fork`] gives another lane: a clone of the client
//! (one connection pool or Zenoh session for all lanes), the same runtime, one shared
//! pacing clock (`--rate` limits all lanes together) and one shared list of latencies.
//! In pub/sub mode lane `k >= 1` publishes as vehicle `<vehicle>-lane<k>`: the server keeps
//! only the latest frame of a vehicle, so lanes sharing one vehicle would drop each
//! other's frames.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use farsight_proto::{Frame, FrameResult, ParamValue, Params};

use super::processor::{FrameProcessor, ProcessError};
use crate::http::HttpClient;
use crate::ros2::Ros2Client;
use crate::zenoh::{ResultSubscriber, ZenohClient, ZenohError};

/// How long a pub/sub send waits for its result before publishing the frame again.
const PUBSUB_WAIT: Duration = Duration::from_secs(3);
/// Publications of one frame before a pub/sub send gives up.
const PUBSUB_ATTEMPTS: u32 = 10;

/// How frames travel to the service.
enum Transport {
    /// `POST /v1/frames`, CBOR both ways.
    Http(HttpClient),
    /// Zenoh request/reply on `farsight/<vehicle>/process`.
    ZenohQuery(ZenohClient),
    /// Zenoh publish on `farsight/<vehicle>/frame`, result read from
    /// `farsight/<vehicle>/traversability`; one subscriber per vehicle and lane. Each send
    /// gets a sequence number of its own (from the lanes' shared counter), so that a
    /// result is matched to its send even when one frame is sent once per ablation row.
    ZenohPubSub {
        client: ZenohClient,
        subscribers: HashMap<String, ResultSubscriber>,
    },
    /// ROS 2 camera topics to the server's ROS 2 node, its outputs read back; lane
    /// `k >= 1` sends as vehicle `<vehicle>_lane<k>` (ROS names take no `-`).
    Ros2(Arc<Ros2Client>),
}

impl Transport {
    fn fork(&self) -> Transport {
        match self {
            Transport::Http(client) => Transport::Http(client.clone()),
            Transport::ZenohQuery(client) => Transport::ZenohQuery(client.clone()),
            Transport::ZenohPubSub { client, .. } => Transport::ZenohPubSub {
                client: client.clone(),
                subscribers: HashMap::new(),
            },
            Transport::Ros2(client) => Transport::Ros2(Arc::clone(client)),
        }
    }
}

/// When the lanes send: the smallest interval between two sends (`--rate`), the next
/// free send slot, and the first send.
#[derive(Default)]
struct Clock {
    interval: Option<Duration>,
    next_slot: Option<Instant>,
    first_sent: Option<Instant>,
}

/// What every lane of one processor shares.
struct Shared {
    runtime: tokio::runtime::Runtime,
    description: String,
    clock: Mutex<Clock>,
    latencies_ms: Mutex<Vec<f64>>,
    /// The next pub/sub sequence number.
    next_seq: AtomicU64,
    /// Lanes made so far (the first is 0).
    lanes: AtomicU64,
}

/// Locks `mutex`; a lane that panicked while holding it left plain data (times, a
/// clock), still fit to use.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Sends frames to a running service and keeps per-frame round-trip times.
pub struct RemoteProcessor {
    shared: Arc<Shared>,
    transport: Transport,
    /// This processor's lane: 0, or the fork's number.
    lane: u64,
}

/// Latency percentiles and throughput of a replay against a service.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LatencyReport {
    /// Frames answered.
    pub frames: usize,
    /// Median round trip, ms.
    pub p50_ms: f64,
    /// 95th percentile round trip, ms.
    pub p95_ms: f64,
    /// 99th percentile round trip, ms.
    pub p99_ms: f64,
    /// Frames answered per second of replay.
    pub throughput_hz: f64,
}

fn runtime() -> Result<tokio::runtime::Runtime, std::io::Error> {
    // Zenoh needs the multi-thread runtime. The lanes block their own threads on it, so
    // two runtime threads carry the I/O of all of them.
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
}

impl RemoteProcessor {
    /// A processor posting to the HTTP service at `url`.
    pub fn http(client: HttpClient, url: &str) -> anyhow::Result<Self> {
        Ok(RemoteProcessor::with(
            runtime()?,
            Transport::Http(client),
            format!("HTTP {url}"),
        ))
    }

    /// A processor using a Zenoh session opened from `args`, by request/reply
    /// (`pubsub = false`) or publish/subscribe.
    pub fn zenoh(args: &farsight_zenoh_config::ZenohArgs, pubsub: bool) -> anyhow::Result<Self> {
        let runtime = runtime()?;
        let client = runtime.block_on(ZenohClient::open(args))?;
        let endpoints = args.connect.join(",");
        let (transport, description) = if pubsub {
            (
                Transport::ZenohPubSub {
                    client,
                    subscribers: HashMap::new(),
                },
                format!("Zenoh pub/sub via {endpoints}"),
            )
        } else {
            (
                Transport::ZenohQuery(client),
                format!("Zenoh query via {endpoints}"),
            )
        };
        Ok(RemoteProcessor::with(runtime, transport, description))
    }

    /// A processor that sends frames as ROS 2 topics to the server's ROS 2 node (`names`:
    /// its domain and namespace) over a Zenoh session opened from `args`.
    pub fn ros2(
        args: &farsight_zenoh_config::ZenohArgs,
        names: farsight_proto::ros2::names::Ros2Names,
    ) -> anyhow::Result<Self> {
        let runtime = runtime()?;
        let client = runtime.block_on(ZenohClient::open(args))?;
        let description = format!(
            "ROS 2 (domain {}, namespace {}) via {}",
            names.domain_id(),
            names.node_namespace(),
            args.connect.join(",")
        );
        let ros2 = Ros2Client::new(client.session().clone(), names, Duration::from_secs(30));
        Ok(RemoteProcessor::with(
            runtime,
            Transport::Ros2(Arc::new(ros2)),
            description,
        ))
    }

    fn with(runtime: tokio::runtime::Runtime, transport: Transport, description: String) -> Self {
        RemoteProcessor {
            shared: Arc::new(Shared {
                runtime,
                description,
                clock: Mutex::new(Clock::default()),
                latencies_ms: Mutex::new(Vec::new()),
                next_seq: AtomicU64::new(0),
                lanes: AtomicU64::new(1),
            }),
            transport,
            lane: 0,
        }
    }

    /// Sends at most `hz` frames per second over all lanes (`None` or non-positive: as
    /// fast as answered).
    pub fn with_rate(self, hz: Option<f64>) -> Self {
        lock(&self.shared.clock).interval = hz
            .filter(|&hz| hz > 0.0)
            .map(|hz| Duration::from_secs_f64(1.0 / hz));
        self
    }

    /// Percentiles of the round trips so far over all lanes, or `None` before the first
    /// answer.
    pub fn latency_report(&self) -> Option<LatencyReport> {
        let mut sorted = lock(&self.shared.latencies_ms).clone();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let pick =
            |q: f64| sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1];
        let first_sent = lock(&self.shared.clock).first_sent;
        let elapsed = first_sent.map_or(0.0, |t| t.elapsed().as_secs_f64());
        Some(LatencyReport {
            frames: sorted.len(),
            p50_ms: pick(0.50),
            p95_ms: pick(0.95),
            p99_ms: pick(0.99),
            throughput_hz: if elapsed > 0.0 {
                sorted.len() as f64 / elapsed
            } else {
                0.0
            },
        })
    }

    /// Waits for this send's slot: `--rate` spaces the sends of all lanes together.
    fn pace(&self) {
        let slot = {
            let mut clock = lock(&self.shared.clock);
            let now = Instant::now();
            let slot = clock.next_slot.map_or(now, |next| next.max(now));
            clock.next_slot = clock.interval.map(|interval| slot + interval);
            clock.first_sent.get_or_insert(slot);
            slot
        };
        let now = Instant::now();
        if slot > now {
            std::thread::sleep(slot - now);
        }
    }

    fn send(
        &mut self,
        frame: &Frame,
    ) -> Result<FrameResult, Box<dyn std::error::Error + Send + Sync>> {
        let RemoteProcessor {
            shared,
            transport,
            lane,
        } = self;
        let runtime = &shared.runtime;
        match transport {
            Transport::Http(client) => Ok(runtime.block_on(client.process(frame))?),
            Transport::ZenohQuery(client) => Ok(runtime.block_on(client.process(frame))?),
            Transport::ZenohPubSub {
                client,
                subscribers,
            } => runtime.block_on(async {
                let mut sent = frame.clone();
                if *lane > 0 {
                    sent.vehicle = format!("{}-lane{lane}", frame.vehicle);
                }
                sent.seq = shared.next_seq.fetch_add(1, Ordering::Relaxed);
                if !subscribers.contains_key(&sent.vehicle) {
                    let subscriber = client.subscribe(&sent.vehicle).await?;
                    subscribers.insert(sent.vehicle.clone(), subscriber);
                }
                let subscriber = &subscribers[&sent.vehicle];
                // A fresh subscription reaches the server a moment after it is declared,
                // so a result published before then is lost: publish again after a pause.
                for _ in 0..PUBSUB_ATTEMPTS {
                    client.publish(&sent).await?;
                    let answer = async {
                        loop {
                            let result = subscriber.recv().await?;
                            if result.seq == sent.seq {
                                return Ok::<_, ZenohError>(result);
                            }
                        }
                    };
                    if let Ok(result) = tokio::time::timeout(PUBSUB_WAIT, answer).await {
                        let mut result = result?;
                        result.seq = frame.seq;
                        result.vehicle.clone_from(&frame.vehicle);
                        return Ok(result);
                    }
                }
                Err(ZenohError::Timeout(PUBSUB_WAIT * PUBSUB_ATTEMPTS).into())
            }),
            Transport::Ros2(client) => {
                let mut sent = frame.clone();
                if *lane > 0 {
                    sent.vehicle = format!("{}_lane{lane}", frame.vehicle);
                }
                let mut result = runtime.block_on(client.process(&sent))?;
                result.vehicle.clone_from(&frame.vehicle);
                Ok(result)
            }
        }
    }
}

/// The frame with every parameter that differs from the built-in default as an override
/// (the frame's own overrides win).
fn with_params(frame: &Frame, params: &Params) -> Frame {
    let defaults = Params::default();
    let mut frame = frame.clone();
    for name in Params::NAMES {
        let value = params.get(name);
        if value != defaults.get(name)
            && let Some(value) = value
        {
            frame
                .overrides
                .entry(name.to_string())
                .or_insert(ParamValue::Text(value));
        }
    }
    frame
}

impl FrameProcessor for RemoteProcessor {
    fn describe(&self) -> String {
        self.shared.description.clone()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        let frame = with_params(frame, params);
        self.pace();
        let start = Instant::now();
        let result = self.send(&frame).map_err(|source| ProcessError {
            processor: self.describe(),
            source,
        })?;
        let elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
        lock(&self.shared.latencies_ms).push(elapsed_ms);
        Ok(result)
    }

    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        Ok(Box::new(RemoteProcessor {
            shared: Arc::clone(&self.shared),
            transport: self.transport.fork(),
            lane: self.shared.lanes.fetch_add(1, Ordering::Relaxed),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use farsight_proto::{Camera, FrameImages, ImageData, Labeling};

    #[test]
    fn only_parameters_off_their_defaults_travel() {
        let frame = Frame {
            vehicle: "v".into(),
            seq: 1,
            timestamp_ns: 0,
            camera: Camera::new(1.0, 1.0),
            images: FrameImages::Disparity {
                image: ImageData::Png { data: vec![] },
                disparity: ImageData::Png { data: vec![] },
            },
            overrides: [("svm_c".to_string(), ParamValue::Float(3.0))]
                .into_iter()
                .collect(),
        };
        let params = Params {
            labeling: Labeling::Basic,
            svm_c: 2.0,
            ..Params::default()
        };
        let sent = with_params(&frame, &params);
        assert_eq!(sent.overrides.len(), 2);
        assert_eq!(sent.overrides["labeling"], ParamValue::Text("basic".into()));
        // The frame's own override wins.
        assert_eq!(sent.overrides["svm_c"], ParamValue::Float(3.0));
        let mut applied = Params::default();
        applied.apply_overrides(&sent.overrides).unwrap();
        assert_eq!(applied.labeling, Labeling::Basic);
    }
}

//! A [`FrameProcessor`] that sends frames to a running farsight service, over HTTP or
//! Zenoh, and records the latency of every frame.
//!
//! The replay loop is synchronous, so the processor owns a small tokio runtime and
//! blocks on each request. Parameters travel as the frame's overrides: every parameter
//! whose value differs from the built-in default is sent, so the server's answer is the
//! one the same parameters give in-process (the server's own configured defaults are
//! overridden only where the replay's differ from the built-in ones).

use std::collections::HashMap;
use std::time::{Duration, Instant};

use farsight_proto::{Frame, FrameResult, ParamValue, Params};

use super::processor::{FrameProcessor, ProcessError};
use crate::http::HttpClient;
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
    /// `farsight/<vehicle>/traversability`; one subscriber per vehicle. Each send gets a
    /// sequence number of its own (`next_seq`), so that a result is matched to its send
    /// even when one frame is sent once per ablation row.
    ZenohPubSub {
        client: ZenohClient,
        subscribers: HashMap<String, ResultSubscriber>,
        next_seq: u64,
    },
}

/// Sends frames to a running service and keeps per-frame round-trip times.
pub struct RemoteProcessor {
    runtime: tokio::runtime::Runtime,
    transport: Transport,
    description: String,
    /// Smallest interval between two frames (`--rate`).
    interval: Option<Duration>,
    last_sent: Option<Instant>,
    first_sent: Option<Instant>,
    latencies_ms: Vec<f64>,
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
    // Zenoh needs the multi-thread runtime; two threads carry one request at a time.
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
    pub fn zenoh(
        args: &farsight_proto::zenoh_config::ZenohArgs,
        pubsub: bool,
    ) -> anyhow::Result<Self> {
        let runtime = runtime()?;
        let client = runtime.block_on(ZenohClient::open(args))?;
        let endpoints = args.connect.join(",");
        let (transport, description) = if pubsub {
            (
                Transport::ZenohPubSub {
                    client,
                    subscribers: HashMap::new(),
                    next_seq: 0,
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

    fn with(runtime: tokio::runtime::Runtime, transport: Transport, description: String) -> Self {
        RemoteProcessor {
            runtime,
            transport,
            description,
            interval: None,
            last_sent: None,
            first_sent: None,
            latencies_ms: Vec::new(),
        }
    }

    /// Sends at most `hz` frames per second (`None` or non-positive: as fast as answered).
    pub fn with_rate(mut self, hz: Option<f64>) -> Self {
        self.interval = hz
            .filter(|&hz| hz > 0.0)
            .map(|hz| Duration::from_secs_f64(1.0 / hz));
        self
    }

    /// Percentiles of the round trips so far, or `None` before the first answer.
    pub fn latency_report(&self) -> Option<LatencyReport> {
        let mut sorted = self.latencies_ms.clone();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let pick =
            |q: f64| sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1];
        let elapsed = self.first_sent.map_or(0.0, |t| t.elapsed().as_secs_f64());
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

    fn pace(&mut self) {
        if let (Some(interval), Some(last)) = (self.interval, self.last_sent) {
            let next = last + interval;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
        let now = Instant::now();
        self.last_sent = Some(now);
        self.first_sent.get_or_insert(now);
    }

    fn send(
        &mut self,
        frame: &Frame,
    ) -> Result<FrameResult, Box<dyn std::error::Error + Send + Sync>> {
        let RemoteProcessor {
            runtime, transport, ..
        } = self;
        match transport {
            Transport::Http(client) => Ok(runtime.block_on(client.process(frame))?),
            Transport::ZenohQuery(client) => Ok(runtime.block_on(client.process(frame))?),
            Transport::ZenohPubSub {
                client,
                subscribers,
                next_seq,
            } => runtime.block_on(async {
                if !subscribers.contains_key(&frame.vehicle) {
                    let subscriber = client.subscribe(&frame.vehicle).await?;
                    subscribers.insert(frame.vehicle.clone(), subscriber);
                }
                let subscriber = &subscribers[&frame.vehicle];
                let mut sent = frame.clone();
                sent.seq = *next_seq;
                *next_seq += 1;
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
                        return Ok(result);
                    }
                }
                Err(ZenohError::Timeout(PUBSUB_WAIT * PUBSUB_ATTEMPTS).into())
            }),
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
        self.description.clone()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        let frame = with_params(frame, params);
        self.pace();
        let start = Instant::now();
        let result = self.send(&frame).map_err(|source| ProcessError {
            processor: self.describe(),
            source,
        })?;
        self.latencies_ms.push(start.elapsed().as_secs_f64() * 1e3);
        Ok(result)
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
            camera: Camera {
                focal_px: 1.0,
                baseline_m: 1.0,
            },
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

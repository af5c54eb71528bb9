//! Service metrics and their Prometheus text exposition (`GET /metrics`).
//!
//! Hand-written rather than the `prometheus` crate: the service needs a few counters and
//! fixed-bucket histograms, which are a page of atomics, and the text format is simple.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use farsight_proto::{FrameResult, Timings};

use super::error::ErrorCode;

/// How a frame reached the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// `POST /v1/frames`.
    Http,
    /// `farsight/<vehicle>/frame` publications.
    ZenohPubSub,
    /// `farsight/<vehicle>/process` queries.
    ZenohQuery,
    /// ROS 2 camera topics (`service::ros2`).
    Ros2,
}

impl Transport {
    const ALL: [Transport; 4] = [
        Transport::Http,
        Transport::ZenohPubSub,
        Transport::ZenohQuery,
        Transport::Ros2,
    ];

    fn index(self) -> usize {
        self as usize
    }

    /// The metric label value.
    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Http => "http",
            Transport::ZenohPubSub => "zenoh_pubsub",
            Transport::ZenohQuery => "zenoh_query",
            Transport::Ros2 => "ros2",
        }
    }
}

/// Why a frame was dropped unprocessed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// A newer frame of the same vehicle replaced it in the queue (pub/sub only).
    Superseded,
    /// The queue was full and no older frame of the vehicle could make room.
    QueueFull,
    /// Another server of the fleet owns the vehicle (pub/sub frames and queries).
    NotOwned,
    /// Nobody waited for it any more (its request timed out): stopped at a stage boundary.
    Abandoned,
}

/// Histogram bucket upper bounds, seconds.
const BUCKETS: [f64; 14] = [
    0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0,
];

/// A fixed-bucket histogram of seconds.
#[derive(Debug, Default)]
struct Histogram {
    buckets: [AtomicU64; BUCKETS.len()],
    count: AtomicU64,
    /// Sum in microseconds, so it fits an integer atomic.
    sum_us: AtomicU64,
}

impl Histogram {
    fn observe(&self, seconds: f64) {
        let seconds = seconds.max(0.0);
        if let Some(i) = BUCKETS.iter().position(|&b| seconds <= b) {
            self.buckets[i].fetch_add(1, Ordering::Relaxed);
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_us
            .fetch_add((seconds * 1e6).round() as u64, Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let mut cumulative = 0;
        for (bound, bucket) in BUCKETS.iter().zip(&self.buckets) {
            cumulative += bucket.load(Ordering::Relaxed);
            let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{bound}\"}} {cumulative}");
        }
        let count = self.count.load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {count}");
        let sum = self.sum_us.load(Ordering::Relaxed) as f64 / 1e6;
        let _ = writeln!(out, "{name}_sum{{{labels}}} {sum}");
        let _ = writeln!(out, "{name}_count{{{labels}}} {count}");
    }
}

const STAGES: usize = 9;

/// Counters and histograms of one service.
#[derive(Debug, Default)]
pub struct Metrics {
    frames: [AtomicU64; Transport::ALL.len()],
    errors: [[AtomicU64; ErrorCode::ALL.len()]; Transport::ALL.len()],
    dropped_superseded: AtomicU64,
    dropped_queue_full: AtomicU64,
    dropped_not_owned: AtomicU64,
    dropped_abandoned: AtomicU64,
    ownership_gained: AtomicU64,
    ownership_lost: AtomicU64,
    fleet_servers: AtomicU64,
    zenoh_routers: AtomicU64,
    panics: AtomicU64,
    queue_wait: Histogram,
    stages: [Histogram; STAGES],
    requests: [Histogram; Transport::ALL.len()],
}

impl Metrics {
    /// Counts one processed frame and records its stage timings and time in queue.
    pub fn frame_done(&self, transport: Transport, result: &FrameResult, queue_seconds: f64) {
        self.frames[transport.index()].fetch_add(1, Ordering::Relaxed);
        self.queue_wait.observe(queue_seconds);
        for (histogram, (_, ms)) in self.stages.iter().zip(result.timings_ms.stages()) {
            histogram.observe(ms / 1e3);
        }
    }

    /// Counts one refused frame or request.
    pub fn error(&self, transport: Transport, code: ErrorCode) {
        let i = ErrorCode::ALL
            .iter()
            .position(|&c| c == code)
            .expect("ALL lists every code");
        self.errors[transport.index()][i].fetch_add(1, Ordering::Relaxed);
    }

    /// Counts one frame dropped unprocessed.
    pub fn dropped(&self, reason: DropReason) {
        match reason {
            DropReason::Superseded => &self.dropped_superseded,
            DropReason::QueueFull => &self.dropped_queue_full,
            DropReason::NotOwned => &self.dropped_not_owned,
            DropReason::Abandoned => &self.dropped_abandoned,
        }
        .fetch_add(1, Ordering::Relaxed);
    }

    /// Counts the vehicles a fleet membership change gave this server and took from it.
    pub fn ownership_changed(&self, gained: u64, lost: u64) {
        self.ownership_gained.fetch_add(gained, Ordering::Relaxed);
        self.ownership_lost.fetch_add(lost, Ordering::Relaxed);
    }

    /// Sets the number of live servers in the fleet, this one included.
    pub fn fleet_servers(&self, servers: usize) {
        self.fleet_servers.store(servers as u64, Ordering::Relaxed);
    }

    /// Sets the number of Zenoh routers the session is connected to.
    pub fn zenoh_routers(&self, routers: usize) {
        self.zenoh_routers.store(routers as u64, Ordering::Relaxed);
    }

    /// The number of Zenoh routers the session was last seen connected to.
    pub fn zenoh_routers_seen(&self) -> u64 {
        self.zenoh_routers.load(Ordering::Relaxed)
    }

    /// Counts one panic caught while processing a frame.
    pub fn panicked(&self) {
        self.panics.fetch_add(1, Ordering::Relaxed);
    }

    /// Records the time from a request's arrival to its answer.
    pub fn request_seconds(&self, transport: Transport, seconds: f64) {
        self.requests[transport.index()].observe(seconds);
    }

    /// Frames processed so far over `transport`.
    pub fn frames(&self, transport: Transport) -> u64 {
        self.frames[transport.index()].load(Ordering::Relaxed)
    }

    /// Appends the model memory's gauges (what [`farsight_core::model_bank::ModelBank::usage`]
    /// reports) to a [`Metrics::render`] text.
    pub fn render_memory(out: &mut String, usage: farsight_core::model_bank::MemoryUsage) {
        for (name, help, value) in [
            (
                "farsight_memory_vehicles",
                "Vehicles with past models in the model memory.",
                usage.vehicles,
            ),
            (
                "farsight_memory_models",
                "Past models kept in the model memory.",
                usage.models,
            ),
            (
                "farsight_memory_bytes",
                "Bytes of the past models kept in the model memory.",
                usage.bytes,
            ),
        ] {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {value}"
            );
        }
    }

    /// Appends the recording's gauge: 1 once a write failed (the recording stopped).
    pub fn render_recording(out: &mut String, failed: bool) {
        let name = "farsight_recording_failed";
        let _ = writeln!(
            out,
            "# HELP {name} 1 once a write of the recording failed (it stopped there), else 0.\n\
             # TYPE {name} gauge\n{name} {}",
            u8::from(failed)
        );
    }

    /// The Prometheus text exposition, with the current queue depth and worker count.
    pub fn render(&self, queue_depth: usize, in_flight: usize, workers: usize) -> String {
        let mut out = String::new();
        let header = |out: &mut String, name: &str, kind: &str, help: &str| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
        };
        header(
            &mut out,
            "farsight_frames_total",
            "counter",
            "Frames processed, by transport.",
        );
        for t in Transport::ALL {
            let n = self.frames[t.index()].load(Ordering::Relaxed);
            let _ = writeln!(
                out,
                "farsight_frames_total{{transport=\"{}\"}} {n}",
                t.as_str()
            );
        }
        header(
            &mut out,
            "farsight_errors_total",
            "counter",
            "Refused frames and requests, by transport and error code.",
        );
        for t in Transport::ALL {
            for (i, code) in ErrorCode::ALL.iter().enumerate() {
                let n = self.errors[t.index()][i].load(Ordering::Relaxed);
                let _ = writeln!(
                    out,
                    "farsight_errors_total{{transport=\"{}\",code=\"{}\"}} {n}",
                    t.as_str(),
                    code.as_str()
                );
            }
        }
        header(
            &mut out,
            "farsight_dropped_frames_total",
            "counter",
            "Frames dropped unanswered, by reason (not_owned: pub/sub frames and queries \
             left to the server of the fleet that owns the vehicle; abandoned: stopped at \
             a stage boundary after their request timed out).",
        );
        for (reason, n) in [
            ("superseded", &self.dropped_superseded),
            ("queue_full", &self.dropped_queue_full),
            ("not_owned", &self.dropped_not_owned),
            ("abandoned", &self.dropped_abandoned),
        ] {
            let n = n.load(Ordering::Relaxed);
            let _ = writeln!(
                out,
                "farsight_dropped_frames_total{{reason=\"{reason}\"}} {n}"
            );
        }
        header(
            &mut out,
            "farsight_ownership_changes_total",
            "counter",
            "Vehicles (of those seen) this server gained or lost at fleet membership changes.",
        );
        for (change, n) in [
            ("gained", &self.ownership_gained),
            ("lost", &self.ownership_lost),
        ] {
            let n = n.load(Ordering::Relaxed);
            let _ = writeln!(
                out,
                "farsight_ownership_changes_total{{change=\"{change}\"}} {n}"
            );
        }
        header(
            &mut out,
            "farsight_fleet_servers",
            "gauge",
            "Live servers in the fleet, this one included (0 without Zenoh).",
        );
        let _ = writeln!(
            out,
            "farsight_fleet_servers {}",
            self.fleet_servers.load(Ordering::Relaxed)
        );
        header(
            &mut out,
            "farsight_zenoh_routers",
            "gauge",
            "Zenoh routers the session is connected to (checked every second).",
        );
        let _ = writeln!(
            out,
            "farsight_zenoh_routers {}",
            self.zenoh_routers.load(Ordering::Relaxed)
        );
        header(
            &mut out,
            "farsight_panics_total",
            "counter",
            "Panics caught while processing a frame.",
        );
        let _ = writeln!(
            out,
            "farsight_panics_total {}",
            self.panics.load(Ordering::Relaxed)
        );
        header(
            &mut out,
            "farsight_queue_depth",
            "gauge",
            "Frames waiting for a worker.",
        );
        let _ = writeln!(out, "farsight_queue_depth {queue_depth}");
        header(
            &mut out,
            "farsight_frames_in_flight",
            "gauge",
            "Frames being processed.",
        );
        let _ = writeln!(out, "farsight_frames_in_flight {in_flight}");
        header(&mut out, "farsight_workers", "gauge", "Worker threads.");
        let _ = writeln!(out, "farsight_workers {workers}");
        header(
            &mut out,
            "farsight_stage_duration_seconds",
            "histogram",
            "Time per pipeline stage (queue = wait for a worker).",
        );
        self.queue_wait.render(
            &mut out,
            "farsight_stage_duration_seconds",
            "stage=\"queue\"",
        );
        for (histogram, (stage, _)) in self.stages.iter().zip(Timings::default().stages()) {
            histogram.render(
                &mut out,
                "farsight_stage_duration_seconds",
                &format!("stage=\"{stage}\""),
            );
        }
        header(
            &mut out,
            "farsight_request_duration_seconds",
            "histogram",
            "Time from a frame's arrival to its answer, by transport.",
        );
        for t in Transport::ALL {
            self.requests[t.index()].render(
                &mut out,
                "farsight_request_duration_seconds",
                &format!("transport=\"{}\"", t.as_str()),
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_cumulative() {
        let h = Histogram::default();
        for s in [0.0004, 0.003, 0.003, 20.0] {
            h.observe(s);
        }
        let mut out = String::new();
        h.render(&mut out, "x", "a=\"b\"");
        assert!(out.contains("x_bucket{a=\"b\",le=\"0.0005\"} 1\n"), "{out}");
        assert!(out.contains("x_bucket{a=\"b\",le=\"0.005\"} 3\n"), "{out}");
        assert!(out.contains("x_bucket{a=\"b\",le=\"10\"} 3\n"), "{out}");
        assert!(out.contains("x_bucket{a=\"b\",le=\"+Inf\"} 4\n"), "{out}");
        assert!(out.contains("x_count{a=\"b\"} 4\n"), "{out}");
    }

    #[test]
    fn render_names_errors_by_code_and_the_queue_depth() {
        let m = Metrics::default();
        m.error(Transport::Http, ErrorCode::PayloadTooLarge);
        m.dropped(DropReason::Superseded);
        let text = m.render(3, 1, 2);
        assert!(
            text.contains(
                "farsight_errors_total{transport=\"http\",code=\"payload_too_large\"} 1\n"
            )
        );
        assert!(text.contains("farsight_dropped_frames_total{reason=\"superseded\"} 1\n"));
        assert!(text.contains("farsight_queue_depth 3\n"));
        assert!(text.contains("farsight_stage_duration_seconds_count{stage=\"svm_train\"} 0\n"));
    }
}

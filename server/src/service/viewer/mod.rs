//! The teleoperator's live view: `GET /` (the page, [`page`]) and its push channel of
//! compact updates (`GET /v1/viewer/stream`, Server-Sent Events, [`stream`]).
//!
//! **Where results come from.** The [`Viewer`] is a [`Tap`] of the worker pool, so it
//! sees every processed frame whichever way it came (HTTP, Zenoh pub/sub, Zenoh
//! queries). On the worker thread it only updates the vehicle's counters (frames, frame
//! rate, skipped and degenerate frames) under one short lock, and — only when somebody
//! watches that vehicle — copies the mask and figures into the vehicle's pending slot.
//!
//! **Off the pipeline.** One render thread (`farsight-viewer`) takes the pending slots,
//! decodes the left image, tints the mask over it, encodes a JPEG (`viewer_jpeg_quality`)
//! and the cost grid's map (PNG), and publishes one JSON update per vehicle on a
//! `tokio::sync::watch` channel. A slot holds the latest frame only: frames that arrive
//! while the thread is busy replace it (skipped, counted in `updates_skipped`).
//!
//! **The last result at once.** The viewer keeps the latest frame and result of the
//! [`MAX_KEPT_LATEST`] vehicles seen most recently (the frame shared, not copied; its
//! mask and cost grid copied), so that a stream opened for one of them starts with that
//! result, drawn by the render thread, instead of waiting for the vehicle's next frame.
//! A stream opened for a vehicle somebody already watches starts with the update the
//! others were shown last.
//!
//! **Architecture Invariant: the viewer never blocks the pipeline.** With nobody
//! watching, a frame costs the lock, a few counters and a copy of its mask and cost grid
//! (memory copies, no decoding; none with `viewer_max = 0`); with viewers, one copy more.
//! Nothing waits on a viewer: each stream holds only the latest update of its vehicle (a
//! watch channel, no queue), so a slow viewer skips updates and at most one update is in
//! flight per viewer. At most `viewer_max` streams are open (503 beyond).

pub mod page;
pub mod stream;

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Instant;

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use farsight_proto::{Degenerate, Frame, FrameResult, Status};
use serde::Serialize;
use tokio::sync::watch;

use super::workers::Tap;
use farsight_core::render::{self, Figures};

/// Most vehicles listed (the most recently seen are kept): names are the clients' choice.
pub const MAX_LISTED_VEHICLES: usize = 256;

/// Most vehicles whose latest frame and result are kept for a stream to start with (the
/// most recently seen): each holds a frame in memory.
pub const MAX_KEPT_LATEST: usize = 16;

/// What the viewer may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ViewerConfig {
    /// Most streams open at once.
    pub viewer_max: usize,
    /// JPEG quality of overlays, 1..=100.
    pub jpeg_quality: u8,
    /// Largest image decoded for an overlay, pixels.
    pub max_pixels: u64,
}

/// A vehicle's counters since the server started (or since it was last listed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VehicleStats {
    /// Frames processed.
    pub frames: u64,
    /// Results per second, smoothed over about the last five frames.
    pub frame_rate_hz: f64,
    /// Frames dropped unprocessed (latest-wins over Zenoh pub/sub), summed.
    pub skipped_frames: u64,
    /// Degenerate results.
    pub degenerate_frames: u64,
    /// The last degenerate result's sequence number and reason.
    pub last_degenerate: Option<(u64, Degenerate)>,
    /// The latest result's sequence number.
    pub seq: u64,
    /// The latest result's status.
    pub status: Status,
    /// The latest result's support vectors.
    pub support_vectors: u32,
    /// Updates not drawn because a newer frame came first (the viewer skips).
    pub updates_skipped: u64,
}

struct Seen {
    stats: VehicleStats,
    last: Instant,
    /// Smoothed seconds between results.
    interval_s: Option<f64>,
}

impl Seen {
    fn new(result: &FrameResult, now: Instant) -> Self {
        Seen {
            stats: VehicleStats {
                frames: 0,
                frame_rate_hz: 0.0,
                skipped_frames: 0,
                degenerate_frames: 0,
                last_degenerate: None,
                seq: result.seq,
                status: result.status,
                support_vectors: result.support_vectors,
                updates_skipped: 0,
            },
            last: now,
            interval_s: None,
        }
    }

    fn update(&mut self, result: &FrameResult, now: Instant) {
        let stats = &mut self.stats;
        if stats.frames > 0 {
            let dt = now.duration_since(self.last).as_secs_f64();
            let smoothed = self.interval_s.map_or(dt, |s| 0.8 * s + 0.2 * dt);
            self.interval_s = Some(smoothed);
            stats.frame_rate_hz = if smoothed > 0.0 { 1.0 / smoothed } else { 0.0 };
        }
        self.last = now;
        stats.frames += 1;
        stats.skipped_frames += u64::from(result.skipped_frames);
        stats.seq = result.seq;
        stats.status = result.status;
        stats.support_vectors = result.support_vectors;
        if let Some(degenerate) = &result.degenerate {
            stats.degenerate_frames += 1;
            stats.last_degenerate = Some((result.seq, degenerate.clone()));
        }
    }
}

/// A frame waiting for the render thread, or kept as a vehicle's latest.
#[derive(Clone)]
struct Pending {
    frame: Arc<Frame>,
    mask: Vec<u8>,
    costmap: Option<farsight_proto::Costmap>,
    figures: Figures,
    stats: VehicleStats,
}

/// The streams of one vehicle.
struct Watched {
    updates: watch::Sender<Option<Arc<str>>>,
    viewers: usize,
}

#[derive(Default)]
struct Inner {
    seen: HashMap<String, Seen>,
    watched: HashMap<String, Watched>,
    /// At most one frame per watched vehicle, oldest first.
    pending: Vec<(String, Pending)>,
    /// The latest frame of the [`MAX_KEPT_LATEST`] vehicles seen most recently, oldest
    /// first.
    kept: Vec<(String, Pending)>,
    closed: bool,
}

/// The shared core: the tap side (workers) and the stream side (HTTP).
struct Hub {
    config: ViewerConfig,
    /// Streams open, read without the lock by the workers' check.
    viewers: AtomicUsize,
    inner: Mutex<Inner>,
    work: Condvar,
}

impl Hub {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // Nothing panics while holding the lock; the state stays consistent.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Tap for Hub {
    fn processed(&self, frame: &Arc<Frame>, result: &FrameResult) {
        let now = Instant::now();
        let mut inner = self.lock();
        let inner = &mut *inner;
        if !inner.seen.contains_key(&result.vehicle) && inner.seen.len() >= MAX_LISTED_VEHICLES {
            // Forget the vehicle seen longest ago.
            if let Some(oldest) = inner
                .seen
                .iter()
                .min_by_key(|(_, s)| s.last)
                .map(|(v, _)| v.clone())
            {
                inner.seen.remove(&oldest);
            }
        }
        let seen = inner
            .seen
            .entry(result.vehicle.clone())
            .or_insert_with(|| Seen::new(result, now));
        seen.update(result, now);
        if self.config.viewer_max == 0 {
            // The page's data is off: no stream will ever start with this frame.
            return;
        }
        let pending = Pending {
            frame: Arc::clone(frame),
            mask: result.mask.clone(),
            costmap: result.costmap.clone(),
            figures: Figures::of(result, frame.timestamp_ns),
            stats: seen.stats.clone(),
        };
        inner.kept.retain(|(v, _)| *v != result.vehicle);
        if inner.kept.len() >= MAX_KEPT_LATEST {
            inner.kept.remove(0);
        }
        // The check that takes an unwatched vehicle's frame no further.
        if self.viewers.load(Ordering::Relaxed) == 0 || !inner.watched.contains_key(&result.vehicle)
        {
            inner.kept.push((result.vehicle.clone(), pending));
            return;
        }
        inner.kept.push((result.vehicle.clone(), pending.clone()));
        match inner.pending.iter_mut().find(|(v, _)| *v == result.vehicle) {
            Some((_, older)) => {
                *older = pending;
                seen.stats.updates_skipped += 1;
            }
            None => inner.pending.push((result.vehicle.clone(), pending)),
        }
        self.work.notify_one();
    }
}

/// One compact update, as pushed to the page (JSON): the figures, the vehicle's
/// counters, the overlay JPEG and the cost grid's PNG map (base64).
#[derive(Debug, Serialize)]
struct Update<'a> {
    #[serde(flatten)]
    figures: &'a Figures,
    stats: &'a VehicleStats,
    overlay_jpeg_base64: Option<String>,
    costmap_png_base64: Option<String>,
    costmap: Option<GridInfo<'a>>,
}

/// What the page says about the cost grid beside its picture.
#[derive(Debug, Serialize)]
struct GridInfo<'a> {
    frame_id: &'a str,
    width: u32,
    height: u32,
    resolution_m: f64,
    origin_x_m: f64,
    origin_y_m: f64,
}

fn render_update(config: &ViewerConfig, pending: &Pending) -> String {
    let overlay = render::overlay(
        &pending.frame,
        &pending.mask,
        config.jpeg_quality,
        config.max_pixels,
    )
    .map(|o| BASE64.encode(o.jpeg));
    let update = Update {
        figures: &pending.figures,
        stats: &pending.stats,
        overlay_jpeg_base64: overlay.ok(),
        costmap_png_base64: pending
            .costmap
            .as_ref()
            .map(|grid| BASE64.encode(render::costmap_png(grid))),
        costmap: pending.costmap.as_ref().map(|grid| GridInfo {
            frame_id: &grid.frame_id,
            width: grid.width,
            height: grid.height,
            resolution_m: grid.resolution_m,
            origin_x_m: grid.origin_x_m,
            origin_y_m: grid.origin_y_m,
        }),
    };
    serde_json::to_string(&update).expect("an update is JSON")
}

fn render_loop(hub: &Hub) {
    loop {
        let (vehicle, pending) = {
            let mut inner = hub.lock();
            loop {
                if inner.closed {
                    return;
                }
                if !inner.pending.is_empty() {
                    break inner.pending.remove(0);
                }
                inner = hub.work.wait(inner).unwrap_or_else(|e| e.into_inner());
            }
        };
        let update: Arc<str> = render_update(&hub.config, &pending).into();
        if let Some(watched) = hub.lock().watched.get(&vehicle) {
            watched.updates.send_replace(Some(update));
        }
    }
}

/// Why a stream was not opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WatchRefused {
    /// `viewer_max` streams are open.
    #[error("the viewer limit of {0} streams is reached")]
    Full(usize),
}

/// An open stream: the latest update of its vehicle; closing it (drop) lets the
/// workers stop preparing updates once nobody else watches.
pub struct Watch {
    hub: Arc<Hub>,
    vehicle: String,
    /// The vehicle's latest update (`None` before the first).
    pub updates: watch::Receiver<Option<Arc<str>>>,
}

impl std::fmt::Debug for Watch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Watch")
            .field("vehicle", &self.vehicle)
            .finish_non_exhaustive()
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        let mut inner = self.hub.lock();
        if let Some(watched) = inner.watched.get_mut(&self.vehicle) {
            watched.viewers -= 1;
            if watched.viewers == 0 {
                inner.watched.remove(&self.vehicle);
                inner.pending.retain(|(v, _)| *v != self.vehicle);
            }
        }
        self.hub.viewers.fetch_sub(1, Ordering::Relaxed);
    }
}

/// A vehicle in the list.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VehicleEntry {
    /// Vehicle id.
    pub vehicle: String,
    /// Its counters.
    #[serde(flatten)]
    pub stats: VehicleStats,
    /// Seconds since its latest result.
    pub age_s: f64,
}

/// The live viewer: a [`Tap`] for the worker pool and the source of the page's streams.
pub struct Viewer {
    hub: Arc<Hub>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl std::fmt::Debug for Viewer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Viewer")
            .field("config", &self.hub.config)
            .field("viewers", &self.viewers())
            .finish_non_exhaustive()
    }
}

impl Viewer {
    /// Starts the render thread.
    pub fn start(config: ViewerConfig) -> std::io::Result<Viewer> {
        let hub = Arc::new(Hub {
            config,
            viewers: AtomicUsize::new(0),
            inner: Mutex::new(Inner::default()),
            work: Condvar::new(),
        });
        let thread = {
            let hub = Arc::clone(&hub);
            std::thread::Builder::new()
                .name("farsight-viewer".into())
                .spawn(move || render_loop(&hub))?
        };
        Ok(Viewer {
            hub,
            thread: Mutex::new(Some(thread)),
        })
    }

    /// The tap to give the worker pool.
    pub fn tap(&self) -> Arc<dyn Tap> {
        Arc::clone(&self.hub) as Arc<dyn Tap>
    }

    /// The stream side, for the HTTP handlers.
    pub fn streams(&self) -> Streams {
        Streams {
            hub: Arc::clone(&self.hub),
        }
    }

    /// The limits.
    pub fn config(&self) -> ViewerConfig {
        self.hub.config
    }

    /// Streams open now.
    pub fn viewers(&self) -> usize {
        self.streams().viewers()
    }

    /// Opens a stream of `vehicle`'s updates (the name is checked by the caller), or
    /// refuses when `viewer_max` are open.
    pub fn watch(&self, vehicle: &str) -> Result<Watch, WatchRefused> {
        self.streams().watch(vehicle)
    }

    /// The vehicles seen, by name.
    pub fn vehicles(&self) -> Vec<VehicleEntry> {
        self.streams().vehicles()
    }

    /// Stops the render thread and ends every stream (the graceful shutdown calls it
    /// before it waits for HTTP connections to close).
    pub fn close(&self) {
        {
            let mut inner = self.hub.lock();
            inner.closed = true;
            // Dropping the senders ends the streams.
            inner.watched.clear();
            inner.pending.clear();
            inner.kept.clear();
        }
        self.hub.work.notify_all();
        let thread = self.thread.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(thread) = thread {
            // The render loop does not panic; nothing to report.
            let _ = thread.join();
        }
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.close();
    }
}

/// The viewer's stream side (a cheap handle; the HTTP handlers of [`stream`] take it out
/// of the router's state): its limits, the vehicles seen and new streams.
#[derive(Clone)]
pub struct Streams {
    hub: Arc<Hub>,
}

impl std::fmt::Debug for Streams {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Streams")
            .field("config", &self.hub.config)
            .finish_non_exhaustive()
    }
}

impl Streams {
    /// The limits.
    pub fn config(&self) -> ViewerConfig {
        self.hub.config
    }

    /// Streams open now.
    pub fn viewers(&self) -> usize {
        self.hub.viewers.load(Ordering::Relaxed)
    }

    /// Opens a stream of `vehicle`'s updates (the name is checked by the caller), or
    /// refuses when `viewer_max` are open.
    pub fn watch(&self, vehicle: &str) -> Result<Watch, WatchRefused> {
        let max = self.hub.config.viewer_max;
        let mut inner = self.hub.lock();
        // Counted under the lock, so that two streams cannot both take the last place.
        if self.hub.viewers.load(Ordering::Relaxed) >= max {
            return Err(WatchRefused::Full(max));
        }
        self.hub.viewers.fetch_add(1, Ordering::Relaxed);
        let inner = &mut *inner;
        let watched = inner
            .watched
            .entry(vehicle.to_owned())
            .or_insert_with(|| Watched {
                updates: watch::Sender::new(None),
                viewers: 0,
            });
        watched.viewers += 1;
        let mut updates = watched.updates.subscribe();
        if updates.borrow().is_some() {
            // Somebody watches already: start with what they were shown last.
            updates.mark_changed();
        } else if !inner.pending.iter().any(|(v, _)| v == vehicle)
            && let Some((_, latest)) = inner.kept.iter().find(|(v, _)| v == vehicle)
        {
            // The vehicle's latest result, drawn first.
            inner.pending.push((vehicle.to_owned(), latest.clone()));
            self.hub.work.notify_one();
        }
        Ok(Watch {
            hub: Arc::clone(&self.hub),
            vehicle: vehicle.to_owned(),
            updates,
        })
    }

    /// The vehicles seen, by name.
    pub fn vehicles(&self) -> Vec<VehicleEntry> {
        let now = Instant::now();
        let inner = self.hub.lock();
        let mut list: Vec<VehicleEntry> = inner
            .seen
            .iter()
            .map(|(vehicle, seen)| VehicleEntry {
                vehicle: vehicle.clone(),
                stats: seen.stats.clone(),
                age_s: now.duration_since(seen.last).as_secs_f64(),
            })
            .collect();
        list.sort_by(|a, b| a.vehicle.cmp(&b.vehicle));
        list
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::service::workers::tests::{echo, tiny_frame};

    fn viewer(viewer_max: usize) -> Viewer {
        Viewer::start(ViewerConfig {
            viewer_max,
            jpeg_quality: 80,
            max_pixels: 1 << 20,
        })
        .unwrap()
    }

    fn processed(viewer: &Viewer, vehicle: &str, seq: u64) {
        let frame = Arc::new(tiny_frame(vehicle, seq));
        viewer.tap().processed(&frame, &echo(&frame));
    }

    #[test]
    fn unwatched_frames_are_counted_and_not_drawn() {
        let viewer = viewer(2);
        for seq in 1..=3 {
            processed(&viewer, "ugv", seq);
        }
        assert!(viewer.hub.lock().pending.is_empty());
        let list = viewer.vehicles();
        assert_eq!(list.len(), 1);
        assert_eq!((list[0].stats.frames, list[0].stats.seq), (3, 3));
        assert!(list[0].stats.frame_rate_hz > 0.0);
    }

    #[test]
    fn a_watched_vehicle_gets_its_latest_update_and_the_limit_holds() {
        let viewer = viewer(2);
        let mut watch = viewer.watch("ugv").unwrap();
        let _other = viewer.watch("other").unwrap();
        assert_eq!(viewer.watch("third").unwrap_err(), WatchRefused::Full(2));
        processed(&viewer, "ugv", 7);
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        let update = runtime.block_on(async {
            tokio::time::timeout(Duration::from_secs(10), watch.updates.changed())
                .await
                .unwrap()
                .unwrap();
            watch.updates.borrow_and_update().clone().unwrap()
        });
        let json: serde_json::Value = serde_json::from_str(&update).unwrap();
        assert_eq!(
            (json["vehicle"].as_str(), json["seq"].as_u64()),
            (Some("ugv"), Some(7))
        );
        assert!(
            json["overlay_jpeg_base64"]
                .as_str()
                .is_some_and(|s| !s.is_empty())
        );
        assert_eq!(json["stats"]["frames"], 1);
        drop(watch);
        assert_eq!(viewer.viewers(), 1);
        assert!(
            viewer.watch("third").is_ok(),
            "a closed stream frees its place"
        );
        assert!(!viewer.hub.lock().watched.contains_key("ugv"));
    }

    /// The next update of `watch` (waiting at most 10 s), as JSON.
    fn next_update(watch: &mut Watch) -> serde_json::Value {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        let update = runtime.block_on(async {
            tokio::time::timeout(Duration::from_secs(10), watch.updates.changed())
                .await
                .expect("an update within 10 s")
                .unwrap();
            watch.updates.borrow_and_update().clone().unwrap()
        });
        serde_json::from_str(&update).unwrap()
    }

    #[test]
    fn a_stream_starts_with_the_latest_result_kept() {
        let viewer = viewer(3);
        processed(&viewer, "ugv", 4);
        processed(&viewer, "ugv", 5);
        // Nobody watched: nothing was drawn, the latest frame was kept.
        assert!(viewer.hub.lock().pending.is_empty());
        let mut first = viewer.watch("ugv").unwrap();
        let update = next_update(&mut first);
        assert_eq!(
            (update["seq"].as_u64(), update["stats"]["frames"].as_u64()),
            (Some(5), Some(2))
        );
        assert!(
            update["overlay_jpeg_base64"]
                .as_str()
                .is_some_and(|s| !s.is_empty())
        );
        // A second stream of the same vehicle starts with what the first was shown.
        let mut second = viewer.watch("ugv").unwrap();
        assert_eq!(next_update(&mut second)["seq"], 5);
        // A vehicle never seen has nothing to start with.
        let never = viewer.watch("never").unwrap();
        assert!(never.updates.borrow().is_none());
        assert!(!never.updates.has_changed().unwrap());
    }

    #[test]
    fn latest_results_are_kept_for_the_vehicles_seen_last_only() {
        let off = viewer(0);
        let viewer = viewer(1);
        for i in 0..=MAX_KEPT_LATEST {
            processed(&viewer, &format!("v{i}"), 1);
        }
        processed(&viewer, "v1", 2);
        let inner = viewer.hub.lock();
        let kept: Vec<&str> = inner.kept.iter().map(|(v, _)| v.as_str()).collect();
        assert_eq!(kept.len(), MAX_KEPT_LATEST);
        assert!(!kept.contains(&"v0"), "the vehicle seen longest ago goes");
        assert_eq!(kept.last(), Some(&"v1"));
        assert_eq!(inner.kept.last().unwrap().1.stats.seq, 2);
        drop(inner);
        processed(&off, "ugv", 1);
        assert!(
            off.hub.lock().kept.is_empty(),
            "viewer_max = 0 keeps nothing"
        );
        assert_eq!(off.vehicles().len(), 1, "but still counts");
    }

    #[test]
    fn listed_vehicles_stay_bounded() {
        let viewer = viewer(1);
        for i in 0..MAX_LISTED_VEHICLES + 50 {
            processed(&viewer, &format!("v{i}"), 1);
        }
        let list = viewer.vehicles();
        assert_eq!(list.len(), MAX_LISTED_VEHICLES);
        assert!(
            list.iter()
                .any(|v| v.vehicle == format!("v{}", MAX_LISTED_VEHICLES + 49))
        );
    }
}

//! The worker pool: N threads off the async runtime, one bounded queue.
//!
//! - [`WorkerPool::submit`] (HTTP, Zenoh queries) queues a frame or refuses it at once
//!   with [`Refused::QueueFull`]; an accepted frame is always answered.
//! - [`WorkerPool::submit_latest`] (Zenoh pub/sub) keeps at most one queued frame per
//!   vehicle: a newer frame replaces the older one in place (the older one's receiver
//!   sees its sender dropped), and the number of frames skipped so far is written into
//!   the next result's `skipped_frames` (kept for at most [`MAX_SKIPPED_VEHICLES`]
//!   vehicles, since clients choose the names).
//! - A panic while processing a frame is caught, answered as [`ProcessError::Panicked`]
//!   for that frame alone, and the worker goes on with a fresh processor.
//! - Every frame processed without error is shown to the pool's [`Tap`]s (the live
//!   viewer, a recording) on the worker thread, before it is answered; a tap that has
//!   nothing to do must return at once (the viewer's "is anyone watching?" check).
//! - A frame whose requester stopped waiting (its request timed out) is skipped if still
//!   queued, and stopped at its next stage boundary if running: the processor is handed
//!   an `abandoned` check ([`Pipeline::run_with_memory`]), so the worker is soon free.
//! - [`WorkerPool::shutdown`] refuses new frames, lets the workers finish every queued and
//!   in-flight frame, and joins them. Dropping the pool only closes it: the workers finish
//!   on their own, and nothing blocks the thread (an async runtime's) that drops it.
//!
//! The pool knows nothing of the algorithm: it runs whatever [`ProcessorFactory`] makes,
//! the real [`Pipeline`] in service ([`pipeline_factory`]), slow
//! or panicking fakes in tests.

use std::collections::{HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Instant;

use farsight_proto::{Frame, FrameResult, Params};
use tokio::sync::oneshot;

use super::metrics::{DropReason, Metrics};
use farsight_core::model_bank::{ModelBank, run_remembering};
use farsight_core::pipeline::{FrameError, FrameLimits, Pipeline};

/// One worker's frame processor (it may keep scratch state across frames): a frame, its
/// base parameters, the service's model memory and a check of whether anyone still waits
/// for the answer (to ask between stages) in, a result out.
pub type Processor = Box<
    dyn FnMut(&Frame, &Params, &ModelBank, &dyn Fn() -> bool) -> Result<FrameResult, FrameError>
        + Send,
>;

/// Makes a [`Processor`] per worker, and a fresh one after a panic.
pub type ProcessorFactory = Arc<dyn Fn() -> Processor + Send + Sync>;

/// Something shown every processed frame, on the worker thread that processed it: the
/// live viewer ([`super::viewer`]) and MCAP recordings ([`farsight_record`]).
///
/// It must not hold the worker up when it has nothing to do; heavy work (decoding,
/// drawing, encoding) belongs on a thread of its own.
pub trait Tap: Send + Sync {
    /// `frame` was processed into `result` (with `skipped_frames` filled in).
    fn processed(&self, frame: &Arc<Frame>, result: &FrameResult);
}

/// The recorder's tap: every processed frame goes to the recording's queue.
impl Tap for farsight_record::RecordHandle {
    fn processed(&self, frame: &Arc<Frame>, result: &FrameResult) {
        self.record(Arc::clone(frame), result.clone());
    }
}

/// The factory of the real learning cycle: one [`Pipeline`] per worker, refusing frames
/// over `limits`, with the service's model memory.
pub fn pipeline_factory(limits: FrameLimits) -> ProcessorFactory {
    Arc::new(move || -> Processor {
        let mut pipeline = Pipeline::with_limits(limits);
        Box::new(
            move |frame: &Frame,
                  params: &Params,
                  memory: &ModelBank,
                  abandoned: &dyn Fn() -> bool| {
                run_remembering(&mut pipeline, memory, frame, params, abandoned)
            },
        )
    })
}

/// Why a queued frame produced no result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProcessError {
    /// The pipeline refused the frame.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// The pipeline panicked on this frame.
    #[error("internal error while processing the frame: {0}")]
    Panicked(String),
}

/// A processed frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Processed {
    /// The pipeline's result (with `skipped_frames` filled in for pub/sub frames).
    pub result: FrameResult,
    /// Seconds the frame waited in the queue.
    pub queue_seconds: f64,
}

/// What a worker answers for a frame.
pub type Outcome = Result<Processed, ProcessError>;

/// Why a frame was not queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// The queue holds `capacity` frames already.
    #[error("the frame queue is full")]
    QueueFull,
    /// The pool is shutting down.
    #[error("the service is shutting down")]
    ShuttingDown,
}

struct Job {
    frame: Frame,
    /// `Some(vehicle)` for latest-wins (pub/sub) frames.
    latest_of: Option<String>,
    reply: oneshot::Sender<Outcome>,
    enqueued: Instant,
}

/// Most vehicles whose skipped-frame counts are kept: vehicle names are the clients'
/// choice, so past this a new vehicle's drops are counted in the metrics only (its next
/// result reports `skipped_frames = 0`).
pub const MAX_SKIPPED_VEHICLES: usize = 4096;

#[derive(Default)]
struct State {
    queue: VecDeque<Job>,
    /// Pub/sub frames dropped per vehicle since its last result was taken up.
    skipped: HashMap<String, u32>,
    in_flight: usize,
    closed: bool,
}

impl State {
    /// One more frame of `vehicle` skipped, within [`MAX_SKIPPED_VEHICLES`] vehicles.
    fn count_skipped(&mut self, vehicle: String) {
        let vehicles = self.skipped.len();
        match self.skipped.entry(vehicle) {
            std::collections::hash_map::Entry::Occupied(mut n) => *n.get_mut() += 1,
            std::collections::hash_map::Entry::Vacant(slot) if vehicles < MAX_SKIPPED_VEHICLES => {
                slot.insert(1);
            }
            std::collections::hash_map::Entry::Vacant(_) => {}
        }
    }
}

struct Shared {
    state: Mutex<State>,
    work: Condvar,
    capacity: usize,
    params: Params,
    memory: Arc<ModelBank>,
    metrics: Arc<Metrics>,
    taps: Vec<Arc<dyn Tap>>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A worker never panics while holding the lock (frames run outside it), so a
        // poisoned lock still guards consistent state.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// N worker threads and their bounded queue.
pub struct WorkerPool {
    shared: Arc<Shared>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    workers: usize,
}

impl std::fmt::Debug for WorkerPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPool")
            .field("workers", &self.workers)
            .field("capacity", &self.shared.capacity)
            .finish_non_exhaustive()
    }
}

impl WorkerPool {
    /// Starts `workers` threads (at least one) running processors from `factory` with
    /// `params` as every frame's base parameters and `memory` as the model memory; at
    /// most `capacity` (at least one) frames wait.
    pub fn new(
        workers: usize,
        capacity: usize,
        params: Params,
        memory: Arc<ModelBank>,
        factory: ProcessorFactory,
        metrics: Arc<Metrics>,
    ) -> std::io::Result<Self> {
        Self::with_taps(
            workers,
            capacity,
            params,
            memory,
            factory,
            metrics,
            Vec::new(),
        )
    }

    /// [`Self::new`], every processed frame shown to `taps`.
    pub fn with_taps(
        workers: usize,
        capacity: usize,
        params: Params,
        memory: Arc<ModelBank>,
        factory: ProcessorFactory,
        metrics: Arc<Metrics>,
        taps: Vec<Arc<dyn Tap>>,
    ) -> std::io::Result<Self> {
        let workers = workers.max(1);
        let shared = Arc::new(Shared {
            state: Mutex::new(State::default()),
            work: Condvar::new(),
            capacity: capacity.max(1),
            params,
            memory,
            metrics,
            taps,
        });
        let threads = (0..workers)
            .map(|i| {
                let shared = Arc::clone(&shared);
                let factory = Arc::clone(&factory);
                std::thread::Builder::new()
                    .name(format!("farsight-worker-{i}"))
                    .spawn(move || work(&shared, &factory))
            })
            .collect::<std::io::Result<Vec<_>>>()?;
        Ok(WorkerPool {
            shared,
            threads: Mutex::new(threads),
            workers,
        })
    }

    /// Number of worker threads.
    pub fn workers(&self) -> usize {
        self.workers
    }

    /// Queue capacity.
    pub fn capacity(&self) -> usize {
        self.shared.capacity
    }

    /// Frames waiting for a worker.
    pub fn queue_depth(&self) -> usize {
        self.shared.lock().queue.len()
    }

    /// Frames being processed now.
    pub fn in_flight(&self) -> usize {
        self.shared.lock().in_flight
    }

    /// False once shutdown has begun.
    pub fn is_accepting(&self) -> bool {
        !self.shared.lock().closed
    }

    /// Queues `frame`, or refuses it at once when the queue is full.
    pub fn submit(&self, frame: Frame) -> Result<oneshot::Receiver<Outcome>, Refused> {
        let mut state = self.shared.lock();
        if state.closed {
            return Err(Refused::ShuttingDown);
        }
        if state.queue.len() >= self.shared.capacity {
            return Err(Refused::QueueFull);
        }
        let (reply, receiver) = oneshot::channel();
        state.queue.push_back(Job {
            frame,
            latest_of: None,
            reply,
            enqueued: Instant::now(),
        });
        drop(state);
        self.shared.work.notify_one();
        Ok(receiver)
    }

    /// Queues `frame` latest-wins for its vehicle: an older queued frame of the same
    /// vehicle is replaced (its receiver closes) and counted as skipped. When the queue is
    /// full and holds no frame of this vehicle, `frame` itself is dropped and counted.
    pub fn submit_latest(&self, frame: Frame) -> Result<oneshot::Receiver<Outcome>, Refused> {
        let mut state = self.shared.lock();
        if state.closed {
            return Err(Refused::ShuttingDown);
        }
        let vehicle = frame.vehicle.clone();
        let (reply, receiver) = oneshot::channel();
        let job = Job {
            frame,
            latest_of: Some(vehicle.clone()),
            reply,
            enqueued: Instant::now(),
        };
        let older = state
            .queue
            .iter_mut()
            .find(|queued| queued.latest_of.as_deref() == Some(vehicle.as_str()));
        if let Some(older) = older {
            // Keeps the older frame's place in the queue, so a busy vehicle is not
            // starved by quieter ones.
            let enqueued = older.enqueued;
            *older = Job { enqueued, ..job };
            state.count_skipped(vehicle);
            drop(state);
            self.shared.metrics.dropped(DropReason::Superseded);
            return Ok(receiver);
        }
        if state.queue.len() >= self.shared.capacity {
            state.count_skipped(vehicle);
            drop(state);
            self.shared.metrics.dropped(DropReason::QueueFull);
            return Err(Refused::QueueFull);
        }
        state.queue.push_back(job);
        drop(state);
        self.shared.work.notify_one();
        Ok(receiver)
    }

    /// Refuses new frames, waits until every queued and in-flight frame is answered,
    /// and joins the workers. Blocking: call it from a blocking context.
    pub fn shutdown(&self) {
        self.shared.lock().closed = true;
        self.shared.work.notify_all();
        let threads = std::mem::take(&mut *self.threads.lock().unwrap_or_else(|e| e.into_inner()));
        for thread in threads {
            // Workers catch frame panics, so a join error cannot carry one; nothing to do.
            let _ = thread.join();
        }
    }
}

impl Drop for WorkerPool {
    /// Closes the pool without waiting: the workers answer what is queued and end.
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.work.notify_all();
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic with a non-text payload".to_owned()
    }
}

fn work(shared: &Shared, factory: &ProcessorFactory) {
    let mut processor = factory();
    loop {
        let (job, skipped) = {
            let mut state = shared.lock();
            let job = loop {
                if let Some(job) = state.queue.pop_front() {
                    break job;
                }
                if state.closed {
                    return;
                }
                state = shared.work.wait(state).unwrap_or_else(|e| e.into_inner());
            };
            if job.reply.is_closed() {
                // Nobody waits for this answer any more (the request timed out).
                continue;
            }
            state.in_flight += 1;
            let skipped = job
                .latest_of
                .as_ref()
                .and_then(|v| state.skipped.remove(v))
                .unwrap_or(0);
            (job, skipped)
        };
        let queue_seconds = job.enqueued.elapsed().as_secs_f64();
        let abandoned = || job.reply.is_closed();
        let outcome = match catch_unwind(AssertUnwindSafe(|| {
            processor(&job.frame, &shared.params, &shared.memory, &abandoned)
        })) {
            Ok(Ok(mut result)) => {
                result.skipped_frames = skipped;
                if !shared.taps.is_empty() {
                    let frame = Arc::new(job.frame);
                    for tap in &shared.taps {
                        tap.processed(&frame, &result);
                    }
                }
                Ok(Processed {
                    result,
                    queue_seconds,
                })
            }
            Ok(Err(e @ FrameError::Abandoned { .. })) => {
                shared.metrics.dropped(DropReason::Abandoned);
                Err(ProcessError::Frame(e))
            }
            Ok(Err(e)) => Err(ProcessError::Frame(e)),
            Err(payload) => {
                shared.metrics.panicked();
                // The processor's scratch state may be half-written: start afresh.
                processor = factory();
                Err(ProcessError::Panicked(panic_message(payload.as_ref())))
            }
        };
        // The receiver may be gone (timed out); the answer is then dropped.
        let _ = job.reply.send(outcome);
        shared.lock().in_flight -= 1;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    use farsight_proto::{Camera, FrameImages, ImageData, LabelCounts, Status, Timings};

    use super::*;

    /// A frame with a 1x1 grey image and `seq`.
    pub(crate) fn tiny_frame(vehicle: &str, seq: u64) -> Frame {
        let pixel = ImageData::Gray8 {
            width: 1,
            height: 1,
            data: vec![0],
        };
        Frame {
            vehicle: vehicle.into(),
            seq,
            timestamp_ns: 0,
            camera: Camera::new(500.0, 0.1),
            images: FrameImages::Disparity {
                image: pixel.clone(),
                disparity: farsight_proto::pixels::disparity_f32_le(1, 1, &[1.0]),
            },
            overrides: Default::default(),
        }
    }

    /// An empty ok result for `frame`.
    pub(crate) fn echo(frame: &Frame) -> FrameResult {
        FrameResult {
            vehicle: frame.vehicle.clone(),
            seq: frame.seq,
            status: Status::Ok,
            degenerate: None,
            width: 1,
            height: 1,
            patch_size: 10,
            patches_x: 1,
            patches_y: 1,
            mask: vec![0],
            decision_values: vec![-1.0],
            support_vectors: 1,
            feature_names: vec![],
            feature_weights: vec![],
            ground_plane: None,
            frame_plane: None,
            label_counts: LabelCounts::default(),
            timings_ms: Timings::default(),
            skipped_frames: 0,
            costmap: None,
            model_source: None,
            memory_models: Vec::new(),
            own_weight: None,
        }
    }

    /// How long a test waits for anything before it fails: long, so that a busy machine
    /// never fails a test, which only waits this long when what it names is broken.
    const DEADLINE: Duration = Duration::from_secs(60);

    /// A fake processor held by a gate: each frame it takes is announced on `started` and
    /// then waits for [`Gate::release`]. It panics on `seq == 666` and echoes the frame.
    struct Gate {
        started: Mutex<std::sync::mpsc::Receiver<u64>>,
        permits: Arc<(Mutex<usize>, Condvar)>,
    }

    impl Gate {
        /// The gate and the factory of processors behind it.
        fn new() -> (Gate, ProcessorFactory) {
            let (tell, started) = std::sync::mpsc::channel();
            let tell = Mutex::new(tell);
            let permits = Arc::new((Mutex::new(0), Condvar::new()));
            let held = Arc::clone(&permits);
            let factory: ProcessorFactory = Arc::new(move || -> Processor {
                let tell = tell.lock().unwrap().clone();
                let held = Arc::clone(&held);
                Box::new(
                    move |frame: &Frame, _: &Params, _: &ModelBank, _: &dyn Fn() -> bool| {
                        let _ = tell.send(frame.seq);
                        let (count, opened) = &*held;
                        let mut count = count.lock().unwrap();
                        let deadline = Instant::now() + DEADLINE;
                        while *count == 0 {
                            let left = deadline.saturating_duration_since(Instant::now());
                            assert!(!left.is_zero(), "frame {} was never released", frame.seq);
                            count = opened.wait_timeout(count, left).unwrap().0;
                        }
                        *count -= 1;
                        // Not poisoned by the injected panic.
                        drop(count);
                        if frame.seq == 666 {
                            panic!("injected panic");
                        }
                        Ok(echo(frame))
                    },
                )
            });
            let gate = Gate {
                started: Mutex::new(started),
                permits,
            };
            (gate, factory)
        }

        /// Waits for a worker to take a frame; its `seq`.
        fn started(&self) -> u64 {
            self.started
                .lock()
                .unwrap()
                .recv_timeout(DEADLINE)
                .expect("a worker takes a frame")
        }

        /// Lets `n` more frames finish.
        fn release(&self, n: usize) {
            let (count, opened) = &*self.permits;
            *count.lock().unwrap() += n;
            opened.notify_all();
        }
    }

    fn pool_with(
        workers: usize,
        capacity: usize,
        factory: ProcessorFactory,
    ) -> (WorkerPool, Arc<Metrics>) {
        let metrics = Arc::new(Metrics::default());
        let pool = WorkerPool::new(
            workers,
            capacity,
            Params::default(),
            Arc::default(),
            factory,
            Arc::clone(&metrics),
        )
        .unwrap();
        (pool, metrics)
    }

    /// The answer on `rx`, `None` when its sender went without answering; fails the
    /// test past [`DEADLINE`].
    fn wait(mut rx: oneshot::Receiver<Outcome>) -> Option<Outcome> {
        let deadline = Instant::now() + DEADLINE;
        loop {
            match rx.try_recv() {
                Ok(outcome) => return Some(outcome),
                Err(oneshot::error::TryRecvError::Closed) => return None,
                Err(oneshot::error::TryRecvError::Empty) => {
                    assert!(Instant::now() < deadline, "no answer within {DEADLINE:?}");
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
    }

    #[test]
    fn full_queue_refuses_and_accepted_frames_are_answered() {
        let (gate, factory) = Gate::new();
        let (pool, _) = pool_with(1, 1, factory);
        let first = pool.submit(tiny_frame("a", 1)).unwrap();
        // The worker holds the first frame, so the queue is empty again.
        assert_eq!(gate.started(), 1);
        let second = pool.submit(tiny_frame("a", 2)).unwrap();
        assert_eq!(
            pool.submit(tiny_frame("a", 3)).unwrap_err(),
            Refused::QueueFull
        );
        gate.release(2);
        assert_eq!(wait(first).unwrap().unwrap().result.seq, 1);
        assert_eq!(wait(second).unwrap().unwrap().result.seq, 2);
    }

    #[test]
    fn skipped_counts_stay_bounded_over_100000_vehicle_names() {
        let (gate, factory) = Gate::new();
        let (pool, _) = pool_with(1, 1, factory);
        let busy = pool.submit(tiny_frame("other", 0)).unwrap();
        assert_eq!(gate.started(), 0);
        let queued = pool.submit(tiny_frame("other", 1)).unwrap();
        for i in 0..100_000 {
            let refused = pool.submit_latest(tiny_frame(&format!("v{i}"), 1));
            assert_eq!(refused.unwrap_err(), Refused::QueueFull);
        }
        assert_eq!(pool.shared.lock().skipped.len(), MAX_SKIPPED_VEHICLES);
        gate.release(2);
        assert!(wait(busy).is_some() && wait(queued).is_some());
    }

    #[test]
    fn latest_frame_wins_per_vehicle_and_counts_the_skipped() {
        let (gate, factory) = Gate::new();
        let (pool, metrics) = pool_with(1, 4, factory);
        let busy = pool.submit(tiny_frame("other", 0)).unwrap();
        assert_eq!(gate.started(), 0);
        let receivers: Vec<_> = (1..=4)
            .map(|seq| pool.submit_latest(tiny_frame("ugv", seq)).unwrap())
            .collect();
        assert_eq!(pool.queue_depth(), 1);
        gate.release(2);
        let outcomes: Vec<_> = receivers.into_iter().map(wait).collect();
        assert!(
            outcomes[..3].iter().all(Option::is_none),
            "superseded frames close"
        );
        let last = outcomes[3].clone().unwrap().unwrap().result;
        assert_eq!((last.seq, last.skipped_frames), (4, 3));
        assert!(wait(busy).is_some());
        assert_eq!(gate.started(), 4, "the newest frame of the vehicle ran");
        assert!(metrics.render(0, 0, 1).contains("reason=\"superseded\"} 3"));
    }

    #[test]
    fn a_panicking_frame_is_reported_and_the_pool_keeps_serving() {
        let (gate, factory) = Gate::new();
        let (pool, _) = pool_with(1, 4, factory);
        gate.release(2);
        let bad = pool.submit(tiny_frame("a", 666)).unwrap();
        let good = pool.submit(tiny_frame("a", 7)).unwrap();
        assert!(
            matches!(wait(bad), Some(Err(ProcessError::Panicked(m))) if m.contains("injected"))
        );
        assert_eq!(wait(good).unwrap().unwrap().result.seq, 7);
    }

    #[test]
    fn shutdown_finishes_queued_frames_then_refuses() {
        let (gate, factory) = Gate::new();
        let (pool, _) = pool_with(2, 8, factory);
        let receivers: Vec<_> = (0..6)
            .map(|i| pool.submit(tiny_frame("a", i)).unwrap())
            .collect();
        // Two frames run and four wait in the queue when the shutdown begins; they are
        // let through only once it has.
        gate.started();
        gate.started();
        std::thread::scope(|scope| {
            scope.spawn(|| {
                let deadline = Instant::now() + DEADLINE;
                while pool.is_accepting() {
                    assert!(Instant::now() < deadline, "the shutdown never began");
                    std::thread::sleep(Duration::from_millis(1));
                }
                assert_eq!(pool.queue_depth(), 4, "the queued frames are still there");
                gate.release(6);
            });
            pool.shutdown();
        });
        assert!(
            receivers
                .into_iter()
                .all(|rx| wait(rx).is_some_and(|o| o.is_ok()))
        );
        assert_eq!(
            pool.submit(tiny_frame("a", 9)).unwrap_err(),
            Refused::ShuttingDown
        );
    }

    #[test]
    fn a_frame_nobody_waits_for_stops_and_frees_its_worker() {
        // Frame 0 works until it is abandoned (asking between steps, as the pipeline
        // does between stages), then says so; without an abandonment it would end only
        // after the deadline, with a result.
        let (stopped, abandonment) = std::sync::mpsc::channel();
        let (tell, started) = std::sync::mpsc::channel();
        let (stopped, tell) = (Mutex::new(stopped), Mutex::new(tell));
        let factory: ProcessorFactory = Arc::new(move || -> Processor {
            let stopped = stopped.lock().unwrap().clone();
            let tell = tell.lock().unwrap().clone();
            Box::new(
                move |frame: &Frame, _: &Params, _: &ModelBank, abandoned: &dyn Fn() -> bool| {
                    let _ = tell.send(frame.seq);
                    let deadline = Instant::now() + DEADLINE;
                    while frame.seq == 0 && Instant::now() < deadline {
                        if abandoned() {
                            let _ = stopped.send(frame.seq);
                            return Err(FrameError::Abandoned { stage: "svm" });
                        }
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    Ok(echo(frame))
                },
            )
        });
        let (pool, metrics) = pool_with(1, 4, factory);
        let slow = pool.submit(tiny_frame("a", 0)).unwrap();
        assert_eq!(started.recv_timeout(DEADLINE), Ok(0));
        // The request times out: its receiver goes.
        drop(slow);
        let next = pool.submit(tiny_frame("a", 1)).unwrap();
        assert_eq!(
            abandonment.recv_timeout(DEADLINE),
            Ok(0),
            "the running frame saw that nobody waits for it"
        );
        assert_eq!(wait(next).unwrap().unwrap().result.seq, 1);
        assert!(metrics.render(0, 0, 1).contains("reason=\"abandoned\"} 1"));
    }

    #[test]
    fn a_queued_frame_nobody_waits_for_is_skipped() {
        let (gate, factory) = Gate::new();
        let (pool, _) = pool_with(1, 4, factory);
        let busy = pool.submit(tiny_frame("a", 0)).unwrap();
        assert_eq!(gate.started(), 0);
        drop(pool.submit(tiny_frame("a", 1)).unwrap());
        let after = pool.submit(tiny_frame("a", 2)).unwrap();
        gate.release(2);
        assert!(wait(busy).is_some());
        assert_eq!(wait(after).unwrap().unwrap().result.seq, 2);
        assert_eq!(gate.started(), 2, "frame 1 was skipped, never started");
    }

    #[test]
    fn dropping_the_pool_does_not_wait_for_its_workers() {
        let (gate, factory) = Gate::new();
        let (pool, _) = pool_with(1, 2, factory);
        let running = pool.submit(tiny_frame("a", 1)).unwrap();
        assert_eq!(gate.started(), 1);
        // The frame is held until the drop has returned: a drop that joined the worker
        // would never return.
        let (dropped, returned) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            drop(pool);
            let _ = dropped.send(());
        });
        let outcome = returned.recv_timeout(DEADLINE);
        gate.release(1);
        assert_eq!(outcome, Ok(()), "dropping the pool waited for its worker");
        // The frame in flight is still answered.
        assert_eq!(wait(running).unwrap().unwrap().result.seq, 1);
    }

    #[test]
    fn each_worker_gets_its_own_processor() {
        let made = Arc::new(AtomicUsize::new(0));
        let counter = Arc::clone(&made);
        let factory: ProcessorFactory = Arc::new(move || -> Processor {
            counter.fetch_add(1, Ordering::SeqCst);
            Box::new(
                |frame: &Frame, _: &Params, _: &ModelBank, _: &dyn Fn() -> bool| Ok(echo(frame)),
            )
        });
        let pool = WorkerPool::new(
            3,
            1,
            Params::default(),
            Arc::default(),
            factory,
            Arc::new(Metrics::default()),
        )
        .unwrap();
        pool.shutdown();
        assert_eq!(made.load(Ordering::SeqCst), 3);
    }
}

//! The ROS 2 node's input, fair per vehicle. Samples wait in a queue of their own
//! vehicle, at most [`PER_INPUT`] of each input topic (a newer one pushes out the
//! oldest of its own topic and vehicle, counted `superseded`), and the node takes them
//! vehicle by vehicle in turn (round robin), so that no namespace can push out another's
//! messages. Vehicles that have completed a pair ([`Inbox::prove`]) and namespaces that
//! never did take turns as two classes, one sample of each in alternation (each class
//! round robin within), so that a storm of new namespaces, each of which costs the node
//! its endpoints' declarations, gets half of the node and never more: a vehicle really
//! driving does not wait behind a round of hundreds of junk namespaces, and a new vehicle
//! still gets in. Before issue 24 every vehicle shared one 8-sample ring per topic: a
//! storm of messages on new namespaces, sent without gaps, pushed out the calibration
//! and images of the vehicles really driving.
//!
//! Bounds: at most [`MAX_QUEUED_VEHICLES`] vehicles with samples waiting (a sample of
//! another one is dropped, counted `queue_full`) and [`MAX_QUEUED_BYTES`] of payload
//! (the vehicle holding the most gives up its oldest sample, counted `queue_full`).
//!
//! Within a vehicle, a waiting `camera_info` goes before its images (image_transport
//! publishes an image, then its `camera_info`: taken in arrival order, the first pair of
//! a vehicle would find no calibration), the rest in arrival order.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex, PoisonError};

use farsight_proto::ros2::names::Input;
use tokio::sync::Notify;
use zenoh::sample::Sample;

use super::metrics::{DropReason, Metrics};

/// What waits in the inbox: a payload of some size.
pub trait Weighed {
    /// Its payload's size, bytes.
    fn bytes(&self) -> usize;
}

impl Weighed for Sample {
    fn bytes(&self) -> usize {
        self.payload().len()
    }
}

/// Samples of one input topic kept per vehicle.
pub const PER_INPUT: usize = 2;
/// Most vehicles with samples waiting.
pub const MAX_QUEUED_VEHICLES: usize = 1024;
/// Most payload bytes waiting over all vehicles (256 MiB).
pub const MAX_QUEUED_BYTES: usize = 256 << 20;

/// A vehicle's waiting samples, in arrival order.
struct Queue<S> {
    samples: VecDeque<(Input, S)>,
    bytes: usize,
}

impl<S> Default for Queue<S> {
    fn default() -> Self {
        Queue {
            samples: VecDeque::new(),
            bytes: 0,
        }
    }
}

impl<S: Weighed> Queue<S> {
    /// Takes the first waiting `camera_info`, else the oldest sample.
    fn take(&mut self) -> Option<(Input, S)> {
        let at = self
            .samples
            .iter()
            .position(|(input, _)| matches!(input, Input::LeftInfo | Input::RightInfo))
            .unwrap_or(0);
        let taken = self.samples.remove(at)?;
        self.bytes -= taken.1.bytes();
        Some(taken)
    }
}

struct State<S> {
    queues: HashMap<String, Queue<S>>,
    /// Proven vehicles with samples waiting, in turn order (each once).
    turn_proven: VecDeque<String>,
    /// The other vehicles with samples waiting, in turn order (each once).
    turn_new: VecDeque<String>,
    /// Vehicles that completed a pair (as many as the node serves).
    proven: HashSet<String>,
    /// Whether the next sample is a new namespace's (when both classes wait).
    new_next: bool,
    bytes: usize,
}

impl<S> Default for State<S> {
    fn default() -> Self {
        State {
            queues: HashMap::new(),
            turn_proven: VecDeque::new(),
            turn_new: VecDeque::new(),
            proven: HashSet::new(),
            new_next: false,
            bytes: 0,
        }
    }
}

/// The node's input queues (module doc). Filled by the subscribers' callbacks, emptied
/// by the node's loop.
pub struct Inbox<S = Sample> {
    state: Mutex<State<S>>,
    ready: Notify,
    metrics: Arc<Metrics>,
}

impl<S: Weighed> Inbox<S> {
    /// An empty inbox counting its drops in `metrics`.
    pub fn new(metrics: Arc<Metrics>) -> Self {
        Inbox {
            state: Mutex::default(),
            ready: Notify::new(),
            metrics,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State<S>> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Queues `sample` of `input` from `vehicle`.
    pub fn push(&self, vehicle: &str, input: Input, sample: S) {
        let bytes = sample.bytes();
        let mut dropped = Vec::new();
        {
            let mut guard = self.lock();
            let state = &mut *guard;
            if !state.queues.contains_key(vehicle) {
                if state.queues.len() >= MAX_QUEUED_VEHICLES {
                    drop(guard);
                    self.metrics.dropped(DropReason::QueueFull);
                    return;
                }
                if state.proven.contains(vehicle) {
                    state.turn_proven.push_back(vehicle.to_owned());
                } else {
                    state.turn_new.push_back(vehicle.to_owned());
                }
            }
            let queue = state.queues.entry(vehicle.to_owned()).or_default();
            if queue.samples.iter().filter(|(i, _)| *i == input).count() >= PER_INPUT
                && let Some(at) = queue.samples.iter().position(|(i, _)| *i == input)
            {
                let (_, old) = queue.samples.remove(at).expect("position is in range");
                queue.bytes -= old.bytes();
                state.bytes -= old.bytes();
                dropped.push(DropReason::Superseded);
            }
            queue.samples.push_back((input, sample));
            queue.bytes += bytes;
            state.bytes += bytes;
            while state.bytes > MAX_QUEUED_BYTES {
                let Some(fullest) = state
                    .queues
                    .values_mut()
                    .filter(|q| !q.samples.is_empty())
                    .max_by_key(|q| q.bytes)
                else {
                    break;
                };
                let (_, old) = fullest.samples.pop_front().expect("not empty");
                fullest.bytes -= old.bytes();
                state.bytes -= old.bytes();
                dropped.push(DropReason::QueueFull);
            }
        }
        for reason in dropped {
            self.metrics.dropped(reason);
        }
        self.ready.notify_one();
    }

    /// Marks `vehicle` proven (it completed a pair): from now on it takes its turns among
    /// the proven vehicles.
    pub fn prove(&self, vehicle: &str) {
        let mut state = self.lock();
        if state.proven.insert(vehicle.to_owned())
            && let Some(at) = state.turn_new.iter().position(|v| v == vehicle)
        {
            state.turn_new.remove(at);
            state.turn_proven.push_back(vehicle.to_owned());
        }
    }

    /// Forgets that `vehicle` was proven (the node no longer serves it).
    pub fn forget(&self, vehicle: &str) {
        self.lock().proven.remove(vehicle);
    }

    /// The next sample: from the vehicle whose turn it is (module doc); waits for one.
    pub async fn next(&self) -> (Input, S) {
        loop {
            // Registered before looking, so that a push in between is not missed.
            let ready = self.ready.notified();
            if let Some(next) = self.try_next() {
                return next;
            }
            ready.await;
        }
    }

    fn try_next(&self) -> Option<(Input, S)> {
        let mut state = self.lock();
        let state = &mut *state;
        loop {
            let new = match (state.turn_proven.is_empty(), state.turn_new.is_empty()) {
                (true, true) => return None,
                (false, true) => false,
                (true, false) => true,
                (false, false) => state.new_next,
            };
            state.new_next = !new;
            let turn = if new {
                &mut state.turn_new
            } else {
                &mut state.turn_proven
            };
            let vehicle = turn.pop_front().expect("not empty");
            let Some(queue) = state.queues.get_mut(&vehicle) else {
                continue;
            };
            let Some(taken) = queue.take() else {
                state.queues.remove(&vehicle);
                continue;
            };
            state.bytes -= taken.1.bytes();
            if queue.samples.is_empty() {
                state.queues.remove(&vehicle);
            } else if new {
                state.turn_new.push_back(vehicle);
            } else {
                state.turn_proven.push_back(vehicle);
            }
            return Some(taken);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    impl Weighed for Vec<u8> {
        fn bytes(&self) -> usize {
            self.len()
        }
    }

    fn inbox() -> Inbox<Vec<u8>> {
        Inbox::new(Arc::new(Metrics::default()))
    }

    fn names(taken: &[(Input, Vec<u8>)]) -> Vec<(Input, u8)> {
        taken.iter().map(|(i, s)| (*i, s[0])).collect()
    }

    /// Issue 24: a storm of 300 new namespaces no longer pushes out a vehicle's
    /// samples; the new ones take turns among themselves, and the proven vehicle's
    /// samples come every other one.
    #[test]
    fn vehicles_take_turns_and_keep_their_own_samples() {
        let inbox = inbox();
        inbox.push("ugv1", Input::LeftColor, vec![1]);
        for i in 0..300 {
            inbox.push(&format!("junk{i}"), Input::LeftInfo, vec![9]);
        }
        inbox.push("ugv1", Input::Disparity, vec![2]);
        // Unproven, ugv1 is one namespace among 301: its second sample comes last.
        let mut taken = Vec::new();
        while let Some(next) = inbox.try_next() {
            taken.push(next);
        }
        assert_eq!(taken.len(), 302, "nothing dropped");
        assert_eq!(names(&taken[..1]), [(Input::LeftColor, 1)]);
        assert_eq!(names(&taken[301..]), [(Input::Disparity, 2)]);

        // Proven, it takes every other turn.
        inbox.prove("ugv1");
        for i in 0..300 {
            inbox.push(&format!("junk{i}"), Input::LeftInfo, vec![9]);
        }
        inbox.push("ugv1", Input::LeftColor, vec![3]);
        inbox.push("ugv1", Input::Disparity, vec![4]);
        let firsts: Vec<_> = (0..4).filter_map(|_| inbox.try_next()).collect();
        assert_eq!(
            names(&firsts)
                .into_iter()
                .filter(|(_, n)| *n != 9)
                .collect::<Vec<_>>(),
            [(Input::LeftColor, 3), (Input::Disparity, 4)]
        );
        inbox.forget("ugv1");
        assert!(!inbox.lock().proven.contains("ugv1"));
    }

    #[test]
    fn a_topic_keeps_its_latest_samples_and_calibration_goes_first() {
        let metrics = Arc::new(Metrics::default());
        let inbox: Inbox<Vec<u8>> = Inbox::new(Arc::clone(&metrics));
        for n in 1..=4 {
            inbox.push("ugv1", Input::LeftColor, vec![n]);
        }
        inbox.push("ugv1", Input::RightInfo, vec![7]);
        let mut taken = Vec::new();
        while let Some(next) = inbox.try_next() {
            taken.push(next);
        }
        assert_eq!(
            names(&taken),
            [
                (Input::RightInfo, 7),
                (Input::LeftColor, 3),
                (Input::LeftColor, 4)
            ]
        );
        let text = metrics.render(0, 0, 1);
        assert!(
            text.contains("farsight_dropped_frames_total{reason=\"superseded\"} 2"),
            "{text}"
        );
    }

    #[test]
    fn vehicles_and_bytes_are_bounded() {
        let crowded = inbox();
        for i in 0..MAX_QUEUED_VEHICLES + 10 {
            crowded.push(&format!("v{i}"), Input::LeftInfo, vec![0]);
        }
        assert_eq!(crowded.lock().queues.len(), MAX_QUEUED_VEHICLES);
        let inbox = inbox();
        let big = MAX_QUEUED_BYTES / 3 + 1;
        inbox.push("hog", Input::LeftColor, vec![1; big]);
        inbox.push("hog", Input::Right, vec![2; big]);
        inbox.push("small", Input::LeftColor, vec![3; 10]);
        inbox.push("hog", Input::Disparity, vec![4; big]);
        let state = inbox.lock();
        assert!(state.bytes <= MAX_QUEUED_BYTES);
        assert_eq!(state.queues["small"].samples.len(), 1, "the hog paid");
    }
}

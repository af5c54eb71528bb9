//! Per-vehicle model memory: the past models each vehicle's frames may use (parameter
//! `memory`; the rule that uses them is [`crate::pipeline::recall`]).
//!
//! The one place per-vehicle learning state lives. The service owns one [`ModelBank`]
//! (and the replay's in-process processor one of its own); the pipeline stays pure: it
//! is handed a vehicle's models by [`ModelBank::recall`] and returns the frame's own,
//! which [`ModelBank::store`] keeps.
//!
//! Bounded four ways ([`MemoryLimits`]): models per vehicle (the frame's
//! `memory_models`, oldest evicted first), bytes per vehicle and bytes in all (the
//! banks of the vehicles seen longest ago evicted first), and time: a model older than
//! the time-to-live is dropped, and so is the bank of a vehicle quiet for that long. A
//! vehicle that moves to another server of a fleet is [`ModelBank::forget`]-ten: its
//! new owner starts an empty bank.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use farsight_proto::{Frame, FrameResult, Params};

use crate::pipeline::recall::{Recalled, StoredModel};
use crate::pipeline::{FrameError, Pipeline};
use crate::wire;

/// Runs `pipeline` on the wire `frame` ([`wire::run`]) with its vehicle's past models
/// from `bank`, and keeps the frame's own model there when parameter `memory` is on;
/// `abandoned` is asked at every stage boundary.
pub fn run_remembering(
    pipeline: &mut Pipeline,
    bank: &ModelBank,
    frame: &Frame,
    params: &Params,
    abandoned: &dyn Fn() -> bool,
) -> Result<FrameResult, FrameError> {
    let recalled = bank.recall(&frame.vehicle, Instant::now());
    let effective = wire::effective_params(frame, params)?;
    let (result, model) = wire::run_effective(pipeline, frame, &effective, &recalled, abandoned)?;
    if let Some(model) = model {
        bank.store(
            &frame.vehicle,
            model,
            effective.memory_models as usize,
            Instant::now(),
        );
    }
    Ok(result)
}

/// The ceilings of a [`ModelBank`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryLimits {
    /// Most bytes of models one vehicle keeps.
    pub vehicle_bytes: usize,
    /// Most bytes of models all vehicles keep together.
    pub total_bytes: usize,
    /// How long a model is kept, and how long a quiet vehicle's bank.
    pub ttl: Duration,
}

impl Default for MemoryLimits {
    /// 16 MiB a vehicle, 512 MiB in all, 5 minutes.
    fn default() -> Self {
        MemoryLimits {
            vehicle_bytes: 16 << 20,
            total_bytes: 512 << 20,
            ttl: Duration::from_secs(300),
        }
    }
}

/// One stored model.
#[derive(Debug)]
struct Entry {
    model: Arc<StoredModel>,
    bytes: usize,
    /// The vehicle's frame count when it was stored.
    frame: u64,
    stored: Instant,
}

/// One vehicle's models, newest first.
#[derive(Debug, Default)]
struct VehicleBank {
    models: VecDeque<Entry>,
    bytes: usize,
    /// Frames of the vehicle recalled so far.
    frames: u64,
    last_seen: Option<Instant>,
}

#[derive(Debug, Default)]
struct AllBanks {
    vehicles: HashMap<String, VehicleBank>,
    bytes: usize,
    /// When quiet vehicles were last looked for.
    last_sweep: Option<Instant>,
}

impl AllBanks {
    /// Drops models of `vehicle`, the oldest first, while `over` says so.
    fn evict_oldest(&mut self, vehicle: &str, mut over: impl FnMut(&VehicleBank) -> bool) {
        let Some(bank) = self.vehicles.get_mut(vehicle) else {
            return;
        };
        while over(bank) {
            let Some(old) = bank.models.pop_back() else {
                break;
            };
            bank.bytes -= old.bytes;
            self.bytes -= old.bytes;
        }
    }

    fn remove(&mut self, vehicle: &str) {
        if let Some(bank) = self.vehicles.remove(vehicle) {
            self.bytes -= bank.bytes;
        }
    }
}

/// What a [`ModelBank`] holds now, for the metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoryUsage {
    /// Vehicles with a bank.
    pub vehicles: usize,
    /// Models in all banks.
    pub models: usize,
    /// Bytes of those models.
    pub bytes: usize,
}

/// Every vehicle's bank of past models, shared by the workers.
#[derive(Debug)]
pub struct ModelBank {
    limits: MemoryLimits,
    banks: Mutex<AllBanks>,
}

impl ModelBank {
    /// An empty memory with `limits`.
    pub fn new(limits: MemoryLimits) -> Self {
        ModelBank {
            limits,
            banks: Mutex::new(AllBanks::default()),
        }
    }

    /// Its limits.
    pub fn limits(&self) -> MemoryLimits {
        self.limits
    }

    fn lock(&self) -> MutexGuard<'_, AllBanks> {
        // Nothing panics while holding the lock; the banks stay consistent.
        self.banks.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Counts a new frame of `vehicle` seen at `now` and returns its models, newest
    /// first, with their ages (models past their time-to-live are dropped first).
    pub fn recall(&self, vehicle: &str, now: Instant) -> Vec<Recalled> {
        let ttl = self.limits.ttl;
        let mut banks = self.lock();
        let Some(bank) = banks.vehicles.get_mut(vehicle) else {
            return Vec::new();
        };
        bank.frames += 1;
        bank.last_seen = Some(now);
        let frames = bank.frames;
        banks.evict_oldest(vehicle, |bank| {
            bank.models
                .back()
                .is_some_and(|old| now.saturating_duration_since(old.stored) > ttl)
        });
        banks.vehicles[vehicle]
            .models
            .iter()
            .map(|e| Recalled {
                model: Arc::clone(&e.model),
                age_frames: u32::try_from(frames - e.frame).unwrap_or(u32::MAX),
            })
            .collect()
    }

    /// Keeps `model`, trained on the frame of `vehicle` last recalled, as the vehicle's
    /// newest, then evicts down to `max_models` models, the byte ceilings and the
    /// time-to-live. A model larger than the vehicle's ceiling is not kept.
    pub fn store(&self, vehicle: &str, model: StoredModel, max_models: usize, now: Instant) {
        let bytes = model.bytes();
        let limits = self.limits;
        let mut banks = self.lock();
        Self::sweep_quiet(&mut banks, limits.ttl, now);
        if bytes > limits.vehicle_bytes.min(limits.total_bytes) {
            return;
        }
        let bank = banks.vehicles.entry(vehicle.to_owned()).or_default();
        bank.last_seen = Some(now);
        let frame = bank.frames;
        bank.models.push_front(Entry {
            model: Arc::new(model),
            bytes,
            frame,
            stored: now,
        });
        bank.bytes += bytes;
        banks.bytes += bytes;
        banks.evict_oldest(vehicle, |bank| {
            bank.models.len() > max_models.max(1) || bank.bytes > limits.vehicle_bytes
        });
        // Over the total: the banks of the vehicles seen longest ago go first, this one
        // (seen now) last.
        while banks.bytes > limits.total_bytes {
            let oldest = banks
                .vehicles
                .iter()
                .filter(|(v, b)| v.as_str() != vehicle && !b.models.is_empty())
                .min_by_key(|(_, b)| b.last_seen)
                .map(|(v, _)| v.clone());
            match oldest {
                Some(v) => banks.remove(&v),
                None => {
                    let total = limits.total_bytes;
                    banks.evict_oldest(vehicle, |bank| bank.bytes > total);
                    break;
                }
            }
        }
    }

    /// Drops the banks of vehicles quiet for longer than the time-to-live; looks at most
    /// once a second (a look costs a pass over every vehicle).
    fn sweep_quiet(banks: &mut AllBanks, ttl: Duration, now: Instant) {
        if banks
            .last_sweep
            .is_some_and(|t| now.saturating_duration_since(t) < Duration::from_secs(1))
        {
            return;
        }
        banks.last_sweep = Some(now);
        let quiet: Vec<String> = banks
            .vehicles
            .iter()
            .filter(|(_, b)| {
                b.last_seen
                    .is_none_or(|t| now.saturating_duration_since(t) > ttl)
            })
            .map(|(v, _)| v.clone())
            .collect();
        for v in quiet {
            banks.remove(&v);
        }
    }

    /// Drops what is kept of `vehicle` (it moved to another server).
    pub fn forget(&self, vehicle: &str) {
        self.lock().remove(vehicle);
    }

    /// What is held now.
    pub fn usage(&self) -> MemoryUsage {
        let banks = self.lock();
        MemoryUsage {
            vehicles: banks.vehicles.len(),
            models: banks.vehicles.values().map(|b| b.models.len()).sum(),
            bytes: banks.bytes,
        }
    }
}

impl Default for ModelBank {
    fn default() -> Self {
        ModelBank::new(MemoryLimits::default())
    }
}

/// Models for tests of code that keeps them (feature `test-support`, and this crate's
/// own tests).
#[cfg(any(test, feature = "test-support"))]
pub mod testing {
    use super::StoredModel;
    use crate::pipeline::saliency::Scaling;
    use crate::pipeline::svm::{SvmKernel, SvmParams, train};
    use farsight_proto::FEATURE_COUNT;

    /// A small trained model: `n` rows per class, apart on the first feature.
    pub fn model(n: usize) -> StoredModel {
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        for i in 0..2 * n {
            let class = if i < n { 1.0 } else { -1.0 };
            rows.extend((0..FEATURE_COUNT).map(|k| {
                if k == 0 {
                    1.5 + 0.4 * class as f32
                } else {
                    1.0 + (i * 7 + k) as f32 % 10.0 / 10.0
                }
            }));
            labels.push(class);
        }
        let params = SvmParams {
            kernel: SvmKernel::Rbf { gamma: 0.5 },
            c: 1.0,
            tolerance: 1e-3,
        };
        let svm = train(&rows, FEATURE_COUNT, &labels, &params).unwrap();
        StoredModel::new(
            svm,
            Scaling::fit(&rows, FEATURE_COUNT),
            vec![1.0; FEATURE_COUNT],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::testing::model;
    use super::*;

    fn memory(vehicle_bytes: usize, total_bytes: usize, ttl_s: u64) -> ModelBank {
        ModelBank::new(MemoryLimits {
            vehicle_bytes,
            total_bytes,
            ttl: Duration::from_secs(ttl_s),
        })
    }

    fn ages(recalled: &[Recalled]) -> Vec<u32> {
        recalled.iter().map(|r| r.age_frames).collect()
    }

    #[test]
    fn models_come_back_newest_first_with_their_ages_and_the_count_is_bounded() {
        let memory = ModelBank::default();
        let t = Instant::now();
        assert!(memory.recall("ugv1", t).is_empty());
        for _ in 0..5 {
            memory.recall("ugv1", t);
            memory.store("ugv1", model(4), 3, t);
        }
        // Five stored, the frame's `memory_models` of 3 kept: ages 1, 2, 3.
        assert_eq!(ages(&memory.recall("ugv1", t)), [1, 2, 3]);
        // A frame without a model of its own ages them all.
        assert_eq!(ages(&memory.recall("ugv1", t)), [2, 3, 4]);
        assert_eq!(memory.usage().models, 3);
    }

    #[test]
    fn banks_are_per_vehicle_and_a_moved_vehicle_is_forgotten() {
        let memory = ModelBank::default();
        let t = Instant::now();
        memory.store("ugv1", model(4), 10, t);
        memory.store("ugv1", model(4), 10, t);
        memory.store("ugv2", model(4), 10, t);
        assert_eq!(memory.recall("ugv1", t).len(), 2);
        assert_eq!(memory.recall("ugv2", t).len(), 1);
        assert!(memory.recall("ugv3", t).is_empty());
        memory.forget("ugv1");
        assert!(memory.recall("ugv1", t).is_empty());
        assert_eq!(memory.recall("ugv2", t).len(), 1);
        assert_eq!(memory.usage().vehicles, 1);
    }

    #[test]
    fn byte_ceilings_evict_the_oldest_models_then_the_longest_quiet_vehicles() {
        let one = model(4).bytes();
        // Room for two models a vehicle and three in all.
        let memory = memory(2 * one + one / 2, 3 * one + one / 2, 300);
        let t = Instant::now();
        for _ in 0..3 {
            memory.recall("a", t);
            memory.store("a", model(4), 10, t);
        }
        assert_eq!(ages(&memory.recall("a", t)), [1, 2], "the oldest of a went");
        let later = t + Duration::from_millis(10);
        memory.store("b", model(4), 10, later);
        memory.store("b", model(4), 10, later);
        // Four models over a three-model total: a, seen longest ago, goes whole.
        assert!(memory.recall("a", later).is_empty());
        assert_eq!(memory.recall("b", later).len(), 2);
        assert!(memory.usage().bytes <= 3 * one + one / 2);
        // A model over the vehicle ceiling is not kept at all.
        let small = memory_with_ceiling(one / 2);
        small.store("c", model(4), 10, t);
        assert_eq!(small.usage(), MemoryUsage::default());
    }

    fn memory_with_ceiling(vehicle_bytes: usize) -> ModelBank {
        memory(vehicle_bytes, usize::MAX, 300)
    }

    #[test]
    fn old_models_and_quiet_vehicles_expire() {
        let memory = memory(usize::MAX, usize::MAX, 60);
        let t = Instant::now();
        memory.store("a", model(4), 10, t);
        memory.store("b", model(4), 10, t);
        let t30 = t + Duration::from_secs(30);
        memory.recall("a", t30);
        memory.store("a", model(4), 10, t30);
        // At 70 s the first model of a is past its 60 s; the second is not.
        let t70 = t + Duration::from_secs(70);
        assert_eq!(ages(&memory.recall("a", t70)), [1]);
        // b has been quiet for 70 s: a store of anyone's sweeps it away.
        memory.store("a", model(4), 10, t70);
        assert_eq!(memory.usage().vehicles, 1);
        assert!(memory.recall("b", t70).is_empty());
    }
}

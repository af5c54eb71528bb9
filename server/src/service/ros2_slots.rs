//! The ROS 2 node's vehicle slots: which namespaces it serves (their publishers and
//! liveliness tokens declared), bounded in number, expiring by inactivity and bounded by
//! activity.
//!
//! A namespace takes a slot with its first message, but a slot is only *proven* once the
//! vehicle completes a stereo pair. When the table is full, a new vehicle takes the slot of
//! the unproven vehicle heard least recently; a proven vehicle is never evicted for a
//! newcomer, only expired after [`VEHICLE_IDLE`] without a message. So a storm of junk
//! namespaces that only send `camera_info` evicts its own kind, and never locks out a real
//! vehicle for longer than it takes to pair its first images (issue 24, item 1: before,
//! nothing ever freed a slot, and 256 junk namespaces refused every new vehicle for good).

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// A vehicle not heard for this long loses its slot (its endpoints are undeclared).
pub const VEHICLE_IDLE: Duration = Duration::from_secs(60);

/// Bounded vehicle slots, each holding a `T` (the node's publishers of the vehicle).
#[derive(Debug)]
pub struct Slots<T> {
    vehicles: HashMap<String, Slot<T>>,
    capacity: usize,
    idle: Duration,
}

/// One vehicle's slot.
#[derive(Debug)]
struct Slot<T> {
    value: T,
    heard: Instant,
    proven: bool,
}

/// Why a new vehicle gets no slot: every slot is held by a proven vehicle heard within
/// the idle time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Full;

impl<T> Slots<T> {
    /// An empty table of `capacity` slots whose vehicles expire after `idle` unheard.
    pub fn new(capacity: usize, idle: Duration) -> Self {
        Slots {
            vehicles: HashMap::new(),
            capacity,
            idle,
        }
    }

    /// The number of vehicles holding a slot.
    pub fn len(&self) -> usize {
        self.vehicles.len()
    }

    /// Whether no vehicle holds a slot.
    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
    }

    /// The value of `vehicle` if it holds a slot, which it keeps as heard `now`.
    pub fn touch(&mut self, vehicle: &str, now: Instant) -> Option<&mut T> {
        let slot = self.vehicles.get_mut(vehicle)?;
        slot.heard = slot.heard.max(now);
        Some(&mut slot.value)
    }

    /// Marks `vehicle` proven (it completed a pair): it is no longer evicted for newcomers.
    pub fn prove(&mut self, vehicle: &str) {
        if let Some(slot) = self.vehicles.get_mut(vehicle) {
            slot.proven = true;
        }
    }

    /// Removes the vehicles unheard for the idle time at `now`; their names and values.
    pub fn expire(&mut self, now: Instant) -> Vec<(String, T)> {
        let idle = self.idle;
        let gone: Vec<String> = self
            .vehicles
            .iter()
            .filter(|(_, slot)| now.saturating_duration_since(slot.heard) >= idle)
            .map(|(name, _)| name.clone())
            .collect();
        self.take(gone)
    }

    /// Makes room for one new vehicle at `now`: expires idle vehicles and, if the table is
    /// still full, evicts the unproven vehicle heard least recently. Returns what left (to
    /// be forgotten by the caller), or [`Full`] when only active proven vehicles remain.
    pub fn make_room(&mut self, now: Instant) -> Result<Vec<(String, T)>, Full> {
        let mut gone = self.expire(now);
        if self.vehicles.len() < self.capacity {
            return Ok(gone);
        }
        let oldest_unproven = self
            .vehicles
            .iter()
            .filter(|(_, slot)| !slot.proven)
            .min_by_key(|(_, slot)| slot.heard)
            .map(|(name, _)| name.clone());
        match oldest_unproven {
            Some(name) => {
                gone.extend(self.take(vec![name]));
                Ok(gone)
            }
            None if gone.is_empty() => Err(Full),
            // Unreachable in practice (expiring freed a slot), kept total.
            None => Ok(gone),
        }
    }

    /// Gives `vehicle` a slot (after [`Slots::make_room`]), unproven, heard `now`.
    pub fn insert(&mut self, vehicle: String, value: T, now: Instant) {
        let slot = Slot {
            value,
            heard: now,
            proven: false,
        };
        self.vehicles.insert(vehicle, slot);
    }

    fn take(&mut self, names: Vec<String>) -> Vec<(String, T)> {
        names
            .into_iter()
            .filter_map(|name| {
                let slot = self.vehicles.remove(&name)?;
                Some((name, slot.value))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Admits `vehicle` the way the node does: touch, else make room and insert.
    fn admit(slots: &mut Slots<u32>, vehicle: &str, now: Instant) -> Result<Vec<String>, Full> {
        if slots.touch(vehicle, now).is_some() {
            return Ok(Vec::new());
        }
        let gone = slots.make_room(now)?;
        slots.insert(vehicle.to_owned(), 0, now);
        Ok(gone.into_iter().map(|(name, _)| name).collect())
    }

    #[test]
    fn a_storm_of_unproven_namespaces_never_locks_out_a_new_vehicle() {
        let t0 = Instant::now();
        let mut slots = Slots::new(256, VEHICLE_IDLE);
        admit(&mut slots, "ugv1", t0).unwrap();
        slots.prove("ugv1");
        // 300 junk namespaces, one camera_info each (the storm): before, the 256th
        // filled the node and every later vehicle was refused for good.
        for i in 0..300u64 {
            let at = t0 + Duration::from_millis(i);
            admit(&mut slots, &format!("junk{i}"), at).expect("junk evicts junk");
        }
        assert_eq!(slots.len(), 256);
        let at = t0 + Duration::from_millis(400);
        let gone = admit(&mut slots, "ugv2", at).expect("a real vehicle is admitted");
        assert_eq!(
            gone,
            ["junk45"],
            "the unproven vehicle heard least recently"
        );
        assert!(
            slots.touch("ugv1", at).is_some(),
            "the proven vehicle stays"
        );
    }

    #[test]
    fn proven_vehicles_are_not_evicted_but_expire_when_quiet() {
        let t0 = Instant::now();
        let mut slots = Slots::new(2, Duration::from_secs(10));
        admit(&mut slots, "a", t0).unwrap();
        admit(&mut slots, "b", t0).unwrap();
        slots.prove("a");
        slots.prove("b");
        let soon = t0 + Duration::from_secs(5);
        assert_eq!(admit(&mut slots, "c", soon), Err(Full));
        // `a` keeps talking, `b` goes quiet: `b` expires and `c` takes its slot.
        slots.touch("a", soon);
        let later = t0 + Duration::from_secs(12);
        assert_eq!(admit(&mut slots, "c", later).unwrap(), ["b"]);
        assert!(slots.touch("a", later).is_some());
        // A quiet table empties by itself.
        let gone = slots.expire(later + Duration::from_secs(10));
        assert_eq!(gone.len(), 2);
        assert!(slots.is_empty());
    }
}

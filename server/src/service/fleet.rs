//! The fleet: many servers on one Zenoh network, each vehicle served by exactly one.
//!
//! There is no coordinator. Every server declares a Zenoh liveliness token
//! ([`Member::token_key`]: `farsight/@servers/<id>/<workers>[/<vehicles>]`) and watches
//! the others' tokens; the set of live tokens is the fleet.
//!
//! **Ownership rule.** A vehicle belongs to the live server, among those whose
//! `zenoh_vehicles` expression takes it, with the highest *weighted rendezvous score*
//! ([`score`]): `workers / -ln(u)`, where `u` in (0, 1) is a stable hash of the server id
//! and the vehicle name. Every server computes the same owner from the same set of
//! tokens, with no message exchanged; a server joining takes from each other server only
//! the vehicles it now wins, and a server leaving hands only its own vehicles on, each to
//! its runner-up; a server's expected share is its workers over the fleet's total.
//!
//! Every server receives every frame (its subscriber matches them all) and drops, before
//! decoding, the frames of vehicles it does not own; queries likewise (the client sends
//! them to every queryable and takes the one answer). A lone server owns every vehicle
//! its expression takes.
//!
//! **Membership changes.** A server learns of a departure when its token disappears:
//! at once when the process dies on a host that closes its sockets (kill -9), after the
//! Zenoh lease when the host or the network goes silent. Until then the departed
//! server's vehicles have no live owner and their frames are lost (counted nowhere but
//! in the vehicle's sequence numbers). A server joining starts taking its vehicles
//! as soon as it knows the fleet, while the previous owners stop when its token reaches
//! them: in between, a frame may be processed twice. Both windows are the propagation
//! time of a liveliness token, milliseconds on a LAN. Each server counts the vehicles
//! it gained and lost (`farsight_ownership_changes_total`) and the frames it left to
//! their owner (`farsight_dropped_frames_total{reason="not_owned"}`).

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinHandle;
use zenoh::Session;
use zenoh::key_expr::{OwnedKeyExpr, keyexpr};
use zenoh::sample::{Sample, SampleKind};

use farsight_proto::keys::{self, Channel, vehicle_of};

use super::metrics::{DropReason, Metrics};
use super::vehicles::vehicles_filter;
use farsight_core::model_bank::ModelBank;

/// Every server's liveliness token.
pub use farsight_proto::keys::SERVERS_KEYS;
/// The key expression prefix of the servers' liveliness tokens.
pub use farsight_proto::keys::SERVERS_PREFIX;
/// How long a joining server waits for the current tokens.
const JOIN_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a starting server looks for a live server of its id (per step).
pub const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// One server of the fleet, as its liveliness token describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Member {
    /// The server's id (its Zenoh session id).
    pub id: String,
    /// Its worker threads: the weight of its share.
    pub workers: u32,
    /// The vehicles it takes (`zenoh_vehicles`); `None` for every vehicle.
    pub vehicles: Option<OwnedKeyExpr>,
}

impl Member {
    /// The liveliness token key: `farsight/@servers/<id>/<workers>`, followed by
    /// `/<vehicles as hex>` when the server takes only some vehicles
    /// ([`keys::server_token_key`]).
    pub fn token_key(&self) -> String {
        keys::server_token_key(
            &self.id,
            self.workers,
            self.vehicles.as_ref().map(|v| v.as_str()),
        )
    }

    /// The member a token key describes, or `None` for a key of another shape
    /// ([`keys::parse_server_token`]) or whose vehicles are not a `zenoh_vehicles`
    /// expression.
    pub fn from_token_key(key: &str) -> Option<Member> {
        let token = keys::parse_server_token(key)?;
        let vehicles = match token.vehicles {
            None => None,
            Some(expr) => Some(vehicles_filter(&expr).ok()?),
        };
        Some(Member {
            id: token.id,
            workers: token.workers,
            vehicles,
        })
    }

    /// Whether this server takes `vehicle` at all (its `zenoh_vehicles` expression).
    pub fn takes(&self, vehicle: &str) -> bool {
        match &self.vehicles {
            None => true,
            Some(filter) => keyexpr::new(vehicle).is_ok_and(|v| filter.intersects(v)),
        }
    }
}

/// A stable 64-bit hash of (server id, vehicle): FNV-1a over both, separated, then the
/// splitmix64 finalizer to spread the bits. Stable across processes, platforms and
/// Rust versions (std's hasher is not): changing it moves vehicles between servers of
/// a fleet running mixed versions.
fn hash(id: &str, vehicle: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in id.bytes().chain([0xff]).chain(vehicle.bytes()) {
        h ^= u64::from(byte);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// The weighted rendezvous score of `member` for `vehicle`: `workers / -ln(u)` with
/// `u = hash(id, vehicle)` mapped into (0, 1). The highest score wins; with this form a
/// server wins a share of the vehicles proportional to its weight (the logarithmic
/// method of weighted rendezvous hashing).
pub fn score(member: &Member, vehicle: &str) -> f64 {
    let u = ((hash(&member.id, vehicle) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    f64::from(member.workers) / -u.ln()
}

/// The owner of `vehicle` among `members`: the highest [`score`] among those that take
/// the vehicle (ties, which need equal hashes, go to the larger id). `None` when no
/// member takes it.
pub fn owner<'a>(
    members: impl IntoIterator<Item = &'a Member>,
    vehicle: &str,
) -> Option<&'a Member> {
    members
        .into_iter()
        .filter(|m| m.takes(vehicle))
        .map(|m| (score(m, vehicle), m))
        .max_by(|(a, ma), (b, mb)| a.total_cmp(b).then_with(|| ma.id.cmp(&mb.id)))
        .map(|(_, m)| m)
}

#[derive(Debug, Default)]
struct View {
    /// Live servers by id, this one included.
    members: BTreeMap<String, Member>,
    /// Vehicles seen so far (at most [`MAX_SEEN_VEHICLES`]), and whether this server
    /// owned each at the last change.
    seen: HashMap<String, bool>,
}

/// Most vehicles a server remembers for counting ownership changes: names are chosen by
/// clients, so the map is bounded; vehicles beyond it are served as any other, only
/// their moves are not counted in `farsight_ownership_changes_total` (nor their past
/// models dropped on a move: the model memory bounds and ages those on its own).
pub const MAX_SEEN_VEHICLES: usize = 65_536;

/// This server's view of the fleet: who is alive, and so which vehicles are its own.
#[derive(Debug)]
pub struct Fleet {
    me: Member,
    view: Mutex<View>,
    metrics: Arc<Metrics>,
    memory: Arc<ModelBank>,
}

impl Fleet {
    /// A fleet of one: `me`. A vehicle that moves to another server has its past models
    /// dropped from `memory` (its new owner starts an empty bank).
    pub fn new(me: Member, metrics: Arc<Metrics>, memory: Arc<ModelBank>) -> Self {
        let mut view = View::default();
        view.members.insert(me.id.clone(), me.clone());
        metrics.fleet_servers(1);
        Fleet {
            me,
            view: Mutex::new(view),
            metrics,
            memory,
        }
    }

    fn lock(&self) -> MutexGuard<'_, View> {
        // Nothing panics while holding the lock; the view stays consistent.
        self.view.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// This server.
    pub fn me(&self) -> &Member {
        &self.me
    }

    /// The key expression of the pub/sub frames this server takes.
    pub fn frame_keys(&self) -> String {
        Channel::Frame.key(self.vehicles_chunk())
    }

    /// The key expression of the queries this server takes.
    pub fn process_keys(&self) -> String {
        Channel::Process.key(self.vehicles_chunk())
    }

    fn vehicles_chunk(&self) -> &str {
        self.me.vehicles.as_ref().map_or("*", |v| v.as_str())
    }

    /// The live servers, ordered by id.
    pub fn members(&self) -> Vec<Member> {
        self.lock().members.values().cloned().collect()
    }

    /// Whether this server owns `vehicle` now (and remembers the vehicle, so that a
    /// later membership change counts it when it moves).
    pub fn owns(&self, vehicle: &str) -> bool {
        let mut view = self.lock();
        let mine = owner(view.members.values(), vehicle).is_some_and(|m| m.id == self.me.id);
        if view.seen.len() < MAX_SEEN_VEHICLES && !view.seen.contains_key(vehicle) {
            view.seen.insert(vehicle.to_owned(), mine);
        }
        mine
    }

    /// Whether this server takes the frame or query on `key`; one it leaves to another
    /// server is counted as dropped (`not_owned`). A key without a vehicle is taken (and
    /// refused by the decoder).
    pub fn admits(&self, key: &str) -> bool {
        let Some(vehicle) = vehicle_of(key) else {
            return true;
        };
        let mine = self.owns(vehicle);
        if !mine {
            self.metrics.dropped(DropReason::NotOwned);
        }
        mine
    }

    /// Applies a token that appeared (`Put`) or disappeared (`Delete`); this server's own
    /// token and keys of other shapes are ignored.
    pub fn apply(&self, key: &str, kind: SampleKind) {
        let Some(member) = Member::from_token_key(key) else {
            tracing::warn!(key, "ignoring a liveliness token of unknown shape");
            return;
        };
        if member.id == self.me.id {
            return;
        }
        let mut view = self.lock();
        let changed = match kind {
            SampleKind::Put => {
                view.members.insert(member.id.clone(), member.clone()) != Some(member.clone())
            }
            SampleKind::Delete => view.members.remove(&member.id).is_some(),
        };
        if !changed {
            return;
        }
        let View { members, seen } = &mut *view;
        let (mut gained, mut lost) = (0, 0);
        for (vehicle, mine) in seen.iter_mut() {
            let now = owner(members.values(), vehicle).is_some_and(|m| m.id == self.me.id);
            match (*mine, now) {
                (false, true) => gained += 1,
                (true, false) => {
                    lost += 1;
                    self.memory.forget(vehicle);
                }
                _ => {}
            }
            *mine = now;
        }
        self.metrics.ownership_changed(gained, lost);
        self.metrics.fleet_servers(members.len());
        tracing::info!(
            server = %member.id,
            joined = kind == SampleKind::Put,
            servers = members.len(),
            gained,
            lost,
            "fleet membership changed"
        );
    }

    fn apply_sample(&self, sample: &Sample) {
        self.apply(sample.key_expr().as_str(), sample.kind());
    }
}

/// Joins the fleet on `session`: learns the live servers, declares this server's token
/// and keeps `fleet` up to date until `stop` turns true, when the token is withdrawn
/// at once (the others take over while this server drains). The returned task ends then.
pub async fn join(
    session: &Session,
    fleet: Arc<Fleet>,
    mut stop: watch::Receiver<bool>,
) -> zenoh::Result<JoinHandle<()>> {
    // Subscribe first and read the snapshot second; the changes queued meanwhile are
    // applied after the snapshot, so a server that left during the get stays gone.
    let changes = session
        .liveliness()
        .declare_subscriber(SERVERS_KEYS)
        .await?;
    let replies = session
        .liveliness()
        .get(SERVERS_KEYS)
        .timeout(JOIN_TIMEOUT)
        .await?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            let key = sample.key_expr().as_str();
            if Member::from_token_key(key).is_some_and(|m| m.id == fleet.me().id) {
                return Err(format!(
                    "another farsight server already runs with Zenoh id {} (its fleet token \
                     `{key}` is live): ids must be unique",
                    fleet.me().id
                )
                .into());
            }
            fleet.apply_sample(sample);
        }
    }
    let token = session
        .liveliness()
        .declare_token(fleet.me().token_key())
        .await?;
    tracing::info!(
        token = %fleet.me().token_key(),
        servers = fleet.members().len(),
        "joined the fleet"
    );
    Ok(tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = stop.wait_for(|s| *s) => break,
                sample = changes.recv_async() => match sample {
                    Ok(sample) => fleet.apply_sample(&sample),
                    Err(_) => break,
                },
            }
        }
        if let Err(e) = token.undeclare().await {
            tracing::warn!("withdrawing the fleet token failed: {e}");
        }
    }))
}

/// Before a session of `config` opens: the live fleet token of another server with
/// `config`'s id, if there is one, with the id. Zenoh cannot be asked with that id
/// itself (a router takes a second session of one id for a new link of the first, or
/// refuses it: "Unable to connect to any of [...]", the cause only in a WARN line), so a
/// probe session with a random id, a client of the same connect endpoints, reads the
/// fleet's tokens for at most [`PROBE_TIMEOUT`] a step. Without connect endpoints there
/// is nobody to ask.
pub async fn token_of_same_id(config: &zenoh::Config) -> Option<(String, String)> {
    let connect = config.get_json("connect/endpoints").ok()?;
    if connect
        .trim_matches(|c: char| c.is_whitespace() || c == '[' || c == ']')
        .is_empty()
    {
        return None;
    }
    let id = config.get_json("id").ok()?.trim_matches('"').to_owned();
    let mut probe = config.clone();
    probe
        .insert_json5("id", &format!("\"{}\"", random_id()))
        .ok()?;
    probe.insert_json5("mode", "\"client\"").ok()?;
    probe.insert_json5("listen/endpoints", "[]").ok()?;
    let session = tokio::time::timeout(PROBE_TIMEOUT, zenoh::open(probe))
        .await
        .ok()?
        .ok()?;
    let key = keys::server_tokens_of(&id);
    let found = async {
        let replies = session
            .liveliness()
            .get(&key)
            .timeout(PROBE_TIMEOUT)
            .await
            .ok()?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                return Some(sample.key_expr().as_str().to_owned());
            }
        }
        None
    }
    .await;
    let _ = session.close().await;
    found.map(|token| (id, token))
}

/// A random Zenoh id (32 hex digits, the first not zero).
fn random_id() -> String {
    use std::hash::{BuildHasher, RandomState};
    let state = RandomState::new();
    format!(
        "{:016x}{:016x}",
        state.hash_one(1u8) | (1 << 63),
        state.hash_one(2u8)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn member(id: &str, workers: u32) -> Member {
        Member {
            id: id.into(),
            workers,
            vehicles: None,
        }
    }

    fn vehicles(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("ugv{i}")).collect()
    }

    fn owners(members: &[Member], vehicles: &[String]) -> Vec<String> {
        vehicles
            .iter()
            .map(|v| owner(members, v).unwrap().id.clone())
            .collect()
    }

    #[test]
    fn every_ordering_of_the_members_gives_the_same_owner() {
        let a = [member("a1", 2), member("b2", 1), member("c3", 3)];
        let b = [a[2].clone(), a[0].clone(), a[1].clone()];
        let c = [a[1].clone(), a[2].clone(), a[0].clone()];
        let vs = vehicles(500);
        assert_eq!(owners(&a, &vs), owners(&b, &vs));
        assert_eq!(owners(&a, &vs), owners(&c, &vs));
        // The hash is part of the protocol: pinned (computed independently in Python).
        assert_eq!(hash("a1", "ugv1"), 0x3dce_1070_1ac0_14a6);
        assert_ne!(hash("a", "1ugv1"), hash("a1", "ugv1"));
    }

    #[test]
    fn shares_follow_the_workers() {
        let members = [member("light", 1), member("heavy", 3)];
        let vs = vehicles(20_000);
        let heavy = owners(&members, &vs)
            .iter()
            .filter(|id| *id == "heavy")
            .count();
        let share = heavy as f64 / vs.len() as f64;
        assert!((share - 0.75).abs() < 0.015, "heavy share {share}");
        let equal = [member("x", 2), member("y", 2), member("z", 2)];
        for id in ["x", "y", "z"] {
            let n = owners(&equal, &vs).iter().filter(|o| *o == id).count();
            let share = n as f64 / vs.len() as f64;
            assert!((share - 1.0 / 3.0).abs() < 0.015, "{id}: {share}");
        }
    }

    #[test]
    fn a_join_or_a_departure_moves_only_what_it_must() {
        let three = [member("s1", 2), member("s2", 2), member("s3", 2)];
        let four = [three.to_vec(), vec![member("s4", 2)]].concat();
        let vs = vehicles(4000);
        let before = owners(&three, &vs);
        let after = owners(&four, &vs);
        let mut moved = 0;
        for (b, a) in before.iter().zip(&after) {
            if b != a {
                assert_eq!(a, "s4", "a join moves vehicles only to the newcomer");
                moved += 1;
            }
        }
        let share = moved as f64 / vs.len() as f64;
        assert!((share - 0.25).abs() < 0.03, "moved {share}");
        // s2 leaves: only its vehicles move.
        let two = [three[0].clone(), three[2].clone()];
        let left = owners(&two, &vs);
        for (b, a) in before.iter().zip(&left) {
            if b != "s2" {
                assert_eq!(
                    a, b,
                    "a departure moves only the departed server's vehicles"
                );
            }
        }
    }

    #[test]
    fn vehicle_expressions_limit_what_a_server_takes() {
        let north = Member {
            vehicles: Some(vehicles_filter("ugv-north-*").unwrap()),
            ..member("n", 8)
        };
        assert_eq!(north.vehicles.as_ref().unwrap().as_str(), "ugv-north-$*");
        assert!(north.takes("ugv-north-1") && !north.takes("ugv-south-1"));
        let members = [north.clone(), member("any", 1)];
        assert_eq!(owner(&members, "ugv-south-1").unwrap().id, "any");
        assert_eq!(owner(std::slice::from_ref(&north), "ugv-south-1"), None);
        for m in [north, member("0123abcd", 3)] {
            assert_eq!(Member::from_token_key(&m.token_key()), Some(m.clone()));
        }
        for bad in [
            "farsight/@servers/x",
            "farsight/@servers/x/0",
            "farsight/@servers/x/2/zz",
            "farsight/@servers/x/2/61/extra",
            "farsight/other/x/2",
        ] {
            assert_eq!(Member::from_token_key(bad), None, "{bad}");
        }
    }

    #[test]
    fn the_view_follows_tokens_and_counts_moved_vehicles() {
        let metrics = Arc::new(Metrics::default());
        let memory = Arc::new(ModelBank::default());
        let fleet = Fleet::new(member("me", 1), Arc::clone(&metrics), Arc::clone(&memory));
        let vs = vehicles(200);
        assert!(
            vs.iter().all(|v| fleet.owns(v)),
            "alone, it owns everything"
        );
        let now = std::time::Instant::now();
        for v in &vs {
            memory.store(v, farsight_core::model_bank::testing::model(4), 10, now);
        }
        let other = member("other", 1);
        fleet.apply(&other.token_key(), SampleKind::Put);
        let kept = vs.iter().filter(|v| fleet.owns(v)).count();
        assert!((60..140).contains(&kept), "kept {kept} of 200");
        // The vehicles that moved lost their past models; the others kept theirs.
        for v in &vs {
            assert_eq!(
                memory.recall(v, now).len(),
                usize::from(fleet.owns(v)),
                "{v}"
            );
        }
        let moved = vs.iter().find(|v| !fleet.owns(v)).unwrap();
        assert!(!fleet.admits(&Channel::Frame.key(moved)));
        fleet.apply(&other.token_key(), SampleKind::Delete);
        assert!(vs.iter().all(|v| fleet.owns(v)));
        fleet.apply(&fleet.me().token_key(), SampleKind::Delete);
        assert_eq!(fleet.members().len(), 1, "its own token is ignored");
        let text = metrics.render(0, 0, 1);
        let lost = 200 - kept;
        assert!(
            text.contains(&format!(
                "farsight_ownership_changes_total{{change=\"lost\"}} {lost}\n"
            )),
            "{text}"
        );
        assert!(
            text.contains(&format!(
                "farsight_ownership_changes_total{{change=\"gained\"}} {lost}\n"
            )),
            "{text}"
        );
        assert!(text.contains("farsight_dropped_frames_total{reason=\"not_owned\"} 1\n"));
        assert!(text.contains("farsight_fleet_servers 1\n"));
    }

    #[test]
    fn the_vehicles_remembered_are_bounded_whatever_names_clients_send() {
        let metrics = Arc::new(Metrics::default());
        let fleet = Fleet::new(member("me", 1), metrics, Arc::default());
        for i in 0..100_000 {
            assert!(fleet.owns(&format!("v{i}")), "alone, it owns every vehicle");
        }
        assert_eq!(fleet.lock().seen.len(), MAX_SEEN_VEHICLES);
        // Membership changes still count the remembered ones, and serve the rest.
        fleet.apply(&member("other", 1).token_key(), SampleKind::Put);
        let owned = (0..100_000)
            .filter(|i| fleet.owns(&format!("v{i}")))
            .count();
        assert!((30_000..70_000).contains(&owned), "{owned}");
    }
}

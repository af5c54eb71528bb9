//! [`Ros2Client`]: frames to farsight's ROS 2 node the way a robot running rmw_zenoh
//! sends them: CDR `sensor_msgs/Image`, `CameraInfo` and `stereo_msgs/DisparityImage` on
//! rmw_zenoh's keys under `/<vehicle>/`, with a ROS 2 node's liveliness tokens, and the
//! answer read back from `/<vehicle>/farsight/{stats,mask,costmap}`.
//!
//! ROS 2 topics carry no parameter overrides: the node runs every frame with the
//! server's parameters. A frame's answer is the stats message and the mask with the
//! frame's stamp, and the grid with that stamp when there is one (the server publishes
//! it first, reliably). The mask is best effort: it can be lost while the stats arrive,
//! so the frame is sent again until both have come.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use farsight_proto::ros2::convert::{self, FrameMessages};
use farsight_proto::ros2::msg::{Image, Message, OccupancyGrid, StringMsg, from_cdr, to_cdr};
use farsight_proto::ros2::names::{self, Input, Output, Ros2Names, TopicType};
use farsight_proto::{Frame, FrameResult};
use tokio::sync::Mutex;
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::zenoh::ZenohError;

/// The node's name (`ros2 node list` shows it).
pub const NODE_NAME: &str = "farsight_replay";
/// The camera frame of the images sent.
const CAMERA_FRAME: &str = "camera";
/// How long one publication of a frame waits for its answer before it is sent again
/// (routes to a fresh subscription take a moment, and a best-effort mask can be lost).
const ATTEMPT_WAIT: Duration = Duration::from_secs(3);

type Fifo = Subscriber<FifoChannelHandler<Sample>>;

/// One vehicle's answer subscriptions and declared tokens.
struct Vehicle {
    /// Each input publisher's GID, derived from its liveliness token as rmw_zenoh
    /// derives it ([`names::gid_of`]).
    gids: Vec<(Input, [u8; 16])>,
    stats: Fifo,
    masks: Fifo,
    grids: Fifo,
    _tokens: Vec<LivelinessToken>,
}

/// A robot's view of farsight's ROS 2 node, on a Zenoh session.
pub struct Ros2Client {
    session: Session,
    names: Ros2Names,
    timeout: Duration,
    vehicles: Mutex<HashMap<String, std::sync::Arc<Vehicle>>>,
    entities: AtomicUsize,
    /// Each publisher's (data key's) last sequence number, as rmw_zenoh counts them:
    /// per publisher, from 1.
    sequences: std::sync::Mutex<HashMap<String, i64>>,
    /// The last stamp sent, ns; every frame gets a later one.
    last_stamp: AtomicU64,
}

impl Ros2Client {
    /// A client on `session` for the node's `names` (its own tokens name the node
    /// [`NODE_NAME`]), waiting up to `timeout` for each answer.
    pub fn new(session: Session, names: Ros2Names, timeout: Duration) -> Self {
        Ros2Client {
            session,
            names: names.with_node(NODE_NAME),
            timeout,
            vehicles: Mutex::new(HashMap::new()),
            entities: AtomicUsize::new(1),
            sequences: std::sync::Mutex::new(HashMap::new()),
            last_stamp: AtomicU64::new(0),
        }
    }

    fn token(
        &self,
        publisher: bool,
        vehicle: &str,
        suffix: &str,
        topic_type: TopicType,
        qos: names::Qos,
    ) -> String {
        let topic = self.names.topic(vehicle, suffix);
        let entity = self.entities.fetch_add(1, Ordering::Relaxed);
        self.names.endpoint_token(
            self.session.zid(),
            0,
            entity,
            publisher,
            &topic,
            topic_type,
            qos,
        )
    }

    async fn vehicle(&self, vehicle: &str) -> Result<std::sync::Arc<Vehicle>, ZenohError> {
        let mut vehicles = self.vehicles.lock().await;
        if let Some(v) = vehicles.get(vehicle) {
            return Ok(std::sync::Arc::clone(v));
        }
        let z = |e: zenoh::Error| ZenohError::Session(e.to_string());
        let liveliness = self.session.liveliness();
        let mut tokens = Vec::new();
        if vehicles.is_empty() {
            let node = self.names.node_token(self.session.zid(), 0);
            tokens.push(liveliness.declare_token(node).await.map_err(z)?);
        }
        let mut gids = Vec::new();
        for input in Input::ALL {
            let token = self.token(
                true,
                vehicle,
                input.suffix(),
                input.topic_type(),
                input.qos(),
            );
            gids.push((input, names::gid_of(&token)));
            tokens.push(liveliness.declare_token(token).await.map_err(z)?);
        }
        let subscribe = |output: Output| {
            let key = self.names.key(
                &self.names.topic(vehicle, output.suffix()),
                output.topic_type(),
            );
            self.session.declare_subscriber(key)
        };
        let stats = subscribe(Output::Stats).await.map_err(z)?;
        let masks = subscribe(Output::Mask).await.map_err(z)?;
        let grids = subscribe(Output::Costmap).await.map_err(z)?;
        for output in [Output::Stats, Output::Mask, Output::Costmap] {
            let token = self.token(
                false,
                vehicle,
                output.suffix(),
                output.topic_type(),
                output.qos(),
            );
            tokens.push(liveliness.declare_token(token).await.map_err(z)?);
        }
        let declared = std::sync::Arc::new(Vehicle {
            gids,
            stats,
            masks,
            grids,
            _tokens: tokens,
        });
        vehicles.insert(vehicle.to_owned(), std::sync::Arc::clone(&declared));
        Ok(declared)
    }

    async fn put<M: Message>(
        &self,
        vehicle: &str,
        declared: &Vehicle,
        input: Input,
        message: &M,
    ) -> Result<(), ZenohError> {
        let key = self.names.key(
            &self.names.topic(vehicle, input.suffix()),
            input.topic_type(),
        );
        let sequence = {
            let mut sequences = self.sequences.lock().unwrap_or_else(|e| e.into_inner());
            let next = sequences.entry(key.clone()).or_insert(0);
            *next += 1;
            *next
        };
        let gid = declared
            .gids
            .iter()
            .find(|(i, _)| *i == input)
            .map_or([0; 16], |(_, gid)| *gid);
        // The source time of the attachment: when the sample is published, as rmw_zenoh
        // writes it.
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        // As rmw_zenoh sends a keep-last publisher's samples: dropped rather than waited
        // for when the link is congested, best effort as the QoS says.
        let reliability = match input.qos().reliability {
            names::Reliability::Reliable => zenoh::qos::Reliability::Reliable,
            names::Reliability::BestEffort => zenoh::qos::Reliability::BestEffort,
        };
        self.session
            .put(key, to_cdr(message))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .reliability(reliability)
            .attachment(names::attachment(sequence, now, gid))
            .await
            .map_err(|e| ZenohError::Session(e.to_string()))
    }

    async fn send(
        &self,
        vehicle: &str,
        declared: &Vehicle,
        messages: &FrameMessages,
    ) -> Result<(), ZenohError> {
        let v = (vehicle, declared);
        self.put(v.0, v.1, Input::LeftInfo, &messages.left_info)
            .await?;
        self.put(v.0, v.1, Input::RightInfo, &messages.right_info)
            .await?;
        self.put(v.0, v.1, Input::LeftColor, &messages.left).await?;
        if let Some(right) = &messages.right {
            self.put(v.0, v.1, Input::Right, right).await?;
        }
        if let Some(disparity) = &messages.disparity {
            self.put(v.0, v.1, Input::Disparity, disparity).await?;
        }
        Ok(())
    }

    /// A stamp later than every one sent before (the node keeps only the latest pair).
    fn next_stamp(&self) -> u64 {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let previous = self
            .last_stamp
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |last| {
                Some(now.max(last + 1))
            })
            .expect("the update always succeeds");
        now.max(previous + 1)
    }

    /// Publishes `frame` as ROS 2 topics and returns the node's answer (its `seq` and
    /// `vehicle` the frame's).
    pub async fn process(&self, frame: &Frame) -> Result<FrameResult, ZenohError> {
        farsight_proto::validate_vehicle(&frame.vehicle)?;
        if !frame.overrides.is_empty() {
            return Err(ZenohError::Api {
                code: "unprocessable".into(),
                message: "ROS 2 topics carry no parameter overrides; set them on the server".into(),
            });
        }
        let vehicle = self.vehicle(&frame.vehicle).await?;
        let stamp = self.next_stamp();
        let messages = convert::frame_messages(frame, stamp, CAMERA_FRAME, u64::MAX)
            .map_err(|e| ZenohError::Decode(e.to_string()))?;
        let deadline = Instant::now() + self.timeout;
        // The stats and the mask of this stamp, kept across attempts: the mask is best
        // effort and can be lost (dropped under congestion) even when the stats arrive.
        let mut stats = None;
        let mut mask = None;
        let (stats, mask) = loop {
            self.send(&frame.vehicle, &vehicle, &messages).await?;
            let wait = ATTEMPT_WAIT.min(deadline.saturating_duration_since(Instant::now()));
            let answer = async {
                while stats.is_none() || mask.is_none() {
                    tokio::select! {
                        sample = vehicle.stats.recv_async(), if stats.is_none() => {
                            let sample = sample.map_err(|e| ZenohError::Session(e.to_string()))?;
                            let message = from_cdr::<StringMsg>(&sample.payload().to_bytes())
                                .map_err(|e| ZenohError::Decode(e.to_string()))?;
                            let got = convert::read_stats(&message)
                                .map_err(|e| ZenohError::Decode(e.to_string()))?;
                            if got.stamp.as_nanos() == stamp {
                                stats = Some(got);
                            }
                        }
                        sample = vehicle.masks.recv_async(), if mask.is_none() => {
                            let sample = sample.map_err(|e| ZenohError::Session(e.to_string()))?;
                            if let Ok(got) = from_cdr::<Image>(&sample.payload().to_bytes())
                                && got.header.stamp.as_nanos() == stamp
                            {
                                mask = Some(got);
                            }
                        }
                    }
                }
                Ok::<_, ZenohError>(())
            };
            if let Ok(answered) = tokio::time::timeout(wait, answer).await {
                answered?;
            }
            match (stats, mask) {
                (Some(stats), Some(mask)) => break (stats, mask),
                (got_stats, got_mask) => (stats, mask) = (got_stats, got_mask),
            }
            if Instant::now() >= deadline {
                let missing = match (&stats, &mask) {
                    (None, None) => "neither the stats nor the mask came",
                    (None, Some(_)) => "the mask came, the stats did not",
                    _ => "the stats came, the mask did not",
                };
                return Err(ZenohError::Lost {
                    waited: self.timeout,
                    missing: missing.to_owned(),
                });
            }
        };
        // The grid went out before the mask and the stats: it is here if it exists.
        let mut grid = None;
        while let Ok(Some(sample)) = vehicle.grids.try_recv() {
            if let Ok(g) = from_cdr::<OccupancyGrid>(&sample.payload().to_bytes())
                && g.header.stamp.as_nanos() == stamp
            {
                grid = Some(g);
            }
        }
        let mut result = convert::result(stats, &mask, grid.as_ref());
        result.seq = frame.seq;
        result.vehicle.clone_from(&frame.vehicle);
        Ok(result)
    }
}

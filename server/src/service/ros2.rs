//! The ROS 2 front end (`ros2_enabled`): farsight as a native ROS 2 node over rmw_zenoh,
//! on the server's Zenoh session, worker pool and limits; no DDS, no bridge. Names, QoS
//! and messages are `farsight_proto::ros2`'s (ROS 2 Jazzy).
//!
//! - **In**, under each vehicle's namespace `/<vehicle>` (after `ros2_namespace`), the
//!   `stereo_image_proc` topics: `left/image_rect_color` (or `left/image_rect`),
//!   `right/image_rect` (or `disparity`, a `stereo_msgs/DisparityImage`),
//!   `left/camera_info`, `right/camera_info`. A left image and a right image (or
//!   disparity) whose header stamps differ by at most `ros2_stamp_tolerance_ms` are one
//!   frame, with the latest `camera_info` of each side (focal length and principal point
//!   from the left `P`, baseline from the right `P`; a disparity image brings its own `f`
//!   and `t`). Frames go latest-wins per vehicle, as Zenoh pub/sub frames do.
//! - **Out**, with the left image's header: `farsight/costmap` (`nav_msgs/OccupancyGrid`,
//!   in `<vehicle>/farsight_ground`, reliable and transient local with depth 1, so a planner that
//!   starts late gets the latest grid), `farsight/mask` (`mono8` label codes), in
//!   image_transport's names the colour mask `farsight/mask/image` (`rgb8`) and the
//!   overlay `farsight/overlay/image/compressed` (JPEG), each drawn only while somebody
//!   subscribes and with its `camera_info` beside it (`farsight/mask/camera_info`,
//!   `farsight/overlay/camera_info`), all best effort, and `farsight/stats`
//!   (`std_msgs/String`, the result's JSON summary); for
//!   Nav2 (`super::ros2_publish`), the ground plane's transform from the left image's
//!   optical frame to `<vehicle>/farsight_ground` on `ros2_tf_topic` (`/tf`; tf2's
//!   broadcaster QoS: reliable, volatile, depth 100), published first, the grid in
//!   that frame (trinary with `ros2_trinary_costmap`), and `farsight/obstacles` and
//!   `farsight/ground` (`sensor_msgs/PointCloud2` in the optical frame, best effort).
//! - **Graph**: the node `farsight` and, per vehicle once it is first heard, its
//!   subscriptions and publishers declare the liveliness tokens rmw_zenoh declares, so
//!   `ros2 node list` and `ros2 topic list` show them; every sample carries rmw_zenoh's
//!   attachment (sequence number, time, publisher GID).
//! - **In, fair per vehicle** (`super::ros2_inbox`): each sample waits in its vehicle's
//!   queue (the latest 2 a topic), and vehicles take turns, proven ones and new
//!   namespaces in alternation, so no namespace pushes out or starves another's.
//! - **On Zenoh as rmw_zenoh**: every publisher drops under congestion (rmw_zenoh blocks
//!   only for reliable keep-all), best-effort topics are best effort, GIDs are the XXH3
//!   of the liveliness token.
//! - **Bounds**: payloads over `max_body_bytes` and images over `max_pixels` are refused
//!   before they are decoded or copied; at most [`MAX_VEHICLES`] vehicles, a vehicle
//!   unheard for [`VEHICLE_IDLE`] forgotten and, when the node is full, a namespace that
//!   never completed a pair giving way to a new one (`super::ros2_slots`); at most
//!   [`PENDING_PER_SIDE`] unmatched images a side per vehicle and [`PENDING_BYTES`] over
//!   all (the oldest go first). Refused messages (unsupported encodings, bad calibration,
//!   bad CDR) are logged and counted in `farsight_errors_total{transport="ros2"}`.
//! - In a fleet only the vehicle's owner (`super::fleet`) processes and publishes.
//! - The async runtime only moves bytes: CDR decoding, pixel copies and the outputs'
//!   drawing and encoding run on blocking threads, while the loop pairs messages and
//!   queues frames in the order the samples arrived. A finished frame takes the path of
//!   every transport, [`super::finish`].

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use farsight_proto::ros2::convert;
use farsight_proto::ros2::msg::{
    CameraInfo, CompressedImage, DisparityImage, Header, Image, Time, from_cdr, to_cdr,
};
use farsight_proto::ros2::names::{
    self, Durability, Input, Output, Qos, Reliability, Ros2Names, TopicType,
};
use farsight_proto::{Frame, FrameImages, FrameResult, ImageData};
use tokio::sync::watch;
use tokio::task::{JoinHandle, JoinSet};
use zenoh::Session;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

use super::codec::{check_payload, off_runtime};
use super::config::Ros2Config;
use super::error::{ApiError, ErrorCode};
use super::finish::{Latency, Recipient, finish_latest, unanswered};
use super::fleet::Fleet;
use super::metrics::{DropReason, Transport};
use super::ros2_inbox::Inbox;
use super::ros2_publish::{Geometry, nav_messages};
pub use super::ros2_slots::VEHICLE_IDLE;
use super::ros2_slots::{Full, Slots};
use super::state::{ServiceState, refused};

/// Most vehicles the node serves at once (their publishers and tokens stay declared).
pub const MAX_VEHICLES: usize = 256;
/// Most unmatched images kept per side of a vehicle.
pub const PENDING_PER_SIDE: usize = 4;
/// Most bytes of unmatched images kept over all vehicles (256 MiB).
pub const PENDING_BYTES: usize = 256 << 20;
/// rmw_zenoh's heartbeat period of reliable transient-local publishers.
const HEARTBEAT: Duration = Duration::from_millis(500);

/// The right half of a pair.
#[derive(Debug, Clone)]
enum Right {
    Image(Image),
    Disparity(DisparityImage),
}

impl Right {
    fn header(&self) -> &Header {
        match self {
            Right::Image(image) => &image.header,
            Right::Disparity(disparity) => &disparity.header,
        }
    }

    fn bytes(&self) -> usize {
        match self {
            Right::Image(image) => image.data.len(),
            Right::Disparity(disparity) => disparity.image.data.len(),
        }
    }
}

/// One decoded input message.
#[derive(Debug, Clone)]
enum Incoming {
    Left(Image),
    Right(Right),
    LeftInfo(CameraInfo),
    RightInfo(CameraInfo),
}

/// A left image and its right half, stamps matched, with the calibration then known.
#[derive(Debug, Clone)]
struct Pair {
    left: Image,
    right: Right,
    left_info: Option<CameraInfo>,
    right_info: Option<CameraInfo>,
}

/// A vehicle's unmatched images and latest calibration.
#[derive(Debug, Default)]
struct Pending {
    left: VecDeque<Image>,
    right: VecDeque<Right>,
    left_info: Option<CameraInfo>,
    right_info: Option<CameraInfo>,
}

/// Stamp matching for every vehicle, bounded in vehicles and bytes.
#[derive(Debug)]
struct Pairing {
    vehicles: HashMap<String, Pending>,
    /// Bytes of the images in every `Pending`.
    bytes: usize,
    tolerance_ns: u64,
}

fn stamp_ns(header: &Header) -> u64 {
    header.stamp.as_nanos()
}

impl Pairing {
    fn new(tolerance: Duration) -> Self {
        Pairing {
            vehicles: HashMap::new(),
            bytes: 0,
            tolerance_ns: tolerance.as_nanos() as u64,
        }
    }

    /// Adds a message of a vehicle already admitted; returns the pair it completes.
    fn add(&mut self, vehicle: &str, message: Incoming) -> Option<Pair> {
        let tolerance = self.tolerance_ns;
        let pending = self.vehicles.entry(vehicle.to_owned()).or_default();
        let near = |a: u64, b: u64| a.abs_diff(b) <= tolerance;
        let (pair, added, freed) = match message {
            Incoming::LeftInfo(info) => {
                pending.left_info = Some(info);
                return None;
            }
            Incoming::RightInfo(info) => {
                pending.right_info = Some(info);
                return None;
            }
            Incoming::Left(left) => {
                let at = stamp_ns(&left.header);
                match pending
                    .right
                    .iter()
                    .position(|r| near(stamp_ns(r.header()), at))
                {
                    Some(i) => {
                        // Everything up to the match is older: it can no longer win.
                        let mut freed: usize = pending.right.drain(..i).map(|r| r.bytes()).sum();
                        let right = pending.right.pop_front().expect("position is in range");
                        freed += right.bytes();
                        freed += drain_older(&mut pending.left, at);
                        (Some((left, right)), 0, freed)
                    }
                    None => {
                        let added = left.data.len();
                        pending.left.push_back(left);
                        let freed = if pending.left.len() > PENDING_PER_SIDE {
                            pending.left.pop_front().map_or(0, |l| l.data.len())
                        } else {
                            0
                        };
                        (None, added, freed)
                    }
                }
            }
            Incoming::Right(right) => {
                let at = stamp_ns(right.header());
                match pending
                    .left
                    .iter()
                    .position(|l| near(stamp_ns(&l.header), at))
                {
                    Some(i) => {
                        let mut freed: usize = pending.left.drain(..i).map(|l| l.data.len()).sum();
                        let left = pending.left.pop_front().expect("position is in range");
                        freed += left.data.len();
                        let older = pending
                            .right
                            .iter()
                            .take_while(|r| stamp_ns(r.header()) < at);
                        let count = older.count();
                        freed += pending
                            .right
                            .drain(..count)
                            .map(|r| r.bytes())
                            .sum::<usize>();
                        (Some((left, right)), 0, freed)
                    }
                    None => {
                        let added = right.bytes();
                        pending.right.push_back(right);
                        let freed = if pending.right.len() > PENDING_PER_SIDE {
                            pending.right.pop_front().map_or(0, |r| r.bytes())
                        } else {
                            0
                        };
                        (None, added, freed)
                    }
                }
            }
        };
        self.bytes = self.bytes + added - freed;
        let pair = pair.map(|(left, right)| Pair {
            left,
            right,
            left_info: pending.left_info.clone(),
            right_info: pending.right_info.clone(),
        });
        self.shed();
        pair
    }

    /// Forgets `vehicle`'s unmatched images and calibration (it lost its slot).
    fn forget(&mut self, vehicle: &str) {
        if let Some(pending) = self.vehicles.remove(vehicle) {
            let left: usize = pending.left.iter().map(|l| l.data.len()).sum();
            let right: usize = pending.right.iter().map(|r| r.bytes()).sum();
            self.bytes -= left + right;
        }
    }

    /// Drops the oldest unmatched images of the fullest vehicles until the budget holds.
    fn shed(&mut self) {
        while self.bytes > PENDING_BYTES {
            let Some(pending) = self
                .vehicles
                .values_mut()
                .max_by_key(|p| p.left.len() + p.right.len())
            else {
                return;
            };
            let freed = if pending.left.len() >= pending.right.len() {
                pending.left.pop_front().map(|l| l.data.len())
            } else {
                pending.right.pop_front().map(|r| r.bytes())
            };
            match freed {
                Some(bytes) => self.bytes -= bytes,
                None => return,
            }
        }
    }
}

/// Removes the images older than `at` from the front of `queue`; their bytes.
fn drain_older(queue: &mut VecDeque<Image>, at: u64) -> usize {
    let count = queue
        .iter()
        .take_while(|l| stamp_ns(&l.header) < at)
        .count();
    queue.drain(..count).map(|l| l.data.len()).sum()
}

/// The frame of a pair: raw images, the camera from the calibration.
fn frame_of(vehicle: &str, seq: u64, pair: &Pair, max_pixels: u64) -> Result<Frame, ApiError> {
    let bad = |e: convert::InputError| ApiError::new(ErrorCode::Unprocessable, e.to_string());
    let left = convert::image_data(&pair.left, max_pixels).map_err(bad)?;
    let (camera, images) = match &pair.right {
        Right::Image(right) => {
            let (Some(left_info), Some(right_info)) = (&pair.left_info, &pair.right_info) else {
                return Err(ApiError::new(
                    ErrorCode::Unprocessable,
                    "a stereo pair arrived before both left/camera_info and right/camera_info",
                ));
            };
            let camera = convert::stereo_camera(left_info, right_info).map_err(bad)?;
            let right = convert::image_data(right, max_pixels).map_err(bad)?;
            (camera, FrameImages::Stereo { left, right })
        }
        Right::Disparity(disparity) => {
            let camera = convert::disparity_camera(
                disparity,
                pair.left_info.as_ref(),
                pair.right_info.as_ref(),
            )
            .map_err(bad)?;
            let disparity = convert::disparity_data(disparity, max_pixels).map_err(bad)?;
            (
                camera,
                FrameImages::Disparity {
                    image: left,
                    disparity,
                },
            )
        }
    };
    Ok(Frame {
        vehicle: vehicle.to_owned(),
        seq,
        timestamp_ns: stamp_ns(&pair.left.header),
        camera,
        images,
        overrides: Default::default(),
    })
}

/// One publisher of a vehicle's output, with its rmw_zenoh identity.
struct Publisher {
    inner: AdvancedPublisher<'static>,
    gid: [u8; 16],
    sequence: AtomicI64,
    _token: LivelinessToken,
}

impl Publisher {
    /// Publishes one message, already CDR-encoded.
    async fn publish(&self, cdr: Vec<u8>) {
        let sequence = self.sequence.fetch_add(1, Ordering::Relaxed) + 1;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let put = self
            .inner
            .put(cdr)
            .attachment(names::attachment(sequence, now, self.gid))
            .await;
        if let Err(e) = put {
            tracing::error!(key = %self.inner.key_expr(), "publishing failed: {e}");
        }
    }

    async fn has_subscribers(&self) -> bool {
        self.inner
            .matching_status()
            .await
            .is_ok_and(|status| status.matching())
    }
}

/// What the node declared for one vehicle: its publishers, and its subscriptions'
/// tokens.
struct Outputs {
    costmap: Publisher,
    mask: Publisher,
    mask_image: Publisher,
    mask_info: Publisher,
    overlay: Publisher,
    overlay_info: Publisher,
    stats: Publisher,
    obstacles: Publisher,
    ground: Publisher,
    _subscription_tokens: Vec<LivelinessToken>,
}

impl Outputs {
    /// Publishes a result on every output with the left image's `header`; the overlay
    /// only when `left` is given and the colour mask only when `colour` (somebody
    /// subscribes to them), each with its `camera_info`. The messages are drawn and
    /// encoded off the runtime, then published in order: transform, grid, clouds, mask,
    /// colour mask, overlay, stats.
    async fn publish(&self, topics: Topics, result: FrameResult) {
        let Topics {
            vehicle,
            header,
            left,
            jpeg_quality,
            max_pixels,
            geometry,
            trinary,
            tf,
            colour,
            ..
        } = topics;
        let encoded = off_runtime(move || {
            let nav = geometry
                .as_ref()
                .map(|geometry| nav_messages(&result, geometry, &header, &vehicle, trinary));
            let codes = convert::mask_image(&result, &header);
            let mask = to_cdr(&codes);
            // The drawn images' camera: the frame's, at the result's size.
            let info = geometry.as_ref().map(|geometry| {
                to_cdr(&convert::image_camera_info(
                    &geometry.camera,
                    result.width,
                    result.height,
                    &header,
                ))
            });
            let colour = colour.then(|| to_cdr(&convert::mask_colour(&codes)));
            let overlay = left.map(|image| {
                farsight_core::render::image_overlay(&image, &result.mask, jpeg_quality, max_pixels)
                    .map(|overlay| {
                        to_cdr(&CompressedImage {
                            header: header.clone(),
                            format: "jpeg".to_owned(),
                            data: overlay.jpeg,
                        })
                    })
            });
            let stats = to_cdr(&convert::stats(&result, &header));
            (nav, mask, info, colour, overlay, stats)
        })
        .await;
        let Ok((nav, mask, info, colour, overlay, stats)) = encoded else {
            return;
        };
        // The transform first, so that the grid and the clouds find it.
        if let Some(nav) = nav {
            if let Some(transform) = nav.tf {
                tf.publish(transform).await;
            }
            if let Some(costmap) = nav.costmap {
                self.costmap.publish(costmap).await;
            }
            self.obstacles.publish(nav.obstacles).await;
            self.ground.publish(nav.ground).await;
        }
        self.mask.publish(mask).await;
        if let Some(colour) = colour {
            if let Some(info) = &info {
                self.mask_info.publish(info.clone()).await;
            }
            self.mask_image.publish(colour).await;
        }
        match overlay {
            Some(Ok(overlay)) => {
                if let Some(info) = info {
                    self.overlay_info.publish(info).await;
                }
                self.overlay.publish(overlay).await;
            }
            Some(Err(e)) => tracing::warn!("drawing an overlay failed: {e}"),
            None => {}
        }
        // Last, so that a client that sees the stats has had the frame's other outputs.
        self.stats.publish(stats).await;
    }
}

/// A frame's recipients over ROS 2: the subscribers of its vehicle's outputs.
struct Topics {
    outputs: Arc<Outputs>,
    vehicle: String,
    /// The left image's header, which every output carries.
    header: Header,
    /// The left image, when somebody subscribes to the overlay.
    left: Option<ImageData>,
    /// Whether somebody subscribes to the colour mask.
    colour: bool,
    jpeg_quality: u8,
    max_pixels: u64,
    /// The frame's camera and disparity, for the transform and the clouds.
    geometry: Option<Geometry>,
    /// Whether the grid goes out trinary.
    trinary: bool,
    /// The node's transform publisher.
    tf: Arc<Publisher>,
}

impl Recipient for Topics {
    type Answer = ();

    fn unanswered_key(&self) -> Option<&str> {
        Some(&self.vehicle)
    }

    /// Publishes on every output; the answer is out with the stats, the last of them.
    async fn deliver(self, result: FrameResult, latency: Latency<'_>) {
        let outputs = Arc::clone(&self.outputs);
        outputs.publish(self, result).await;
        latency.delivered();
    }
}

/// A vehicle the node serves.
struct Served {
    /// Frames made of its pairs so far.
    seq: u64,
    outputs: Arc<Outputs>,
}

/// The node's identity on the session.
struct Node {
    session: Session,
    names: Ros2Names,
    entities: AtomicUsize,
    /// The transform publisher (one for every vehicle, on `ros2_tf_topic`).
    tf: Arc<Publisher>,
    /// Whether grids go out trinary (`ros2_trinary_costmap`).
    trinary: bool,
}

/// The node's id within its session (it is the session's only ROS 2 node).
const NODE_ID: usize = 0;

impl Node {
    fn next_entity(&self) -> usize {
        self.entities.fetch_add(1, Ordering::Relaxed)
    }

    async fn publisher(&self, vehicle: &str, output: Output) -> zenoh::Result<Publisher> {
        let topic = self.names.topic(vehicle, output.suffix());
        declare_publisher(
            &self.session,
            &self.names,
            self.next_entity(),
            &topic,
            output.topic_type(),
            output.qos(),
        )
        .await
    }
    /// Declares a vehicle's publishers and its subscriptions' tokens.
    async fn vehicle(&self, vehicle: &str) -> zenoh::Result<Outputs> {
        let mut tokens = Vec::new();
        for input in Input::ALL {
            let topic = self.names.topic(vehicle, input.suffix());
            let token = self.names.endpoint_token(
                self.session.zid(),
                NODE_ID,
                self.next_entity(),
                false,
                &topic,
                input.topic_type(),
                input.qos(),
            );
            tokens.push(self.session.liveliness().declare_token(token).await?);
        }
        Ok(Outputs {
            costmap: self.publisher(vehicle, Output::Costmap).await?,
            mask: self.publisher(vehicle, Output::Mask).await?,
            mask_image: self.publisher(vehicle, Output::MaskImage).await?,
            mask_info: self.publisher(vehicle, Output::MaskInfo).await?,
            overlay: self.publisher(vehicle, Output::Overlay).await?,
            overlay_info: self.publisher(vehicle, Output::OverlayInfo).await?,
            stats: self.publisher(vehicle, Output::Stats).await?,
            obstacles: self.publisher(vehicle, Output::Obstacles).await?,
            ground: self.publisher(vehicle, Output::Ground).await?,
            _subscription_tokens: tokens,
        })
    }
}

/// Declares a publisher of `topic` (its data key, its liveliness token as entity
/// `entity` of the node, rmw_zenoh's GID and sequence numbers).
async fn declare_publisher(
    session: &Session,
    ros2_names: &Ros2Names,
    entity: usize,
    topic: &str,
    topic_type: TopicType,
    qos: Qos,
) -> zenoh::Result<Publisher> {
    let key = ros2_names.key(topic, topic_type);
    let token =
        ros2_names.endpoint_token(session.zid(), NODE_ID, entity, true, topic, topic_type, qos);
    let (congestion, reliability) = zenoh_qos(qos);
    let mut builder = session
        .declare_publisher(key)
        .congestion_control(congestion)
        .reliability(reliability)
        .advanced();
    if qos.durability == Durability::TransientLocal {
        builder = builder
            .publisher_detection()
            .cache(CacheConfig::default().max_samples(qos.depth as usize))
            .sample_miss_detection(MissDetectionConfig::default().sporadic_heartbeat(HEARTBEAT));
    }
    let inner = builder.await?;
    let gid = names::gid_of(&token);
    let token = session.liveliness().declare_token(token).await?;
    Ok(Publisher {
        inner,
        gid,
        sequence: AtomicI64::new(0),
        _token: token,
    })
}

/// The Zenoh congestion control and reliability rmw_zenoh gives a publisher of `qos`
/// (`rmw_publisher_data.cpp`): the reliability the QoS names, and `Block` only for a
/// reliable keep-all history, else `Drop` (a full link drops the sample rather than
/// stall the publisher). Every [`Qos`] is keep-last: always `Drop`. Before issue 23 the
/// reliable outputs (grid, stats, transform) blocked.
fn zenoh_qos(qos: Qos) -> (CongestionControl, zenoh::qos::Reliability) {
    let reliability = match qos.reliability {
        Reliability::Reliable => zenoh::qos::Reliability::Reliable,
        Reliability::BestEffort => zenoh::qos::Reliability::BestEffort,
    };
    (CongestionControl::Drop, reliability)
}

/// The running node.
pub struct Ros2FrontEnd {
    loops: JoinSet<()>,
}

impl std::fmt::Debug for Ros2FrontEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2FrontEnd").finish_non_exhaustive()
    }
}

impl Ros2FrontEnd {
    /// Declares the node and its subscriptions on `session` and starts its loop; it stops
    /// taking messages when `stop` turns true.
    pub async fn start(
        session: Session,
        config: Ros2Config,
        state: Arc<ServiceState>,
        fleet: Arc<Fleet>,
        stop: watch::Receiver<bool>,
    ) -> zenoh::Result<Self> {
        let node_token = session
            .liveliness()
            .declare_token(config.names.node_token(session.zid(), NODE_ID))
            .await?;
        // Each sample into its vehicle's queue (`super::ros2_inbox`: fair per vehicle).
        let inbox = Arc::new(Inbox::new(Arc::clone(&state.metrics)));
        let mut subscribers = Vec::new();
        for input in Input::ALL {
            let (inbox, names) = (Arc::clone(&inbox), config.names.clone());
            let subscriber = session
                .declare_subscriber(config.names.input_pattern(input))
                .callback(move |sample| {
                    if let Some(vehicle) = names.vehicle_of(sample.key_expr().as_str()) {
                        let vehicle = vehicle.to_owned();
                        inbox.push(&vehicle, input, sample);
                    }
                })
                .await?;
            subscribers.push(subscriber);
        }
        tracing::info!(
            domain_id = config.names.domain_id(),
            namespace = config.names.node_namespace(),
            "ROS 2 node `farsight` started"
        );
        let tf = declare_publisher(
            &session,
            &config.names,
            NODE_ID + 1,
            &config.tf_topic,
            names::tf_type(),
            names::tf_qos(),
        )
        .await?;
        let node = Arc::new(Node {
            session,
            names: config.names.clone(),
            entities: AtomicUsize::new(NODE_ID + 2),
            tf: Arc::new(tf),
            trinary: config.trinary_costmap,
        });
        let mut loops = JoinSet::new();
        loops.spawn(async move {
            let _node_token = node_token;
            let _subscribers = subscribers;
            run(node, config, state, fleet, &inbox, stop).await;
        });
        Ok(Ros2FrontEnd { loops })
    }

    /// Waits for the loop (after `stop`) and the results it is still publishing; the
    /// node's tokens go with it.
    pub async fn close(mut self) {
        while self.loops.join_next().await.is_some() {}
    }
}

/// Samples decoded at once, ahead of the oldest one not yet paired; and pairs made
/// into frames at once, ahead of the oldest one not yet queued.
pub const DECODE_AHEAD: usize = 4;

/// A sample decoded off the runtime (or why not), with its key, vehicle and arrival.
struct DecodedSample {
    key: String,
    vehicle: String,
    arrived: Instant,
    message: Result<Incoming, ApiError>,
}

/// What the node's loop waits for.
enum Event {
    Decoded(Result<DecodedSample, tokio::task::JoinError>),
    Built(Result<BuiltFrame, tokio::task::JoinError>),
    Sample((Input, Sample)),
}

/// A pair made into a frame and admitted off the runtime (or why not), with where its
/// result goes.
struct BuiltFrame {
    key: String,
    arrived: Instant,
    frame: Result<Frame, ApiError>,
    topics: Topics,
}

/// The node's loop. Decoding CDR and copying pixels run on blocking threads, a few
/// messages at a time ([`DECODE_AHEAD`]); the loop itself pairs the decoded messages and
/// queues the frames in the order the samples arrived, so stamp pairing and latest-wins
/// see them in order.
async fn run(
    node: Arc<Node>,
    config: Ros2Config,
    state: Arc<ServiceState>,
    fleet: Arc<Fleet>,
    inbox: &Inbox,
    mut stop: watch::Receiver<bool>,
) {
    let mut pairing = Pairing::new(config.stamp_tolerance);
    let mut served: Slots<Served> = Slots::new(MAX_VEHICLES, VEHICLE_IDLE);
    let mut publishing = JoinSet::new();
    // Both in arrival order, the oldest first.
    let mut decoding: VecDeque<JoinHandle<DecodedSample>> = VecDeque::new();
    let mut building: VecDeque<JoinHandle<BuiltFrame>> = VecDeque::new();
    loop {
        // What happened, handled after the `select!` (whose state, which borrows `stop`,
        // must not be held across the awaits below).
        let event = tokio::select! {
            _ = stop.wait_for(|s| *s) => break,
            decoded = async {
                decoding.front_mut().expect("guarded: not empty").await
            }, if !decoding.is_empty() => {
                decoding.pop_front();
                Event::Decoded(decoded)
            }
            built = async {
                building.front_mut().expect("guarded: not empty").await
            }, if !building.is_empty() => {
                building.pop_front();
                Event::Built(built)
            }
            next = inbox.next(),
                if decoding.len() < DECODE_AHEAD && building.len() < DECODE_AHEAD =>
            {
                Event::Sample(next)
            }
        };
        match event {
            Event::Decoded(Ok(decoded)) => {
                let task = pair(&node, &state, inbox, &mut pairing, &mut served, decoded).await;
                building.extend(task);
            }
            Event::Decoded(Err(e)) => tracing::error!("decoding a ROS 2 message failed: {e}"),
            Event::Built(Ok(built)) => queue(&state, built, &mut publishing),
            Event::Built(Err(e)) => tracing::error!("making a ROS 2 frame failed: {e}"),
            Event::Sample((input, sample)) => {
                let arrived = Instant::now();
                let key = sample.key_expr().as_str();
                let Some(vehicle) = node.names.vehicle_of(key).map(str::to_owned) else {
                    continue;
                };
                if !fleet.owns(&vehicle) {
                    state.metrics.dropped(DropReason::NotOwned);
                    continue;
                }
                let max_bytes = state.config.max_body_bytes;
                decoding.push_back(tokio::task::spawn_blocking(move || DecodedSample {
                    key: sample.key_expr().as_str().to_owned(),
                    vehicle,
                    arrived,
                    message: decode(input, &sample, max_bytes),
                }));
            }
        }
        // Reap finished publications so the set holds only pending ones.
        while publishing.try_join_next().is_some() {}
    }
    // Messages already received are still decoded and paired, and pairs already made
    // processed and published.
    while let Some(decoded) = decoding.pop_front() {
        match decoded.await {
            Ok(decoded) => {
                let task = pair(&node, &state, inbox, &mut pairing, &mut served, decoded).await;
                building.extend(task);
            }
            Err(e) => tracing::error!("decoding a ROS 2 message failed: {e}"),
        }
    }
    while let Some(built) = building.pop_front() {
        match built.await {
            Ok(built) => queue(&state, built, &mut publishing),
            Err(e) => tracing::error!("making a ROS 2 frame failed: {e}"),
        }
    }
    while publishing.join_next().await.is_some() {}
}

/// Takes a decoded message of `decoded.vehicle` (declaring the vehicle's endpoints when
/// it is new) into the stamp pairing; for the pair it completes, starts making its frame
/// off the runtime.
async fn pair(
    node: &Node,
    state: &Arc<ServiceState>,
    inbox: &Inbox,
    pairing: &mut Pairing,
    served: &mut Slots<Served>,
    decoded: DecodedSample,
) -> Option<JoinHandle<BuiltFrame>> {
    let DecodedSample {
        key,
        vehicle,
        arrived,
        message,
    } = decoded;
    let message = match message {
        Ok(message) => message,
        Err(e) => {
            refuse(state, &key, &e);
            return None;
        }
    };
    // Quiet vehicles expire as the next message of any vehicle arrives.
    for (gone, _) in served.expire(arrived) {
        pairing.forget(&gone);
        inbox.forget(&gone);
    }
    if served.touch(&vehicle, arrived).is_none() {
        if let Err(e) = farsight_proto::validate_vehicle(&vehicle) {
            let e = ApiError::new(ErrorCode::Unprocessable, e.to_string());
            refuse(state, &key, &e);
            return None;
        }
        match served.make_room(arrived) {
            // The vehicles that left: their endpoints go with their `Outputs`.
            Ok(gone) => gone.iter().for_each(|(gone, _)| {
                pairing.forget(gone);
                inbox.forget(gone);
            }),
            Err(Full) => {
                let message = format!(
                    "the node serves {MAX_VEHICLES} vehicles already, each heard within {} s",
                    VEHICLE_IDLE.as_secs()
                );
                refuse(state, &key, &ApiError::new(ErrorCode::Overloaded, message));
                return None;
            }
        }
        match node.vehicle(&vehicle).await {
            Ok(outputs) => {
                let outputs = Arc::new(outputs);
                served.insert(vehicle.clone(), Served { seq: 0, outputs }, arrived);
            }
            Err(e) => {
                tracing::error!(
                    vehicle,
                    "declaring the vehicle's ROS 2 endpoints failed: {e}"
                );
                return None;
            }
        }
    }
    let pair = pairing.add(&vehicle, message)?;
    served.prove(&vehicle);
    inbox.prove(&vehicle);
    let entry = served.touch(&vehicle, arrived).expect("declared above");
    entry.seq += 1;
    let seq = entry.seq;
    let outputs = Arc::clone(&entry.outputs);
    let overlay = outputs.overlay.has_subscribers().await;
    let colour = outputs.mask_image.has_subscribers().await;
    let (tf, trinary) = (Arc::clone(&node.tf), node.trinary);
    let state = Arc::clone(state);
    Some(tokio::task::spawn_blocking(move || {
        let config = &state.config;
        let frame = frame_of(&vehicle, seq, &pair, config.max_pixels)
            .and_then(|frame| state.admit(&frame).map(|()| frame));
        let left = match &frame {
            Ok(frame) if overlay => Some(farsight_core::render::left_image(frame).clone()),
            _ => None,
        };
        let geometry = frame
            .as_ref()
            .ok()
            .map(|frame| Geometry::of(frame, config.max_pixels));
        BuiltFrame {
            key,
            arrived,
            frame,
            topics: Topics {
                outputs,
                vehicle,
                header: pair.left.header,
                left,
                colour,
                jpeg_quality: config.viewer_jpeg_quality,
                max_pixels: config.max_pixels,
                geometry,
                trinary,
                tf,
            },
        }
    }))
}

/// Queues a frame latest-wins; its outputs are published when it comes ([`finish_latest`]
/// with a [`Topics`] recipient).
fn queue(state: &Arc<ServiceState>, built: BuiltFrame, publishing: &mut JoinSet<()>) {
    let BuiltFrame {
        key,
        arrived,
        frame,
        topics,
    } = built;
    let receiver = match frame.and_then(|frame| state.pool.submit_latest(frame).map_err(refused)) {
        Ok(receiver) => receiver,
        Err(e) => {
            refuse(state, &key, &e);
            return;
        }
    };
    let state = Arc::clone(state);
    publishing.spawn(async move {
        let metrics = &state.metrics;
        finish_latest(metrics, Transport::Ros2, arrived, receiver, topics).await;
    });
}

/// Decodes a sample of `input`, refusing payloads over `max_bytes` unread.
fn decode(input: Input, sample: &Sample, max_bytes: usize) -> Result<Incoming, ApiError> {
    let payload = sample.payload();
    check_payload(payload.len(), max_bytes)?;
    let bytes = payload.to_bytes();
    let bad = |e: farsight_proto::ros2::msg::CdrError| {
        ApiError::new(ErrorCode::Undecodable, e.to_string())
    };
    let message = match input {
        Input::LeftColor | Input::LeftMono => Incoming::Left(from_cdr(&bytes).map_err(bad)?),
        Input::Right => Incoming::Right(Right::Image(from_cdr(&bytes).map_err(bad)?)),
        Input::Disparity => Incoming::Right(Right::Disparity(from_cdr(&bytes).map_err(bad)?)),
        Input::LeftInfo => Incoming::LeftInfo(from_cdr(&bytes).map_err(bad)?),
        Input::RightInfo => Incoming::RightInfo(from_cdr(&bytes).map_err(bad)?),
    };
    check_stamp(&message)?;
    Ok(message)
}

/// Refuses a message whose stamp is no time farsight can pair by: before the epoch
/// (`sec < 0`) or with `nanosec >= 1e9` ([`Time::checked_nanos`]); such stamps used to
/// be clamped, so that -5 s paired with -7 s.
fn check_stamp(message: &Incoming) -> Result<(), ApiError> {
    let header = match message {
        Incoming::Left(image) => &image.header,
        Incoming::Right(right) => right.header(),
        Incoming::LeftInfo(info) | Incoming::RightInfo(info) => &info.header,
    };
    let Time { sec, nanosec } = header.stamp;
    match header.stamp.checked_nanos() {
        Some(_) => Ok(()),
        None => Err(ApiError::new(
            ErrorCode::Unprocessable,
            format!(
                "stamp sec {sec}, nanosec {nanosec} is out of range (sec >= 0, nanosec < 1000000000)"
            ),
        )),
    }
}

fn refuse(state: &ServiceState, key: &str, e: &ApiError) {
    unanswered(
        &state.metrics,
        Transport::Ros2,
        key,
        "ROS 2 message refused",
        e,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 23, item 6: as rmw_zenoh, every (keep-last) publisher drops under
    /// congestion, the reliable ones too; best-effort topics are best effort on Zenoh.
    #[test]
    fn publishers_drop_under_congestion_as_rmw_zenohs_keep_last_ones() {
        use zenoh::qos::Reliability as Z;
        for output in Output::ALL {
            let (congestion, reliability) = zenoh_qos(output.qos());
            assert_eq!(congestion, CongestionControl::Drop, "{output:?}");
            let expected = match output.qos().reliability {
                Reliability::Reliable => Z::Reliable,
                Reliability::BestEffort => Z::BestEffort,
            };
            assert_eq!(reliability, expected, "{output:?}");
        }
        assert_eq!(zenoh_qos(Output::Mask.qos()).1, Z::BestEffort);
        assert_eq!(zenoh_qos(Output::Stats.qos()).1, Z::Reliable);
        assert_eq!(
            zenoh_qos(names::tf_qos()),
            (CongestionControl::Drop, Z::Reliable)
        );
    }

    /// Issue 24, item 3: a negative `sec` was read as 0 and an out-of-range `nanosec`
    /// clamped, so (-5 s) paired with (-7 s) and (1 s, 1.5e9 ns) with (1 s, 999999999 ns).
    #[test]
    fn stamps_before_the_epoch_or_past_a_second_of_nanos_are_refused() {
        let with_stamp = |sec, nanosec| {
            let mut left = image(0, 4);
            left.header.stamp = Time { sec, nanosec };
            left
        };
        for (sec, nanosec) in [(-5, 0), (-7, 0), (1, 1_500_000_000), (0, 1_000_000_000)] {
            let e = check_stamp(&Incoming::Left(with_stamp(sec, nanosec)))
                .expect_err("an invalid stamp is refused");
            assert_eq!(e.code, ErrorCode::Unprocessable, "{sec} {nanosec}");
            let info = CameraInfo {
                header: with_stamp(sec, nanosec).header,
                ..CameraInfo::default()
            };
            assert!(check_stamp(&Incoming::RightInfo(info)).is_err());
        }
        for (sec, nanosec) in [(0, 0), (1, 999_999_999), (i32::MAX, 0)] {
            check_stamp(&Incoming::Left(with_stamp(sec, nanosec))).expect("a valid stamp");
        }
        // Refused before pairing, the two negative stamps can no longer meet.
        assert_eq!(
            Time {
                sec: -5,
                nanosec: 0
            }
            .checked_nanos(),
            None
        );
        assert_eq!(
            Time {
                sec: 1,
                nanosec: 999_999_999
            }
            .checked_nanos(),
            Some(1_999_999_999)
        );
    }

    fn image(stamp_ms: u64, bytes: usize) -> Image {
        Image {
            header: Header {
                stamp: Time::from_nanos(stamp_ms * 1_000_000),
                frame_id: "cam".into(),
            },
            data: vec![0; bytes],
            ..Image::default()
        }
    }

    fn stamp_ms(image: &Image) -> u64 {
        stamp_ns(&image.header) / 1_000_000
    }

    #[test]
    fn equal_stamps_pair_and_older_halves_are_dropped() {
        let mut pairing = Pairing::new(Duration::ZERO);
        assert!(pairing.add("v", Incoming::Left(image(10, 1))).is_none());
        assert!(pairing.add("v", Incoming::Left(image(20, 1))).is_none());
        assert!(
            pairing
                .add("v", Incoming::Right(Right::Image(image(15, 1))))
                .is_none()
        );
        let pair = pairing
            .add("v", Incoming::Right(Right::Image(image(20, 1))))
            .expect("stamps 20 and 20 pair");
        assert_eq!(stamp_ms(&pair.left), 20);
        // The left image of 10 and the right image of 15 can no longer win.
        let pending = &pairing.vehicles["v"];
        assert!(pending.left.is_empty() && pending.right.is_empty());
        assert_eq!(pairing.bytes, 0);
        // Another vehicle's images never pair with these.
        assert!(pairing.add("w", Incoming::Left(image(30, 1))).is_none());
        assert!(
            pairing
                .add("v", Incoming::Right(Right::Image(image(30, 1))))
                .is_none()
        );
    }

    #[test]
    fn a_tolerance_pairs_near_stamps_and_calibration_rides_along() {
        let mut pairing = Pairing::new(Duration::from_millis(5));
        pairing.add("v", Incoming::LeftInfo(CameraInfo::default()));
        assert!(
            pairing
                .add("v", Incoming::Right(Right::Image(image(100, 2))))
                .is_none()
        );
        assert!(
            pairing.add("v", Incoming::Left(image(90, 2))).is_none(),
            "10 ms apart"
        );
        let pair = pairing
            .add("v", Incoming::Left(image(104, 2)))
            .expect("4 ms apart");
        assert_eq!(stamp_ms(&pair.left), 104);
        assert!(pair.left_info.is_some() && pair.right_info.is_none());
        assert!(
            pairing.vehicles["v"].left.is_empty(),
            "the left image of 90 went with it"
        );
    }

    #[test]
    fn unmatched_images_are_bounded_per_side_and_in_bytes() {
        let mut pairing = Pairing::new(Duration::ZERO);
        for t in 0..10 {
            pairing.add("v", Incoming::Left(image(t, 100)));
        }
        assert_eq!(pairing.vehicles["v"].left.len(), PENDING_PER_SIDE);
        assert_eq!(pairing.bytes, PENDING_PER_SIDE * 100);
        let big = PENDING_BYTES / 3;
        for (i, v) in ["a", "b", "c", "d"].into_iter().enumerate() {
            pairing.add(v, Incoming::Left(image(i as u64, big)));
        }
        assert!(
            pairing.bytes <= PENDING_BYTES,
            "{} bytes pending",
            pairing.bytes
        );
    }
}

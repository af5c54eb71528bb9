//! Where farsight's ROS 2 node reads and writes: topic names per vehicle, their rmw_zenoh
//! key expressions, the liveliness tokens that make a node and its endpoints visible to
//! `ros2 node list` / `ros2 topic list`, the QoS of each topic, and the attachment
//! rmw_zenoh puts on every sample. The rules are rmw_zenoh's (Jazzy), as ZettaScale's
//! `hiroz-protocol` also implements them: data on `<domain>/<topic>/<dds type>/<hash>`
//! (the topic without its leading slash), liveliness tokens
//! `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/%/<namespace>/<node>[/<topic>/<dds
//! type>/<hash>/<qos>]` with every `/` of a name written `%`. Written here rather than
//! taken from `hiroz-protocol`: that crate does not build without its `std` feature,
//! which turns on every default zenoh transport (QUIC, TLS, WebSocket, ...) in the whole
//! server.

use zenoh::bytes::ZBytes;
use zenoh::session::ZenohId;

use super::msg::{
    CameraInfo, CompressedImage, DisparityImage, Image, Message, OccupancyGrid, PointCloud2,
    StringMsg, TFMessage,
};

/// The server's node name (`ros2 node list` shows `<namespace>/farsight`).
pub const NODE_NAME: &str = "farsight";

/// A topic's type: name and hash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicType {
    /// `package/msg/Name`.
    pub name: &'static str,
    /// `RIHS01_...`.
    pub hash: &'static str,
}

impl TopicType {
    /// The type of message `M`.
    pub const fn of<M: Message>() -> Self {
        TopicType {
            name: M::TYPE_NAME,
            hash: M::TYPE_HASH,
        }
    }

    /// The DDS spelling rmw_zenoh uses, `sensor_msgs::msg::dds_::Image_`.
    pub fn dds_name(&self) -> String {
        let (namespace, name) = self.name.rsplit_once('/').unwrap_or(("", self.name));
        format!("{}::dds_::{name}_", namespace.replace('/', "::"))
    }
}

/// Reliability of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Every sample delivered (rmw_zenoh's default).
    Reliable,
    /// Samples may be dropped.
    BestEffort,
}

/// Durability of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Only subscribers present at publication get a sample (the default).
    Volatile,
    /// A late subscriber gets the publisher's last `depth` samples.
    TransientLocal,
}

/// The QoS of a topic, keep-last `depth` (deadline, lifespan and liveliness at their
/// defaults).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Keep-last history depth.
    pub depth: u32,
}

impl Qos {
    /// rmw_zenoh's history depth when none is given; written as an empty field.
    const DEFAULT_DEPTH: u32 = 42;

    /// The QoS field of a liveliness token: `<reliability>:<durability>:<history>,<depth>:
    /// <deadline>:<lifespan>:<liveliness>`, each value left empty where it is the default
    /// (reliable, volatile, keep-last, 42, infinite, automatic), else its RMW enum value.
    pub fn encode(&self) -> String {
        let reliability = match self.reliability {
            Reliability::Reliable => "",
            Reliability::BestEffort => "2",
        };
        let durability = match self.durability {
            Durability::Volatile => "",
            Durability::TransientLocal => "1",
        };
        let depth = if self.depth == Self::DEFAULT_DEPTH {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("{reliability}:{durability}:,{depth}:,:,:,,")
    }
}

/// A topic farsight subscribes to under each vehicle's namespace (`stereo_image_proc`'s
/// names).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// `left/image_rect_color`, `sensor_msgs/Image`.
    LeftColor,
    /// `left/image_rect`, `sensor_msgs/Image` (a grey left camera).
    LeftMono,
    /// `right/image_rect`, `sensor_msgs/Image`.
    Right,
    /// `left/camera_info`, `sensor_msgs/CameraInfo`.
    LeftInfo,
    /// `right/camera_info`, `sensor_msgs/CameraInfo`.
    RightInfo,
    /// `disparity`, `stereo_msgs/DisparityImage` (in place of the right image).
    Disparity,
}

impl Input {
    /// Every input.
    pub const ALL: [Input; 6] = [
        Input::LeftColor,
        Input::LeftMono,
        Input::Right,
        Input::LeftInfo,
        Input::RightInfo,
        Input::Disparity,
    ];

    /// The topic under the vehicle's namespace.
    pub fn suffix(self) -> &'static str {
        match self {
            Input::LeftColor => "left/image_rect_color",
            Input::LeftMono => "left/image_rect",
            Input::Right => "right/image_rect",
            Input::LeftInfo => "left/camera_info",
            Input::RightInfo => "right/camera_info",
            Input::Disparity => "disparity",
        }
    }

    /// Its type.
    pub fn topic_type(self) -> TopicType {
        match self {
            Input::LeftColor | Input::LeftMono | Input::Right => TopicType::of::<Image>(),
            Input::LeftInfo | Input::RightInfo => TopicType::of::<CameraInfo>(),
            Input::Disparity => TopicType::of::<DisparityImage>(),
        }
    }

    /// The QoS farsight subscribes with (the sensor-data profile: best effort, the latest).
    pub fn qos(self) -> Qos {
        best_effort()
    }
}

/// A topic farsight publishes under each vehicle's namespace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// `farsight/costmap`, `nav_msgs/OccupancyGrid` in the vehicle's ground frame.
    Costmap,
    /// `farsight/mask`, `sensor_msgs/Image`, `mono8` label codes (0 ground, 1 obstacle,
    /// 2 unknown: black in an image panel).
    Mask,
    /// `farsight/mask/image`, `sensor_msgs/Image`, the mask in colour (`rgb8`) for
    /// people: image_transport's raw topic of base `farsight/mask/image`.
    MaskImage,
    /// `farsight/mask/camera_info`, `sensor_msgs/CameraInfo`: the colour mask's camera,
    /// where image_transport looks for it.
    MaskInfo,
    /// `farsight/overlay/image/compressed`, `sensor_msgs/CompressedImage`, JPEG:
    /// image_transport's `compressed` topic of base `farsight/overlay/image`.
    Overlay,
    /// `farsight/overlay/camera_info`, `sensor_msgs/CameraInfo`: the overlay's camera.
    OverlayInfo,
    /// `farsight/stats`, `std_msgs/String`: the result's JSON summary.
    Stats,
    /// `farsight/obstacles`, `sensor_msgs/PointCloud2`: a point per obstacle patch.
    Obstacles,
    /// `farsight/ground`, `sensor_msgs/PointCloud2`: a point per traversable patch.
    Ground,
}

impl Output {
    /// Every output.
    pub const ALL: [Output; 9] = [
        Output::Costmap,
        Output::Mask,
        Output::MaskImage,
        Output::MaskInfo,
        Output::Overlay,
        Output::OverlayInfo,
        Output::Stats,
        Output::Obstacles,
        Output::Ground,
    ];

    /// The topic under the vehicle's namespace.
    pub fn suffix(self) -> &'static str {
        match self {
            Output::Costmap => "farsight/costmap",
            Output::Mask => "farsight/mask",
            Output::MaskImage => "farsight/mask/image",
            Output::MaskInfo => "farsight/mask/camera_info",
            Output::Overlay => "farsight/overlay/image/compressed",
            Output::OverlayInfo => "farsight/overlay/camera_info",
            Output::Stats => "farsight/stats",
            Output::Obstacles => "farsight/obstacles",
            Output::Ground => "farsight/ground",
        }
    }

    /// Its type.
    pub fn topic_type(self) -> TopicType {
        match self {
            Output::Costmap => TopicType::of::<OccupancyGrid>(),
            Output::Mask | Output::MaskImage => TopicType::of::<Image>(),
            Output::MaskInfo | Output::OverlayInfo => TopicType::of::<CameraInfo>(),
            Output::Overlay => TopicType::of::<CompressedImage>(),
            Output::Stats => TopicType::of::<StringMsg>(),
            Output::Obstacles | Output::Ground => TopicType::of::<PointCloud2>(),
        }
    }

    /// Its QoS: the grid reliable, keep-last 1 and transient local (a planner that starts
    /// late gets the latest grid); the images, their `camera_info` and the clouds best
    /// effort (the sensor-data profile); the stats reliable.
    pub fn qos(self) -> Qos {
        match self {
            Output::Costmap => Qos {
                reliability: Reliability::Reliable,
                durability: Durability::TransientLocal,
                depth: 1,
            },
            Output::Mask
            | Output::MaskImage
            | Output::MaskInfo
            | Output::Overlay
            | Output::OverlayInfo
            | Output::Obstacles
            | Output::Ground => best_effort(),
            Output::Stats => Qos {
                reliability: Reliability::Reliable,
                durability: Durability::Volatile,
                depth: 1,
            },
        }
    }
}

/// The type of the transform topic (`/tf`).
pub fn tf_type() -> TopicType {
    TopicType::of::<TFMessage>()
}

/// The QoS of the transform topic: tf2's `DynamicBroadcasterQoS` (reliable, volatile,
/// keep last 100).
pub fn tf_qos() -> Qos {
    Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        depth: 100,
    }
}

fn best_effort() -> Qos {
    Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::Volatile,
        depth: 1,
    }
}

/// A name in a liveliness token: `/` written `%`, and `%` alone for an empty one.
fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".to_owned()
    } else {
        name.replace('/', "%")
    }
}

/// The environment variable ROS 2 takes its domain from.
pub const DOMAIN_ID_VAR: &str = "ROS_DOMAIN_ID";

/// The largest domain id (ROS 2's limit for the ports of DDS; farsight's range too).
pub const MAX_DOMAIN_ID: u32 = 232;

/// Why a `ROS_DOMAIN_ID` is refused.
#[derive(Debug, thiserror::Error)]
#[error("{DOMAIN_ID_VAR} `{0}`: expected a domain id 0..={MAX_DOMAIN_ID}, or nothing for 0")]
pub struct DomainIdError(pub String);

/// The domain a ROS 2 node takes from `ROS_DOMAIN_ID`'s `value`, as rcl reads it: unset
/// or empty, domain 0; else a decimal number, here at most [`MAX_DOMAIN_ID`].
pub fn domain_id_of(value: Option<&str>) -> Result<u32, DomainIdError> {
    let Some(value) = value.map(str::trim).filter(|v| !v.is_empty()) else {
        return Ok(0);
    };
    value
        .parse::<u32>()
        .ok()
        .filter(|&id| id <= MAX_DOMAIN_ID && value.bytes().all(|b| b.is_ascii_digit()))
        .ok_or_else(|| DomainIdError(value.to_owned()))
}

/// Why a ROS 2 namespace is refused.
#[derive(Debug, thiserror::Error)]
#[error(
    "ROS 2 namespace `{0}`: expected empty or `/name[/name...]`, each name of letters, \
     digits and `_`, not starting with a digit"
)]
pub struct NamespaceError(pub String);

/// Whether `token` is one ROS name token (`[A-Za-z_][A-Za-z0-9_]*`).
fn is_ros_token(token: &str) -> bool {
    let mut chars = token.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The names of one domain and namespace: `/<namespace>/<vehicle>/<suffix>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Names {
    domain_id: u32,
    /// Empty, or `/a/b` (no trailing slash).
    namespace: String,
    /// The node whose tokens these names make ([`NODE_NAME`] unless [`Self::with_node`]).
    node: &'static str,
}

impl Ros2Names {
    /// The names of `domain_id` under `namespace` (empty or `/`: the root; a missing leading
    /// slash is added).
    pub fn new(domain_id: u32, namespace: &str) -> Result<Self, NamespaceError> {
        let trimmed = namespace.trim_matches('/');
        if !trimmed.is_empty() && !trimmed.split('/').all(is_ros_token) {
            return Err(NamespaceError(namespace.to_owned()));
        }
        let namespace = if trimmed.is_empty() {
            String::new()
        } else {
            format!("/{trimmed}")
        };
        Ok(Ros2Names {
            domain_id,
            namespace,
            node: NODE_NAME,
        })
    }

    /// The same names for a node called `node` (a ROS name token), e.g. a client's.
    pub fn with_node(self, node: &'static str) -> Self {
        Ros2Names { node, ..self }
    }

    /// The ROS domain.
    pub fn domain_id(&self) -> u32 {
        self.domain_id
    }

    /// The node's namespace (`/` at the root).
    pub fn node_namespace(&self) -> &str {
        if self.namespace.is_empty() {
            "/"
        } else {
            &self.namespace
        }
    }

    /// The full topic name, `/<namespace>/<vehicle>/<suffix>`.
    pub fn topic(&self, vehicle: &str, suffix: &str) -> String {
        format!("{}/{vehicle}/{suffix}", self.namespace)
    }

    /// The data key expression of `topic` (a full topic name, which may hold `*` chunks
    /// for a subscription pattern).
    pub fn key(&self, topic: &str, topic_type: TopicType) -> String {
        format!(
            "{}/{}/{}/{}",
            self.domain_id,
            topic.trim_matches('/'),
            topic_type.dds_name(),
            topic_type.hash
        )
    }

    /// The key expression of `input` for every vehicle (`*` in the vehicle's place).
    pub fn input_pattern(&self, input: Input) -> String {
        self.key(&self.topic("*", input.suffix()), input.topic_type())
    }

    /// The vehicle of a data key expression of this domain and namespace.
    pub fn vehicle_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        let rest = key
            .strip_prefix(&self.domain_id.to_string())?
            .strip_prefix('/')?;
        let rest = if self.namespace.is_empty() {
            rest
        } else {
            rest.strip_prefix(&self.namespace[1..])?.strip_prefix('/')?
        };
        rest.split('/').next().filter(|v| !v.is_empty())
    }

    /// The node's part of every liveliness token: `@ros2_lv/<domain>/<zid>/<node id>/
    /// <entity id>/<kind>/%/<namespace>/<node>`.
    fn token_head(&self, zid: ZenohId, node_id: usize, entity_id: usize, kind: &str) -> String {
        format!(
            "@ros2_lv/{}/{zid}/{node_id}/{entity_id}/{kind}/%/{}/{}",
            self.domain_id,
            mangle(&self.namespace),
            self.node
        )
    }

    /// The liveliness token of the node `node_id` of session `zid`.
    pub fn node_token(&self, zid: ZenohId, node_id: usize) -> String {
        self.token_head(zid, node_id, node_id, "NN")
    }

    /// The liveliness token of a publisher (`publisher`) or subscription of `topic`.
    #[allow(clippy::too_many_arguments)]
    pub fn endpoint_token(
        &self,
        zid: ZenohId,
        node_id: usize,
        entity_id: usize,
        publisher: bool,
        topic: &str,
        topic_type: TopicType,
        qos: Qos,
    ) -> String {
        let kind = if publisher { "MP" } else { "MS" };
        format!(
            "{}/{}/{}/{}/{}",
            self.token_head(zid, node_id, entity_id, kind),
            mangle(topic),
            topic_type.dds_name(),
            topic_type.hash,
            qos.encode()
        )
    }
}

/// The attachment rmw_zenoh puts on every sample: sequence number, source time
/// (nanoseconds since the Unix epoch) and the publisher's 16-byte GID, in zenoh-ext's
/// serialization.
pub fn attachment(sequence: i64, source_ns: i64, gid: [u8; 16]) -> ZBytes {
    let mut ser = zenoh_ext::ZSerializer::new();
    ser.serialize(sequence);
    ser.serialize(source_ns);
    ser.serialize(gid);
    ser.finish()
}

/// An endpoint's GID as rmw_zenoh derives it from its liveliness token (`Entity`'s
/// constructor, `liveliness_utils.cpp`): the XXH3 128-bit hash of the token's key
/// expression, its low 64 bits then its high 64 bits, each little-endian (a `memcpy` of
/// the two halves on a little-endian host).
pub fn gid_of(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_rmw_zenoh() {
        let names = Ros2Names::new(0, "").unwrap();
        assert_eq!(
            names.topic("ugv1", "left/image_rect"),
            "/ugv1/left/image_rect"
        );
        assert_eq!(
            names.key("/ugv1/farsight/stats", Output::Stats.topic_type()),
            "0/ugv1/farsight/stats/std_msgs::msg::dds_::String_/\
             RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            names.input_pattern(Input::Right),
            format!(
                "0/*/right/image_rect/sensor_msgs::msg::dds_::Image_/{}",
                Image::TYPE_HASH
            )
        );
        let fleet = Ros2Names::new(7, "fleet/a/").unwrap();
        assert_eq!(fleet.node_namespace(), "/fleet/a");
        let key = fleet.key(
            &fleet.topic("ugv2", "disparity"),
            Input::Disparity.topic_type(),
        );
        assert!(
            key.starts_with("7/fleet/a/ugv2/disparity/stereo_msgs::msg::dds_::DisparityImage_/")
        );
        assert_eq!(fleet.vehicle_of(&key), Some("ugv2"));
        assert_eq!(names.vehicle_of(&key), None);
        assert_eq!(
            names.vehicle_of("0/ugv1/left/camera_info/x/y"),
            Some("ugv1")
        );
        assert!(Ros2Names::new(0, "/bad-name").is_err());
        assert!(Ros2Names::new(0, "/9lives").is_err());
    }

    /// Issue 23, item 6: `ROS_DOMAIN_ID` was not read.
    #[test]
    fn the_domain_is_read_as_rcl_reads_ros_domain_id() {
        assert_eq!(domain_id_of(None).unwrap(), 0);
        assert_eq!(domain_id_of(Some("")).unwrap(), 0);
        assert_eq!(domain_id_of(Some(" 42 ")).unwrap(), 42);
        assert_eq!(domain_id_of(Some("232")).unwrap(), 232);
        for bad in ["233", "-1", "+3", "7a", "0x10", "99999999999"] {
            let e = domain_id_of(Some(bad)).expect_err(bad);
            assert!(e.to_string().contains("ROS_DOMAIN_ID"), "{e}");
        }
    }

    #[test]
    fn tokens_follow_rmw_zenoh() {
        let zid: ZenohId = "1234567890abcdef1234567890abcdef".parse().unwrap();
        let names = Ros2Names::new(0, "").unwrap();
        assert_eq!(
            names.node_token(zid, 3),
            "@ros2_lv/0/1234567890abcdef1234567890abcdef/3/3/NN/%/%/farsight"
        );
        let token = names.endpoint_token(
            zid,
            3,
            5,
            true,
            "/ugv1/farsight/costmap",
            Output::Costmap.topic_type(),
            Output::Costmap.qos(),
        );
        assert_eq!(
            token,
            format!(
                "@ros2_lv/0/1234567890abcdef1234567890abcdef/3/5/MP/%/%/farsight/\
                 %ugv1%farsight%costmap/nav_msgs::msg::dds_::OccupancyGrid_/{}/{}",
                OccupancyGrid::TYPE_HASH,
                Output::Costmap.qos().encode()
            )
        );
        // The QoS strings of hiroz-protocol's tests (tests/qos.rs) for these profiles.
        assert_eq!(Output::Costmap.qos().encode(), ":1:,1:,:,:,,");
        assert_eq!(Output::Mask.qos().encode(), "2::,1:,:,:,,");
        let wire_default = Qos {
            depth: 42,
            ..Output::Stats.qos()
        };
        assert_eq!(wire_default.encode(), "::,:,:,:,,");
    }

    #[test]
    fn attachments_are_33_bytes_in_zenoh_ext_order() {
        let bytes = attachment(7, 1_700_000_000_123_456_789, [9; 16])
            .to_bytes()
            .to_vec();
        assert_eq!(bytes.len(), 8 + 8 + 1 + 16);
        assert_eq!(&bytes[..8], &7i64.to_le_bytes());
        assert_eq!(&bytes[8..16], &1_700_000_000_123_456_789i64.to_le_bytes());
        assert_eq!(
            bytes[16], 16,
            "the GID's length, as zenoh-ext writes arrays"
        );
        assert_ne!(gid_of("a"), gid_of("b"));
    }

    /// The GIDs Python's `xxhash` (an independent XXH3) computes for a few tokens, as
    /// rmw_zenoh lays them out (`tests/fixtures/ros2/gids.json`, written by
    /// `generate.py`); before issue 23 a GID was farsight's own hash of the token.
    #[test]
    fn gids_are_rmw_zenohs_xxh3_of_the_token() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/ros2/gids.json"
        );
        let text = std::fs::read_to_string(path).expect("gids.json");
        let gids: std::collections::BTreeMap<String, String> =
            serde_json::from_str(&text).expect("a JSON object");
        assert!(gids.len() >= 4);
        for (token, hex) in gids {
            let ours: String = gid_of(&token).iter().map(|b| format!("{b:02x}")).collect();
            assert_eq!(ours, hex, "{token}");
        }
        // One of them is the token farsight declares for a vehicle's stats publisher.
        let zid: ZenohId = "1234567890abcdef1234567890abcdef".parse().unwrap();
        let names = Ros2Names::new(0, "").unwrap();
        let token = names.endpoint_token(
            zid,
            0,
            2,
            true,
            "/ugv1/farsight/stats",
            Output::Stats.topic_type(),
            Output::Stats.qos(),
        );
        assert!(text.contains(&token), "{token}");
    }
}

//! The ROS 2 side of `decswarm bridge ros2`: rmw_zenoh's names, tokens and attachments, and
//! the messages in CDR.
//!
//! rmw_zenoh (the Zenoh middleware of ROS 2, Jazzy and later) maps a topic to the key
//! `<domain>/<topic without its leading slash>/<type>/RIHS01_<hash>`, where `<type>` is the
//! DDS name (`nav_msgs::msg::dds_::Odometry_`) and the hash is the type's RIHS01 hash, a
//! SHA-256 of its type description. Each sample's payload is the message in CDR after a
//! 4-byte encapsulation header (`00 01 00 00`, CDR little-endian); its attachment holds the
//! publisher's sequence number (i64 LE, from 1), the source time (i64 LE, ns since the
//! epoch), and its 16-byte GID after a length byte (zenoh-ext's serialization of a
//! `std::array<uint8_t, 16>`), 33 bytes in all. An rmw_zenoh subscriber drops a sample
//! without one. The ROS graph (`ros2 topic list`, `ros2 node list`) is made of liveliness
//! tokens: `@ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<namespace>/<node>`, and for
//! a publisher (`MP`) then `/<topic>/<type>/<hash>/<qos>`, with every `/` inside a name
//! written `%`. A GID is XXH3-128 of the publisher's token, as rmw_zenoh makes it.

use serde::ser::SerializeTuple;
use serde::{Deserialize, Serialize};

/// The RIHS01 hashes of the types the bridge publishes, as ROS 2 Jazzy's type descriptions
/// give them (the Python suite checks them against `rosbags`' own computation).
pub const ODOMETRY: RosType =
    RosType { name: "nav_msgs/msg/Odometry", hash: "3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0" };
pub const POSE_ARRAY: RosType = RosType {
    name: "geometry_msgs/msg/PoseArray",
    hash: "af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0",
};

/// A ROS 2 message type: `pkg/msg/Name` and its RIHS01 hash in hex.
#[derive(Clone, Copy, Debug)]
pub struct RosType {
    pub name: &'static str,
    pub hash: &'static str,
}

impl RosType {
    /// The DDS name rmw_zenoh puts in keys: `pkg::msg::dds_::Name_`.
    pub fn dds_name(&self) -> String {
        let mut parts: Vec<&str> = self.name.split('/').collect();
        let last = parts.pop().unwrap_or_default();
        format!("{}::dds_::{last}_", parts.join("::"))
    }

    pub fn rihs(&self) -> String {
        format!("RIHS01_{}", self.hash)
    }
}

/// The QoS of every publisher: rmw_zenoh's defaults (reliable, volatile, keep-last,
/// automatic liveliness, no deadline or lifespan) but a depth of 10, written as its tokens
/// write them: a field left empty is the default.
const QOS: &str = "::,10:,:,:,,";

/// `/` inside a name, as rmw_zenoh writes it in a token.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The liveliness token of the node.
pub fn node_token(domain: u32, zid: &str, node: &str) -> String {
    format!("@ros2_lv/{domain}/{zid}/0/0/NN/%/%/{}", mangle(node))
}

/// One publisher of the node: its data key, its token and its GID.
pub struct Topic {
    pub key: String,
    pub token: String,
    pub gid: [u8; 16],
}

impl Topic {
    /// Publisher `id` (from 1; the node is 0) of `node` on `topic` (absolute, `/a/b`).
    pub fn new(domain: u32, zid: &str, node: &str, id: u32, topic: &str, ty: RosType) -> Topic {
        let bare = topic.trim_matches('/');
        let key = format!("{domain}/{bare}/{}/{}", ty.dds_name(), ty.rihs());
        let token = format!(
            "@ros2_lv/{domain}/{zid}/0/{id}/MP/%/%/{}/{}/{}/{}/{QOS}",
            mangle(node),
            mangle(topic),
            ty.dds_name(),
            ty.rihs()
        );
        let gid = xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes();
        Topic { key, token, gid }
    }

    /// The attachment of the publisher's `seq`-th sample, sent at `now_ns`.
    pub fn attachment(&self, seq: i64, now_ns: i64) -> Vec<u8> {
        let mut a = Vec::with_capacity(33);
        a.extend_from_slice(&seq.to_le_bytes());
        a.extend_from_slice(&now_ns.to_le_bytes());
        a.push(16);
        a.extend_from_slice(&self.gid);
        a
    }
}

/// A message in CDR, little-endian, after its encapsulation header.
pub fn cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    // The messages here are fixed structs of numbers and strings: serialising cannot fail.
    out.extend(cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg).unwrap_or_default());
    out
}

/// builtin_interfaces/msg/Time.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Seconds since the run's start, as a ROS time. A time past i32's seconds is held there.
    pub fn of_seconds(t: f64) -> Time {
        let ns = (t.max(0.0) * 1e9).round() as u64;
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Time { sec, nanosec: (ns % 1_000_000_000) as u32 }
    }
}

/// std_msgs/msg/Header.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// geometry_msgs/msg/Point (and Vector3: the same three doubles).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct Xyz {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// geometry_msgs/msg/Quaternion.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `yaw` about +z (ENU: counter-clockwise from east, as the UAVs' heading).
    pub fn yaw(yaw: f64) -> Quaternion {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion { x: 0.0, y: 0.0, z: s, w: c }
    }
}

/// geometry_msgs/msg/Pose.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position: Xyz,
    pub orientation: Quaternion,
}

/// A row-major 6 × 6 covariance: a fixed array of 36 doubles (no length on the wire).
/// serde derives arrays only up to 32, so this one is written as a tuple.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

/// geometry_msgs/msg/PoseWithCovariance.
#[derive(Serialize, Clone, Copy, Debug, PartialEq)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// geometry_msgs/msg/Twist.
#[derive(Serialize, Clone, Copy, Debug, PartialEq)]
pub struct Twist {
    pub linear: Xyz,
    pub angular: Xyz,
}

/// geometry_msgs/msg/TwistWithCovariance.
#[derive(Serialize, Clone, Copy, Debug, PartialEq)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

/// nav_msgs/msg/Odometry.
#[derive(Serialize, Clone, Debug, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// geometry_msgs/msg/PoseArray.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct PoseArray {
    pub header: Header,
    pub poses: Vec<Pose>,
}

/// The ground truth of one body in the plane as Odometry (REP 103/105): the pose in `map`
/// (ENU, metres, z = 0), the twist in the body's own frame `child` (forward speed along +x,
/// turn rate about +z). Truth, so both covariances are zero.
/// `xyz` the position (z the altitude, 0 in a 2D run); `rates` the speed, climb rate and
/// turn rate.
pub fn odometry(stamp: Time, child: &str, xyz: [f64; 3], heading: f64, rates: [f64; 3]) -> Odometry {
    let ([x, y, z], [speed, climb, turn_rate]) = (xyz, rates);
    let zero = Covariance([0.0; 36]);
    Odometry {
        header: Header { stamp, frame_id: "map".into() },
        child_frame_id: child.into(),
        pose: PoseWithCovariance {
            pose: Pose { position: Xyz { x, y, z }, orientation: Quaternion::yaw(heading) },
            covariance: zero,
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Xyz { x: speed, y: 0.0, z: climb },
                angular: Xyz { z: turn_rate, ..Xyz::default() },
            },
            covariance: zero,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_keys_and_tokens_are_rmw_zenohs() {
        assert_eq!(ODOMETRY.dds_name(), "nav_msgs::msg::dds_::Odometry_");
        let t =
            Topic::new(0, "aac3178e146ba6f1fc6e6a4085e77f21", "decswarm_bridge", 3, "/decswarm/uav_3/odom", ODOMETRY);
        assert_eq!(
            t.key,
            "0/decswarm/uav_3/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_\
             3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
        );
        assert!(t.token.starts_with(
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/3/MP/%/%/decswarm_bridge/%decswarm%uav_3%odom/\
             nav_msgs::msg::dds_::Odometry_/RIHS01_"
        ));
        assert_eq!(node_token(7, "ab", "n"), "@ros2_lv/7/ab/0/0/NN/%/%/n");
        let a = t.attachment(3, 1);
        assert_eq!(a.len(), 33);
        assert_eq!(&a[..8], &3i64.to_le_bytes());
        assert_eq!(a[16], 16);
    }

    /// XXH3-128 of the empty input, the reference implementation's value.
    #[test]
    fn the_gid_hash_is_xxh3_128() {
        assert_eq!(xxhash_rust::xxh3::xxh3_128(b""), 0x99aa06d3014798d86001c324468d497f);
    }

    /// The CDR layout by hand: header, then a Time (two u32s), the frame id (length with
    /// its NUL, the bytes, the NUL), padding to 8, and the doubles.
    #[test]
    fn a_pose_array_in_cdr() {
        let m = PoseArray {
            header: Header { stamp: Time { sec: 2, nanosec: 500_000_000 }, frame_id: "map".into() },
            poses: vec![Pose { position: Xyz { x: 1.0, y: 2.0, z: 0.0 }, orientation: Quaternion::yaw(0.0) }],
        };
        let b = cdr(&m);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        let body = &b[4..];
        assert_eq!(&body[..4], &2i32.to_le_bytes());
        assert_eq!(&body[4..8], &500_000_000u32.to_le_bytes());
        assert_eq!(&body[8..12], &4u32.to_le_bytes());
        assert_eq!(&body[12..16], b"map\0");
        assert_eq!(&body[16..20], &1u32.to_le_bytes(), "one pose");
        assert_eq!(&body[20..24], &[0; 4], "padding to 8");
        assert_eq!(&body[24..32], &1.0f64.to_le_bytes());
        assert_eq!(body.len(), 24 + 7 * 8);
        assert_eq!(Time::of_seconds(2.5), Time { sec: 2, nanosec: 500_000_000 });
    }
}

/// std_msgs/msg/MultiArrayDimension.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

/// std_msgs/msg/MultiArrayLayout.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// std_msgs/msg/Float64MultiArray: the pilot's input and its answer.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct Float64MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f64>,
}

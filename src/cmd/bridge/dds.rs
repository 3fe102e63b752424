//! The DDS side of `decswarm bridge ros2 --dds`: a DDS participant on the ROS domain, as
//! a stock ROS 2 (rclpy or rclcpp on Fast DDS, Cyclone DDS or Connext) discovers it.
//!
//! RustDDS through `ros2-client` (ROS 2 Kilted's names): the node `decswarm_bridge`, one
//! publisher a topic, made when the topic first has a message. A topic `/a/b` is the DDS
//! topic `rt/a/b` of type `pkg::msg::dds_::Name_`, as every ROS 2 DDS middleware maps it.
//! Every publisher is what rclpy's default publisher is (reliable, volatile, keep last
//! 10), which every subscriber's profile accepts: rclpy's defaults (reliable, keep last
//! 10) and `qos_profile_sensor_data` (best effort, keep last 5). A reliable publisher
//! whose window is full waits [`FULL_WAIT`] and then drops the sample: a subscriber that
//! does not keep up loses samples, and holds back neither the bridge nor the run.

use std::collections::BTreeMap;
use std::time::Duration;

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};

use super::ros2::{Odometry, PoseArray, RosType, ODOMETRY, POSE_ARRAY};

/// How long a reliable publish waits for room in its window before it drops the sample.
pub const FULL_WAIT: Duration = Duration::from_millis(20);

/// The depth of every publisher's history (rclpy's default).
pub const DEPTH: usize = 10;

/// One message for ROS 2, of one of the types the bridge publishes.
pub enum Msg {
    Odometry(Box<Odometry>),
    PoseArray(PoseArray),
}

impl Msg {
    pub fn ty(&self) -> RosType {
        match self {
            Msg::Odometry(_) => ODOMETRY,
            Msg::PoseArray(_) => POSE_ARRAY,
        }
    }
}

/// The DDS participant, its node and its publishers.
pub struct Dds {
    node: Node,
    qos: QosProfile,
    odometry: BTreeMap<String, Publisher<Odometry>>,
    poses: BTreeMap<String, Publisher<PoseArray>>,
    spinner: Option<tokio::task::JoinHandle<()>>,
    // Dropped last: the participant goes when its node and publishers have.
    _context: Context,
}

/// The `pkg::msg::Name` of a ROS type, for the DDS type name.
fn type_name(ty: RosType) -> MessageTypeName {
    let mut parts = ty.name.split('/');
    let (pkg, name) = (parts.next().unwrap_or_default(), parts.nth(1).unwrap_or_default());
    MessageTypeName::new(pkg, name)
}

impl Dds {
    /// Joins DDS domain `domain` as the ROS node `node`. Call from inside a tokio runtime:
    /// the node's spinner (its part of the ROS graph) runs there.
    pub fn new(domain: u16, node: &str) -> Result<Dds, String> {
        let context = Context::with_options(ContextOptions::new().domain_id(domain))
            .map_err(|e| format!("cannot join DDS domain {domain}: {e:?}"))?;
        let name = NodeName::new("/", node).map_err(|e| format!("node name `{node}`: {e:?}"))?;
        let mut node = context
            .new_node(name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| format!("cannot make the ROS node `{node}`: {e:?}"))?;
        let spinner = node.spinner().map_err(|e| format!("the ROS node's spinner: {e:?}"))?;
        let spinner = tokio::spawn(async move {
            if let Err(e) = spinner.spin().await {
                tracing::warn!("bridge: the ROS node's spinner stopped: {e:?}");
            }
        });
        let qos = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Wait(FULL_WAIT))
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: DEPTH });
        Ok(Dds {
            node,
            qos,
            odometry: BTreeMap::new(),
            poses: BTreeMap::new(),
            spinner: Some(spinner),
            _context: context,
        })
    }

    fn publisher<M: serde::Serialize>(
        node: &mut Node,
        qos: &QosProfile,
        map: &mut BTreeMap<String, Publisher<M>>,
        topic: &str,
        ty: RosType,
    ) -> bool {
        if map.contains_key(topic) {
            return true;
        }
        let made = Name::parse(topic)
            .map_err(|e| format!("{e:?}"))
            .and_then(|n| node.create_topic(&n, type_name(ty), qos).map_err(|e| format!("{e:?}")))
            .and_then(|t| node.create_publisher::<M>(&t, None).map_err(|e| format!("{e:?}")));
        match made {
            Ok(p) => {
                map.insert(topic.to_string(), p);
                true
            }
            Err(e) => {
                tracing::warn!("bridge: cannot publish {topic} over DDS: {e}");
                false
            }
        }
    }

    /// Makes the publisher of `topic` now, so that a subscriber can match it before the
    /// first message (a publisher is otherwise made with its topic's first message).
    pub fn declare(&mut self, topic: &str, ty: RosType) -> bool {
        if ty.name == ODOMETRY.name {
            Self::publisher(&mut self.node, &self.qos, &mut self.odometry, topic, ty)
        } else {
            Self::publisher(&mut self.node, &self.qos, &mut self.poses, topic, ty)
        }
    }

    /// A subscription to `topic`'s PoseArrays (the goal input), reliable, keep last 10:
    /// what rclpy's default publisher sends.
    pub fn subscribe_poses(&mut self, topic: &str) -> Result<Subscription<PoseArray>, String> {
        let name = Name::parse(topic).map_err(|e| format!("{topic}: {e:?}"))?;
        let qos = QosProfile::subscription_default()
            .reliability_reliable(WhenFull::Wait(FULL_WAIT))
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: DEPTH });
        let t = self.node.create_topic(&name, type_name(POSE_ARRAY), &qos).map_err(|e| format!("{topic}: {e:?}"))?;
        self.node.create_subscription::<PoseArray>(&t, None).map_err(|e| format!("{topic}: {e:?}"))
    }

    /// Publishes one message on `topic`, making its publisher the first time. Returns
    /// whether it went out.
    pub async fn publish(&mut self, topic: &str, msg: Msg) -> bool {
        let ty = msg.ty();
        match msg {
            Msg::Odometry(m) => {
                if !Self::publisher(&mut self.node, &self.qos, &mut self.odometry, topic, ty) {
                    return false;
                }
                match self.odometry.get(topic) {
                    Some(p) => p.async_publish(*m).await.is_ok(),
                    None => false,
                }
            }
            Msg::PoseArray(m) => {
                if !Self::publisher(&mut self.node, &self.qos, &mut self.poses, topic, ty) {
                    return false;
                }
                match self.poses.get(topic) {
                    Some(p) => p.async_publish(m).await.is_ok(),
                    None => false,
                }
            }
        }
    }

    /// Leaves the domain: the publishers first, then the node, then the participant, so
    /// that each tells the others it is gone.
    pub fn close(mut self) {
        self.odometry.clear();
        self.poses.clear();
        if let Some(s) = self.spinner.take() {
            s.abort();
        }
    }
}

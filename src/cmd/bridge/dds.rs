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

use super::ros2::{
    Float64MultiArray, MultiArrayDimension, MultiArrayLayout, Odometry, PoseArray, RosType, ODOMETRY, POSE_ARRAY,
};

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

    /// The pilot of UAV `me` (`--fly`): it publishes the UAV's input on
    /// `/decswarm/uav_<me>/pilot/input` and takes its answer from
    /// `/decswarm/uav_<me>/pilot/control` (both `std_msgs/msg/Float64MultiArray`), waiting
    /// at most `wait`. `bounds`: the kinematics' |f|, |φ| and |climb| limits.
    pub fn pilot(&mut self, me: usize, wait: Duration, bounds: [f64; 3]) -> Result<RosPilot, String> {
        let ty = || MessageTypeName::new("std_msgs", "Float64MultiArray");
        let (input, control) = (format!("/decswarm/uav_{me}/pilot/input"), format!("/decswarm/uav_{me}/pilot/control"));
        let name = |t: &str| Name::parse(t).map_err(|e| format!("{t}: {e:?}"));
        let t = self.node.create_topic(&name(&input)?, ty(), &self.qos).map_err(|e| format!("{input}: {e:?}"))?;
        let input = self.node.create_publisher::<Float64MultiArray>(&t, None).map_err(|e| format!("{input}: {e:?}"))?;
        let t = self.node.create_topic(&name(&control)?, ty(), &self.qos).map_err(|e| format!("{control}: {e:?}"))?;
        let control =
            self.node.create_subscription::<Float64MultiArray>(&t, None).map_err(|e| format!("{control}: {e:?}"))?;
        Ok(RosPilot { input, control, wait, bounds })
    }

    /// Waits until a ROS node subscribes to the pilot's input and publishes its answers,
    /// at most `timeout`. Whether it did.
    pub async fn pilot_matched(&self, p: &RosPilot, timeout: Duration) -> bool {
        let until = std::time::Instant::now() + timeout;
        while std::time::Instant::now() < until {
            if p.input.get_subscription_count(&self.node) > 0 && p.control.get_publisher_count(&self.node) > 0 {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        false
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

/// A UAV flown from ROS 2 (`decswarm bridge ros2 --dds --fly I`): each tick, the UAV's
/// input out, and the answer of the same tick back, within the wait.
///
/// The input's `data`: the tick, the UAV's x, y, v, heading, z, its goal's x, y, z, then
/// six numbers a neighbour (id, x, y, v, heading, z), as its link filter delivered them;
/// `layout.dim` labels the three parts. The answer's `data`: the tick it answers, f (m/s²),
/// φ (rad) and the climb rate (m/s, 0 in the plane). An answer of another tick is dropped;
/// none within the wait leaves the tick to the world's deadline rule (it holds the last
/// control); a number that is not finite is refused and counted; the rest is clamped to
/// the kinematics' bounds, as the world clamps.
pub struct RosPilot {
    input: Publisher<Float64MultiArray>,
    control: Subscription<Float64MultiArray>,
    wait: Duration,
    bounds: [f64; 3],
}

impl RosPilot {
    fn input(tick: u64, me: &decswarm_proto::UavStateMsg, nbrs: &[&decswarm_proto::UavStateMsg]) -> Float64MultiArray {
        let mut data = vec![tick as f64];
        data.extend(me.state);
        data.extend(me.goal);
        for n in nbrs {
            data.push(n.id as f64);
            data.extend(n.state);
        }
        let dim = |label: &str, size: usize, stride: usize| MultiArrayDimension {
            label: label.into(),
            size: size as u32,
            stride: stride as u32,
        };
        let layout = MultiArrayLayout {
            dim: vec![
                dim("tick", 1, 1),
                dim("own x y v heading z goal_x goal_y goal_z", 1, 8),
                dim("neighbours id x y v heading z", nbrs.len(), 6),
            ],
            data_offset: 0,
        };
        Float64MultiArray { layout, data }
    }

    /// The answer `data` of tick `tick` as a decision.
    pub fn answer(&self, data: &[f64]) -> decswarm_agents::uav_node::Piloted {
        use decswarm_agents::uav_node::Piloted;
        let c = [data[1], data[2], data[3]];
        if !c.iter().all(|v| v.is_finite()) {
            return Piloted::Refused;
        }
        Piloted::Control(std::array::from_fn(|i| c[i].clamp(-self.bounds[i], self.bounds[i])))
    }
}

impl decswarm_agents::uav_node::Pilot for RosPilot {
    fn decide(
        &mut self,
        tick: u64,
        me: &decswarm_proto::UavStateMsg,
        neighbours: &[&decswarm_proto::UavStateMsg],
    ) -> decswarm_agents::uav_node::Piloted {
        use decswarm_agents::uav_node::Piloted;
        // Answers of earlier ticks that came too late are dropped first.
        while let Ok(Some(_)) = self.control.take() {}
        if self.input.publish(Self::input(tick, me, neighbours)).is_err() {
            return Piloted::Late;
        }
        let until = std::time::Instant::now() + self.wait;
        loop {
            match self.control.take() {
                Ok(Some((m, _))) if m.data.first() == Some(&(tick as f64)) => {
                    return match m.data.len() {
                        4 => self.answer(&m.data),
                        _ => Piloted::Refused,
                    };
                }
                // Another tick's answer: not this tick's.
                Ok(Some(_)) => {}
                Ok(None) => {
                    if std::time::Instant::now() >= until {
                        return Piloted::Late;
                    }
                    std::thread::sleep(Duration::from_micros(500));
                }
                // A sample that does not decode.
                Err(_) => return Piloted::Refused,
            }
        }
    }
}

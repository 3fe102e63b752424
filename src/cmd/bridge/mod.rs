//! `decswarm bridge ros2 --run ID --connect ENDPOINT --zenoh-config RUN_DIR/access/bridge.json5
//! (--dds | --ros-connect ROS_ENDPOINT) [--domain D]`: a running swarm seen from ROS 2.
//!
//! The bridge joins the run as its `bridge` user (it may take the configuration and
//! subscribe; unless the run hands it goals or UAVs, it may put nothing and holds no
//! liveliness token there, so the run does not count it among its agents) and takes the
//! world's report of each tick: the truth the files are written from. Over DDS it also
//! takes goals (`--goals`, for a run started with `--goals-input`) and flies UAVs
//! (`--fly I`, for a run started with `--bridge-flies uav:I`) from ROS 2. It publishes as the node `decswarm_bridge`, either over DDS
//! (`--dds`, [`dds`]: a participant on the ROS domain, as a stock ROS 2 on Fast DDS
//! discovers it) or into the ROS 2 system's zenoh router, the one rmw_zenoh's nodes use
//! ([`ros2`] for that wire):
//!
//! - `/decswarm/uav_<i>/odom`, `nav_msgs/msg/Odometry`: UAV i's truth at the start of the tick;
//! - `/decswarm/goals`, `geometry_msgs/msg/PoseArray`: the UAVs' goals (formation);
//! - `/decswarm/target_<j>/odom`, `nav_msgs/msg/Odometry`: target j's truth (tracking,
//!   fusion).
//!
//! Frames follow REP 103/105: poses in `map` (ENU, metres, z = 0), the orientation a yaw
//! quaternion from the heading (counter-clockwise from east, as the model's), twists in the
//! body's own frame (`uav_<i>/base_link`, `target_<j>/base_link`): forward speed and turn
//! rate. Stamps are sim time, tick × dt. The domain is `--domain`, else `ROS_DOMAIN_ID`,
//! else 0. The bridge ends when the run does.

pub mod dds;
pub mod ros2;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use decswarm_core::ids::AgentId;
use decswarm_mission::scenario::Scenario;
use decswarm_net::zenoh::handlers::FifoChannel;
use decswarm_net::zenoh::sample::SampleKind;
use decswarm_net::zenoh::Session;
use decswarm_net::{ConnectArgs, NetError};
use decswarm_proto::{decode, MissionTick, WorldReport};

use super::CmdError;
use dds::Msg;
use ros2::{RosType, Time, Topic, ODOMETRY, POSE_ARRAY};

#[derive(clap::Subcommand)]
pub enum Bridge {
    /// Publish a run's UAVs, goals and targets into ROS 2, over DDS or rmw_zenoh (nav_msgs/Odometry, PoseArray).
    Ros2(Ros2Args),
}

#[derive(clap::Args)]
pub struct Ros2Args {
    /// The run id `decswarm run` printed.
    #[arg(long = "run")]
    run: String,
    /// The run's side: `--connect` its endpoint, `--zenoh-config RUN_DIR/access/bridge.json5`.
    #[command(flatten)]
    net: ConnectArgs,
    /// The ROS 2 system's zenoh router (rmw_zenohd listens on tcp/localhost:7447), for
    /// rmw_zenoh. Repeatable. Either this or `--dds`.
    #[arg(long = "ros-connect", required_unless_present = "dds", conflicts_with = "dds")]
    ros_connect: Vec<String>,
    /// Publish over DDS, as a participant a stock ROS 2 (Fast DDS, rclpy's default
    /// middleware) discovers on `--domain`.
    #[arg(long)]
    dds: bool,
    /// A zenoh configuration for the ROS side (TLS, credentials). Repeatable, layered.
    #[arg(long = "ros-zenoh-config")]
    ros_zenoh_config: Vec<PathBuf>,
    /// Take new goals for the formation from ROS 2: each `geometry_msgs/PoseArray` on
    /// `/decswarm/set_goals` (one pose a UAV, in `map`) goes to the run, which checks it and
    /// flies to it from its next tick. The run must have been started with
    /// `--goals-input`. Needs `--dds`.
    #[arg(long, requires = "dds")]
    goals: bool,
    /// Let a ROS 2 node fly UAV I (repeatable): each tick the bridge publishes what the UAV
    /// knows on `/decswarm/uav_I/pilot/input` and takes its control from
    /// `/decswarm/uav_I/pilot/control` (std_msgs/Float64MultiArray; see the guide). The
    /// run must have been started with `--bridge-flies uav:I`. Needs `--dds`.
    #[arg(long, value_name = "I", requires = "dds")]
    fly: Vec<usize>,
    /// The ROS domain: 0 to 232 (default: ROS_DOMAIN_ID, or 0).
    #[arg(long)]
    domain: Option<u32>,
    /// The bridge's node name.
    #[arg(long, default_value = "decswarm_bridge")]
    node: String,
    /// How long to keep trying to reach the run, in seconds.
    #[arg(long, default_value_t = 30.0)]
    join_timeout: f64,
}

pub fn run(b: Bridge) -> Result<(), CmdError> {
    let Bridge::Ros2(a) = b;
    if a.net.connect.is_empty() && a.net.zenoh_config.is_empty() {
        return Err(CmdError::input("give the run's endpoint with --connect (decswarm run prints it)"));
    }
    let domain = domain(a.domain, std::env::var("ROS_DOMAIN_ID").ok().as_deref())?;
    if a.node.is_empty() || !a.node.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(CmdError::input(format!("--node `{}`: a ROS node name is letters, digits and _", a.node)));
    }
    // A pilot blocks its thread while it waits for ROS: flying takes a second one.
    let workers = if a.fly.is_empty() { 1 } else { 2 };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(workers).enable_all().build()?;
    let done = rt.block_on(bridge(&a, domain))?;
    let goals = if a.goals {
        format!(", goal inputs: {} applied, {} refused", done.goals_applied, done.goals_refused)
    } else {
        String::new()
    };
    eprintln!(
        "bridge: run {} ended; {} ticks, {} messages to ROS 2{}{goals}",
        a.run,
        done.ticks,
        done.messages,
        if done.malformed > 0 { format!(", {} malformed reports dropped", done.malformed) } else { String::new() }
    );
    Ok(())
}

/// The ROS domain: `--domain`, else `ROS_DOMAIN_ID` (as every ROS 2 node reads it; empty
/// is unset), else 0.
fn domain(flag: Option<u32>, env: Option<&str>) -> Result<u16, CmdError> {
    let (d, from) = match (flag, env.map(str::trim).filter(|e| !e.is_empty())) {
        (Some(d), _) => (d, format!("--domain {d}")),
        (None, Some(e)) => {
            let d = e.parse::<u32>().map_err(|_| {
                CmdError::input(format!(
                    "ROS_DOMAIN_ID `{}`: a ROS domain id is a number, 0 to 232",
                    e.chars().take(32).collect::<String>()
                ))
            })?;
            (d, format!("ROS_DOMAIN_ID {d}"))
        }
        (None, None) => (0, String::new()),
    };
    if d > 232 {
        return Err(CmdError::input(format!("{from}: a ROS domain id is 0 to 232")));
    }
    Ok(d as u16)
}

/// What the bridge did.
#[derive(Default)]
struct Done {
    ticks: u64,
    messages: u64,
    malformed: u64,
    goals_applied: u64,
    goals_refused: u64,
}

/// What a refused session most likely means.
const CLOSED: &str = "a run is closed by default and admits only its own users: give the bridge's \
    credentials with --zenoh-config RUN_DIR/access/bridge.json5";

async fn bridge(a: &Ros2Args, domain: u16) -> Result<Done, CmdError> {
    let timeout = Duration::from_secs_f64(a.join_timeout.max(0.1));
    let (run, keys, reply) = decswarm_net::join(&a.net, &a.run, timeout).await.map_err(|e| match e {
        NetError::Config(m) => CmdError::input(m),
        NetError::Open(m) => CmdError { message: format!("{m}; {CLOSED}"), code: 1 },
        other => CmdError { message: other.to_string(), code: 1 },
    })?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(|e| CmdError::input(e.to_string()))?;
    let any = |e: decswarm_net::zenoh::Error| CmdError { message: e.to_string(), code: 1 };
    let reports = run.declare_subscriber(keys.world_report()).with(FifoChannel::new(256)).await.map_err(any)?;
    let world = run
        .liveliness()
        .declare_subscriber(keys.alive(AgentId::WORLD))
        .history(true)
        .with(FifoChannel::new(16))
        .await
        .map_err(any)?;
    let mut goal_input = None;
    let mut pilots = vec![];
    let mut out = if a.dds {
        let mut d = dds::Dds::new(domain, &a.node).map_err(|m| CmdError { message: m, code: 1 })?;
        for (topic, ty) in topics(&sc) {
            d.declare(&topic, ty);
        }
        if a.goals {
            let s = d.subscribe_poses(GOALS_IN).map_err(|m| CmdError { message: m, code: 1 })?;
            goal_input = Some(s);
        }
        for &i in &a.fly {
            let pilot = flyable(&sc, i)
                .and_then(|(wait, bounds)| d.pilot(i, wait, bounds).map_err(CmdError::input))
                .map_err(|e| CmdError { message: format!("--fly {i}: {}", e.message), code: e.code })?;
            // The UAV joins the run once its pilot is there, so that tick 0 has one.
            if !d.pilot_matched(&pilot, timeout).await {
                tracing::warn!("bridge: no ROS node answers for uav {i} yet: it joins the run all the same");
            }
            let args = decswarm_agents::AgentArgs {
                id: i,
                count: 1,
                role: decswarm_net::RoleArgs {
                    run: a.run.clone(),
                    net: a.net.clone(),
                    parent_pid: None,
                    join_timeout: a.join_timeout,
                },
            };
            pilots.push((i, tokio::spawn(decswarm_agents::uav::run_piloted(args, Box::new(pilot)))));
        }
        Out::Dds(Box::new(d))
    } else {
        let ros_args =
            ConnectArgs { connect: a.ros_connect.clone(), listen: vec![], zenoh_config: a.ros_zenoh_config.clone() };
        let ros_conf = decswarm_net::config(&ros_args, "client").map_err(|e| CmdError::input(e.to_string()))?;
        let ros = decswarm_net::open(ros_conf).await.map_err(|e| CmdError {
            message: format!("the ROS 2 router at {}: {e}", a.ros_connect.join(", ")),
            code: 1,
        })?;
        Out::Zenoh(Box::new(Ros::new(ros, domain as u32, &a.node).await.map_err(any)?))
    };
    let uavs = sc.n_uavs();
    let kin = sc.flight().map(|f| f.kinematics());
    let mut done = Done::default();
    // A run that ended between the configuration and the subscriptions has no world left
    // to hear from: without its token within the join timeout, the bridge stops.
    let (mut world_seen, no_world) = (false, tokio::time::sleep(timeout));
    tokio::pin!(no_world);
    loop {
        tokio::select! {
            s = reports.recv_async() => {
                let Ok(s) = s else { break };
                let Ok(report) = decode::<WorldReport>(&s.payload().to_bytes()) else {
                    done.malformed += 1;
                    continue;
                };
                match report {
                    WorldReport::Tick { tick, mission, .. } => {
                        (world_seen, done.ticks) = (true, done.ticks + 1);
                        done.messages += out.tick(messages(tick, sc.dt, &mission, uavs, kin.as_ref())).await;
                    }
                    WorldReport::Done { .. } => break,
                    WorldReport::FaultsDue { .. } => {}
                }
            }
            s = world.recv_async() => {
                match s {
                    Ok(s) if s.kind() == SampleKind::Delete => break,
                    Ok(_) => world_seen = true,
                    Err(_) => break,
                }
            }
            _ = &mut no_world, if !world_seen => {
                tracing::warn!("run {}'s world did not appear within {timeout:?}: the run is over", a.run);
                break;
            }
            m = next_goals(goal_input.as_ref()) => {
                match m {
                    Ok(poses) => match ask_goals(&run, &keys, &poses, uavs).await {
                        Ok(r) if r.applied => {
                            done.goals_applied += 1;
                            tracing::info!("bridge: new goals: {}", r.message);
                        }
                        Ok(r) => {
                            done.goals_refused += 1;
                            tracing::warn!("bridge: the run refused the goals: {}", r.message);
                        }
                        Err(e) => tracing::warn!("bridge: goals not delivered: {e}"),
                    },
                    Err(e) => tracing::warn!("bridge: a goal input that does not decode: {e}"),
                }
            }
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    for (i, p) in pilots {
        match p.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!("bridge: uav {i}, flown from ROS 2: {e:#}"),
            Err(e) => tracing::warn!("bridge: uav {i}, flown from ROS 2, ended: {e}"),
        }
    }
    out.close().await;
    let _ = run.close().await;
    Ok(done)
}

/// Whether the bridge can fly UAV `i` of `sc` (a decentralized formation without the
/// safety layer, which a pilot's controls would bypass): how long its pilot waits for an
/// answer, and the kinematics' bounds on |f|, |φ| and |climb|.
fn flyable(sc: &Scenario, i: usize) -> Result<(Duration, [f64; 3]), CmdError> {
    let f = sc.flight().filter(|_| sc.kind() == decswarm_mission::Mission::Formation);
    let Some(f) = f else { return Err(CmdError::input("the bridge flies UAVs of a formation run only")) };
    if i >= sc.n_uavs() {
        return Err(CmdError::input(format!("the run has {} UAVs", sc.n_uavs())));
    }
    if sc.control != decswarm_mission::scenario::ControlMode::Decentralized || f.safety().on() {
        return Err(CmdError::input("a UAV flown from ROS 2 needs decentralized control and no safety layer"));
    }
    let k = f.kinematics();
    let climb = if f.mission.three_d() { f.uav().climb_max } else { 0.0 };
    let wait = match sc.clock {
        decswarm_mission::scenario::Clock::Lockstep => sc.step_deadline_ms / 2e3,
        decswarm_mission::scenario::Clock::Realtime => 0.5 * sc.dt / sc.speed,
    };
    Ok((Duration::from_secs_f64(wait), [k.f_max, k.phi_max, climb]))
}

/// One publisher: its names and its sequence numbers.
struct Pub {
    topic: Topic,
    key: decswarm_net::zenoh::key_expr::KeyExpr<'static>,
    seq: i64,
    _token: decswarm_net::zenoh::liveliness::LivelinessToken,
}

/// The ROS side: the node's session, its token and its publishers, made as topics appear.
struct Ros {
    session: Session,
    domain: u32,
    node: String,
    zid: String,
    pubs: BTreeMap<String, Pub>,
    _node_token: decswarm_net::zenoh::liveliness::LivelinessToken,
}

impl Ros {
    async fn new(session: Session, domain: u32, node: &str) -> decswarm_net::zenoh::Result<Ros> {
        let zid = session.zid().to_string();
        let token = session.liveliness().declare_token(ros2::node_token(domain, &zid, node)).await?;
        Ok(Ros { session, domain, node: node.into(), zid, pubs: BTreeMap::new(), _node_token: token })
    }

    /// Publishes one message on `topic`, declaring its publisher (key and token) the first
    /// time. Returns whether it went out.
    async fn publish<T: serde::Serialize>(&mut self, topic: &str, ty: RosType, msg: &T) -> bool {
        if !self.pubs.contains_key(topic) {
            let id = self.pubs.len() as u32 + 1;
            let t = Topic::new(self.domain, &self.zid, &self.node, id, topic, ty);
            let (Ok(key), Ok(token)) = (
                self.session.declare_keyexpr(t.key.clone()).await,
                self.session.liveliness().declare_token(t.token.clone()).await,
            ) else {
                tracing::warn!("bridge: cannot declare {topic}");
                return false;
            };
            self.pubs.insert(topic.to_string(), Pub { topic: t, key, seq: 0, _token: token });
        }
        let Some(p) = self.pubs.get_mut(topic) else { return false };
        p.seq += 1;
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
        let put = self.session.put(&p.key, ros2::cdr(msg)).attachment(p.topic.attachment(p.seq, now)).await;
        put.is_ok()
    }

    /// Publishes one message on `topic`; returns whether it went out.
    async fn send(&mut self, topic: &str, msg: &Msg) -> bool {
        match msg {
            Msg::Odometry(m) => self.publish(topic, ODOMETRY, m).await,
            Msg::PoseArray(m) => self.publish(topic, POSE_ARRAY, m).await,
        }
    }

    async fn close(self) {
        drop(self.pubs);
        drop(self._node_token);
        let _ = self.session.close().await;
    }
}

/// Where the bridge publishes: a ROS 2 system's zenoh router (rmw_zenoh) or DDS.
enum Out {
    Zenoh(Box<Ros>),
    Dds(Box<dds::Dds>),
}

impl Out {
    /// One tick's messages; returns how many went out.
    async fn tick(&mut self, msgs: Vec<(String, Msg)>) -> u64 {
        let mut sent = 0;
        for (topic, m) in msgs {
            sent += match self {
                Out::Zenoh(r) => r.send(&topic, &m).await,
                Out::Dds(d) => d.publish(&topic, m).await,
            } as u64;
        }
        sent
    }

    async fn close(self) {
        match self {
            Out::Zenoh(r) => r.close().await,
            Out::Dds(d) => d.close(),
        }
    }
}

/// The topic the goal input takes PoseArrays on.
pub const GOALS_IN: &str = "/decswarm/set_goals";

/// The next PoseArray of the goal input; never, without one.
async fn next_goals(sub: Option<&ros2_client::Subscription<ros2::PoseArray>>) -> Result<ros2::PoseArray, String> {
    match sub {
        Some(s) => s.async_take().await.map(|(m, _)| m).map_err(|e| format!("{e:?}")),
        None => std::future::pending().await,
    }
}

/// Asks the run for new goals, one a pose. More poses than UAVs are sent as one more than
/// there are UAVs, which the run refuses for their count, so that a huge array costs
/// nothing. The run's answer, or why there was none.
async fn ask_goals(
    run: &Session,
    keys: &decswarm_proto::Keys,
    poses: &ros2::PoseArray,
    uavs: usize,
) -> Result<decswarm_proto::InjectReply, String> {
    let goals: Vec<[f64; 3]> =
        poses.poses.iter().take(uavs + 1).map(|p| [p.position.x, p.position.y, p.position.z]).collect();
    let req = decswarm_proto::encode(&decswarm_proto::GoalsRequest { goals });
    let replies = run
        .get(keys.goals_input())
        .payload(req)
        .timeout(Duration::from_secs(5))
        .await
        .map_err(|e| decswarm_net::zenoh_says(&e.to_string()))?;
    let reply = replies.recv_async().await.map_err(|_| {
        "no answer from the run: was it started with --goals-input? (a closed run lets only the bridge ask, and only then)"
            .to_string()
    })?;
    let sample = reply.result().map_err(|e| format!("the run answered with an error: {e:?}"))?;
    decswarm_proto::decode(&sample.payload().to_bytes()).map_err(|e| e.to_string())
}

/// Every topic a run of `sc` publishes on, with its type.
fn topics(sc: &Scenario) -> Vec<(String, RosType)> {
    let mut v: Vec<(String, RosType)> =
        (0..sc.n_uavs()).map(|i| (format!("/decswarm/uav_{i}/odom"), ODOMETRY)).collect();
    if sc.kind() == decswarm_mission::Mission::Formation {
        v.push(("/decswarm/goals".into(), POSE_ARRAY));
    }
    let targets = match sc.flight() {
        Some(f) => f.targets().0 as usize,
        None => 1,
    };
    v.extend((0..targets.min(1024)).map(|j| (format!("/decswarm/target_{j}/odom"), ODOMETRY)));
    v
}

/// One tick's messages for ROS 2. Rows with a number that is not finite, or a UAV the run
/// does not have, are skipped.
fn messages(
    tick: u64,
    dt: f64,
    mission: &MissionTick,
    uavs: usize,
    kin: Option<&decswarm_core::kinematics::UavParams>,
) -> Vec<(String, Msg)> {
    let stamp = Time::of_seconds(tick as f64 * dt);
    let mut out = vec![];
    match mission {
        MissionTick::Uavs(u) => {
            let mut goals = vec![];
            for r in u.uavs.iter().filter(|r| (r.id as usize) < uavs) {
                let s = r.state;
                if !s.iter().chain(&r.control).chain(&r.goal).all(|v| v.is_finite()) {
                    continue;
                }
                let turn = kin.map_or(0.0, |k| k.g * r.control[1].tan() / s[2].max(k.v_turn_min));
                let child = format!("uav_{}/base_link", r.id);
                let odom = ros2::odometry(stamp, &child, [s[0], s[1], s[4]], s[3], [s[2], r.control[2], turn]);
                out.push((format!("/decswarm/uav_{}/odom", r.id), Msg::Odometry(Box::new(odom))));
                goals.push(ros2::Pose {
                    position: ros2::Xyz { x: r.goal[0], y: r.goal[1], z: r.goal[2] },
                    orientation: ros2::Quaternion::yaw(0.0),
                });
            }
            if !goals.is_empty() {
                let header = ros2::Header { stamp, frame_id: "map".into() };
                out.push(("/decswarm/goals".into(), Msg::PoseArray(ros2::PoseArray { header, poses: goals })));
            }
            for t in u.targets.iter().filter(|t| (t.id as usize) < 1024) {
                if ![t.pos[0], t.pos[1], t.speed, t.heading].iter().all(|v| v.is_finite()) {
                    continue;
                }
                let child = format!("target_{}/base_link", t.id);
                let odom = ros2::odometry(stamp, &child, [t.pos[0], t.pos[1], 0.0], t.heading, [t.speed, 0.0, 0.0]);
                out.push((format!("/decswarm/target_{}/odom", t.id), Msg::Odometry(Box::new(odom))));
            }
        }
        MissionTick::Sensors(s) => {
            if s.truth.len() >= 4 && s.truth.iter().all(|v| v.is_finite()) {
                let (x, y, vx, vy) = (s.truth[0], s.truth[1], s.truth[2], s.truth[3]);
                let odom =
                    ros2::odometry(stamp, "target_0/base_link", [x, y, 0.0], vy.atan2(vx), [vx.hypot(vy), 0.0, 0.0]);
                out.push(("/decswarm/target_0/odom".into(), Msg::Odometry(Box::new(odom))));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::domain;

    #[test]
    fn the_domain_is_the_flag_then_ros_domain_id_then_0() {
        assert_eq!(domain(Some(7), Some("9")).unwrap(), 7);
        assert_eq!(domain(None, Some(" 9 ")).unwrap(), 9);
        assert_eq!(domain(None, Some("")).unwrap(), 0);
        assert_eq!(domain(None, None).unwrap(), 0);
        let e = domain(None, Some("x")).unwrap_err();
        assert!(e.message.contains("ROS_DOMAIN_ID `x`") && e.code == 2, "{}", e.message);
        assert!(domain(Some(233), None).unwrap_err().message.contains("--domain 233"));
        assert!(domain(None, Some("300")).unwrap_err().message.contains("ROS_DOMAIN_ID 300"));
    }
}

//! The plan of a run: the scenario read and checked, `--set` applied, the run id, the
//! flags, and which processes fly which agents; everything decided before a process starts.

use super::*;

#[derive(clap::Args)]
pub struct Args {
    /// The scenario file (TOML).
    pub(super) scenario: PathBuf,
    /// Output directory (default results/<name>-<run-id>/).
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// Run id (default: random). Every key of the run lives under swarm/<run-id>/.
    #[arg(long)]
    pub(super) run_id: Option<String>,
    /// Agents that run elsewhere and join by themselves, e.g. `uav:0-4,sensor:3,world:0`.
    /// They start with `decswarm agent uav --id 3 --run RUN_ID --connect ENDPOINT`.
    #[arg(long)]
    pub(super) remote: Option<String>,
    /// UNSAFE: run without authentication and access control, so that any client that
    /// reaches the router can join, stop or steer the run. Needed with an external router
    /// (`--connect`), which enforces its own rules.
    #[arg(long)]
    pub(super) open: bool,
    /// How long to wait for every agent's liveliness token, in seconds; the children wait
    /// as long for the run's configuration. Default: 60, or 0.1 a UAV and sensor if more.
    #[arg(long)]
    pub(super) join_timeout: Option<f64>,
    /// Edits the scenario before the run, as a sweep's `[set]` does: a dotted key and a TOML
    /// value (`--set clock=realtime --set uav.count=30 --set 'formation.size=[80, 40]'`);
    /// a value that is not TOML is a string. Repeatable; the resolved scenario.toml shows
    /// the result.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub(super) set: Vec<String>,
    /// Serves the run live to the Foxglove app over its WebSocket protocol, on ADDR
    /// (default 127.0.0.1:8765; port 0 picks a free one). The second line of output says
    /// where: `foxglove ws://ADDR`. The channels are those of `decswarm export`.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = live::DEFAULT_ADDR)]
    pub(super) foxglove: Option<String>,
    /// Lets the bridge change the formation's goals while the run flies (`decswarm bridge
    /// ros2 --dds --goals`): the bridge's user may then ask for new goals, which the
    /// orchestrator checks (one a UAV, finite, within the coordinate bound, z = 0 in the
    /// plane) and the world takes before its next tick.
    #[arg(long)]
    pub(super) goals_input: bool,
    /// UAVs that a ROS 2 node flies through the bridge (`decswarm bridge ros2 --dds --fly
    /// I`), e.g. `uav:8`: the run waits for them as for `--remote` ones, and the bridge's
    /// user holds their rights (their state, control and token) and no others. Formation,
    /// decentralized, without the safety layer (which their controls would bypass).
    #[arg(long, value_name = "UAVS")]
    pub(super) bridge_flies: Option<String>,
    /// `--listen` sets where the embedded router listens (default a free port on
    /// 127.0.0.1); `--connect` uses an external router (zenohd) instead of the embedded one.
    #[command(flatten)]
    pub(super) net: ConnectArgs,
}

/// A run, checked and set up, before anything is started.
pub(super) struct Plan {
    pub(super) args: Args,
    pub(super) sc: Scenario,
    pub(super) reply: ConfigReply,
    pub(super) run_id: String,
    pub(super) out: PathBuf,
    pub(super) remote: BTreeSet<AgentId>,
    /// `--bridge-flies`: the UAVs the bridge flies (among `remote`).
    pub(super) bridge_flies: Vec<usize>,
    pub(super) join_timeout: Duration,
    /// Formation: no run can arrive sooner than this (see `Summary::t_f_lower_bound_s`).
    pub(super) t_f_bound: Option<f64>,
    /// `--foxglove`: where the live view listens.
    pub(super) foxglove: Option<std::net::SocketAddr>,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    let file = args.scenario.display().to_string();
    let text =
        std::fs::read_to_string(&args.scenario).map_err(|e| CmdError::input(format!("{file}: cannot read: {e}")))?;
    let (text, file) = with_sets(&text, &file, &args.set)?;
    let sc = Scenario::from_toml_str(&text)
        .map_err(|e| {
            // A line number of the edited text would point nowhere in the file.
            let e = if args.set.is_empty() { e } else { e.without_line() };
            CmdError::input(e.in_file(Path::new(&file)).to_string())
        })?
        .resolved();
    let setup = sc.setup().map_err(|e| CmdError::input(format!("{file}: {e}")))?;
    let run_id = match args.run_id.clone() {
        Some(id) if !id.is_empty() && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') => id,
        Some(id) => return Err(CmdError::input(format!("--run-id `{id}` may hold only letters, digits, - and _"))),
        None => format!("{:08x}", rand::random::<u32>()),
    };
    let agents = (sc.n_uavs() + sc.n_sensors()) as f64;
    let join_timeout = decswarm_net::seconds("--join-timeout", args.join_timeout.unwrap_or((0.1 * agents).max(60.0)))
        .map_err(|e| CmdError::input(e.to_string()))?;
    if !args.net.connect.is_empty() && !args.open {
        return Err(CmdError::input(
            "--connect runs through an external router, which enforces its own access rules, not the run's: \
             add --open to run through it (the run is then only as closed as that router)",
        ));
    }
    let foxglove = match &args.foxglove {
        Some(a) => Some(a.parse::<std::net::SocketAddr>().map_err(|_| {
            CmdError::input(format!("--foxglove {a}: expected an address and port such as {}", live::DEFAULT_ADDR))
        })?),
        None => None,
    };
    // A busy port is refused before anything starts or is written (the live view binds it
    // again once the run is up).
    if let Some(addr) = foxglove.filter(|a| a.port() != 0) {
        if let Err(e) = std::net::TcpListener::bind(addr) {
            return Err(CmdError::input(format!(
                "--foxglove {addr}: cannot listen there ({e}); another run's live view may hold it: \
                 --foxglove {}:0 picks a free port",
                addr.ip()
            )));
        }
    }
    let mut remote = match &args.remote {
        Some(r) => join::parse_remote(r, &sc).map_err(CmdError::input)?,
        None => BTreeSet::new(),
    };
    let bridge_flies = match &args.bridge_flies {
        Some(b) => bridge_flown(b, &sc)?,
        None => vec![],
    };
    remote.extend(bridge_flies.iter().map(|&i| AgentId::uav(i)));
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("results").join(format!("{}-{run_id}", sc.name)));
    let reply = setup.reply(&sc);
    // The bound is for calm air: a tailwind or a gust can bring a UAV in sooner.
    // And for flight in the plane: a 3D run's has none.
    let t_f_bound = sc.flight().filter(|f| !f.world().wind.on() && !f.mission.three_d()).and_then(|f| {
        let arrival = f.mission.arrival()?;
        let k = &f.uav().kinematics;
        let starts: Vec<([f64; 2], f64)> = setup.uav_starts.iter().map(|u| (u.pos(), u.v)).collect();
        let goals: Vec<[f64; 2]> = setup.goals.iter().map(|g| [g[0], g[1]]).collect();
        Some(decswarm_core::formation::t_f_lower_bound(&starts, &goals, arrival.tolerance, k.v_max, k.f_max))
    });
    let plan = Plan { args, sc, reply, run_id, out, remote, bridge_flies, join_timeout, t_f_bound, foxglove };
    super::super::role(orchestrate(plan))
}

/// `--bridge-flies`: the UAVs, checked against the run (a decentralized formation without
/// the safety layer).
fn bridge_flown(b: &str, sc: &Scenario) -> Result<Vec<usize>, CmdError> {
    let named = join::parse_remote(b, sc).map_err(|e| CmdError::input(e.replace("--remote", "--bridge-flies")))?;
    if let Some(a) = named.iter().find(|a| a.role != Role::Uav) {
        return Err(CmdError::input(format!("--bridge-flies names {a}: the bridge flies UAVs only")));
    }
    let why = match sc.flight() {
        _ if sc.kind() != decswarm_mission::Mission::Formation => Some("a formation run"),
        _ if sc.control != decswarm_mission::scenario::ControlMode::Decentralized => Some("decentralized control"),
        Some(f) if f.safety().on() => Some("no safety layer (the pilot's controls would bypass it)"),
        _ => None,
    };
    if let Some(why) = why {
        return Err(CmdError::input(format!("--bridge-flies: a UAV flown from ROS 2 needs {why}")));
    }
    Ok(named.into_iter().map(|a| a.index).collect())
}

impl Plan {
    /// Where a closed run keeps its credentials and rules; None for an `--open` run.
    pub(super) fn access_dir(&self) -> Option<PathBuf> {
        (!self.args.open).then(|| self.out.join("access"))
    }
}

/// The processes of a run: the world, then the agents.
pub(super) fn processes(sc: &Scenario) -> Vec<AgentId> {
    let mut v = vec![AgentId::WORLD];
    v.extend(sc.agents());
    v
}

/// The run's processes, each with the agents it flies: one agent each, except that local
/// UAVs go `net.uavs_per_process` consecutive ids to a process (a UAV that joins from
/// another host is a process of its own, and ends the block before it).
pub(super) fn process_units(sc: &Scenario, remote: &BTreeSet<AgentId>) -> Vec<Vec<AgentId>> {
    let k = sc.flight().map_or(1, |f| f.net().uavs_per_process.max(1));
    let mut units: Vec<Vec<AgentId>> = vec![];
    for a in processes(sc) {
        let joins_last = a.role == Role::Uav
            && !remote.contains(&a)
            && units.last().is_some_and(|u| {
                u.len() < k
                    && u.last().is_some_and(|l| l.role == Role::Uav && l.index + 1 == a.index && !remote.contains(l))
            });
        match units.last_mut() {
            Some(u) if joins_last => u.push(a),
            _ => units.push(vec![a]),
        }
    }
    units
}

/// The scenario text with every `--set KEY=VALUE` applied, and how errors name its source
/// (the file, and the sets when there are any).
fn with_sets(text: &str, file: &str, sets: &[String]) -> Result<(String, String), CmdError> {
    if sets.is_empty() {
        return Ok((text.to_string(), file.to_string()));
    }
    let edited = decswarm_mission::scenario::apply_sets(text, Path::new(file), sets)
        .map_err(|e| CmdError::input(e.to_string()))?;
    Ok((edited, format!("{file} with --set {}", sets.join(" --set "))))
}

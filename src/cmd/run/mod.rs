//! `decswarm run SCENARIO`: the orchestrator.
//!
//! It hosts the embedded Zenoh router on a free loopback port, serves the resolved
//! scenario on the `config` queryable, spawns the world and every agent as separate
//! processes (each in its own process group), waits for their liveliness tokens, starts
//! tick 0, writes the output files as rows arrive, and stops the swarm with the ladder
//! stop message → SIGTERM → SIGKILL, reaping every child before it exits.
//!
//! A run is closed by default: it writes per-run credentials and access rules to
//! `RUN_DIR/access/` ([`decswarm_net::access`]) before its router opens, the router admits
//! only those users and lets each put and read only its own keys, and every local child
//! gets its own credentials. `--open` opts out.
//!
//! Files: [`children`] (spawning and the stop ladder), [`join`] (`--remote` and the wait
//! for the tokens), [`faults`], [`outputs`] (every file but the summary), [`summary`].

mod children;
mod faults;
mod join;
mod live;
mod outputs;
mod summary;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use decswarm_core::fault::Fault;
use decswarm_core::ids::{AgentId, EndReason, Role};
use decswarm_core::scenario::Scenario;
use decswarm_net::zenoh::{
    handlers::{FifoChannel, FifoChannelHandler},
    query::Query,
    sample::Sample,
    sample::SampleKind,
    Session,
};
use decswarm_net::ConnectArgs;
use decswarm_proto::{
    decode, encode, ConfigReply, Ctl, Death, ErrorReport, Event, FaultSource, InjectReply, InjectRequest, Keys,
    WorldReport,
};

use super::CmdError;
use children::{Children, Spawn};
use outputs::{Outputs, TickReport};
use summary::{Ending, Stats};

#[derive(clap::Args)]
pub struct Args {
    /// The scenario file (TOML).
    scenario: PathBuf,
    /// Output directory (default results/<name>-<run-id>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run id (default: random). Every key of the run lives under swarm/<run-id>/.
    #[arg(long)]
    run_id: Option<String>,
    /// Agents that run elsewhere and join by themselves, e.g. `uav:0-4,sensor:3,world:0`.
    /// They start with `decswarm agent uav --id 3 --run RUN_ID --connect ENDPOINT`.
    #[arg(long)]
    remote: Option<String>,
    /// UNSAFE: run without authentication and access control, so that any client that
    /// reaches the router can join, stop or steer the run. Needed with an external router
    /// (`--connect`), which enforces its own rules.
    #[arg(long)]
    open: bool,
    /// How long to wait for every agent's liveliness token, in seconds.
    #[arg(long, default_value_t = 60.0)]
    join_timeout: f64,
    /// Edits the scenario before the run, as a sweep's `[set]` does: a dotted key and a TOML
    /// value (`--set clock=realtime --set uav.count=30 --set 'formation.size=[80, 40]'`);
    /// a value that is not TOML is a string. Repeatable; the resolved scenario.toml shows
    /// the result.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Serves the run live to the Foxglove app over its WebSocket protocol, on ADDR
    /// (default 127.0.0.1:8765; port 0 picks a free one). The second line of output says
    /// where: `foxglove ws://ADDR`. The channels are those of `decswarm export`.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = live::DEFAULT_ADDR)]
    foxglove: Option<String>,
    /// `--listen` sets where the embedded router listens (default a free port on
    /// 127.0.0.1); `--connect` uses an external router (zenohd) instead of the embedded one.
    #[command(flatten)]
    net: ConnectArgs,
}

/// A run, checked and set up, before anything is started.
struct Plan {
    args: Args,
    sc: Scenario,
    reply: ConfigReply,
    run_id: String,
    out: PathBuf,
    remote: BTreeSet<AgentId>,
    join_timeout: Duration,
    /// Formation: no run can arrive sooner than this (see `Summary::t_f_lower_bound_s`).
    t_f_bound: Option<f64>,
    /// `--foxglove`: where the live view listens.
    foxglove: Option<std::net::SocketAddr>,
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
    let join_timeout =
        decswarm_net::seconds("--join-timeout", args.join_timeout).map_err(|e| CmdError::input(e.to_string()))?;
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
    let remote = match &args.remote {
        Some(r) => join::parse_remote(r, &sc).map_err(CmdError::input)?,
        None => BTreeSet::new(),
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("results").join(format!("{}-{run_id}", sc.name)));
    let reply = ConfigReply {
        scenario_toml: sc.to_toml(),
        goals: setup.goals.clone(),
        observes: setup.observes.clone(),
        edges: setup.graph.edges().iter().map(|&(a, b)| (a as u32, b as u32)).collect(),
    };
    let t_f_bound = (sc.mission == decswarm_core::scenario::Mission::Formation).then(|| {
        let k = &sc.uav.kinematics;
        let starts: Vec<([f64; 2], f64)> = setup.uav_starts.iter().map(|u| (u.pos(), u.v)).collect();
        decswarm_core::formation::t_f_lower_bound(
            &starts,
            &setup.goals,
            sc.formation.arrive_tolerance,
            k.v_max,
            k.f_max,
        )
    });
    super::role(orchestrate(Plan { args, sc, reply, run_id, out, remote, join_timeout, t_f_bound, foxglove }))
}

impl Plan {
    /// Where a closed run keeps its credentials and rules; None for an `--open` run.
    fn access_dir(&self) -> Option<PathBuf> {
        (!self.args.open).then(|| self.out.join("access"))
    }
}

/// The processes of a run: the world, then the agents.
fn processes(sc: &Scenario) -> Vec<AgentId> {
    let mut v = vec![AgentId::WORLD];
    v.extend(sc.agents());
    v
}

/// The run's processes, each with the agents it flies: one agent each, except that local
/// UAVs go `net.uavs_per_process` consecutive ids to a process (a UAV that joins from
/// another host is a process of its own, and ends the block before it).
fn process_units(sc: &Scenario, remote: &BTreeSet<AgentId>) -> Vec<Vec<AgentId>> {
    let k = sc.net.uavs_per_process.max(1);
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

/// The session: the embedded router, on a free loopback port unless --listen says
/// otherwise; or a client of an external router given with --connect. Returns it with the
/// endpoint the children (and remote agents) use. A closed run's router takes the rules of
/// its access directory.
async fn open_session(net: &ConnectArgs, access: Option<&Path>) -> anyhow::Result<(Session, String)> {
    let mut net = net.clone();
    let external = !net.connect.is_empty();
    if net.listen.is_empty() && !external {
        net.listen = vec![format!("tcp/127.0.0.1:{}", decswarm_net::free_loopback_port()?)];
    }
    let endpoint = if external { net.connect[0].clone() } else { net.listen[0].clone() };
    let mut config = decswarm_net::config(&net, if external { "client" } else { "router" })?;
    if let Some(dir) = access {
        decswarm_net::access::close(&mut config, dir, decswarm_net::access::Side::Run)?;
    }
    let session = decswarm_net::open(config).await?;
    Ok((session, endpoint))
}

/// The scenario text with every `--set KEY=VALUE` applied, and how errors name its source
/// (the file, and the sets when there are any).
fn with_sets(text: &str, file: &str, sets: &[String]) -> Result<(String, String), CmdError> {
    if sets.is_empty() {
        return Ok((text.to_string(), file.to_string()));
    }
    let edited =
        decswarm_core::scenario::apply_sets(text, Path::new(file), sets).map_err(|e| CmdError::input(e.to_string()))?;
    Ok((edited, format!("{file} with --set {}", sets.join(" --set "))))
}

/// Prints a line; a closed stdout must not end the run: its output files are what counts.
fn say(line: &str) {
    let _ = writeln!(std::io::stdout(), "{line}");
    let _ = std::io::stdout().flush();
}

/// The run, then its credentials removed: they are for this run only, and every process
/// that held them is gone (or, remote, refused from now on).
async fn orchestrate(p: Plan) -> anyhow::Result<()> {
    let r = run_swarm(&p).await;
    if let Some(dir) = p.access_dir() {
        let _ = std::fs::remove_dir_all(dir);
    }
    r
}

async fn run_swarm(p: &Plan) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let keys = Keys::new(&p.run_id);
    std::fs::create_dir_all(p.out.join("logs"))?;
    let access = p.access_dir();
    if let Some(dir) = &access {
        let units = process_units(&p.sc, &p.remote);
        decswarm_net::access::write(dir, &p.run_id, &units, decswarm_net::access::Reads::of(&p.sc))?;
    }
    let (session, endpoint) = open_session(&p.args.net, access.as_deref()).await?;
    say(&format!("run {} at {endpoint}", p.run_id));

    let queryable = session.declare_queryable(keys.config()).await.map_err(anyhow::Error::msg)?;
    let (reply_bytes, config_key) = (encode(&p.reply), keys.config());
    tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let _ = q.reply(config_key.clone(), reply_bytes.clone()).await;
        }
    });
    let alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .with(FifoChannel::new(decswarm_net::LIVELINESS_TOKENS))
        .await
        .map_err(anyhow::Error::msg)?;
    let metrics = session.declare_subscriber(keys.metrics_all()).await.map_err(anyhow::Error::msg)?;
    let inject = session.declare_queryable(keys.inject()).await.map_err(anyhow::Error::msg)?;
    let mut out = Outputs::create(&p.out, &p.sc, &p.reply.edges)?;
    if let Some(addr) = p.foxglove {
        let live = live::Live::start(addr, &p.sc, &p.reply.edges, outputs::METRICS_HEADER).await?;
        say(&format!("foxglove ws://{}", live.addr));
        out.live = Some(live);
    }
    out.event(&Event::Access { closed: access.is_some(), dir: access.as_ref().map(|d| d.display().to_string()) })?;

    let mut children = Children::default();
    if let Err(e) = start_swarm(p, &keys, &endpoint, &alive, &inject, &mut children, &mut out).await {
        children.shutdown(Duration::ZERO).await;
        return Err(e);
    }
    let startup_s = t0.elapsed().as_secs_f64();
    session.put(keys.ctl(), encode(&Ctl::Start)).await.map_err(anyhow::Error::msg)?;

    let mut o = Orchestrator {
        sc: &p.sc,
        keys: &keys,
        session: &session,
        alive: &alive,
        children,
        out,
        st: Stats::centred(p.sc.fusion.center),
        run_started: Instant::now(),
        deaths: vec![],
        own_errors: ErrorReport::default(),
        agent_errors: BTreeMap::new(),
        faults_done: BTreeSet::new(),
        kills: HashMap::new(),
        known: processes(&p.sc).into_iter().collect(),
    };
    let ticked = o.ticks(&metrics, &inject).await;
    let wall_s = o.run_started.elapsed().as_secs_f64();
    let ticking_s = o.st.first_tick_at.map(|t| t.elapsed().as_secs_f64()).unwrap_or(0.0);
    // Stop ladder: the stop message first. It runs whatever ended the ticks, a write
    // error (a full disk) included, so no child outlives the run.
    let _ = session.put(keys.ctl(), encode(&Ctl::Stop)).await;
    o.children.shutdown(Duration::from_secs(3)).await;
    // A failure is written down as far as it can be, and counts as an interrupted run
    // (a sweep runs it again).
    let (reason, interrupted, failure) = match ticked {
        Ok((reason, interrupted)) => (reason, interrupted, None),
        Err(e) => (EndReason::Failed, true, Some(e)),
    };
    // The processes' last error reports, sent as they stopped.
    tokio::time::sleep(Duration::from_millis(50)).await;
    while let Ok(Some(s)) = metrics.try_recv() {
        o.take_errors(&s)?;
    }
    let _ = o.out.flush();

    let ending = Ending {
        run_id: p.run_id.clone(),
        endpoint,
        reason,
        interrupted,
        deaths: std::mem::take(&mut o.deaths),
        own_errors: o.own_errors.clone(),
        agent_errors: std::mem::take(&mut o.agent_errors),
        startup_s,
        t_f_lower_bound_s: p.t_f_bound,
        wall_s,
        ticking_s,
    };
    let written = summary::write(&summary::summary(&p.sc, &o.st, ending), &p.out);
    // The run as one MCAP file, from the files just written (`decswarm export`), unless
    // writing them failed; a failure here loses nothing, and says so.
    if failure.is_none() && written.is_ok() {
        if let Err(e) = super::export::export(&p.out, &p.out.join("run.mcap")) {
            tracing::warn!("run.mcap not written: {e:#}");
        }
    }
    if let Some(e) = failure {
        return Err(e.context(format!("the swarm was stopped; what could be written is in {}", p.out.display())));
    }
    written?;
    if interrupted {
        anyhow::bail!("interrupted; what was written so far is in {}", p.out.display());
    }
    Ok(())
}

/// Spawns the local processes and waits until every process, remote ones too, is up.
async fn start_swarm(
    p: &Plan,
    keys: &Keys,
    endpoint: &str,
    alive: &Sub,
    inject: &Inject,
    children: &mut Children,
    out: &mut Outputs,
) -> anyhow::Result<()> {
    let child_endpoint = decswarm_net::local_endpoint(endpoint);
    let access = p.access_dir();
    let logs = p.out.join("logs");
    let how = Spawn {
        run_id: &p.run_id,
        endpoint: &child_endpoint,
        zenoh_config: &p.args.net.zenoh_config,
        access: access.as_deref(),
        logs: &logs,
    };
    for unit in process_units(&p.sc, &p.remote).into_iter().filter(|u| !p.remote.contains(&u[0])) {
        if let Err(e) = children.spawn(&unit, &how) {
            children.shutdown(Duration::ZERO).await;
            anyhow::bail!("cannot start {}: {e}", decswarm_net::access::User::of_process(&unit).name());
        }
    }
    if !p.remote.is_empty() {
        let list: Vec<String> = p.remote.iter().map(AgentId::to_string).collect();
        say(&format!("waiting for remote agents: {}", list.join(", ")));
        if let Some(dir) = &access {
            say(&format!("each starts with --zenoh-config {}/<agent>.json5, its own credentials", dir.display()));
        }
        out.event(&Event::Remote { agents: p.remote.iter().copied().collect(), endpoint: endpoint.to_string() })?;
    }
    let join =
        join::Join { keys, run_id: &p.run_id, endpoint, remote: &p.remote, timeout: p.join_timeout, logs: &logs };
    join.wait(processes(&p.sc).into_iter().collect(), alive, inject, children, out).await
}

type Sub = decswarm_net::zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>;
type Inject = decswarm_net::zenoh::query::Queryable<FifoChannelHandler<Query>>;

/// The running part of a run: from the start message to the world's Done.
struct Orchestrator<'a> {
    sc: &'a Scenario,
    keys: &'a Keys,
    session: &'a Session,
    alive: &'a Sub,
    children: Children,
    out: Outputs,
    st: Stats,
    run_started: Instant,
    deaths: Vec<Death>,
    own_errors: ErrorReport,
    agent_errors: BTreeMap<String, ErrorReport>,
    faults_done: BTreeSet<u64>,
    /// Kills not yet seen as deaths: when they were sent, for the detection latency.
    kills: HashMap<AgentId, Instant>,
    /// The processes of the run.
    known: BTreeSet<AgentId>,
}

impl Orchestrator<'_> {
    fn wall(&self) -> f64 {
        self.run_started.elapsed().as_secs_f64()
    }

    /// Takes the world's reports, inject requests and deaths until the run ends. Returns
    /// why it ended and whether a signal interrupted it.
    async fn ticks(&mut self, metrics: &Sub, inject: &Inject) -> anyhow::Result<(EndReason, bool)> {
        let ctrl_c = tokio::signal::ctrl_c();
        tokio::pin!(ctrl_c);
        let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        loop {
            tokio::select! {
                s = metrics.recv_async() => {
                    let Ok(s) = s else { return Ok((EndReason::Unknown, false)) };
                    if let Some(reason) = self.on_metrics(&s).await? {
                        return Ok((reason, false));
                    }
                }
                q = inject.recv_async() => {
                    if let Ok(q) = q {
                        self.on_inject(&q).await?;
                    }
                }
                s = self.alive.recv_async() => {
                    if let Ok(s) = s {
                        if self.on_alive(&s)? {
                            return Ok((EndReason::WorldDied, false));
                        }
                    }
                }
                _ = &mut ctrl_c => return Ok((EndReason::Interrupted, true)),
                _ = sigterm.recv() => return Ok((EndReason::Interrupted, true)),
            }
        }
    }

    /// One sample on `metrics/**`: an error report, or a world report. Some when the run
    /// is over.
    async fn on_metrics(&mut self, s: &Sample) -> anyhow::Result<Option<EndReason>> {
        if self.take_errors(s)? {
            return Ok(None);
        }
        // Only `metrics/world/0` carries world reports.
        if s.key_expr().as_str() != self.keys.world_report() {
            self.own_errors.add_malformed();
            return Ok(None);
        }
        match decode::<WorldReport>(&s.payload().to_bytes()) {
            Ok(WorldReport::Tick { tick, .. }) if tick != self.st.ticks => self.own_errors.add_stale(),
            // Rows of the wrong size would index out of range in the writers.
            Ok(WorldReport::Tick { mission, .. }) if !mission.valid() => self.own_errors.add_malformed(),
            Ok(WorldReport::Tick { tick, t, mission, solve_us, cpu_us, deadline_misses }) => {
                let r =
                    TickReport { tick, t, mission: &mission, solve_us: &solve_us, cpu_us: &cpu_us, deadline_misses };
                self.out.tick(&r, &mut self.st)?;
            }
            Ok(WorldReport::Done { reason, .. }) => return Ok(Some(reason)),
            Ok(WorldReport::FaultsDue { tick })
                if tick < self.st.ticks
                    || self.faults_done.contains(&tick)
                    || !self.sc.faults.iter().any(|f| f.at_tick == tick) =>
            {
                self.own_errors.add_stale()
            }
            Ok(WorldReport::FaultsDue { tick }) => self.faults_due(tick).await?,
            Err(e) => self.own_errors.count(&e),
        }
        Ok(None)
    }

    /// Applies the scenario's faults of tick k, waits for the deaths they cause, and lets
    /// the world go on (`Ctl::FaultsApplied`).
    async fn faults_due(&mut self, tick: u64) -> anyhow::Result<()> {
        self.faults_done.insert(tick);
        let injected = Instant::now();
        let mut killed: BTreeSet<AgentId> = BTreeSet::new();
        let due: Vec<Fault> = self.sc.faults.iter().filter(|f| f.at_tick == tick).map(|f| f.fault).collect();
        for fault in due {
            let res = faults::apply(&fault, &mut self.children, self.session, self.keys).await;
            if let Ok(k) = &res {
                killed.extend(k.iter().copied());
            }
            self.out.event(&faults::event(fault, FaultSource::Scenario, tick, self.wall(), &res))?;
        }
        let applied = Ctl::FaultsApplied { tick, killed: killed.iter().copied().collect() };
        // Wait for the liveliness Delete of every killed agent before the tick runs.
        let until = Instant::now() + Duration::from_secs(3);
        while !killed.is_empty() && Instant::now() < until {
            let Ok(Ok(s)) = tokio::time::timeout(until - Instant::now(), self.alive.recv_async()).await else { break };
            if let (Some(who), SampleKind::Delete) = (self.keys.parse_alive(s.key_expr().as_str()), s.kind()) {
                killed.remove(&who);
                let latency = Some(injected.elapsed().as_secs_f64());
                let d = self.out.death(who, tick, self.wall(), latency)?;
                self.deaths.push(d);
            }
        }
        self.session.put(self.keys.ctl(), encode(&applied)).await.map_err(anyhow::Error::msg)?;
        Ok(())
    }

    /// A `decswarm inject` request: checked against the scenario, applied, recorded and
    /// answered.
    async fn on_inject(&mut self, q: &Query) -> anyhow::Result<()> {
        let bytes = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
        let tick = self.st.ticks;
        let answer = match decode::<InjectRequest>(&bytes) {
            Err(e) => {
                self.own_errors.count(&e);
                InjectReply { applied: false, tick, message: format!("the request does not decode: {e}") }
            }
            Ok(InjectRequest(fault)) => {
                let res = match self.sc.check_fault(&fault) {
                    Ok(()) => faults::apply(&fault, &mut self.children, self.session, self.keys).await,
                    Err(e) => Err(e.to_string()),
                };
                self.out.event(&faults::event(fault, FaultSource::Inject, tick, self.wall(), &res))?;
                match res {
                    Ok(killed) => {
                        for k in killed {
                            self.kills.insert(k, Instant::now());
                        }
                        InjectReply { applied: true, tick, message: format!("{} applied at tick {tick}", fault.kind()) }
                    }
                    Err(e) => InjectReply { applied: false, tick, message: e },
                }
            }
        };
        let _ = q.reply(self.keys.inject(), encode(&answer)).await;
        Ok(())
    }

    /// A liveliness change: a Delete is a death. True when the world died.
    fn on_alive(&mut self, s: &Sample) -> anyhow::Result<bool> {
        let (Some(who), SampleKind::Delete) = (self.keys.parse_alive(s.key_expr().as_str()), s.kind()) else {
            return Ok(false);
        };
        // A token of a name that is not a process of this run is nobody's death.
        if !self.known.contains(&who) {
            return Ok(false);
        }
        let latency = self.kills.remove(&who).map(|t| t.elapsed().as_secs_f64());
        let d = self.out.death(who, self.st.ticks, self.wall(), latency)?;
        self.deaths.push(d);
        Ok(who.role == Role::World)
    }

    /// Takes a process's error report (`metrics/<role>/<i>/errors`): an event when its
    /// count grew. Returns false when the sample is not an error report.
    fn take_errors(&mut self, s: &Sample) -> std::io::Result<bool> {
        let Some(who) = self.keys.parse_errors(s.key_expr().as_str()) else { return Ok(false) };
        // Per-sender counts only for processes of the run, so the map stays bounded.
        if !self.known.contains(&who) {
            self.own_errors.add_malformed();
            return Ok(true);
        }
        match decode::<ErrorReport>(&s.payload().to_bytes()) {
            Ok(r) => {
                let name = who.to_string();
                let (before, late) = self.agent_errors.get(&name).map(|e| (e.total(), e.late)).unwrap_or((0, 0));
                if r.total() > before {
                    let ev = Event::DecodeErrors {
                        agent: who,
                        tick: self.st.ticks,
                        new: r.total() - before,
                        malformed: r.malformed,
                        version: r.version,
                        stale: r.stale,
                    };
                    self.out.event(&ev)?;
                }
                if r.late > late {
                    self.out.event(&Event::LateSubscription { agent: who, tick: self.st.ticks, new: r.late - late })?;
                }
                if r.total() > before || r.late > late {
                    self.agent_errors.insert(name, r);
                }
            }
            Err(e) => self.own_errors.count(&e),
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_uavs_go_in_blocks_of_consecutive_ids_and_a_remote_one_alone() {
        let mut sc = Scenario::default();
        sc.uav.count = 8;
        sc.net.uavs_per_process = 3;
        let names = |remote: &BTreeSet<AgentId>| -> Vec<String> {
            process_units(&sc, remote).iter().map(|u| decswarm_net::access::User::of_process(u).name()).collect()
        };
        assert_eq!(names(&BTreeSet::new()), ["world-0", "uavs-0-2", "uavs-3-5", "uavs-6-7"]);
        let remote: BTreeSet<AgentId> = [AgentId::uav(1), AgentId::uav(5)].into();
        assert_eq!(names(&remote), ["world-0", "uav-0", "uav-1", "uavs-2-4", "uav-5", "uavs-6-7"]);
        sc.net.uavs_per_process = 1;
        assert_eq!(process_units(&sc, &BTreeSet::new()).len(), 9);
    }
}

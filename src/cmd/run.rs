//! `decswarm run SCENARIO`: the orchestrator.
//!
//! It hosts the embedded Zenoh router on a free loopback port, serves the resolved
//! scenario on the `config` queryable, spawns the world and every agent as separate
//! processes (each in its own process group), waits for their liveliness tokens, starts
//! tick 0, writes the output files as rows arrive, and stops the swarm with the ladder
//! stop message → SIGTERM → SIGKILL, reaping every child before it exits.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use decswarm_core::scenario::{ControlMode, Mission, Scenario};
use decswarm_net::zenoh::sample::SampleKind;
use decswarm_net::ConnectArgs;
use decswarm_proto::{
    decode, encode, ConfigReply, Ctl, ErrorReport, InjectReply, InjectRequest, Keys, LinkCmd, WorldReport,
};
use serde_json::json;

use super::CmdError;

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
    /// How long to wait for every agent's liveliness token, in seconds.
    #[arg(long, default_value_t = 60.0)]
    join_timeout: f64,
    /// `--listen` sets where the embedded router listens (default a free port on
    /// 127.0.0.1); `--connect` uses an external router (zenohd) instead of the embedded one.
    #[command(flatten)]
    net: ConnectArgs,
}

/// Parses `uav:0-4,sensor:3,world:0` (or `uav-3`) into agent names.
fn parse_remote(s: &str, sc: &Scenario) -> Result<BTreeSet<String>, String> {
    let mut known = sc.agent_names();
    known.push("world-0".into());
    let mut out = BTreeSet::new();
    for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
        let (role, ids) = item
            .split_once(':')
            .or_else(|| item.rsplit_once('-'))
            .ok_or_else(|| format!("--remote `{item}`: expected role:ids, e.g. uav:0-4"))?;
        let (lo, hi) = match ids.split_once('-') {
            Some((a, b)) => (a.parse::<usize>(), b.parse::<usize>()),
            None => (ids.parse(), ids.parse()),
        };
        let (Ok(lo), Ok(hi)) = (lo, hi) else {
            return Err(format!("--remote `{item}`: ids must be a number or a range like 0-4"));
        };
        for i in lo..=hi {
            let name = format!("{role}-{i}");
            if !known.contains(&name) {
                return Err(format!("--remote names {name}, which is not an agent of this run"));
            }
            out.insert(name);
        }
    }
    Ok(out)
}

pub fn run(args: Args) -> Result<(), CmdError> {
    let file = args.scenario.display().to_string();
    let text =
        std::fs::read_to_string(&args.scenario).map_err(|e| CmdError::input(format!("{file}: cannot read: {e}")))?;
    let sc = Scenario::from_toml_str(&text).map_err(|e| CmdError::input(format!("{file}: {e}")))?.resolved();
    let setup = sc.setup().map_err(|e| CmdError::input(format!("{file}: {e}")))?;
    let run_id = match args.run_id.clone() {
        Some(id) if !id.is_empty() && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') => id,
        Some(id) => return Err(CmdError::input(format!("--run-id `{id}` may hold only letters, digits, - and _"))),
        None => format!("{:08x}", rand::random::<u32>()),
    };
    let remote = match &args.remote {
        Some(r) => parse_remote(r, &sc).map_err(CmdError::input)?,
        None => BTreeSet::new(),
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("results").join(format!("{}-{run_id}", sc.name)));
    let reply = ConfigReply {
        scenario_toml: sc.to_toml(),
        goals: setup.goals.clone(),
        observes: setup.observes.clone(),
        edges: setup.graph.edges().iter().map(|&(a, b)| (a as u32, b as u32)).collect(),
    };
    super::role(orchestrate(args, sc, reply, run_id, out, remote))
}

struct Children {
    procs: Vec<(String, Child)>,
}

impl Children {
    fn pid_of(&self, name: &str) -> Option<i32> {
        self.procs.iter().find(|(n, _)| n == name).map(|(_, c)| c.id() as i32)
    }
    fn exited(&mut self, name: &str) -> bool {
        self.procs.iter_mut().find(|(n, _)| n == name).is_some_and(|(_, c)| matches!(c.try_wait(), Ok(Some(_))))
    }
    fn all_exited(&mut self) -> bool {
        self.procs.iter_mut().all(|(_, c)| matches!(c.try_wait(), Ok(Some(_))))
    }
    fn signal(&mut self, sig: i32) {
        for (_, c) in self.procs.iter_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                // SAFETY: kill(2) on the child's own process group (it is the group leader).
                unsafe { libc::kill(-(c.id() as i32), sig) };
            }
        }
    }
    async fn wait_exit(&mut self, d: Duration) -> bool {
        let until = Instant::now() + d;
        while Instant::now() < until {
            if self.all_exited() {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        self.all_exited()
    }

    /// The stop ladder's last two rungs, then reap everything.
    async fn shutdown(&mut self, grace: Duration) {
        if self.wait_exit(grace).await {
            return;
        }
        self.signal(libc::SIGTERM);
        if self.wait_exit(Duration::from_secs(1)).await {
            return;
        }
        self.signal(libc::SIGKILL);
        for (_, c) in self.procs.iter_mut() {
            let _ = c.wait();
        }
    }
}

#[derive(Default)]
struct Stats {
    ticks: u64,
    solve_us: Vec<f64>,
    t_f: Option<f64>,
    min_pair: f64,
    mean_pair_sum: f64,
    mean_pair_n: u64,
    track: Vec<f64>,
    fusion_sq: Vec<f64>,
    fusion_pos: Vec<f64>,
    nees: Vec<f64>,
    misses: u64,
    first_tick_at: Option<Instant>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    Some(s[((s.len() - 1) as f64 * q).round() as usize])
}

async fn orchestrate(
    args: Args,
    sc: Scenario,
    reply: ConfigReply,
    run_id: String,
    out: PathBuf,
    remote: BTreeSet<String>,
) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let keys = Keys::new(&run_id);
    std::fs::create_dir_all(out.join("logs"))?;
    // The embedded router, on a free loopback port unless --listen says otherwise; or a
    // client of an external router given with --connect.
    let mut net = args.net.clone();
    let external = !net.connect.is_empty();
    if net.listen.is_empty() && !external {
        net.listen = vec![format!("tcp/127.0.0.1:{}", decswarm_net::free_loopback_port()?)];
    }
    let endpoint = if external { net.connect[0].clone() } else { net.listen[0].clone() };
    let session = decswarm_net::open(decswarm_net::config(&net, if external { "client" } else { "router" })?).await?;
    // A closed stdout must not end the run: its output files are what counts.
    let _ = writeln!(std::io::stdout(), "run {run_id} at {endpoint}");
    let _ = std::io::stdout().flush();

    let queryable = session.declare_queryable(keys.config()).await.map_err(anyhow::Error::msg)?;
    let reply_bytes = encode(&reply);
    let config_key = keys.config();
    tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let _ = q.reply(config_key.clone(), reply_bytes.clone()).await;
        }
    });
    let alive =
        session.liveliness().declare_subscriber(keys.alive_all()).history(true).await.map_err(anyhow::Error::msg)?;
    let metrics = session.declare_subscriber(keys.metrics_all()).await.map_err(anyhow::Error::msg)?;
    let inject = session.declare_queryable(keys.inject()).await.map_err(anyhow::Error::msg)?;

    std::fs::write(out.join("scenario.toml"), sc.to_toml())?;
    let mut ticks_csv = BufWriter::new(File::create(out.join("ticks.csv"))?);
    match sc.mission {
        Mission::Fusion => writeln!(ticks_csv, "tick,t,agent,truth_x,truth_y,est_x,est_y,p_xx,p_yy")?,
        _ => writeln!(ticks_csv, "tick,t,agent,x,y,v,heading,f,phi,goal_x,goal_y,neighbours")?,
    }
    ticks_csv.flush()?;
    let mut events = BufWriter::new(File::create(out.join("events.jsonl"))?);
    // Per-tick figures (wall-clock columns are last: everything before them is reproducible).
    let mut metrics_csv = BufWriter::new(File::create(out.join("metrics.csv"))?);
    writeln!(
        metrics_csv,
        "tick,t,live_uavs,min_pair_m,mean_pair_m,tracking_err_m,fusion_sq_err,fusion_pos_sq_err,nees,deadline_misses,t_c_ms_mean,t_c_ms_max"
    )?;
    let mut fusion_log = match sc.mission {
        Mission::Fusion => {
            let edges: Vec<[u32; 2]> = reply.edges.iter().map(|&(a, b)| [a, b]).collect();
            std::fs::write(out.join("graph.json"), json!({"n": sc.fusion.sensors, "edges": edges}).to_string())?;
            Some(BufWriter::new(File::create(out.join("fusion.jsonl"))?))
        }
        _ => None,
    };

    // Spawn world and agents.
    let exe = std::env::current_exe()?;
    let me = std::process::id().to_string();
    let mut roles: Vec<(String, Vec<String>)> = vec![("world-0".into(), vec!["world".into()])];
    for i in 0..sc.n_uavs() {
        roles.push((format!("uav-{i}"), vec!["agent".into(), "uav".into(), "--id".into(), i.to_string()]));
    }
    for i in 0..sc.n_sensors() {
        roles.push((format!("sensor-{i}"), vec!["agent".into(), "sensor".into(), "--id".into(), i.to_string()]));
    }
    if sc.control == ControlMode::Centralized && sc.mission != Mission::Fusion {
        roles.push(("central-0".into(), vec!["agent".into(), "central".into()]));
    }
    let mut expected: BTreeSet<String> = roles.iter().map(|r| r.0.clone()).collect();
    let mut children = Children { procs: vec![] };
    let child_endpoint = decswarm_net::local_endpoint(&endpoint);
    for (name, role_args) in roles.iter().filter(|r| !remote.contains(&r.0)) {
        let log = File::create(out.join("logs").join(format!("{name}.log")))?;
        let mut cmd = std::process::Command::new(&exe);
        cmd.args(role_args)
            .args(["--run", &run_id, "--connect", &child_endpoint, "--parent-pid", &me])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .process_group(0);
        if let Some(z) = &args.net.zenoh_config {
            cmd.arg("--zenoh-config").arg(z);
        }
        match cmd.spawn() {
            Ok(c) => children.procs.push((name.clone(), c)),
            Err(e) => {
                children.shutdown(Duration::ZERO).await;
                anyhow::bail!("cannot start {name}: {e}");
            }
        }
    }

    if !remote.is_empty() {
        let list: Vec<&str> = remote.iter().map(String::as_str).collect();
        let _ = writeln!(std::io::stdout(), "waiting for remote agents: {}", list.join(", "));
        let _ = std::io::stdout().flush();
        writeln!(events, "{}", json!({"event": "remote", "agents": list, "endpoint": endpoint}))?;
        events.flush()?;
    }
    // Wait for every liveliness token.
    let join_timeout = Duration::from_secs_f64(args.join_timeout.max(0.0));
    let join_deadline = Instant::now() + join_timeout;
    while !expected.is_empty() {
        let left = join_deadline.saturating_duration_since(Instant::now());
        tokio::select! {
            s = alive.recv_async() => {
                let s = s.map_err(anyhow::Error::msg)?;
                if let (Some((role, id)), SampleKind::Put) = (keys.parse_alive(s.key_expr().as_str()), s.kind()) {
                    expected.remove(&format!("{role}-{id}"));
                }
            }
            q = inject.recv_async() => {
                if let Ok(q) = q {
                    let waiting: Vec<&str> = expected.iter().map(String::as_str).collect();
                    let answer = InjectReply { applied: false, tick: 0, message: format!("run {run_id} has not started yet; it waits for {}", waiting.join(", ")) };
                    let _ = q.reply(keys.inject(), encode(&answer)).await;
                }
            }
            _ = tokio::time::sleep(left.min(Duration::from_millis(200))) => {
                let died: Vec<String> = children.procs.iter_mut().filter_map(|(n, c)| matches!(c.try_wait(), Ok(Some(_))).then(|| n.clone())).collect();
                if !died.is_empty() || left.is_zero() {
                    let missing: Vec<String> = expected.iter().cloned().collect();
                    children.shutdown(Duration::ZERO).await;
                    let ev = json!({"event": "join_failed", "missing": missing, "exited_early": died});
                    writeln!(events, "{ev}")?;
                    events.flush()?;
                    let missing_remote: Vec<String> = missing.iter().filter(|m| remote.contains(*m)).cloned().collect();
                    if died.is_empty() && missing_remote.len() == missing.len() {
                        return Err(super::InputError(format!(
                            "remote agents did not join run {run_id} at {endpoint} within {:.0} s: {}",
                            join_timeout.as_secs_f64(),
                            missing.join(", ")
                        )).into());
                    }
                    anyhow::bail!("agents did not join: {} (exited early: {}); see {}", missing.join(", "), died.join(", "), out.join("logs").display());
                }
            }
        }
    }
    let startup_s = t0.elapsed().as_secs_f64();
    session.put(keys.ctl(), encode(&Ctl::Start)).await.map_err(anyhow::Error::msg)?;
    let run_started = Instant::now();

    let mut st = Stats { min_pair: f64::INFINITY, ..Default::default() };
    let mut deaths: Vec<serde_json::Value> = vec![];
    let mut reason = String::from("unknown");
    let mut interrupted = false;
    // Dropped messages: the orchestrator's own, and each process's latest report.
    let mut own_errors = ErrorReport::default();
    let mut agent_errors: BTreeMap<String, ErrorReport> = BTreeMap::new();
    let mut faults_done: BTreeSet<u64> = BTreeSet::new();
    // Kills not yet seen as deaths: when they were sent, for the detection latency.
    let mut kills: HashMap<String, Instant> = HashMap::new();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        tokio::select! {
            s = metrics.recv_async() => {
                let Ok(s) = s else { break };
                if take_errors(&s, &keys, &mut agent_errors, &mut own_errors, &mut events, st.ticks)? {
                    continue;
                }
                match decode::<WorldReport>(&s.payload().to_bytes()) {
                    Ok(WorldReport::Tick { tick, .. }) if tick != st.ticks => own_errors.stale += 1,
                    Ok(WorldReport::Tick { tick, t, rows, min_pair_m, mean_pair_m, arrived, solve_us, tracking_err_m, fusion_sq_err, fusion_pos_sq_err, nees, deadline_misses, fusion_lines }) => {
                        st.first_tick_at.get_or_insert_with(Instant::now);
                        let rows_n = rows.len();
                        for r in rows { writeln!(ticks_csv, "{r}")?; }
                        ticks_csv.flush()?;
                        if let Some(f) = fusion_log.as_mut() {
                            for l in fusion_lines { writeln!(f, "{l}")?; }
                            f.flush()?;
                        }
                        let cell = |v: Option<f64>| v.filter(|x| x.is_finite()).map(|x| format!("{x:.6}")).unwrap_or_default();
                        let t_c_mean = (!solve_us.is_empty()).then(|| solve_us.iter().sum::<f64>() / solve_us.len() as f64 / 1e3);
                        let t_c_max = solve_us.iter().copied().reduce(f64::max).map(|u| u / 1e3);
                        let live_uavs = if sc.mission == Mission::Fusion { String::new() } else { rows_n.to_string() };
                        writeln!(metrics_csv, "{tick},{t:.3},{live_uavs},{},{},{},{},{},{},{deadline_misses},{},{}",
                            cell(Some(min_pair_m)), cell(Some(mean_pair_m)), cell(tracking_err_m), cell(fusion_sq_err),
                            cell(fusion_pos_sq_err), cell(nees), cell(t_c_mean), cell(t_c_max))?;
                        metrics_csv.flush()?;
                        st.ticks = tick + 1;
                        st.solve_us.extend(solve_us);
                        if min_pair_m.is_finite() { st.min_pair = st.min_pair.min(min_pair_m); }
                        if mean_pair_m.is_finite() { st.mean_pair_sum += mean_pair_m; st.mean_pair_n += 1; }
                        if arrived && st.t_f.is_none() { st.t_f = Some(t); }
                        st.track.extend(tracking_err_m);
                        st.fusion_sq.extend(fusion_sq_err);
                        st.fusion_pos.extend(fusion_pos_sq_err);
                        st.nees.extend(nees);
                        if deadline_misses > 0 {
                            st.misses += deadline_misses as u64;
                            writeln!(events, "{}", json!({"event": "deadline_miss", "tick": tick, "count": deadline_misses}))?;
                            events.flush()?;
                        }
                    }
                    Ok(WorldReport::Done { reason: r, .. }) => { reason = r; break; }
                    Ok(WorldReport::FaultsDue { tick }) if tick < st.ticks || faults_done.contains(&tick) || !sc.faults.iter().any(|f| f.at_tick == tick) => own_errors.stale += 1,
                    Ok(WorldReport::FaultsDue { tick }) => {
                        faults_done.insert(tick);
                        let injected = Instant::now();
                        let mut killed: BTreeSet<String> = BTreeSet::new();
                        for f in sc.faults.iter().filter(|f| f.at_tick == tick) {
                            let req = InjectRequest { kind: f.kind.clone(), target: f.target.clone(), link: f.link.clone().map(|[a, b]| (a, b)), p: f.p, ms: f.ms };
                            let res = apply_fault(&req, &mut children, &session, &keys).await;
                            if let Ok(Some(k)) = &res { killed.insert(k.clone()); }
                            let mut ev = fault_event(&req, "scenario", tick, run_started.elapsed().as_secs_f64());
                            ev["applied"] = json!(res.is_ok());
                            if let Err(e) = &res { ev["error"] = json!(e); }
                            writeln!(events, "{ev}")?;
                        }
                        events.flush()?;
                        // Wait for the liveliness Delete of every killed agent before the tick runs.
                        let until = Instant::now() + Duration::from_secs(3);
                        while !killed.is_empty() && Instant::now() < until {
                            let Ok(Ok(s)) = tokio::time::timeout(until - Instant::now(), alive.recv_async()).await else { break };
                            if let (Some((role, id)), SampleKind::Delete) = (keys.parse_alive(s.key_expr().as_str()), s.kind()) {
                                let name = format!("{role}-{id}");
                                killed.remove(&name);
                                let latency = Some(injected.elapsed().as_secs_f64());
                                record_death(&mut events, &mut deaths, &name, tick, run_started.elapsed().as_secs_f64(), latency)?;
                            }
                        }
                        events.flush()?;
                        session.put(keys.ctl(), encode(&Ctl::FaultsApplied { tick })).await.map_err(anyhow::Error::msg)?;
                    }
                    Err(e) => own_errors.count(&e),
                }
            }
            q = inject.recv_async() => {
                let Ok(q) = q else { continue };
                let bytes = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                let answer = match decode::<InjectRequest>(&bytes) {
                    Err(e) => { own_errors.count(&e); InjectReply { applied: false, tick: st.ticks, message: format!("the request does not decode: {e}") } }
                    Ok(req) => {
                        let checked = sc.check_fault(&req.kind, req.target.as_deref(), req.link.as_ref().map(|(a, b)| (a.as_str(), b.as_str())), req.p, req.ms)
                            .map_err(|e| format!("`{e}"));
                        let res = match checked {
                            Ok(()) => apply_fault(&req, &mut children, &session, &keys).await,
                            Err(e) => Err(e),
                        };
                        let mut ev = fault_event(&req, "inject", st.ticks, run_started.elapsed().as_secs_f64());
                        ev["applied"] = json!(res.is_ok());
                        if let Err(e) = &res { ev["error"] = json!(e); }
                        writeln!(events, "{ev}")?;
                        events.flush()?;
                        match res {
                            Ok(killed) => {
                                if let Some(k) = killed { kills.insert(k, Instant::now()); }
                                InjectReply { applied: true, tick: st.ticks, message: format!("{} applied at tick {}", req.kind, st.ticks) }
                            }
                            Err(e) => InjectReply { applied: false, tick: st.ticks, message: e },
                        }
                    }
                };
                let _ = q.reply(keys.inject(), encode(&answer)).await;
            }
            s = alive.recv_async() => {
                if let Ok(s) = s {
                    if let (Some((role, id)), SampleKind::Delete) = (keys.parse_alive(s.key_expr().as_str()), s.kind()) {
                        let name = format!("{role}-{id}");
                        let latency = kills.remove(&name).map(|t| t.elapsed().as_secs_f64());
                        record_death(&mut events, &mut deaths, &name, st.ticks, run_started.elapsed().as_secs_f64(), latency)?;
                        events.flush()?;
                        if role == "world" { reason = "world died".into(); break; }
                    }
                }
            }
            _ = &mut ctrl_c => { interrupted = true; reason = "interrupted".into(); break; }
            _ = sigterm.recv() => { interrupted = true; reason = "interrupted".into(); break; }
        }
    }
    let wall_s = st.first_tick_at.map(|t| t.elapsed().as_secs_f64()).unwrap_or(0.0);
    let run_wall = run_started.elapsed().as_secs_f64();
    // Stop ladder: the stop message first.
    let _ = session.put(keys.ctl(), encode(&Ctl::Stop)).await;
    children.shutdown(Duration::from_secs(3)).await;
    // The processes' last error reports, sent as they stopped.
    tokio::time::sleep(Duration::from_millis(50)).await;
    while let Ok(Some(s)) = metrics.try_recv() {
        take_errors(&s, &keys, &mut agent_errors, &mut own_errors, &mut events, st.ticks)?;
    }
    ticks_csv.flush()?;
    events.flush()?;

    let t_c: Vec<f64> = st.solve_us.iter().map(|u| u / 1e3).collect();
    let n = st.fusion_sq.len();
    let mut by_process: BTreeMap<String, u64> = agent_errors.iter().map(|(k, v)| (k.clone(), v.total())).collect();
    if own_errors.total() > 0 {
        by_process.insert("orchestrator".into(), own_errors.total());
    }
    let summary = json!({
        "name": sc.name,
        "run_id": run_id,
        "endpoint": endpoint,
        "mission": sc.mission,
        "control": sc.control,
        "clock": sc.clock,
        "seed": sc.seed,
        "n_uavs": sc.n_uavs(),
        "n_sensors": sc.n_sensors(),
        "ticks": st.ticks,
        "end_reason": reason,
        "interrupted": interrupted,
        "t_c_ms": mean(&t_c),
        "t_c_p50_ms": percentile(&t_c, 0.5),
        "t_c_p99_ms": percentile(&t_c, 0.99),
        "t_f_s": st.t_f,
        "min_pairwise_distance_m": st.min_pair.is_finite().then_some(st.min_pair),
        "mean_pairwise_distance_m": (st.mean_pair_n > 0).then(|| st.mean_pair_sum / st.mean_pair_n as f64),
        "tracking_error_m": mean(&st.track),
        "fusion_error": mean(&st.fusion_sq),
        "fusion_pos_rmse_m": mean(&st.fusion_pos).map(f64::sqrt),
        "nees": mean(&st.nees),
        "fusion_ticks": n,
        "deaths": deaths,
        "deadline_misses": st.misses,
        "decode_errors": own_errors.total() + agent_errors.values().map(|e| e.total()).sum::<u64>(),
        "decode_errors_by_process": by_process,
        "startup_s": startup_s,
        "wall_s": run_wall,
        "ticks_per_s": if wall_s > 0.0 { st.ticks as f64 / wall_s } else { 0.0 },
    });
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    print_table(&summary, &out);
    if interrupted {
        anyhow::bail!("interrupted; what was written so far is in {}", out.display());
    }
    Ok(())
}

/// Takes a process's error report (`metrics/<role>/<i>/errors`): an event when its count
/// grew. Returns false when the sample is not an error report.
fn take_errors(
    s: &decswarm_net::zenoh::sample::Sample,
    keys: &Keys,
    agent_errors: &mut BTreeMap<String, ErrorReport>,
    own_errors: &mut ErrorReport,
    events: &mut impl Write,
    tick: u64,
) -> std::io::Result<bool> {
    let Some((role, id)) = keys.parse_errors(s.key_expr().as_str()) else { return Ok(false) };
    match decode::<ErrorReport>(&s.payload().to_bytes()) {
        Ok(r) => {
            let name = format!("{role}-{id}");
            let before = agent_errors.get(&name).map(|e| e.total()).unwrap_or(0);
            if r.total() > before {
                let ev = json!({"event": "decode_errors", "agent": name, "tick": tick, "new": r.total() - before,
                    "malformed": r.malformed, "version": r.version, "stale": r.stale});
                writeln!(events, "{ev}")?;
                events.flush()?;
                agent_errors.insert(name, r);
            }
        }
        Err(e) => own_errors.count(&e),
    }
    Ok(true)
}

/// Applies one fault. Signals go to the agent's process group; link faults go out on `ctl`
/// to every receiver. Returns the name of a killed agent, whose death is then awaited.
async fn apply_fault(
    f: &InjectRequest,
    children: &mut Children,
    session: &decswarm_net::zenoh::Session,
    keys: &Keys,
) -> Result<Option<String>, String> {
    let target = f.target.clone().unwrap_or_default();
    let sig = match f.kind.as_str() {
        "kill" => libc::SIGKILL,
        "pause" => libc::SIGSTOP,
        "resume" => libc::SIGCONT,
        _ => {
            let pair = f.link.clone();
            let cmd = match (f.kind.as_str(), pair) {
                ("link_down", Some((a, b))) => LinkCmd::Down { a, b },
                ("link_up", Some((a, b))) => LinkCmd::Up { a, b },
                ("loss", link) => LinkCmd::Loss { link, p: f.p.unwrap_or(0.0) },
                ("delay", Some((a, b))) => LinkCmd::Delay { a, b, ms: f.ms.unwrap_or(0.0) },
                (k, _) => return Err(format!("a {k} fault needs a link")),
            };
            session.put(keys.ctl(), encode(&Ctl::Link(cmd))).await.map_err(|e| format!("cannot publish: {e}"))?;
            return Ok(None);
        }
    };
    let Some(pid) = children.pid_of(&target) else {
        return Err(format!("{target} is not a process this orchestrator started (remote, or unknown)"));
    };
    if children.exited(&target) {
        return Err(format!("{target} has already exited"));
    }
    // SAFETY: kill(2) on the process group of a child we spawned and have not reaped.
    unsafe { libc::kill(-pid, sig) };
    Ok((sig == libc::SIGKILL).then_some(target))
}

fn fault_event(f: &InjectRequest, source: &str, tick: u64, wall_s: f64) -> serde_json::Value {
    let mut ev = json!({"event": "fault", "kind": f.kind, "source": source, "tick": tick, "wall_s": wall_s});
    if let Some(t) = &f.target {
        ev["target"] = json!(t);
    }
    if let Some((a, b)) = &f.link {
        ev["link"] = json!([a, b]);
    }
    if let Some(p) = f.p {
        ev["p"] = json!(p);
    }
    if let Some(ms) = f.ms {
        ev["ms"] = json!(ms);
    }
    ev
}

/// One death: a line in events.jsonl and an entry of summary.json's `deaths`, with the
/// detection latency when the death followed a fault the orchestrator injected.
fn record_death(
    events: &mut impl Write,
    deaths: &mut Vec<serde_json::Value>,
    name: &str,
    tick: u64,
    wall_s: f64,
    latency: Option<f64>,
) -> std::io::Result<()> {
    let mut ev = json!({"event": "death", "agent": name, "tick": tick, "wall_s": wall_s});
    let mut d = json!({"id": name, "tick": tick});
    if let Some(l) = latency {
        ev["detection_latency_s"] = json!(l);
        d["detection_latency_s"] = json!(l);
    }
    writeln!(events, "{ev}")?;
    deaths.push(d);
    Ok(())
}

fn print_table(s: &serde_json::Value, out: &std::path::Path) {
    let f = |k: &str| match &s[k] {
        serde_json::Value::Null => "-".to_string(),
        serde_json::Value::Number(n) => n.as_f64().map(|v| format!("{v:.4}")).unwrap_or_default(),
        v => v.to_string().trim_matches('"').to_string(),
    };
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "{:<26} {}", "name", f("name"));
    for k in [
        "mission",
        "control",
        "ticks",
        "end_reason",
        "t_c_ms",
        "t_c_p99_ms",
        "t_f_s",
        "min_pairwise_distance_m",
        "mean_pairwise_distance_m",
        "tracking_error_m",
        "fusion_error",
        "nees",
        "deadline_misses",
        "startup_s",
        "ticks_per_s",
    ] {
        let _ = writeln!(o, "{k:<26} {}", f(k));
    }
    let _ = writeln!(o, "{:<26} {}", "output", out.display());
}

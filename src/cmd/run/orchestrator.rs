//! The orchestrator: the router and its session, the swarm started and joined, then each
//! tick's reports, faults, deaths and `decswarm inject` requests, until the run ends.

use super::*;

/// The session: the embedded router, on a free loopback port unless --listen says
/// otherwise; or a client of an external router given with --connect. Returns it with the
/// endpoint the children (and remote agents) use. A closed run's router takes the rules of
/// its access directory; every run's router, open or closed, the guard of its shape
/// (`decswarm_net::guard`).
async fn open_session(
    net: &ConnectArgs,
    access: Option<&Path>,
    shape: decswarm_net::guard::Shape,
) -> anyhow::Result<(Session, String)> {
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
    if !external {
        decswarm_net::guard::apply(&mut config, shape)?;
    }
    let session = decswarm_net::open(config).await?;
    Ok((session, endpoint))
}

/// The run, then its credentials removed: they are for this run only, and every process
/// that held them is gone (or, remote, refused from now on).
pub(super) async fn orchestrate(p: Plan) -> anyhow::Result<()> {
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
    crate::cmd::log::to_file(&p.out.join("logs/orchestrator.log"))?;
    let access = p.access_dir();
    if let Some(dir) = &access {
        let units = process_units(&p.sc, &p.remote);
        let reads = decswarm_net::access::Reads::of(&p.sc, p.args.goals_input, p.bridge_flies.clone());
        decswarm_net::access::write(dir, &p.run_id, &units, &reads, decswarm_net::guard::Shape::of(&p.sc))?;
    }
    let shape = decswarm_net::guard::Shape::of(&p.sc);
    let (session, endpoint) = open_session(&p.args.net, access.as_deref(), shape).await?;
    say(&format!("run {} at {endpoint}", p.run_id));
    let (alive, metrics, inject) = serve(p, &keys, &session).await?;
    let goals = match p.args.goals_input {
        true => Some(session.declare_queryable(keys.goals_input()).await.map_err(anyhow::Error::msg)?),
        false => None,
    };
    let mut out = Outputs::create(&p.out, &p.sc, &p.reply.edges)?;
    if let Some(addr) = p.foxglove {
        let live =
            live::Live::start(addr, &p.sc, &p.reply.edges, &outputs::metrics_header(outputs::has_obstacles(&p.sc)))
                .await?;
        say(&format!("foxglove ws://{}", live.addr));
        if let Some(w) = live::exposed(live.addr) {
            eprintln!("decswarm: warning: {w}");
        }
        out.live = Some(live);
    }
    out.event(&Event::Access { closed: access.is_some(), dir: access.as_ref().map(|d| d.display().to_string()) })?;

    let mut children = Children::default();
    if let Err(e) = start_swarm(p, &keys, &endpoint, &alive, &inject, &mut children, &mut out).await {
        children.shutdown(Duration::ZERO).await;
        return Err(e);
    }
    let startup_s = t0.elapsed().as_secs_f64();
    let cpu_at_start = cpu_now(&mut children);
    session.put(keys.ctl(), encode(&Ctl::Start)).await.map_err(anyhow::Error::msg)?;

    let mut o = Orchestrator {
        sc: &p.sc,
        keys: &keys,
        session: &session,
        alive: &alive,
        children,
        out,
        st: Stats::default(),
        run_started: Instant::now(),
        deaths: vec![],
        own_errors: ErrorReport::default(),
        agent_errors: BTreeMap::new(),
        faults_done: BTreeSet::new(),
        kills: HashMap::new(),
        known: processes(&p.sc).into_iter().collect(),
    };
    let ticked = o.ticks(&metrics, &inject, goals.as_ref()).await;
    let wall_s = o.run_started.elapsed().as_secs_f64();
    let ticking_s = o.st.first_tick_at.map(|t| t.elapsed().as_secs_f64()).unwrap_or(0.0);
    // Measured only where every process is ours and alive to the end.
    let cpu_s = (p.remote.is_empty() && o.deaths.is_empty() && p.args.net.connect.is_empty())
        .then(|| cpu_now(&mut o.children).zip(cpu_at_start).map(|(b, a)| b.minus(&a)))
        .flatten();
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
        cpu_s,
    };
    conclude(p, &o.st, ending, failure)
}

/// The run's own keys: the configuration every process fetches, the liveliness tokens,
/// the processes' reports, and the inject queryable.
///
/// The orchestrator's session is the run's router, so a handler that blocks blocks the
/// router's receive thread of whichever link the message came on. The configuration
/// queries come from every process at once: they go to a channel that never blocks (a
/// query it has no room for is dropped, and its process asks again), and a thread of
/// their own answers them, since a reply waits for room in the querier's transmit queue.
/// The reports' channel holds a start-up's worth of them, as the liveliness channel does.
async fn serve(p: &Plan, keys: &Keys, session: &Session) -> anyhow::Result<Served> {
    let processes = processes(&p.sc).len();
    let (tx, rx) = std::sync::mpsc::sync_channel::<Query>(4 * processes + 64);
    session
        .declare_queryable(keys.config())
        .callback(move |q| {
            let _ = tx.try_send(q);
        })
        .background()
        .await
        .map_err(anyhow::Error::msg)?;
    let (reply_bytes, config_key) = (encode(&p.reply), keys.config());
    std::thread::Builder::new().name("config-replies".into()).spawn(move || {
        use decswarm_net::zenoh::Wait;
        // Ends when the session closes and drops the callback that holds the sender.
        while let Ok(q) = rx.recv() {
            let _ = q.reply(config_key.clone(), reply_bytes.clone()).wait();
        }
    })?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .with(FifoChannel::new(decswarm_net::LIVELINESS_TOKENS))
        .await
        .map_err(anyhow::Error::msg)?;
    let metrics = session
        .declare_subscriber(keys.metrics_all())
        .with(FifoChannel::new(decswarm_net::LIVELINESS_TOKENS.max(16 * processes)))
        .await
        .map_err(anyhow::Error::msg)?;
    let inject = session.declare_queryable(keys.inject()).await.map_err(anyhow::Error::msg)?;
    Ok((alive, metrics, inject))
}

/// The liveliness subscriber, the reports' subscriber and the inject queryable.
type Served = (Sub, Sub, Inject);

/// The summary, then `run.mcap` from the files just written (`decswarm export`) unless
/// writing them failed; a failure of the export loses nothing, and says so. The run's
/// error, if it had one, or an interruption, comes last.
fn conclude(p: &Plan, st: &Stats, ending: Ending, failure: Option<anyhow::Error>) -> anyhow::Result<()> {
    let interrupted = ending.interrupted;
    let written = summary::write(&summary::summary(&p.sc, st, ending), &p.out, &p.sc);
    if failure.is_none() && written.is_ok() {
        if let Err(e) = super::super::export::export(&p.out, &p.out.join("run.mcap")) {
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
        join_timeout: p.join_timeout,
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
    async fn ticks(
        &mut self,
        metrics: &Sub,
        inject: &Inject,
        goals: Option<&Inject>,
    ) -> anyhow::Result<(EndReason, bool)> {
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
                q = async {
                    match goals {
                        Some(g) => g.recv_async().await.ok(),
                        None => std::future::pending().await,
                    }
                } => {
                    if let Some(q) = q {
                        self.on_goals(&q).await?;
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
            // More capped computations than computations would put the capped share above 1.
            Ok(WorldReport::Tick { solve_us, capped, .. }) if capped as usize > solve_us.len() => {
                self.own_errors.add_malformed()
            }
            Ok(WorldReport::Tick { tick, t, mission, solve_us, cpu_us, capped, deadline_misses }) => {
                let r = TickReport {
                    tick,
                    t,
                    mission: &mission,
                    solve_us: &solve_us,
                    cpu_us: &cpu_us,
                    capped,
                    deadline_misses,
                };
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

    /// New goals from the bridge (`--goals-input`): checked against the scenario, sent to
    /// the world (`Ctl::Goals`, which it takes before its next tick), recorded and
    /// answered. A request that does not decode or does not fit is refused and counted.
    async fn on_goals(&mut self, q: &Query) -> anyhow::Result<()> {
        let bytes = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
        let tick = self.st.ticks;
        let (goals, checked) = match decode::<GoalsRequest>(&bytes) {
            Err(e) => {
                self.own_errors.count(&e);
                (vec![], Err(format!("the request does not decode: {e}")))
            }
            Ok(GoalsRequest { goals }) => {
                let c = self.sc.check_goals(&goals);
                (goals, c)
            }
        };
        let applied = match checked {
            Ok(()) => {
                let ctl = Ctl::Goals { goals: goals.clone() };
                self.session.put(self.keys.ctl(), encode(&ctl)).await.map_err(|e| e.to_string())
            }
            Err(e) => Err(e),
        };
        let answer = match &applied {
            Ok(()) => {
                self.st.goals_applied += 1;
                InjectReply {
                    applied: true,
                    tick,
                    message: format!("{} goals, from the tick after {tick}", goals.len()),
                }
            }
            Err(e) => {
                self.st.goals_refused += 1;
                InjectReply { applied: false, tick, message: e.clone() }
            }
        };
        // A refused request's goals are in the event only if they are few: a flood of
        // large ones must not fill the disk.
        let shown = if applied.is_ok() || goals.len() <= self.sc.n_uavs() { goals } else { vec![] };
        let error = applied.err();
        self.out.event(&Event::Goals { tick, wall_s: self.wall(), applied: error.is_none(), goals: shown, error })?;
        let _ = q.reply(self.keys.goals_input(), encode(&answer)).await;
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

/// The CPU time used so far by the orchestrator (and the router it hosts) and by every
/// child, by kind. None without `/proc`.
fn cpu_now(children: &mut Children) -> Option<CpuSplit> {
    let own = super::children::cpu_seconds("/proc/self/stat")?;
    Some(CpuSplit { orchestrator: own, ..children.cpu_by_role() })
}

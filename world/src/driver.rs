//! The world's tick loop, shared by every mission: the fault handshake, the liveness
//! drain, publishing the tick's inputs, the wait for the agents' answers (all of them in
//! lockstep, or the deadline; the tick's wall-clock end in realtime), the mission's pure
//! step, the report, and Done. `docs/tick.md` has the whole sequence.

use std::collections::{BTreeSet, HashMap};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;
use decswarm_core::ids::{AgentId, EndReason, Role};
use decswarm_mission::fusion::FusionWorld;
use decswarm_mission::scenario::{Clock, Scenario};
use decswarm_net::zenoh::{handlers::FifoChannelHandler, pubsub::Subscriber, sample::Sample, Session};
use decswarm_net::{lock, outlet, send, Errors, Liveness, Outlet};
use decswarm_proto::{decode, ControlMsg, Ctl, Keys, LinkCmd, MissionTick, Plan, SensorEstimate, WorldReport};
use tokio::sync::Notify;

use crate::inbox::{Inbound, Inbox};
use crate::uavs::UavWorld;

pub type CtlSub = Subscriber<FifoChannelHandler<Sample>>;

/// A mission's truth as the driver sees it: the inputs of a tick out, the answers in.
pub trait MissionWorld {
    /// What the agents answer a tick with.
    type Answer: Inbound + Send + 'static;
    /// The agents that answer: UAVs or sensors.
    const ROLE: Role;
    fn n(&self) -> usize;
    /// The state dimension of the answers' estimates (fusion), 0 when they carry none.
    fn dim(&self) -> usize;
    /// The key agent i answers on, and the key of its input.
    fn answer_key(keys: &Keys, i: usize) -> String;
    fn input_key(keys: &Keys, i: usize) -> String;
    /// Tick k's inputs, one per live agent, already encoded.
    fn inputs(&mut self, k: u64, dead: &[bool]) -> Vec<(usize, Vec<u8>)>;
    /// Whether a tick also waits for the command centre's plan (central tracking fusion).
    fn wants_plan(&self) -> bool {
        false
    }
    /// A link fault, before the inputs of the tick it applies to.
    fn link(&mut self, _cmd: &LinkCmd) {}
    /// New goals (`Ctl::Goals`), before the inputs of the tick they apply from. False
    /// where they do not fit the mission (no goals, or not one for each agent).
    fn goals(&mut self, _goals: &[decswarm_proto::WireGoal]) -> bool {
        false
    }
    /// Integrates (or scores) tick k with the answers (and the plan) that came. The
    /// report's `t`, and whether the run ends here.
    fn step(
        &mut self,
        k: u64,
        got: &HashMap<usize, Self::Answer>,
        plan: Option<Plan>,
        dead: &[bool],
    ) -> (Step, Option<EndReason>);
}

pub struct Step {
    pub t: f64,
    pub mission: MissionTick,
    pub solve_us: Vec<f64>,
    pub cpu_us: Vec<f64>,
    /// How many of the computations stopped at NBO's iteration cap.
    pub capped: u32,
    pub misses: u32,
}

impl MissionWorld for UavWorld {
    type Answer = ControlMsg;
    const ROLE: Role = Role::Uav;
    fn n(&self) -> usize {
        UavWorld::n(self)
    }
    fn dim(&self) -> usize {
        UavWorld::dim(self)
    }
    fn answer_key(keys: &Keys, i: usize) -> String {
        keys.control(i)
    }
    fn wants_plan(&self) -> bool {
        UavWorld::wants_plan(self)
    }
    fn link(&mut self, cmd: &LinkCmd) {
        UavWorld::link(self, cmd)
    }
    fn goals(&mut self, goals: &[decswarm_proto::WireGoal]) -> bool {
        UavWorld::set_goals(self, goals)
    }
    fn input_key(keys: &Keys, i: usize) -> String {
        keys.nav(i)
    }
    fn inputs(&mut self, k: u64, dead: &[bool]) -> Vec<(usize, Vec<u8>)> {
        self.navs(k, dead).into_iter().map(|(i, n)| (i, decswarm_proto::encode(&n))).collect()
    }
    fn step(
        &mut self,
        k: u64,
        got: &HashMap<usize, ControlMsg>,
        plan: Option<Plan>,
        dead: &[bool],
    ) -> (Step, Option<EndReason>) {
        let s = UavWorld::step(self, got, plan.map(|p| p.tracks), dead);
        let end = (s.arrived && self.stop_on_arrival()).then_some(EndReason::Arrived);
        let t = (k + 1) as f64 * self.dt();
        (
            Step { t, mission: s.mission, solve_us: s.solve_us, cpu_us: s.cpu_us, capped: s.capped, misses: s.misses },
            end,
        )
    }
}

impl MissionWorld for FusionWorld {
    type Answer = SensorEstimate;
    const ROLE: Role = Role::Sensor;
    fn n(&self) -> usize {
        FusionWorld::n(self)
    }
    fn dim(&self) -> usize {
        FusionWorld::dim(self)
    }
    fn answer_key(keys: &Keys, i: usize) -> String {
        keys.ack(i)
    }
    fn input_key(keys: &Keys, i: usize) -> String {
        keys.meas(i)
    }
    fn inputs(&mut self, k: u64, dead: &[bool]) -> Vec<(usize, Vec<u8>)> {
        self.measurements(k, dead).into_iter().map(|(i, m)| (i, decswarm_proto::encode(&m))).collect()
    }
    fn step(
        &mut self,
        k: u64,
        got: &HashMap<usize, SensorEstimate>,
        _plan: Option<Plan>,
        dead: &[bool],
    ) -> (Step, Option<EndReason>) {
        let s = self.score(got, dead);
        let t = k as f64 * self.dt();
        (Step { t, mission: s.mission, solve_us: vec![], cpu_us: vec![], capped: 0, misses: s.misses }, None)
    }
}

/// The zenoh side of one run of the world.
pub struct Driver<'a> {
    pub session: &'a Session,
    pub keys: &'a Keys,
    pub sc: &'a Scenario,
    pub ctl: &'a CtlSub,
    pub live: &'a mut Liveness,
    pub errors: &'a mut Errors,
    /// Link faults received, for the world to take before its next inputs.
    pub links: Vec<LinkCmd>,
    /// New goals received (the last of them), for the world to take before its next inputs.
    pub goals: Option<Vec<decswarm_proto::WireGoal>>,
    /// Agents the orchestrator killed (`Ctl::FaultsApplied`) whose token's end this
    /// process has not seen yet: dead all the same.
    pub killed: BTreeSet<AgentId>,
}

/// Where the world waits for a tick's answers.
struct Waiting<M> {
    inbox: Arc<Mutex<Inbox<M>>>,
    complete: Arc<Notify>,
}

impl Driver<'_> {
    pub async fn run<W: MissionWorld>(mut self, mut world: W) -> Result<()> {
        let n = world.n();
        // The subscriber lives as long as the loop.
        let (_answers, wait) = self.answers::<W>(n, world.dim()).await?;
        let _plans = if world.wants_plan() { Some(self.plans(&wait).await?) } else { None };
        let report = outlet(self.session, self.keys.world_report()).await?;
        let mut inputs: Vec<Outlet> = Vec::with_capacity(n);
        for i in 0..n {
            inputs.push(outlet(self.session, W::input_key(self.keys, i)).await?);
        }
        let sc = self.sc;
        let tick_wall = Duration::from_secs_f64(sc.dt / sc.speed);
        let mut dead = vec![false; n];
        let mut reason = EndReason::MaxTicks;
        let mut ticks_done = 0;
        for k in 0..sc.max_ticks {
            if sc.faults.iter().any(|f| f.at_tick == k) {
                send(&report, &WorldReport::FaultsDue { tick: k }).await;
                self.wait_for_faults(k).await;
            }
            self.errors.report(self.session, false).await;
            let started = Instant::now();
            self.live.drain();
            self.refresh_dead(W::ROLE, &mut dead);
            {
                let mut inbox = lock(&wait.inbox);
                inbox.expect_plan(world.wants_plan() && self.live.central_live());
                inbox.open(k, &dead);
            }
            for cmd in std::mem::take(&mut self.links) {
                world.link(&cmd);
            }
            if let Some(g) = self.goals.take() {
                if world.goals(&g) {
                    tracing::info!("new goals from tick {k}");
                } else {
                    self.errors.malformed();
                }
            }
            for (i, bytes) in world.inputs(k, &dead) {
                if let Err(e) = inputs[i].put(bytes).await {
                    tracing::warn!("put {}: {e}", inputs[i].key_expr());
                }
            }
            let stopped = self.collect(W::ROLE, &wait, started, &mut dead).await;
            let (got, plan, dropped) = lock(&wait.inbox).close();
            self.errors.add(&dropped);
            if stopped {
                reason = EndReason::Stopped;
                break;
            }
            let (step, end) = world.step(k, &got, plan, &dead);
            let tick = WorldReport::Tick {
                tick: k,
                t: step.t,
                mission: step.mission,
                solve_us: step.solve_us,
                cpu_us: step.cpu_us,
                capped: step.capped,
                deadline_misses: step.misses,
            };
            send(&report, &tick).await;
            ticks_done = k + 1;
            if let Some(r) = end {
                reason = r;
                break;
            }
            if sc.clock == Clock::Realtime {
                tokio::time::sleep_until((started + tick_wall).into()).await;
            }
        }
        send(&report, &WorldReport::Done { ticks: ticks_done, reason }).await;
        self.wait_for_stop().await;
        Ok(())
    }

    /// The answers' subscriber: it takes them on zenoh's receive thread, and the loop
    /// wakes once per tick, when the last one is in, rather than once per answer.
    async fn answers<W: MissionWorld>(
        &self,
        n: usize,
        dim: usize,
    ) -> Result<(Vec<Subscriber<()>>, Waiting<W::Answer>)> {
        let inbox = Arc::new(Mutex::new(Inbox::<W::Answer>::new(n, dim)));
        let wait = Waiting { inbox, complete: Arc::new(Notify::new()) };
        // One subscription per agent rather than one wildcard: the router's resource of an
        // exactly subscribed key keeps its matches, which the agents' outlets rely on (see
        // `decswarm_net::Outlet`).
        let mut subs = Vec::with_capacity(n);
        for i in 0..n {
            let (inbox, complete) = (wait.inbox.clone(), wait.complete.clone());
            let sub = self
                .session
                .declare_subscriber(W::answer_key(self.keys, i))
                .callback(move |s| {
                    // The sender is who its key says: this subscription's key is agent i's.
                    if lock(&inbox).take(Some(i), &s.payload().to_bytes()) {
                        complete.notify_one();
                    }
                })
                .await
                .map_err(anyhow::Error::msg)?;
            subs.push(sub);
        }
        Ok((subs, wait))
    }

    /// The command centre's plans (central tracking fusion), taken into the same inbox.
    async fn plans<M: Inbound + Send + 'static>(&self, wait: &Waiting<M>) -> Result<Subscriber<()>> {
        let (inbox, complete) = (wait.inbox.clone(), wait.complete.clone());
        self.session
            .declare_subscriber(self.keys.plan())
            .callback(move |s| {
                if lock(&inbox).take_plan(&s.payload().to_bytes()) {
                    complete.notify_one();
                }
            })
            .await
            .map_err(anyhow::Error::msg)
    }

    /// Marks the agents whose token went away, or that a scenario fault killed (the
    /// liveliness subscriber may see the token's end only after `Ctl::FaultsApplied`; the
    /// tick would then be decided on the race). A UAV stays dead (the world stops flying
    /// it); a sensor whose token comes back after its end was seen counts again.
    fn refresh_dead(&mut self, role: Role, dead: &mut [bool]) {
        for (i, d) in dead.iter_mut().enumerate() {
            let id = AgentId { role, index: i };
            let gone = match role {
                Role::Uav => !self.live.uav_live(i),
                Role::Sensor => !self.live.sensor_live(i),
                Role::World | Role::Central => false,
            };
            if gone {
                self.killed.remove(&id);
            }
            let killed = self.killed.contains(&id);
            *d = match role {
                Role::Uav => *d || gone || killed,
                Role::Sensor => gone || killed,
                Role::World | Role::Central => false,
            };
        }
    }

    /// Waits for the tick's answers: in lockstep until every live agent answered or the
    /// deadline passed, in realtime until the tick's wall-clock end. True on a stop.
    async fn collect<M: Inbound>(
        &mut self,
        role: Role,
        wait: &Waiting<M>,
        started: Instant,
        dead: &mut [bool],
    ) -> bool {
        let sc = self.sc;
        let until = started
            + match sc.clock {
                Clock::Realtime => Duration::from_secs_f64(sc.dt / sc.speed),
                Clock::Lockstep => Duration::from_secs_f64(sc.step_deadline_ms / 1e3),
            };
        loop {
            if sc.clock == Clock::Lockstep && lock(&wait.inbox).complete() {
                return false;
            }
            if Instant::now() >= until {
                return false;
            }
            tokio::select! {
                _ = wait.complete.notified() => {}
                _ = self.live.next() => {
                    self.refresh_dead(role, dead);
                    let mut inbox = lock(&wait.inbox);
                    inbox.expect_live(dead);
                    if !self.live.central_live() {
                        inbox.expect_plan(false);
                    }
                }
                s = self.ctl.recv_async() => {
                    if let Ok(s) = s {
                        match decode::<Ctl>(&s.payload().to_bytes()) {
                            Ok(Ctl::Stop) => return true,
                            Ok(Ctl::Link(cmd)) => self.links.push(cmd),
                            Ok(Ctl::Goals { goals }) => self.goals = Some(goals),
                            Ok(Ctl::Start | Ctl::FaultsApplied { .. }) => {}
                            Err(e) => self.errors.decode(&e),
                        }
                    }
                }
                _ = tokio::time::sleep_until(until.into()) => return false,
            }
        }
    }

    /// Waits (at most 5 s) for the orchestrator to apply the faults due at tick k.
    async fn wait_for_faults(&mut self, k: u64) {
        let (ctl, live, errors, links, dead, goals) =
            (self.ctl, &mut *self.live, &mut *self.errors, &mut self.links, &mut self.killed, &mut self.goals);
        let n = (self.sc.n_uavs(), self.sc.n_sensors());
        let _ = tokio::time::timeout(Duration::from_secs(5), async {
            loop {
                tokio::select! {
                    s = ctl.recv_async() => {
                        let Ok(s) = s else { return };
                        match decode::<Ctl>(&s.payload().to_bytes()) {
                            Ok(Ctl::FaultsApplied { tick, killed }) if tick == k => {
                                // Only agents of this run count; anything else is dropped.
                                let ours = |a: &AgentId| match a.role {
                                    Role::Uav => a.index < n.0,
                                    Role::Sensor => a.index < n.1,
                                    Role::World | Role::Central => false,
                                };
                                dead.extend(killed.into_iter().filter(ours));
                                return;
                            }
                            Ok(Ctl::FaultsApplied { .. }) => errors.stale(),
                            Ok(Ctl::Link(cmd)) => links.push(cmd),
                            Ok(Ctl::Goals { goals: g }) => *goals = Some(g),
                            Ok(Ctl::Start | Ctl::Stop) => {}
                            Err(e) => errors.decode(&e),
                        }
                    }
                    _ = live.next() => {}
                }
            }
        })
        .await;
    }

    /// After the last tick the world stays up (so the orchestrator sees it finish cleanly)
    /// until the stop, or a few seconds.
    async fn wait_for_stop(&self) {
        let ctl = self.ctl;
        let _ = tokio::time::timeout(Duration::from_secs(10), async {
            while let Ok(s) = ctl.recv_async().await {
                if let Ok(Ctl::Stop) = decode::<Ctl>(&s.payload().to_bytes()) {
                    return;
                }
            }
        })
        .await;
    }
}

//! `decswarm agent uav`: one UAV's on-board computer.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use decswarm_core::ids::AgentId;
use decswarm_core::scenario::{ControlMode, Scenario};
use decswarm_core::scope::Scope;
use decswarm_core::target::TargetModel;
use decswarm_core::UavState;
use decswarm_net::zenoh::{pubsub::Subscriber, sample::Sample, Session, Wait};
use decswarm_net::{lock, outlet, send, send_now, tick_near, Delayed, Errors, LinkFilter, Liveness, Outlet};
use decswarm_proto::{decode, ControlMsg, Keys, LinkCmd, Nav, NavScope, Plan, TrackRecord, UavStateMsg};
use tokio::sync::Notify;

use crate::common::{handle_ctl, neighbour_wait, start, AgentArgs, Joined};
use crate::decide::{starts as sc_starts, state_of, Decider, Known};
use crate::track::Trackers;

/// Everything one UAV knows. zenoh's receive callbacks (navigation, neighbour states,
/// plans, `ctl`) update it and make the decision on the spot, so a message costs no hop
/// to another thread; the agent's own task only looks after timers and deaths.
struct Uav {
    sc: Scenario,
    me: usize,
    goal: [f64; 2],
    centralized: bool,
    /// The target model's dimension (the size of the estimates neighbours share).
    dim: usize,
    /// The own filters (per-UAV tracking fusion); None when the centre filters.
    trackers: Option<Trackers>,
    /// The own filters' record of the pending tick, for the control message.
    records: Vec<TrackRecord>,
    decider: Decider,
    latest: HashMap<usize, UavStateMsg>,
    /// The neighbour-scoped exchange (decentralized, `[net] state_scope = "near"`).
    scope: Option<Scope>,
    /// Scoped: the UAVs subscribed to, and the last tick each was in the watch list.
    watched: HashMap<usize, u64>,
    /// Scoped: the subscriptions that have delivered a state since they were declared.
    confirmed: HashSet<usize>,
    /// Scoped: the UAVs whose states the pending tick waits for and may use (the
    /// navigation's near list); None: every other UAV.
    near: Option<Vec<usize>>,
    /// Subscriptions to declare and to drop, from the last navigation.
    resubscribe: (Vec<usize>, Vec<usize>),
    plan: Option<Plan>,
    /// The tick waiting for its decision: (tick, own state, when its navigation came).
    pending: Option<(u64, UavState, Instant)>,
    wait: Duration,
    errors: Errors,
    /// Link faults are enforced here, on the receiving side.
    links: LinkFilter,
    delayed: Delayed<UavStateMsg>,
    /// The last tick of our own navigation: messages far from it are stale.
    cur: Option<u64>,
    /// UAVs whose liveliness token went away.
    dead: BTreeSet<usize>,
    stop: bool,
    /// When the agent's task next looks at the timers; a callback that needs it sooner
    /// wakes it.
    armed: Instant,
    /// A panic on purpose in the navigation callback at this tick (`DECSWARM_PANIC`).
    panic_at: Option<u64>,
}

/// `DECSWARM_PANIC=uav-3@5` makes uav-3 panic inside its zenoh navigation callback at
/// tick 5: a check, from the environment and never from the wire, that a panic in a
/// callback ends the process, so that the run records a death.
fn panic_at(me: usize) -> Option<u64> {
    let v = std::env::var("DECSWARM_PANIC").ok()?;
    let (who, tick) = v.split_once('@')?;
    (who.parse::<AgentId>().ok()? == AgentId::uav(me)).then(|| tick.parse().ok()).flatten()
}

/// How often the agent's task wakes at the latest. Everything it looks after has a time it
/// is due (`Uav::due`) or a callback that wakes it, so this is only a backstop: a swarm of
/// 300 UAVs waking every 100 ms cost two context switches a wake, 6,000 a second on two
/// cores.
const IDLE_WAKE: Duration = Duration::from_secs(1);

/// Scoped: a subscription is dropped once its UAV has been out of the watch list this many
/// ticks (hysteresis; the guarantee does not depend on it, only the re-declarations do).
const UNWATCH_TICKS: u64 = 4;

impl Uav {
    /// Navigation of a new tick: update the tracking filter; the own state message to send.
    fn on_nav(&mut self, bytes: &[u8]) -> Option<UavStateMsg> {
        let n = match decode::<Nav>(bytes) {
            Ok(n) if n.valid(self.me, self.sc.n_uavs()) && n.scope.is_some() == self.scope.is_some() => n,
            Ok(_) => {
                self.errors.malformed();
                return None;
            }
            Err(e) => {
                self.errors.decode(&e);
                return None;
            }
        };
        if !self.cur.map_or(n.tick <= 2, |c| n.tick > c && n.tick <= c.saturating_add(2)) {
            self.errors.stale();
            return None;
        }
        self.cur = Some(n.tick);
        if self.panic_at == Some(n.tick) {
            panic!("DECSWARM_PANIC: a panic on purpose at tick {}", n.tick);
        }
        let n_targets = self.sc.tracking.targets as u32;
        if n.meas.iter().any(|m| m.target >= n_targets) {
            self.errors.malformed();
            return None;
        }
        // Per-UAV fusion: the own filters take the own measurements, and the state message
        // shares their estimates. Central fusion: the measurements go to the centre.
        let (estimates, meas) = match self.trackers.as_mut() {
            Some(t) => {
                self.records = t.step(n.tick, &n.meas);
                (t.estimates(), vec![])
            }
            None => (vec![], n.meas),
        };
        if let Some(scope) = &n.scope {
            self.rescope(n.tick, scope);
        }
        self.pending = Some((n.tick, state_of(&n.state), Instant::now()));
        Some(UavStateMsg { tick: n.tick, id: self.me as u32, state: n.state, goal: self.goal, estimates, meas })
    }

    /// Scoped: subscribes to every UAV on the watch list it is not subscribed to yet, marks
    /// for dropping those out of it for `UNWATCH_TICKS`, and takes the near list.
    fn rescope(&mut self, tick: u64, scope: &NavScope) {
        let mut fresh = vec![];
        for &j in &scope.watch {
            if self.watched.insert(j as usize, tick).is_none() {
                self.resubscribe.0.push(j as usize);
                fresh.push(j as usize);
            }
        }
        let gone: Vec<usize> =
            self.watched.iter().filter(|(_, &t)| tick.saturating_sub(t) >= UNWATCH_TICKS).map(|(&j, _)| j).collect();
        for j in gone {
            self.watched.remove(&j);
            self.confirmed.remove(&j);
            self.resubscribe.1.push(j);
        }
        // A near UAV subscribed only now may have sent this tick's state before the
        // subscription was in place: it is left out of this tick, whether its state comes
        // or not, so that every repetition decides alike (a link fault injected mid-run;
        // the watch list's lead rules it out otherwise).
        let near: Vec<usize> = scope.near.iter().map(|&j| j as usize).filter(|j| !fresh.contains(j)).collect();
        self.errors.late((scope.near.len() - near.len()) as u64);
        self.near = Some(near);
    }

    /// A neighbour's state, from UAV `key_id`'s key. Returns true if the agent's task must
    /// wake sooner (a delay fault holds the message).
    fn on_state(&mut self, key_id: Option<usize>, bytes: &[u8]) -> bool {
        if key_id == Some(self.me) {
            return false; // our own, back from the router
        }
        if let Some(j) = key_id.filter(|j| self.watched.contains_key(j)) {
            self.confirmed.insert(j); // its subscription delivers
        }
        match decode::<UavStateMsg>(bytes) {
            // The sender is who its key says, and its numbers are in range.
            Ok(m) if key_id != Some(m.id as usize) || !m.valid(self.dim) || !self.known_targets(&m) => {
                self.errors.malformed();
                false
            }
            Ok(m) if (m.id as usize) < self.sc.n_uavs() => {
                if !tick_near(m.tick, self.cur.unwrap_or(0), 2, 2) {
                    self.errors.stale();
                    return false;
                }
                let from = AgentId::uav(m.id as usize);
                if !self.links.allow(from, m.tick) {
                    return false;
                }
                match self.links.delay(from) {
                    Some(d) => {
                        let due = Instant::now() + d;
                        if !self.delayed.push(due, m) {
                            self.errors.stale(); // the delay queue is full: as good as lost
                        }
                        due < self.armed
                    }
                    None => {
                        take_state(&mut self.latest, m, &mut self.errors);
                        false
                    }
                }
            }
            Ok(_) => false,
            Err(e) => {
                self.errors.decode(&e);
                false
            }
        }
    }

    /// Whether every target a state message names is one of the run's.
    fn known_targets(&self, m: &UavStateMsg) -> bool {
        let n = self.sc.tracking.targets as u32;
        m.estimates.iter().all(|e| e.target < n) && m.meas.iter().all(|z| z.target < n)
    }

    fn on_plan(&mut self, bytes: &[u8]) {
        match decode::<Plan>(bytes) {
            Ok(p) if !p.valid(self.sc.n_uavs(), self.dim) => self.errors.malformed(),
            Ok(p) if !tick_near(p.tick, self.cur.unwrap_or(0), 2, 2) => self.errors.stale(),
            Ok(p) => {
                if self.links.allow(AgentId::CENTRAL, p.tick) {
                    self.plan = Some(p)
                }
            }
            Err(e) => self.errors.decode(&e),
        }
    }

    /// Decides the pending tick as soon as its inputs are complete, or its wait ran out.
    fn step(&mut self) -> Option<ControlMsg> {
        for m in self.delayed.take_due(Instant::now()) {
            take_state(&mut self.latest, m, &mut self.errors);
        }
        let (k, me_state, since) = self.pending?;
        let expired = since.elapsed() >= self.wait;
        let ready = if self.centralized {
            self.plan.as_ref().is_some_and(|p| p.tick == k)
        } else {
            // A neighbour counts if it is alive and its message of this tick is not lost
            // on a faulty link (the filter knows that in advance; see LinkFilter).
            let missing = |u: &Self, i: usize| {
                i != u.me
                    && !u.dead.contains(&i)
                    && u.links.allow(AgentId::uav(i), k)
                    && u.latest.get(&i).is_none_or(|m| m.tick != k)
            };
            let ready = match &self.near {
                Some(near) => !near.iter().any(|&i| missing(self, i)),
                None => !(0..self.sc.n_uavs()).any(|i| missing(self, i)),
            };
            // A wait that ran out on a neighbour whose new subscription never delivered: the
            // late subscription the scope's watch list exists to prevent.
            if !ready && expired {
                let late =
                    self.near.iter().flatten().filter(|&&i| missing(self, i) && !self.confirmed.contains(&i)).count();
                self.errors.late(late as u64);
            }
            ready
        };
        let plan_lost = self.centralized && !self.links.allow(AgentId::CENTRAL, k);
        if ready || (expired && !self.centralized) {
            self.pending = None;
            if self.centralized {
                let p = self.plan.as_ref().filter(|p| p.tick == k)?;
                let c = p.controls.iter().find(|(i, _)| *i as usize == self.me)?.1;
                Some(ControlMsg {
                    tick: k,
                    id: self.me as u32,
                    f: c[0],
                    phi: c[1],
                    solve_us: p.solve_us,
                    cpu_us: p.cpu_us,
                    status: p.status,
                    neighbours: vec![],
                    tracks: std::mem::take(&mut self.records),
                    safety: p.overridden.contains(&(self.me as u32)),
                })
            } else {
                let known = Known {
                    me: self.me,
                    tick: k,
                    state: me_state,
                    goal: self.goal,
                    trackers: self.trackers.as_ref(),
                    heard: &self.latest,
                    dead: &self.dead,
                    near: self.near.as_deref(),
                };
                let mut c = self.decider.decide(&known);
                c.tracks = std::mem::take(&mut self.records);
                Some(c)
            }
        } else {
            if (expired || plan_lost) && self.centralized {
                self.pending = None; // no plan in time: the world holds the last control
            }
            None
        }
    }

    /// When the agent's task must look next for something it has: the pending tick's
    /// wait, a held message, or a changed error count's report. None: nothing is due.
    fn due(&self) -> Option<Instant> {
        let wait = self.pending.map(|(_, _, since)| since + self.wait);
        [wait, self.delayed.next_due(), self.errors.due_at()].into_iter().flatten().min()
    }

    /// When the agent's task must look next: what is due, or the idle wake.
    fn next_wake(&self) -> Instant {
        let idle = Instant::now() + IDLE_WAKE;
        self.due().map_or(idle, |t| t.min(idle))
    }
}

/// Joins the run and flies UAVs `id` … `id + count − 1`, each a task of its own on the one
/// session; returns when every one has stopped. A panic in any of them ends the process
/// (`main`'s hook), so every UAV it flies shows as a death.
pub async fn run(args: AgentArgs) -> Result<()> {
    let j = Arc::new(start(&args).await?);
    let n = j.sc.n_uavs();
    let end = args.id.checked_add(args.count.max(1)).filter(|&e| e <= n);
    let Some(end) = end else {
        anyhow::bail!("uav ids from {} ({} of them) are out of range (the run has {n} UAVs)", args.id, args.count)
    };
    let ids = args.id..end;
    let mut set = tokio::task::JoinSet::new();
    for me in ids {
        set.spawn(fly(j.clone(), me));
    }
    while let Some(r) = set.join_next().await {
        r??;
    }
    Ok(())
}

/// One UAV on the process's session.
async fn fly(j: Arc<Joined>, me: usize) -> Result<()> {
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let mission = sc.mission.uav().with_context(|| format!("a {} scenario has no UAVs to fly", sc.mission.name()))?;
    let mut live = Liveness::new(session, keys).await?;
    let scope = Scope::of(sc);
    let pubs = Pubs {
        state: Arc::new(outlet(session, keys.state(me)).await?),
        control: Arc::new(outlet(session, keys.control(me)).await?),
    };
    let uav = Arc::new(Mutex::new(Uav {
        sc: sc.clone(),
        me,
        goal: reply.goals.get(me).copied().unwrap_or([0.0, 0.0]),
        centralized: sc.control == ControlMode::Centralized,
        dim: TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q).dim(),
        trackers: sc.per_uav_trackers().then(|| Trackers::new(sc)),
        records: vec![],
        decider: Decider::new(sc, mission, reply.observes.clone()),
        latest: HashMap::new(),
        scope,
        watched: HashMap::new(),
        confirmed: HashSet::new(),
        near: None,
        resubscribe: (vec![], vec![]),
        plan: None,
        pending: None,
        wait: neighbour_wait(sc),
        errors: Errors::new(keys, AgentId::uav(me)),
        links: LinkFilter::new(AgentId::uav(me), sc.seed),
        delayed: Delayed::default(),
        cur: None,
        dead: BTreeSet::new(),
        stop: false,
        armed: Instant::now(),
        panic_at: panic_at(me),
    }));
    let wake = Arc::new(Notify::new());
    let _subs = subscribe(session, keys, me, &uav, &pubs, &wake).await?;
    // The token goes last: once the orchestrator sees it, every subscription is in place.
    let _token = session.liveliness().declare_token(keys.alive(AgentId::uav(me))).await.map_err(anyhow::Error::msg)?;
    tend(session, &uav, &pubs, &wake, &mut live).await;
    let (report, dropped) = {
        let mut u = lock(&uav);
        (u.errors.due(true), u.errors.counts.total())
    };
    if let Some((key, bytes)) = report {
        let _ = session.put(key, bytes).await;
    }
    tracing::debug!("uav {me} exits ({dropped} messages dropped)");
    Ok(())
}

/// The UAV's two outlets, shared with the callbacks.
struct Pubs {
    state: Arc<Outlet>,
    control: Arc<Outlet>,
}

/// Declares the UAV's subscriptions. Callbacks run on zenoh's receive thread, in the order
/// the messages arrived: a link fault published before tick k's navigation applies to
/// tick k (lockstep order).
async fn subscribe(
    session: &Session,
    keys: &Keys,
    me: usize,
    uav: &Arc<Mutex<Uav>>,
    pubs: &Pubs,
    wake: &Arc<Notify>,
) -> Result<Vec<Subscriber<()>>> {
    let declare = |key: String, cb: Box<dyn Fn(Sample) + Send + Sync>| async move {
        session.declare_subscriber(key).callback(cb).await.map_err(anyhow::Error::msg)
    };
    let decide_and_send = {
        let (uav, control_pub) = (uav.clone(), pubs.control.clone());
        move || {
            let c = lock(&uav).step();
            if let Some(c) = c {
                send_now(&control_pub, &c);
            }
        }
    };
    let states: StateCallback = {
        let (uav, wake, decide) = (uav.clone(), wake.clone(), decide_and_send.clone());
        let keys = keys.clone();
        Arc::new(move |s: Sample| {
            let from = keys.parse_index(s.key_expr().as_str(), "uav");
            if lock(&uav).on_state(from, &s.payload().to_bytes()) {
                wake.notify_one();
            }
            decide();
        })
    };
    let scoped = lock(uav).scope;
    let watch = Arc::new(Mutex::new(Watch {
        session: session.clone(),
        keys: keys.clone(),
        callback: states.clone(),
        subs: HashMap::new(),
    }));
    let mut all_states = None;
    match scoped {
        // The UAVs within the watch radius at the start, from the scenario's start states
        // (the world's tick-0 list): subscribed before the liveliness token, so in place
        // when the run starts.
        Some(scope) => {
            let first = first_watch(&lock(uav).sc, &scope, me);
            lock(&watch).apply(&first, &[])?;
            let mut u = lock(uav);
            for j in first {
                u.watched.insert(j, 0);
                u.confirmed.insert(j);
            }
        }
        None if !lock(uav).centralized => {
            let cb = states.clone();
            all_states = Some(declare(keys.state_all(), Box::new(move |s| cb(s))).await?);
        }
        // Centralized: the plan is all a UAV needs.
        None => {}
    }
    let nav = {
        let (uav, state_pub, wake, decide) = (uav.clone(), pubs.state.clone(), wake.clone(), decide_and_send.clone());
        move |s: Sample| {
            let (msg, sooner, (add, drop)) = {
                let mut u = lock(&uav);
                let m = u.on_nav(&s.payload().to_bytes());
                let sooner = u.due().is_some_and(|t| t < u.armed);
                (m, sooner, std::mem::take(&mut u.resubscribe))
            };
            // New subscriptions go out before the own state and control, on the same link:
            // in place at the router before the world can start the next tick.
            if !add.is_empty() || !drop.is_empty() {
                if let Err(e) = lock(&watch).apply(&add, &drop) {
                    tracing::warn!("subscribing to neighbours {add:?}: {e}");
                }
            }
            // The own state goes out before the decision, so that no neighbour waits on it.
            if let Some(m) = msg {
                send_now(&state_pub, &m);
                decide();
            }
            if sooner {
                wake.notify_one();
            }
        }
    };
    let plans = {
        let (uav, decide) = (uav.clone(), decide_and_send);
        move |s: Sample| {
            lock(&uav).on_plan(&s.payload().to_bytes());
            decide();
        }
    };
    let ctl = {
        let (uav, wake) = (uav.clone(), wake.clone());
        move |s: Sample| {
            let mut u = lock(&uav);
            let u = &mut *u;
            if handle_ctl(&s.payload().to_bytes(), &mut u.links, &mut u.errors) {
                u.stop = true;
                wake.notify_one();
            }
        }
    };
    let mut subs = vec![
        declare(keys.nav(me), Box::new(nav)).await?,
        declare(keys.plan(), Box::new(plans)).await?,
        declare(keys.ctl(), Box::new(ctl)).await?,
    ];
    subs.extend(all_states);
    Ok(subs)
}

/// Scoped: the watch list before the first navigation, from the start states (which the
/// scenario fixes): the world's tick-0 list, with the link faults due at tick 0, and with
/// those due within the lead too (a superset, so that a UAV needed within the lead is
/// subscribed before the run starts).
fn first_watch(sc: &Scenario, scope: &Scope, me: usize) -> Vec<usize> {
    let states: Vec<Option<UavState>> = sc_starts(sc).into_iter().map(Some).collect();
    if me >= states.len() {
        return vec![];
    }
    let (mut now, mut soon) = (LinkFilter::new(AgentId::uav(me), sc.seed), LinkFilter::new(AgentId::uav(me), sc.seed));
    for f in sc.faults.iter().filter(|f| f.at_tick <= scope.lead) {
        if let Some(cmd) = LinkCmd::of(&f.fault) {
            if f.at_tick == 0 {
                now.apply(&cmd);
            }
            soon.apply(&cmd);
        }
    }
    let mut w = BTreeSet::new();
    for filter in [&now, &soon] {
        let hears = |i: usize, j: usize, t: u64| i != me || filter.allow(AgentId::uav(j), t);
        w.extend(scope.lists(0, &states, &hears)[me].watch.iter().map(|&j| j as usize));
    }
    w.into_iter().collect()
}

/// The state callback, shared by every per-neighbour subscription.
type StateCallback = Arc<dyn Fn(Sample) + Send + Sync>;

/// Scoped: the UAV's subscriptions to its neighbours' states, one key each.
struct Watch {
    session: Session,
    keys: Keys,
    callback: StateCallback,
    subs: HashMap<usize, Subscriber<()>>,
}

impl Watch {
    /// Declares the subscriptions to `add` and drops those to `drop`. Blocking: called on
    /// zenoh's receive thread, where zenoh holds no lock of its own.
    fn apply(&mut self, add: &[usize], drop: &[usize]) -> Result<()> {
        for j in drop {
            self.subs.remove(j);
        }
        for &j in add {
            let cb = self.callback.clone();
            let sub = self.session.declare_subscriber(self.keys.state(j)).callback(move |s| cb(s)).wait();
            self.subs.insert(j, sub.map_err(anyhow::Error::msg)?);
        }
        Ok(())
    }
}

/// The agent's own task: what has no message behind it. The neighbour wait running out,
/// link-delay releases, deaths, and error reports.
async fn tend(session: &Session, uav: &Arc<Mutex<Uav>>, pubs: &Pubs, wake: &Notify, live: &mut Liveness) {
    loop {
        let until = {
            let mut u = lock(uav);
            if u.stop {
                break;
            }
            u.armed = u.next_wake();
            u.armed
        };
        tokio::select! {
            _ = live.next() => {
                if live.world_gone() { break }
                lock(uav).dead = live.dead_uavs().clone();
            }
            _ = wake.notified() => {}
            _ = tokio::time::sleep_until(until.into()) => {}
        }
        let (control, report) = {
            let mut u = lock(uav);
            (u.step(), u.errors.due(false))
        };
        if let Some(c) = control {
            send(&pubs.control, &c).await;
        }
        if let Some((key, bytes)) = report {
            let _ = session.put(key, bytes).await;
        }
    }
}

/// Keeps a neighbour's state unless a newer one of that neighbour is already held.
fn take_state(latest: &mut HashMap<usize, UavStateMsg>, m: UavStateMsg, errors: &mut Errors) {
    match latest.get(&(m.id as usize)) {
        Some(old) if old.tick > m.tick => errors.stale(),
        _ => {
            latest.insert(m.id as usize, m);
        }
    }
}

//! One UAV's on-board logic as a state machine: navigation in, its state out; neighbour
//! states and plans in; the decision out, when its inputs are complete or its wait ran
//! out. No zenoh: `uav.rs` wires it to the session, and the tests here drive it with
//! encoded messages.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::time::{Duration, Instant};

use decswarm_core::ids::AgentId;
use decswarm_core::UavState;
use decswarm_mission::scenario::{ControlMode, Flight, Scenario};
use decswarm_mission::scope::Scope;
use decswarm_net::{tick_near, Delayed, Errors, LinkFilter};
use decswarm_proto::{decode, ControlMsg, Keys, Nav, NavScope, Plan, TrackRecord, UavStateMsg};

use crate::common::neighbour_wait;
use crate::decide::{state_of, Decider, Known};
use crate::track::Trackers;

/// Where a UAV's control comes from when NBO does not decide it: a pilot outside the
/// swarm (`decswarm bridge ros2 --dds --fly`). It learns what NBO would: the UAV's own
/// state and goal at the tick, and the states of the tick its link filter delivered of the
/// live UAVs in its scope and range (ascending id). A pilot may block until it has an
/// answer, at most until the world's deadline.
pub trait Pilot: Send {
    fn decide(&mut self, tick: u64, me: &UavStateMsg, neighbours: &[&UavStateMsg]) -> Piloted;
}

/// A pilot's answer for a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Piloted {
    /// The control (f, φ, climb), within the kinematics' bounds.
    Control([f64; 3]),
    /// No answer in time: the UAV sends nothing, and the world holds the last control.
    Late,
    /// An answer that is not a control (a number that is not finite): counted as a
    /// malformed message and dropped, and the world holds the last control.
    Refused,
}

/// Everything one UAV knows, and what it does with each message. The agent's zenoh
/// callbacks (navigation, neighbour states, plans, `ctl`) hand it their bytes and send what
/// it answers, so a message costs no hop to another thread; the agent's own task only
/// looks after timers and deaths. Time is passed in (`now`), so the node runs in a test.
pub struct UavNode {
    pub(crate) sc: Scenario,
    pub(crate) me: usize,
    pub(crate) goal: [f64; 3],
    pub(crate) centralized: bool,
    /// The target model's dimension (the size of the estimates neighbours share); 0
    /// without targets.
    pub(crate) dim: usize,
    /// The run's targets (none without).
    pub(crate) n_targets: u32,
    /// The own filters (per-UAV tracking fusion); None when the centre filters.
    pub(crate) trackers: Option<Trackers>,
    /// The own filters' record of the pending tick, for the control message.
    pub(crate) records: Vec<TrackRecord>,
    pub(crate) decider: Decider,
    pub(crate) latest: HashMap<usize, UavStateMsg>,
    /// The neighbour-scoped exchange (decentralized, `[net] state_scope = "near"`).
    pub(crate) scope: Option<Scope>,
    /// Scoped: the UAVs subscribed to, and the last tick each was in the watch list.
    pub(crate) watched: HashMap<usize, u64>,
    /// Scoped: the subscriptions that have delivered a state since they were declared.
    pub(crate) confirmed: HashSet<usize>,
    /// Scoped: the tick at which each subscription declared during the run went out. Its
    /// UAV's state of that tick may have been published before the subscription reached the
    /// router, so it is not taken even if it comes: what the node holds of a UAV is then
    /// the same on every repetition of a lockstep run.
    pub(crate) subscribed_at: HashMap<usize, u64>,
    /// Scoped: the UAVs whose states the pending tick waits for and may use (the
    /// navigation's near list); None: every other UAV.
    pub(crate) near: Option<Vec<usize>>,
    /// Subscriptions to declare and to drop, from the last navigation.
    pub(crate) resubscribe: (Vec<usize>, Vec<usize>),
    pub(crate) plan: Option<Plan>,
    /// The tick waiting for its decision: (tick, own state, when its navigation came).
    pub(crate) pending: Option<(u64, UavState, Instant)>,
    pub(crate) wait: Duration,
    pub(crate) errors: Errors,
    /// Link faults are enforced here, on the receiving side.
    pub(crate) links: LinkFilter,
    pub(crate) delayed: Delayed<UavStateMsg>,
    /// The last tick of our own navigation: messages far from it are stale.
    pub(crate) cur: Option<u64>,
    /// UAVs whose liveliness token went away, or that a scenario fault killed.
    pub(crate) dead: BTreeSet<usize>,
    /// UAVs a scenario fault killed (`Ctl::FaultsApplied`).
    pub(crate) killed: BTreeSet<usize>,
    pub(crate) stop: bool,
    /// When the agent's task next looks at the timers; a callback that needs it sooner
    /// wakes it.
    pub(crate) armed: Instant,
    /// A panic on purpose in the navigation callback at this tick (`DECSWARM_PANIC`).
    pub(crate) panic_at: Option<u64>,
    /// Decides in NBO's place, when set.
    pub(crate) pilot: Option<Box<dyn Pilot>>,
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
pub(crate) const IDLE_WAKE: Duration = Duration::from_secs(1);

/// Scoped: a subscription is dropped once its UAV has been out of the watch list this many
/// ticks (hysteresis; the guarantee does not depend on it, only the re-declarations do).
const UNWATCH_TICKS: u64 = 4;

impl UavNode {
    /// Navigation of a new tick: update the tracking filter; the own state message to send.
    pub fn on_nav(&mut self, bytes: &[u8], now: Instant) -> Option<UavStateMsg> {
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
        if n.meas.iter().any(|m| m.target >= self.n_targets) {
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
        // The goal is the world's from this tick on (a goal input may have moved it).
        self.goal = n.goal;
        self.pending = Some((n.tick, state_of(&n.state), now));
        Some(UavStateMsg { tick: n.tick, id: self.me as u32, state: n.state, goal: self.goal, estimates, meas })
    }

    /// Scoped: subscribes to every UAV on the watch list it is not subscribed to yet, marks
    /// for dropping those out of it for `UNWATCH_TICKS`, and takes the near list.
    fn rescope(&mut self, tick: u64, scope: &NavScope) {
        let mut fresh = vec![];
        for &j in &scope.watch {
            if self.watched.insert(j as usize, tick).is_none() {
                self.resubscribe.0.push(j as usize);
                self.subscribed_at.insert(j as usize, tick);
                fresh.push(j as usize);
            }
        }
        let gone: Vec<usize> =
            self.watched.iter().filter(|(_, &t)| tick.saturating_sub(t) >= UNWATCH_TICKS).map(|(&j, _)| j).collect();
        // What was held of a UAV no longer watched goes too: the state of the tick the
        // subscription ends may or may not have come before it ended.
        for j in gone {
            self.watched.remove(&j);
            self.confirmed.remove(&j);
            self.subscribed_at.remove(&j);
            self.latest.remove(&j);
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
    pub fn on_state(&mut self, key_id: Option<usize>, bytes: &[u8], now: Instant) -> bool {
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
                if !self.taken_when_scoped(&m) {
                    return false; // an unwatched UAV's, or one sent before the subscription
                }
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
                        let due = now + d;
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

    /// Scoped: whether a state is from a watched UAV and later than the tick its
    /// subscription went out (always, unscoped).
    fn taken_when_scoped(&self, m: &UavStateMsg) -> bool {
        let j = m.id as usize;
        self.scope.is_none()
            || (self.watched.contains_key(&j) && self.subscribed_at.get(&j).is_none_or(|&s| m.tick > s))
    }

    /// Whether every target a state message names is one of the run's.
    fn known_targets(&self, m: &UavStateMsg) -> bool {
        let n = self.n_targets;
        m.estimates.iter().all(|e| e.target < n) && m.meas.iter().all(|z| z.target < n)
    }

    pub fn on_plan(&mut self, bytes: &[u8]) {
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
    pub fn step(&mut self, now: Instant) -> Option<ControlMsg> {
        for m in self.delayed.take_due(now) {
            take_state(&mut self.latest, m, &mut self.errors);
        }
        let (k, me_state, since) = self.pending?;
        let expired = now.saturating_duration_since(since) >= self.wait;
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
            // With the safety layer, also every watched UAV subscribed before the tick: the
            // layer takes a near UAV's last state when this tick's is lost, so that state
            // must be whichever came last by the deadline, on every repetition (a delayed
            // link would otherwise race it).
            let settled = |u: &Self, i: usize| u.subscribed_at.get(&i).is_none_or(|&s| s < k);
            let ready = match &self.near {
                Some(near) => {
                    let held_up = near.iter().any(|&i| missing(self, i))
                        || (self.decider.safety_on()
                            && self.watched.keys().any(|&i| settled(self, i) && missing(self, i)));
                    !held_up
                }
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
                    climb: 0.0,
                    solve_us: p.solve_us,
                    cpu_us: p.cpu_us,
                    status: p.status,
                    neighbours: vec![],
                    tracks: std::mem::take(&mut self.records),
                    safety: p.overridden.contains(&(self.me as u32)),
                })
            } else if let Some(p) = self.pilot.as_mut() {
                let started = Instant::now();
                let me = UavStateMsg {
                    tick: k,
                    id: self.me as u32,
                    state: decswarm_proto::wire_state(&me_state),
                    goal: self.goal,
                    estimates: vec![],
                    meas: vec![],
                };
                let known = Known {
                    me: self.me,
                    tick: k,
                    state: me_state,
                    goal: self.goal,
                    trackers: None,
                    heard: &self.latest,
                    dead: &self.dead,
                    near: self.near.as_deref(),
                };
                let mut ids: Vec<usize> = self.decider.heard(&known).into_iter().map(|(_, i)| i).collect();
                ids.sort_unstable();
                let nbrs: Vec<&UavStateMsg> = ids.iter().map(|i| &self.latest[i]).collect();
                match p.decide(k, &me, &nbrs) {
                    Piloted::Control([f, phi, climb]) => Some(ControlMsg {
                        tick: k,
                        id: self.me as u32,
                        f,
                        phi,
                        climb,
                        solve_us: started.elapsed().as_secs_f64() * 1e6,
                        cpu_us: 0.0,
                        status: decswarm_proto::WireStatus::Converged,
                        neighbours: nbrs.iter().map(|m| m.id).collect(),
                        tracks: std::mem::take(&mut self.records),
                        safety: false,
                    }),
                    Piloted::Late => None,
                    Piloted::Refused => {
                        self.errors.malformed();
                        None
                    }
                }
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
    pub fn due(&self) -> Option<Instant> {
        let wait = self.pending.map(|(_, _, since)| since + self.wait);
        [wait, self.delayed.next_due(), self.errors.due_at()].into_iter().flatten().min()
    }

    /// When the agent's task must look next: what is due, or the idle wake.
    pub fn next_wake(&self, now: Instant) -> Instant {
        let idle = now + IDLE_WAKE;
        self.due().map_or(idle, |t| t.min(idle))
    }
}

impl UavNode {
    /// UAV `me` of the run `sc`, flying to `goal` (formation) or with the targets
    /// `observes` assigns (tracking); its error counts report on `keys`.
    /// `starts` are the UAVs' start states, from the configuration reply.
    pub fn new(sc: &Flight, me: usize, goal: [f64; 3], observes: Vec<u32>, starts: Vec<UavState>, keys: &Keys) -> Self {
        let tracking = sc.tracking();
        let (n_targets, dim) = sc.targets();
        UavNode {
            sc: sc.sc.clone(),
            me,
            goal,
            centralized: sc.control == ControlMode::Centralized,
            dim,
            n_targets,
            trackers: tracking.filter(|_| sc.per_uav_trackers()).map(|t| Trackers::new(t, sc.dt)),
            records: vec![],
            decider: Decider::new(sc, observes, starts),
            latest: HashMap::new(),
            scope: Scope::of(sc),
            watched: HashMap::new(),
            confirmed: HashSet::new(),
            subscribed_at: HashMap::new(),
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
            killed: BTreeSet::new(),
            stop: false,
            armed: Instant::now(),
            panic_at: panic_at(me),
            pilot: None,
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

#[cfg(test)]
mod tests {
    use super::*;
    use decswarm_proto::{encode, WireStatus, WIRE_VERSION};

    /// `n` UAVs exchanging every state (the navigation then carries no scope).
    fn scenario(n: usize, control: ControlMode) -> Scenario {
        let control = format!("{control:?}").to_lowercase();
        let text = format!("control = \"{control}\"\n[uav]\ncount = {n}\n[net]\nstate_scope = \"all\"\n");
        Scenario::from_toml_str(&text).unwrap()
    }

    fn node(sc: &Scenario, me: usize) -> UavNode {
        UavNode::new(
            &sc.flight().unwrap(),
            me,
            [300.0, 300.0, 0.0],
            vec![],
            sc.setup().unwrap().uav_starts,
            &Keys::new("test"),
        )
    }

    fn nav(tick: u64, x: f64, y: f64) -> Vec<u8> {
        encode(&Nav { tick, state: [x, y, 5.0, 0.0, 0.0], meas: vec![], scope: None, goal: [300.0, 300.0, 0.0] })
    }

    fn state(id: u32, tick: u64, x: f64, y: f64) -> Vec<u8> {
        let m = UavStateMsg {
            tick,
            id,
            state: [x, y, 5.0, 0.0, 0.0],
            goal: [300.0, 310.0, 0.0],
            estimates: vec![],
            meas: vec![],
        };
        encode(&m)
    }

    #[test]
    fn it_sends_its_state_then_decides_once_its_neighbours_state_is_in() {
        let sc = scenario(2, ControlMode::Decentralized);
        let mut u = node(&sc, 0);
        let t0 = Instant::now();
        let own = u.on_nav(&nav(0, 0.0, 0.0), t0).expect("its own state, to send");
        assert_eq!((own.tick, own.id, own.goal), (0, 0, [300.0, 300.0, 0.0]));
        assert!(u.step(t0).is_none(), "it waits for uav-1");
        assert!(!u.on_state(Some(1), &state(1, 0, 20.0, 0.0), t0));
        let c = u.step(t0).expect("the decision");
        assert_eq!((c.tick, c.id, c.neighbours.clone()), (0, 0, vec![1]));
        assert!(c.f.is_finite() && c.phi.is_finite() && !c.safety);
        assert!(u.step(t0).is_none(), "one decision a tick");
        assert_eq!(u.errors.counts.total(), 0);
    }

    #[test]
    fn a_wait_that_runs_out_decides_without_the_missing_neighbour() {
        let sc = scenario(3, ControlMode::Decentralized);
        let mut u = node(&sc, 0);
        let t0 = Instant::now();
        u.on_nav(&nav(0, 0.0, 0.0), t0).unwrap();
        u.on_state(Some(2), &state(2, 0, 40.0, 0.0), t0);
        assert!(u.step(t0).is_none(), "uav-1 has not sent yet");
        assert_eq!(u.due(), Some(t0 + u.wait), "its task wakes when the wait runs out");
        let c = u.step(t0 + u.wait).expect("the wait ran out");
        assert_eq!(c.neighbours, vec![2], "it plans with the neighbour it heard");
    }

    #[test]
    fn a_sender_is_who_its_key_says() {
        let sc = scenario(3, ControlMode::Decentralized);
        let mut u = node(&sc, 0);
        let t0 = Instant::now();
        u.on_nav(&nav(0, 0.0, 0.0), t0).unwrap();
        u.on_state(Some(1), &state(2, 0, 40.0, 0.0), t0);
        assert_eq!(u.errors.counts.malformed, 1, "uav-2's state on uav-1's key");
        u.on_state(Some(1), &state(1, 0, 20.0, 0.0), t0);
        assert!(u.step(t0).is_none(), "uav-2 is still missing: the forged state was not taken");
    }

    #[test]
    fn bad_and_stale_messages_are_counted_and_dropped() {
        let sc = scenario(2, ControlMode::Decentralized);
        let mut u = node(&sc, 0);
        let t0 = Instant::now();
        assert!(u.on_nav(&[WIRE_VERSION, 0xff, 0xff, 0xff], t0).is_none());
        assert!(u.on_nav(&[WIRE_VERSION.wrapping_add(1), 0], t0).is_none());
        assert!(u.on_nav(&nav(7, 0.0, 0.0), t0).is_none(), "a first tick far from 0");
        assert!(u
            .on_nav(&encode(&Nav { tick: 0, state: [f64::NAN; 5], meas: vec![], scope: None, goal: [0.0; 3] }), t0)
            .is_none());
        let c = u.errors.counts.clone();
        assert_eq!((c.malformed, c.version, c.stale), (2, 1, 1), "{c:?}");
        u.on_nav(&nav(0, 0.0, 0.0), t0).unwrap();
        assert!(u.on_nav(&nav(0, 0.0, 0.0), t0).is_none(), "the same tick again");
        u.on_state(Some(1), &state(1, 9, 20.0, 0.0), t0);
        assert_eq!(u.errors.counts.stale, 3, "a state far from the tick");
        assert!(u.step(t0).is_none());
    }

    #[test]
    fn under_centralized_control_the_plan_is_the_control() {
        let sc = scenario(2, ControlMode::Centralized);
        let mut u = node(&sc, 1);
        let t0 = Instant::now();
        u.on_nav(&nav(0, 0.0, 0.0), t0).unwrap();
        assert!(u.step(t0).is_none(), "no plan yet");
        let plan = Plan {
            tick: 0,
            controls: vec![(0, [0.5, 0.0]), (1, [1.0, 0.1])],
            solve_us: 5.0,
            cpu_us: 4.0,
            status: WireStatus::Converged,
            tracks: vec![],
            overridden: vec![1],
        };
        u.on_plan(&encode(&plan));
        let c = u.step(t0).expect("the plan's control");
        assert_eq!((c.tick, c.id, c.f, c.phi, c.safety), (0, 1, 1.0, 0.1, true));
    }
}

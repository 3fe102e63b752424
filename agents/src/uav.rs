//! `decswarm agent uav`: one UAV's on-board computer, wired to the run: its session,
//! subscriptions, outlets and task. What it does with each message is [`UavNode`]'s.

use std::collections::{BTreeSet, HashMap};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, Result};
use decswarm_core::ids::AgentId;
use decswarm_core::UavState;
use decswarm_mission::scenario::{starts_of, Scenario};
use decswarm_mission::scope::Scope;
use decswarm_net::zenoh::{pubsub::Subscriber, sample::Sample, Session, Wait};
use decswarm_net::{lock, outlet, send, send_now, LinkFilter, Liveness, Outlet};
use decswarm_proto::{Keys, LinkCmd};
use tokio::sync::Notify;

use crate::common::{handle_ctl_killed, start, AgentArgs, Joined};
use crate::uav_node::{Pilot, UavNode};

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
    let live = Liveness::new(&j.session, &j.keys).await?;
    let (tx, view) = tokio::sync::watch::channel(LiveView::default());
    tokio::spawn(watch_liveness(live, tx));
    let mut set = tokio::task::JoinSet::new();
    for me in ids {
        set.spawn(fly(j.clone(), me, view.clone(), None));
    }
    while let Some(r) = set.join_next().await {
        r??;
    }
    Ok(())
}

/// Joins the run and flies UAV `args.id` with `pilot` deciding in NBO's place (formation,
/// decentralized, without the safety layer: the caller checks); returns when it stops.
pub async fn run_piloted(args: AgentArgs, pilot: Box<dyn Pilot>) -> Result<()> {
    let j = Arc::new(start(&args).await?);
    let n = j.sc.n_uavs();
    anyhow::ensure!(args.id < n, "uav {} is out of range (the run has {n} UAVs)", args.id);
    let live = Liveness::new(&j.session, &j.keys).await?;
    let (tx, view) = tokio::sync::watch::channel(LiveView::default());
    tokio::spawn(watch_liveness(live, tx));
    fly(j, args.id, view, Some(pilot)).await
}

/// What the process's UAVs take from the liveliness tokens: who died, and whether the
/// world's token went away.
#[derive(Clone, Default)]
struct LiveView {
    dead_uavs: BTreeSet<usize>,
    world_gone: bool,
}

/// A UAV's end of the process's [`LiveView`].
type LiveRx = tokio::sync::watch::Receiver<LiveView>;

/// The process's one liveliness subscription, shared by the UAVs it flies. With one per
/// UAV the router would send every token to every UAV: at 1000 UAVs, 10 a process, a
/// million token declarations at start-up.
async fn watch_liveness(mut live: Liveness, tx: tokio::sync::watch::Sender<LiveView>) {
    loop {
        live.next().await;
        live.drain();
        let v = LiveView { dead_uavs: live.dead_uavs().clone(), world_gone: live.world_gone() };
        if tx.send(v).is_err() {
            return;
        }
    }
}

/// One UAV on the process's session.
async fn fly(j: Arc<Joined>, me: usize, mut live: LiveRx, pilot: Option<Box<dyn Pilot>>) -> Result<()> {
    let (session, keys, reply, sc) = (&j.session, &j.keys, &j.reply, &j.sc);
    let flight = sc.flight().with_context(|| format!("a {} scenario has no UAVs to fly", sc.kind().name()))?;
    let pubs = Pubs {
        state: Arc::new(outlet(session, keys.state(me)).await?),
        control: Arc::new(outlet(session, keys.control(me)).await?),
    };
    let goal = reply.goals.get(me).copied().unwrap_or([0.0; 3]);
    let starts = starts_of(reply);
    let mut node = UavNode::new(&flight, me, goal, reply.observes.clone(), starts.clone(), keys);
    node.pilot = pilot;
    let uav = Arc::new(Mutex::new(node));
    let wake = Arc::new(Notify::new());
    let _subs = subscribe(session, keys, me, &uav, &pubs, &wake, &starts).await?;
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
    uav: &Arc<Mutex<UavNode>>,
    pubs: &Pubs,
    wake: &Arc<Notify>,
    starts: &[UavState],
) -> Result<Vec<Subscriber<()>>> {
    let declare = |key: String, cb: Box<dyn Fn(Sample) + Send + Sync>| async move {
        session.declare_subscriber(key).callback(cb).await.map_err(anyhow::Error::msg)
    };
    let decide = decide_and_send(uav, pubs);
    let states: StateCallback = {
        let (uav, wake, decide) = (uav.clone(), wake.clone(), decide.clone());
        let keys = keys.clone();
        Arc::new(move |s: Sample| {
            let from = keys.parse_index(s.key_expr().as_str(), "uav");
            if lock(&uav).on_state(from, &s.payload().to_bytes(), Instant::now()) {
                wake.notify_one();
            }
            decide();
        })
    };
    let watch = Arc::new(Mutex::new(Watch {
        session: session.clone(),
        keys: keys.clone(),
        callback: states.clone(),
        subs: HashMap::new(),
    }));
    let mut all_states = None;
    let (scoped, centralized) = {
        let u = lock(uav);
        (u.scope, u.centralized)
    };
    match scoped {
        // The UAVs within the watch radius at the start, from the scenario's start states
        // (the world's tick-0 list): subscribed before the liveliness token, so in place
        // when the run starts.
        Some(scope) => {
            let first = first_watch(&lock(uav).sc, &scope, me, starts);
            lock(&watch).apply(&first, &[])?;
            let mut u = lock(uav);
            for j in first {
                u.watched.insert(j, 0);
                u.confirmed.insert(j);
            }
        }
        None if !centralized => {
            let cb = states.clone();
            all_states = Some(declare(keys.state_all(), Box::new(move |s| cb(s))).await?);
        }
        // Centralized: the plan is all a UAV needs.
        None => {}
    }
    let nav = on_nav(uav, pubs, wake, watch, decide.clone());
    let plans = {
        let uav = uav.clone();
        move |s: Sample| {
            lock(&uav).on_plan(&s.payload().to_bytes());
            decide();
        }
    };
    let mut subs = vec![
        declare(keys.nav(me), Box::new(nav)).await?,
        declare(keys.plan(), Box::new(plans)).await?,
        declare(keys.ctl(), Box::new(on_ctl(uav, wake))).await?,
    ];
    subs.extend(all_states);
    Ok(subs)
}

/// The `ctl` callback: link faults go to the node's filter; a stop wakes the task to end.
fn on_ctl(uav: &Arc<Mutex<UavNode>>, wake: &Arc<Notify>) -> impl Fn(Sample) + Send + Sync + 'static {
    let (uav, wake) = (uav.clone(), wake.clone());
    move |s: Sample| {
        let mut u = lock(&uav);
        let u = &mut *u;
        if handle_ctl_killed(&s.payload().to_bytes(), &mut u.links, &mut u.errors, &mut u.killed) {
            u.stop = true;
            wake.notify_one();
        }
        u.dead.extend(u.killed.iter().copied());
    }
}

/// Decides the pending tick if it can, and sends the control.
fn decide_and_send(uav: &Arc<Mutex<UavNode>>, pubs: &Pubs) -> impl Fn() + Clone + Send + Sync + 'static {
    let (uav, control_pub) = (uav.clone(), pubs.control.clone());
    move || {
        let c = lock(&uav).step(Instant::now());
        if let Some(c) = c {
            send_now(&control_pub, &c);
        }
    }
}

/// The navigation callback: the node takes the tick, the subscriptions it asks for go out
/// first, then the own state, then the decision if it can be made.
fn on_nav(
    uav: &Arc<Mutex<UavNode>>,
    pubs: &Pubs,
    wake: &Arc<Notify>,
    watch: Arc<Mutex<Watch>>,
    decide: impl Fn() + Send + Sync + 'static,
) -> impl Fn(Sample) + Send + Sync + 'static {
    let (uav, state_pub, wake) = (uav.clone(), pubs.state.clone(), wake.clone());
    move |s: Sample| {
        let (msg, sooner, (add, drop)) = {
            let mut u = lock(&uav);
            let m = u.on_nav(&s.payload().to_bytes(), Instant::now());
            let sooner = u.due().is_some_and(|t| t < u.armed);
            (m, sooner, std::mem::take(&mut u.resubscribe))
        };
        // New subscriptions go out before the own state and control, on the same link: in
        // place at the router before the world can start the next tick.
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
}

/// Scoped: the watch list before the first navigation, from the start states (which the
/// scenario fixes): the world's tick-0 list, with the link faults due at tick 0, and with
/// those due within the lead too (a superset, so that a UAV needed within the lead is
/// subscribed before the run starts).
fn first_watch(sc: &Scenario, scope: &Scope, me: usize, starts: &[UavState]) -> Vec<usize> {
    let states: Vec<Option<UavState>> = starts.iter().copied().map(Some).collect();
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
        w.extend(scope.lists_of(me, 0, &states, &hears).watch.iter().map(|&j| j as usize));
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
async fn tend(session: &Session, uav: &Arc<Mutex<UavNode>>, pubs: &Pubs, wake: &Notify, live: &mut LiveRx) {
    loop {
        let until = {
            let mut u = lock(uav);
            if u.stop {
                break;
            }
            u.armed = u.next_wake(Instant::now());
            u.armed
        };
        tokio::select! {
            Ok(()) = live.changed() => {
                let v = live.borrow_and_update().clone();
                if v.world_gone {
                    tracing::debug!("the world's liveliness token went away: the run is over or out of reach");
                    break;
                }
                let mut u = lock(uav);
                u.dead = &v.dead_uavs | &u.killed;
            }
            _ = wake.notified() => {}
            _ = tokio::time::sleep_until(until.into()) => {}
        }
        let (control, report) = {
            let mut u = lock(uav);
            (u.step(Instant::now()), u.errors.due(false))
        };
        if let Some(c) = control {
            send(&pubs.control, &c).await;
        }
        if let Some((key, bytes)) = report {
            let _ = session.put(key, bytes).await;
        }
    }
}

//! One tick's inputs from the agents (controls, or sensor acknowledgements), taken as they
//! arrive on zenoh's receive thread. Pure: no zenoh in it, so it is tested alone.

use std::collections::HashMap;

use decswarm_net::tick_near;
use decswarm_proto::{decode, ControlMsg, ErrorReport, Plan, SensorEstimate};
use serde::de::DeserializeOwned;

/// A message that answers one tick for one agent.
pub trait Inbound: DeserializeOwned {
    fn tick(&self) -> u64;
    fn id(&self) -> u32;
    /// Whether its numbers are in range (`dim`: the fusion filter's state dimension).
    fn valid(&self, dim: usize) -> bool;
}

impl Inbound for ControlMsg {
    fn tick(&self) -> u64 {
        self.tick
    }
    fn id(&self) -> u32 {
        self.id
    }
    fn valid(&self, dim: usize) -> bool {
        ControlMsg::valid(self, dim)
    }
}

impl Inbound for SensorEstimate {
    fn tick(&self) -> u64 {
        self.tick
    }
    fn id(&self) -> u32 {
        self.id
    }
    fn valid(&self, dim: usize) -> bool {
        SensorEstimate::valid(self, dim)
    }
}

/// The inputs of the tick the world waits for.
pub struct Inbox<M> {
    tick: u64,
    /// Whether the world still waits for `tick`'s inputs.
    open: bool,
    /// The agents an input is expected from (the live ones).
    expect: Vec<bool>,
    got: HashMap<usize, M>,
    pub dropped: ErrorReport,
    /// The filters' state dimension (sizes of estimates).
    dim: usize,
    /// Whether the tick also waits for the command centre's plan (central tracking
    /// fusion, while the centre lives), and the plan that came.
    plan_wanted: bool,
    plan: Option<Plan>,
}

impl<M: Inbound> Inbox<M> {
    pub fn new(n: usize, dim: usize) -> Self {
        let (expect, got, dropped) = (vec![false; n], HashMap::new(), ErrorReport::default());
        Inbox { tick: 0, open: false, expect, got, dropped, dim, plan_wanted: false, plan: None }
    }

    /// Whether the tick waits for the command centre's plan too.
    pub fn expect_plan(&mut self, wanted: bool) {
        self.plan_wanted = wanted;
    }

    /// Opens tick k, expecting an input from every agent not dead.
    pub fn open(&mut self, k: u64, dead: &[bool]) {
        self.tick = k;
        self.open = true;
        self.got.clear();
        self.plan = None;
        self.expect_live(dead);
    }

    pub fn expect_live(&mut self, dead: &[bool]) {
        self.expect = dead.iter().map(|d| !d).collect();
    }

    /// Closes the tick: what came (the answers, and the plan), and the messages dropped
    /// since the last close.
    pub fn close(&mut self) -> (HashMap<usize, M>, Option<Plan>, ErrorReport) {
        self.open = false;
        (std::mem::take(&mut self.got), self.plan.take(), std::mem::take(&mut self.dropped))
    }

    /// Takes the command centre's plan (its key is the centre's alone). Returns true when
    /// it completes the tick.
    pub fn take_plan(&mut self, bytes: &[u8]) -> bool {
        match decode::<Plan>(bytes) {
            Ok(p) if !p.valid(self.expect.len(), self.dim) => self.dropped.add_malformed(),
            Ok(p) if self.open && p.tick == self.tick => {
                self.plan = Some(p);
                return self.complete();
            }
            Ok(p) if tick_near(p.tick, self.tick, 1, 0) => {}
            Ok(_) => self.dropped.add_stale(),
            Err(e) => self.dropped.count(&e),
        }
        false
    }

    /// Takes one message that came on agent `from`'s key. A body that claims another agent,
    /// or holds numbers out of range, is dropped as malformed. Returns true when it
    /// completes the tick.
    pub fn take(&mut self, from: Option<usize>, bytes: &[u8]) -> bool {
        let n = self.expect.len();
        match decode::<M>(bytes) {
            Ok(c) if from != Some(c.id() as usize) || !c.valid(self.dim) => self.dropped.add_malformed(),
            Ok(c) if self.open && c.tick() == self.tick && (c.id() as usize) < n => {
                self.got.insert(c.id() as usize, c);
                return self.complete();
            }
            // One tick late (or this tick's, once it is closed) is a deadline miss, already
            // counted; further off is stale.
            Ok(c) if (c.id() as usize) < n && tick_near(c.tick(), self.tick, 1, 0) => {}
            Ok(_) => self.dropped.add_stale(),
            Err(e) => self.dropped.count(&e),
        }
        false
    }

    pub fn complete(&self) -> bool {
        (!self.plan_wanted || self.plan.is_some())
            && self.expect.iter().enumerate().all(|(i, &e)| !e || self.got.contains_key(&i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use decswarm_proto::{encode, WireStatus};

    fn control(tick: u64, id: u32) -> Vec<u8> {
        control_f(tick, id, 0.0)
    }

    fn control_f(tick: u64, id: u32, f: f64) -> Vec<u8> {
        encode(&ControlMsg {
            tick,
            id,
            f,
            phi: 0.0,
            climb: 0.0,
            solve_us: 1.0,
            cpu_us: 1.0,
            status: WireStatus::Converged,
            neighbours: vec![],
            tracks: vec![],
            safety: false,
        })
    }

    #[test]
    fn a_tick_completes_with_every_live_agent_and_counts_the_rest() {
        let mut b: Inbox<ControlMsg> = Inbox::new(3, 0);
        b.open(5, &[false, true, false]);
        assert!(!b.take(Some(0), &control(5, 0)));
        assert!(!b.take(Some(2), &control(4, 2)), "last tick's: a miss already counted, not stale");
        assert!(!b.take(Some(2), &control(9, 2)), "far ahead: stale");
        assert!(!b.take(Some(2), &control(u64::MAX, 2)), "the end of time: stale, no overflow");
        assert!(!b.take(Some(7), &control(5, 7)), "no such agent: stale");
        assert!(!b.take(Some(0), &[decswarm_proto::WIRE_VERSION, 0xff]), "malformed");
        assert!(!b.take(Some(0), &control(5, 2)), "uav 0's key, uav 2's body: malformed");
        assert!(!b.take(Some(2), &control_f(5, 2, f64::NAN)), "a NaN control: malformed");
        assert!(!b.take(Some(2), &control_f(5, 2, f64::INFINITY)), "an infinite one too");
        assert!(b.take(Some(2), &control(5, 2)), "uav 1 is dead, so 0 and 2 complete the tick");
        let (got, plan, dropped) = b.close();
        assert_eq!((got.len(), plan), (2, None));
        assert_eq!((dropped.stale, dropped.malformed), (3, 4));
        assert!(!b.take(Some(1), &control(5, 1)), "after the close: ignored");
        assert_eq!(b.close().2.total(), 0);
    }

    #[test]
    fn a_tick_that_wants_the_plan_completes_with_it() {
        let plan = |tick: u64, uav: u32| {
            encode(&Plan {
                tick,
                controls: vec![(uav, [0.0, 0.0])],
                solve_us: 1.0,
                cpu_us: 1.0,
                status: WireStatus::Converged,
                tracks: vec![],
                overridden: vec![],
            })
        };
        let mut b: Inbox<ControlMsg> = Inbox::new(1, 6);
        b.expect_plan(true);
        b.open(3, &[false]);
        assert!(!b.take(Some(0), &control(3, 0)), "the control alone does not complete it");
        assert!(!b.take_plan(&plan(3, 9)), "a plan for a UAV the run lacks: malformed");
        assert!(!b.take_plan(&plan(8, 0)), "far ahead: stale");
        assert!(b.take_plan(&plan(3, 0)));
        let (_, p, dropped) = b.close();
        assert_eq!((p.map(|p| p.tick), dropped.malformed, dropped.stale), (Some(3), 1, 1));
        // the centre died: the tick no longer waits for it
        b.expect_plan(false);
        b.open(4, &[false]);
        assert!(b.take(Some(0), &control(4, 0)));
    }

    #[test]
    fn estimates_of_the_wrong_size_are_dropped() {
        let est = |x: Vec<f64>, p: Vec<f64>| encode(&SensorEstimate { tick: 0, id: 1, degree: 1, info: false, x, p });
        let mut b: Inbox<SensorEstimate> = Inbox::new(2, 2);
        b.open(0, &[true, false]);
        assert!(!b.take(Some(1), &est(vec![0.0; 3], vec![0.0; 9])), "3 states where the filter has 2");
        assert!(!b.take(Some(1), &est(vec![0.0; 2], vec![f64::NAN; 4])), "a NaN P");
        assert!(b.take(Some(1), &est(vec![0.0; 2], vec![1.0, 0.0, 0.0, 1.0])));
        assert_eq!(b.close().2.malformed, 2);
    }
}

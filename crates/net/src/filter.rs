//! The per-link receive filter. Link faults are enforced on the receiving side, so they
//! hold for agents on one machine as well as across hosts.
//!
//! Loss is a pure function of (seed, receiver, sender, tick): whether a given message is
//! lost does not depend on the order messages arrive in, so a lockstep run with loss is
//! still reproducible, and a receiver knows which of a tick's messages will never come
//! (it does not wait out a deadline for them).

use std::collections::HashMap;
use std::time::{Duration, Instant};

use decswarm_core::fnv;
use decswarm_core::ids::AgentId;
use decswarm_proto::LinkCmd;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Link {
    down: bool,
    loss: f64,
    delay_ms: f64,
}

/// What one process (`me`, e.g. uav-3) lets through from each sender.
#[derive(Clone, Debug)]
pub struct LinkFilter {
    me: AgentId,
    links: HashMap<AgentId, Link>,
    all_loss: f64,
    seed: u64,
}

impl LinkFilter {
    pub fn new(me: AgentId, seed: u64) -> Self {
        LinkFilter { me, links: HashMap::new(), all_loss: 0.0, seed: mix(seed ^ fnv(&me.to_string())) }
    }
    pub fn set_down(&mut self, from: AgentId, down: bool) {
        self.links.entry(from).or_default().down = down;
    }
    pub fn set_loss(&mut self, from: Option<AgentId>, p: f64) {
        match from {
            Some(f) => self.links.entry(f).or_default().loss = p,
            None => self.all_loss = p,
        }
    }
    pub fn set_delay(&mut self, from: AgentId, ms: f64) {
        self.links.entry(from).or_default().delay_ms = ms;
    }

    /// Applies a link command; returns whether it concerns this process.
    pub fn apply(&mut self, cmd: &LinkCmd) -> bool {
        let me = self.me;
        let other = |a: &AgentId, b: &AgentId| -> Option<AgentId> {
            if *a == me {
                Some(*b)
            } else if *b == me {
                Some(*a)
            } else {
                None
            }
        };
        match cmd {
            // Out of range (a forged command; the orchestrator checks its own): ignored.
            LinkCmd::Loss { p, .. } if !(0.0..=1.0).contains(p) => false,
            LinkCmd::Delay { ms, .. } if !(0.0..=60_000.0).contains(ms) => false,
            LinkCmd::Down { a, b } | LinkCmd::Up { a, b } => match other(a, b) {
                Some(o) => {
                    self.set_down(o, matches!(cmd, LinkCmd::Down { .. }));
                    true
                }
                None => false,
            },
            LinkCmd::Loss { link: None, p } => {
                self.set_loss(None, *p);
                true
            }
            LinkCmd::Loss { link: Some((a, b)), p } => match other(a, b) {
                Some(o) => {
                    self.set_loss(Some(o), *p);
                    true
                }
                None => false,
            },
            LinkCmd::Delay { a, b, ms } => match other(a, b) {
                Some(o) => {
                    self.set_delay(o, *ms);
                    true
                }
                None => false,
            },
        }
    }

    /// The delay of messages from `from`, if any.
    pub fn delay(&self, from: AgentId) -> Option<Duration> {
        let ms = self.links.get(&from).map(|l| l.delay_ms).unwrap_or(0.0);
        // Checked: a delay from the wire that no Duration holds is no delay at all.
        (ms > 0.0).then(|| Duration::try_from_secs_f64(ms / 1e3).ok()).flatten()
    }

    /// Whether the message of tick `tick` from `from` is delivered.
    pub fn allow(&self, from: AgentId, tick: u64) -> bool {
        let l = self.links.get(&from).copied().unwrap_or_default();
        if l.down {
            return false;
        }
        let p = l.loss.max(self.all_loss);
        p <= 0.0 || uniform(mix(self.seed ^ fnv(&from.to_string()) ^ mix(tick))) >= p
    }
}

/// The most messages a delay queue holds: a minute's delay of 9 UAVs' states at 60 ticks/s
/// is 32,000; beyond this the link is as good as lost.
pub const MAX_HELD: usize = 65_536;

/// Messages held back by a link delay until they are due.
#[derive(Debug)]
pub struct Delayed<T> {
    q: Vec<(Instant, T)>,
}

impl<T> Default for Delayed<T> {
    fn default() -> Self {
        Delayed { q: vec![] }
    }
}

impl<T> Delayed<T> {
    /// Holds a message until `due`. A full queue drops it (and says so): a delay cannot make
    /// a process hold more than [`MAX_HELD`] messages.
    pub fn push(&mut self, due: Instant, item: T) -> bool {
        if self.q.len() >= MAX_HELD {
            return false;
        }
        self.q.push((due, item));
        true
    }
    /// The earliest due time of a held message.
    pub fn next_due(&self) -> Option<Instant> {
        self.q.iter().map(|(t, _)| *t).min()
    }
    /// Takes every message due by `now`, in due order.
    pub fn take_due(&mut self, now: Instant) -> Vec<T> {
        self.q.sort_by_key(|(t, _)| *t);
        let n = self.q.iter().take_while(|(t, _)| *t <= now).count();
        self.q.drain(..n).map(|(_, x)| x).collect()
    }
}

/// splitmix64's finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn uniform(x: u64) -> f64 {
    (x >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use decswarm_core::ids::AgentId;

    fn u(i: usize) -> AgentId {
        AgentId::uav(i)
    }
    fn s(i: usize) -> AgentId {
        AgentId::sensor(i)
    }

    #[test]
    fn down_links_drop_and_loss_is_near_p_and_order_free() {
        let mut f = LinkFilter::new(u(0), 1);
        assert!(f.allow(u(1), 0));
        assert!(f.apply(&LinkCmd::Down { a: u(1), b: u(0) }));
        assert!(!f.allow(u(1), 0));
        assert!(f.allow(u(2), 0));
        assert!(!f.apply(&LinkCmd::Down { a: u(1), b: u(2) }), "not my link");
        f.apply(&LinkCmd::Up { a: u(0), b: u(1) });
        assert!(f.allow(u(1), 0));
        f.apply(&LinkCmd::Loss { link: None, p: 0.3 });
        let kept = (0..10_000).filter(|&k| f.allow(u(2), k)).count();
        assert!((6700..7300).contains(&kept), "{kept}");
        // the same question gets the same answer, whatever was asked in between
        let a: Vec<bool> = (0..100).map(|k| f.allow(u(3), k)).collect();
        let b: Vec<bool> = (0..100).rev().map(|k| f.allow(u(3), k)).collect();
        assert_eq!(a, b.into_iter().rev().collect::<Vec<_>>());
        // and another receiver draws independently
        let g = LinkFilter { all_loss: 0.3, ..LinkFilter::new(u(1), 1) };
        let same = (0..1000).filter(|&k| f.allow(u(2), k) == g.allow(u(2), k)).count();
        assert!(same < 800, "{same}");
    }

    #[test]
    fn out_of_range_link_commands_are_ignored() {
        let mut f = LinkFilter::new(u(0), 1);
        assert!(!f.apply(&LinkCmd::Delay { a: u(0), b: u(1), ms: 1e23 }));
        assert!(!f.apply(&LinkCmd::Delay { a: u(0), b: u(1), ms: f64::NAN }));
        assert!(!f.apply(&LinkCmd::Loss { link: None, p: 2.0 }));
        assert_eq!(f.delay(u(1)), None);
        assert!(f.allow(u(1), 0));
    }

    #[test]
    fn delays_release_in_order() {
        let mut f = LinkFilter::new(s(0), 1);
        f.apply(&LinkCmd::Delay { a: s(0), b: s(4), ms: 50.0 });
        assert_eq!(f.delay(s(4)), Some(Duration::from_millis(50)));
        assert_eq!(f.delay(s(1)), None);
        let now = Instant::now();
        let mut d = Delayed::default();
        d.push(now + Duration::from_millis(20), 2);
        d.push(now + Duration::from_millis(10), 1);
        assert_eq!(d.next_due(), Some(now + Duration::from_millis(10)));
        assert!(d.take_due(now).is_empty());
        assert_eq!(d.take_due(now + Duration::from_millis(30)), vec![1, 2]);
    }
}

//! Faults: what a `[[faults]]` entry or `decswarm inject` asks the orchestrator to do.
//!
//! [`Fault`] is a tagged enum whose variants carry exactly their data, so serde refuses a
//! fault with a field its kind does not take or without one it needs, and
//! [`Fault::check`] is left with the range checks: known agents, no link to itself, a
//! probability in [0, 1], a delay within [`MAX_DELAY_MS`], a burst chain that is bursty.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::error::FieldError;
use crate::ids::{AgentId, Role};

/// The longest link delay a fault may set: a minute.
pub const MAX_DELAY_MS: f64 = 60_000.0;

/// One fault, as TOML or JSON tags it: `kind = "loss"` beside its own fields.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// SIGKILL to the agent's process group.
    Kill { target: AgentId },
    /// SIGSTOP.
    Pause { target: AgentId },
    /// SIGCONT.
    Resume { target: AgentId },
    /// A symmetric link cut.
    LinkDown { link: [AgentId; 2] },
    /// The cut healed.
    LinkUp { link: [AgentId; 2] },
    /// Loss with probability `p`, on one link or (no `link`) on every link.
    Loss {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        link: Option<[AgentId; 2]>,
        p: f64,
    },
    /// Every message on one link held `ms` milliseconds (0 clears it).
    Delay { link: [AgentId; 2], ms: f64 },
    /// Bursty loss (Gilbert–Elliott), on one link or (no `link`) on every link: see
    /// [`Burst`]. A burst with both losses 0 clears it.
    Burst {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        link: Option<[AgentId; 2]>,
        #[serde(default)]
        loss_good: f64,
        #[serde(default = "one")]
        loss_bad: f64,
        burst_ticks: f64,
        gap_ticks: f64,
    },
}

/// The longest mean state length, in ticks, a burst chain may have.
pub const MAX_BURST_TICKS: f64 = 10_000.0;

/// A Gilbert–Elliott channel: each directed link is, at every tick, in a good state that
/// loses a message with probability `loss_good` or a bad one that loses it with `loss_bad`.
/// The states last `gap_ticks` and `burst_ticks` on average (geometrically distributed), so
/// the chain leaves the good state with probability p = 1 / `gap_ticks` a tick and the bad
/// one with r = 1 / `burst_ticks`, and spends r / (p + r) of the ticks good.
///
/// The chain needs p + r ≤ 1 (a chain with p + r > 1 alternates faster than independent
/// draws would: anti-bursty). Then it can be drawn as a pure function of the tick: at each
/// tick, with probability p + r, the state is drawn afresh from the stationary law (bad
/// with probability p / (p + r)), and otherwise it stays. From the good state that moves to
/// bad with probability (p + r) · p / (p + r) = p, and from the bad one to good with r: the
/// same chain. So a link's state at tick k is the fresh draw of the last tick j ≤ k that
/// drew one (tick 0 always does), and each tick's two draws are hashes of (seed, receiver,
/// sender, tick), as independent loss is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Burst {
    /// Loss probability in the good state (a fault's default: 0).
    pub loss_good: f64,
    /// Loss probability in the bad state (a fault's default: 1).
    pub loss_bad: f64,
    /// The bad state's mean length, in ticks.
    pub burst_ticks: f64,
    /// The good state's mean length, in ticks.
    pub gap_ticks: f64,
}

fn one() -> f64 {
    1.0
}

impl Burst {
    /// The probability a tick draws its state afresh, p + r.
    pub fn refresh(&self) -> f64 {
        1.0 / self.gap_ticks + 1.0 / self.burst_ticks
    }
    /// The probability a fresh draw is bad, p / (p + r).
    pub fn bad_share(&self) -> f64 {
        (1.0 / self.gap_ticks) / self.refresh()
    }
    /// The long-run fraction of messages lost.
    pub fn mean_loss(&self) -> f64 {
        let b = self.bad_share();
        b * self.loss_bad + (1.0 - b) * self.loss_good
    }
    /// Whether the chain loses nothing (the form that clears a burst).
    pub fn is_off(&self) -> bool {
        self.loss_good == 0.0 && self.loss_bad == 0.0
    }
    /// The range checks, with the field each names.
    pub fn check(&self) -> Result<(), FieldError> {
        for (key, p) in [("loss_good", self.loss_good), ("loss_bad", self.loss_bad)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(FieldError::new(
                    key,
                    format!("is {}; expected a probability in [0, 1]", crate::error::short(p)),
                ));
            }
        }
        for (key, t) in [("burst_ticks", self.burst_ticks), ("gap_ticks", self.gap_ticks)] {
            if !(1.0..=MAX_BURST_TICKS).contains(&t) {
                return Err(FieldError::new(
                    key,
                    format!("is {}; expected a mean length from 1 to {MAX_BURST_TICKS} ticks", crate::error::short(t)),
                ));
            }
        }
        if self.refresh() > 1.0 + 1e-12 {
            return Err(FieldError::new(
                "burst_ticks",
                format!(
                    "and gap_ticks give 1/{} + 1/{} = {:.3} > 1: such a chain switches more often than independent \
                     loss would, so it has no bursts; make either longer",
                    self.burst_ticks,
                    self.gap_ticks,
                    self.refresh()
                ),
            ));
        }
        Ok(())
    }
}

impl Fault {
    /// The kind's name, as `kind` and `decswarm inject KIND` spell it.
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::Kill { .. } => "kill",
            Fault::Pause { .. } => "pause",
            Fault::Resume { .. } => "resume",
            Fault::LinkDown { .. } => "link_down",
            Fault::LinkUp { .. } => "link_up",
            Fault::Loss { .. } => "loss",
            Fault::Delay { .. } => "delay",
            Fault::Burst { .. } => "burst",
        }
    }

    /// The agent a process fault acts on (kill, pause, resume).
    pub fn target(&self) -> Option<AgentId> {
        match *self {
            Fault::Kill { target } | Fault::Pause { target } | Fault::Resume { target } => Some(target),
            Fault::LinkDown { .. }
            | Fault::LinkUp { .. }
            | Fault::Loss { .. }
            | Fault::Delay { .. }
            | Fault::Burst { .. } => None,
        }
    }

    /// The link a link fault acts on; None for process faults and for loss on every link.
    pub fn link(&self) -> Option<[AgentId; 2]> {
        match *self {
            Fault::LinkDown { link } | Fault::LinkUp { link } | Fault::Delay { link, .. } => Some(link),
            Fault::Loss { link, .. } | Fault::Burst { link, .. } => link,
            Fault::Kill { .. } | Fault::Pause { .. } | Fault::Resume { .. } => None,
        }
    }

    /// A burst fault's chain.
    pub fn burst(&self) -> Option<Burst> {
        match *self {
            Fault::Burst { loss_good, loss_bad, burst_ticks, gap_ticks, .. } => {
                Some(Burst { loss_good, loss_bad, burst_ticks, gap_ticks })
            }
            _ => None,
        }
    }

    /// Checks the fault's values against a run whose agents are `agents`.
    pub fn check(&self, agents: &[AgentId]) -> Result<(), FieldError> {
        let known = |field: &str, n: AgentId| {
            if agents.contains(&n) {
                Ok(())
            } else {
                Err(FieldError::new(
                    field,
                    format!("names \"{n}\", which is not an agent of this run ({})", Roster(agents)),
                ))
            }
        };
        if let Some(t) = self.target() {
            known("target", t)?;
        }
        if let Some([a, b]) = self.link() {
            known("link", a)?;
            known("link", b)?;
            if a == b {
                return Err(FieldError::new("link", format!("joins \"{a}\" to itself")));
            }
        }
        match *self {
            Fault::Loss { p, .. } if !(0.0..=1.0).contains(&p) => {
                Err(FieldError::new("p", format!("is {}; expected a probability in [0, 1]", crate::error::short(p))))
            }
            Fault::Delay { ms, .. } if !(0.0..=MAX_DELAY_MS).contains(&ms) => Err(FieldError::new(
                "ms",
                format!("is {}; expected a delay from 0 to {MAX_DELAY_MS} ms", crate::error::short(ms)),
            )),
            Fault::Burst { .. } => self.burst().map_or(Ok(()), |b| b.check()),
            _ => Ok(()),
        }
    }
}

/// A run's agents for an error message: "uav-0 … uav-8, sensor-0 … sensor-9".
struct Roster<'a>(&'a [AgentId]);

impl fmt::Display for Roster<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for role in Role::ALL {
            let of: Vec<&AgentId> = self.0.iter().filter(|a| a.role == role).collect();
            let (Some(lo), Some(hi)) = (of.first(), of.last()) else { continue };
            f.write_str(if first { "" } else { ", " })?;
            first = false;
            if lo == hi {
                write!(f, "{lo}")?;
            } else {
                write!(f, "{lo} … {hi}")?;
            }
        }
        Ok(())
    }
}

/// One `[[faults]]` entry: a [`Fault`] due at the start of tick `at_tick`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScheduledFault {
    pub at_tick: u64,
    #[serde(flatten)]
    pub fault: Fault,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ScheduledFault, String> {
        toml::from_str(text).map_err(|e| e.message().to_string())
    }

    #[test]
    fn each_kind_takes_exactly_its_fields() {
        let f = parse("at_tick = 3\nkind = \"kill\"\ntarget = \"uav-2\"").unwrap();
        assert_eq!(f, ScheduledFault { at_tick: 3, fault: Fault::Kill { target: AgentId::uav(2) } });
        let f = parse("at_tick = 0\nkind = \"loss\"\np = 0.3").unwrap();
        assert_eq!(f.fault, Fault::Loss { link: None, p: 0.3 });
        assert!(parse("at_tick = 0\nkind = \"kill\"\ntarget = \"uav-2\"\np = 0.3").unwrap_err().contains("`p`"));
        assert!(parse("at_tick = 0\nkind = \"kill\"").unwrap_err().contains("target"));
        assert!(parse("at_tick = 0\nkind = \"delay\"\nlink = [\"uav-1\", \"uav-2\"]").unwrap_err().contains("ms"));
        let e = parse("at_tick = 0\nkind = \"explode\"").unwrap_err();
        assert!(e.contains("explode") && e.contains("link_down"), "the kinds come from the enum: {e}");
        assert!(parse("kind = \"kill\"\ntarget = \"uav-2\"").unwrap_err().contains("at_tick"));
    }

    #[test]
    fn faults_round_trip_through_toml_and_json() {
        let (a, b) = (AgentId::uav(1), AgentId::uav(2));
        for fault in [
            Fault::Kill { target: a },
            Fault::Pause { target: a },
            Fault::Resume { target: a },
            Fault::LinkDown { link: [a, b] },
            Fault::LinkUp { link: [a, b] },
            Fault::Loss { link: None, p: 0.5 },
            Fault::Loss { link: Some([a, b]), p: 0.5 },
            Fault::Delay { link: [a, b], ms: 50.0 },
            Fault::Burst { link: None, loss_good: 0.0, loss_bad: 1.0, burst_ticks: 5.0, gap_ticks: 45.0 },
            Fault::Burst { link: Some([a, b]), loss_good: 0.01, loss_bad: 0.8, burst_ticks: 2.0, gap_ticks: 2.0 },
        ] {
            let s = ScheduledFault { at_tick: 7, fault };
            assert_eq!(toml::from_str::<ScheduledFault>(&toml::to_string(&s).unwrap()).unwrap(), s);
            let j = serde_json::to_value(fault).unwrap();
            assert_eq!(j["kind"], fault.kind());
            assert_eq!(serde_json::from_value::<Fault>(j).unwrap(), fault);
        }
    }

    #[test]
    fn the_check_is_range_checks() {
        let agents: Vec<AgentId> = (0..3).map(AgentId::uav).collect();
        let (a, b) = (AgentId::uav(1), AgentId::uav(2));
        assert!(Fault::Kill { target: a }.check(&agents).is_ok());
        let e = Fault::Kill { target: AgentId::uav(5) }.check(&agents).unwrap_err();
        assert_eq!(e.key, "target");
        assert!(e.to_string().contains("uav-0 … uav-2"), "{e}");
        assert_eq!(Fault::LinkDown { link: [a, a] }.check(&agents).unwrap_err().key, "link");
        assert_eq!(Fault::Loss { link: None, p: 1.5 }.check(&agents).unwrap_err().key, "p");
        assert_eq!(Fault::Loss { link: None, p: f64::NAN }.check(&agents).unwrap_err().key, "p");
        assert_eq!(Fault::Delay { link: [a, b], ms: -1.0 }.check(&agents).unwrap_err().key, "ms");
        assert!(Fault::Delay { link: [a, b], ms: MAX_DELAY_MS }.check(&agents).is_ok());
        let burst = |loss_bad, burst_ticks, gap_ticks| Fault::Burst {
            link: None,
            loss_good: 0.0,
            loss_bad,
            burst_ticks,
            gap_ticks,
        };
        assert!(burst(1.0, 5.0, 45.0).check(&agents).is_ok());
        assert!(burst(1.0, 2.0, 2.0).check(&agents).is_ok(), "p + r = 1: independent, the edge");
        assert_eq!(burst(1.5, 5.0, 45.0).check(&agents).unwrap_err().key, "loss_bad");
        assert_eq!(burst(1.0, 0.5, 45.0).check(&agents).unwrap_err().key, "burst_ticks");
        assert_eq!(burst(1.0, 5.0, f64::NAN).check(&agents).unwrap_err().key, "gap_ticks");
        let e = burst(1.0, 1.5, 2.0).check(&agents).unwrap_err();
        assert!(e.key == "burst_ticks" && e.to_string().contains("no bursts"), "{e}");
    }

    #[test]
    fn a_burst_reads_with_its_defaults() {
        let f = parse("at_tick = 0\nkind = \"burst\"\nburst_ticks = 5\ngap_ticks = 45").unwrap();
        let chain = f.fault.burst().unwrap();
        assert_eq!(f.fault.link(), None);
        assert_eq!((chain.loss_good, chain.loss_bad), (0.0, 1.0));
        assert!((chain.mean_loss() - 0.1).abs() < 1e-12, "5 of every 50 ticks bad");
        assert!(parse("at_tick = 0\nkind = \"burst\"\nburst_ticks = 5").unwrap_err().contains("gap_ticks"));
        assert!(parse("at_tick = 0\nkind = \"burst\"\nburst_ticks = 5\ngap_ticks = 4\np = 0.1").is_err());
    }
}

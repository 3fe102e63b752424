//! Faults: what a `[[faults]]` entry or `decswarm inject` asks the orchestrator to do.
//!
//! [`Fault`] is a tagged enum whose variants carry exactly their data, so serde refuses a
//! fault with a field its kind does not take or without one it needs, and
//! [`Fault::check`] is left with the range checks: known agents, no link to itself, a
//! probability in [0, 1], a delay within [`MAX_DELAY_MS`].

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
        }
    }

    /// The agent a process fault acts on (kill, pause, resume).
    pub fn target(&self) -> Option<AgentId> {
        match *self {
            Fault::Kill { target } | Fault::Pause { target } | Fault::Resume { target } => Some(target),
            Fault::LinkDown { .. } | Fault::LinkUp { .. } | Fault::Loss { .. } | Fault::Delay { .. } => None,
        }
    }

    /// The link a link fault acts on; None for process faults and for loss on every link.
    pub fn link(&self) -> Option<[AgentId; 2]> {
        match *self {
            Fault::LinkDown { link } | Fault::LinkUp { link } | Fault::Delay { link, .. } => Some(link),
            Fault::Loss { link, .. } => link,
            Fault::Kill { .. } | Fault::Pause { .. } | Fault::Resume { .. } => None,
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
                Err(FieldError::new("p", format!("is {p}; expected a probability in [0, 1]")))
            }
            Fault::Delay { ms, .. } if !(0.0..=MAX_DELAY_MS).contains(&ms) => {
                Err(FieldError::new("ms", format!("is {ms}; expected a delay from 0 to {MAX_DELAY_MS} ms")))
            }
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
    }
}

//! The names processes use for each other, and the kinds of things that happen to them.
//!
//! An agent is `<role>-<index>` (`uav-3`, `sensor-1`, `central-0`, `world-0`) wherever a
//! person writes it: scenario faults, `decswarm inject`, `--remote`, events and summaries.
//! [`AgentId`] builds and parses that form in one place.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// What a process is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    World,
    Uav,
    Sensor,
    Central,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::World, Role::Uav, Role::Sensor, Role::Central];

    /// The role as it appears in names and keys (`uav`, `sensor`, …).
    pub fn as_str(self) -> &'static str {
        match self {
            Role::World => "world",
            Role::Uav => "uav",
            Role::Sensor => "sensor",
            Role::Central => "central",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Role {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Role::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| format!("unknown role `{s}`; expected world, uav, sensor or central"))
    }
}

/// One process of a run: `uav-3` is `AgentId { role: Uav, index: 3 }`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct AgentId {
    pub role: Role,
    pub index: usize,
}

impl AgentId {
    pub const WORLD: AgentId = AgentId { role: Role::World, index: 0 };
    pub const CENTRAL: AgentId = AgentId { role: Role::Central, index: 0 };

    pub fn uav(index: usize) -> Self {
        AgentId { role: Role::Uav, index }
    }
    pub fn sensor(index: usize) -> Self {
        AgentId { role: Role::Sensor, index }
    }
}

impl fmt::Display for AgentId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}-{}", self.role, self.index)
    }
}

impl FromStr for AgentId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || format!("`{s}` is not an agent name; expected <role>-<index>, e.g. uav-3");
        let (role, index) = s.rsplit_once('-').ok_or_else(bad)?;
        let role: Role = role.parse().map_err(|_| bad())?;
        // Digits only: "uav-+3" and "uav-03" would name the same agent as "uav-3".
        if index.is_empty() || !index.bytes().all(|b| b.is_ascii_digit()) || (index.len() > 1 && index.starts_with('0'))
        {
            return Err(bad());
        }
        Ok(AgentId { role, index: index.parse().map_err(|_| bad())? })
    }
}

impl Serialize for AgentId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for AgentId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Why a run ended (`summary.json`'s `end_reason`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum EndReason {
    /// Every tick up to `max_ticks` ran.
    #[serde(rename = "max_ticks")]
    MaxTicks,
    /// The formation arrived (with `stop_on_arrival`).
    #[serde(rename = "arrived")]
    Arrived,
    /// A stop message ended it.
    #[serde(rename = "stopped")]
    Stopped,
    /// The world's liveliness token went away.
    #[serde(rename = "world died")]
    WorldDied,
    /// Ctrl-C or SIGTERM reached the orchestrator.
    #[serde(rename = "interrupted")]
    Interrupted,
    /// The world never said (it cannot happen on a run that started).
    #[serde(rename = "unknown")]
    Unknown,
    /// The orchestrator could not go on (a file it could not write); it stopped the swarm.
    #[serde(rename = "failed")]
    Failed,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_ids_round_trip_and_reject() {
        for id in [AgentId::uav(3), AgentId::sensor(10), AgentId::CENTRAL, AgentId::WORLD] {
            assert_eq!(id.to_string().parse::<AgentId>(), Ok(id));
        }
        assert_eq!("uav-3".parse::<AgentId>().unwrap(), AgentId::uav(3));
        for bad in ["uav3", "uav-", "drone-1", "uav-03", "uav-+3", "uav--3", "uav-1-2", "-1", ""] {
            assert!(bad.parse::<AgentId>().is_err(), "{bad}");
        }
        let j = serde_json::json!(AgentId::sensor(2));
        assert_eq!(j, "sensor-2");
    }

    #[test]
    fn end_reasons_serialize_as_summary_json_spells_them() {
        assert_eq!(serde_json::json!(EndReason::WorldDied), "world died");
    }
}

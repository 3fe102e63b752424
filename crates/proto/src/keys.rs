//! Key expressions, all under `swarm/<run-id>/`, so two runs never see each other.
//!
//! | key | from → to |
//! |---|---|
//! | `config` (queryable) | orchestrator → all |
//! | `uav/<i>/nav` | world → uav i |
//! | `uav/<i>/state` | uav i → neighbours |
//! | `uav/<i>/control` | uav i → world |
//! | `central/plan` | central → uavs |
//! | `sensor/<i>/meas` | world → sensor i |
//! | `sensor/<i>/estimate` | sensor i → graph neighbours |
//! | `sensor/<i>/ack` | sensor i → world |
//! | `metrics/<role>/<i>` | any → orchestrator |
//! | `ctl/**` | orchestrator or `decswarm inject` → all |
//! | `alive/<role>/<i>` | liveliness tokens |

use decswarm_core::ids::{AgentId, Role};

/// The key builder of one run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    root: String,
}

impl Keys {
    pub fn new(run_id: &str) -> Self {
        Keys { root: format!("swarm/{run_id}") }
    }
    fn k(&self, rest: &str) -> String {
        format!("{}/{rest}", self.root)
    }
    /// Every key of the run.
    pub fn all(&self) -> String {
        self.k("**")
    }
    pub fn config(&self) -> String {
        self.k("config")
    }
    pub fn nav(&self, i: usize) -> String {
        self.k(&format!("uav/{i}/nav"))
    }
    pub fn nav_all(&self) -> String {
        self.k("uav/*/nav")
    }
    pub fn state(&self, i: usize) -> String {
        self.k(&format!("uav/{i}/state"))
    }
    pub fn state_all(&self) -> String {
        self.k("uav/*/state")
    }
    pub fn control(&self, i: usize) -> String {
        self.k(&format!("uav/{i}/control"))
    }
    pub fn control_all(&self) -> String {
        self.k("uav/*/control")
    }
    pub fn plan(&self) -> String {
        self.k("central/plan")
    }
    pub fn meas(&self, i: usize) -> String {
        self.k(&format!("sensor/{i}/meas"))
    }
    pub fn meas_all(&self) -> String {
        self.k("sensor/*/meas")
    }
    pub fn estimate(&self, i: usize) -> String {
        self.k(&format!("sensor/{i}/estimate"))
    }
    pub fn estimate_all(&self) -> String {
        self.k("sensor/*/estimate")
    }
    pub fn ack(&self, i: usize) -> String {
        self.k(&format!("sensor/{i}/ack"))
    }
    pub fn ack_all(&self) -> String {
        self.k("sensor/*/ack")
    }
    /// The world's per-tick reports.
    pub fn world_report(&self) -> String {
        self.k("metrics/world/0")
    }
    pub fn metrics_all(&self) -> String {
        self.k("metrics/**")
    }
    pub fn ctl(&self) -> String {
        self.k("ctl")
    }
    /// The orchestrator's queryable for `decswarm inject`.
    pub fn inject(&self) -> String {
        self.k("ctl/inject")
    }
    /// The orchestrator's queryable for new goals (`decswarm run --goals-input`), which
    /// only the bridge user may ask.
    pub fn goals_input(&self) -> String {
        self.k("ctl/goals")
    }
    /// Where a process reports the messages it dropped.
    pub fn errors(&self, who: AgentId) -> String {
        self.k(&format!("metrics/{}/{}/errors", who.role, who.index))
    }
    /// Parses `…/metrics/<role>/<i>/errors` into the agent.
    pub fn parse_errors(&self, key: &str) -> Option<AgentId> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix("/metrics/")?.strip_suffix("/errors")?;
        agent_of(rest)
    }
    pub fn alive(&self, who: AgentId) -> String {
        self.k(&format!("alive/{}/{}", who.role, who.index))
    }
    pub fn alive_all(&self) -> String {
        self.k("alive/**")
    }

    /// Parses `…/alive/<role>/<i>` back into the agent.
    pub fn parse_alive(&self, key: &str) -> Option<AgentId> {
        agent_of(key.strip_prefix(&self.root)?.strip_prefix("/alive/")?)
    }

    /// Parses `…/<kind>/<i>/<leaf>` (for example `uav/3/state`) into i.
    pub fn parse_index(&self, key: &str, kind: &str) -> Option<usize> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix('/')?.strip_prefix(kind)?.strip_prefix('/')?;
        rest.split('/').next()?.parse().ok()
    }
}

/// `<role>/<i>` as an agent: a known role and a plain index (the name's own rules).
fn agent_of(rest: &str) -> Option<AgentId> {
    let (role, id) = rest.split_once('/')?;
    let role: Role = role.parse().ok()?;
    format!("{role}-{id}").parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        let k = Keys::new("3f9c");
        assert_eq!(k.state(4), "swarm/3f9c/uav/4/state");
        assert_eq!(k.parse_index(&k.state(4), "uav"), Some(4));
        assert_eq!(k.parse_alive(&k.alive(AgentId::sensor(7))), Some(AgentId::sensor(7)));
        assert_eq!(k.parse_errors(&k.errors(AgentId::uav(2))), Some(AgentId::uav(2)));
        assert_eq!(k.parse_errors(&k.world_report()), None);
        assert_eq!(k.parse_alive("swarm/3f9c/alive/drone/1"), None, "no such role");
        assert_eq!(k.parse_alive("swarm/3f9c/alive/uav/01"), None, "not a plain index");
        assert_eq!(Keys::new("other").parse_alive(&k.alive(AgentId::uav(1))), None, "another run's key");
    }
}

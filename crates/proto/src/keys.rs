//! Key expressions, all under `swarm/<run-id>/`, so two runs never see each other.
//!
//! | key | from → to |
//! |---|---|
//! | `config` (queryable) | orchestrator → all |
//! | `world/tick` | world → all |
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

/// The key builder of one run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    root: String,
}

impl Keys {
    pub fn new(run_id: &str) -> Self {
        Keys { root: format!("swarm/{run_id}") }
    }
    pub fn root(&self) -> &str {
        &self.root
    }
    fn k(&self, rest: &str) -> String {
        format!("{}/{rest}", self.root)
    }
    pub fn config(&self) -> String {
        self.k("config")
    }
    pub fn tick(&self) -> String {
        self.k("world/tick")
    }
    pub fn nav(&self, i: usize) -> String {
        self.k(&format!("uav/{i}/nav"))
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
    pub fn metrics(&self, role: &str, i: usize) -> String {
        self.k(&format!("metrics/{role}/{i}"))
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
    /// Where a process reports the messages it dropped.
    pub fn errors(&self, role: &str, i: usize) -> String {
        self.k(&format!("metrics/{role}/{i}/errors"))
    }
    /// Parses `…/metrics/<role>/<i>/errors` into (role, i).
    pub fn parse_errors(&self, key: &str) -> Option<(String, usize)> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix("/metrics/")?.strip_suffix("/errors")?;
        let (role, id) = rest.split_once('/')?;
        Some((role.to_string(), id.parse().ok()?))
    }
    pub fn ctl_all(&self) -> String {
        self.k("ctl/**")
    }
    pub fn alive(&self, role: &str, i: usize) -> String {
        self.k(&format!("alive/{role}/{i}"))
    }
    pub fn alive_all(&self) -> String {
        self.k("alive/**")
    }

    /// Parses `…/alive/<role>/<i>` back into (role, i).
    pub fn parse_alive(&self, key: &str) -> Option<(String, usize)> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix("/alive/")?;
        let (role, id) = rest.split_once('/')?;
        Some((role.to_string(), id.parse().ok()?))
    }

    /// Parses `…/<kind>/<i>/<leaf>` (for example `uav/3/state`) into i.
    pub fn parse_index(&self, key: &str, kind: &str) -> Option<usize> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix('/')?.strip_prefix(kind)?.strip_prefix('/')?;
        rest.split('/').next()?.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        let k = Keys::new("3f9c");
        assert_eq!(k.state(4), "swarm/3f9c/uav/4/state");
        assert_eq!(k.parse_index(&k.state(4), "uav"), Some(4));
        assert_eq!(k.parse_alive(&k.alive("sensor", 7)), Some(("sensor".into(), 7)));
        assert_eq!(k.parse_errors(&k.errors("uav", 2)), Some(("uav".into(), 2)));
        assert_eq!(k.parse_errors(&k.metrics("world", 0)), None);
        assert_eq!(Keys::new("other").parse_alive(&k.alive("uav", 1)), None, "another run's key");
    }
}

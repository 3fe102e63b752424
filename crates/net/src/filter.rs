//! The per-link receive filter. Link faults are enforced on the receiving side, so they
//! hold for agents on one machine as well as across hosts.

use std::collections::HashMap;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Link {
    down: bool,
    loss: f64,
    delay_ms: f64,
}

/// What one process lets through from each sender ("uav-3", "sensor-1", …).
#[derive(Clone, Debug, Default)]
pub struct LinkFilter {
    links: HashMap<String, Link>,
    all_loss: f64,
    state: u64,
}

impl LinkFilter {
    pub fn new(seed: u64) -> Self {
        LinkFilter { links: HashMap::new(), all_loss: 0.0, state: seed | 1 }
    }
    pub fn set_down(&mut self, from: &str, down: bool) {
        self.links.entry(from.to_string()).or_default().down = down;
    }
    pub fn set_loss(&mut self, from: Option<&str>, p: f64) {
        match from {
            Some(f) => self.links.entry(f.to_string()).or_default().loss = p,
            None => self.all_loss = p,
        }
    }
    pub fn set_delay(&mut self, from: &str, ms: f64) {
        self.links.entry(from.to_string()).or_default().delay_ms = ms;
    }
    pub fn delay_ms(&self, from: &str) -> f64 {
        self.links.get(from).map(|l| l.delay_ms).unwrap_or(0.0)
    }
    /// Whether a message from `from` is delivered (a seeded draw for loss).
    pub fn allow(&mut self, from: &str) -> bool {
        let l = self.links.get(from).copied().unwrap_or_default();
        if l.down {
            return false;
        }
        let p = l.loss.max(self.all_loss);
        p <= 0.0 || self.uniform() >= p
    }
    fn uniform(&mut self) -> f64 {
        // xorshift64*: deterministic per process and seed
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        (self.state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn down_links_drop_and_loss_is_near_p() {
        let mut f = LinkFilter::new(1);
        assert!(f.allow("uav-1"));
        f.set_down("uav-1", true);
        assert!(!f.allow("uav-1"));
        assert!(f.allow("uav-2"));
        f.set_loss(None, 0.3);
        let kept = (0..10_000).filter(|_| f.allow("uav-2")).count();
        assert!((6700..7300).contains(&kept), "{kept}");
    }
}

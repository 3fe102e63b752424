//! The tracking filters that execute: a UAV's own (per-UAV fusion) or the fusion centre's
//! (central fusion). One Kalman filter per target, each tick predicted once and then
//! updated with every measurement of its target, in the order given. Pure: no zenoh.

use std::collections::BTreeMap;

use decswarm_core::kalman::Estimate;
use decswarm_core::sensor::from_row_major;
use decswarm_core::target::TargetModel;
use decswarm_mission::tracking::TrackingSection;
use decswarm_proto::{Measurement, TargetEstimate, TrackRecord};
use nalgebra::Vector2;

/// One tracker's filters, by target.
pub struct Trackers {
    tracking: TrackingSection,
    model: TargetModel,
    filters: BTreeMap<u32, Estimate>,
    /// The last tick stepped: a tick that never came (a lost navigation, a skipped plan)
    /// is still predicted over.
    last: Option<u64>,
}

impl Trackers {
    /// The filters of a run's targets, stepped every `dt`.
    pub fn new(tracking: &TrackingSection, dt: f64) -> Self {
        Trackers { tracking: tracking.clone(), model: tracking.model(dt), filters: BTreeMap::new(), last: None }
    }

    /// Tick `tick`: every filter predicts to this tick (once per tick since the last
    /// step); a target measured for the first time gets a filter at the scenario's prior
    /// around its first measurement; then each measurement updates its target's filter,
    /// in order. One record per filter.
    pub fn step(&mut self, tick: u64, meas: &[Measurement]) -> Vec<TrackRecord> {
        let (tracking, model) = (&self.tracking, &self.model);
        // At most 10,000 predictions: a filter that far behind is lost anyway.
        let ticks = self.last.map_or(0, |l| tick.saturating_sub(l)).min(10_000);
        self.last = Some(tick);
        for e in self.filters.values_mut() {
            for _ in 0..ticks {
                e.predict(model);
            }
        }
        for m in meas {
            self.filters.entry(m.target).or_insert_with(|| tracking.prior(model, m.z));
        }
        let mut records = Vec::with_capacity(self.filters.len());
        for (&target, e) in self.filters.iter_mut() {
            let (x_prior, p_prior) = e.to_row_major();
            let (mut z, mut r) = (vec![], vec![]);
            for m in meas.iter().filter(|m| m.target == target) {
                match e.update(model, &Vector2::new(m.z[0], m.z[1]), &from_row_major(&m.r)) {
                    Ok(()) => {
                        z.push(m.z);
                        r.push(m.r);
                    }
                    Err(_) => tracing::warn!("tick {tick}: singular innovation, target {target}: skipped"),
                }
            }
            let (x, p) = e.to_row_major();
            records.push(TrackRecord { target, x_prior, p_prior, z, r, x, p });
        }
        records
    }

    pub fn get(&self, target: u32) -> Option<&Estimate> {
        self.filters.get(&target)
    }

    /// Every filter's estimate, as UAVs share them.
    pub fn estimates(&self) -> Vec<TargetEstimate> {
        let share = |(&target, e): (&u32, &Estimate)| {
            let (x, p) = e.to_row_major();
            TargetEstimate { target, x, p }
        };
        self.filters.iter().map(share).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use decswarm_core::sensor::row_major;

    #[test]
    fn a_filter_starts_at_its_first_measurement_and_takes_each_in_order() {
        let tracking = TrackingSection::default();
        let mut t = Trackers::new(&tracking, 0.5);
        let r = row_major(&tracking.sensor.r([0.0, 0.0], [50.0, 0.0]));
        let m = |target, x: f64| Measurement { target, z: [x, 0.0], r };
        let recs = t.step(0, &[m(0, 50.0), m(0, 52.0)]);
        assert_eq!(recs.len(), 1);
        assert_eq!(recs[0].x_prior[..2], [50.0, 0.0], "the prior sits on the first measurement");
        assert_eq!(recs[0].z, vec![[50.0, 0.0], [52.0, 0.0]]);
        // by hand: the same two updates on the same prior
        let mut e = tracking.prior(&t.model, [50.0, 0.0]);
        for x in [50.0, 52.0] {
            e.update(&t.model, &Vector2::new(x, 0.0), &from_row_major(&r)).unwrap();
        }
        assert_eq!(recs[0].x, e.x.as_slice());
        // tick 1: target 1 is new; target 0 only predicts
        let recs = t.step(1, &[m(1, 10.0)]);
        assert_eq!(recs.iter().map(|r| r.target).collect::<Vec<_>>(), vec![0, 1]);
        assert!(recs[0].z.is_empty() && recs[0].x == recs[0].x_prior, "no measurement: the prediction");
        e.predict(&t.model);
        assert_eq!(recs[0].x, e.x.as_slice());
        assert_eq!(t.estimates().len(), 2);
    }
}

//! Validation: every value in range, each error naming its dotted key.

use super::*;

fn pos(k: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(k, format!("must be a positive number, found {v}")))
    }
}

/// A number within [lo, hi] (NaN is not).
fn within(k: &str, v: f64, lo: f64, hi: f64) -> Result<(), FieldError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(FieldError::new(k, format!("must lie in [{lo}, {hi}], found {v}")))
    }
}

/// A point with finite coordinates within ±MAX_COORD_M.
fn point(k: &str, p: [f64; 2]) -> Result<(), FieldError> {
    within(&format!("{k}[0]"), p[0], -MAX_COORD_M, MAX_COORD_M)?;
    within(&format!("{k}[1]"), p[1], -MAX_COORD_M, MAX_COORD_M)
}

fn nonneg(k: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(k, format!("must be a number ≥ 0, found {v}")))
    }
}

impl FormationSection {
    fn validate(&self) -> Result<(), FieldError> {
        point("formation.center", self.center)?;
        within("formation.radius", self.radius, 0.0, MAX_COORD_M)?;
        point("formation.size", self.size)?;
        match self.shape {
            ShapeKind::Circle => pos("formation.radius", self.radius)?,
            ShapeKind::Rectangle | ShapeKind::Square => {
                pos("formation.size[0]", self.size[0])?;
                pos("formation.size[1]", self.size[1])?;
            }
        }
        pos("formation.arrive_tolerance", self.arrive_tolerance)
    }
}

impl TrackingSection {
    fn validate(&self, uavs: usize) -> Result<(), FieldError> {
        if self.targets == 0 || self.targets > uavs {
            return Err(FieldError::new("tracking.targets", "must be between 1 and `uav.count`"));
        }
        nonneg("tracking.q", self.q)?;
        within("tracking.target_speed", self.target_speed, 0.0, 1e3)?;
        within("tracking.spread_deg", self.spread_deg, -360.0, 360.0)?;
        pos("tracking.p0_pos", self.p0_pos)?;
        pos("tracking.p0_vel", self.p0_vel)?;
        pos("tracking.p0_acc", self.p0_acc)
    }
}

impl FusionSection {
    fn validate(&self) -> Result<(), FieldError> {
        let f = self;
        if f.sensors < 2 || f.sensors > 1000 {
            return Err(FieldError::new("fusion.sensors", "must be between 2 and 1000"));
        }
        if f.m == 0 {
            return Err(FieldError::new("fusion.m", "must be at least 1"));
        }
        if !(0.0..=1.0).contains(&f.alpha) {
            return Err(FieldError::new("fusion.alpha", format!("must lie in [0, 1], found {}", f.alpha)));
        }
        nonneg("fusion.q", f.q)?;
        nonneg("fusion.truth_q", f.truth_q)?;
        within("fusion.q", f.q, 0.0, 1e6)?;
        within("fusion.truth_q", f.truth_q, 0.0, 1e6)?;
        pos("fusion.p0_pos", f.p0_pos)?;
        pos("fusion.p0_vel", f.p0_vel)?;
        pos("fusion.p0_acc", f.p0_acc)?;
        pos("fusion.sensor_radius", f.sensor_radius)?;
        within("fusion.sensor_radius", f.sensor_radius, 0.0, MAX_COORD_M)?;
        point("fusion.center", f.center)?;
        point("fusion.target_start", f.target_start)?;
        within("fusion.target_velocity[0]", f.target_velocity[0], -1e3, 1e3)?;
        within("fusion.target_velocity[1]", f.target_velocity[1], -1e3, 1e3)?;
        point("fusion.x0_offset", f.x0_offset)?;
        for (i, p) in f.positions.iter().enumerate() {
            point(&format!("fusion.positions[{i}]"), *p)?;
        }
        if !f.positions.is_empty() && f.positions.len() != f.sensors {
            return Err(FieldError::new(
                "fusion.positions",
                format!("lists {} positions for {} sensors", f.positions.len(), f.sensors),
            ));
        }
        f.graph.validate(f.sensors)
    }
}

impl GraphSection {
    fn validate(&self, sensors: usize) -> Result<(), FieldError> {
        match self.kind {
            GraphKind::Regular => {
                if self.degree == 0 || self.degree >= sensors || (self.degree * sensors) % 2 == 1 {
                    return Err(FieldError::new(
                        "fusion.graph.degree",
                        format!("= {} admits no regular graph on {sensors} sensors", self.degree),
                    ));
                }
            }
            GraphKind::Gnp => {
                if !(self.pe > 0.0 && self.pe <= 1.0) {
                    return Err(FieldError::new("fusion.graph.pe", format!("must lie in (0, 1], found {}", self.pe)));
                }
            }
            GraphKind::Gnm => {
                let hi = sensors * (sensors - 1) / 2;
                if self.edges + 1 < sensors || self.edges > hi {
                    return Err(FieldError::new(
                        "fusion.graph.edges",
                        format!("must lie in [{}, {hi}] for a connected graph", sensors - 1),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Scenario {
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.name.is_empty() || self.name.contains(['/', '*', '?', '#', '$']) {
            return Err(FieldError::new("name", "must be non-empty and free of / * ? # $"));
        }
        pos("dt", self.dt)?;
        within("dt", self.dt, 0.0, 60.0)?;
        within("speed", self.speed, 1e-3, 1e3)?;
        pos("step_deadline_ms", self.step_deadline_ms)?;
        within("step_deadline_ms", self.step_deadline_ms, 0.0, 3.6e6)?;
        if self.max_ticks == 0 || self.max_ticks > 100_000_000 {
            return Err(FieldError::new("max_ticks", format!("must lie in [1, 100000000], found {}", self.max_ticks)));
        }
        self.kinematics().validate().map_err(|e| e.under("uav.kinematics"))?;
        let n = &self.uav.noise;
        for (k, v) in [("speed", n.speed), ("heading", n.heading), ("x", n.x), ("y", n.y)] {
            nonneg(&format!("uav.noise.{k}"), v)?;
        }
        match self.mission {
            Mission::Formation => {
                self.validate_uavs()?;
                self.formation.validate()?;
            }
            Mission::Tracking => {
                self.validate_uavs()?;
                self.tracking.validate(self.uav.count)?;
                if self.tracking.fusion == Some(TrackFusion::Central) && self.control == ControlMode::Decentralized {
                    return Err(FieldError::new(
                        "tracking.fusion",
                        "= \"central\" needs `control` = \"centralized\": decentralized UAVs have no fusion centre",
                    ));
                }
            }
            Mission::Fusion => self.fusion.validate()?,
        }
        for (i, f) in self.faults.iter().enumerate() {
            self.check_fault(&f.fault).map_err(|e| e.under(&format!("faults[{i}]")))?;
        }
        Ok(())
    }

    /// The UAV missions' `[uav]` and `[nbo]`.
    fn validate_uavs(&self) -> Result<(), FieldError> {
        if self.uav.count == 0 {
            return Err(FieldError::new("uav.count", "must be at least 1"));
        }
        if self.uav.count > 1000 {
            return Err(FieldError::new("uav.count", "must be at most 1000"));
        }
        if !(1..=1000).contains(&self.net.uavs_per_process) {
            return Err(FieldError::new(
                "net.uavs_per_process",
                format!("must lie in [1, 1000], found {}", self.net.uavs_per_process),
            ));
        }
        let st = &self.uav.start;
        point("uav.start.center", st.center)?;
        pos("uav.start.size[0]", st.size[0])?;
        pos("uav.start.size[1]", st.size[1])?;
        point("uav.start.size", st.size)?;
        within("uav.start.min_separation", st.min_separation, 0.0, 1e4)?;
        nonneg("uav.start.speed", st.speed)?;
        within("uav.start.heading", st.heading, -1e3, 1e3)?;
        let w = self.nbo.weights();
        w.validate().map_err(|e| e.under("nbo"))?;
        if let Neighbourhood::Radius(r) = self.nbo.neighbourhood_radius {
            pos("nbo.neighbourhood_radius", r)?;
        }
        if self.nbo.max_iterations == 0 || self.nbo.max_iterations > 1_000_000 {
            return Err(FieldError::new(
                "nbo.max_iterations",
                format!("must lie in [1, 1000000], found {}", self.nbo.max_iterations),
            ));
        }
        if self.nbo.horizon > 100 {
            return Err(FieldError::new("nbo.horizon", format!("must be at most 100, found {}", self.nbo.horizon)));
        }
        pos("nbo.tolerance", self.nbo.tolerance)?;
        self.safety.validate()
    }

    /// Checks one fault's values against this run's agents.
    pub fn check_fault(&self, f: &Fault) -> Result<(), FieldError> {
        f.check(&self.agents())
    }
}

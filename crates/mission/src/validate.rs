//! The range checks every section's validation is made of, each error naming its dotted key.

use decswarm_core::error::{short, FieldError};

use crate::scenario::MAX_COORD_M;

pub(crate) fn pos(k: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(k, format!("must be a positive number, found {}", short(v))))
    }
}

/// A number within [lo, hi] (NaN is not).
pub(crate) fn within(k: &str, v: f64, lo: f64, hi: f64) -> Result<(), FieldError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(FieldError::new(k, format!("must lie in [{}, {}], found {}", short(lo), short(hi), short(v))))
    }
}

/// A point with finite coordinates within ±MAX_COORD_M.
pub(crate) fn point(k: &str, p: [f64; 2]) -> Result<(), FieldError> {
    within(&format!("{k}[0]"), p[0], -MAX_COORD_M, MAX_COORD_M)?;
    within(&format!("{k}[1]"), p[1], -MAX_COORD_M, MAX_COORD_M)
}

pub(crate) fn nonneg(k: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(k, format!("must be a number ≥ 0, found {}", short(v))))
    }
}

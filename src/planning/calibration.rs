//! Calibration (design.md, going beyond the thesis, item 5): the SCR a
//! plan reaches as a function of ω (and α, β), measured instead of
//! hand-picked, and the inverse lookup ω(SCR) on its monotone part.
//!
//! This module measures on the points it is given; the standard map
//! (flat density, horizontal direction) and the sampling are chosen by
//! `pipeline::calibrate`. It reads and writes nothing.

use super::{OmegaSource, PlanningConfig, PlanningError, plan_stitches};
use crate::analysis;
use crate::maps::{DirectionMap, FabricSize};
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

/// One measurement: the SCR of a plan at (α, β, ω).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRow {
    pub alpha: f64,
    pub beta: f64,
    pub omega: f64,
    /// null when no stitch is aligned.
    pub scr: Option<f64>,
    pub aligned: usize,
    pub unaligned: usize,
}

/// Measure SCR for every (α, β) pair and every ω, planning `points` with
/// `base` otherwise unchanged. Rows come out grouped by (α, β), ω rising.
pub fn scr_rows(
    points: &[[f64; 2]],
    fabric: &FabricSize,
    direction: &DirectionMap,
    base: &PlanningConfig,
    alpha_beta: &[(f64, f64)],
    omegas: &[f64],
    cancel: &AtomicBool,
) -> Result<Vec<CalibrationRow>, PlanningError> {
    let mut rows = Vec::with_capacity(alpha_beta.len() * omegas.len());
    for &(alpha, beta) in alpha_beta {
        for &omega in omegas {
            let cfg = PlanningConfig {
                alpha,
                beta,
                omega: OmegaSource::Global(omega),
                ..base.clone()
            };
            let plan = plan_stitches(points, fabric, Some(direction), &cfg, cancel)?;
            let st: Vec<[usize; 2]> = plan
                .edges
                .iter()
                .filter(|e| e.kind == super::EdgeKind::Stitch)
                .map(|e| [e.from, e.to])
                .collect();
            let c = analysis::scr(points, &st, &plan.axis);
            rows.push(CalibrationRow {
                alpha,
                beta,
                omega,
                scr: c.scr,
                aligned: c.aligned,
                unaligned: c.unaligned,
            });
        }
    }
    Ok(rows)
}

/// ω for a target SCR from rows of one (α, β) sorted by ω: linear
/// interpolation on the monotone (rising) part, i.e. the rows up to the
/// first fall below the running maximum. None when the target lies outside
/// the monotone part's range.
pub fn omega_for_scr(rows: &[CalibrationRow], target: f64) -> Option<f64> {
    let mut mono: Vec<(f64, f64)> = Vec::new();
    for r in rows {
        let s = r.scr?;
        if let Some(&(_, last)) = mono.last()
            && s < last
        {
            break;
        }
        mono.push((r.omega, s));
    }
    let (first, last) = (*mono.first()?, *mono.last()?);
    if target < first.1 || target > last.1 {
        return None;
    }
    for w in mono.windows(2) {
        let ((w0, s0), (w1, s1)) = (w[0], w[1]);
        if target >= s0 && target <= s1 {
            return Some(if s1 > s0 {
                w0 + (target - s0) / (s1 - s0) * (w1 - w0)
            } else {
                w0
            });
        }
    }
    Some(first.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(omega: f64, scr: f64) -> CalibrationRow {
        CalibrationRow {
            alpha: 2.0,
            beta: 1.5,
            omega,
            scr: Some(scr),
            aligned: 0,
            unaligned: 0,
        }
    }

    #[test]
    fn inverse_lookup_interpolates_on_the_rising_part() {
        let rows = [row(0.0, 0.1), row(0.5, 0.5), row(1.0, 0.9), row(1.5, 0.8)];
        assert!((omega_for_scr(&rows, 0.3).unwrap() - 0.25).abs() < 1e-12);
        assert!((omega_for_scr(&rows, 0.7).unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(omega_for_scr(&rows, 0.05), None);
        assert_eq!(omega_for_scr(&rows, 0.95), None);
    }
}

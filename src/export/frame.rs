//! The one place where library millimetres become machine units.
//!
//! The library frame is millimetres, origin at the fabric's top-left corner,
//! y down. Every machine format here works in integer 0.1 mm units about the
//! hoop centre; this module uses DST's orientation (+y up) as the common
//! machine frame, and each writer flips y itself if its format is y-down.
//! Positions are rounded absolutely and moves are differences of rounded
//! positions, so rounding error never accumulates along a path.
//!
//! It is NOT a writer: it knows no record layouts, only coordinates, and the
//! equal-step splitting of long moves that every record format shares.

use crate::needle::{NeedleEvent, NeedleKind};
use serde::{Deserialize, Serialize};

/// Machine units per millimetre (all formats here use 0.1 mm).
pub const UNITS_PER_MM: f64 = 10.0;

/// Largest absolute machine coordinate any writer accepts (3 m from the hoop
/// centre), whatever the hoop: beyond it header fields of several formats
/// overflow. Far larger than any real hoop.
pub const MAX_ABS_UNITS: i32 = 30_000;

/// Where the design goes in the hoop: which library point becomes the hoop
/// centre (the machine origin, where the needle starts).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Placement {
    /// The centre of the design's bounding box (all event positions) goes to
    /// the hoop centre: the smallest hoop that can hold the design.
    #[default]
    CentreDesign,
    /// The centre of the fabric rectangle (library frame `0..width` ×
    /// `0..height` mm) goes to the hoop centre, so the stitches keep their
    /// registration with the maps the plan was made from.
    CentreFabric { width_mm: f64, height_mm: f64 },
    /// The library point (x_mm, y_mm) goes to the hoop centre.
    Origin { x_mm: f64, y_mm: f64 },
}

/// The mapping library mm → machine units for one export.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MachineFrame {
    /// Library x (mm) of the machine origin (hoop centre).
    pub origin_x_mm: f64,
    /// Library y (mm) of the machine origin (hoop centre).
    pub origin_y_mm: f64,
}

impl MachineFrame {
    /// Resolve a placement for an event list (events must be finite).
    pub fn for_events(placement: Placement, events: &[NeedleEvent]) -> MachineFrame {
        let bounds = events.iter().fold(None, |b: Option<[f64; 4]>, e| {
            Some(match b {
                None => [e.x, e.y, e.x, e.y],
                Some([x0, y0, x1, y1]) => [x0.min(e.x), y0.min(e.y), x1.max(e.x), y1.max(e.y)],
            })
        });
        MachineFrame::for_bounds(placement, bounds)
    }

    /// Resolve a placement for a design with these bounds (min x, min y,
    /// max x, max y; `None` for an empty design).
    pub fn for_bounds(placement: Placement, bounds: Option<[f64; 4]>) -> MachineFrame {
        match placement {
            Placement::CentreDesign => match bounds {
                None => MachineFrame {
                    origin_x_mm: 0.0,
                    origin_y_mm: 0.0,
                },
                Some([x0, y0, x1, y1]) => MachineFrame {
                    origin_x_mm: 0.5 * (x0 + x1),
                    origin_y_mm: 0.5 * (y0 + y1),
                },
            },
            Placement::CentreFabric {
                width_mm,
                height_mm,
            } => MachineFrame {
                origin_x_mm: 0.5 * width_mm,
                origin_y_mm: 0.5 * height_mm,
            },
            Placement::Origin { x_mm, y_mm } => MachineFrame {
                origin_x_mm: x_mm,
                origin_y_mm: y_mm,
            },
        }
    }

    /// Library mm → machine units (0.1 mm, +y up), rounded to the nearest unit.
    #[inline]
    pub fn to_machine_f64(&self, x: f64, y: f64) -> (f64, f64) {
        (
            round_half_away((x - self.origin_x_mm) * UNITS_PER_MM),
            round_half_away(-(y - self.origin_y_mm) * UNITS_PER_MM),
        )
    }

    /// Machine units (+y up) → library mm.
    pub fn to_library(&self, x: i32, y: i32) -> (f64, f64) {
        (
            self.origin_x_mm + x as f64 / UNITS_PER_MM,
            self.origin_y_mm - y as f64 / UNITS_PER_MM,
        )
    }
}

/// One needle event in machine units: DST orientation (+y up), 0.1 mm,
/// absolute position about the hoop centre.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MachineEvent {
    pub kind: NeedleKind,
    pub x: i32,
    pub y: i32,
}

/// `f64::round` (half away from zero) without the libm call that baseline
/// x86-64 makes of it: a million positions are rounded per file.
#[inline]
fn round_half_away(x: f64) -> f64 {
    // From 2⁵² on every f64 is an integer (and NaN/∞ pass through).
    if x.is_nan() || x.abs() >= 4_503_599_627_370_496.0 {
        return x;
    }
    let t = x as i64 as f64; // exact truncation in this range
    let d = x - t; // exact: both are within one unit of each other
    // Branch-free: the fractions of a stitch path are random, so a branch
    // here mispredicts half the time. copysign keeps −0.3 → −0 as std.
    (t + (f64::from(u8::from(d >= 0.5)) - f64::from(u8::from(d <= -0.5)))).copysign(x)
}

/// Intermediate and final points of a move from `from` to `to` in equal
/// steps of at most `max` units per axis: n = ceil(max(|dx|, |dy|) / max)
/// steps, step i ending at the absolutely rounded from + d·i/n, so the
/// last point is exactly `to`. Calls `f` once per step (none for a null move).
pub fn split_move(from: (i32, i32), to: (i32, i32), max: i32, mut f: impl FnMut(i32, i32)) {
    let dx = to.0 as i64 - from.0 as i64;
    let dy = to.1 as i64 - from.1 as i64;
    let span = dx.abs().max(dy.abs());
    if span == 0 {
        return;
    }
    if span <= max as i64 {
        // One step: d·1/1 is d, so skip the two divisions per axis (this
        // is nearly every stitch of a real path).
        f(to.0, to.1);
        return;
    }
    let n = (span + max as i64 - 1) / max as i64;
    for i in 1..=n {
        // Integer rounding of d·i/n (half away from zero), exact for any size.
        let sx = from.0 as i64 + div_round(dx * i, n);
        let sy = from.1 as i64 + div_round(dy * i, n);
        f(sx as i32, sy as i32);
    }
}

/// Number of steps [`split_move`] makes.
pub fn split_count(from: (i32, i32), to: (i32, i32), max: i32) -> usize {
    let span = (to.0 as i64 - from.0 as i64)
        .abs()
        .max((to.1 as i64 - from.1 as i64).abs());
    ((span + max as i64 - 1) / max as i64) as usize
}

fn div_round(a: i64, n: i64) -> i64 {
    // n > 0. Round half away from zero, like f64::round.
    if a >= 0 {
        (2 * a + n) / (2 * n)
    } else {
        -((-2 * a + n) / (2 * n))
    }
}

/// One record-level step of a needle path, in machine units, for formats
/// with a per-record displacement limit. Marks (trim, colour change) carry
/// no move: the travel after them follows as jumps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Step {
    Stitch(i32, i32),
    Jump(i32, i32),
    /// Cut the thread here (the travel follows as jumps).
    Trim {
        at: (i32, i32),
    },
    /// Stop for a colour change here (the travel follows as jumps).
    ColorChange,
}

/// Break a path into steps of at most `max` units per axis. The first
/// stitch, and the first after a trim, is reached by jumps and made by a
/// null stitch. Any other stitch that needs several records is carried by
/// jumps and sewn by the last step
/// (the thread lies from the last penetration to the stitch, as one
/// stitch), unless that takes `trim_jumps` jumps or more while sewing,
/// which machines would read as a trim: then it is sewn in equal parts.
/// A null jump writes nothing.
pub(crate) fn for_each_step(
    events: &[MachineEvent],
    max: i32,
    trim_jumps: usize,
    mut f: impl FnMut(Step),
) {
    let mut cur = (0i32, 0i32);
    // Start and after a trim no thread is anchored: the needle is carried
    // all the way by jumps and penetrates with a null stitch, so nothing is
    // sewn from the hoop centre or from the cut (pyembroidery #61).
    let mut cut = true;
    // Thread runs from a penetration (not just after a cut or colour change).
    let mut sewing = false;
    for e in events {
        let to = (e.x, e.y);
        match e.kind {
            NeedleKind::Stitch => {
                let n = if (to.0 - cur.0).abs() <= max && (to.1 - cur.1).abs() <= max {
                    // The common case: one record, no division.
                    usize::from(to != cur)
                } else {
                    split_count(cur, to, max)
                };
                let mut prev = cur;
                if cut {
                    split_move(cur, to, max, |x, y| {
                        f(Step::Jump(x - prev.0, y - prev.1));
                        prev = (x, y);
                    });
                    f(Step::Stitch(0, 0));
                } else if n == 0 {
                    f(Step::Stitch(0, 0));
                } else if !sewing || n - 1 < trim_jumps {
                    let mut k = 0;
                    split_move(cur, to, max, |x, y| {
                        k += 1;
                        let (dx, dy) = (x - prev.0, y - prev.1);
                        f(if k == n {
                            Step::Stitch(dx, dy)
                        } else {
                            Step::Jump(dx, dy)
                        });
                        prev = (x, y);
                    });
                } else {
                    split_move(cur, to, max, |x, y| {
                        f(Step::Stitch(x - prev.0, y - prev.1));
                        prev = (x, y);
                    });
                }
                sewing = true;
                cut = false;
            }
            NeedleKind::Jump | NeedleKind::Trim | NeedleKind::ColorChange => {
                match e.kind {
                    NeedleKind::Trim => {
                        f(Step::Trim { at: cur });
                        sewing = false;
                        cut = true;
                    }
                    NeedleKind::ColorChange => {
                        f(Step::ColorChange);
                        sewing = false;
                    }
                    _ => {}
                }
                let mut prev = cur;
                split_move(cur, to, max, |x, y| {
                    f(Step::Jump(x - prev.0, y - prev.1));
                    prev = (x, y);
                });
            }
        }
        cur = to;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_to_machine_flips_y_and_scales() {
        let f = MachineFrame {
            origin_x_mm: 50.0,
            origin_y_mm: 50.0,
        };
        // 1 mm right of and 2 mm above the centre (y down in the library).
        assert_eq!(f.to_machine_f64(51.0, 48.0), (10.0, 20.0));
        assert_eq!(f.to_library(10, 20), (51.0, 48.0));
    }

    #[test]
    fn rounding_matches_std_round_half_away_from_zero() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let edges = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            4_503_599_627_370_495.5,
            4_503_599_627_370_497.0,
            -9.0e18,
            1.0e300,
            f64::INFINITY,
        ];
        for x in edges {
            assert_eq!(round_half_away(x).to_bits(), x.round().to_bits(), "{x}");
        }
        assert!(round_half_away(f64::NAN).is_nan());
        for _ in 0..100_000 {
            let x: f64 = rng.random_range(-5000.0..5000.0);
            let h = (x * 2.0).round() / 2.0; // exact halves too
            for v in [x, h] {
                assert_eq!(round_half_away(v).to_bits(), v.round().to_bits(), "{v}");
            }
        }
    }

    #[test]
    fn placements_resolve_to_the_expected_origin() {
        let ev = [
            NeedleEvent::stitch(10.0, 20.0),
            NeedleEvent::stitch(30.0, 60.0),
        ];
        let f = MachineFrame::for_events(Placement::CentreDesign, &ev);
        assert_eq!((f.origin_x_mm, f.origin_y_mm), (20.0, 40.0));
        let f = MachineFrame::for_events(
            Placement::CentreFabric {
                width_mm: 100.0,
                height_mm: 80.0,
            },
            &ev,
        );
        assert_eq!((f.origin_x_mm, f.origin_y_mm), (50.0, 40.0));
    }

    #[test]
    fn split_moves_are_equal_and_end_exactly() {
        // pyembroidery's 25 mm jump: 83, 84, 83 (notes §1.5).
        let mut pts = vec![];
        split_move((0, 0), (0, -250), 121, |x, y| pts.push((x, y)));
        assert_eq!(pts, vec![(0, -83), (0, -167), (0, -250)]);
        let mut pts = vec![];
        split_move((0, 0), (300, 0), 121, |x, y| pts.push((x, y)));
        assert_eq!(pts, vec![(100, 0), (200, 0), (300, 0)]);
        let mut n = 0;
        split_move((5, 5), (5, 5), 121, |_, _| n += 1);
        assert_eq!(n, 0);
        assert_eq!(split_count((0, 0), (121, -121), 121), 1);
        assert_eq!(split_count((0, 0), (122, 0), 121), 2);
    }

    #[test]
    fn split_steps_never_exceed_the_limit() {
        for d in [
            1, 120, 121, 122, 242, 243, 363, 364, 1000, 12345, -999, -243,
        ] {
            for max in [121, 127, 2047] {
                let mut prev = (0, 0);
                let mut steps = 0;
                split_move((0, 0), (d, -d / 3), max, |x, y| {
                    assert!((x - prev.0).abs() <= max && (y - prev.1).abs() <= max);
                    prev = (x, y);
                    steps += 1;
                });
                assert_eq!(prev, (d, -d / 3));
                let need = (d.abs() + max - 1) / max;
                assert_eq!(steps, need, "d={d} max={max}");
            }
        }
    }
}

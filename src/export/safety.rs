//! The machine-safety report of a needle path: what a machine operator
//! checks before running a file, computed on the positions the machine will
//! actually sew (rounded machine units, after placement in the hoop).
//!
//! It is NOT a fixer: it measures and lists violations of
//! [`MachineLimits`]; refusing or overriding is `export`'s decision.

use super::frame::{MachineEvent, UNITS_PER_MM, split_count};
use crate::needle::{MachineLimits, NeedleKind};
use rayon::prelude::*;
use serde::Serialize;

/// Statistics and limit violations of one needle path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SafetyReport {
    /// Stitch events (needle penetrations).
    pub stitches: usize,
    /// Jump events (travel without cutting).
    pub jumps: usize,
    /// Trim events.
    pub trims: usize,
    /// Colour changes.
    pub color_changes: usize,
    /// Stitches (a stitch following a stitch) shorter than `min_stitch_mm`.
    pub short_stitches: usize,
    /// Shortest stitch in mm, if there is any stitch following a stitch.
    pub shortest_stitch_mm: Option<f64>,
    /// Longest stitch in mm (0 when there is none).
    pub longest_stitch_mm: f64,
    /// Longest single jump event in mm.
    pub longest_jump_mm: f64,
    /// Runs of jumps after stitching long enough that DST machines read
    /// them as a trim (`trim_jumps` records or more).
    pub jump_runs_read_as_trims: usize,
    /// Most penetrations within `hole_radius_mm` of one stitch.
    pub max_penetrations: u32,
    /// Where that happens, machine mm about the hoop centre (+y up).
    pub max_penetrations_at_mm: Option<(f64, f64)>,
    /// Bounding box of every event, machine mm about the hoop centre (+y
    /// up): min x, min y, max x, max y. Zero for an empty path.
    pub bounds_mm: [f64; 4],
    /// Design width and height in mm.
    pub design_size_mm: (f64, f64),
    /// Hoop width and height in mm.
    pub hoop_mm: (f64, f64),
    /// Whether every event lies inside the hoop.
    pub fits_hoop: bool,
    /// Every broken limit.
    pub violations: Vec<Violation>,
}

/// One broken machine limit; the message names the limit and the value.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Violation {
    #[error(
        "max_stitch_mm: stitch at event {index} is {length_mm:.2} mm long, the limit is {limit_mm} mm"
    )]
    StitchTooLong {
        index: usize,
        length_mm: f64,
        limit_mm: f64,
    },
    #[error(
        "min_stitch_mm: {count} stitches are shorter than {limit_mm} mm (the first at event {first_index}, shortest {shortest_mm:.2} mm)"
    )]
    StitchTooShort {
        count: usize,
        first_index: usize,
        shortest_mm: f64,
        limit_mm: f64,
    },
    #[error(
        "max_penetrations: {count} penetrations within {radius_mm} mm of ({x_mm:.1}, {y_mm:.1}) mm, the limit is {limit}"
    )]
    TooManyPenetrations {
        count: u32,
        limit: u32,
        radius_mm: f64,
        x_mm: f64,
        y_mm: f64,
    },
    #[error(
        "{field}: the design spans {min_mm:.1}..{max_mm:.1} mm about the hoop centre, outside the hoop's ±{half_mm} mm"
    )]
    OutsideHoop {
        field: &'static str,
        min_mm: f64,
        max_mm: f64,
        half_mm: f64,
    },
}

/// DST's per-record displacement limit, used to count jump records.
const DST_MAX: i32 = 121;

/// The report of machine events (a file read back, or a design placed in
/// the hoop): `trim_jumps` is the jump-run length a machine reads as a
/// trim. Lengths are the machine's, on the rounded positions: the walk
/// plans inside the limits by the grid's rounding so that its files keep
/// them, and a file that does not keep them is what the machine would sew.
pub fn report(events: &[MachineEvent], limits: &MachineLimits, trim_jumps: usize) -> SafetyReport {
    // The hole count is the costly half and independent of the rest.
    let (mut r, (count, at)) = rayon::join(
        || scan(events, limits, trim_jumps),
        || max_penetrations(events, limits.hole_radius_mm),
    );
    r.max_penetrations = count;
    r.max_penetrations_at_mm = at.map(|(x, y)| (x as f64 / UNITS_PER_MM, y as f64 / UNITS_PER_MM));
    if count > limits.max_penetrations {
        let (x_mm, y_mm) = r.max_penetrations_at_mm.unwrap_or((0.0, 0.0));
        r.violations.push(Violation::TooManyPenetrations {
            count,
            limit: limits.max_penetrations,
            radius_mm: limits.hole_radius_mm,
            x_mm,
            y_mm,
        });
    }
    if !events.is_empty() {
        judge_hoop(&mut r, limits);
    }
    r
}

/// Widen a report's bounds to `travel` (min x, min y, max x, max y,
/// machine units: every position the frame is driven to, as
/// `DstDesign::travel_bounds` reads them off a file) and judge the hoop on
/// them: a frame driven out of the hoop between two events does not fit,
/// whatever the events say.
pub fn include_travel(r: &mut SafetyReport, travel: [i32; 4], limits: &MachineLimits) {
    let u = UNITS_PER_MM;
    let t = travel.map(|v| v as f64 / u);
    let had_events = r.stitches + r.jumps + r.trims + r.color_changes > 0;
    let [x0, y0, x1, y1] = if had_events {
        let b = r.bounds_mm;
        [
            b[0].min(t[0]),
            b[1].min(t[1]),
            b[2].max(t[2]),
            b[3].max(t[3]),
        ]
    } else {
        t
    };
    r.bounds_mm = [x0, y0, x1, y1];
    r.design_size_mm = (x1 - x0, y1 - y0);
    judge_hoop(r, limits);
}

/// `fits_hoop` and the hoop violations of a report's bounds (replacing
/// any earlier verdict).
fn judge_hoop(r: &mut SafetyReport, limits: &MachineLimits) {
    r.violations
        .retain(|v| !matches!(v, Violation::OutsideHoop { .. }));
    r.fits_hoop = true;
    let [bx0, by0, bx1, by1] = r.bounds_mm;
    let (hw, hh) = (0.5 * limits.hoop_width_mm, 0.5 * limits.hoop_height_mm);
    // A small tolerance: rounding to 0.1 mm must not push a design that was
    // planned edge to edge out of the hoop.
    let eps = 0.5 / UNITS_PER_MM;
    if bx0 < -hw - eps || bx1 > hw + eps {
        r.fits_hoop = false;
        r.violations.push(Violation::OutsideHoop {
            field: "hoop_width_mm",
            min_mm: bx0,
            max_mm: bx1,
            half_mm: hw,
        });
    }
    if by0 < -hh - eps || by1 > hh + eps {
        r.fits_hoop = false;
        r.violations.push(Violation::OutsideHoop {
            field: "hoop_height_mm",
            min_mm: by0,
            max_mm: by1,
            half_mm: hh,
        });
    }
}

/// Counts, lengths, bounds and the length violations: everything but the
/// hole count.
fn scan(events: &[MachineEvent], limits: &MachineLimits, trim_jumps: usize) -> SafetyReport {
    let mut longest_checked = 0.0f64;
    let mut r = SafetyReport {
        stitches: 0,
        jumps: 0,
        trims: 0,
        color_changes: 0,
        short_stitches: 0,
        shortest_stitch_mm: None,
        longest_stitch_mm: 0.0,
        longest_jump_mm: 0.0,
        jump_runs_read_as_trims: 0,
        max_penetrations: 0,
        max_penetrations_at_mm: None,
        bounds_mm: [0.0; 4],
        design_size_mm: (0.0, 0.0),
        hoop_mm: (limits.hoop_width_mm, limits.hoop_height_mm),
        fits_hoop: true,
        violations: Vec::new(),
    };
    let mut first_short = None;
    let mut longest_index = 0;
    let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    let mut prev: (i32, i32) = (0, 0);
    // Where the thread leaves the fabric: the last penetration, while no
    // trim (or colour change, or jump run a machine reads as a trim) has
    // cut it. A stitch after jumps lies from there (a format that splits a
    // long stitch writes jumps, then the stitch), not from the jumps' end.
    let mut thread: Option<(i32, i32)> = None;
    let mut stitched = false;
    let mut run_records = 0usize;
    for (i, e) in events.iter().enumerate() {
        x0 = x0.min(e.x);
        y0 = y0.min(e.y);
        x1 = x1.max(e.x);
        y1 = y1.max(e.y);
        // Integer units: the sum of squares is exact, so sqrt is hypot
        // (and far cheaper than libm's).
        let (dx, dy) = (e.x as f64 - prev.0 as f64, e.y as f64 - prev.1 as f64);
        let len_mm = (dx * dx + dy * dy).sqrt() / UNITS_PER_MM;
        if e.kind != NeedleKind::Jump && close_run(&mut r, &mut run_records, stitched, trim_jumps) {
            thread = None;
        }
        match e.kind {
            NeedleKind::Stitch => {
                r.stitches += 1;
                if let Some(t) = thread {
                    let (dx, dy) = (e.x as f64 - t.0 as f64, e.y as f64 - t.1 as f64);
                    let len_mm = (dx * dx + dy * dy).sqrt() / UNITS_PER_MM;
                    r.longest_stitch_mm = r.longest_stitch_mm.max(len_mm);
                    r.shortest_stitch_mm =
                        Some(r.shortest_stitch_mm.map_or(len_mm, |s: f64| s.min(len_mm)));
                    if len_mm > longest_checked {
                        longest_checked = len_mm;
                        longest_index = i;
                    }
                    // 1e-9 mm: a stitch of exactly the minimum in units.
                    if len_mm < limits.min_stitch_mm - 1e-9 {
                        r.short_stitches += 1;
                        first_short.get_or_insert(i);
                    }
                }
                thread = Some((e.x, e.y));
                stitched = true;
            }
            NeedleKind::Jump => {
                r.jumps += 1;
                r.longest_jump_mm = r.longest_jump_mm.max(len_mm);
                run_records += split_count(prev, (e.x, e.y), DST_MAX);
            }
            NeedleKind::Trim => {
                r.trims += 1;
                stitched = false;
                thread = None;
            }
            NeedleKind::ColorChange => {
                r.color_changes += 1;
                stitched = false;
                thread = None;
            }
        }
        prev = (e.x, e.y);
    }
    close_run(&mut r, &mut run_records, stitched, trim_jumps);

    if !events.is_empty() {
        let u = UNITS_PER_MM;
        r.bounds_mm = [x0 as f64 / u, y0 as f64 / u, x1 as f64 / u, y1 as f64 / u];
        r.design_size_mm = ((x1 as f64 - x0 as f64) / u, (y1 as f64 - y0 as f64) / u);
    }
    if longest_checked > limits.max_stitch_mm + 1e-9 {
        r.violations.push(Violation::StitchTooLong {
            index: longest_index,
            length_mm: longest_checked,
            limit_mm: limits.max_stitch_mm,
        });
    }
    if let Some(first_index) = first_short {
        r.violations.push(Violation::StitchTooShort {
            count: r.short_stitches,
            first_index,
            shortest_mm: r.shortest_stitch_mm.unwrap_or(0.0),
            limit_mm: limits.min_stitch_mm,
        });
    }
    r
}

/// Ends a run of jump records; whether a machine reads it as a trim.
fn close_run(
    r: &mut SafetyReport,
    run_records: &mut usize,
    stitched: bool,
    trim_jumps: usize,
) -> bool {
    let trims = stitched && *run_records > 0 && *run_records >= trim_jumps;
    if trims {
        r.jump_runs_read_as_trims += 1;
    }
    *run_records = 0;
    trims
}

/// Most stitch positions within `radius_mm` of one stitch position
/// (itself included), and that position. Ties go to the position first in
/// (cell, position) order, cells of the radius, whichever method counts.
///
/// Positions are integer machine units, so where the stitches are dense
/// enough (a stitch per 16 cells of their bounding box or more: any fill)
/// the count is exact integer geometry on a grid: per-row prefix sums of
/// the penetrations, then every occupied cell's disc count from one pass of
/// shifted differences per disc row (2⌊r⌋ + 1 rows): linear in the box's
/// area, no sort, a million stitches in a few milliseconds. Sparser paths
/// take [`max_penetrations_sweep`].
fn max_penetrations(events: &[MachineEvent], radius_mm: f64) -> (u32, Option<(i32, i32)>) {
    let r = radius_mm * UNITS_PER_MM;
    let mut stitches = events.iter().filter(|e| e.kind == NeedleKind::Stitch);
    let Some(first) = stitches.next() else {
        return (0, None);
    };
    let (mut x0, mut y0, mut x1, mut y1) = (first.x, first.y, first.x, first.y);
    let mut n = 1usize;
    for e in stitches {
        x0 = x0.min(e.x);
        y0 = y0.min(e.y);
        x1 = x1.max(e.x);
        y1 = y1.max(e.y);
        n += 1;
    }
    let reach = r.floor() as i64;
    let width = (x1 as i64 - x0 as i64) + 1 + 2 * reach;
    let height = (y1 as i64 - y0 as i64) + 1 + 2 * reach;
    // The dense count costs the box's area: worth it from a stitch per 16
    // cells on (a hoop-sized fill); sparser paths take the sorted sweep.
    let cap = 16 * n as i64;
    if (width + 1).saturating_mul(height) > cap {
        return max_penetrations_sweep(events, radius_mm);
    }
    max_penetrations_dense(events, radius_mm, [x0, y0, x1, y1])
}

/// [`max_penetrations`] on a dense grid over `bounds` (min x, min y, max x,
/// max y of the stitches).
fn max_penetrations_dense(
    events: &[MachineEvent],
    radius_mm: f64,
    [x0, y0, x1, y1]: [i32; 4],
) -> (u32, Option<(i32, i32)>) {
    let r = radius_mm * UNITS_PER_MM;
    let r2 = r * r;
    let reach = r.floor() as i64;
    let width = (x1 as i64 - x0 as i64) + 1 + 2 * reach;
    let height = (y1 as i64 - y0 as i64) + 1 + 2 * reach;
    let stride = (width + 1) as usize;
    // prefix[row * stride + c] = penetrations in columns < c of that row.
    let mut prefix = vec![0u32; stride * height as usize];
    for e in events.iter().filter(|e| e.kind == NeedleKind::Stitch) {
        let c = (e.x as i64 - x0 as i64 + reach) as usize;
        let rw = (e.y as i64 - y0 as i64 + reach) as usize;
        prefix[rw * stride + c + 1] += 1;
    }
    prefix.par_chunks_exact_mut(stride).for_each(|line| {
        for c in 1..stride {
            line[c] += line[c - 1];
        }
    });
    // Half-width of the disc on each row offset: the largest w with
    // w² + dy² ≤ r², exactly the all-pairs test on integer offsets.
    let half: Vec<usize> = (0..=reach)
        .map(|dy| {
            let mut w = 0i64;
            while ((w + 1) * (w + 1) + dy * dy) as f64 <= r2 {
                w += 1;
            }
            w as usize
        })
        .collect();
    let cell = r.max(1.0);
    let order = |p: (i32, i32)| {
        (
            (p.0 as f64 / cell).floor() as i64,
            (p.1 as f64 / cell).floor() as i64,
            p,
        )
    };
    // Every occupied cell's disc count, row by row: per output row, one
    // pass of shifted differences over each of the disc's rows (contiguous,
    // vectorisable), so the cost is the box's area times the disc's rows,
    // independent of how the stitches are ordered. Rows in parallel, each
    // keeping its best, merged with the one total order (count, then
    // position), so the answer does not depend on the split.
    let better = |a: (u32, Option<(i32, i32)>), b: (u32, Option<(i32, i32)>)| match (a.1, b.1) {
        (_, None) => a,
        (None, _) => b,
        (Some(p), Some(q)) => {
            if b.0 > a.0 || (b.0 == a.0 && order(q) < order(p)) {
                b
            } else {
                a
            }
        }
    };
    let cols = (x1 as i64 - x0 as i64 + 1) as usize;
    let rows = (y1 as i64 - y0 as i64 + 1) as usize;
    let reach = reach as usize;
    (0..rows)
        .into_par_iter()
        .fold(
            || (vec![0u32; cols], (0u32, None::<(i32, i32)>)),
            |(mut acc, best), k| {
                let rw = k + reach;
                let here = &prefix[rw * stride..(rw + 1) * stride];
                if here[stride - 1] == 0 {
                    return (acc, best); // no stitch on this row
                }
                acc.fill(0);
                for (dy, &w) in half.iter().enumerate() {
                    let mut add = |line: &[u32]| {
                        let hi = &line[reach + w + 1..reach + w + 1 + cols];
                        let lo = &line[reach - w..reach - w + cols];
                        for ((a, h), l) in acc.iter_mut().zip(hi).zip(lo) {
                            *a += h - l;
                        }
                    };
                    add(&prefix[(rw + dy) * stride..(rw + dy + 1) * stride]);
                    if dy > 0 {
                        add(&prefix[(rw - dy) * stride..(rw - dy + 1) * stride]);
                    }
                }
                let mut best = best;
                for (j, &count) in acc.iter().enumerate() {
                    let c = j + reach;
                    if here[c + 1] != here[c] {
                        let p = (x0 + j as i32, y0 + k as i32);
                        best = better(best, (count, Some(p)));
                    }
                }
                (acc, best)
            },
        )
        .map(|(_, best)| best)
        .reduce(|| (0, None), better)
}

/// [`max_penetrations`] for any spread of positions: grid hashing with cells
/// of the radius, each point compared with the 3 × 3 cells around it.
/// Equal positions are merged first (a hole sewn n times is one entry of
/// weight n); the entries are sorted by cell, so for each of the three
/// neighbouring columns the cells (row − 1 ..= row + 1) form one contiguous
/// run whose bounds only move forward as the sweep advances: linear apart
/// from the sort.
fn max_penetrations_sweep(events: &[MachineEvent], radius_mm: f64) -> (u32, Option<(i32, i32)>) {
    let r = radius_mm * UNITS_PER_MM;
    let r2 = r * r;
    let cell = r.max(1.0);
    let key = |p: (i32, i32)| {
        (
            (p.0 as f64 / cell).floor() as i64,
            (p.1 as f64 / cell).floor() as i64,
        )
    };
    let mut sorted: Vec<((i64, i64), (i32, i32))> = events
        .iter()
        .filter(|e| e.kind == NeedleKind::Stitch)
        .map(|e| (key((e.x, e.y)), (e.x, e.y)))
        .collect();
    if sorted.is_empty() {
        return (0, None);
    }
    sorted.sort_unstable();
    // (cell, position, stitches at that position)
    type Hole = ((i64, i64), (i32, i32), u32);
    let mut holes: Vec<Hole> = Vec::with_capacity(sorted.len());
    for (k, p) in sorted {
        match holes.last_mut() {
            Some(last) if last.1 == p => last.2 += 1,
            _ => holes.push((k, p, 1)),
        }
    }
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    let mut best = (0u32, None);
    for &((kx, ky), p, _) in &holes {
        let mut count = 0u32;
        for (d, dx) in (-1i64..=1).enumerate() {
            let first = (kx + dx, ky - 1);
            let last = (kx + dx, ky + 1);
            while lo[d] < holes.len() && holes[lo[d]].0 < first {
                lo[d] += 1;
            }
            hi[d] = hi[d].max(lo[d]);
            while hi[d] < holes.len() && holes[hi[d]].0 <= last {
                hi[d] += 1;
            }
            for h in &holes[lo[d]..hi[d]] {
                let ddx = h.1.0 as f64 - p.0 as f64;
                let ddy = h.1.1 as f64 - p.1 as f64;
                if ddx * ddx + ddy * ddy <= r2 {
                    count += h.2;
                }
            }
        }
        if count > best.0 {
            best = (count, Some(p));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(kind: NeedleKind, x: i32, y: i32) -> MachineEvent {
        MachineEvent { kind, x, y }
    }

    #[test]
    fn stitch_lengths_counts_and_bounds() {
        use NeedleKind::*;
        let events = [
            ev(Jump, -100, 0),
            ev(Stitch, -100, 0),
            ev(Stitch, -70, 40), // 5 mm
            ev(Stitch, -68, 40), // 0.2 mm: short
            ev(Trim, 100, 100),
            ev(Stitch, 130, 100), // after a trim: not a stitch length
            ev(ColorChange, 130, 100),
        ];
        let r = report(&events, &MachineLimits::default(), 3);
        assert_eq!(
            (r.stitches, r.jumps, r.trims, r.color_changes),
            (4, 1, 1, 1)
        );
        assert!((r.longest_stitch_mm - 5.0).abs() < 1e-12);
        assert_eq!(r.shortest_stitch_mm, Some(0.2));
        assert_eq!(r.short_stitches, 1);
        assert_eq!(r.bounds_mm, [-10.0, 0.0, 13.0, 10.0]);
        assert_eq!(r.design_size_mm, (23.0, 10.0));
        assert!(r.fits_hoop);
        assert_eq!(r.violations.len(), 1);
        assert!(
            r.violations[0]
                .to_string()
                .starts_with("min_stitch_mm: 1 stitches")
        );
    }

    #[test]
    fn hoop_and_long_stitch_violations_name_their_limit() {
        use NeedleKind::*;
        let events = [ev(Stitch, 0, 0), ev(Stitch, 130, 0), ev(Stitch, 130, -600)];
        let r = report(&events, &MachineLimits::default(), 3);
        assert!(!r.fits_hoop);
        let text: Vec<String> = r.violations.iter().map(|v| v.to_string()).collect();
        assert!(
            text[0].starts_with("max_stitch_mm: stitch at event 2 is 60.00 mm"),
            "{text:?}"
        );
        assert!(
            text.iter().any(|t| t.starts_with("hoop_height_mm:")),
            "{text:?}"
        );
        assert!(
            !text.iter().any(|t| t.starts_with("hoop_width_mm:")),
            "{text:?}"
        );
    }

    #[test]
    fn penetration_sweep_matches_all_pairs_on_random_clusters() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for trial in 0..40 {
            // Clustered points with repeats, negative coordinates included.
            let n = rng.random_range(1..400);
            let spread = rng.random_range(2..60);
            let events: Vec<MachineEvent> = (0..n)
                .map(|_| {
                    ev(
                        NeedleKind::Stitch,
                        rng.random_range(-spread..=spread),
                        rng.random_range(-spread..=spread),
                    )
                })
                .collect();
            let radius_mm = [0.1, 0.25, 0.3, 0.75][trial % 4];
            let r2 = (radius_mm * UNITS_PER_MM).powi(2);
            let brute = events
                .iter()
                .map(|a| {
                    events
                        .iter()
                        .filter(|b| {
                            let (dx, dy) = ((a.x - b.x) as f64, (a.y - b.y) as f64);
                            dx * dx + dy * dy <= r2
                        })
                        .count() as u32
                })
                .max()
                .unwrap();
            let (count, at) = max_penetrations(&events, radius_mm);
            assert_eq!(count, brute, "trial {trial}");
            let at = at.unwrap();
            assert!(events.iter().any(|e| (e.x, e.y) == at));
            // The dense grid and the sorted sweep agree, ties included.
            assert_eq!(
                max_penetrations_sweep(&events, radius_mm),
                (count, Some(at)),
                "trial {trial}"
            );
            let bounds = events.iter().fold(
                [i32::MAX, i32::MAX, i32::MIN, i32::MIN],
                |[a, b, c, d], e| [a.min(e.x), b.min(e.y), c.max(e.x), d.max(e.y)],
            );
            assert_eq!(
                max_penetrations_dense(&events, radius_mm, bounds),
                (count, Some(at)),
                "trial {trial}"
            );
        }
    }

    #[test]
    fn sparse_designs_across_a_huge_box_are_counted_too() {
        use NeedleKind::*;
        // 60 000 units square with five stitches: far too sparse for the
        // dense grid, so the sweep answers; two stitches 0.3 mm apart.
        let events = [
            ev(Stitch, -30_000, -30_000),
            ev(Stitch, 30_000, 30_000),
            ev(Stitch, 30_003, 30_000),
            ev(Stitch, 0, 0),
            ev(Jump, 5, 5),
        ];
        assert_eq!(max_penetrations(&events, 0.3), (2, Some((30_000, 30_000))));
        assert_eq!(max_penetrations(&[ev(Jump, 1, 1)], 0.3), (0, None));
    }

    #[test]
    fn penetrations_count_stitches_in_one_hole() {
        use NeedleKind::*;
        // 9 penetrations at (0, 0) and 9 at (5 mm, 0); one more at 0.3 mm
        // (the radius is inclusive) and one at 0.4 mm from (0, 0).
        let mut events = vec![];
        for _ in 0..9 {
            events.push(ev(Stitch, 0, 0));
            events.push(ev(Stitch, 50, 0));
        }
        events.push(ev(Stitch, 3, 0));
        events.push(ev(Stitch, -4, 0));
        let r = report(&events, &MachineLimits::default(), 3);
        // (0, 0) and (0.3 mm, 0) each see the 9 and each other; (-0.4 mm, 0) does not count.
        assert_eq!(r.max_penetrations, 10);
        assert!(matches!(r.max_penetrations_at_mm, Some((x, 0.0)) if x == 0.0 || x == 0.3));
        assert!(matches!(
            r.violations.last(),
            Some(Violation::TooManyPenetrations {
                count: 10,
                limit: 8,
                ..
            })
        ));
    }

    #[test]
    fn long_jump_runs_after_stitching_are_flagged_as_trims() {
        use NeedleKind::*;
        // 40 mm = 400 units = 4 DST records after stitching: a machine trims.
        let events = [ev(Stitch, 0, 0), ev(Jump, 400, 0), ev(Stitch, 400, 0)];
        assert_eq!(
            report(&events, &MachineLimits::default(), 3).jump_runs_read_as_trims,
            1
        );
        // Two jump events of 2 records each form one run of 4.
        let events = [
            ev(Stitch, 0, 0),
            ev(Jump, 200, 0),
            ev(Jump, 400, 0),
            ev(Stitch, 400, 0),
        ];
        assert_eq!(
            report(&events, &MachineLimits::default(), 3).jump_runs_read_as_trims,
            1
        );
        // Before any stitching there is no thread to cut.
        let events = [ev(Jump, 400, 0), ev(Stitch, 400, 0)];
        assert_eq!(
            report(&events, &MachineLimits::default(), 3).jump_runs_read_as_trims,
            0
        );
        // 20 mm: 2 records, sewn through.
        let events = [ev(Stitch, 0, 0), ev(Jump, 200, 0), ev(Stitch, 200, 0)];
        assert_eq!(
            report(&events, &MachineLimits::default(), 3).jump_runs_read_as_trims,
            0
        );
    }
}

//! Analysis of a plan: stitch count ratio (SCR), needle-path statistics,
//! the reversed map and a preview picture.
//!
//! * SCR = unaligned / aligned stitches, aligned meaning within 45° of the
//!   axis n at the stitch's start (thesis §4.1); stitches starting at an
//!   isotropic point are counted apart, in neither.
//! * Reversed map (thesis end of §3.1.6): per point, the axial mean of its
//!   stitches' directions; its similarity |cos Δ| with n scales the
//!   normal-map colour of n. Pixels take the value of their nearest point.
//! * Statistics of the needle events: counts, thread length, longest and
//!   shortest stitch, most penetrations within the hole radius of one
//!   point, and the longest collinear run (consecutive stitches turning by
//!   at most [`COLLINEAR_TOLERANCE_DEG`]), which design.md asks us to keep short.
//!
//! Works on plain slices so any stage can use it; it plans nothing and
//! reads no files (PNGs come back as bytes).

use crate::maps::{DirectionMap, FabricSize, encode_direction, encode_png};
use crate::needle::{NeedleEvent, NeedleKind};
use crate::planning::spatial::Grid;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Successive stitches whose directions differ by at most this continue a
/// collinear run.
pub const COLLINEAR_TOLERANCE_DEG: f64 = 10.0;

/// Alignment class of a planned stitch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Alignment {
    Aligned,
    Unaligned,
    /// The stitch starts where no direction is preferred.
    Isotropic,
}

impl Alignment {
    /// Compact code used in plan.json: 0 aligned, 1 unaligned, 2 isotropic.
    pub fn code(self) -> u8 {
        match self {
            Alignment::Aligned => 0,
            Alignment::Unaligned => 1,
            Alignment::Isotropic => 2,
        }
    }
    pub fn from_code(c: u8) -> Option<Alignment> {
        match c {
            0 => Some(Alignment::Aligned),
            1 => Some(Alignment::Unaligned),
            2 => Some(Alignment::Isotropic),
            _ => None,
        }
    }
}

/// Alignment of the stitch a→b against the axis at a.
pub fn alignment(a: [f64; 2], b: [f64; 2], axis: Option<[f64; 2]>) -> Alignment {
    match axis {
        None => Alignment::Isotropic,
        Some(n) => {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = (dx * dx + dy * dy).sqrt();
            // cos 45° = 1/√2; exactly 45° counts as aligned.
            if len == 0.0
                || (dx * n[0] + dy * n[1]).abs()
                    >= std::f64::consts::FRAC_1_SQRT_2 * len - 1e-12 * len
            {
                Alignment::Aligned
            } else {
                Alignment::Unaligned
            }
        }
    }
}

/// Stitch count ratio and its counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ScrCounts {
    pub aligned: usize,
    pub unaligned: usize,
    pub isotropic: usize,
    /// unaligned / aligned; None when nothing is aligned.
    pub scr: Option<f64>,
}

/// SCR of stitches given as (start, end) point pairs.
pub fn scr(points: &[[f64; 2]], stitches: &[[usize; 2]], axis: &[Option<[f64; 2]>]) -> ScrCounts {
    let mut c = ScrCounts::default();
    for s in stitches {
        match alignment(points[s[0]], points[s[1]], axis[s[0]]) {
            Alignment::Aligned => c.aligned += 1,
            Alignment::Unaligned => c.unaligned += 1,
            Alignment::Isotropic => c.isotropic += 1,
        }
    }
    c.scr = (c.aligned > 0).then(|| c.unaligned as f64 / c.aligned as f64);
    c
}

/// Statistics of a needle path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct NeedleStats {
    pub stitches: usize,
    pub jumps: usize,
    pub trims: usize,
    pub thread_length_mm: f64,
    pub longest_stitch_mm: f64,
    pub shortest_stitch_mm: f64,
    /// Most penetrations within the hole radius of one penetration.
    pub max_penetrations: usize,
    pub longest_collinear_run_mm: f64,
    pub longest_collinear_run_stitches: usize,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Statistics of `events`; penetrations within `hole_radius_mm` count as one hole.
pub fn needle_stats(events: &[NeedleEvent], hole_radius_mm: f64) -> NeedleStats {
    let mut s = NeedleStats {
        shortest_stitch_mm: f64::INFINITY,
        ..Default::default()
    };
    let cos_tol = COLLINEAR_TOLERANCE_DEG.to_radians().cos();
    // The last penetration while the thread is uncut: a stitch lies from
    // there, after any jumps (as the machine-file safety report measures).
    let mut prev: Option<[f64; 2]> = None;
    let mut run_dir: Option<[f64; 2]> = None;
    let (mut run_mm, mut run_n) = (0.0, 0usize);
    let mut pens: Vec<[f64; 2]> = Vec::new();
    for e in events {
        let p = [e.x, e.y];
        match e.kind {
            NeedleKind::Stitch => {
                s.stitches += 1;
                pens.push(p);
                if let Some(q) = prev {
                    let d = dist(q, p);
                    s.thread_length_mm += d;
                    s.longest_stitch_mm = s.longest_stitch_mm.max(d);
                    s.shortest_stitch_mm = s.shortest_stitch_mm.min(d);
                    if d > 0.0 {
                        let u = [(p[0] - q[0]) / d, (p[1] - q[1]) / d];
                        match run_dir {
                            Some(r) if r[0] * u[0] + r[1] * u[1] >= cos_tol => {
                                run_mm += d;
                                run_n += 1;
                            }
                            _ => {
                                run_mm = d;
                                run_n = 1;
                            }
                        }
                        run_dir = Some(u);
                        if run_mm > s.longest_collinear_run_mm {
                            s.longest_collinear_run_mm = run_mm;
                            s.longest_collinear_run_stitches = run_n;
                        }
                    }
                }
            }
            NeedleKind::Jump => {
                s.jumps += 1;
                run_dir = None;
            }
            NeedleKind::Trim => {
                s.trims += 1;
                run_dir = None;
            }
            NeedleKind::ColorChange => run_dir = None,
        }
        match e.kind {
            NeedleKind::Stitch => prev = Some(p),
            NeedleKind::Jump => {}
            NeedleKind::Trim | NeedleKind::ColorChange => prev = None,
        }
    }
    if !s.shortest_stitch_mm.is_finite() {
        s.shortest_stitch_mm = 0.0;
    }
    s.max_penetrations = max_penetrations(&pens, hole_radius_mm);
    s
}

/// Most penetrations within `r` of one penetration point.
pub fn max_penetrations(pens: &[[f64; 2]], r: f64) -> usize {
    let c = r.max(1e-6);
    let key = |p: [f64; 2]| ((p[0] / c).floor() as i64, (p[1] / c).floor() as i64);
    let mut cells: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
    for (i, &p) in pens.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i as u32);
    }
    let mut best = 0;
    for &p in pens {
        let (kx, ky) = key(p);
        let mut n = 0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                if let Some(v) = cells.get(&(kx + dx, ky + dy)) {
                    n += v
                        .iter()
                        .filter(|&&j| dist(pens[j as usize], p) <= r)
                        .count();
                }
            }
        }
        best = best.max(n);
    }
    best
}

/// What a picture of a plan needs.
pub struct PlanView<'a> {
    pub fabric: FabricSize,
    pub points: &'a [[f64; 2]],
    pub stitches: &'a [[usize; 2]],
    pub classes: &'a [Alignment],
    pub jumps: &'a [[usize; 2]],
    pub boundaries: &'a [Vec<[f64; 2]>],
}

/// Largest side of a rendered picture in pixels.
pub const MAX_PICTURE_PX: u32 = 4096;

fn blend(img: &mut image::RgbImage, x: i64, y: i64, c: [u8; 3], a: f32) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    for (v, &ck) in p.0.iter_mut().zip(&c) {
        *v = (*v as f32 * (1.0 - a) + ck as f32 * a).round() as u8;
    }
}

/// A line by sampling every half pixel; `dash` > 0 draws dashes of that many pixels.
/// Only the part inside the picture is sampled, so the cost is bounded by
/// the picture, not by how far a line (a boundary, say) reaches beyond it.
fn line(img: &mut image::RgbImage, a: [f64; 2], b: [f64; 2], c: [u8; 3], width: i64, dash: f64) {
    let len = dist(a, b);
    if !len.is_finite() {
        return;
    }
    let m = width as f64 + 1.0;
    let hi = [img.width() as f64 + m, img.height() as f64 + m];
    let Some((t0, t1)) = clip_parameters(a, b, [-m, -m], hi) else {
        return;
    };
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    let k0 = (t0 * steps as f64).floor() as usize;
    let k1 = ((t1 * steps as f64).ceil() as usize).min(steps);
    for k in k0..=k1 {
        let t = k as f64 / steps as f64;
        if dash > 0.0 && ((t * len / dash) as usize) % 2 == 1 {
            continue;
        }
        let x = a[0] + t * (b[0] - a[0]);
        let y = a[1] + t * (b[1] - a[1]);
        for oy in 0..width {
            for ox in 0..width {
                blend(
                    img,
                    (x - (width as f64 - 1.0) / 2.0).round() as i64 + ox,
                    (y - (width as f64 - 1.0) / 2.0).round() as i64 + oy,
                    c,
                    0.85,
                );
            }
        }
    }
}

/// The parameter range [t0, t1] of segment ab inside the box lo..hi
/// (Liang–Barsky), or None when it misses the box.
fn clip_parameters(a: [f64; 2], b: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        let d = b[axis] - a[axis];
        for (p, q) in [(-d, a[axis] - lo[axis]), (d, hi[axis] - a[axis])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

fn picture_size(fabric: &FabricSize, max_side_px: u32) -> (u32, u32, f64) {
    let side = max_side_px.clamp(16, MAX_PICTURE_PX) as f64;
    let scale = side / fabric.width_mm.max(fabric.height_mm);
    let w = (fabric.width_mm * scale).round().max(1.0) as u32;
    let h = (fabric.height_mm * scale).round().max(1.0) as u32;
    (w, h, scale)
}

/// Preview PNG: aligned stitches blue, unaligned red, isotropic grey,
/// jumps dashed orange, boundaries black. `max_side_px` is clamped to
/// 16..=[`MAX_PICTURE_PX`].
pub fn preview_png(v: &PlanView, max_side_px: u32) -> Vec<u8> {
    let (w, h, scale) = picture_size(&v.fabric, max_side_px);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let px = |p: [f64; 2]| [p[0] * scale, p[1] * scale];
    for (s, class) in v.stitches.iter().zip(v.classes) {
        let c = match class {
            Alignment::Aligned => [30, 80, 200],
            Alignment::Unaligned => [220, 40, 40],
            Alignment::Isotropic => [100, 100, 100],
        };
        line(&mut img, px(v.points[s[0]]), px(v.points[s[1]]), c, 1, 0.0);
    }
    for j in v.jumps {
        line(
            &mut img,
            px(v.points[j[0]]),
            px(v.points[j[1]]),
            [255, 160, 0],
            1,
            4.0,
        );
    }
    for b in v.boundaries {
        for seg in b.windows(2) {
            line(&mut img, px(seg[0]), px(seg[1]), [0, 0, 0], 2, 0.0);
        }
    }
    encode_png(&image::DynamicImage::ImageRgb8(img))
}

/// Reversed map PNG (thesis §3.1.6) at the direction map's resolution
/// (clamped to [`MAX_PICTURE_PX`]); `axis` is the per-point axis the plan
/// followed (None = isotropic). Isotropic points keep the map's colour;
/// points without stitches are black.
pub fn reversed_map_png(
    points: &[[f64; 2]],
    stitches: &[[usize; 2]],
    direction: &DirectionMap,
) -> Vec<u8> {
    let colours = reversed_colours(points, stitches, direction);
    let fabric = direction.fabric();
    let w = direction.width().clamp(1, MAX_PICTURE_PX);
    let h = direction.height().clamp(1, MAX_PICTURE_PX);
    let mut img = image::RgbImage::new(w, h);
    if !points.is_empty() {
        let grid = Grid::new(points, 2.0);
        let alive: Vec<u32> = (0..grid.cell_count())
            .map(|c| grid.cell_items(c).len() as u32)
            .collect();
        for j in 0..h {
            for i in 0..w {
                let x = (i as f64 + 0.5) / w as f64 * fabric.width_mm;
                let y = (j as f64 + 0.5) / h as f64 * fabric.height_mm;
                if let Some(k) = grid.nearest_alive(points, [x, y], &alive, |_| true) {
                    img.put_pixel(i, j, image::Rgb(colours[k]));
                }
            }
        }
    }
    encode_png(&image::DynamicImage::ImageRgb8(img))
}

/// Per-point colour of the reversed map.
pub fn reversed_colours(
    points: &[[f64; 2]],
    stitches: &[[usize; 2]],
    direction: &DirectionMap,
) -> Vec<[u8; 3]> {
    // Axial mean in double-angle form, so a stitch and its reverse agree.
    let mut acc = vec![[0.0f64; 2]; points.len()];
    let mut any = vec![false; points.len()];
    for s in stitches {
        let (a, b) = (points[s[0]], points[s[1]]);
        let d = dist(a, b);
        if d == 0.0 {
            continue;
        }
        let (c, sn) = ((b[0] - a[0]) / d, (b[1] - a[1]) / d);
        let da = [c * c - sn * sn, 2.0 * c * sn];
        for &k in s {
            acc[k][0] += da[0];
            acc[k][1] += da[1];
            any[k] = true;
        }
    }
    points
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let dir = direction.sample(p[0], p[1]);
            let base = encode_direction(dir.axis, dir.omega);
            let Some(n) = dir.axis else {
                return base;
            };
            if !any[k] {
                return [0, 0, 0];
            }
            let m = (acc[k][0].powi(2) + acc[k][1].powi(2)).sqrt();
            let sim = if m < 1e-12 {
                0.0
            } else {
                // Back from double angle to an axis.
                let t = acc[k][1].atan2(acc[k][0]) / 2.0;
                (t.cos() * n[0] + t.sin() * n[1]).abs()
            };
            [
                (base[0] as f64 * sim).round() as u8,
                (base[1] as f64 * sim).round() as u8,
                (base[2] as f64 * sim).round() as u8,
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_far_beyond_the_picture_draw_only_their_visible_part() {
        let touched = |a: [f64; 2], b: [f64; 2]| {
            let mut img = image::RgbImage::from_pixel(64, 32, image::Rgb([255, 255, 255]));
            line(&mut img, a, b, [0, 0, 0], 1, 0.0);
            img.enumerate_pixels()
                .filter(|(_, _, p)| p.0 != [255, 255, 255])
                .map(|(x, y, _)| (x, y))
                .collect::<Vec<_>>()
        };
        // A line a billion pixels long each way (it used to be sampled all
        // along, hanging a plan's preview): exactly the row it crosses.
        let far = touched([-1e12, 10.0], [1e12, 10.0]);
        assert_eq!(far, (0..64).map(|x| (x, 10)).collect::<Vec<_>>());
        // The same as the line from just outside to just outside.
        assert_eq!(far, touched([-3.0, 10.0], [70.0, 10.0]));
        // A diagonal entering and leaving through corners' sides.
        let d = touched([-1e9, -1e9], [1e9, 1e9]);
        assert!(
            d.contains(&(0, 0)) && d.contains(&(31, 31)) && d.len() >= 32,
            "{d:?}"
        );
        // Lines missing the picture draw nothing.
        assert!(touched([-1e9, -5.0], [1e9, -5.0]).is_empty());
        assert!(touched([100.0, -1e9], [100.0, 1e9]).is_empty());
    }

    #[test]
    fn scr_counts_by_the_45_degree_rule() {
        let pts = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [2.0, 0.5]];
        let axis = vec![Some([1.0, 0.0]); 4]
            .into_iter()
            .chain([None])
            .collect::<Vec<_>>();
        // 0→1 along x (aligned), 1→2 along y (unaligned), 0→2 at exactly 45°
        // (aligned), 3→1 at −45° (aligned), 4→0 from an isotropic point.
        let st = [[0, 1], [1, 2], [0, 2], [3, 1], [4, 0]];
        let c = scr(&pts, &st, &axis);
        assert_eq!((c.aligned, c.unaligned, c.isotropic), (3, 1, 1));
        assert!((c.scr.unwrap() - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn needle_stats_by_hand() {
        let ev = vec![
            NeedleEvent::jump(0.0, 0.0),
            NeedleEvent::stitch(1.0, 0.0),
            NeedleEvent::stitch(2.0, 0.0),
            NeedleEvent::stitch(3.0, 0.1),
            NeedleEvent::stitch(3.0, 2.1),
            NeedleEvent::trim(10.0, 10.0),
            NeedleEvent::stitch(10.0, 10.5),
            NeedleEvent::stitch(10.0, 10.0),
            NeedleEvent::stitch(10.0, 10.5),
        ];
        let s = needle_stats(&ev, 0.3);
        assert_eq!((s.stitches, s.jumps, s.trims), (7, 1, 1));
        // A stitch lies from the last penetration: the first penetration
        // after the start's jump and after the trim begins a thread, it is
        // no stitch of its own.
        let l3 = (1.0f64 + 0.01).sqrt();
        assert!((s.thread_length_mm - (1.0 + l3 + 2.0 + 0.5 + 0.5)).abs() < 1e-12);
        assert!((s.longest_stitch_mm - 2.0).abs() < 1e-12);
        assert!((s.shortest_stitch_mm - 0.5).abs() < 1e-12);
        // (10, 10.5) twice and (10, 10) is 0.5 away: 2 in one hole.
        assert_eq!(s.max_penetrations, 2);
        // 1 + ~1.005 (5.7° turn) is one run; the 90° turn ends it.
        assert_eq!(s.longest_collinear_run_stitches, 2);
        assert!((s.longest_collinear_run_mm - (1.0 + l3)).abs() < 1e-12);
        // A jump inside a thread (no trim): the stitch after it is measured
        // from the penetration before it.
        let ev = vec![
            NeedleEvent::stitch(0.0, 0.0),
            NeedleEvent::jump(6.0, 0.0),
            NeedleEvent::stitch(12.0, 0.0),
        ];
        let s = needle_stats(&ev, 0.3);
        assert!((s.longest_stitch_mm - 12.0).abs() < 1e-12);
        assert_eq!(s.longest_collinear_run_stitches, 1);
    }
}

//! Floyd–Steinberg dithering as a point sampler (thesis §3.1.1).
//!
//! The density is box-resampled onto a grid whose pixel count makes the
//! expected dot count N (pixels ≈ N / mean ρ, near-square pixels in mm),
//! scaled so its sum is N, and error-diffused with the Floyd–Steinberg
//! kernel (7, 3, 5, 1)/16, optionally in serpentine order. Every dot becomes
//! a point at its pixel's centre. Error diffusion keeps the sum up to what
//! leaves the image at the right and bottom edges, so the count lands within
//! a few dots of N; a few secant steps on the scale then pull it closer.
//! When that is still more than 1 % off (small N, or a map dark enough to
//! dot every pixel of the lattice), larger lattices and neighbouring column
//! counts are tried; a count no lattice reaches is an error, not a
//! silently different N.
//!
//! **Aliasing, documented rather than hidden**: points sit on a regular
//! lattice of pixel centres, so neighbours are at multiples of the pixel
//! pitch and the stitch planner sees straight and diagonal rows, and
//! staircase patterns in light regions (thesis fig. 3.4). Serpentine order
//! breaks up the directional "worms" of the raster scan but not the lattice.
//! Use `stratified` or `cvt` where this matters.
//!
//! Deterministic and seed-independent: Floyd–Steinberg has no random
//! choice, so the seed is ignored.

use super::grid::Grid;

/// Largest dither grid, in pixels.
pub const MAX_DITHER_PIXELS: usize = 1 << 26;

/// The lattice the dots were placed on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DitherLayout {
    /// Grid columns and rows.
    pub columns: usize,
    pub rows: usize,
    /// Factor applied to the resampled density before diffusion.
    pub scale: f64,
}

/// Error-diffuse row-major `values` in [0, 1] (w × h) with Floyd–Steinberg;
/// returns, per pixel, whether it became a dot (threshold ½). The error that
/// would leave the image is dropped.
pub fn floyd_steinberg(values: &[f64], w: usize, h: usize, serpentine: bool) -> Vec<bool> {
    let mut dots = vec![false; w * h];
    diffuse(
        w,
        h,
        serpentine,
        |i, j| values[j * w + i],
        |i, j| dots[j * w + i] = true,
    );
    dots
}

/// Floyd–Steinberg over a value function, reporting dots to `dot`; returns
/// the dot count. Two error rows are kept, so memory is O(w).
fn diffuse(
    w: usize,
    h: usize,
    serpentine: bool,
    value: impl Fn(usize, usize) -> f64,
    mut dot: impl FnMut(usize, usize),
) -> usize {
    let mut cur = vec![0.0f64; w + 2];
    let mut next = vec![0.0f64; w + 2];
    let mut count = 0;
    for j in 0..h {
        let reverse = serpentine && j % 2 == 1;
        for k in 0..w {
            let i = if reverse { w - 1 - k } else { k };
            // Buffers are offset by one so i − 1 and i + 1 stay in range.
            let b = i + 1;
            let v = value(i, j) + cur[b];
            let on = v >= 0.5;
            if on {
                dot(i, j);
                count += 1;
            }
            let err = v - if on { 1.0 } else { 0.0 };
            let (fwd, back) = if reverse {
                (b - 1, b + 1)
            } else {
                (b + 1, b - 1)
            };
            cur[fwd] += err * 7.0 / 16.0;
            next[back] += err * 3.0 / 16.0;
            next[b] += err * 5.0 / 16.0;
            next[fwd] += err / 16.0;
        }
        std::mem::swap(&mut cur, &mut next);
        next.iter_mut().for_each(|e| *e = 0.0);
        // Error pushed past either end of the row is dropped.
        cur[0] = 0.0;
        cur[w + 1] = 0.0;
    }
    count
}

/// Dither `grid` to about `n` points. Errors when the needed lattice would
/// exceed [`MAX_DITHER_PIXELS`] (`Err(pixels needed)`).
pub fn dither(
    grid: &Grid,
    n: usize,
    serpentine: bool,
) -> Result<(Vec<[f64; 2]>, DitherLayout), usize> {
    let mean = grid.total_mass() / (grid.width_mm * grid.height_mm);
    let pixels = n as f64 / mean;
    if !pixels.is_finite() || pixels > MAX_DITHER_PIXELS as f64 {
        return Err(if pixels.is_finite() {
            pixels.ceil() as usize
        } else {
            usize::MAX
        });
    }
    // Near-square pixels in mm: columns/rows ≈ width/height.
    let aspect = grid.width_mm / grid.height_mm;
    let cols = ((pixels * aspect).sqrt().round() as usize).max(1);
    let rows = ((pixels / cols as f64).round() as usize).max(1);
    let mut best = fit_scale(grid, cols, rows, n, serpentine);
    // Other lattices when this one misses N by more than 1 %: a saturated
    // map has at most cols·rows dots (13 wanted of a black map, 12 pixels),
    // and a few dots of error diffusion are more than 1 % of a small N.
    // More pixels raise the ceiling; neighbouring column counts change
    // where the diffusion's error leaves the image.
    'search: for factor in [1.0, 1.1, 1.25, 1.5, 2.0, 3.0] {
        for dc in [0isize, 1, -1, 2, -2] {
            if super::count_is_close(best.count, n) {
                break 'search;
            }
            let p = pixels * factor;
            let c = ((p * aspect).sqrt().round() as isize + dc).max(1) as usize;
            let r = ((p / c as f64).ceil() as usize).max(1);
            if (c, r) == (best.columns, best.rows) || c * r > MAX_DITHER_PIXELS {
                continue;
            }
            let other = fit_scale(grid, c, r, n, serpentine);
            if other.miss(n) < best.miss(n) {
                best = other;
            }
        }
    }
    let Fit {
        columns: cols,
        rows,
        scale,
        base,
        ..
    } = best;
    let (pw, ph) = (grid.width_mm / cols as f64, grid.height_mm / rows as f64);
    let mut pts = Vec::with_capacity(n + n / 50 + 4);
    diffuse(
        cols,
        rows,
        serpentine,
        |i, j| (base[j * cols + i] * scale).min(1.0),
        |i, j| pts.push([(i as f64 + 0.5) * pw, (j as f64 + 0.5) * ph]),
    );
    Ok((
        pts,
        DitherLayout {
            columns: cols,
            rows,
            scale,
        },
    ))
}

/// A lattice, its resampled density and the scale whose dot count came
/// nearest N.
struct Fit {
    columns: usize,
    rows: usize,
    scale: f64,
    count: usize,
    base: Vec<f64>,
}

impl Fit {
    fn miss(&self, n: usize) -> usize {
        self.count.abs_diff(n)
    }
}

/// Box-resample `grid` onto cols × rows and find the scale of the density
/// whose Floyd–Steinberg dot count is nearest `n`.
fn fit_scale(grid: &Grid, cols: usize, rows: usize, n: usize, serpentine: bool) -> Fit {
    let (pw, ph) = (grid.width_mm / cols as f64, grid.height_mm / rows as f64);
    let base: Vec<f64> = (0..rows * cols)
        .map(|k| {
            let (i, j) = (k % cols, k / cols);
            let x0 = i as f64 * pw;
            let y0 = j as f64 * ph;
            grid.rect_mean(x0, y0, x0 + pw, y0 + ph)
        })
        .collect();
    let sum_at = |s: f64| base.iter().map(|v| (v * s).min(1.0)).sum::<f64>();
    // Scale so the (clamped) sum is n: bisection, the sum is monotone in s.
    let (mut lo, mut hi) = (0.0, 1.0);
    while sum_at(hi) < n as f64 && hi < 1e6 {
        hi *= 2.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if sum_at(mid) < n as f64 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let count_at = |s: f64| {
        diffuse(
            cols,
            rows,
            serpentine,
            |i, j| (base[j * cols + i] * s).min(1.0),
            |_, _| {},
        )
    };
    // Secant-like correction on the dot count (the edges lose a little):
    // the bisected scale and up to seven corrections of it.
    let mut scale = hi;
    let mut best: Option<(usize, f64, usize)> = None;
    for _ in 0..8 {
        let c = count_at(scale);
        let d = c.abs_diff(n);
        if best.is_none_or(|b| d < b.0) {
            best = Some((d, scale, c));
        }
        if d == 0 || c == 0 {
            break;
        }
        scale *= n as f64 / c as f64;
    }
    let (_, scale, count) = best.expect("one count at least");
    Fit {
        columns: cols,
        rows,
        scale,
        count,
        base,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_row_diffusion_by_hand() {
        // 0.3, 0.3, 0.3 in one row: 0.3 → no dot, error 0.3·7/16 forward;
        // 0.43125 → no dot; 0.3 + 0.43125·7/16 = 0.4887 → no dot.
        assert_eq!(floyd_steinberg(&[0.3; 3], 3, 1, false), vec![false; 3]);
        // 0.6, 0.6: dot (err −0.4 → −0.175 forward), 0.425 → none.
        assert_eq!(floyd_steinberg(&[0.6, 0.6], 2, 1, false), vec![true, false]);
        // Serpentine mirrors odd rows: row 1 is scanned right to left.
        let d = floyd_steinberg(&[0.0, 0.0, 0.6, 0.6], 2, 2, true);
        assert_eq!(d, vec![false, false, false, true]);
    }
}

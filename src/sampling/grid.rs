//! The density as the samplers see it: a piecewise-constant pixel grid in mm
//! with the prefix sums that make exact integrals cheap.
//!
//! Each sampler works on a [`Grid`]: the map's pixels (optionally
//! supersampled from the bilinear field, or box-reduced when the map is
//! huge), each pixel a rectangle of constant ρ. Two kinds of prefix sums are
//! kept: a summed-area table (exact ρ-mass of any axis-aligned rectangle, by
//! bilinear interpolation of the table) and per-row running sums of ρ, x·ρ
//! and x²·ρ (exact moments of any polygon through Green's theorem, used by
//! the Voronoi integrator).
//!
//! Not a map decoder and not a general image type: it only serves sampling.

use crate::maps::DensityMap;

/// Largest grid (in pixels, after supersampling) the samplers build. Larger
/// maps are box-reduced to fit: a 2048² grid already resolves far more than
/// one point per pixel at [`super::MAX_POINTS`].
pub const MAX_GRID_PIXELS: usize = 1 << 22;

/// Piecewise-constant density over the fabric with exact-integral tables.
#[derive(Debug, Clone)]
pub struct Grid {
    pub w: usize,
    pub h: usize,
    pub width_mm: f64,
    pub height_mm: f64,
    pub px_w: f64,
    pub px_h: f64,
    /// Row-major ρ.
    pub rho: Vec<f64>,
    /// Per row j, per column boundary i (0..=w): [C, D, E, ρ_ij] where
    /// C = ∫₀^{x_i} ρ dx, D = ∫₀^{x_i} xρ dx, E = ∫₀^{x_i} x²ρ dx along the
    /// row, and ρ_ij the value of the pixel starting at x_i (0 past the end).
    pub rows: Vec<[f64; 4]>,
    /// Summed-area table, (w+1)·(h+1), in ρ·mm².
    pub sat: Vec<f64>,
}

impl Grid {
    /// A grid of the map at `factor`× its resolution per axis (bilinear
    /// values at the sub-pixel centres), reduced by box averaging when that
    /// would exceed [`MAX_GRID_PIXELS`].
    pub fn new(map: &DensityMap, factor: u32) -> Grid {
        let fab = map.fabric();
        let (mw, mh) = (map.width() as usize, map.height() as usize);
        let f = factor.max(1) as usize;
        let (mut w, mut h) = (mw * f, mh * f);
        let rho = if w * h <= MAX_GRID_PIXELS {
            if f == 1 {
                map.values().to_vec()
            } else {
                resample(map, w, h, 1)
            }
        } else {
            // Box-reduce: average taps×taps bilinear samples per target pixel.
            let scale = ((w * h) as f64 / MAX_GRID_PIXELS as f64).sqrt();
            w = ((w as f64 / scale).floor() as usize).max(1);
            h = ((h as f64 / scale).floor() as usize).max(1);
            let taps = ((mw as f64 / w as f64).ceil() as usize).clamp(1, 8);
            resample(map, w, h, taps)
        };
        Grid::from_values(w, h, fab.width_mm, fab.height_mm, rho)
    }

    /// A grid from row-major values (already validated to be in [0, 1]).
    pub fn from_values(w: usize, h: usize, width_mm: f64, height_mm: f64, rho: Vec<f64>) -> Grid {
        let px_w = width_mm / w as f64;
        let px_h = height_mm / h as f64;
        let mut rows = vec![[0.0; 4]; (w + 1) * h];
        for j in 0..h {
            let (mut c, mut d, mut e) = (0.0, 0.0, 0.0);
            for i in 0..=w {
                let r = if i < w { rho[j * w + i] } else { 0.0 };
                rows[j * (w + 1) + i] = [c, d, e, r];
                if i < w {
                    let x0 = i as f64 * px_w;
                    let x1 = (i + 1) as f64 * px_w;
                    c += r * (x1 - x0);
                    d += r * (x1 * x1 - x0 * x0) / 2.0;
                    e += r * (x1 * x1 * x1 - x0 * x0 * x0) / 3.0;
                }
            }
        }
        let mut sat = vec![0.0; (w + 1) * (h + 1)];
        let area = px_w * px_h;
        for j in 0..h {
            let mut run = 0.0;
            for i in 0..w {
                run += rho[j * w + i] * area;
                sat[(j + 1) * (w + 1) + i + 1] = sat[j * (w + 1) + i + 1] + run;
            }
        }
        Grid {
            w,
            h,
            width_mm,
            height_mm,
            px_w,
            px_h,
            rho,
            rows,
            sat,
        }
    }

    /// Total ρ-mass, ∫ρ dA in mm².
    pub fn total_mass(&self) -> f64 {
        self.sat[self.sat.len() - 1]
    }

    /// ∫√ρ dA in mm² (the normaliser of the CVT energy).
    pub fn sqrt_mass(&self) -> f64 {
        self.rho.iter().map(|r| r.sqrt()).sum::<f64>() * self.px_w * self.px_h
    }

    /// F(x, y) = ∫₀^x ∫₀^y ρ: bilinear in the summed-area table, exact for
    /// the piecewise-constant density.
    fn sat_at(&self, x: f64, y: f64) -> f64 {
        let u = (x / self.px_w).clamp(0.0, self.w as f64);
        let v = (y / self.px_h).clamp(0.0, self.h as f64);
        let i = (u.floor() as usize).min(self.w.saturating_sub(1));
        let j = (v.floor() as usize).min(self.h.saturating_sub(1));
        let (tu, tv) = (u - i as f64, v - j as f64);
        let s = |i: usize, j: usize| self.sat[j * (self.w + 1) + i];
        s(i, j) * (1.0 - tu) * (1.0 - tv)
            + s(i + 1, j) * tu * (1.0 - tv)
            + s(i, j + 1) * (1.0 - tu) * tv
            + s(i + 1, j + 1) * tu * tv
    }

    /// Exact ∫ρ dA over the rectangle [x0, x1] × [y0, y1] (mm).
    pub fn rect_mass(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
        self.sat_at(x1, y1) - self.sat_at(x0, y1) - self.sat_at(x1, y0) + self.sat_at(x0, y0)
    }

    /// Mean ρ over the rectangle (0 for an empty rectangle).
    pub fn rect_mean(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
        let a = (x1 - x0) * (y1 - y0);
        if a <= 0.0 {
            0.0
        } else {
            (self.rect_mass(x0, y0, x1, y1) / a).clamp(0.0, 1.0)
        }
    }
}

/// Values at a w×h grid over the map's fabric: the mean of taps×taps
/// bilinear samples per target pixel.
fn resample(map: &DensityMap, w: usize, h: usize, taps: usize) -> Vec<f64> {
    use rayon::prelude::*;
    let fab = map.fabric();
    let (pw, ph) = (fab.width_mm / w as f64, fab.height_mm / h as f64);
    let mut out = vec![0.0; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        for (i, v) in row.iter_mut().enumerate() {
            let mut s = 0.0;
            for a in 0..taps {
                for b in 0..taps {
                    let x = (i as f64 + (b as f64 + 0.5) / taps as f64) * pw;
                    let y = (j as f64 + (a as f64 + 0.5) / taps as f64) * ph;
                    s += map.sample(x, y);
                }
            }
            *v = (s / (taps * taps) as f64).clamp(0.0, 1.0);
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangle_integrals_are_exact_for_pixels() {
        // 2×2 pixels of 1 mm: ρ = [[0.2, 0.4], [0.6, 0.8]].
        let g = Grid::from_values(2, 2, 2.0, 2.0, vec![0.2, 0.4, 0.6, 0.8]);
        assert!((g.total_mass() - 2.0).abs() < 1e-12);
        // Half of pixel (0,0) plus half of pixel (1,0): 0.5·0.2 + 0.5·0.4.
        assert!((g.rect_mass(0.5, 0.0, 1.5, 1.0) - 0.3).abs() < 1e-12);
        // Quarter of each of the four pixels around the centre.
        assert!((g.rect_mass(0.5, 0.5, 1.5, 1.5) - 0.25 * 2.0).abs() < 1e-12);
        assert!((g.rect_mean(1.0, 1.0, 2.0, 2.0) - 0.8).abs() < 1e-12);
    }

    #[test]
    fn row_sums_hold_moments() {
        let g = Grid::from_values(2, 1, 4.0, 1.0, vec![1.0, 0.5]);
        // Row end: C = 2·1 + 2·0.5 = 3; D = ∫₀² x + ∫₂⁴ x/2 = 2 + 3 = 5.
        let end = g.rows[2];
        assert!((end[0] - 3.0).abs() < 1e-12);
        assert!((end[1] - 5.0).abs() < 1e-12);
        // E = ∫₀² x² + ∫₂⁴ x²/2 = 8/3 + 28/3.
        assert!((end[2] - 12.0).abs() < 1e-12);
    }
}

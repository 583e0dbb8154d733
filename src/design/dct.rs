//! The map space of inverse design (thesis §3.2.2): k × k DCT weights per
//! channel — density D and the direction map's R, G, B — rendered to maps
//! at any resolution.
//!
//! A weight vector has 4k² entries: D, then R, G, B, each row-major with
//! `w[i·k + j]` the weight of basis B_ij(x, y) = cos(π i s)·cos(π j t),
//! s = (x + ½)/W, t = (y + ½)/H for pixel (x, y) of a W × H map (image axes,
//! y down). At W = H = k this is the thesis' cos((2x+1)iπ/2k)cos((2y+1)jπ/2k).
//!
//! Weight → pixel value, one rule for the simulator and the PNGs:
//! value = S(a + Σ w_ij B_ij) with the smooth clamp
//! S(t) = ε ln((1 + e^{t/ε}) / (1 + e^{(t−1)/ε})), ε = [`SOFT_CLAMP_EPS`],
//! which is t inside (0, 1) up to ε ln 2 and saturates smoothly at 0 and 1
//! (a hard clamp would have zero gradient outside). The offset a is 0 for
//! D and B and ½ for R and G, so all-zero weights mean "no stitches, no
//! preferred direction". Then ρ = value_D (dark is dense in the PNG:
//! gray = 255(1 − ρ)), n = (2 value_R − 1, 2 value_G − 1) in image axes,
//! ω = value_B — exactly how `maps` decodes a direction PNG, so writing the
//! maps to 8-bit PNGs changes them by quantisation only (a pixel without a
//! direction gets ω = 1, as its PNG encoding (128, 128, 255) decodes).
//!
//! Small density weights mean little thread (ρ is linear in w^D between
//! the knees), which is what makes eq. 3.10 a stitch-count regulariser.
//! This module renders maps; it does not simulate or score them.

use crate::maps::{DensityMap, DirectionMap, FabricSize, MapError};
use serde::{Deserialize, Serialize};

/// Largest k accepted (4k² = 1024 weights).
pub const MAX_K: usize = 16;
/// Largest rendered map side in pixels.
pub const MAX_MAP_PX: u32 = 1024;
/// Width of the smooth clamp's knees.
pub const SOFT_CLAMP_EPS: f64 = 0.02;

/// The four channels of the design space, in weight-vector order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    Density,
    Red,
    Green,
    Blue,
}

impl Channel {
    pub const ALL: [Channel; 4] = [
        Channel::Density,
        Channel::Red,
        Channel::Green,
        Channel::Blue,
    ];
    fn offset(self) -> f64 {
        match self {
            Channel::Red | Channel::Green => 0.5,
            Channel::Density | Channel::Blue => 0.0,
        }
    }
}

/// Why a map space or a weight vector is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapSpaceError {
    #[error("k: {value} is outside 1..={MAX_K}")]
    K { value: usize },
    #[error("map_px: {width}x{height} is outside 1..={MAX_MAP_PX} per side")]
    Resolution { width: u32, height: u32 },
    #[error("weights: {len} values given, expected 4k² = {expected}")]
    Length { len: usize, expected: usize },
    #[error("weights: value {value} at index {index} is not finite")]
    NotFinite { index: usize, value: f64 },
    #[error(transparent)]
    Map(#[from] MapError),
}

/// The smooth clamp S (see the module header).
pub fn soft_clamp(t: f64) -> f64 {
    let e = SOFT_CLAMP_EPS;
    softplus(t / e) * e - softplus((t - 1.0) / e) * e
}

/// dS/dt.
pub fn soft_clamp_derivative(t: f64) -> f64 {
    let e = SOFT_CLAMP_EPS;
    logistic(t / e) - logistic((t - 1.0) / e)
}

fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x + (-x).exp()
    } else {
        x.exp().ln_1p()
    }
}

fn logistic(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// k × k DCT weights per channel rendered on a W × H pixel grid covering
/// `fabric`.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSpace {
    k: usize,
    width: u32,
    height: u32,
    fabric: FabricSize,
    /// cos(π i (x + ½)/W), row i.
    cx: Vec<f64>,
    cy: Vec<f64>,
}

/// The rendered channel values in [0, 1], row-major, y down.
#[derive(Debug, Clone, PartialEq)]
pub struct Channels {
    pub width: u32,
    pub height: u32,
    pub density: Vec<f64>,
    pub red: Vec<f64>,
    pub green: Vec<f64>,
    pub blue: Vec<f64>,
}

/// A density and a direction map.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignMaps {
    pub density: DensityMap,
    pub direction: DirectionMap,
}

impl MapSpace {
    pub fn new(
        k: usize,
        width: u32,
        height: u32,
        fabric: FabricSize,
    ) -> Result<Self, MapSpaceError> {
        if !(1..=MAX_K).contains(&k) {
            return Err(MapSpaceError::K { value: k });
        }
        if width == 0 || height == 0 || width > MAX_MAP_PX || height > MAX_MAP_PX {
            return Err(MapSpaceError::Resolution { width, height });
        }
        fabric.validate().map_err(MapError::from)?;
        let table = |n: u32| {
            let mut t = vec![0.0; k * n as usize];
            for i in 0..k {
                for x in 0..n as usize {
                    t[i * n as usize + x] =
                        (std::f64::consts::PI * i as f64 * (x as f64 + 0.5) / n as f64).cos();
                }
            }
            t
        };
        Ok(MapSpace {
            k,
            width,
            height,
            fabric,
            cx: table(width),
            cy: table(height),
        })
    }

    pub fn k(&self) -> usize {
        self.k
    }
    /// 4k².
    pub fn dim(&self) -> usize {
        4 * self.k * self.k
    }
    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn fabric(&self) -> FabricSize {
        self.fabric
    }

    /// Index of weight (channel, i, j) in the weight vector.
    pub fn index(&self, channel: Channel, i: usize, j: usize) -> usize {
        let c = Channel::ALL.iter().position(|c| *c == channel).unwrap_or(0);
        c * self.k * self.k + i * self.k + j
    }

    /// Weights of uniform maps: density ρ (DC weight), no preferred
    /// direction (all direction weights 0).
    pub fn uniform_weights(&self, rho: f64) -> Vec<f64> {
        let mut w = vec![0.0; self.dim()];
        w[self.index(Channel::Density, 0, 0)] = rho;
        w
    }

    fn check(&self, w: &[f64]) -> Result<(), MapSpaceError> {
        if w.len() != self.dim() {
            return Err(MapSpaceError::Length {
                len: w.len(),
                expected: self.dim(),
            });
        }
        if let Some((index, &value)) = w.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(MapSpaceError::NotFinite { index, value });
        }
        Ok(())
    }

    /// The pre-clamp sum a + Σ w_ij B_ij of one channel at every pixel.
    fn raw(&self, channel: Channel, w: &[f64]) -> Vec<f64> {
        let k = self.k;
        let (wd, hd) = (self.width as usize, self.height as usize);
        let base = self.index(channel, 0, 0);
        let cw = &w[base..base + k * k];
        // Separable: first over i (x), then over j (y).
        let mut tmp = vec![0.0; k * wd]; // tmp[j][x] = Σ_i w_ij cx_i(x)
        for i in 0..k {
            for j in 0..k {
                let wij = cw[i * k + j];
                if wij == 0.0 {
                    continue;
                }
                for x in 0..wd {
                    tmp[j * wd + x] += wij * self.cx[i * wd + x];
                }
            }
        }
        let mut out = vec![channel.offset(); wd * hd];
        for j in 0..k {
            for y in 0..hd {
                let c = self.cy[j * hd + y];
                for x in 0..wd {
                    out[y * wd + x] += c * tmp[j * wd + x];
                }
            }
        }
        out
    }

    /// Channel values in [0, 1] at every pixel.
    pub fn channels(&self, w: &[f64]) -> Result<Channels, MapSpaceError> {
        self.check(w)?;
        let f = |c| self.raw(c, w).into_iter().map(soft_clamp).collect();
        Ok(Channels {
            width: self.width,
            height: self.height,
            density: f(Channel::Density),
            red: f(Channel::Red),
            green: f(Channel::Green),
            blue: f(Channel::Blue),
        })
    }

    /// The maps of a weight vector (what the simulator and the PNGs see).
    pub fn render(&self, w: &[f64]) -> Result<DesignMaps, MapSpaceError> {
        let ch = self.channels(w)?;
        maps_from_channels(&ch, self.fabric)
    }

    /// The pre-clamp sums of one channel at every pixel (row-major, y
    /// down), for chaining derivatives through the smooth clamp.
    pub fn raw_channel(&self, channel: Channel, w: &[f64]) -> Result<Vec<f64>, MapSpaceError> {
        self.check(w)?;
        Ok(self.raw(channel, w))
    }

    /// The gradient with respect to one channel's k² weights of a function
    /// whose gradient with respect to that channel's pixel values is
    /// `grad_values`: Σ_pixels g · S'(raw) · B_ij (the transpose of
    /// [`Self::channels`]' linear part, separable like the rendering).
    pub fn pullback(
        &self,
        channel: Channel,
        w: &[f64],
        grad_values: &[f64],
    ) -> Result<Vec<f64>, MapSpaceError> {
        self.check(w)?;
        let (wd, hd) = (self.width as usize, self.height as usize);
        if grad_values.len() != wd * hd {
            return Err(MapSpaceError::Length {
                len: grad_values.len(),
                expected: wd * hd,
            });
        }
        let raw = self.raw(channel, w);
        let g: Vec<f64> = grad_values
            .iter()
            .zip(&raw)
            .map(|(g, r)| g * soft_clamp_derivative(*r))
            .collect();
        let k = self.k;
        // tmp[j][x] = Σ_y cy_j(y) g(x, y), then out[i][j] = Σ_x cx_i(x) tmp[j][x].
        let mut tmp = vec![0.0; k * wd];
        for j in 0..k {
            for y in 0..hd {
                let c = self.cy[j * hd + y];
                for x in 0..wd {
                    tmp[j * wd + x] += c * g[y * wd + x];
                }
            }
        }
        let mut out = vec![0.0; k * k];
        for i in 0..k {
            for j in 0..k {
                out[i * k + j] = (0..wd).map(|x| self.cx[i * wd + x] * tmp[j * wd + x]).sum();
            }
        }
        Ok(out)
    }

    /// d value / d weight of one channel pixel: S'(raw)·B_ij(pixel).
    /// Used to check the rendering's derivative; the optimizer chains the
    /// whole stiffness map instead.
    pub fn value_derivative(
        &self,
        w: &[f64],
        channel: Channel,
        i: usize,
        j: usize,
        x: u32,
        y: u32,
    ) -> Result<f64, MapSpaceError> {
        self.check(w)?;
        let raw = self.raw(channel, w)[y as usize * self.width as usize + x as usize];
        let b = self.cx[i * self.width as usize + x as usize]
            * self.cy[j * self.height as usize + y as usize];
        Ok(soft_clamp_derivative(raw) * b)
    }
}

/// Whether a pixel with red and green values r, g has no direction: the
/// decoder's rule (|n| below [`DirectionMap::ISOTROPIC_BELOW`], n = (2r − 1,
/// 2g − 1)).
pub fn pixel_is_isotropic(r: f64, g: f64) -> bool {
    let (x, y) = (2.0 * r - 1.0, 2.0 * g - 1.0);
    let m = (x * x + y * y).sqrt();
    m.is_nan() || m < DirectionMap::ISOTROPIC_BELOW
}

/// Build the maps from channel values (ρ = D, n = (2R − 1, 2G − 1), ω = B).
pub fn maps_from_channels(ch: &Channels, fabric: FabricSize) -> Result<DesignMaps, MapSpaceError> {
    let density = DensityMap::from_values(
        ch.width,
        ch.height,
        ch.density.iter().map(|v| v.clamp(0.0, 1.0)).collect(),
        fabric,
    )?;
    let axes: Vec<Option<[f64; 2]>> = ch
        .red
        .iter()
        .zip(&ch.green)
        .map(|(r, g)| Some([2.0 * r - 1.0, 2.0 * g - 1.0]))
        .collect();
    // A pixel without a direction (|n| below the decoder's threshold) is
    // written to PNG as (128, 128, 255), which decodes to ω = 1: give it
    // ω = 1 here too, so the simulated maps and the PNGs agree (its ω only
    // matters through interpolation with neighbouring directed pixels).
    let omega = ch
        .red
        .iter()
        .zip(&ch.green)
        .zip(&ch.blue)
        .map(|((r, g), b)| {
            if pixel_is_isotropic(*r, *g) {
                1.0
            } else {
                b.clamp(0.0, 1.0)
            }
        })
        .collect();
    let direction = DirectionMap::from_axes(ch.width, ch.height, &axes, omega, fabric)?;
    Ok(DesignMaps { density, direction })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space(k: usize, px: u32) -> MapSpace {
        MapSpace::new(k, px, px, FabricSize::default()).unwrap()
    }

    #[test]
    fn basis_at_k_pixels_is_the_thesis_dct() {
        // At W = H = k a single weight renders the thesis' B_ij exactly
        // (inside the clamp's linear part: offset by a DC of 0.5, amplitude 0.2).
        let k = 4;
        let s = space(k, k as u32);
        for (i, j) in [(1, 0), (0, 3), (2, 1), (3, 3)] {
            let mut w = vec![0.0; s.dim()];
            w[s.index(Channel::Density, 0, 0)] = 0.5;
            w[s.index(Channel::Density, i, j)] = 0.2;
            let ch = s.channels(&w).unwrap();
            for y in 0..k {
                for x in 0..k {
                    let b = (((2 * x + 1) * i) as f64 * std::f64::consts::PI / (2 * k) as f64)
                        .cos()
                        * (((2 * y + 1) * j) as f64 * std::f64::consts::PI / (2 * k) as f64).cos();
                    let want = 0.5 + 0.2 * b;
                    assert!(
                        (ch.density[y * k + x] - want).abs() < 1e-6,
                        "B{i}{j} at ({x},{y})"
                    );
                }
            }
        }
    }

    #[test]
    fn soft_clamp_is_a_smooth_clamp() {
        assert!((soft_clamp(0.5) - 0.5).abs() < 1e-9);
        assert!(soft_clamp(-3.0) >= 0.0 && soft_clamp(-3.0) < 1e-12);
        assert!(soft_clamp(4.0) <= 1.0 && soft_clamp(4.0) > 1.0 - 1e-12);
        assert!((soft_clamp(0.0) - SOFT_CLAMP_EPS * 2f64.ln()).abs() < 1e-9);
        for k in -100..200 {
            let t = k as f64 * 0.0137;
            let h = 1e-6;
            let fd = (soft_clamp(t + h) - soft_clamp(t - h)) / (2.0 * h);
            assert!((fd - soft_clamp_derivative(t)).abs() < 1e-6);
        }
    }

    #[test]
    fn zero_weights_mean_no_stitches_and_no_direction() {
        let s = space(4, 16);
        let m = s.render(&vec![0.0; s.dim()]).unwrap();
        assert!(m.density.values().iter().all(|r| *r < 0.02));
        assert!(m.direction.pixel(3, 5).axis.is_none());
        let m = s.render(&s.uniform_weights(0.5)).unwrap();
        assert!(m.density.values().iter().all(|r| (r - 0.5).abs() < 1e-9));
    }

    #[test]
    fn red_weight_makes_a_horizontal_axis() {
        let s = space(3, 8);
        let mut w = vec![0.0; s.dim()];
        w[s.index(Channel::Red, 0, 0)] = 0.4; // r = 0.9 → n = (0.8, 0)
        let m = s.render(&w).unwrap();
        let a = m.direction.pixel(2, 2).axis.unwrap();
        assert!((a[0].abs() - 1.0).abs() < 1e-9 && a[1].abs() < 1e-9);
    }

    #[test]
    fn png_round_trip_changes_values_by_quantisation_only() {
        let s = space(4, 32);
        let w: Vec<f64> = (0..s.dim())
            .map(|i| ((i as f64 * 0.618).fract() - 0.5) * 0.3)
            .collect();
        let m = s.render(&w).unwrap();
        let back =
            DensityMap::from_png(&m.density.to_png(), s.fabric(), &Default::default()).unwrap();
        for (a, b) in m.density.values().iter().zip(back.values()) {
            // The decoder works in f32.
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6);
        }
    }

    #[test]
    fn value_derivative_matches_finite_differences() {
        let s = space(4, 10);
        let w: Vec<f64> = (0..s.dim())
            .map(|i| ((i as f64 * 0.377).fract() - 0.5) * 0.4)
            .collect();
        let (i, j, x, y) = (2, 1, 3, 7);
        let idx = s.index(Channel::Green, i, j);
        let h = 1e-6;
        let mut wp = w.clone();
        wp[idx] += h;
        let mut wm = w.clone();
        wm[idx] -= h;
        let p = (y * 10 + x) as usize;
        let fd =
            (s.channels(&wp).unwrap().green[p] - s.channels(&wm).unwrap().green[p]) / (2.0 * h);
        let d = s.value_derivative(&w, Channel::Green, i, j, x, y).unwrap();
        assert!((fd - d).abs() < 1e-7 * (1.0 + d.abs()));
    }

    #[test]
    fn pullback_is_the_transpose_of_the_rendering() {
        // d/dw of Σ_pixels g·value by finite differences vs the pullback.
        let s = space(3, 7);
        let w: Vec<f64> = (0..s.dim())
            .map(|i| ((i as f64 * 0.433).fract() - 0.5) * 0.6)
            .collect();
        let g: Vec<f64> = (0..49).map(|i| (i as f64 * 0.71).fract() - 0.3).collect();
        let f = |w: &[f64]| -> f64 {
            let c = s.channels(w).unwrap();
            c.blue.iter().zip(&g).map(|(a, b)| a * b).sum()
        };
        let pb = s.pullback(Channel::Blue, &w, &g).unwrap();
        for (ij, want) in pb.iter().enumerate() {
            let idx = s.index(Channel::Blue, ij / 3, ij % 3);
            let h = 1e-6;
            let mut wp = w.clone();
            wp[idx] += h;
            let mut wm = w.clone();
            wm[idx] -= h;
            let fd = (f(&wp) - f(&wm)) / (2.0 * h);
            assert!((fd - want).abs() < 1e-7, "{ij}: {fd} vs {want}");
        }
    }

    #[test]
    fn isotropic_pixels_get_omega_one_like_their_png() {
        let s = space(2, 8);
        let mut w = vec![0.0; s.dim()];
        w[s.index(Channel::Blue, 0, 0)] = 0.3;
        let m = s.render(&w).unwrap();
        assert!(m.direction.pixel(1, 1).axis.is_none());
        assert_eq!(m.direction.pixel(1, 1).omega, 1.0);
        let back =
            DirectionMap::from_png(&m.direction.to_png(), s.fabric(), &Default::default()).unwrap();
        assert_eq!(back.pixel(1, 1).omega, 1.0);
    }

    #[test]
    fn bad_spaces_name_the_field() {
        assert!(
            MapSpace::new(0, 8, 8, FabricSize::default())
                .unwrap_err()
                .to_string()
                .starts_with("k:")
        );
        assert!(
            MapSpace::new(50, 8, 8, FabricSize::default())
                .unwrap_err()
                .to_string()
                .contains("50")
        );
        assert!(
            MapSpace::new(4, 0, 8, FabricSize::default())
                .unwrap_err()
                .to_string()
                .starts_with("map_px")
        );
        let s = space(2, 4);
        assert!(matches!(
            s.render(&[0.0; 3]),
            Err(MapSpaceError::Length { .. })
        ));
    }
}

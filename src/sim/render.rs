//! A shaded 3-D picture of an equilibrium, as PNG bytes: the cloth
//! coloured by spring stiffness (blue soft → yellow stiff, averaged over
//! the springs at each particle), Lambert-shaded from a fixed light, with
//! the body drawn in brown. An own z-buffered triangle rasteriser with an
//! orthographic camera looking down at 35° from the front-left.
//!
//! This is a picture for people, not a measurement: nothing here feeds back
//! into the simulation, and it does not write files.

use super::lattice;
use super::model::{Body, Model};
use super::{SimError, SimInput, SimResult};

/// Picture size and camera.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Camera azimuth about the vertical (degrees from the −y axis).
    pub azimuth_deg: f64,
    /// Camera elevation above the horizon (degrees).
    pub elevation_deg: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 900,
            height: 700,
            azimuth_deg: -35.0,
            elevation_deg: 35.0,
        }
    }
}

/// Largest picture side accepted (pixels).
pub const MAX_RENDER_SIDE: u32 = 8192;

struct Raster {
    w: usize,
    h: usize,
    depth: Vec<f64>,
    rgb: Vec<[u8; 3]>,
}

impl Raster {
    /// Fill a screen-space triangle (x, y in pixels, z larger = nearer).
    fn triangle(&mut self, p: [[f64; 3]; 3], color: [f64; 3]) {
        let [a, b, c] = p;
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 || !area.is_finite() {
            return;
        }
        let xmin = a[0].min(b[0]).min(c[0]).floor().max(0.0) as usize;
        let xmax = (a[0].max(b[0]).max(c[0]).ceil() as isize).min(self.w as isize - 1);
        let ymin = a[1].min(b[1]).min(c[1]).floor().max(0.0) as usize;
        let ymax = (a[1].max(b[1]).max(c[1]).ceil() as isize).min(self.h as isize - 1);
        if xmax < 0 || ymax < 0 {
            return;
        }
        let px = color.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        for y in ymin..=ymax as usize {
            for x in xmin..=xmax as usize {
                let (fx, fy) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b[0] - fx) * (c[1] - fy) - (b[1] - fy) * (c[0] - fx)) / area;
                let w1 = ((c[0] - fx) * (a[1] - fy) - (c[1] - fy) * (a[0] - fx)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                    continue;
                }
                let z = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let k = y * self.w + x;
                if z > self.depth[k] {
                    self.depth[k] = z;
                    self.rgb[k] = px;
                }
            }
        }
    }
}

/// A perceptual-ish blue → teal → yellow ramp for t ∈ [0, 1].
fn ramp(t: f64) -> [f64; 3] {
    let stops = [
        [0.23, 0.30, 0.75],
        [0.13, 0.57, 0.55],
        [0.55, 0.78, 0.25],
        [0.99, 0.91, 0.15],
    ];
    let t = t.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let i = (t.floor() as usize).min(stops.len() - 2);
    let f = t - i as f64;
    [0, 1, 2].map(|c| stops[i][c] * (1.0 - f) + stops[i + 1][c] * f)
}

fn normal(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-300);
    n.map(|x| x / l)
}

fn body_triangles(body: &Body, pose: [f64; 3], out: &mut Vec<[[f64; 3]; 3]>) {
    for part in &body.parts {
        let corner = |sx: f64, sy: f64, sz: f64| -> [f64; 3] {
            body.world(
                pose,
                [
                    part.center[0] + sx * part.half[0],
                    part.center[1] + sy * part.half[1],
                    part.center[2] + sz * part.half[2],
                ],
            )
        };
        // Six faces, two triangles each.
        let faces = [
            [
                (-1., -1., -1.),
                (1., -1., -1.),
                (1., 1., -1.),
                (-1., 1., -1.),
            ],
            [(-1., -1., 1.), (1., -1., 1.), (1., 1., 1.), (-1., 1., 1.)],
            [
                (-1., -1., -1.),
                (1., -1., -1.),
                (1., -1., 1.),
                (-1., -1., 1.),
            ],
            [(-1., 1., -1.), (1., 1., -1.), (1., 1., 1.), (-1., 1., 1.)],
            [
                (-1., -1., -1.),
                (-1., 1., -1.),
                (-1., 1., 1.),
                (-1., -1., 1.),
            ],
            [(1., -1., -1.), (1., 1., -1.), (1., 1., 1.), (1., -1., 1.)],
        ];
        for f in faces {
            let q = f.map(|(x, y, z)| corner(x, y, z));
            out.push([q[0], q[1], q[2]]);
            out.push([q[0], q[2], q[3]]);
        }
    }
}

/// Draw `result` (computed from `input`) as PNG bytes.
pub fn render_png(
    input: &SimInput,
    result: &SimResult,
    opts: &RenderOptions,
) -> Result<Vec<u8>, SimError> {
    for (field, v) in [("render.width", opts.width), ("render.height", opts.height)] {
        if !(16..=MAX_RENDER_SIDE).contains(&v) {
            return Err(SimError::Invalid {
                field,
                value: v.to_string(),
                expected: format!("16..={MAX_RENDER_SIDE} pixels"),
            });
        }
    }
    let model: Model = lattice::build_model(&input.cloth, &input.scenario)?;
    let np = model.n_particles();
    if result.positions.len() != np || result.stiffness.len() != model.springs.len() {
        return Err(SimError::Invalid {
            field: "result",
            value: format!("{} positions", result.positions.len()),
            expected: format!("{np} positions (the input's lattice)"),
        });
    }
    let n = input.cloth.lattice;
    let x = &result.positions;
    // Stiffness per particle: mean over its springs.
    let mut ksum = vec![0.0; np];
    let mut kcnt = vec![0.0; np];
    for (s, &k) in model.springs.iter().zip(&result.stiffness) {
        for p in [s.i, s.j] {
            ksum[p] += k;
            kcnt[p] += 1.0;
        }
    }
    let kp: Vec<f64> = ksum.iter().zip(&kcnt).map(|(s, c)| s / c).collect();
    let (kmin, kmax) = kp
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let krange = if kmax > kmin { kmax - kmin } else { 1.0 };

    // Camera basis: view direction v (from scene toward camera), right r, up u.
    let (az, el) = (
        opts.azimuth_deg.to_radians(),
        opts.elevation_deg.to_radians(),
    );
    let v = [az.sin() * el.cos(), -az.cos() * el.cos(), el.sin()];
    let r = normal([0.0; 3], [0.0, 0.0, 1.0], v);
    let u = [
        v[1] * r[2] - v[2] * r[1],
        v[2] * r[0] - v[0] * r[2],
        v[0] * r[1] - v[1] * r[0],
    ];
    let proj = |p: [f64; 3]| {
        [
            p[0] * r[0] + p[1] * r[1] + p[2] * r[2],
            p[0] * u[0] + p[1] * u[1] + p[2] * u[2],
            p[0] * v[0] + p[1] * v[1] + p[2] * v[2],
        ]
    };

    let mut cloth_tris: Vec<([[f64; 3]; 3], [f64; 3])> = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let id = |i: usize, j: usize| j * n + i;
            for t in [
                [id(i, j), id(i + 1, j), id(i + 1, j + 1)],
                [id(i, j), id(i + 1, j + 1), id(i, j + 1)],
            ] {
                let kmean = (kp[t[0]] + kp[t[1]] + kp[t[2]]) / 3.0;
                cloth_tris.push(([x[t[0]], x[t[1]], x[t[2]]], ramp((kmean - kmin) / krange)));
            }
        }
    }
    let mut body_tris = Vec::new();
    if let (Some(b), Some(br)) = (&model.body, &result.body) {
        body_triangles(b, br.pose, &mut body_tris);
    }
    let all = cloth_tris
        .iter()
        .map(|(t, _)| t)
        .chain(body_tris.iter())
        .flat_map(|t| t.iter())
        .map(|&p| proj(p));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for q in all {
        for a in 0..2 {
            lo[a] = lo[a].min(q[a]);
            hi[a] = hi[a].max(q[a]);
        }
    }
    let (w, h) = (opts.width as usize, opts.height as usize);
    let margin = 0.06;
    let scale = ((w as f64 * (1.0 - 2.0 * margin)) / (hi[0] - lo[0]).max(1e-9))
        .min((h as f64 * (1.0 - 2.0 * margin)) / (hi[1] - lo[1]).max(1e-9));
    let (cx, cy) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
    let screen = |p: [f64; 3]| {
        let q = proj(p);
        [
            w as f64 / 2.0 + (q[0] - cx) * scale,
            h as f64 / 2.0 - (q[1] - cy) * scale,
            q[2],
        ]
    };
    let light = normal([0.0; 3], [0.3, -0.5, 1.0], [-0.6, -0.2, 0.9]);
    let light = if light[2] < 0.0 {
        light.map(|c| -c)
    } else {
        light
    };
    let shade = |t: &[[f64; 3]; 3], base: [f64; 3]| {
        let nrm = normal(t[0], t[1], t[2]);
        // Two-sided: the cloth's underside lights like its top.
        let facing = if nrm[0] * v[0] + nrm[1] * v[1] + nrm[2] * v[2] < 0.0 {
            -1.0
        } else {
            1.0
        };
        let lam = (facing * (nrm[0] * light[0] + nrm[1] * light[1] + nrm[2] * light[2])).max(0.0);
        base.map(|c| c * (0.35 + 0.65 * lam))
    };
    let mut ras = Raster {
        w,
        h,
        depth: vec![f64::NEG_INFINITY; w * h],
        rgb: vec![[255, 255, 255]; w * h],
    };
    for (t, base) in &cloth_tris {
        ras.triangle(t.map(screen), shade(t, *base));
    }
    for t in &body_tris {
        ras.triangle(t.map(screen), shade(t, [0.62, 0.40, 0.22]));
    }
    // Colour bar (soft → stiff) along the bottom left.
    let bar_w = (w / 4).max(8);
    for y in h - h / 30 - 6..h - 6 {
        for xx in 0..bar_w {
            ras.rgb[y * w + 8 + xx] = ramp(xx as f64 / bar_w as f64).map(|c| (c * 255.0) as u8);
        }
    }
    let img = image::RgbImage::from_fn(opts.width, opts.height, |i, j| {
        image::Rgb(ras.rgb[j as usize * w + i as usize])
    });
    Ok(crate::maps::encode_png(&image::DynamicImage::ImageRgb8(
        img,
    )))
}

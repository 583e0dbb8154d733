//! Builds the mechanical model of a scenario: the n × n cloth lattice with
//! its 4n² − 6n + 2 springs (structural and shear), masses and pins, and the
//! table or cube placed on it. Validation of every spec field happens here,
//! before any number is computed.
//!
//! This module does not solve or sample maps (see `stiffness`).

use super::model::{Body, BodyPart, BoxShape, Grid, Model, Spring};
use super::{ClothSpec, CubeSpec, Edge, PinSet, Scenario, SimError, TableSpec};

/// Largest lattice side accepted: 300² particles (270k unknowns) still
/// factorise in seconds; beyond that a request is a mistake or an attack.
pub const MAX_LATTICE: usize = 300;

fn invalid(field: &'static str, value: impl std::fmt::Display, expected: &str) -> SimError {
    SimError::Invalid {
        field,
        value: value.to_string(),
        expected: expected.to_string(),
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, crate::fields::number(v), "finite and > 0"))
    }
}

/// Heaviest body or cloth taken, kg. Far past any embroidered sheet's
/// load; 1e308 kg was taken and could only fail in the solver (a job
/// accepted that could never run).
pub const MAX_MASS_KG: f64 = 1000.0;

/// Longest body dimension taken, m: the cloth's own bound.
pub const MAX_LENGTH_M: f64 = 100.0;

/// `positive`, and at most `max` (`unit` names it in the limit).
fn positive_at_most(field: &'static str, v: f64, max: f64, unit: &str) -> Result<(), SimError> {
    positive(field, v)?;
    if v > max {
        return Err(invalid(
            field,
            crate::fields::number(v),
            &format!("> 0 and <= {} {unit}", crate::fields::number(max)),
        ));
    }
    Ok(())
}

fn non_negative(field: &'static str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, crate::fields::number(v), "finite and >= 0"))
    }
}

/// Largest `k_base` and `k_map`, N/m.
pub const MAX_SPRING_K: f64 = 1e6;

impl ClothSpec {
    pub fn validate(&self) -> Result<(), SimError> {
        if self.lattice < 2 || self.lattice > MAX_LATTICE {
            return Err(invalid(
                "lattice",
                self.lattice,
                &format!("an integer in 2..={MAX_LATTICE}"),
            ));
        }
        positive("size_m", self.size_m)?;
        if self.size_m > 100.0 {
            return Err(invalid(
                "size_m",
                crate::fields::number(self.size_m),
                "<= 100 m",
            ));
        }
        positive_at_most("mass_kg", self.mass_kg, MAX_MASS_KG, "kg")?;
        // Cloth without embroidery is still cloth: at k_b = 0 every
        // unembroidered spring is slack and no equilibrium exists (200
        // Newton iterations and a failure, instead of a refusal).
        positive("k_base", self.k_base)?;
        non_negative("k_map", self.k_map)?;
        // Springs stiffer than this against the default penalty contact
        // (κ = 1e4 N/m) and the weights of grams are no cloth: the solver
        // only reached "the Hessian stays singular" there (k_b = 1e308) or
        // ran out of iterations (k_m = 1e12), naming no field.
        for (field, v) in [("k_base", self.k_base), ("k_map", self.k_map)] {
            if v > MAX_SPRING_K {
                return Err(invalid(
                    field,
                    crate::fields::number(v),
                    &format!("<= {} N/m", crate::fields::number(MAX_SPRING_K)),
                ));
            }
        }
        non_negative("gravity", self.gravity)?;
        positive("contact_stiffness", self.contact_stiffness)?;
        if let PinSet::Explicit(list) = &self.pins
            && let Some(&[i, j]) = list
                .iter()
                .find(|[i, j]| *i >= self.lattice || *j >= self.lattice)
        {
            {
                return Err(invalid(
                    "pins",
                    format!("({i}, {j})"),
                    &format!("lattice indices below {}", self.lattice),
                ));
            }
        }
        Ok(())
    }

    /// Lattice spacing (m).
    pub fn spacing(&self) -> f64 {
        self.size_m / (self.lattice - 1) as f64
    }

    fn pinned(&self) -> Vec<bool> {
        let n = self.lattice;
        let mut pinned = vec![false; n * n];
        let edge = |e: Edge, i: usize, j: usize| match e {
            Edge::Left => i == 0,
            Edge::Right => i == n - 1,
            Edge::Bottom => j == 0,
            Edge::Top => j == n - 1,
        };
        for j in 0..n {
            for i in 0..n {
                pinned[j * n + i] = match &self.pins {
                    PinSet::Border => i == 0 || j == 0 || i == n - 1 || j == n - 1,
                    PinSet::Edges(es) => es.iter().any(|&e| edge(e, i, j)),
                    PinSet::Corners => (i == 0 || i == n - 1) && (j == 0 || j == n - 1),
                    PinSet::Explicit(_) => false,
                };
            }
        }
        if let PinSet::Explicit(list) = &self.pins {
            for &[i, j] in list {
                pinned[j * n + i] = true;
            }
        }
        pinned
    }
}

/// The lattice's springs in a fixed order: horizontal, vertical, then the
/// two diagonals of each cell. Rest lengths are the flat lattice's.
pub fn lattice_springs(n: usize, h: f64) -> Vec<Spring> {
    let id = |i: usize, j: usize| j * n + i;
    let mut s = Vec::with_capacity(4 * n * n - 6 * n + 2);
    for j in 0..n {
        for i in 0..n - 1 {
            s.push(Spring {
                i: id(i, j),
                j: id(i + 1, j),
                rest: h,
            });
        }
    }
    for j in 0..n - 1 {
        for i in 0..n {
            s.push(Spring {
                i: id(i, j),
                j: id(i, j + 1),
                rest: h,
            });
        }
    }
    let d = h * std::f64::consts::SQRT_2;
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            s.push(Spring {
                i: id(i, j),
                j: id(i + 1, j + 1),
                rest: d,
            });
            s.push(Spring {
                i: id(i + 1, j),
                j: id(i, j + 1),
                rest: d,
            });
        }
    }
    s
}

/// The cloth alone (no body).
pub fn cloth_model(cloth: &ClothSpec) -> Result<Model, SimError> {
    cloth.validate()?;
    let n = cloth.lattice;
    let h = cloth.spacing();
    let rest = (0..n * n)
        .map(|p| [(p % n) as f64 * h, (p / n) as f64 * h, 0.0])
        .collect();
    let mass = vec![cloth.mass_kg / (n * n) as f64; n * n];
    let pinned = cloth.pinned();
    if pinned.iter().all(|&p| !p) {
        return Err(invalid(
            "pins",
            "no pinned particle",
            "at least one pinned particle (an unpinned cloth falls forever)",
        ));
    }
    let mut m = Model::new(rest, mass, lattice_springs(n, h), &pinned, cloth.gravity);
    m.grid = Some(Grid { n, h });
    m.kappa = cloth.contact_stiffness;
    Ok(m)
}

fn check_center(field: &'static str, c: [f64; 2]) -> Result<(), SimError> {
    if c.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)) {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!(
                "({}, {})",
                crate::fields::number(c[0]),
                crate::fields::number(c[1])
            ),
            "fractions of the cloth side in [0, 1]",
        ))
    }
}

fn check_yaw(v: f64) -> Result<(), SimError> {
    if v.is_finite() && v.abs() <= 360.0 {
        Ok(())
    } else {
        Err(invalid(
            "yaw_deg",
            crate::fields::number(v),
            "finite, within ±360",
        ))
    }
}

impl TableSpec {
    pub fn validate(&self) -> Result<(), SimError> {
        positive_at_most("table.top_side_m", self.top_side_m, MAX_LENGTH_M, "m")?;
        positive_at_most(
            "table.top_thickness_m",
            self.top_thickness_m,
            MAX_LENGTH_M,
            "m",
        )?;
        positive_at_most("table.leg_spacing_m", self.leg_spacing_m, MAX_LENGTH_M, "m")?;
        positive_at_most("table.long_leg_m", self.long_leg_m, MAX_LENGTH_M, "m")?;
        positive_at_most("table.short_leg_m", self.short_leg_m, MAX_LENGTH_M, "m")?;
        positive_at_most("table.mass_kg", self.mass_kg, MAX_MASS_KG, "kg")?;
        check_center("table.center", self.center)?;
        check_yaw(self.yaw_deg)?;
        if self.leg_spacing_m > self.top_side_m {
            return Err(invalid(
                "table.leg_spacing_m",
                self.leg_spacing_m,
                &format!("<= table.top_side_m ({})", self.top_side_m),
            ));
        }
        Ok(())
    }

    fn body(&self, size: f64) -> Body {
        let (s, t, d) = (
            self.top_side_m / 2.0,
            self.top_thickness_m / 2.0,
            self.leg_spacing_m / 2.0,
        );
        // Legs at the corners of a square of side leg_spacing; the two on
        // the +x side are the short ones. The top's centre is the centre
        // of mass (legs are light).
        let legs = [(-d, -d, false), (d, -d, true), (d, d, true), (-d, d, false)];
        let leg_half = (0.05 * self.top_side_m).min(d / 2.0);
        // Rounded feet as wide as the legs.
        let r = leg_half;
        let tips = legs
            .iter()
            .map(|&(x, y, short)| {
                let l = if short {
                    self.short_leg_m
                } else {
                    self.long_leg_m
                };
                [x, y, -t - l + r]
            })
            .collect();
        let mut parts = vec![BodyPart {
            center: [0.0, 0.0, 0.0],
            half: [s, s, t],
        }];
        for &(x, y, short) in &legs {
            let l = if short {
                self.short_leg_m
            } else {
                self.long_leg_m
            };
            parts.push(BodyPart {
                center: [x, y, -t - l / 2.0],
                half: [leg_half, leg_half, l / 2.0],
            });
        }
        Body {
            mass: self.mass_kg,
            center_xy: [self.center[0] * size, self.center[1] * size],
            yaw: self.yaw_deg.to_radians(),
            tips,
            tip_radius: r,
            boxes: Vec::new(),
            corners: [[-s, -s, t], [s, -s, t], [s, s, t], [-s, s, t]],
            length: d * std::f64::consts::SQRT_2,
            parts,
        }
    }
}

impl CubeSpec {
    pub fn validate(&self) -> Result<(), SimError> {
        positive_at_most("cube.side_m", self.side_m, MAX_LENGTH_M, "m")?;
        positive_at_most("cube.mass_kg", self.mass_kg, MAX_MASS_KG, "kg")?;
        check_center("cube.center", self.center)?;
        check_yaw(self.yaw_deg)?;
        if !(2..=32).contains(&self.face_samples) {
            return Err(invalid("cube.face_samples", self.face_samples, "in 2..=32"));
        }
        Ok(())
    }

    fn body(&self, size: f64) -> Body {
        let h = self.side_m / 2.0;
        let m = self.face_samples;
        // The bottom face as a bed of small spheres (edges rounded by r),
        // so that a coarse cloth triangle cannot slip between contacts;
        // the box keeps cloth vertices out of the rest of the cube.
        let r = (0.05 * self.side_m).min(h / 2.0);
        let mut tips = Vec::with_capacity(m * m);
        for j in 0..m {
            for i in 0..m {
                let f = |k: usize| -(h - r) + 2.0 * (h - r) * k as f64 / (m - 1) as f64;
                tips.push([f(i), f(j), -h + r]);
            }
        }
        Body {
            mass: self.mass_kg,
            center_xy: [self.center[0] * size, self.center[1] * size],
            yaw: self.yaw_deg.to_radians(),
            tips,
            tip_radius: r,
            boxes: vec![BoxShape {
                center: [0.0; 3],
                half: [h; 3],
            }],
            corners: [[-h, -h, h], [h, -h, h], [h, h, h], [-h, h, h]],
            length: h * std::f64::consts::SQRT_2,
            parts: vec![BodyPart {
                center: [0.0; 3],
                half: [h; 3],
            }],
        }
    }
}

/// The full model of a scenario.
pub fn build_model(cloth: &ClothSpec, scenario: &Scenario) -> Result<Model, SimError> {
    let mut m = cloth_model(cloth)?;
    let body = match scenario {
        Scenario::Cloth => None,
        Scenario::Table(t) => {
            t.validate()?;
            Some(t.body(cloth.size_m))
        }
        Scenario::Cube(c) => {
            c.validate()?;
            Some(c.body(cloth.size_m))
        }
    };
    if let Some(b) = &body {
        let size = cloth.size_m;
        let pose = [0.0, 0.0, 0.0];
        for t in &b.tips {
            let p: [f64; 3] = b.world(pose, *t);
            if !(0.0..=size).contains(&p[0]) || !(0.0..=size).contains(&p[1]) {
                return Err(invalid(
                    "scenario",
                    format!("a contact point at ({:.3}, {:.3}) m", p[0], p[1]),
                    &format!("the body standing inside the {size} m cloth"),
                ));
            }
        }
    }
    m.body = body;
    Ok(m)
}

//! Built-in example maps: the thesis' test patterns, generated at any size.
//!
//! The same generators serve the CLI (`anistitch maps example`), the tests,
//! the README pictures and the service's example endpoints, so a first run
//! needs no files. Densities come out as gray images, directions as RGB
//! images with the thesis' encoding (isotropic = (128, 128, 255)).
//!
//! Not a design tool: the patterns are fixed; only their pixel size varies.

use super::{encode_direction, encode_png};

/// What an example map is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ExampleKind {
    Density,
    Direction,
}

/// One entry of the catalogue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Example {
    pub name: &'static str,
    pub kind: ExampleKind,
    pub description: &'static str,
}

/// Every built-in example, in the order they are documented.
pub const EXAMPLES: &[Example] = &[
    Example {
        name: "flat",
        kind: ExampleKind::Density,
        description: "uniform density 0.5 everywhere",
    },
    Example {
        name: "gradient",
        kind: ExampleKind::Density,
        description: "linear ramp from density 0.1 at the left edge to 1.0 at the right edge",
    },
    Example {
        name: "circles",
        kind: ExampleKind::Density,
        description: "the thesis' dot pattern (fig. 3.18): five dense discs (0.8) on a light ground (0.3)",
    },
    Example {
        name: "horizontal",
        kind: ExampleKind::Direction,
        description: "stitches along x everywhere",
    },
    Example {
        name: "vertical",
        kind: ExampleKind::Direction,
        description: "stitches along y everywhere",
    },
    Example {
        name: "concentric",
        kind: ExampleKind::Direction,
        description: "stitches along circles around the fabric's centre",
    },
    Example {
        name: "radial",
        kind: ExampleKind::Direction,
        description: "stitches along rays from the fabric's centre",
    },
    Example {
        name: "circles-tangent",
        kind: ExampleKind::Direction,
        description: "tangential inside the five discs, isotropic (thesis blue) outside (fig. 3.18)",
    },
    Example {
        name: "circles-normal",
        kind: ExampleKind::Direction,
        description: "radial inside the five discs, isotropic outside (fig. 3.16)",
    },
];

/// The discs of the `circles` pattern as (centre x, centre y, radius), in
/// fractions of the fabric's width and height (radius of the width).
pub const CIRCLES: [(f64, f64, f64); 5] = [
    (0.25, 0.25, 0.16),
    (0.75, 0.25, 0.16),
    (0.5, 0.5, 0.16),
    (0.25, 0.75, 0.16),
    (0.75, 0.75, 0.16),
];

/// Look up an example by name.
pub fn find(name: &str) -> Option<&'static Example> {
    EXAMPLES.iter().find(|e| e.name == name)
}

/// Largest side the generators produce.
pub const MAX_SIZE_PX: u32 = 4096;

/// Why an example could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExampleError {
    #[error("unknown example map `{name}`; known: {known}")]
    Unknown { name: String, known: String },
    #[error("size: {size} px is outside 1..={max}")]
    Size { size: u32, max: u32 },
}

/// Generate example `name` as a `size`×`size` PNG.
pub fn png(name: &str, size: u32) -> Result<Vec<u8>, ExampleError> {
    image(name, size).map(|img| encode_png(&img))
}

/// Generate example `name` as an image (gray for densities, RGB for directions).
pub fn image(name: &str, size: u32) -> Result<image::DynamicImage, ExampleError> {
    if size == 0 || size > MAX_SIZE_PX {
        return Err(ExampleError::Size {
            size,
            max: MAX_SIZE_PX,
        });
    }
    let ex = find(name).ok_or_else(|| ExampleError::Unknown {
        name: name.to_string(),
        known: EXAMPLES
            .iter()
            .map(|e| e.name)
            .collect::<Vec<_>>()
            .join(", "),
    })?;
    let s = size as f64;
    // Pixel centre in unit coordinates.
    let uv = move |i: u32, j: u32| ((i as f64 + 0.5) / s, (j as f64 + 0.5) / s);
    Ok(match ex.kind {
        ExampleKind::Density => {
            let f: Box<dyn Fn(f64, f64) -> f64> = match name {
                "flat" => Box::new(|_, _| 0.5),
                "gradient" => Box::new(|u, _| 0.1 + 0.9 * u),
                _ => Box::new(|u, v| if in_circle(u, v).is_some() { 0.8 } else { 0.3 }),
            };
            image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(size, size, |i, j| {
                let (u, v) = uv(i, j);
                image::Luma([(255.0 * (1.0 - f(u, v))).round() as u8])
            }))
        }
        ExampleKind::Direction => {
            let name = name.to_string();
            image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(size, size, |i, j| {
                let (u, v) = uv(i, j);
                image::Rgb(encode_direction(direction_at(&name, u, v), 0.0))
            }))
        }
    })
}

fn in_circle(u: f64, v: f64) -> Option<(f64, f64)> {
    CIRCLES.iter().find_map(|&(cx, cy, r)| {
        let (dx, dy) = (u - cx, v - cy);
        (dx * dx + dy * dy <= r * r).then_some((dx, dy))
    })
}

fn unit(x: f64, y: f64) -> Option<[f64; 2]> {
    let m = (x * x + y * y).sqrt();
    (m > 1e-9).then(|| [x / m, y / m])
}

fn direction_at(name: &str, u: f64, v: f64) -> Option<[f64; 2]> {
    let (dx, dy) = (u - 0.5, v - 0.5);
    match name {
        "horizontal" => Some([1.0, 0.0]),
        "vertical" => Some([0.0, 1.0]),
        "concentric" => unit(-dy, dx),
        "radial" => unit(dx, dy),
        "circles-tangent" => in_circle(u, v).and_then(|(dx, dy)| unit(-dy, dx)),
        _ => in_circle(u, v).and_then(|(dx, dy)| unit(dx, dy)),
    }
}

/// Polylines (closed, in mm) around the discs of the `circles` pattern, for
/// no-go boundaries: each disc's outline as a `segments`-gon scaled by
/// `scale` (1.0 = on the disc's rim).
pub fn circle_boundaries(
    fabric: super::FabricSize,
    segments: usize,
    scale: f64,
) -> Vec<Vec<[f64; 2]>> {
    let segments = segments.max(3);
    CIRCLES
        .iter()
        .map(|&(cx, cy, r)| {
            (0..=segments)
                .map(|k| {
                    let t = std::f64::consts::TAU * (k % segments) as f64 / segments as f64;
                    [
                        (cx + scale * r * t.cos()) * fabric.width_mm,
                        (cy + scale * r * t.sin()) * fabric.height_mm,
                    ]
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::{DecodeLimits, DensityMap, DirectionMap, FabricSize};
    use super::*;

    #[test]
    fn every_example_decodes_as_its_kind() {
        for ex in EXAMPLES {
            let bytes = png(ex.name, 32).unwrap();
            let fab = FabricSize::default();
            match ex.kind {
                ExampleKind::Density => {
                    DensityMap::from_png(&bytes, fab, &DecodeLimits::default()).unwrap();
                }
                ExampleKind::Direction => {
                    DirectionMap::from_png(&bytes, fab, &DecodeLimits::default()).unwrap();
                }
            }
        }
    }

    #[test]
    fn gradient_ramps_left_to_right() {
        let m = DensityMap::from_png(
            &png("gradient", 100).unwrap(),
            FabricSize::default(),
            &DecodeLimits::default(),
        )
        .unwrap();
        assert!((m.sample(0.0, 50.0) - 0.1045).abs() < 0.01);
        assert!((m.sample(100.0, 50.0) - 0.9955).abs() < 0.01);
        assert!((m.mean() - 0.55).abs() < 0.01);
    }

    #[test]
    fn concentric_is_tangent_and_circles_tangent_is_blue_outside() {
        let fab = FabricSize::default();
        let m = DirectionMap::from_png(
            &png("concentric", 64).unwrap(),
            fab,
            &DecodeLimits::default(),
        )
        .unwrap();
        let a = m.sample(80.0, 50.0).axis.unwrap();
        assert!(a[1].abs() > 0.99, "{a:?}");
        let m = DirectionMap::from_png(
            &png("circles-tangent", 64).unwrap(),
            fab,
            &DecodeLimits::default(),
        )
        .unwrap();
        assert_eq!(m.sample(50.0, 2.0).axis, None);
        // Right of the centre disc's centre the tangent is vertical.
        let a = m.sample(58.0, 50.0).axis.unwrap();
        assert!(a[1].abs() > 0.95, "{a:?}");
    }

    #[test]
    fn bad_names_and_sizes_are_refused() {
        assert!(matches!(png("nope", 10), Err(ExampleError::Unknown { .. })));
        assert!(matches!(png("flat", 0), Err(ExampleError::Size { .. })));
        assert!(matches!(
            png("flat", 100_000),
            Err(ExampleError::Size { .. })
        ));
    }
}

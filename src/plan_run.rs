//! One plan run from uploaded bytes to every file of the plan: decode and
//! check the maps and parameters ([`PlanInputs::decode`]), plan
//! ([`PlanInputs::plan`]), and render the representations ([`render`]):
//! plan.json, preview.png, reversed-map.png and the machine files.
//!
//! Shared by the synchronous `POST /v1/plans` and the `plan` job kind so both
//! validate and render the same way. Not here: HTTP, JSON request shapes,
//! storage, or the planning itself (`pipeline`).

use crate::export::{ExportConfig, ExportError, Format, export_many};
use crate::maps::{DecodeLimits, DensityMap, DirectionMap, MapError};
use crate::pipeline::{PlanDocument, PlanError, PlanParams, plan};
use std::sync::atomic::AtomicBool;

/// Side of preview.png, px.
pub const PREVIEW_PX: u32 = 1024;

/// Decoded, checked inputs of one plan.
#[derive(Debug, Clone)]
pub struct PlanInputs {
    pub density: DensityMap,
    pub direction: Option<DirectionMap>,
    /// The parameters, `fabric_mm` being the maps' fabric.
    pub params: PlanParams,
    /// Why a map looks like the other kind (a swapped upload), if it does:
    /// the plan goes on with the maps as given (`maps::DensityMap::from_png_noted`).
    pub density_note: Option<String>,
    pub direction_note: Option<String>,
}

/// Why the inputs were refused. Each names the part (`density`,
/// `direction`) or the parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("{0}")]
    Map(#[from] MapError),
    #[error("density map: the map is white everywhere (density 0), there is nothing to stitch")]
    EmptyDensity,
    #[error("{0}")]
    Params(#[from] PlanError),
}

impl InputError {
    /// Where the error is: `density`, `direction`, or the parameter's path
    /// inside the plan parameters (`points`, `limits.max_stitch_mm`,
    /// `boundaries[2]`, `fabric_mm`).
    pub fn field(&self) -> String {
        use crate::planning::PlanningError as P;
        match self {
            InputError::Map(MapError::Fabric(_)) => "fabric_mm".into(),
            InputError::Map(m) => map_kind(m).to_string(),
            InputError::EmptyDensity => "density".into(),
            InputError::Params(p) => match p {
                PlanError::Invalid { field, .. } => (*field).into(),
                PlanError::TargetUnreachable { .. } => "target_scr".into(),
                PlanError::Planning(P::OutOfRange { field, .. }) => (*field).into(),
                PlanError::Planning(P::Limits(l)) => format!("limits.{}", l.field),
                PlanError::Planning(P::DegreeCap { .. }) => "limits.max_penetrations".into(),
                PlanError::Planning(P::Boundary(b)) => boundary_field(b),
                PlanError::Planning(P::TooManyPoints { .. } | P::NoPoints) => "points".into(),
                _ => String::new(),
            },
        }
    }

    /// The limit the input broke, in words, when there is one.
    pub fn limit(&self) -> Option<String> {
        use crate::planning::{BoundaryError as B, PlanningError as P};
        match self {
            InputError::Map(m) => match m {
                MapError::TooManyBytes { limit, .. } => Some(format!("{limit} bytes")),
                MapError::TooLarge {
                    max_width,
                    max_height,
                    ..
                } => Some(format!("{max_width}x{max_height} px")),
                MapError::AllocationLimit { limit, .. } => {
                    Some(format!("{limit} bytes of decoder allocation"))
                }
                MapError::Fabric(_) => Some(format!(
                    "each side in [{}, {}] mm",
                    crate::maps::FabricSize::MIN_SIDE_MM,
                    crate::maps::FabricSize::MAX_SIDE_MM
                )),
                _ => None,
            },
            InputError::EmptyDensity => Some("some pixel darker than white".into()),
            InputError::Params(p) => match p {
                PlanError::Invalid { field, .. } => match *field {
                    "points" => Some(format!("1..={}", crate::pipeline::MAX_POINTS)),
                    "omega" => {
                        Some("[0, 1]; at most one of omega, target_scr, omega_from_blue".into())
                    }
                    "target_scr" => Some(format!("[0, {}]", crate::pipeline::MAX_TARGET_SCR)),
                    "fabric_mm" => Some(format!(
                        "each side in [{}, {}] mm",
                        crate::maps::FabricSize::MIN_SIDE_MM,
                        crate::maps::FabricSize::MAX_SIDE_MM
                    )),
                    _ => None,
                },
                PlanError::TargetUnreachable { lo, hi, .. } => {
                    Some(format!("{lo:.3}..{hi:.3} on these maps"))
                }
                PlanError::Planning(P::OutOfRange { range, .. }) => Some((*range).into()),
                PlanError::Planning(P::Limits(l)) => Some(l.range()),
                PlanError::Planning(P::Boundary(b)) => Some(match b {
                    B::TooFewPoints { .. } => "at least 2 points per polyline".into(),
                    B::NotFinite { .. } => "finite coordinates".into(),
                    B::OutOfRange { .. } => {
                        format!("±{} mm", crate::planning::boundary::MAX_COORDINATE_MM)
                    }
                    B::SelfIntersecting { .. } => "no self-intersection".into(),
                    B::TooMany { what, limit, .. } => format!("{limit} {what}"),
                    B::TooDense { limit } => format!("{limit} pairs of nearby segments"),
                }),
                PlanError::Planning(P::TooManyPoints { limit, .. }) => Some(format!("1..={limit}")),
                _ => None,
            },
        }
    }
}

fn map_kind(m: &MapError) -> crate::maps::MapKind {
    use crate::maps::MapKind;
    match m {
        MapError::TooManyBytes { map, .. }
        | MapError::NotPng { map }
        | MapError::TooLarge { map, .. }
        | MapError::AllocationLimit { map, .. }
        | MapError::Corrupt { map, .. }
        | MapError::Empty { map, .. }
        | MapError::WrongLength { map, .. }
        | MapError::BadValue { map, .. } => *map,
        MapError::Fabric(_) => MapKind::Density,
    }
}

fn boundary_field(b: &crate::planning::BoundaryError) -> String {
    use crate::planning::BoundaryError as B;
    match b {
        B::TooFewPoints { polyline, .. } | B::SelfIntersecting { polyline, .. } => {
            format!("boundaries[{polyline}]")
        }
        B::NotFinite {
            polyline, point, ..
        }
        | B::OutOfRange {
            polyline, point, ..
        } => format!("boundaries[{polyline}][{point}]"),
        B::TooMany { .. } | B::TooDense { .. } => "boundaries".into(),
    }
}

impl PlanInputs {
    /// Decode the maps over `params.fabric_mm` under `limits` and check the
    /// parameters. Every error a client could fix is found here, before
    /// any planning.
    pub fn decode(
        density_png: &[u8],
        direction_png: Option<&[u8]>,
        params: &PlanParams,
        limits: &DecodeLimits,
    ) -> Result<PlanInputs, InputError> {
        let fabric = params.fabric_mm;
        fabric.validate().map_err(|e| PlanError::Invalid {
            field: "fabric_mm",
            message: crate::fields::say_once(&["fabric_mm"], e),
        })?;
        let (density, density_note) = DensityMap::from_png_noted(density_png, fabric, limits)?;
        if density.values().iter().all(|&r| r <= 0.0) {
            return Err(InputError::EmptyDensity);
        }
        let (direction, direction_note) = match direction_png {
            Some(b) => {
                let (map, note) = DirectionMap::from_png_noted(b, fabric, limits)?;
                (Some(map), note)
            }
            None => (None, None),
        };
        let mut params = params.clone();
        params.fabric_mm = density.fabric();
        params.validate()?;
        Ok(PlanInputs {
            density,
            direction,
            params,
            density_note,
            direction_note,
        })
    }

    /// Plan (polls `cancel`; [`PlanError::Cancelled`] when it is raised).
    pub fn plan(&self, cancel: &AtomicBool) -> Result<PlanDocument, PlanError> {
        plan(&self.density, self.direction.as_ref(), &self.params, cancel)
    }
}

/// One rendered representation of a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanFile {
    /// File name, e.g. `stitches.dst`.
    pub name: String,
    pub media_type: &'static str,
    pub bytes: Vec<u8>,
}

/// A machine file that was not written, and why (the plan still stands).
#[derive(Debug, Clone, PartialEq)]
pub struct RefusedFile {
    pub name: String,
    pub format: Format,
    pub error: ExportError,
}

impl RefusedFile {
    /// Why the file was refused, told as a client of the service or of a
    /// plan job can act on it. The library's message ends in how its
    /// callers override the check (`allow_limit_violations`), which the
    /// service does not offer: a machine file that breaks a limit is never
    /// served.
    pub fn advice(&self) -> String {
        self.error.plan_advice("params.limits")
    }
}

/// Everything rendered for a plan.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanFiles {
    pub files: Vec<PlanFile>,
    pub refused: Vec<RefusedFile>,
}

/// File name of a machine format's representation.
pub fn stitches_name(format: Format) -> String {
    format!("stitches.{}", format.extension())
}

/// Render plan.json, preview.png, reversed-map.png (when a direction map
/// was given) and the machine files in `formats`, exported under the
/// plan's own machine limits. A refused export does not stop the others.
pub fn render(
    doc: &PlanDocument,
    direction: Option<&DirectionMap>,
    formats: &[Format],
) -> PlanFiles {
    let mut out = PlanFiles::default();
    out.files.push(PlanFile {
        name: "plan.json".into(),
        media_type: "application/json",
        bytes: doc.to_json(),
    });
    out.files.push(PlanFile {
        name: "preview.png".into(),
        media_type: "image/png",
        bytes: doc.preview_png(PREVIEW_PX),
    });
    if let Some(dir) = direction {
        out.files.push(PlanFile {
            name: "reversed-map.png".into(),
            media_type: "image/png",
            bytes: doc.reversed_map_png(dir),
        });
    }
    // As `anistitch plan --dst` and `anistitch export` write them.
    let cfg = ExportConfig::for_fabric(
        doc.fabric_mm.width_mm,
        doc.fabric_mm.height_mm,
        doc.params.limits,
        &stitches_name(Format::Dst),
    );
    // One conversion and one safety report for every format.
    let written = match export_many(&doc.needle_events, formats, &cfg) {
        Ok(per_format) => per_format,
        Err(error) => formats.iter().map(|_| Err(error.clone())).collect(),
    };
    for (&format, result) in formats.iter().zip(written) {
        let name = stitches_name(format);
        match result {
            Ok(e) => out.files.push(PlanFile {
                name,
                media_type: format.media_type(),
                bytes: e.bytes,
            }),
            Err(error) => out.refused.push(RefusedFile {
                name,
                format,
                error,
            }),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maps::examples;

    #[test]
    fn decode_refuses_by_part_and_renders_every_file() {
        let limits = DecodeLimits::default();
        let flat = examples::png("flat", 8).unwrap();
        let params = PlanParams {
            points: 200,
            seed: 3,
            ..Default::default()
        };
        assert!(matches!(
            PlanInputs::decode(b"not a png", None, &params, &limits),
            Err(InputError::Map(MapError::NotPng { .. }))
        ));
        assert!(matches!(
            PlanInputs::decode(&flat, Some(b"nope"), &params, &limits),
            Err(InputError::Map(MapError::NotPng {
                map: crate::maps::MapKind::Direction
            }))
        ));
        let bad = PlanParams {
            radius_mm: -1.0,
            ..params.clone()
        };
        assert!(matches!(
            PlanInputs::decode(&flat, None, &bad, &limits),
            Err(InputError::Params(_))
        ));
        let dir = examples::png("horizontal", 8).unwrap();
        let inputs = PlanInputs::decode(&flat, Some(&dir), &params, &limits).unwrap();
        let doc = inputs.plan(&AtomicBool::new(false)).unwrap();
        let files = render(&doc, inputs.direction.as_ref(), &Format::ALL);
        let names: Vec<&str> = files.files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "plan.json",
                "preview.png",
                "reversed-map.png",
                "stitches.dst",
                "stitches.pes",
                "stitches.exp",
                "stitches.jef",
                "stitches.csv",
                "stitches.svg"
            ]
        );
        assert!(files.refused.is_empty());
        let dst = &files.files[3].bytes;
        let design = crate::export::dst::read(dst).unwrap();
        assert_eq!(
            design.record_counts().stitch_records,
            doc.stats.needle.stitches
        );
    }
}

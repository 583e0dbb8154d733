//! The needle-event vocabulary shared by the walk, analysis and export.
//!
//! A needle path is a list of [`NeedleEvent`]s in millimetres in the library
//! frame (origin at the fabric's top-left corner, x right, y down). Each event
//! moves the needle to (x, y); its kind says how: sewn (stitch), carried
//! without sewing (jump), or carried after cutting the thread (trim, which
//! moves like a jump). Machine frames (0.1 mm units, +y up, hoop centre) are
//! the exporters' business, not this module's.
//!
//! Also here: [`MachineLimits`], the machine's physical limits that the walk
//! enforces and the exporters check.

use serde::{Deserialize, Serialize};

/// How the needle reaches an event's position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeedleKind {
    /// Penetrate the fabric at (x, y), sewing thread from the previous position.
    Stitch,
    /// Move the frame to (x, y) without penetrating.
    Jump,
    /// Cut the thread at the current position, then move to (x, y) unsewn.
    Trim,
    /// Stop for a thread colour change, then move to (x, y) unsewn.
    ColorChange,
}

/// One needle event: move to (x, y) mm, in the way `kind` says.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NeedleEvent {
    pub kind: NeedleKind,
    pub x: f64,
    pub y: f64,
}

impl NeedleEvent {
    pub fn stitch(x: f64, y: f64) -> Self {
        NeedleEvent {
            kind: NeedleKind::Stitch,
            x,
            y,
        }
    }
    pub fn jump(x: f64, y: f64) -> Self {
        NeedleEvent {
            kind: NeedleKind::Jump,
            x,
            y,
        }
    }
    pub fn trim(x: f64, y: f64) -> Self {
        NeedleEvent {
            kind: NeedleKind::Trim,
            x,
            y,
        }
    }
}

/// Physical limits of the embroidery machine. Defaults are safe for common
/// machines: one DST record per stitch (12.1 mm), no stitch under 0.5 mm
/// (shorter ones break thread), a hoop of 100 × 100 mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MachineLimits {
    /// Longest stitch in mm; longer moves become jumps or are split.
    pub max_stitch_mm: f64,
    /// Shortest stitch in mm.
    pub min_stitch_mm: f64,
    /// Most needle penetrations allowed within `hole_radius_mm` of one point.
    pub max_penetrations: u32,
    /// Radius within which penetrations count as the same hole, in mm.
    pub hole_radius_mm: f64,
    /// Hoop width in mm (the design is centred in it).
    pub hoop_width_mm: f64,
    /// Hoop height in mm.
    pub hoop_height_mm: f64,
}

impl Default for MachineLimits {
    fn default() -> Self {
        MachineLimits {
            max_stitch_mm: 12.1,
            min_stitch_mm: 0.5,
            max_penetrations: 8,
            hole_radius_mm: 0.3,
            hoop_width_mm: 100.0,
            hoop_height_mm: 100.0,
        }
    }
}

/// The most a stitch's length, or the distance of two penetrations, can
/// change when a machine file rounds both ends to its 0.1 mm grid
/// (0.05 mm per axis at each end: 0.1·√2 mm). The walk plans that far
/// inside the limits so that the file it becomes keeps them too.
pub const GRID_ROUNDING_MM: f64 = 0.1 * std::f64::consts::SQRT_2;

/// A machine limit out of its range: `min..=max`, or `min..<max` when
/// `max` is excluded (the shortest stitch must be shorter than the longest).
#[derive(Debug, Clone, PartialEq)]
pub struct LimitError {
    pub field: &'static str,
    pub value: f64,
    pub min: f64,
    pub max: f64,
    pub max_excluded: bool,
    /// Why the range is what it is, when that is not plain.
    pub why: Option<&'static str>,
}

impl LimitError {
    /// The allowed range, as the message writes it.
    pub fn range(&self) -> String {
        let op = if self.max_excluded { "<" } else { "=" };
        format!("{}..{op}{}", self.min, self.max)
    }
}

impl std::fmt::Display for LimitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} is outside the allowed range {}",
            self.field,
            self.value,
            self.range()
        )?;
        if self.max_excluded {
            write!(f, " (it must be below max_stitch_mm)")?;
        }
        if let Some(why) = self.why {
            write!(f, " ({why})")?;
        }
        Ok(())
    }
}

impl std::error::Error for LimitError {}

impl MachineLimits {
    /// Check every field against its physically meaningful range.
    pub fn validate(&self) -> Result<(), LimitError> {
        let check = |field, value: f64, min, max| {
            if value.is_finite() && value >= min && value <= max {
                Ok(())
            } else {
                Err(LimitError {
                    field,
                    value,
                    min,
                    max,
                    max_excluded: false,
                    why: None,
                })
            }
        };
        check("max_stitch_mm", self.max_stitch_mm, 0.5, 12.7)?;
        check("min_stitch_mm", self.min_stitch_mm, 0.0, 5.0)?;
        if self.min_stitch_mm >= self.max_stitch_mm {
            return Err(LimitError {
                field: "min_stitch_mm",
                value: self.min_stitch_mm,
                min: 0.0,
                max: self.max_stitch_mm,
                max_excluded: true,
                why: None,
            });
        }
        check(
            "max_penetrations",
            self.max_penetrations as f64,
            1.0,
            1000.0,
        )?;
        check("hole_radius_mm", self.hole_radius_mm, 0.0, 5.0)?;
        check("hoop_width_mm", self.hoop_width_mm, 10.0, 2000.0)?;
        check("hoop_height_mm", self.hoop_height_mm, 10.0, 2000.0)?;
        Ok(())
    }

    /// [`validate`](Self::validate), and that a needle path can be planned
    /// to keep these limits in a machine file: any move longer than the
    /// longest stitch must split into stitches no shorter than the
    /// shortest, each planned [`GRID_ROUNDING_MM`] inside its limit, so
    /// `min_stitch_mm + r <= (max_stitch_mm - r) / 2`.
    pub fn validate_for_planning(&self) -> Result<(), LimitError> {
        self.validate()?;
        let max_min = ((self.max_stitch_mm - 3.0 * GRID_ROUNDING_MM) / 2.0).max(0.0);
        if self.min_stitch_mm > 0.0 && self.min_stitch_mm > max_min {
            return Err(LimitError {
                field: "min_stitch_mm",
                value: self.min_stitch_mm,
                min: 0.0,
                // Shown to 0.01 mm, rounded down so the range shown is safe.
                max: (max_min * 100.0).floor() / 100.0,
                max_excluded: false,
                why: Some(
                    "a move longer than max_stitch_mm is split in stitches that must each stay \
                     over min_stitch_mm once rounded to the machine's 0.1 mm grid: \
                     max_stitch_mm must be at least 2 × min_stitch_mm + 0.43 mm",
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_ranges_refuse_nonsense() {
        MachineLimits::default().validate().unwrap();
        let bad = MachineLimits {
            max_stitch_mm: f64::NAN,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "max_stitch_mm");
        let bad = MachineLimits {
            min_stitch_mm: 13.0,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "min_stitch_mm");
    }

    #[test]
    fn events_serialise_with_snake_case_kinds() {
        let s = serde_json::to_string(&NeedleEvent::trim(1.0, 2.5)).unwrap();
        assert_eq!(s, r#"{"kind":"trim","x":1.0,"y":2.5}"#);
    }
}

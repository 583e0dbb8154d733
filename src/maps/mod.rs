//! Density and direction maps: decoding PNG bytes into fields over the fabric.
//!
//! A map is a grid of pixels covering a fabric rectangle in millimetres
//! (origin top-left, x right, y down). Pixel (i, j) covers its cell of that
//! rectangle and its value sits at the cell centre; lookups between centres
//! are bilinear. Density and direction maps may differ in resolution.
//!
//! This module is not a file reader: it takes bytes. It knows nothing of
//! sampling, stitches or HTTP. Decoding is bounded ([`DecodeLimits`]) so a
//! decompression bomb is refused from its header, before any allocation.

pub mod examples;

use std::fmt;
use std::io::Cursor;

/// Which map an error or a value belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapKind {
    Density,
    Direction,
}

impl fmt::Display for MapKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MapKind::Density => "density",
            MapKind::Direction => "direction",
        })
    }
}

/// Why a map could not be built. Each variant names the map, the limit and
/// the offending value, so a caller can report it without further context.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapError {
    #[error(
        "{map} map: input is {size} bytes, more than the limit of {limit} bytes; send a smaller PNG"
    )]
    TooManyBytes {
        map: MapKind,
        size: usize,
        limit: usize,
    },
    #[error("{map} map: not a PNG (the data does not start with the PNG signature)")]
    NotPng { map: MapKind },
    #[error(
        "{map} map: {width}x{height} pixels exceeds the limit of {max_width}x{max_height}; downscale the image"
    )]
    TooLarge {
        map: MapKind,
        width: u32,
        height: u32,
        max_width: u32,
        max_height: u32,
    },
    #[error("{map} map: decoding would allocate more than the limit of {limit} bytes")]
    AllocationLimit { map: MapKind, limit: u64 },
    #[error("{map} map: the PNG is corrupt or truncated: {reason}")]
    Corrupt { map: MapKind, reason: String },
    #[error("{map} map: the image has no pixels ({width}x{height})")]
    Empty {
        map: MapKind,
        width: u32,
        height: u32,
    },
    #[error("{map} map: {len} values given for {width}x{height} pixels")]
    WrongLength {
        map: MapKind,
        len: usize,
        width: u32,
        height: u32,
    },
    #[error("{map} map: value {value} at pixel {index} is not finite or outside [0, 1]")]
    BadValue {
        map: MapKind,
        index: usize,
        value: f64,
    },
    #[error(transparent)]
    Fabric(#[from] FabricError),
}

/// An invalid fabric rectangle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "fabric_mm: {width_mm}x{height_mm} mm is not a valid size; each side must be finite, >= {min} and <= {max} mm",
    min = FabricSize::MIN_SIDE_MM,
    max = FabricSize::MAX_SIDE_MM
)]
pub struct FabricError {
    pub width_mm: f64,
    pub height_mm: f64,
}

/// The fabric rectangle a map covers, in millimetres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FabricSize {
    pub width_mm: f64,
    pub height_mm: f64,
}

impl Default for FabricSize {
    fn default() -> Self {
        FabricSize {
            width_mm: 100.0,
            height_mm: 100.0,
        }
    }
}

impl FabricSize {
    /// Largest side accepted: larger than any embroidery hoop by far, small
    /// enough that geometry in f64 mm stays exact to well below a DST unit.
    pub const MAX_SIDE_MM: f64 = 10_000.0;
    /// Smallest side accepted: one DST unit, the step of every machine
    /// format. A smaller fabric holds no two distinct needle positions,
    /// and sides like 1e-300 mm underflowed the density's area arithmetic
    /// into "the map is white everywhere".
    pub const MIN_SIDE_MM: f64 = 0.1;

    /// A checked fabric size.
    pub fn new(width_mm: f64, height_mm: f64) -> Result<Self, FabricError> {
        let ok = |v: f64| (Self::MIN_SIDE_MM..=Self::MAX_SIDE_MM).contains(&v);
        if ok(width_mm) && ok(height_mm) {
            Ok(FabricSize {
                width_mm,
                height_mm,
            })
        } else {
            Err(FabricError {
                width_mm,
                height_mm,
            })
        }
    }

    /// Re-check a size that came from deserialisation.
    pub fn validate(&self) -> Result<(), FabricError> {
        Self::new(self.width_mm, self.height_mm).map(|_| ())
    }

    pub fn area_mm2(&self) -> f64 {
        self.width_mm * self.height_mm
    }

    /// True when (x, y) lies strictly inside the rectangle.
    pub fn contains_strictly(&self, x: f64, y: f64) -> bool {
        x > 0.0 && y > 0.0 && x < self.width_mm && y < self.height_mm
    }
}

impl std::str::FromStr for FabricSize {
    type Err = String;
    /// Parses `100x80` (width x height in mm) or `100` (a square).
    fn from_str(s: &str) -> Result<Self, String> {
        let parse = |t: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("`{s}` is not WIDTHxHEIGHT in mm (for example 100x100)"))
        };
        let (w, h) = match s.split_once(['x', 'X', '×']) {
            Some((a, b)) => (parse(a)?, parse(b)?),
            None => {
                let v = parse(s)?;
                (v, v)
            }
        };
        FabricSize::new(w, h).map_err(|e| e.to_string())
    }
}

/// Bounds on decoding untrusted PNG bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeLimits {
    pub max_bytes: usize,
    pub max_width: u32,
    pub max_height: u32,
    pub max_alloc: u64,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        DecodeLimits {
            max_bytes: 32 * 1024 * 1024,
            max_width: 8192,
            max_height: 8192,
            max_alloc: 256 * 1024 * 1024,
        }
    }
}

/// Pixels as linear RGBA in [0, 1], whatever the PNG's colour type and depth.
struct Rgba {
    width: u32,
    height: u32,
    px: Vec<[f32; 4]>,
}

/// Why the decoded pixels look like the other kind of map, if they do:
/// a density map is grey, a direction map is coloured (n in red and
/// green). Catches swapped uploads and arguments. A heuristic, so never an
/// error by itself (a vivid photo is a valid density map): `simulate`
/// refuses on it, planning reports it as a note. Transparent pixels are
/// not counted; thresholds are in 8-bit steps of max − min channel.
fn kind_note(img: &Rgba, want: MapKind) -> Option<String> {
    let chroma = |p: &[f32; 4]| {
        let hi = p[0].max(p[1]).max(p[2]);
        let lo = p[0].min(p[1]).min(p[2]);
        f64::from(hi - lo) * 255.0
    };
    // One pass, no copy: this runs on every decoded map.
    let (mut opaque, mut grey, mut coloured) = (0usize, 0usize, 0usize);
    for p in img.px.iter().filter(|p| p[3] >= 0.5) {
        let c = chroma(p);
        opaque += 1;
        grey += usize::from(c <= 2.5);
        coloured += usize::from(c > 60.0);
    }
    if opaque == 0 {
        return None;
    }
    match want {
        MapKind::Direction => (grey == opaque).then(|| {
            "this is a grey image, which is a density map; a direction map is RGB with n = 2·(r, g)/255 − 1".to_string()
        }),
        MapKind::Density => (coloured * 2 > opaque).then(|| {
            format!(
                "{}% of the pixels are strongly coloured: this looks like a direction map; a density map is grey (dark = dense)",
                100 * coloured / opaque
            )
        }),
    }
}

fn decode_png(bytes: &[u8], map: MapKind, limits: &DecodeLimits) -> Result<Rgba, MapError> {
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    if bytes.len() > limits.max_bytes {
        return Err(MapError::TooManyBytes {
            map,
            size: bytes.len(),
            limit: limits.max_bytes,
        });
    }
    if !bytes.starts_with(&SIGNATURE) {
        return Err(MapError::NotPng { map });
    }
    // The IHDR chunk always comes first: refuse a declared bomb from it
    // before the decoder sees the data.
    if bytes.len() >= 24 && &bytes[12..16] == b"IHDR" {
        let width = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
        let height = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
        if width > limits.max_width || height > limits.max_height {
            return Err(MapError::TooLarge {
                map,
                width,
                height,
                max_width: limits.max_width,
                max_height: limits.max_height,
            });
        }
    }
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
    let mut lim = image::Limits::default();
    lim.max_image_width = Some(limits.max_width);
    lim.max_image_height = Some(limits.max_height);
    lim.max_alloc = Some(limits.max_alloc);
    reader.limits(lim.clone());
    // Read the header first: a bomb is refused from its declared size.
    let (width, height) = match reader.into_dimensions() {
        Ok(d) => d,
        Err(e) => return Err(image_error(map, e, limits)),
    };
    if width > limits.max_width || height > limits.max_height {
        return Err(MapError::TooLarge {
            map,
            width,
            height,
            max_width: limits.max_width,
            max_height: limits.max_height,
        });
    }
    if width == 0 || height == 0 {
        return Err(MapError::Empty { map, width, height });
    }
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
    reader.limits(lim);
    let img = reader.decode().map_err(|e| image_error(map, e, limits))?;
    let rgba = img.into_rgba32f();
    let px = rgba.pixels().map(|p| p.0).collect();
    Ok(Rgba { width, height, px })
}

fn image_error(map: MapKind, e: image::ImageError, limits: &DecodeLimits) -> MapError {
    match e {
        image::ImageError::Limits(l) => match l.kind() {
            image::error::LimitErrorKind::DimensionError => MapError::TooLarge {
                map,
                width: 0,
                height: 0,
                max_width: limits.max_width,
                max_height: limits.max_height,
            },
            _ => MapError::AllocationLimit {
                map,
                limit: limits.max_alloc,
            },
        },
        other => MapError::Corrupt {
            map,
            reason: other.to_string(),
        },
    }
}

/// Bilinear weights for a lookup at fabric point (x, y) on a w×h grid:
/// pixel centres sit at ((i + ½)·w_mm/w, (j + ½)·h_mm/h); outside the outer
/// centres the edge value is held (clamp to edge).
pub(crate) fn bilinear(fabric: &FabricSize, w: u32, h: u32, x: f64, y: f64) -> [(usize, f64); 4] {
    let fx = (x / fabric.width_mm * w as f64 - 0.5).clamp(0.0, (w - 1) as f64);
    let fy = (y / fabric.height_mm * h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
    let fx = if fx.is_finite() { fx } else { 0.0 };
    let fy = if fy.is_finite() { fy } else { 0.0 };
    let i0 = (fx.floor() as u32).min(w - 1);
    let j0 = (fy.floor() as u32).min(h - 1);
    let i1 = (i0 + 1).min(w - 1);
    let j1 = (j0 + 1).min(h - 1);
    let tx = fx - i0 as f64;
    let ty = fy - j0 as f64;
    let idx = |i: u32, j: u32| (j as usize) * (w as usize) + i as usize;
    [
        (idx(i0, j0), (1.0 - tx) * (1.0 - ty)),
        (idx(i1, j0), tx * (1.0 - ty)),
        (idx(i0, j1), (1.0 - tx) * ty),
        (idx(i1, j1), tx * ty),
    ]
}

/// Stitch density ρ ∈ [0, 1] over the fabric; dark pixels are dense.
#[derive(Debug, Clone, PartialEq)]
pub struct DensityMap {
    width: u32,
    height: u32,
    fabric: FabricSize,
    rho: Vec<f64>,
}

impl DensityMap {
    /// Decode a PNG: ρ = (255 − gray)/255 with gray the Rec. 709 luma.
    /// Transparent pixels count as white (nothing to sew), which is what a
    /// designer drawing on a transparent layer means.
    pub fn from_png(
        bytes: &[u8],
        fabric: FabricSize,
        limits: &DecodeLimits,
    ) -> Result<Self, MapError> {
        Self::from_png_noted(bytes, fabric, limits).map(|(m, _)| m)
    }

    /// [`Self::from_png`], and a note when the image looks like a
    /// direction map (mostly strongly coloured pixels).
    pub fn from_png_noted(
        bytes: &[u8],
        fabric: FabricSize,
        limits: &DecodeLimits,
    ) -> Result<(Self, Option<String>), MapError> {
        fabric.validate()?;
        let img = decode_png(bytes, MapKind::Density, limits)?;
        let note = kind_note(&img, MapKind::Density);
        let rho = img
            .px
            .iter()
            .map(|[r, g, b, a]| {
                let luma = 0.2126 * *r as f64 + 0.7152 * *g as f64 + 0.0722 * *b as f64;
                let a = *a as f64;
                let gray = a * luma + (1.0 - a);
                (1.0 - gray).clamp(0.0, 1.0)
            })
            .collect();
        let map = DensityMap {
            width: img.width,
            height: img.height,
            fabric,
            rho,
        };
        Ok((map, note))
    }

    /// A map from row-major ρ values (y down).
    pub fn from_values(
        width: u32,
        height: u32,
        rho: Vec<f64>,
        fabric: FabricSize,
    ) -> Result<Self, MapError> {
        fabric.validate()?;
        if width == 0 || height == 0 {
            return Err(MapError::Empty {
                map: MapKind::Density,
                width,
                height,
            });
        }
        if rho.len() != width as usize * height as usize {
            return Err(MapError::WrongLength {
                map: MapKind::Density,
                len: rho.len(),
                width,
                height,
            });
        }
        if let Some((index, &value)) = rho
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && (0.0..=1.0).contains(*v)))
        {
            return Err(MapError::BadValue {
                map: MapKind::Density,
                index,
                value,
            });
        }
        Ok(DensityMap {
            width,
            height,
            fabric,
            rho,
        })
    }

    /// A constant map of one pixel.
    pub fn uniform(rho: f64, fabric: FabricSize) -> Result<Self, MapError> {
        Self::from_values(1, 1, vec![rho], fabric)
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
    /// Row-major ρ values, y down.
    pub fn values(&self) -> &[f64] {
        &self.rho
    }
    /// ρ of pixel (i, j).
    pub fn pixel(&self, i: u32, j: u32) -> f64 {
        self.rho[j as usize * self.width as usize + i as usize]
    }
    /// Mean ρ over all pixels.
    pub fn mean(&self) -> f64 {
        self.rho.iter().sum::<f64>() / self.rho.len() as f64
    }
    /// Bilinear ρ at fabric point (x, y) in mm.
    pub fn sample(&self, x: f64, y: f64) -> f64 {
        bilinear(&self.fabric, self.width, self.height, x, y)
            .iter()
            .map(|&(k, w)| w * self.rho[k])
            .sum()
    }
    /// The same map re-described over another fabric rectangle.
    pub fn with_fabric(mut self, fabric: FabricSize) -> Result<Self, MapError> {
        fabric.validate()?;
        self.fabric = fabric;
        Ok(self)
    }
    /// Encode as an 8-bit gray PNG (gray = 255·(1 − ρ)).
    pub fn to_png(&self) -> Vec<u8> {
        let img = image::GrayImage::from_fn(self.width, self.height, |i, j| {
            image::Luma([(255.0 * (1.0 - self.pixel(i, j))).round() as u8])
        });
        encode_png(&image::DynamicImage::ImageLuma8(img))
    }
}

/// The preferred stitch axis at a point, or none (isotropic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Direction {
    /// Unit axis (n and −n are the same); `None` where no direction is wanted.
    pub axis: Option<[f64; 2]>,
    /// Per-pixel ω ∈ [0, 1] from the blue channel (0 anisotropic, 1 isotropic).
    pub omega: f64,
}

/// Preferred stitch directions over the fabric (thesis §3.1.4).
///
/// Directions are axes, so they are stored and interpolated in the
/// double-angle form d = |n|·(cos 2θ, sin 2θ): bilinear interpolation of n
/// itself would cancel n against −n. Isotropic pixels store d = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionMap {
    width: u32,
    height: u32,
    fabric: FabricSize,
    double_angle: Vec<[f64; 2]>,
    omega: Vec<f64>,
}

impl DirectionMap {
    /// Raw |n| below this is "near 0": no preferred direction. (128,128) is
    /// |n| ≈ 0.0055; a deliberate direction is ≥ 0.5 in any sane map.
    pub const ISOTROPIC_BELOW: f64 = 0.1;

    /// Decode a PNG: n = (2r/255 − 1, 2g/255 − 1) renormalised, in image
    /// axes (x right, y down). Isotropic where |n| < [`Self::ISOTROPIC_BELOW`],
    /// where b = 255 or where the pixel is transparent. ω = b/255.
    pub fn from_png(
        bytes: &[u8],
        fabric: FabricSize,
        limits: &DecodeLimits,
    ) -> Result<Self, MapError> {
        Self::from_png_noted(bytes, fabric, limits).map(|(m, _)| m)
    }

    /// [`Self::from_png`], and a note when the image looks like a density
    /// map (grey everywhere).
    pub fn from_png_noted(
        bytes: &[u8],
        fabric: FabricSize,
        limits: &DecodeLimits,
    ) -> Result<(Self, Option<String>), MapError> {
        fabric.validate()?;
        let img = decode_png(bytes, MapKind::Direction, limits)?;
        let note = kind_note(&img, MapKind::Direction);
        let mut double_angle = Vec::with_capacity(img.px.len());
        let mut omega = Vec::with_capacity(img.px.len());
        for [r, g, b, a] in &img.px {
            let (r, g, b, a) = (*r as f64, *g as f64, *b as f64, *a as f64);
            let blue255 = (b * 255.0).round() >= 255.0;
            let d = if blue255 || a < 0.5 {
                [0.0, 0.0]
            } else {
                double_angle_of(2.0 * r - 1.0, 2.0 * g - 1.0)
            };
            double_angle.push(d);
            omega.push(if a < 0.5 { 1.0 } else { b.clamp(0.0, 1.0) });
        }
        let map = DirectionMap {
            width: img.width,
            height: img.height,
            fabric,
            double_angle,
            omega,
        };
        Ok((map, note))
    }

    /// A map from row-major axes (`None` = isotropic) and per-pixel ω.
    pub fn from_axes(
        width: u32,
        height: u32,
        axes: &[Option<[f64; 2]>],
        omega: Vec<f64>,
        fabric: FabricSize,
    ) -> Result<Self, MapError> {
        fabric.validate()?;
        let n = width as usize * height as usize;
        if n == 0 {
            return Err(MapError::Empty {
                map: MapKind::Direction,
                width,
                height,
            });
        }
        if axes.len() != n || omega.len() != n {
            return Err(MapError::WrongLength {
                map: MapKind::Direction,
                len: axes.len().min(omega.len()),
                width,
                height,
            });
        }
        if let Some((index, &value)) = omega
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && (0.0..=1.0).contains(*v)))
        {
            return Err(MapError::BadValue {
                map: MapKind::Direction,
                index,
                value,
            });
        }
        let double_angle = axes
            .iter()
            .map(|a| match a {
                Some([x, y]) if x.is_finite() && y.is_finite() => double_angle_of(*x, *y),
                _ => [0.0, 0.0],
            })
            .collect();
        Ok(DirectionMap {
            width,
            height,
            fabric,
            double_angle,
            omega,
        })
    }

    /// One axis everywhere (`None`: isotropic everywhere), ω = 0.
    pub fn uniform(axis: Option<[f64; 2]>, fabric: FabricSize) -> Result<Self, MapError> {
        Self::from_axes(1, 1, &[axis], vec![0.0], fabric)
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

    /// The direction of pixel (i, j).
    pub fn pixel(&self, i: u32, j: u32) -> Direction {
        let k = j as usize * self.width as usize + i as usize;
        Direction {
            axis: axis_of(self.double_angle[k]),
            omega: self.omega[k],
        }
    }

    /// Bilinear direction at fabric point (x, y) in mm. Where neighbouring
    /// axes disagree strongly (they cancel in double-angle form) or the
    /// neighbourhood is mostly isotropic, the result is isotropic.
    pub fn sample(&self, x: f64, y: f64) -> Direction {
        let mut d = [0.0, 0.0];
        let mut om = 0.0;
        for (k, w) in bilinear(&self.fabric, self.width, self.height, x, y) {
            d[0] += w * self.double_angle[k][0];
            d[1] += w * self.double_angle[k][1];
            om += w * self.omega[k];
        }
        Direction {
            axis: axis_of(d),
            omega: om.clamp(0.0, 1.0),
        }
    }

    /// The same map re-described over another fabric rectangle.
    pub fn with_fabric(mut self, fabric: FabricSize) -> Result<Self, MapError> {
        fabric.validate()?;
        self.fabric = fabric;
        Ok(self)
    }

    /// Encode as an RGB PNG with the thesis' convention; isotropic pixels are
    /// (128, 128, 255), the thesis' blue; elsewhere b = 255·ω capped at 254
    /// so that the direction survives a round trip.
    pub fn to_png(&self) -> Vec<u8> {
        let img = image::RgbImage::from_fn(self.width, self.height, |i, j| {
            let d = self.pixel(i, j);
            image::Rgb(encode_direction(d.axis, d.omega))
        });
        encode_png(&image::DynamicImage::ImageRgb8(img))
    }
}

/// RGB of an axis with the thesis' mapping; isotropic is (128, 128, 255).
pub fn encode_direction(axis: Option<[f64; 2]>, omega: f64) -> [u8; 3] {
    match axis {
        None => [128, 128, 255],
        Some([x, y]) => {
            let c = |v: f64| ((v + 1.0) * 127.5).round().clamp(0.0, 255.0) as u8;
            [c(x), c(y), (omega * 255.0).round().clamp(0.0, 254.0) as u8]
        }
    }
}

fn double_angle_of(x: f64, y: f64) -> [f64; 2] {
    let m = (x * x + y * y).sqrt();
    if m.is_nan() || m < DirectionMap::ISOTROPIC_BELOW {
        return [0.0, 0.0];
    }
    let (c, s) = (x / m, y / m);
    [c * c - s * s, 2.0 * c * s]
}

fn axis_of(d: [f64; 2]) -> Option<[f64; 2]> {
    // Below ½ the interpolated axes disagree by more than ~60° or the
    // neighbourhood is half isotropic: no single direction is meant.
    let m = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if m < 0.5 {
        return None;
    }
    let theta = 0.5 * d[1].atan2(d[0]);
    Some([theta.cos(), theta.sin()])
}

/// Encode an image as PNG bytes (in memory; encoding to a Vec cannot fail
/// short of running out of memory).
pub fn encode_png(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("PNG encoding into memory");
    out.into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_gray8(w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> Vec<u8> {
        encode_png(&image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(
            w,
            h,
            |i, j| image::Luma([f(i, j)]),
        )))
    }

    #[test]
    fn a_map_of_the_other_kind_is_noted() {
        let (f, lim) = (FabricSize::default(), DecodeLimits::default());
        for ex in examples::EXAMPLES {
            let png = examples::png(ex.name, 32).unwrap();
            let (_, as_density) = DensityMap::from_png_noted(&png, f, &lim).unwrap();
            let (_, as_direction) = DirectionMap::from_png_noted(&png, f, &lim).unwrap();
            match ex.kind {
                examples::ExampleKind::Density => {
                    assert_eq!(as_density, None, "{}", ex.name);
                    assert!(as_direction.unwrap().contains("density map"), "{}", ex.name);
                }
                examples::ExampleKind::Direction => {
                    assert_eq!(as_direction, None, "{}", ex.name);
                    assert!(as_density.unwrap().contains("direction map"), "{}", ex.name);
                }
            }
        }
        // A grey image with a few coloured marks is still a density map,
        // and a fully transparent one says nothing either way.
        let img = image::RgbaImage::from_fn(10, 10, |i, _| {
            if i < 4 {
                image::Rgba([255, 0, 0, 255])
            } else {
                image::Rgba([90, 90, 90, 255])
            }
        });
        let png = encode_png(&image::DynamicImage::ImageRgba8(img));
        assert_eq!(DensityMap::from_png_noted(&png, f, &lim).unwrap().1, None);
        let clear = image::RgbaImage::from_pixel(4, 4, image::Rgba([0, 0, 0, 0]));
        let png = encode_png(&image::DynamicImage::ImageRgba8(clear));
        assert_eq!(DensityMap::from_png_noted(&png, f, &lim).unwrap().1, None);
        assert_eq!(DirectionMap::from_png_noted(&png, f, &lim).unwrap().1, None);
    }

    #[test]
    fn density_is_dark_dense() {
        let png = png_gray8(2, 1, |i, _| if i == 0 { 0 } else { 255 });
        let m =
            DensityMap::from_png(&png, FabricSize::default(), &DecodeLimits::default()).unwrap();
        assert_eq!(m.pixel(0, 0), 1.0);
        assert_eq!(m.pixel(1, 0), 0.0);
        let png = png_gray8(1, 1, |_, _| 51);
        let m =
            DensityMap::from_png(&png, FabricSize::default(), &DecodeLimits::default()).unwrap();
        assert!((m.pixel(0, 0) - 204.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn all_png_kinds_convert() {
        let lim = DecodeLimits::default();
        let fab = FabricSize::default();
        let imgs = [
            image::DynamicImage::ImageLuma8(image::GrayImage::from_pixel(3, 2, image::Luma([64]))),
            image::DynamicImage::ImageLuma16(image::ImageBuffer::from_pixel(
                3,
                2,
                image::Luma([64u16 * 257]),
            )),
            image::DynamicImage::ImageLumaA8(image::ImageBuffer::from_pixel(
                3,
                2,
                image::LumaA([64, 255]),
            )),
            image::DynamicImage::ImageRgb8(image::RgbImage::from_pixel(3, 2, image::Rgb([64; 3]))),
            image::DynamicImage::ImageRgba8(image::RgbaImage::from_pixel(
                3,
                2,
                image::Rgba([64, 64, 64, 255]),
            )),
            image::DynamicImage::ImageRgb16(image::ImageBuffer::from_pixel(
                3,
                2,
                image::Rgb([64u16 * 257; 3]),
            )),
        ];
        for img in imgs {
            let m = DensityMap::from_png(&encode_png(&img), fab, &lim).unwrap();
            assert_eq!((m.width(), m.height()), (3, 2));
            assert!(
                (m.pixel(1, 1) - 191.0 / 255.0).abs() < 1e-3,
                "{:?}",
                img.color()
            );
        }
    }

    #[test]
    fn palette_png_converts() {
        // An indexed PNG written by hand with the png crate's encoder is not
        // available here; build one with a PLTE chunk via image's encoder is
        // not possible either, so encode with the raw chunk layout.
        let png = palette_png();
        let m =
            DensityMap::from_png(&png, FabricSize::default(), &DecodeLimits::default()).unwrap();
        assert_eq!((m.width(), m.height()), (2, 1));
        assert!((m.pixel(0, 0) - 1.0).abs() < 1e-6);
        assert!(m.pixel(1, 0).abs() < 1e-6);
    }

    /// A 2×1 8-bit palette PNG: index 0 black, index 1 white.
    pub(crate) fn palette_png() -> Vec<u8> {
        fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let mut c = Vec::new();
            c.extend_from_slice(kind);
            c.extend_from_slice(data);
            out.extend_from_slice(&c);
            out.extend_from_slice(&crc32(&c).to_be_bytes());
        }
        let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&2u32.to_be_bytes());
        ihdr.extend_from_slice(&1u32.to_be_bytes());
        ihdr.extend_from_slice(&[8, 3, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        chunk(&mut out, b"PLTE", &[0, 0, 0, 255, 255, 255]);
        // zlib stored block of the scanline [filter 0, 0, 1].
        let raw = [0u8, 0, 1];
        let mut z = vec![0x78, 0x01, 0x01, 3, 0, 0xFC, 0xFF];
        z.extend_from_slice(&raw);
        z.extend_from_slice(&adler32(&raw).to_be_bytes());
        chunk(&mut out, b"IDAT", &z);
        chunk(&mut out, b"IEND", &[]);
        out
    }

    pub(crate) fn crc32(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    fn adler32(data: &[u8]) -> u32 {
        let (mut a, mut b) = (1u32, 0u32);
        for &d in data {
            a = (a + d as u32) % 65521;
            b = (b + a) % 65521;
        }
        (b << 16) | a
    }

    /// PNG header declaring w×h with no image data.
    pub(crate) fn bomb_png(w: u32, h: u32) -> Vec<u8> {
        let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
        let mut c = b"IHDR".to_vec();
        c.extend_from_slice(&w.to_be_bytes());
        c.extend_from_slice(&h.to_be_bytes());
        c.extend_from_slice(&[8, 0, 0, 0, 0]);
        out.extend_from_slice(&13u32.to_be_bytes());
        out.extend_from_slice(&c);
        out.extend_from_slice(&crc32(&c).to_be_bytes());
        out
    }

    #[test]
    fn bomb_is_refused_from_header() {
        let err = DensityMap::from_png(
            &bomb_png(200_000, 200_000),
            FabricSize::default(),
            &DecodeLimits::default(),
        )
        .unwrap_err();
        assert_eq!(
            err,
            MapError::TooLarge {
                map: MapKind::Density,
                width: 200_000,
                height: 200_000,
                max_width: 8192,
                max_height: 8192
            }
        );
        assert!(err.to_string().contains("200000x200000"), "{err}");
        // Within the side limits but too much memory: refused by allocation.
        let big = DecodeLimits {
            max_alloc: 1024 * 1024,
            ..DecodeLimits::default()
        };
        let err =
            DensityMap::from_png(&bomb_png(8000, 8000), FabricSize::default(), &big).unwrap_err();
        assert!(
            matches!(
                err,
                MapError::AllocationLimit { .. } | MapError::Corrupt { .. }
            ),
            "{err}"
        );
    }

    #[test]
    fn broken_inputs_are_typed_errors() {
        let lim = DecodeLimits::default();
        let fab = FabricSize::default();
        assert!(matches!(
            DensityMap::from_png(b"GIF89a", fab, &lim),
            Err(MapError::NotPng { .. })
        ));
        let png = png_gray8(64, 64, |i, j| (i * j) as u8);
        assert!(matches!(
            DensityMap::from_png(&png[..png.len() / 2], fab, &lim),
            Err(MapError::Corrupt { .. })
        ));
        let small = DecodeLimits {
            max_bytes: 10,
            ..lim
        };
        assert!(matches!(
            DirectionMap::from_png(&png, fab, &small),
            Err(MapError::TooManyBytes {
                map: MapKind::Direction,
                ..
            })
        ));
        assert!(
            DensityMap::from_png(
                &png,
                FabricSize {
                    width_mm: f64::NAN,
                    height_mm: 1.0
                },
                &lim
            )
            .is_err()
        );
    }

    #[test]
    fn bilinear_interpolates_between_centres() {
        let m = DensityMap::from_values(2, 1, vec![0.0, 1.0], FabricSize::new(2.0, 1.0).unwrap())
            .unwrap();
        // Centres at x = 0.5 and 1.5.
        assert!((m.sample(0.5, 0.5) - 0.0).abs() < 1e-12);
        assert!((m.sample(1.0, 0.5) - 0.5).abs() < 1e-12);
        assert!((m.sample(1.5, 0.5) - 1.0).abs() < 1e-12);
        assert!((m.sample(0.1, 0.2) - 0.0).abs() < 1e-12);
        assert!((m.sample(1.9, 0.9) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn direction_decoding_follows_thesis() {
        let img = image::RgbImage::from_fn(4, 1, |i, _| {
            image::Rgb(match i {
                0 => [255, 128, 0],   // +x
                1 => [128, 255, 0],   // +y (down)
                2 => [128, 128, 255], // thesis blue: isotropic
                _ => [255, 128, 255], // b = 255: isotropic
            })
        });
        let png = encode_png(&image::DynamicImage::ImageRgb8(img));
        let m =
            DirectionMap::from_png(&png, FabricSize::default(), &DecodeLimits::default()).unwrap();
        let a = m.pixel(0, 0).axis.unwrap();
        assert!((a[0].abs() - 1.0).abs() < 1e-3 && a[1].abs() < 0.01);
        let a = m.pixel(1, 0).axis.unwrap();
        assert!((a[1].abs() - 1.0).abs() < 1e-3 && a[0].abs() < 0.01);
        assert_eq!(m.pixel(2, 0).axis, None);
        assert_eq!(m.pixel(3, 0).axis, None);
        assert!((m.pixel(2, 0).omega - 1.0).abs() < 1e-6);
        assert!(m.pixel(0, 0).omega.abs() < 1e-6);
    }

    #[test]
    fn axes_interpolate_without_cancelling() {
        // n and −n side by side must still give the same axis in between.
        let fab = FabricSize::new(2.0, 1.0).unwrap();
        let m = DirectionMap::from_axes(
            2,
            1,
            &[Some([1.0, 0.0]), Some([-1.0, 0.0])],
            vec![0.0; 2],
            fab,
        )
        .unwrap();
        let a = m.sample(1.0, 0.5).axis.unwrap();
        assert!((a[0].abs() - 1.0).abs() < 1e-12);
        // Orthogonal axes cancel: no direction is meant halfway.
        let m = DirectionMap::from_axes(
            2,
            1,
            &[Some([1.0, 0.0]), Some([0.0, 1.0])],
            vec![0.0; 2],
            fab,
        )
        .unwrap();
        assert_eq!(m.sample(1.0, 0.5).axis, None);
    }

    #[test]
    fn pngs_round_trip() {
        let fab = FabricSize::default();
        let d = DensityMap::from_values(2, 2, vec![0.0, 0.2, 0.6, 1.0], fab).unwrap();
        let back = DensityMap::from_png(&d.to_png(), fab, &DecodeLimits::default()).unwrap();
        for (a, b) in d.values().iter().zip(back.values()) {
            assert!((a - b).abs() < 0.5 / 255.0 + 1e-9);
        }
        let axes = [Some([1.0, 0.0]), None, Some([0.6, 0.8]), Some([0.0, -1.0])];
        let m = DirectionMap::from_axes(2, 2, &axes, vec![0.0; 4], fab).unwrap();
        let back = DirectionMap::from_png(&m.to_png(), fab, &DecodeLimits::default()).unwrap();
        for (k, a) in axes.iter().enumerate() {
            let b = back.pixel(k as u32 % 2, k as u32 / 2).axis;
            match (a, b) {
                (None, None) => {}
                (Some(a), Some(b)) => assert!((a[0] * b[0] + a[1] * b[1]).abs() > 0.999),
                _ => panic!("pixel {k}: {a:?} vs {b:?}"),
            }
        }
    }

    #[test]
    fn fabric_parses() {
        assert_eq!(
            "100x80".parse::<FabricSize>().unwrap(),
            FabricSize::new(100.0, 80.0).unwrap()
        );
        assert_eq!(
            "50".parse::<FabricSize>().unwrap(),
            FabricSize::new(50.0, 50.0).unwrap()
        );
        assert!("0x10".parse::<FabricSize>().is_err());
        assert!("NaNx10".parse::<FabricSize>().is_err());
        assert!("abc".parse::<FabricSize>().is_err());
    }
}

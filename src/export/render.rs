//! PNG preview of a needle path: stitch runs drawn as lines, one colour per
//! colour block, on white, at a given scale (10 px per mm draws each 0.1 mm
//! machine unit as one pixel).
//!
//! It is NOT a realistic thread simulation (no thread width or shading)
//! and knows nothing of files: it returns PNG bytes.

use crate::needle::{NeedleEvent, NeedleKind};
use image::{ImageEncoder, Rgb, RgbImage};

/// How to render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderConfig {
    /// Pixels per millimetre.
    pub px_per_mm: f64,
    /// Blank border, pixels.
    pub margin_px: u32,
    /// Largest width or height of the image, pixels.
    pub max_side_px: u32,
    /// Draw jumps and trims as light grey lines too.
    pub draw_jumps: bool,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            px_per_mm: 10.0,
            margin_px: 3,
            max_side_px: 8192,
            draw_jumps: false,
        }
    }
}

/// Why nothing was rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    #[error("px_per_mm: {0} is outside 0.1..=100")]
    Scale(f64),
    #[error("events: nothing to render")]
    Empty,
    #[error("events[{0}]: coordinates are not finite")]
    NonFinite(usize),
    #[error(
        "max_side_px: the image would be {width} × {height} px, more than {max} px on a side (lower px_per_mm)"
    )]
    TooLarge { width: u64, height: u64, max: u32 },
    #[error("png: {0}")]
    Png(String),
}

/// Render `events` (mm, y down, any origin) as a PNG.
pub fn render_png(events: &[NeedleEvent], cfg: &RenderConfig) -> Result<Vec<u8>, RenderError> {
    if !(cfg.px_per_mm.is_finite() && (0.1..=100.0).contains(&cfg.px_per_mm)) {
        return Err(RenderError::Scale(cfg.px_per_mm));
    }
    if events.is_empty() {
        return Err(RenderError::Empty);
    }
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for (i, e) in events.iter().enumerate() {
        if !e.x.is_finite() || !e.y.is_finite() {
            return Err(RenderError::NonFinite(i));
        }
        x0 = x0.min(e.x);
        x1 = x1.max(e.x);
        y0 = y0.min(e.y);
        y1 = y1.max(e.y);
    }
    let s = cfg.px_per_mm;
    let m = cfg.margin_px as f64;
    let width = ((x1 - x0) * s).round() as u64 + 2 * cfg.margin_px as u64 + 1;
    let height = ((y1 - y0) * s).round() as u64 + 2 * cfg.margin_px as u64 + 1;
    if width > cfg.max_side_px as u64 || height > cfg.max_side_px as u64 {
        return Err(RenderError::TooLarge {
            width,
            height,
            max: cfg.max_side_px,
        });
    }
    let mut img = RgbImage::from_pixel(width as u32, height as u32, Rgb([255, 255, 255]));
    let px = |e: &NeedleEvent| {
        (
            ((e.x - x0) * s + m).round() as i64,
            ((e.y - y0) * s + m).round() as i64,
        )
    };
    let mut block = 0usize;
    for (i, e) in events.iter().enumerate() {
        if i == 0 {
            if e.kind == NeedleKind::Stitch {
                let (r, g, b) = super::svg::thread_rgb(block);
                line(&mut img, px(e), px(e), Rgb([r, g, b]));
            }
            continue;
        }
        let prev = &events[i - 1];
        match e.kind {
            NeedleKind::Stitch if prev.kind == NeedleKind::Stitch => {
                let (r, g, b) = super::svg::thread_rgb(block);
                line(&mut img, px(prev), px(e), Rgb([r, g, b]));
            }
            NeedleKind::Stitch => {
                let (r, g, b) = super::svg::thread_rgb(block);
                line(&mut img, px(e), px(e), Rgb([r, g, b]));
            }
            kind => {
                if kind == NeedleKind::ColorChange {
                    block += 1;
                }
                if cfg.draw_jumps {
                    line(&mut img, px(prev), px(e), Rgb([200, 200, 200]));
                }
            }
        }
    }
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| RenderError::Png(e.to_string()))?;
    Ok(out)
}

/// Bresenham line, clipped to the image.
fn line(img: &mut RgbImage, a: (i64, i64), b: (i64, i64), c: Rgb<u8>) {
    let (mut x, mut y) = a;
    let dx = (b.0 - a.0).abs();
    let dy = -(b.1 - a.1).abs();
    let sx = if a.0 < b.0 { 1 } else { -1 };
    let sy = if a.1 < b.1 { 1 } else { -1 };
    let mut err = dx + dy;
    loop {
        if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, c);
        }
        if (x, y) == b {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_outline_is_drawn_where_it_belongs() {
        // 10 mm square, at 2 px/mm with a 3 px margin: 27 × 27 px.
        let ev: Vec<NeedleEvent> = [
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (0.0, 10.0),
            (0.0, 0.0),
        ]
        .iter()
        .map(|&(x, y)| NeedleEvent::stitch(x, y))
        .collect();
        let cfg = RenderConfig {
            px_per_mm: 2.0,
            ..Default::default()
        };
        let png = render_png(&ev, &cfg).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (27, 27));
        let white = Rgb([255, 255, 255]);
        // The four edges are coloured, the inside and the margin are not.
        for k in 3..=23 {
            for (x, y) in [(k, 3), (k, 23), (3, k), (23, k)] {
                assert_ne!(*img.get_pixel(x, y), white, "({x}, {y})");
            }
        }
        assert_eq!(*img.get_pixel(13, 13), white);
        assert_eq!(*img.get_pixel(1, 1), white);
        let huge = RenderConfig {
            px_per_mm: 100.0,
            max_side_px: 500,
            ..Default::default()
        };
        assert!(matches!(
            render_png(&ev, &huge),
            Err(RenderError::TooLarge { .. })
        ));
    }
}

//! The outputs of a design run, as named byte buffers: the best maps as
//! 8-bit PNGs, the convergence plot, the history, before/after figures
//! (both re-simulated from 8-bit PNGs: the "after" ones from the written
//! files, not from the optimizer's floating-point maps), renders, and the stitch plan and DST
//! of the best maps. The CLI writes them to a directory, the job runner
//! stores them as artefacts.
//!
//! This module does not optimize or write files.

use super::objective::{DesignProblem, Evaluation};
use super::optimize::{GenerationRecord, OptimizeConfig, OptimizeOutcome, Problem};
use crate::export::{ExportConfig, Format, export};
use crate::maps::{DecodeLimits, DensityMap, DirectionMap};
use crate::pipeline::plan;
use crate::sim::render::{RenderOptions, render_png};
use plotters::prelude::*;
use serde::Serialize;
use std::sync::atomic::AtomicBool;

/// One output file.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputFile {
    pub name: String,
    pub content_type: &'static str,
    pub bytes: Vec<u8>,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct DesignReport {
    /// The content of result.json.
    pub result: serde_json::Value,
    pub files: Vec<OutputFile>,
}

/// Figures of one state (before or after).
#[derive(Debug, Clone, Serialize)]
pub struct Figures {
    pub tilt_deg: Option<f64>,
    /// E_target (weighted, regularisers excluded).
    pub target: f64,
    /// The whole objective.
    pub objective: f64,
    pub corner_heights: Option<[f64; 4]>,
    pub max_sag_m: f64,
    pub terms: Vec<super::objective::TermValue>,
}

impl From<&Evaluation> for Figures {
    fn from(e: &Evaluation) -> Self {
        Figures {
            tilt_deg: e.tilt_deg,
            target: e.target,
            objective: e.total,
            corner_heights: e.corner_heights,
            max_sag_m: e.max_sag_m,
            terms: e.terms.clone(),
        }
    }
}

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSansMono.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bundled font parses; if it ever did not, plots lose their text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// The convergence plot: best and median objective per generation, log
/// scale, as PNG bytes.
pub fn convergence_png(history: &[GenerationRecord], title: &str) -> Vec<u8> {
    register_font();
    let (w, h) = (800u32, 500u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let pos: Vec<f64> = history
            .iter()
            .flat_map(|r| [r.best, r.median])
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        let lo = pos.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = pos.iter().cloned().fold(0.0, f64::max);
        let (lo, hi) = if lo.is_finite() && hi > 0.0 {
            (lo / 2.0, hi * 2.0)
        } else {
            (1e-6, 1.0)
        };
        let gmax = history.last().map_or(1, |r| r.generation).max(1);
        if let Ok(mut chart) = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0u64..gmax, (lo..hi).log_scale())
        {
            let _ = chart
                .configure_mesh()
                .x_desc("generation")
                .y_desc("objective")
                .label_style(("sans-serif", 14))
                .draw();
            let series = |f: fn(&GenerationRecord) -> f64| -> Vec<(u64, f64)> {
                history
                    .iter()
                    .map(|r| (r.generation, f(r)))
                    .filter(|(_, v)| v.is_finite() && *v > 0.0)
                    .collect()
            };
            if let Ok(a) = chart.draw_series(LineSeries::new(
                series(|r| r.median),
                &RGBColor(160, 160, 160),
            )) {
                a.label("median").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(160, 160, 160))
                });
            }
            if let Ok(a) = chart.draw_series(LineSeries::new(
                series(|r| r.best),
                ShapeStyle::from(&RGBColor(200, 40, 40)).stroke_width(2),
            )) {
                a.label("best").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(200, 40, 40))
                });
            }
            let _ = chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw();
        }
        let _ = root.present();
    }
    let img = image::RgbImage::from_raw(w, h, buf).expect("buffer of w·h·3 bytes");
    crate::maps::encode_png(&image::DynamicImage::ImageRgb8(img))
}

/// The run's identity for result.json.
#[derive(Debug, Clone, Serialize)]
struct RunInfo<'a> {
    scenario: &'a str,
    method: super::optimize::Method,
    generations: u64,
    max_generations: u32,
    population: Option<usize>,
    seed: u64,
    k: usize,
    evaluations: u64,
    best_objective: f64,
    cancelled: bool,
    stop: Option<&'a str>,
}

/// Build every output of a finished (or stopped) run. With `full` false
/// (a canceled job that must answer quickly) the simulations, renders and
/// the stitch plan are skipped and listed in `skipped`.
pub fn build(
    problem: &DesignProblem,
    config: &OptimizeConfig,
    outcome: &OptimizeOutcome,
    full: bool,
) -> Result<DesignReport, String> {
    let space = problem.space();
    let w = &outcome.best_weights;
    let maps = problem.maps(w).map_err(|e| e.to_string())?;
    let density_png = maps.density.to_png();
    let direction_png = maps.direction.to_png();
    let mut files = vec![
        OutputFile {
            name: "density.png".into(),
            content_type: "image/png",
            bytes: density_png.clone(),
        },
        OutputFile {
            name: "direction.png".into(),
            content_type: "image/png",
            bytes: direction_png.clone(),
        },
        OutputFile {
            name: "convergence.png".into(),
            content_type: "image/png",
            bytes: convergence_png(
                &outcome.history,
                &format!("{} — {:?}", problem.scenario.name, config.method).to_lowercase(),
            ),
        },
        OutputFile {
            name: "history.json".into(),
            content_type: "application/json",
            bytes: serde_json::to_vec_pretty(&outcome.history).map_err(|e| e.to_string())?,
        },
    ];
    let kk = space.k() * space.k();
    let mut result = serde_json::json!({
        "run": RunInfo {
            scenario: &problem.scenario.name,
            method: config.method,
            generations: outcome.history.last().map_or(0, |r| r.generation),
            max_generations: config.generations,
            population: config.population,
            seed: config.seed,
            k: space.k(),
            evaluations: outcome.evaluations,
            best_objective: outcome.best_value,
            cancelled: outcome.cancelled,
            stop: outcome.stop.as_deref(),
        },
        "weights": {
            "k": space.k(),
            "density": &w[..kk],
            "red": &w[kk..2 * kk],
            "green": &w[2 * kk..3 * kk],
            "blue": &w[3 * kk..],
        },
        "scenario": problem.scenario.to_json(),
    });
    if !full {
        result["skipped"] = serde_json::json!([
            "before",
            "after",
            "render-before.png",
            "render-after.png",
            "plan.json",
            "stitches.dst"
        ]);
        return Ok(DesignReport { result, files });
    }
    // Both sides as 8-bit PNGs, decoded and simulated: the after side is
    // what was written, and measuring the start the same way keeps the
    // rounding out of the comparison (a run whose best was its start
    // reported 5.4354° → 5.4381°).
    let limits = DecodeLimits::default();
    let fabric = space.fabric();
    let decode = |density: &[u8], direction: &[u8]| {
        Ok::<_, String>((
            DensityMap::from_png(density, fabric, &limits).map_err(|e| e.to_string())?,
            DirectionMap::from_png(direction, fabric, &limits).map_err(|e| e.to_string())?,
        ))
    };
    let w0 = problem.initial();
    let m0 = problem.maps(&w0).map_err(|e| e.to_string())?;
    let (d0, n0) = decode(&m0.density.to_png(), &m0.direction.to_png())?;
    let r0 = problem
        .simulate_maps(&d0, &n0)
        .map_err(|e| format!("the start maps do not simulate: {e}"))?;
    let before = problem.score(&r0, &w0);
    let (d, n) = decode(&density_png, &direction_png)?;
    let r1 = problem
        .simulate_maps(&d, &n)
        .map_err(|e| format!("the best maps (as PNG) do not simulate: {e}"))?;
    let after = problem.score(&r1, w);
    let opts = RenderOptions::default();
    let png0 = render_png(&problem.sim_input(&d0, &n0), &r0, &opts).map_err(|e| e.to_string())?;
    let png1 = render_png(&problem.sim_input(&d, &n), &r1, &opts).map_err(|e| e.to_string())?;
    files.push(OutputFile {
        name: "render-before.png".into(),
        content_type: "image/png",
        bytes: png0,
    });
    files.push(OutputFile {
        name: "render-after.png".into(),
        content_type: "image/png",
        bytes: png1,
    });
    result["before"] = serde_json::to_value(Figures::from(&before)).map_err(|e| e.to_string())?;
    result["after"] = serde_json::to_value(Figures::from(&after)).map_err(|e| e.to_string())?;
    result["before"]["from"] = "the start maps as 8-bit PNGs".into();
    result["after"]["from"] = "the 8-bit density.png and direction.png".into();
    if before.target > 0.0 && after.target.is_finite() {
        result["target_reduction"] = serde_json::json!(before.target / after.target.max(1e-300));
    }
    // The stitch plan of the best maps (as written). Export checks the
    // stitch limits on the plan's own lengths, so the 0.1 mm rounding of
    // the machine grid does not refuse a plan that meets them.
    let machine = problem.scenario.plan.limits;
    let mut params = problem.scenario.plan.clone();
    params.fabric_mm = fabric;
    match plan(&d, Some(&n), &params, &AtomicBool::new(false)) {
        Ok(doc) => {
            result["plan"] = serde_json::to_value(&doc.stats).unwrap_or_default();
            let export_cfg = ExportConfig::for_fabric(
                fabric.width_mm,
                fabric.height_mm,
                machine,
                "stitches.dst",
            );
            match export(&doc.needle_events, Format::Dst, &export_cfg) {
                Ok(e) => files.push(OutputFile {
                    name: "stitches.dst".into(),
                    content_type: Format::Dst.media_type(),
                    bytes: e.bytes,
                }),
                Err(e) => result["dst_refused"] = e.plan_advice("plan.limits").into(),
            }
            files.push(OutputFile {
                name: "plan.json".into(),
                content_type: "application/json",
                bytes: doc.to_json(),
            });
        }
        Err(e) => result["plan_refused"] = e.to_string().into(),
    }
    Ok(DesignReport { result, files })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::objective::DesignScenario;
    use crate::design::optimize::{Hooks, optimize};
    use std::sync::atomic::AtomicBool;

    #[test]
    fn a_best_that_is_the_start_reports_no_change() {
        // Before and after are measured the same way (8-bit PNGs), so the
        // same weights give the same figures, whatever the rounding does.
        let mut sc = DesignScenario::table();
        sc.lattice = 12;
        sc.k = 2;
        sc.map_px = 16;
        sc.plan.points = 300;
        let problem = DesignProblem::new(sc).unwrap();
        let config = OptimizeConfig {
            generations: 1,
            population: Some(2),
            ..OptimizeConfig::default()
        };
        let mut outcome = optimize(
            &config,
            &problem,
            &mut Hooks::none(),
            &AtomicBool::new(false),
            None,
        )
        .unwrap();
        outcome.best_weights = problem.initial();
        let r = build(&problem, &config, &outcome, true).unwrap().result;
        assert_eq!(r["before"]["tilt_deg"], r["after"]["tilt_deg"], "{r}");
        assert_eq!(r["before"]["target"], r["after"]["target"], "{r}");
        assert!(r["before"]["tilt_deg"].as_f64().unwrap() > 3.0, "{r}");
    }
}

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

/// Series with at most this many points get a marker on every point: a
/// line alone shows nothing for one generation and hides where the few
/// generations of a short run are.
const MARKERS_UP_TO: usize = 40;

/// The y axis of the convergence plot: its (log-scale) range and the
/// values that get a tick and a label.
#[derive(Debug, Clone, PartialEq)]
struct YAxis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

/// `int`·10^`exp` as the f64 nearest to that decimal (both factors are
/// exact up to 10^22, and one division or product rounds once), so that
/// a tick prints as "26.5", not "26.500000000000004".
fn decimal(int: i64, exp: i32) -> f64 {
    if (-22..0).contains(&exp) {
        int as f64 / 10f64.powi(-exp)
    } else {
        int as f64 * 10f64.powi(exp)
    }
}

/// The axis for the positive finite `values` (a log axis cannot show the
/// others). The range is padded by a part of the data's own span, not by
/// a fixed factor, so that values 26–28 fill the plot instead of a sliver
/// of it. Ticks, in order of preference, are the powers of ten inside the
/// range when there are three or more, else 1-2-5 × 10^k (the range spans
/// about a decade), else evenly spaced 1-2-5 steps (less than a decade:
/// plotters' own log ticks are the powers of ten only, and a range
/// between two of them got no label inside the data).
fn y_axis(values: impl IntoIterator<Item = f64>) -> YAxis {
    let (vmin, vmax) = values
        .into_iter()
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let (vmin, vmax) = if vmin <= vmax {
        (vmin, vmax)
    } else {
        (1e-6, 1.0)
    };
    let (l0, l1) = (vmin.log10(), vmax.log10());
    // In decades: 8 % of the span, and at least ±0.02 (±5 %) so that a
    // constant series (one generation) has a range around it.
    let pad = ((l1 - l0) * 0.08).max(0.02);
    let lo = 10f64.powf(l0 - pad).max(f64::MIN_POSITIVE);
    let hi = 10f64.powf(l1 + pad).min(f64::MAX);
    let inside = |v: &f64| *v >= lo && *v <= hi;
    let (k0, k1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let decades: Vec<i32> = (k0..=k1).filter(|k| inside(&decimal(1, *k))).collect();
    let ticks = if decades.len() >= 3 {
        // At most about 8 labels: every m-th power, on multiples of m.
        let m = decades.len().div_ceil(8) as i32;
        decades
            .iter()
            .filter(|k| k.rem_euclid(m) == 0)
            .map(|k| decimal(1, *k))
            .collect()
    } else {
        let one_two_five: Vec<f64> = (k0..=k1)
            .flat_map(|k| [1, 2, 5].map(|m| decimal(m, k)))
            .filter(inside)
            .collect();
        if one_two_five.len() >= 3 {
            one_two_five
        } else {
            // Linear steps of 1, 2 or 5 × 10^e, about five across.
            let raw = (hi - lo) / 5.0;
            let e = raw.log10().floor() as i32;
            let m = [1, 2, 5, 10]
                .into_iter()
                .find(|m| decimal(*m, e) >= raw)
                .unwrap_or(10);
            let (m, e) = if m == 10 { (1, e + 1) } else { (m, e) };
            let step = decimal(m, e);
            let (i0, i1) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
            (i0..=i1)
                .map(|i| decimal(i * m, e))
                .filter(inside)
                .collect()
        }
    };
    YAxis { lo, hi, ticks }
}

/// A tick label: the shortest decimal that reads back as the tick, in
/// scientific notation outside 10⁻³..10⁵ (where plain digits get long).
fn tick_label(v: f64) -> String {
    if v == 0.0 || (1e-3..1e5).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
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
        let axis = y_axis(history.iter().flat_map(|r| [r.best, r.median]));
        // One generation past the last: a marker on the last one is not
        // cut in half by the plot's edge.
        let gmax = history.last().map_or(1, |r| r.generation).max(1) + 1;
        if let Ok(mut chart) = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(
                0u64..gmax,
                (axis.lo..axis.hi)
                    .log_scale()
                    .with_key_points(axis.ticks.clone()),
            )
        {
            let _ = chart
                .configure_mesh()
                .x_desc("generation")
                .y_desc("objective")
                .y_label_formatter(&|v| tick_label(*v))
                .label_style(("sans-serif", 14))
                .draw();
            let series = |f: fn(&GenerationRecord) -> f64| -> Vec<(u64, f64)> {
                history
                    .iter()
                    .map(|r| (r.generation, f(r)))
                    .filter(|(_, v)| v.is_finite() && *v > 0.0)
                    .collect()
            };
            let grey = RGBColor(160, 160, 160);
            let red = RGBColor(200, 40, 40);
            let (median, best) = (series(|r| r.median), series(|r| r.best));
            if let Ok(a) = chart.draw_series(LineSeries::new(median.clone(), &grey)) {
                a.label("median")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
            }
            if let Ok(a) = chart.draw_series(LineSeries::new(
                best.clone(),
                ShapeStyle::from(&red).stroke_width(2),
            )) {
                a.label("best")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red));
            }
            // Best last, so that it is on top where the two meet.
            if median.len() <= MARKERS_UP_TO {
                let _ = chart.draw_series(
                    median
                        .iter()
                        .map(|p| Circle::new(*p, 3, ShapeStyle::from(&grey).filled())),
                );
            }
            if best.len() <= MARKERS_UP_TO {
                let _ = chart.draw_series(
                    best.iter()
                        .map(|p| Circle::new(*p, 4, ShapeStyle::from(&red).filled())),
                );
            }
            // Upper right: a falling curve leaves it empty.
            let _ = chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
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

    fn record(generation: u64, best: f64, median: f64) -> GenerationRecord {
        GenerationRecord {
            generation,
            evaluations: 2 * generation,
            best,
            median,
            sigma: 0.15,
        }
    }

    /// Pixels of exactly the colour of the "best" series.
    fn best_pixels(png: &[u8]) -> usize {
        let img = image::load_from_memory(png).unwrap().to_rgb8();
        img.pixels().filter(|p| p.0 == [200, 40, 40]).count()
    }

    #[test]
    fn a_single_generation_is_drawn() {
        // The legend has a short line of the series' colour whatever the
        // data; a one-point line draws nothing, a marker does.
        let legend_only = best_pixels(&convergence_png(&[], "t"));
        let one = best_pixels(&convergence_png(&[record(1, 26.0, 28.0)], "t"));
        assert!(one >= legend_only + 30, "{one} vs legend {legend_only}");
        let two = best_pixels(&convergence_png(
            &[record(1, 28.0, 30.0), record(2, 26.0, 28.0)],
            "t",
        ));
        assert!(two > one, "{two} vs {one}");
    }

    #[test]
    fn a_narrow_range_gets_labels_inside_the_data() {
        // 26–28 lies between two powers of ten: plotters' log ticks put
        // no label there (only "100.0", outside the data).
        let a = y_axis([28.0, 27.5, 26.0, 26.5]);
        let within: Vec<String> = a
            .ticks
            .iter()
            .filter(|t| (26.0..=28.0).contains(*t))
            .map(|t| tick_label(*t))
            .collect();
        assert!(within.len() >= 2, "{a:?}");
        assert!(within.iter().all(|l| l.len() <= 6), "{within:?}");
        assert!(
            a.lo < 26.0 && a.lo > 20.0 && a.hi > 28.0 && a.hi < 35.0,
            "{a:?}"
        );
        // One value: a range around it, with ticks.
        let a = y_axis([0.0123]);
        assert!(a.lo < 0.0123 && a.hi > 0.0123, "{a:?}");
        assert!(a.ticks.len() >= 2, "{a:?}");
        // Many decades: powers of ten, labelled once each.
        let a = y_axis([1e-4, 3.0, 2e3]);
        let labels: Vec<String> = a.ticks.iter().map(|t| tick_label(*t)).collect();
        assert!(labels.contains(&"1e-4".to_string()), "{labels:?}");
        assert!(labels.contains(&"1000".to_string()), "{labels:?}");
        assert!(labels.len() >= 3 && labels.len() <= 9, "{labels:?}");
        // About a decade: 1-2-5 steps.
        let a = y_axis([3.0, 40.0]);
        assert!(a.ticks.contains(&5.0) && a.ticks.contains(&20.0), "{a:?}");
        // Every axis: ticks inside the range, increasing, distinct labels.
        for v in [
            vec![26.0, 28.0],
            vec![1e-9, 1.1e-9],
            vec![12345.1, 12345.3],
            vec![1e-300, 1e300],
            vec![],
            vec![f64::INFINITY, f64::NAN, -1.0],
        ] {
            let a = y_axis(v.clone());
            assert!(a.ticks.len() >= 2, "{v:?}: {a:?}");
            assert!(a.ticks.windows(2).all(|w| w[0] < w[1]), "{v:?}: {a:?}");
            assert!(a.ticks.iter().all(|t| *t >= a.lo && *t <= a.hi), "{a:?}");
            let mut labels: Vec<String> = a.ticks.iter().map(|t| tick_label(*t)).collect();
            labels.dedup();
            assert_eq!(labels.len(), a.ticks.len(), "{v:?}: {labels:?}");
        }
    }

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

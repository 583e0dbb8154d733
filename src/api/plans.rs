//! `/v1/plans`: plan stitches synchronously and serve the plan's
//! representations, one URL each.
//!
//! `POST /v1/plans` takes multipart (`density` PNG, optional `direction`
//! PNG, `params` JSON) or a JSON body with base64 maps or example names,
//! checks every part and parameter (errors name the field path, e.g.
//! `params.limits.max_stitch_mm`, and the limit), then decodes, validates,
//! plans and renders on the bounded CPU pool under the plan deadline, stores
//! the resource and every file, and answers 201 with `Location`. The files
//! stay in the store (their URLs survive restarts) until the plan expires.
//!
//! Thin: the plan run itself (decode, validate, plan, render) is
//! [`crate::plan_run`], shared with the `plan` job kind; this module only
//! knows requests, DTOs, problems and the store.

use super::AppState;
use super::examples::{cpu_error, max_size};
use super::extract::ApiPath;
use super::problem::{ApiError, PROBLEM_JSON, Problem, problem, problem_response};
use super::respond::{Caching, etag_of, representation};
use super::store::{Artefact, StoreError};
use crate::export::Format;
use crate::maps::examples as ex;
use crate::pipeline::{PlanError, PlanParams};
use crate::plan_run::{self, InputError, PlanInputs};
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use base64::Engine;
use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use utoipa::ToSchema;
use uuid::Uuid;

/// Every representation of a plan: file name, media type, link key.
pub const REPRESENTATIONS: [(&str, &str, &str); 9] = [
    ("plan.json", "application/json", "plan_json"),
    ("stitches.dst", "application/x-dst", "stitches_dst"),
    ("stitches.pes", "application/x-pes", "stitches_pes"),
    ("stitches.exp", "application/x-exp", "stitches_exp"),
    ("stitches.jef", "application/x-jef", "stitches_jef"),
    ("stitches.csv", "text/csv", "stitches_csv"),
    ("stitches.svg", "image/svg+xml", "stitches_svg"),
    ("preview.png", "image/png", "preview_png"),
    ("reversed-map.png", "image/png", "reversed_map_png"),
];

// ---------------------------------------------------------------- DTOs ----

/// The plan parameters (as in plan.json's `params`). Every field is
/// optional and takes the CLI's default; unknown fields are refused.
/// `radius` is accepted as an alias of `radius_mm`.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
#[serde(deny_unknown_fields)]
pub struct PlanParamsDoc {
    /// Points to sample (default 3000); at most the server's
    /// `--max-points` (default 100 000) and one per density-map pixel.
    #[schema(required = false, minimum = 1, example = 3000)]
    pub points: u64,
    /// Sampler (default `cvt`).
    #[schema(required = false)]
    pub sampling: SamplingDoc,
    /// Planner (default `tree`).
    #[schema(required = false)]
    pub planner: PlannerDoc,
    /// Cost (default `thesis`).
    #[schema(required = false)]
    pub cost: CostDoc,
    /// Global ω ∈ [0, 1] (0 anisotropic … 1 isotropic); at most one of
    /// `omega`, `target_scr`, `omega_from_blue`.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub omega: Option<f64>,
    /// Take ω per point from the direction map's blue channel.
    #[schema(required = false)]
    pub omega_from_blue: bool,
    /// Choose ω so the plan's SCR lands near this value (needs a direction map and cost `thesis`).
    #[schema(minimum = 0.0, maximum = 10.0)]
    pub target_scr: Option<f64>,
    /// α of eq. 3.5/3.6 (default 2).
    #[schema(required = false, minimum = 1.0, maximum = 1e6)]
    pub alpha: f64,
    /// β of eq. 3.5/3.6 (default 1.5).
    #[schema(required = false, minimum = 1.0, maximum = 1e6)]
    pub beta: f64,
    /// Neighbour radius, mm (default 5).
    #[schema(required = false, exclusive_minimum = 0.0, maximum = 100.0)]
    pub radius_mm: f64,
    /// Candidate stitches per point (default 32).
    #[schema(required = false, minimum = 1, maximum = 256)]
    pub max_neighbours: u32,
    /// No-go polylines in mm, `[[[x, y], …], …]`; none may cross itself.
    #[schema(required = false, value_type = Vec<Vec<Vec<f64>>>)]
    pub boundaries: Vec<Vec<[f64; 2]>>,
    /// The fabric the maps cover (default 100 × 100 mm).
    #[schema(required = false)]
    pub fabric_mm: FabricDoc,
    /// Machine limits.
    #[schema(required = false)]
    pub limits: MachineLimitsDoc,
    /// Seed of every random choice (default 0).
    #[schema(required = false, minimum = 0)]
    pub seed: u64,
}

/// Sampler.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
#[serde(rename_all = "lowercase")]
pub enum SamplingDoc {
    Dither,
    Stratified,
    Cvt,
}

/// Planner: best-first tree + cleanup, or greedy + 2-opt + Or-opt tour.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
#[serde(rename_all = "lowercase")]
pub enum PlannerDoc {
    Tree,
    Tsp,
}

/// Cost: the thesis' eq. 3.5/3.6 mixed by ω, or plain length.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
#[serde(rename_all = "lowercase")]
pub enum CostDoc {
    Thesis,
    Length,
}

/// A fabric rectangle, mm.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
pub struct FabricDoc {
    #[schema(minimum = 0.1, maximum = 10000.0, example = 100.0)]
    pub width_mm: f64,
    #[schema(minimum = 0.1, maximum = 10000.0, example = 100.0)]
    pub height_mm: f64,
}

/// Machine limits; a machine file that breaks one is refused (the plan stands).
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
#[serde(deny_unknown_fields)]
pub struct MachineLimitsDoc {
    /// Longest stitch, mm (default 12.1).
    #[schema(required = false, minimum = 0.5, maximum = 12.7)]
    pub max_stitch_mm: f64,
    /// Shortest stitch, mm (default 0.5; below `max_stitch_mm`).
    #[schema(required = false, minimum = 0.0, maximum = 5.0)]
    pub min_stitch_mm: f64,
    /// Most penetrations within `hole_radius_mm` of one point (default 8).
    #[schema(required = false, minimum = 1, maximum = 1000)]
    pub max_penetrations: u32,
    /// Radius of one hole, mm (default 0.3).
    #[schema(required = false, minimum = 0.0, maximum = 5.0)]
    pub hole_radius_mm: f64,
    /// Hoop width, mm (default 100).
    #[schema(required = false, minimum = 10.0, maximum = 2000.0)]
    pub hoop_width_mm: f64,
    /// Hoop height, mm (default 100).
    #[schema(required = false, minimum = 10.0, maximum = 2000.0)]
    pub hoop_height_mm: f64,
}

/// JSON body of `POST /v1/plans`: each map as base64 PNG bytes or as the
/// name of a built-in example (`GET /v1/examples`), plus the parameters.
/// The density map is required (one of `density_png`, `density_example`);
/// the direction map is optional (isotropic without one).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"density_example": "circles", "direction_example": "circles-tangent", "params": {"points": 3000, "seed": 1}}))]
pub struct PlanRequest {
    /// Density PNG, base64 (standard alphabet, padding and line breaks
    /// optional; a `data:image/png;base64,…` URL is accepted as it is).
    #[schema(content_encoding = "base64", content_media_type = "image/png")]
    pub density_png: Option<String>,
    /// Built-in density example, e.g. `circles`.
    #[schema(example = "circles")]
    pub density_example: Option<String>,
    /// Direction PNG, base64 (as `density_png`).
    #[schema(content_encoding = "base64", content_media_type = "image/png")]
    pub direction_png: Option<String>,
    /// Built-in direction example, e.g. `circles-tangent`.
    pub direction_example: Option<String>,
    /// Side of rendered example maps, px (default 256, or the server's PNG
    /// side limit when smaller).
    #[schema(minimum = 1, maximum = 2048)]
    pub example_size: Option<u32>,
    #[serde(default)]
    #[schema(value_type = PlanParamsDoc)]
    pub params: PlanParams,
}

/// Multipart body of `POST /v1/plans`. Other parts are refused.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
#[serde(deny_unknown_fields)]
pub struct PlanUpload {
    /// Density map PNG (dark = dense).
    #[schema(value_type = String, format = Binary, content_media_type = "image/png")]
    pub density: Vec<u8>,
    /// Direction map PNG (thesis normal-map encoding); isotropic when absent.
    #[schema(value_type = String, format = Binary, content_media_type = "image/png", required = false)]
    pub direction: Vec<u8>,
    /// The parameters as JSON.
    #[schema(value_type = PlanParamsDoc, required = false)]
    pub params: String,
}

/// Size and origin of an input map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MapInfo {
    /// `upload`, or `example:NAME`.
    pub source: String,
    pub width_px: u32,
    pub height_px: u32,
    /// Present when the map looks like the other kind (a grey direction
    /// map, a mostly coloured density map: swapped parts?). The plan used
    /// it as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// The plan's input maps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlanMaps {
    pub density: MapInfo,
    pub direction: Option<MapInfo>,
}

/// One representation of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlanFileInfo {
    /// File name, e.g. `stitches.dst`.
    pub name: String,
    pub href: String,
    pub media_type: String,
    /// Size in bytes; absent when refused.
    pub bytes: Option<u64>,
    /// Why a machine file was not written (its URL answers this as a
    /// problem); absent when it was.
    pub refused: Option<String>,
}

/// URLs of the plan and each of its representations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlanLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub plan_json: String,
    pub stitches_dst: String,
    pub stitches_pes: String,
    pub stitches_exp: String,
    pub stitches_jef: String,
    pub stitches_csv: String,
    pub stitches_svg: String,
    pub preview_png: String,
    /// Present when a direction map was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reversed_map_png: Option<String>,
}

/// The plan resource.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Plan {
    /// Unguessable id (UUIDv7).
    pub id: String,
    pub created_at: String,
    /// When the plan and its files are deleted.
    pub expires_at: String,
    /// The parameters used (defaults filled in; `fabric_mm` is the maps').
    #[schema(value_type = PlanParamsDoc)]
    pub params: serde_json::Value,
    /// Statistics as in plan.json's `stats` (docs/plan-format.md): `scr`
    /// (null without aligned stitches), `aligned`, `unaligned`, `points`,
    /// `planned_stitches`, `needle` {stitches, jumps, trims, …}, …
    #[schema(value_type = Object)]
    pub stats: serde_json::Value,
    pub maps: PlanMaps,
    pub files: Vec<PlanFileInfo>,
    pub links: PlanLinks,
}

// ------------------------------------------------------- reading input ----

/// Where a map comes from.
#[derive(Debug, Clone)]
enum MapSource {
    Upload(Vec<u8>),
    /// Base64 text and the field it came in.
    Base64(String, &'static str),
    /// Example name, rendered at the example size.
    Example(String),
}

impl MapSource {
    fn label(&self) -> String {
        match self {
            MapSource::Example(n) => format!("example:{n}"),
            _ => "upload".into(),
        }
    }
}

/// A request, parsed and checked as far as the async side can without CPU work.
#[derive(Debug)]
struct Submission {
    density: MapSource,
    direction: Option<MapSource>,
    example_size: u32,
    params: PlanParams,
}

/// A serde error as a problem naming the field path: broken JSON is 400,
/// a value of the wrong type, out of range or unknown is 422.
fn json_error<T: serde::de::DeserializeOwned>(
    e: serde_path_to_error::Error<serde_json::Error>,
    prefix: &str,
    bytes: &[u8],
) -> ApiError {
    // serde's derive reports a key given twice at the object holding it
    // (`params`), without the key; the jobs endpoint names the key itself
    // and the rule, and so does this one.
    if e.inner().to_string().starts_with("duplicate field")
        && let Ok(Some(path)) = crate::fields::first_duplicate_key(bytes)
    {
        let field = crate::fields::join(prefix, &path);
        let message = crate::fields::duplicate_key_message(&path);
        return ApiError::invalid(
            "duplicate_field",
            field.clone(),
            Some("each field at most once".into()),
            format!("{field}: {message}"),
        );
    }
    // No key is literally given twice, so one came under two names (a
    // field and its alias: `radius` and `radius_mm`): named by the one
    // serde reports, in the object serde's path gives.
    if let Some(name) = e
        .inner()
        .to_string()
        .strip_prefix("duplicate field `")
        .and_then(|r| r.split('`').next())
    {
        let holder = e.path().to_string();
        let holder = if holder == "." { String::new() } else { holder };
        let field = crate::fields::join(prefix, &crate::fields::join(&holder, name));
        return ApiError::invalid(
            "duplicate_field",
            field.clone(),
            Some("each field at most once".into()),
            format!(
                "{field}: given twice, under two of its names (a field and its alias); send it once"
            ),
        );
    }
    // serde_json's streaming reader calls a value of the wrong type where
    // a name from a fixed set belongs (`"planner": null`) a syntax error
    // ("expected value"), though the document is valid JSON: read as a
    // value, the field and the names it takes come out.
    use serde_json::error::Category;
    if matches!(e.inner().classify(), Category::Syntax | Category::Eof)
        && let Ok(v) = serde_json::from_slice::<serde_json::Value>(bytes)
        && let Err(typed) = crate::fields::from_value::<T>(v)
    {
        return field_error(typed, prefix);
    }
    field_error(crate::fields::FieldError::of(e), prefix)
}

/// serde's derive also reads a struct from an array of its fields in order
/// (`"params": [300, "dither"]` was a plan), which the streaming parse
/// cannot refuse; a document that holds an array at all is read once more,
/// strictly ([`crate::fields::from_value`]).
fn refuse_arrays_as_objects<T: serde::de::DeserializeOwned>(
    bytes: &[u8],
    prefix: &str,
) -> Result<(), ApiError> {
    if !bytes.contains(&b'[') {
        return Ok(());
    }
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(bytes) else {
        return Ok(());
    };
    crate::fields::from_value::<T>(v)
        .map(drop)
        .map_err(|e| field_error(e, prefix))
}

fn field_error(e: crate::fields::FieldError, prefix: &str) -> ApiError {
    let field = e.field(prefix);
    let inner = e.error;
    let msg = inner.to_string();
    let shown = if field.is_empty() {
        "body"
    } else {
        field.as_str()
    };
    use serde_json::error::Category;
    let out_of_range = msg.starts_with("number out of range");
    // Inside a value, serde_json reports an array longer than its fixed
    // length (a boundary point of 3 numbers) as trailing characters: a
    // wrong value, not broken JSON.
    let too_long = msg.starts_with("trailing characters") && !field.is_empty() && field != prefix;
    if too_long {
        return ApiError::invalid(
            "invalid_parameter",
            shown,
            Some("a point is exactly [x, y]".into()),
            format!("{shown}: too many numbers; a point is exactly [x, y] ({msg})"),
        );
    }
    match inner.classify() {
        Category::Syntax | Category::Eof | Category::Io if !out_of_range => ApiError::bad_request(
            "malformed_json",
            Some(if prefix.is_empty() { "body" } else { prefix }),
            format!("{}: {msg}", if prefix.is_empty() { "body" } else { prefix }),
        ),
        _ => ApiError::invalid(
            if msg.starts_with("unknown field") {
                "unknown_field"
            } else {
                "invalid_parameter"
            },
            shown,
            if out_of_range {
                Some(crate::fields::FINITE_DOUBLE.to_string())
            } else {
                crate::fields::expected_in(&msg)
            },
            format!("{shown}: {msg}"),
        ),
    }
}

fn parse_params(bytes: &[u8]) -> Result<PlanParams, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let p: PlanParams = serde_path_to_error::deserialize(&mut de)
        .map_err(|e| json_error::<PlanParams>(e, "params", bytes))?;
    de.end().map_err(|e| {
        ApiError::bad_request("malformed_json", Some("params"), format!("params: {e}"))
    })?;
    refuse_arrays_as_objects::<PlanParams>(bytes, "params")?;
    Ok(p)
}

fn check_example(name: &str, field: &'static str, want: ex::ExampleKind) -> Result<(), ApiError> {
    let known = || {
        ex::EXAMPLES
            .iter()
            .filter(|e| e.kind == want)
            .map(|e| e.name)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let kind = match want {
        ex::ExampleKind::Density => "density",
        ex::ExampleKind::Direction => "direction",
    };
    match ex::find(name) {
        Some(e) if e.kind == want => Ok(()),
        Some(_) => Err(ApiError::invalid(
            "wrong_example_kind",
            field,
            Some(known()),
            format!(
                "{field}: `{name}` is not a {kind} map; use one of {}",
                known()
            ),
        )),
        None => Err(ApiError::invalid(
            "unknown_example",
            field,
            Some(known()),
            format!("{field}: unknown example map `{name}`; known: {}", known()),
        )),
    }
}

pub(super) fn body_read_error(status: StatusCode, text: String, limit: usize) -> ApiError {
    if status == StatusCode::PAYLOAD_TOO_LARGE || text.contains("length limit") {
        ApiError::PayloadTooLarge {
            limit: Some(limit),
            detail: format!("the request body exceeds the limit of {limit} bytes"),
        }
    } else {
        ApiError::bad_request("unreadable_body", Some("body"), text)
    }
}

/// What a multipart read that failed on the body itself answers, as a
/// JSON body's read does: 413 on the body-size limit (a chunked body meets
/// it only while its parts are read), 400 `unreadable_body` on the read
/// timeout; None when it failed for another reason (a malformed body).
pub(super) fn multipart_body_failure(
    e: &axum::extract::multipart::MultipartError,
    limit: usize,
) -> Option<ApiError> {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE || in_chain(e, "length limit exceeded") {
        return Some(body_read_error(
            StatusCode::PAYLOAD_TOO_LARGE,
            e.body_text(),
            limit,
        ));
    }
    // tower-http's body timeout ("data was not received within the
    // designated timeout"), which multer reports as "failed to read stream".
    in_chain(e, "designated timeout").then(|| {
        ApiError::bad_request(
            "unreadable_body",
            Some("body"),
            "the request body was not received within the read timeout",
        )
    })
}

/// Does an error down `e`'s source chain say `needle`? The body's error
/// sits somewhere down it (multer wraps it).
fn in_chain(e: &(dyn std::error::Error + 'static), needle: &str) -> bool {
    let mut cur = Some(e);
    while let Some(err) = cur {
        if err.to_string().contains(needle) {
            return true;
        }
        cur = err.source();
    }
    false
}

async fn read_multipart(s: &AppState, req: Request) -> Result<Submission, ApiError> {
    let limit = s.config.limits.max_body_bytes;
    let mut mp = Multipart::from_request(req, s)
        .await
        .map_err(|e| ApiError::bad_request("bad_multipart", Some("body"), e.body_text()))?;
    let mut files: BTreeMap<&'static str, Vec<u8>> = BTreeMap::new();
    let mut params = None;
    loop {
        let field = match mp.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                if let Some(too_large) = multipart_body_failure(&e, limit) {
                    return Err(too_large);
                }
                return Err(ApiError::bad_request(
                    "bad_multipart",
                    Some("body"),
                    format!("malformed multipart body: {}", e.body_text()),
                ));
            }
        };
        let name = field.name().unwrap_or("").to_string();
        let part: &'static str = match name.as_str() {
            "density" => "density",
            "direction" => "direction",
            "params" => "params",
            "" => {
                return Err(ApiError::invalid(
                    "unknown_part",
                    "(unnamed part)",
                    Some("parts density, direction, params".into()),
                    "a part without a name; expected density, direction, params",
                ));
            }
            _ => {
                return Err(ApiError::invalid(
                    "unknown_part",
                    name.clone(),
                    Some("parts density, direction, params".into()),
                    format!("unknown part `{name}`; expected density, direction, params"),
                ));
            }
        };
        let bytes = field.bytes().await.map_err(|e| {
            multipart_body_failure(&e, limit).unwrap_or_else(|| {
                ApiError::bad_request(
                    "bad_multipart",
                    Some(part),
                    format!("part `{part}`: {}", e.body_text()),
                )
            })
        })?;
        let duplicate = if part == "params" {
            params.replace(bytes).is_some()
        } else {
            files.insert(part, bytes.to_vec()).is_some()
        };
        if duplicate {
            return Err(ApiError::invalid(
                "duplicate_part",
                part,
                Some("each part at most once".into()),
                format!("part `{part}` was sent more than once"),
            ));
        }
    }
    if files.is_empty() && params.is_none() {
        return Err(ApiError::bad_request(
            "empty_body",
            Some("body"),
            "the multipart body has no parts; send a `density` PNG part",
        ));
    }
    let density = files.remove("density").ok_or_else(|| {
        ApiError::invalid(
            "missing_part",
            "density",
            None,
            "the `density` part (a PNG) is required",
        )
    })?;
    let params = match params {
        Some(b) if !b.iter().all(u8::is_ascii_whitespace) => parse_params(&b)?,
        _ => PlanParams::default(),
    };
    Ok(Submission {
        density: MapSource::Upload(density),
        direction: files.remove("direction").map(MapSource::Upload),
        // Uploads are not examples; one default size for every form.
        example_size: super::examples::default_size(s),
        params,
    })
}

async fn read_json(s: &AppState, req: Request) -> Result<Submission, ApiError> {
    let limit = s.config.limits.max_body_bytes;
    let bytes = Bytes::from_request(req, s)
        .await
        .map_err(|e| body_read_error(e.status(), e.body_text(), limit))?;
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(ApiError::bad_request(
            "empty_body",
            Some("body"),
            "the body is empty; send a JSON object with density_png or density_example",
        ));
    }
    // Valid JSON of another shape (an array, a string) is the wrong body,
    // not a wrong first field: serde would read an array as the fields in
    // order and blame `[0]`.
    if !bytes.trim_ascii_start().starts_with(b"{")
        && let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes)
    {
        return Err(ApiError::invalid(
            "invalid_parameter",
            "body",
            Some("a JSON object".into()),
            format!(
                "body: expected a JSON object with density_png or density_example, got {}",
                match v {
                    serde_json::Value::Array(_) => "an array",
                    serde_json::Value::String(_) => "a string",
                    serde_json::Value::Number(_) => "a number",
                    serde_json::Value::Bool(_) => "a boolean",
                    serde_json::Value::Null => "null",
                    serde_json::Value::Object(_) => "an object",
                }
            ),
        ));
    }
    let mut de = serde_json::Deserializer::from_slice(&bytes);
    let body: PlanRequest = serde_path_to_error::deserialize(&mut de)
        .map_err(|e| json_error::<PlanRequest>(e, "", &bytes))?;
    de.end()
        .map_err(|e| ApiError::bad_request("malformed_json", Some("body"), format!("body: {e}")))?;
    refuse_arrays_as_objects::<PlanRequest>(&bytes, "")?;
    let pick = |png: Option<String>,
                example: Option<String>,
                png_field: &'static str,
                ex_field: &'static str,
                kind: ex::ExampleKind|
     -> Result<Option<MapSource>, ApiError> {
        match (png, example) {
            (Some(_), Some(_)) => Err(ApiError::invalid(
                "conflicting_fields",
                ex_field,
                Some(format!("one of {png_field}, {ex_field}")),
                format!("give {png_field} or {ex_field}, not both"),
            )),
            (Some(b), None) => Ok(Some(MapSource::Base64(b, png_field))),
            (None, Some(n)) => {
                check_example(&n, ex_field, kind)?;
                Ok(Some(MapSource::Example(n)))
            }
            (None, None) => Ok(None),
        }
    };
    let density = pick(
        body.density_png,
        body.density_example,
        "density_png",
        "density_example",
        ex::ExampleKind::Density,
    )?
    .ok_or_else(|| {
        ApiError::invalid(
            "missing_field",
            "density_png",
            None,
            "a density map is required: give density_png (base64 PNG) or density_example (a name from GET /v1/examples)",
        )
    })?;
    let direction = pick(
        body.direction_png,
        body.direction_example,
        "direction_png",
        "direction_example",
        ex::ExampleKind::Direction,
    )?;
    let names_an_example = matches!(density, MapSource::Example(_))
        || matches!(direction, Some(MapSource::Example(_)));
    if body.example_size.is_some() && !names_an_example {
        return Err(ApiError::invalid(
            "invalid_parameter",
            "example_size",
            Some("only with density_example or direction_example".into()),
            "example_size: sizes built-in example maps, and this request names none (its maps are uploaded); leave it out",
        ));
    }
    let max = max_size(s);
    let example_size = body
        .example_size
        .unwrap_or_else(|| super::examples::default_size(s));
    if example_size == 0 || example_size > max {
        return Err(ApiError::invalid(
            "size_out_of_range",
            "example_size",
            Some(format!("1..={max} px")),
            format!("example_size: {example_size} px is outside 1..={max}"),
        ));
    }
    Ok(Submission {
        density,
        direction,
        example_size,
        params: body.params,
    })
}

// ----------------------------------------------------------- planning ----

/// A plan run's error as a problem: the field path is prefixed `params.`
/// for parameters; maps keep their part name.
fn input_error(e: InputError, density_field: &str, direction_field: &str) -> ApiError {
    let raw = e.field();
    let field = match raw.as_str() {
        "density" => density_field.to_string(),
        "direction" => direction_field.to_string(),
        "" => "params".to_string(),
        f => format!("params.{f}"),
    };
    if let InputError::Params(PlanError::Sampling(msg)) = &e {
        // Sampler messages start with their field (`points: …`, `density: …`).
        let f = match msg.split(':').next().unwrap_or("") {
            "density" => density_field.to_string(),
            "" => "params".into(),
            f => format!("params.{f}"),
        };
        return ApiError::invalid("invalid_parameter", f, None, msg.clone());
    }
    let internal = matches!(
        &e,
        InputError::Params(PlanError::Planning(
            crate::planning::PlanningError::Internal(_)
                | crate::planning::PlanningError::PointOutside { .. }
        ))
    );
    if internal {
        return ApiError::Internal(e.to_string());
    }
    let code = match &e {
        InputError::Map(crate::maps::MapError::TooLarge { .. }) => "image_too_large",
        InputError::Map(crate::maps::MapError::TooManyBytes { .. }) => "image_too_large",
        InputError::Map(crate::maps::MapError::AllocationLimit { .. }) => "image_too_large",
        InputError::Map(crate::maps::MapError::NotPng { .. }) => "not_png",
        InputError::Map(crate::maps::MapError::Corrupt { .. }) => "corrupt_png",
        InputError::Map(_) | InputError::EmptyDensity => "invalid_map",
        InputError::Params(_) => "invalid_parameter",
    };
    // The rule a file that is no PNG broke is being one.
    let limit = e
        .limit()
        .or_else(|| matches!(code, "not_png" | "corrupt_png").then(|| "a PNG image".to_string()));
    ApiError::invalid(code, field, limit, e.to_string())
}

/// What a successful run hands back to the async side.
struct Planned {
    params: serde_json::Value,
    stats: serde_json::Value,
    maps: PlanMaps,
    files: plan_run::PlanFiles,
}

fn map_bytes(src: &MapSource, size: u32, field: &'static str) -> Result<Vec<u8>, ApiError> {
    match src {
        MapSource::Upload(b) => Ok(b.clone()),
        MapSource::Base64(text, f) => {
            // Line breaks (`base64` without -w0) and padding are tolerated,
            // and so is a data URL (`canvas.toDataURL()` in a front end).
            let clean: String = text.chars().filter(|c| !c.is_ascii_whitespace()).collect();
            let payload = match clean.split_once(',') {
                Some((head, rest)) if head.to_ascii_lowercase().starts_with("data:") => {
                    if !head.to_ascii_lowercase().ends_with(";base64") {
                        return Err(ApiError::invalid(
                            "bad_base64",
                            *f,
                            Some("a base64 data URL (data:image/png;base64,…)".into()),
                            format!("{f}: a data URL must be base64 (data:image/png;base64,…)"),
                        ));
                    }
                    rest
                }
                _ => clean.as_str(),
            };
            base64::engine::general_purpose::STANDARD_NO_PAD
                .decode(payload.trim_end_matches('='))
                .map_err(|e| {
                    ApiError::invalid(
                        "bad_base64",
                        *f,
                        Some("base64, standard alphabet".into()),
                        format!("{f}: not valid base64 (standard alphabet): {e}"),
                    )
                })
        }
        MapSource::Example(n) => ex::png(n, size)
            .map_err(|e| ApiError::invalid("bad_example", field, None, e.to_string())),
    }
}

/// The CPU part: decode, validate, plan, render. Runs on the pool.
fn run_plan(
    job: Submission,
    limits: &crate::maps::DecodeLimits,
    cancel: &std::sync::atomic::AtomicBool,
) -> Result<Planned, ApiError> {
    let dfield = field_of(&job.density, "density");
    let rfield = job
        .direction
        .as_ref()
        .map_or("direction", |r| field_of(r, "direction"));
    let density = map_bytes(&job.density, job.example_size, dfield)?;
    let direction = job
        .direction
        .as_ref()
        .map(|d| map_bytes(d, job.example_size, rfield))
        .transpose()?;
    let inputs = PlanInputs::decode(&density, direction.as_deref(), &job.params, limits)
        .map_err(|e| input_error(e, dfield, rfield))?;
    let pixels = inputs.density.width() as usize * inputs.density.height() as usize;
    let points = inputs.params.points;
    if points > pixels {
        return Err(ApiError::invalid(
            "too_many_points",
            "params.points",
            Some(format!(
                "at most one point per density-map pixel: {pixels} for {}x{} px",
                inputs.density.width(),
                inputs.density.height()
            )),
            format!(
                "params.points: {points} points on a {}x{} px density map is more than one per pixel ({pixels}); send a larger map or ask for fewer points",
                inputs.density.width(),
                inputs.density.height()
            ),
        ));
    }
    let doc = inputs
        .plan(cancel)
        .map_err(|e| input_error(InputError::Params(e), dfield, rfield))?;
    let files = plan_run::render(&doc, inputs.direction.as_ref(), &Format::ALL);
    let info = |src: &MapSource, w: u32, h: u32, note: &Option<String>| MapInfo {
        source: src.label(),
        width_px: w,
        height_px: h,
        note: note.clone(),
    };
    Ok(Planned {
        params: serde_json::to_value(&doc.params).map_err(|e| ApiError::Internal(e.to_string()))?,
        stats: serde_json::to_value(&doc.stats).map_err(|e| ApiError::Internal(e.to_string()))?,
        maps: PlanMaps {
            density: info(
                &job.density,
                inputs.density.width(),
                inputs.density.height(),
                &inputs.density_note,
            ),
            direction: match (&job.direction, &inputs.direction) {
                (Some(src), Some(d)) => {
                    Some(info(src, d.width(), d.height(), &inputs.direction_note))
                }
                _ => None,
            },
        },
        files,
    })
}

fn field_of(src: &MapSource, part: &'static str) -> &'static str {
    match (src, part) {
        (MapSource::Upload(_), p) => p,
        (MapSource::Base64(_, f), _) => f,
        (MapSource::Example(_), "density") => "density_example",
        (MapSource::Example(_), _) => "direction_example",
    }
}

fn rfc3339(t: DateTime<Utc>) -> String {
    t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

fn links(id: &str, with_reversed: bool) -> PlanLinks {
    let base = format!("/v1/plans/{id}");
    let f = |name: &str| format!("{base}/{name}");
    PlanLinks {
        plan_json: f("plan.json"),
        stitches_dst: f("stitches.dst"),
        stitches_pes: f("stitches.pes"),
        stitches_exp: f("stitches.exp"),
        stitches_jef: f("stitches.jef"),
        stitches_csv: f("stitches.csv"),
        stitches_svg: f("stitches.svg"),
        preview_png: f("preview.png"),
        reversed_map_png: with_reversed.then(|| f("reversed-map.png")),
        self_: base,
    }
}

/// The problem a refused machine file answers with.
fn refused_problem(r: &plan_run::RefusedFile) -> Problem {
    let detail = r.advice();
    // Violations start with the limit's name (`max_penetrations: …`).
    let limit_field = match &r.error {
        crate::export::ExportError::Refused { first, .. } => first
            .to_string()
            .split(':')
            .next()
            .map(|f| format!("params.limits.{f}")),
        _ => None,
    };
    problem(
        StatusCode::UNPROCESSABLE_ENTITY,
        "export_refused",
        format!(
            "{}: the plan stands, but this machine file breaks a machine limit and was not written: {detail}",
            r.name
        ),
        Some(limit_field.unwrap_or_else(|| r.name.clone())),
        Some(detail),
    )
}

/// Plan stitches.
#[utoipa::path(
    post,
    path = "/v1/plans",
    tag = "plans",
    request_body(
        description = "multipart (`density` PNG required, `direction` PNG optional, `params` JSON) or JSON (base64 maps or example names)",
        content(
            (PlanUpload = "multipart/form-data"),
            (PlanRequest = "application/json"),
        )
    ),
    responses(
        (status = 201, description = "planned; the body is the plan resource", body = Plan,
         headers(("Location" = String, description = "the plan's URL"), ("ETag" = String))),
        (status = 400, description = "malformed body (broken JSON or multipart)", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "API keys are on and no valid bearer token was sent", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "neither multipart/form-data nor application/json, or a Content-Encoding other than identity", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "invalid part or parameter (the problem names the field path and the limit), or the plan exceeded its deadline", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "CPU slots and queue full, or shutting down", body = Problem, content_type = "application/problem+json",
         headers(("Retry-After" = u64, description = "seconds"))),
    ),
    security((), ("bearer" = []))
)]
pub async fn create(State(s): State<AppState>, req: Request) -> Result<Response, ApiError> {
    let outcome = create_inner(&s, req).await;
    let label = match &outcome {
        Ok(_) => "created",
        Err(ApiError::Overloaded { .. } | ApiError::Unavailable { .. }) => "overloaded",
        Err(ApiError::Invalid { code, .. }) if *code == "deadline_exceeded" => "deadline",
        Err(ApiError::Internal(_)) => "failed",
        Err(_) => "invalid",
    };
    s.metrics.record_plan(label);
    outcome
}

async fn create_inner(s: &AppState, req: Request) -> Result<Response, ApiError> {
    ApiError::check_body_headers(req.headers())?;
    let ct = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let essence = ct.split(';').next().unwrap_or("").trim().to_string();
    let job = if essence == "multipart/form-data" {
        read_multipart(s, req).await?
    } else if essence == "application/json" || essence.ends_with("+json") {
        read_json(s, req).await?
    } else {
        return Err(ApiError::UnsupportedMediaType {
            got: if ct.is_empty() { "(none)".into() } else { ct },
            expected: "multipart/form-data or application/json",
        });
    };
    let max_points = s.config.limits.max_points;
    // Points are counted against this server's limit, not the library's.
    if job.params.points == 0 {
        return Err(ApiError::invalid(
            "invalid_parameter",
            "params.points",
            Some(format!("1..={max_points}")),
            format!("params.points: 0 is outside 1..={max_points}"),
        ));
    }
    if job.params.points > max_points {
        return Err(ApiError::invalid(
            "too_many_points",
            "params.points",
            Some(format!("1..={max_points}")),
            format!(
                "params.points: {} is more than this server's limit of {max_points} points per plan (larger plans: POST /v1/jobs)",
                job.params.points
            ),
        ));
    }
    let limits = s.config.limits.decode;
    let deadline = s.config.limits.plan_timeout;
    let planned = s
        .cpu
        .run(deadline, move |cancel| {
            let out = run_plan(job, &limits, cancel);
            // A cancelled run is reported by the pool (its deadline, or
            // the end of the shutdown grace).
            if cancel.load(Ordering::SeqCst) {
                tracing::info!("plan cancelled (its deadline, or the shutdown grace, ran out)");
            }
            out
        })
        .await
        .map_err(|e| cpu_error(s, e))??;
    let id = Uuid::now_v7();
    let now = Utc::now();
    let ttl = chrono::Duration::from_std(s.store.retention().ttl).unwrap_or(chrono::Duration::MAX);
    let expires = now
        .checked_add_signed(ttl)
        .unwrap_or(DateTime::<Utc>::MAX_UTC);
    let id_s = id.to_string();
    let base = format!("/v1/plans/{id_s}");
    let mut infos = Vec::new();
    let mut artefacts = Vec::new();
    for f in planned.files.files {
        infos.push(PlanFileInfo {
            href: format!("{base}/{}", f.name),
            name: f.name.clone(),
            media_type: f.media_type.into(),
            bytes: Some(f.bytes.len() as u64),
            refused: None,
        });
        artefacts.push(Artefact {
            etag: etag_of(&f.bytes),
            name: f.name,
            media_type: f.media_type.into(),
            body: f.bytes,
        });
    }
    for r in &planned.files.refused {
        let p = refused_problem(r);
        let body = serde_json::to_vec(&p).map_err(|e| ApiError::Internal(e.to_string()))?;
        infos.push(PlanFileInfo {
            href: format!("{base}/{}", r.name),
            name: r.name.clone(),
            media_type: r.format.media_type().into(),
            bytes: None,
            refused: Some(p.detail.clone()),
        });
        artefacts.push(Artefact {
            etag: etag_of(&body),
            name: r.name.clone(),
            media_type: PROBLEM_JSON.into(),
            body,
        });
    }
    let order = |n: &str| REPRESENTATIONS.iter().position(|r| r.0 == n);
    infos.sort_by_key(|i| order(&i.name));
    let resource = Plan {
        id: id_s.clone(),
        created_at: rfc3339(now),
        expires_at: rfc3339(expires),
        params: planned.params,
        stats: planned.stats,
        links: links(&id_s, planned.maps.direction.is_some()),
        maps: planned.maps,
        files: infos,
    };
    let body = serde_json::to_vec(&resource).map_err(|e| ApiError::Internal(e.to_string()))?;
    s.store
        .insert_plan(id, body.clone(), artefacts, now)
        .await
        .map_err(|e| match e {
            StoreError::TooLarge { size, cap } => ApiError::invalid(
                "plan_too_large",
                "params.points",
                Some(format!("{cap} bytes of plan storage")),
                format!("the plan and its files are {size} bytes, more than the store's cap of {cap} bytes; ask for fewer points"),
            ),
            other => ApiError::Internal(other.to_string()),
        })?;
    let etag = etag_of(&body);
    let mut res = (StatusCode::CREATED, body).into_response();
    let h = res.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    if let Ok(v) = HeaderValue::from_str(&base) {
        h.insert(header::LOCATION, v);
    }
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    Ok(res)
}

// ------------------------------------------------------------ reading ----

fn parse_id(id: &str) -> Result<Uuid, ApiError> {
    Uuid::try_parse(id)
        .ok()
        .filter(|u| u.to_string() == id.to_ascii_lowercase())
        .ok_or_else(|| ApiError::not_found(format!("plan `{id}`")))
}

fn caching(expires_at: DateTime<Utc>) -> Caching {
    let left = (expires_at - Utc::now()).num_seconds().max(0) as u64;
    Caching::Immutable { max_age_s: left }
}

/// The plan resource.
#[utoipa::path(
    get,
    path = "/v1/plans/{id}",
    tag = "plans",
    params(("id" = String, Path, description = "the plan id (UUID)")),
    responses(
        (status = 200, description = "the plan", body = Plan,
         headers(("ETag" = String), ("Cache-Control" = String))),
        (status = 304, description = "not modified (If-None-Match)"),
        (status = 412, description = "If-Match names no current representation", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "missing or invalid bearer token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "no such plan (never existed, malformed id, or expired)", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn get_plan(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let uuid = parse_id(&id)?;
    let plan = s
        .store
        .get_plan(uuid, Utc::now())
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))?
        .ok_or_else(|| ApiError::not_found(format!("plan `{id}`")))?;
    let etag = etag_of(&plan.resource);
    Ok(representation(
        &headers,
        "application/json",
        None,
        &etag,
        caching(plan.expires_at),
        plan.resource,
    ))
}

/// One stored representation: the bytes, or the problem a refused machine
/// file answers with.
async fn artefact(
    s: &AppState,
    id: &str,
    name: &'static str,
    headers: &HeaderMap,
) -> Result<Response, ApiError> {
    let uuid = parse_id(id)?;
    let now = Utc::now();
    let plan = s
        .store
        .get_plan(uuid, now)
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))?
        .ok_or_else(|| ApiError::not_found(format!("plan `{id}`")))?;
    let a = s
        .store
        .get_artefact(uuid, name, now)
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))?
        .ok_or_else(|| {
            ApiError::not_found(format!(
                "`{name}` of plan `{id}` (reversed-map.png exists only for plans with a direction map)"
            ))
        })?;
    if a.media_type == PROBLEM_JSON {
        let p: Problem =
            serde_json::from_slice(&a.body).map_err(|e| ApiError::Internal(e.to_string()))?;
        return Ok(problem_response(&p));
    }
    // The whole id: a UUIDv7's first digits are its clock, so any prefix
    // repeats across the plans of a minute and saved files would overwrite
    // each other.
    let filename = format!("{id}-{name}");
    Ok(representation(
        headers,
        &a.media_type,
        Some(&filename),
        &a.etag,
        caching(plan.expires_at),
        a.body,
    ))
}

/// One handler and OpenAPI path per representation.
macro_rules! representation_handler {
    ($fn:ident, $path:tt, $name:tt, $media:tt, $desc:tt, $body:tt) => {
        #[doc = $desc]
        #[utoipa::path(
            get,
            path = $path,
            tag = "plans",
            params(("id" = String, Path, description = "the plan id (UUID)")),
            responses(
                (status = 200, description = $desc, content_type = $media, body = $body,
                 headers(("ETag" = String), ("Cache-Control" = String), ("Content-Disposition" = String))),
                (status = 304, description = "not modified (If-None-Match)"),
                (status = 412, description = "If-Match names no current representation", body = Problem, content_type = "application/problem+json"),
                (status = 401, description = "missing or invalid bearer token", body = Problem, content_type = "application/problem+json"),
                (status = 404, description = "no such plan or representation", body = Problem, content_type = "application/problem+json"),
                (status = 422, description = "this machine file breaks a machine limit of the plan and was not written (the problem names the limit)", body = Problem, content_type = "application/problem+json"),
            ),
            security((), ("bearer" = []))
        )]
        pub async fn $fn(
            State(s): State<AppState>,
            ApiPath(id): ApiPath<String>,
            headers: HeaderMap,
        ) -> Result<Response, ApiError> {
            artefact(&s, &id, $name, &headers).await
        }
    };
}

representation_handler!(
    plan_json,
    "/v1/plans/{id}/plan.json",
    "plan.json",
    "application/json",
    "plan.json: points, stitches, jumps, needle events, params, stats (docs/plan-format.md).",
    Object
);
representation_handler!(
    stitches_dst,
    "/v1/plans/{id}/stitches.dst",
    "stitches.dst",
    "application/x-dst",
    "Tajima DST machine file.",
    [u8]
);
representation_handler!(
    stitches_pes,
    "/v1/plans/{id}/stitches.pes",
    "stitches.pes",
    "application/x-pes",
    "Brother PES (v1 with PEC) machine file.",
    [u8]
);
representation_handler!(
    stitches_exp,
    "/v1/plans/{id}/stitches.exp",
    "stitches.exp",
    "application/x-exp",
    "Melco EXP machine file.",
    [u8]
);
representation_handler!(
    stitches_jef,
    "/v1/plans/{id}/stitches.jef",
    "stitches.jef",
    "application/x-jef",
    "Janome JEF machine file.",
    [u8]
);
representation_handler!(
    stitches_csv,
    "/v1/plans/{id}/stitches.csv",
    "stitches.csv",
    "text/csv",
    "The needle path as Embroidermodder CSV (absolute mm, +y up).",
    String
);
representation_handler!(
    stitches_svg,
    "/v1/plans/{id}/stitches.svg",
    "stitches.svg",
    "image/svg+xml",
    "SVG at true size (mm), stitches as polylines.",
    String
);
representation_handler!(
    preview_png,
    "/v1/plans/{id}/preview.png",
    "preview.png",
    "image/png",
    "Preview: aligned blue, unaligned red, isotropic grey, jumps dashed orange, boundaries black.",
    [u8]
);
representation_handler!(
    reversed_map_png,
    "/v1/plans/{id}/reversed-map.png",
    "reversed-map.png",
    "image/png",
    "The thesis' reversed map (only for plans with a direction map).",
    [u8]
);

/// The `/v1/plans` routes (the caller adds auth and state).
pub fn routes() -> axum::Router<AppState> {
    use axum::routing::{get, post};
    axum::Router::new()
        .route("/v1/plans", post(create))
        .route("/v1/plans/{id}", get(get_plan))
        .route("/v1/plans/{id}/plan.json", get(plan_json))
        .route("/v1/plans/{id}/stitches.dst", get(stitches_dst))
        .route("/v1/plans/{id}/stitches.pes", get(stitches_pes))
        .route("/v1/plans/{id}/stitches.exp", get(stitches_exp))
        .route("/v1/plans/{id}/stitches.jef", get(stitches_jef))
        .route("/v1/plans/{id}/stitches.csv", get(stitches_csv))
        .route("/v1/plans/{id}/stitches.svg", get(stitches_svg))
        .route("/v1/plans/{id}/preview.png", get(preview_png))
        .route("/v1/plans/{id}/reversed-map.png", get(reversed_map_png))
}

/// The OpenAPI part for the plan endpoints, merged into the service's spec.
#[derive(utoipa::OpenApi)]
#[openapi(
    paths(
        create,
        get_plan,
        plan_json,
        stitches_dst,
        stitches_pes,
        stitches_exp,
        stitches_jef,
        stitches_csv,
        stitches_svg,
        preview_png,
        reversed_map_png
    ),
    components(schemas(
        Plan,
        PlanLinks,
        PlanMaps,
        MapInfo,
        PlanFileInfo,
        PlanRequest,
        PlanUpload,
        PlanParamsDoc,
        FabricDoc,
        MachineLimitsDoc,
        PlannerDoc,
        CostDoc,
        SamplingDoc
    ))
)]
pub struct PlansDoc;

#[cfg(test)]
mod tests {
    use super::*;
    use utoipa::OpenApi;

    /// The documented parameter schema lists exactly the fields the library
    /// accepts, so the OpenAPI document cannot drift from `PlanParams`.
    #[test]
    fn params_schema_matches_the_library() {
        let doc = serde_json::to_value(PlansDoc::openapi()).unwrap();
        let schemas = &doc["components"]["schemas"];
        let keys = |v: &serde_json::Value| {
            let mut k: Vec<String> = v["properties"]
                .as_object()
                .unwrap()
                .keys()
                .cloned()
                .collect();
            k.sort();
            k
        };
        let lib = |v: serde_json::Value| {
            let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        assert_eq!(
            keys(&schemas["PlanParamsDoc"]),
            lib(serde_json::to_value(PlanParams::default()).unwrap())
        );
        assert_eq!(
            keys(&schemas["MachineLimitsDoc"]),
            lib(serde_json::to_value(crate::needle::MachineLimits::default()).unwrap())
        );
        assert_eq!(schemas["PlanParamsDoc"]["additionalProperties"], false);
        assert_eq!(schemas["PlanUpload"]["additionalProperties"], false);
        // Every representation has a route and a link.
        let links = serde_json::to_value(links("x", true)).unwrap();
        for (name, media, key) in REPRESENTATIONS {
            assert_eq!(links[key], format!("/v1/plans/x/{name}"));
            let path = format!("/v1/plans/{{id}}/{name}");
            let content = &doc["paths"][&path]["get"]["responses"]["200"]["content"];
            assert!(content.get(media).is_some(), "{path}: {content}");
        }
        for f in Format::ALL {
            let name = plan_run::stitches_name(f);
            let r = REPRESENTATIONS.iter().find(|r| r.0 == name).unwrap();
            assert_eq!(r.1, f.media_type());
        }
    }

    #[test]
    fn serde_errors_name_the_field_path() {
        let field = |body: &str| match parse_params(body.as_bytes()) {
            Err(ApiError::Invalid { field, .. }) => format!("422 {field}"),
            Err(ApiError::BadRequest { field, .. }) => format!("400 {}", field.unwrap()),
            Err(e) => format!("other {e}"),
            Ok(_) => "ok".into(),
        };
        assert_eq!(field(r#"{"points": 10}"#), "ok");
        assert_eq!(field(r#"{"omega": "NaN"}"#), "422 params.omega");
        assert_eq!(field(r#"{"omega": 1e999}"#), "422 params.omega");
        assert_eq!(
            field(r#"{"limits": {"max_stitch_mm": "x"}}"#),
            "422 params.limits.max_stitch_mm"
        );
        assert_eq!(
            field(r#"{"limits": {"colour": 1}}"#),
            "422 params.limits.colour"
        );
        assert_eq!(field(r#"{"colour": 1}"#), "422 params.colour");
        assert_eq!(
            field(r#"{"boundaries": [[[1, 2], [3, "NaN"]]]}"#),
            "422 params.boundaries[0][1][1]"
        );
        assert_eq!(field(r#"{"points": 10"#), "400 params");
        assert_eq!(field(r#"{"points": 10} x"#), "400 params");
        assert_eq!(field(r#"{"points": -1}"#), "422 params.points");
        assert_eq!(
            field(r#"{"boundaries": [[[1, 2, 3], [4, 5]]]}"#),
            "422 params.boundaries[0][0]"
        );
        assert_eq!(
            field(r#"{"boundaries": [[[1], [4, 5]]]}"#),
            "422 params.boundaries[0][0]"
        );
        assert_eq!(
            field(r#"{"boundaries": [[[1, 2,], [4, 5]]]}"#),
            "400 params"
        );
    }
}

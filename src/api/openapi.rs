//! The OpenAPI 3.1 document, generated from the handlers' annotations.
//! `openapi/openapi.json` is this document, committed; a test fails when
//! the two drift (`UPDATE_OPENAPI=1 cargo test --test it api_openapi`
//! rewrites the file).
//!
//! Not hand-written: change the handlers, then regenerate.

use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

#[derive(OpenApi)]
#[openapi(
    info(
        title = "anistitch",
        description = "Plans embroidery stitches that program how fabric stretches: upload a density map \
(and optionally a direction map), get a plan and its machine files. Every error is application/problem+json (RFC 9457).",
        license(name = "MIT OR Apache-2.0", identifier = "MIT OR Apache-2.0")
    ),
    paths(
        super::ops::healthz,
        super::ops::readyz,
        super::ops::metrics,
        super::examples::list,
        super::examples::png,
    ),
    components(schemas(super::Problem)),
    modifiers(&BearerAuth),
    tags(
        (name = "plans", description = "plan stitches from maps, fetch the plan's representations"),
        (name = "examples", description = "built-in example maps"),
        (name = "operations", description = "health, readiness, metrics"),
    )
)]
pub struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "Needed on /v1 only when the server runs with API keys (ANISTITCH_API_KEYS).",
                    ))
                    .build(),
            ),
        );
    }
}

/// The document.
pub fn spec() -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    doc.merge(super::plans::PlansDoc::openapi());
    doc.merge(super::jobs::JobsDoc::openapi());
    doc
}

/// The document as committed: pretty JSON and a final newline.
pub fn spec_json() -> String {
    let mut s = spec()
        .to_pretty_json()
        .expect("the OpenAPI document serialises");
    s.push('\n');
    s
}

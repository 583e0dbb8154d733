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
    every_operation_may_be_too_large(&mut doc);
    doc
}

/// The body limit holds for every request, a GET with a body included, so
/// every operation can answer 413: listed where a handler did not list it.
fn every_operation_may_be_too_large(doc: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};
    let too_large = ResponseBuilder::new()
        .description("the request body is over the server's body limit (--max-body-mib)")
        .content(
            "application/problem+json",
            ContentBuilder::new()
                .schema(Some(Ref::from_schema_name("Problem")))
                .build(),
        )
        .build();
    for item in doc.paths.paths.values_mut() {
        for op in [
            &mut item.get,
            &mut item.put,
            &mut item.post,
            &mut item.delete,
            &mut item.patch,
        ]
        .into_iter()
        .flatten()
        {
            op.responses
                .responses
                .entry("413".to_string())
                .or_insert_with(|| RefOr::T(too_large.clone()));
        }
    }
}

/// The document as committed: pretty JSON and a final newline.
pub fn spec_json() -> String {
    let mut s = spec()
        .to_pretty_json()
        .expect("the OpenAPI document serialises");
    s.push('\n');
    s
}

//! The one integration-test binary: CLI runs, oracle checks, and (later)
//! the service, each in its own module, sharing the helpers in `support`.

mod api_examples;
mod api_openapi;
mod api_ops;
mod api_plans;
mod api_readme;
mod api_support;
mod cli_maps;
mod cli_optimize;
mod cli_plan;
mod cli_sample;
mod cli_simulate;
mod design_cma;
mod export_cli;
mod export_fuzz;
mod export_oracle;
mod export_props;
mod jobs_api;
mod jobs_core;
mod jobs_crash;
mod jobs_optimize;
mod jobs_plan;
mod jobs_support;
mod support;

//! The one integration-test binary: CLI runs, oracle checks, and (later)
//! the service, each in its own module, sharing the helpers in `support`.

mod cli_maps;
mod support;

//! `anistitch maps example NAME --size PX --out FILE.png`.

use super::{CliError, CliResult, write_output};
use anistitch::maps::examples;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum MapsCommand {
    /// Write a built-in example map as a PNG (`maps list` shows the names).
    Example {
        /// flat, gradient, circles, horizontal, vertical, concentric, radial,
        /// circles-tangent, circles-normal
        name: String,
        /// Side of the square image in pixels.
        #[arg(long, default_value_t = 256, allow_negative_numbers = true,
              value_parser = clap::value_parser!(u32).range(1..=anistitch::maps::examples::MAX_SIZE_PX as i64))]
        size: u32,
        /// Output PNG file.
        #[arg(long)]
        out: PathBuf,
    },
    /// List the built-in example maps.
    List,
}

pub fn run(cmd: MapsCommand) -> CliResult {
    match cmd {
        MapsCommand::Example { name, size, out } => {
            // Maps are PNG: a name that says another format would be a
            // file that lies about what it is (`export` refuses the same).
            super::check_png_name("--out", Some(&out))?;
            let bytes = examples::png(&name, size).map_err(|e| match e {
                examples::ExampleError::Size { .. } => CliError::new("--size", e),
                examples::ExampleError::Unknown { .. } => CliError::new("NAME", e),
            })?;
            write_output("--out", &out, &bytes)
        }
        MapsCommand::List => {
            for ex in examples::EXAMPLES {
                let kind = match ex.kind {
                    examples::ExampleKind::Density => "density",
                    examples::ExampleKind::Direction => "direction",
                };
                println!("{:<16} {:<10} {}", ex.name, kind, ex.description);
            }
            Ok(())
        }
    }
}

//! Command-line front end: argument parsing, file I/O and progress bars.
//!
//! Each subcommand lives in its own file and turns arguments into library
//! calls. Nothing here computes anything the service would need too: that
//! belongs in the library. Every failure is a [`CliError`], printed as one
//! line naming the argument, with exit status 2.

// Shared helpers (read_input, progress_bar) are used by the subcommands
// that land with their stages.
#![allow(dead_code)]

mod calibrate;
mod export;
mod inspect;
mod jobs;
mod maps;
mod optimize;
mod plan;
mod sample;
mod serve;
mod simulate;

use clap::{Parser, Subcommand};
use std::path::Path;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "anistitch",
    version,
    about = "Plan embroidery that programs how fabric stretches"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// `allow_negative_numbers`: `--omega -0.1` is a value to refuse with its
// limit, not an unknown flag `-0`.
#[derive(Subcommand)]
enum Command {
    /// Built-in example maps.
    #[command(subcommand)]
    Maps(maps::MapsCommand),
    /// Sample points from a density map (dither, stratified, CVT).
    #[command(allow_negative_numbers = true)]
    Sample(sample::SampleArgs),
    /// Run the HTTP service (plans over REST, OpenAPI at /docs).
    #[command(allow_negative_numbers = true)]
    Serve(serve::ServeArgs),
    /// Write a plan's needle path as a machine file (DST, PES, EXP, JEF, CSV, SVG).
    #[command(allow_negative_numbers = true)]
    Export(export::ExportArgs),
    /// Read any DST file and print its statistics; optionally render it to PNG.
    Inspect(inspect::InspectArgs),
    /// Plan stitches from maps or points: plan.json (+ preview PNGs).
    #[command(allow_negative_numbers = true)]
    Plan(Box<plan::PlanArgs>),
    /// Client of a server's durable jobs (/v1/jobs).
    #[command(subcommand)]
    Jobs(jobs::JobsCommand),
    /// Static equilibrium of the cloth under a table or cube (result.json, PNG).
    #[command(allow_negative_numbers = true)]
    Simulate(simulate::SimulateArgs),
    /// Measure SCR against ω (and α, β) on the standard map; store the table.
    #[command(allow_negative_numbers = true)]
    Calibrate(calibrate::CalibrateArgs),
    /// Inverse design: the maps that make a table level or a cube upright.
    #[command(allow_negative_numbers = true)]
    Optimize(optimize::OptimizeArgs),
}

/// A failure to report: which argument, and what is wrong with it.
#[derive(Debug)]
pub struct CliError {
    pub arg: String,
    pub message: String,
}

impl CliError {
    pub fn new(arg: impl Into<String>, message: impl std::fmt::Display) -> Self {
        let arg = arg.into();
        // Under the flag of the field's name (`--points`, `points: …`).
        let field = arg.trim_start_matches('-').replace('-', "_");
        let message = anistitch::fields::say_once(&[&field], message);
        CliError { arg, message }
    }
}

pub type CliResult = Result<(), CliError>;

pub fn run() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(e),
    };
    if !matches!(cli.command, Command::Serve(_)) {
        // The commands that print reports die quietly when their reader
        // goes away (`anistitch inspect big.dst | head`), as Unix tools
        // do, instead of panicking on the write. Not the server: a client
        // that hangs up must not stop it.
        #[cfg(unix)]
        // SAFETY: at start-up, before any thread exists; SIG_DFL is a
        // valid disposition for SIGPIPE.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let result = match cli.command {
        Command::Maps(cmd) => maps::run(cmd),
        Command::Sample(args) => sample::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Export(args) => export::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Plan(args) => plan::run(*args),
        Command::Jobs(cmd) => jobs::run(cmd),
        Command::Simulate(args) => simulate::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Optimize(args) => optimize::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}: {}", e.arg, e.message.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}

/// Help and version as clap prints them; any other argument error as one
/// line (its first paragraph, which names the argument), exit 2, like the
/// errors found after parsing.
fn usage_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        e.exit();
    }
    let text = e.render().to_string();
    let first = text.split("\n\n").next().unwrap_or("");
    let line = first.split_whitespace().collect::<Vec<_>>().join(" ");
    eprintln!("{line}");
    ExitCode::from(2)
}

/// A grey PNG has r = g = b everywhere: as a direction map it would mean a
/// diagonal axis of varying length everywhere, never what a designer means.
/// A density map whose pixels are mostly strongly coloured is most likely a
/// direction map (colour density maps are converted to grey, so this only
/// refuses images where colour dominates). `simulate` refuses such maps;
/// `plan` and `sample` print the reason as a note (`note_kind`) and go on.
pub fn check_kind(arg: &str, bytes: &[u8], want_direction: bool) -> Result<(), CliError> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map_err(|e| CliError::new(arg, format!("not a readable PNG: {e}")))?
        .to_rgba8();
    let px = img.pixels().count().max(1);
    let chroma = |p: &image::Rgba<u8>| {
        let [r, g, b, _] = p.0;
        r.max(g).max(b) - r.min(g).min(b)
    };
    if want_direction {
        if img.pixels().all(|p| chroma(p) <= 2) {
            return Err(CliError::new(
                arg,
                "this is a grey image, which is a density map; a direction map is RGB with n = 2·(r, g)/255 − 1",
            ));
        }
    } else {
        let coloured = img.pixels().filter(|p| chroma(p) > 60).count();
        if coloured * 2 > px {
            return Err(CliError::new(
                arg,
                format!(
                    "{}% of the pixels are strongly coloured: this looks like a direction map; a density map is grey (dark = dense)",
                    100 * coloured / px
                ),
            ));
        }
    }
    Ok(())
}

/// [`check_kind`] as a note on stderr: the map is used as given.
pub fn note_kind(arg: &str, bytes: &[u8], want_direction: bool) {
    if let Err(e) = check_kind(arg, bytes, want_direction) {
        eprintln!("note: {}: {}", e.arg, e.message);
    }
}

/// Largest input file read by the CLI.
pub const MAX_INPUT_BYTES: u64 = 256 * 1024 * 1024;

/// Read a whole input file, naming `arg` on failure.
pub fn read_input(arg: &str, path: &Path) -> Result<Vec<u8>, CliError> {
    let meta = std::fs::metadata(path)
        .map_err(|e| CliError::new(arg, format!("cannot read {}: {e}", path.display())))?;
    if !meta.is_file() {
        return Err(CliError::new(
            arg,
            format!("{} is not a file", path.display()),
        ));
    }
    if meta.len() > MAX_INPUT_BYTES {
        return Err(CliError::new(
            arg,
            format!(
                "{} is {} bytes, more than the limit of {MAX_INPUT_BYTES}",
                path.display(),
                meta.len()
            ),
        ));
    }
    std::fs::read(path)
        .map_err(|e| CliError::new(arg, format!("cannot read {}: {e}", path.display())))
}

/// Write an output file, naming `arg` on failure.
/// The directory an output file is written in (`.` for a bare name): where
/// `write_output` puts its temporary file and `check_writable` its probe.
fn directory_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Check before the work that `path` can be written as [`write_output`]
/// writes it (its directory takes a file), so that a long solve or plan
/// does not end in "cannot write" — nor leave one output of two written.
pub fn check_writable(arg: &str, path: &Path) -> CliResult {
    if std::fs::metadata(path).is_ok_and(|m| m.is_dir()) {
        return Err(CliError::new(
            arg,
            format!("{} is a directory, not a file", path.display()),
        ));
    }
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
        // A device or pipe: written as it is.
        return Ok(());
    }
    let dir = directory_of(path);
    let mut probe = dir.to_path_buf();
    probe.push(format!(".anistitch.{}.probe", std::process::id()));
    std::fs::write(&probe, b"")
        .and_then(|()| std::fs::remove_file(&probe))
        .map_err(|e| CliError::new(arg, format!("cannot write {}: {e}", path.display())))
}

pub fn write_output(arg: &str, path: &Path, bytes: &[u8]) -> CliResult {
    let fail =
        |e: std::io::Error| CliError::new(arg, format!("cannot write {}: {e}", path.display()));
    // A device or pipe (/dev/stdout, a FIFO) is written as it is: renaming
    // over it would replace it.
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
        return std::fs::write(path, bytes).map_err(fail);
    }
    // A file is written beside itself and renamed into place, so a failed
    // write (a full disk, a file-size limit, a kill) leaves neither a
    // half-written file a machine would read nor a lost older one.
    let dir = directory_of(path);
    let name = path.file_name().map_or_else(
        || std::ffi::OsString::from("out"),
        std::ffi::OsStr::to_os_string,
    );
    let mut tmp = dir.to_path_buf();
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(&name);
    tmp_name.push(format!(".{}.partial", std::process::id()));
    tmp.push(tmp_name);
    let written = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail(e));
    }
    Ok(())
}

/// A progress bar on stderr when it is a terminal, hidden otherwise.
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

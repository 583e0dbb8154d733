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
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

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

/// Set by the first SIGINT or SIGTERM once [`catch_interrupt`] is
/// installed.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);
/// That signal's number (the exit status is 128 + it, as the shell's).
static SIGNAL: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

/// SIGINT (Ctrl-C) and SIGTERM (`kill`, `timeout`, `docker stop`,
/// systemd) as a request to stop, for commands that can stop cleanly
/// (`optimize`): the work polls the returned flag, stops at its next
/// evaluation and the command writes what it found (exit 128 + the
/// signal: 130, 143). A second signal a second or more after the first
/// ends the process at once, as an uncaught one would; one sooner is the
/// same request again (`timeout` signals the process and then its whole
/// group, so the command gets two SIGTERMs microseconds apart).
pub fn catch_interrupt() -> &'static AtomicBool {
    #[cfg(unix)]
    {
        /// When the first signal came (CLOCK_MONOTONIC, ms).
        static FIRST_MS: std::sync::atomic::AtomicI64 = std::sync::atomic::AtomicI64::new(0);
        fn now_ms() -> i64 {
            let mut t = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            // SAFETY: clock_gettime is async-signal-safe and writes only `t`.
            unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
            t.tv_sec * 1000 + t.tv_nsec / 1_000_000
        }
        extern "C" fn on_signal(sig: libc::c_int) {
            // Only async-signal-safe operations: atomics, clock_gettime,
            // _exit. The number first, so whoever sees the flag sees it too.
            let _ = SIGNAL.compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst);
            let now = now_ms().max(1);
            match FIRST_MS.compare_exchange(0, now, Ordering::SeqCst, Ordering::SeqCst) {
                Ok(_) => INTERRUPTED.store(true, Ordering::SeqCst),
                Err(first) if now - first >= 1000 => {
                    // SAFETY: _exit is async-signal-safe and ends the process.
                    unsafe { libc::_exit(128 + sig) };
                }
                Err(_) => {}
            }
        }
        for sig in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: the handler only touches atomics and calls _exit.
            unsafe {
                libc::signal(
                    sig,
                    on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t,
                );
            }
        }
    }
    &INTERRUPTED
}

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
        // Stopped by a signal, with its partial result written.
        Ok(()) if INTERRUPTED.load(Ordering::SeqCst) => {
            let sig = SIGNAL.load(Ordering::SeqCst);
            ExitCode::from(u8::try_from(128 + sig).unwrap_or(130))
        }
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

/// Print a map's kind note (`from_png_noted`) on stderr: `plan` and
/// `sample` use the map as given (`simulate` refuses it instead).
pub fn print_note(arg: &str, note: Option<String>) {
    if let Some(n) = note {
        eprintln!("note: {arg}: {n}");
    }
}

/// Largest input file read by the CLI.
pub const MAX_INPUT_BYTES: u64 = 256 * 1024 * 1024;

/// Read a whole input file, naming `arg` on failure.
pub fn read_input(arg: &str, path: &Path) -> Result<Vec<u8>, CliError> {
    let bytes = read_input_unnoted(arg, path)?;
    note_input(arg, path);
    Ok(bytes)
}

/// The regular files this process read as inputs, with their argument: an
/// output must not replace one (`plan --density d.png --preview d.png`
/// destroyed the map the user gave). A CLI process runs one command, so a
/// process-wide list is the command's.
static INPUTS: std::sync::Mutex<Vec<(String, PathBuf)>> = std::sync::Mutex::new(Vec::new());

/// Remember `path` as an input of `arg` (only a regular file: a device or
/// pipe may be read and written alike).
pub fn note_input(arg: &str, path: &Path) {
    if std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        let id = file_identity(path);
        INPUTS.lock().expect("lock").push((arg.to_string(), id));
    }
}

/// Refuse an output that names an input file of this command.
fn check_not_input(arg: &str, path: &Path) -> CliResult {
    if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return Ok(());
    }
    let id = file_identity(path);
    if let Some((input, _)) = INPUTS.lock().expect("lock").iter().find(|(_, p)| *p == id) {
        return Err(CliError::new(
            arg,
            format!(
                "{} is the {input} input; writing it would destroy it, so give the output its own file",
                path.display()
            ),
        ));
    }
    Ok(())
}

/// [`read_input`] of a file the command will itself replace (a run's own
/// checkpoint on `--resume`).
pub fn read_input_unnoted(arg: &str, path: &Path) -> Result<Vec<u8>, CliError> {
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

/// The directory an output file is written in (`.` for a bare name): where
/// `write_output` puts its temporary file and `check_writable` its probe.
fn directory_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// What a command writes to an output path, for the name check of
/// [`check_outputs`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    Png,
    Json,
    Csv,
    Dst,
}

impl OutputKind {
    fn extension(self) -> &'static str {
        match self {
            OutputKind::Png => "png",
            OutputKind::Json => "json",
            OutputKind::Csv => "csv",
            OutputKind::Dst => "dst",
        }
    }
    fn what(self) -> &'static str {
        match self {
            OutputKind::Png => "a PNG",
            OutputKind::Json => "JSON",
            OutputKind::Csv => "CSV",
            OutputKind::Dst => "DST",
        }
    }
}

/// Extensions of the files this tool reads and writes: an output named
/// with another kind's is a mistake, whatever the command.
const KNOWN_EXTENSIONS: [&str; 8] = ["png", "json", "csv", "dst", "pes", "exp", "jef", "svg"];

/// Refuse an output whose name says another format: `--render x.dst`
/// replaced a machine file with a picture, and `sample --out o.png` wrote
/// CSV into a `.png`. A picture must be named `.png` (`x.jpg` would lie
/// about what it holds); a text output may have any name except another
/// known kind's (`points.txt` is fine). A name without an extension is the
/// user's choice.
pub fn check_output_name(arg: &str, path: Option<&Path>, kind: OutputKind) -> CliResult {
    let Some(ext) = path
        .and_then(|p| p.extension())
        .map(|e| e.to_string_lossy().to_lowercase())
    else {
        return Ok(());
    };
    let wrong = match kind {
        OutputKind::Png => ext != "png",
        _ => ext != kind.extension() && KNOWN_EXTENSIONS.contains(&ext.as_str()),
    };
    if wrong {
        return Err(CliError::new(
            arg,
            format!(
                "writes {}; name the file .{}, not .{ext}",
                kind.what(),
                kind.extension()
            ),
        ));
    }
    Ok(())
}

/// [`check_output_name`] for a PNG output of a command that has no other.
pub fn check_png_name(arg: &str, path: Option<&Path>) -> CliResult {
    check_output_name(arg, path, OutputKind::Png)
}

/// [`check_output_name`] and [`check_writable`] for each output a command
/// will write, before the work, and that no two of them name the same file (`--render` equal to
/// `--out` replaced result.json with the PNG). A device or pipe may be
/// shared (`/dev/null` for both).
pub fn check_outputs(outputs: &[(&str, Option<&Path>, OutputKind)]) -> CliResult {
    for &(arg, path, kind) in outputs {
        check_output_name(arg, path, kind)?;
    }
    let mut seen: Vec<(&str, PathBuf)> = Vec::new();
    for &(arg, path, _) in outputs {
        let Some(path) = path else { continue };
        check_writable(arg, path)?;
        check_not_input(arg, path)?;
        if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
            continue;
        }
        let id = file_identity(path);
        if let Some((first, _)) = seen.iter().find(|(_, p)| *p == id) {
            return Err(CliError::new(
                arg,
                format!(
                    "{} is also given as {first}; give each output its own file",
                    path.display()
                ),
            ));
        }
        seen.push((arg, id));
    }
    Ok(())
}

/// A path as the file it names: resolved (links, `..`, `./`), its
/// directory alone when it does not exist yet, so `a.json` and
/// `./x/../a.json` compare equal before either exists.
fn file_identity(path: &Path) -> PathBuf {
    // An existing file resolves whole (a link to another output is that
    // output).
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    let dir = std::fs::canonicalize(directory_of(path))
        .unwrap_or_else(|_| directory_of(path).to_path_buf());
    match path.file_name() {
        Some(name) => dir.join(name),
        None => path.to_path_buf(),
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

/// Write an output file, naming `arg` on failure.
pub fn write_output(arg: &str, path: &Path, bytes: &[u8]) -> CliResult {
    write_outputs(&[(arg, path, bytes)])
}

/// Write the outputs of one run all or none, each naming its argument on
/// failure: a run that fails must not leave one output of two written
/// (plan.json beside no machine file looks like a finished run).
///
/// A file is written beside itself and renamed into place, so a failed
/// write (a full disk, a file-size limit, a kill) leaves neither a
/// half-written file a machine would read nor a lost older one. Every
/// file is staged so before any is renamed, and devices or pipes
/// (/dev/stdout, a FIFO: renaming over one would replace it) are written
/// between the two, so a failure there still leaves every older file as it
/// was. Only a failed rename, after others succeeded, costs older files:
/// the ones this run already put in place are removed, as the run wrote
/// nothing whole.
pub fn write_outputs(files: &[(&str, &Path, &[u8])]) -> CliResult {
    for &(arg, path, _) in files {
        check_not_input(arg, path)?;
    }
    let fail = |arg: &str, path: &Path, e: std::io::Error| {
        CliError::new(arg, format!("cannot write {}: {e}", path.display()))
    };
    let is_device = |path: &Path| std::fs::metadata(path).is_ok_and(|m| !m.is_file());
    let devices: Vec<bool> = files.iter().map(|&(_, p, _)| is_device(p)).collect();
    // (index into `files`, its temporary)
    let mut staged: Vec<(usize, PathBuf)> = Vec::new();
    let drop_staged = |staged: &[(usize, PathBuf)]| {
        for (_, tmp) in staged {
            let _ = std::fs::remove_file(tmp);
        }
    };
    for (i, &(arg, path, bytes)) in files.iter().enumerate() {
        if devices[i] {
            continue;
        }
        let tmp = partial_path(path);
        if let Err(e) = std::fs::write(&tmp, bytes) {
            let _ = std::fs::remove_file(&tmp);
            drop_staged(&staged);
            return Err(fail(arg, path, e));
        }
        staged.push((i, tmp));
    }
    for (i, &(arg, path, bytes)) in files.iter().enumerate() {
        if devices[i]
            && let Err(e) = std::fs::write(path, bytes)
        {
            drop_staged(&staged);
            return Err(fail(arg, path, e));
        }
    }
    for (k, (i, tmp)) in staged.iter().enumerate() {
        let (arg, path, _) = files[*i];
        if let Err(e) = std::fs::rename(tmp, path) {
            drop_staged(&staged[k..]);
            for (j, _) in &staged[..k] {
                let _ = std::fs::remove_file(files[*j].1);
            }
            return Err(fail(arg, path, e));
        }
    }
    Ok(())
}

/// The temporary beside `path` that [`write_outputs`] writes first
/// (hidden, and named by the process so that two runs do not share one).
fn partial_path(path: &Path) -> PathBuf {
    let name = path.file_name().map_or_else(
        || std::ffi::OsString::from("out"),
        std::ffi::OsStr::to_os_string,
    );
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(&name);
    tmp_name.push(format!(".{}.partial", std::process::id()));
    directory_of(path).join(tmp_name)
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

//! Helpers shared by the integration tests: running the CLI binary, scratch
//! directories, and the pinned Python venv of independent oracles.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Path of the `anistitch` binary built for these tests.
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_anistitch"))
}

/// Run the CLI with `args` in `dir`.
pub fn cli(dir: &Path, args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("spawn anistitch")
}

/// Run the CLI and require success; returns stdout.
pub fn cli_ok(dir: &Path, args: &[&str]) -> String {
    let out = cli(dir, args);
    assert!(
        out.status.success(),
        "anistitch {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

/// Run the CLI and require the usage-error exit status 2 with a one-line
/// message on stderr that mentions `needle`; returns stderr.
pub fn cli_err(dir: &Path, args: &[&str], needle: &str) -> String {
    let out = cli(dir, args);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(
        out.status.code(),
        Some(2),
        "anistitch {args:?}: expected exit 2, got {}; stderr: {stderr}",
        out.status
    );
    assert!(
        stderr.contains(needle),
        "anistitch {args:?}: stderr does not mention `{needle}`: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    stderr
}

/// A fresh scratch directory, removed when dropped.
pub fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("tempdir")
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The venv's python, created by `scripts/oracle-venv.sh` the first time
/// (pinned versions in `tests/oracle/requirements.txt`).
pub fn python() -> PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        let status = Command::new("bash")
            .arg(root().join("scripts/oracle-venv.sh"))
            .status()
            .expect("run scripts/oracle-venv.sh");
        assert!(status.success(), "oracle venv setup failed");
        root().join("target/oracle-venv/bin/python")
    })
    .clone()
}

/// Run a Python snippet in the oracle venv with `args`; returns stdout.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("spawn python");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

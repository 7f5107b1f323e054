//! The real `gearuq` binary as a child process: a service to kill or stop, and `gearuq run` to compare with.

use std::path::Path;
use std::process::{Child, Command, Stdio};

use serde_json::Value;

/// The binary under test: `GEARUQ_BIN` when set (a release build, for the measurements), else the test build.
pub fn binary() -> String {
    std::env::var("GEARUQ_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_gearuq").to_string())
}

/// Starts `gearuq ARGS --database-url URL` with warnings only in its log, its stdout discarded.
pub fn gearuq(args: &[&str], database_url: &str) -> Child {
    Command::new(binary())
        .args(args)
        .args(["--database-url", database_url])
        .env("GEARUQ_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// `gearuq serve` on `127.0.0.1:PORT` over the SQLite file `db`, with `workers` workers and `lease_secs` leases.
pub fn serve(db: &Path, port: u16, workers: u32, lease_secs: u32) -> Child {
    let (addr, workers, lease) = (format!("127.0.0.1:{port}"), workers.to_string(), lease_secs.to_string());
    gearuq(&["serve", "--addr", &addr, "--workers", &workers, "--lease-secs", &lease], &super::database_url(db))
}

/// Sends `sig` (`-STOP`, `-CONT`, `-9`, ...) to process `pid`.
pub fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill").args([sig, &pid.to_string()]).status().unwrap().success();
    assert!(ok, "kill {sig} failed");
}

/// `gearuq run` of `spec` (written into `dir`) in process, with no database: the reference a service's result
/// must equal bit for bit.
pub fn run_cli(spec: &Value, dir: &Path) -> Value {
    let spec_path = dir.join("cli-spec.json");
    std::fs::write(&spec_path, serde_json::to_vec(spec).unwrap()).unwrap();
    run_cli_file(&spec_path, dir)
}

/// `gearuq run` of the spec file `spec_path`, its result written into `dir`.
pub fn run_cli_file(spec_path: &Path, dir: &Path) -> Value {
    let out = dir.join("cli-result.json");
    let run = Command::new(binary())
        .args(["run", spec_path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(run.status.success(), "gearuq run failed: {}", String::from_utf8_lossy(&run.stderr));
    serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap()
}

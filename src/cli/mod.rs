//! The command line: `gearuq run`, `gearuq serve` (the default), `gearuq worker`, `gearuq bench`, `gearuq token`.

mod token;

use std::future::Future;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use clap::{Args, Parser, Subcommand};

use crate::config::{ServeConfig, WorkerConfig};
use crate::jobs::{self, JobControl, Limits};

/// Uncertainty propagation through spur gear dynamics.
#[derive(Debug, Parser)]
#[command(name = "gearuq", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one job spec in-process (no server, no database) and write the result JSON.
    Run(RunArgs),
    /// Start the HTTP service (the default with no arguments), with workers unless `--no-workers`.
    Serve(ServeConfig),
    /// Run workers only (no HTTP) on a shared database, next to `gearuq serve --no-workers` processes.
    Worker(WorkerConfig),
    /// Print the benchmark table of the numerics (Monte Carlo, PC, collocation on the paper case).
    Bench(crate::bench::BenchArgs),
    /// Create, list and revoke the API tokens of `serve --auth token`.
    Token(token::TokenArgs),
}

/// Options of `gearuq run`.
#[derive(Debug, Args)]
struct RunArgs {
    /// The job spec (JSON).
    spec: PathBuf,
    /// Where to write the result JSON (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads for the numerics (default: all cores).
    #[arg(long, env = "GEARUQ_THREADS")]
    threads: Option<usize>,
    /// Hide the progress bar even on a terminal.
    #[arg(long)]
    quiet: bool,
}

/// `gearuq` with no arguments: `serve` with every option from the environment or its default.
#[derive(Debug, Parser)]
struct DefaultServe {
    #[command(flatten)]
    config: ServeConfig,
}

/// Parses the command line and runs it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(message) = choose_isa() {
        eprintln!("error: {message}");
        return ExitCode::from(2);
    }
    match cli.command {
        Some(Command::Run(args)) => run(args),
        Some(Command::Serve(config)) => serve(config),
        Some(Command::Worker(config)) => block_on_signals(&config.log.clone(), async move {
            crate::worker::work(config, shutdown_signal()).await.map_err(|e| e.to_string())
        }),
        Some(Command::Bench(args)) => crate::bench::run(args),
        Some(Command::Token(args)) => token::run(args),
        None => serve(DefaultServe::parse_from(["gearuq"]).config),
    }
}

/// Applies `GEARUQ_SIMD` (the batch kernel's instruction set, for every subcommand); the message when its value
/// is unknown or names an instruction set this CPU cannot run.
fn choose_isa() -> Result<(), String> {
    use crate::dynamics::batch::{set_isa, Isa};
    let Some(value) = std::env::var_os("GEARUQ_SIMD") else { return Ok(()) };
    let value = value.to_string_lossy();
    Isa::from_env_value(&value).and_then(set_isa).map(drop).map_err(|e| format!("GEARUQ_SIMD={value}: {e}"))
}

/// `gearuq serve`: the HTTP service until SIGTERM or Ctrl-C.
fn serve(config: ServeConfig) -> ExitCode {
    block_on_signals(&config.log.clone(), async move {
        let listener = tokio::net::TcpListener::bind(&config.addr)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", config.addr))?;
        crate::api::serve(config, listener, shutdown_signal()).await.map_err(|e| e.to_string())
    })
}

/// Sets up logging and a runtime, runs `main` on it (a service role that stops on [`shutdown_signal`]), and
/// turns its error into exit code 1.
fn block_on_signals(log: &str, main: impl Future<Output = Result<(), String>> + Send + 'static) -> ExitCode {
    let filter =
        tracing_subscriber::EnvFilter::try_new(log).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
    let runtime = match tokio::runtime::Builder::new_multi_thread().enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let outcome = runtime.block_on(main);
    // The worker pool has already waited out the shutdown grace for its jobs. A job still computing (a phase
    // that checks no cancel flag, such as a large Galerkin projection) runs on a blocking thread, and dropping
    // the runtime would wait for it without limit; leave it behind instead. Its lease expires and the next
    // start requeues it, as after a crash.
    runtime.shutdown_background();
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// Completes on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}

/// `gearuq run`: one spec in this process, the result JSON to a file or standard output.
fn run(args: RunArgs) -> ExitCode {
    let RunArgs { spec: spec_path, out, threads, quiet } = args;
    let body = match std::fs::read(&spec_path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: cannot read {}: {e}", spec_path.display());
            return ExitCode::from(2);
        }
    };
    let spec = match jobs::parse_spec(&body, &Limits::default()) {
        Ok(s) => s,
        Err(errors) => {
            eprintln!(
                "error: {} refused ({} problem{}):",
                spec_path.display(),
                errors.len(),
                if errors.len() == 1 { "" } else { "s" }
            );
            for e in errors {
                let path = if e.path.is_empty() { "(document)".to_string() } else { e.path };
                eprintln!("  {path}: {}", e.message);
            }
            return ExitCode::from(2);
        }
    };
    if let Some(n) = threads {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global();
    }
    let bar = if !quiet && std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new(1000);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {percent:>3}% eta {eta}")
                .expect("a valid template"),
        );
        Some(bar)
    } else {
        None
    };
    let on_progress = |f: f64| {
        if let Some(b) = &bar {
            b.set_position((f * 1000.0) as u64);
        }
    };
    let cancel = AtomicBool::new(false);
    let control = JobControl::local(&on_progress, &cancel);
    let id = uuid::Uuid::now_v7().to_string();
    let result = jobs::run_job(&spec, &id, &control);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let result = match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let json = serde_json::to_vec(&result).expect("a result serialises");
    let written = match &out {
        Some(path) => std::fs::write(path, &json).map_err(|e| format!("cannot write {}: {e}", path.display())),
        None => {
            use std::io::Write;
            std::io::stdout().write_all(&json).map_err(|e| e.to_string())
        }
    };
    if let Err(e) = written {
        eprintln!("error: {e}");
        return ExitCode::from(1);
    }
    for s in &result.solvers {
        let est = s.error_estimate.map(|e| format!(", error estimate {e:.2e}")).unwrap_or_default();
        eprintln!("{:<20} {:>9.3} s  {} runs{est}", s.label, s.elapsed_s, s.runs);
    }
    ExitCode::SUCCESS
}

//! `gearuq bench`: the numerics' benchmark table on the paper case (`examples/paper-sigma10.json`'s model and
//! time grid: 10,001 points, 8 coordinates).
//!
//! Flop counts are per sample-step of the batch kernel in the split form the gear takes (see
//! `dynamics::batch`): the two dot products `L . u` and `a . u + b . v` (47), the increment's six fused
//! multiply-adds per coordinate (96), the state update (24) and the four power sums (80): 247. (The dense form,
//! for systems without the split, costs 360.) For PC, one step of the coupled system of n unknowns is two
//! n x n products: 4 n^2 flops.
//!
//! The table's header names the batch kernel that ran (`GEARUQ_SIMD` chooses it; see `dynamics::batch::Isa`).

use std::time::Instant;

use clap::Args;

use crate::dynamics::batch::{active_isa, Isa};
use crate::jobs::{self, runner::prepare, Limits, SolverSpec};
use crate::uq::adaptive::Integration;
use crate::uq::qoi::{Output, Qoi, Quantity, Request, Statistic, Wanted, Window};
use crate::uq::{self, Problem, Unattended};

/// Flops of one sample-step of the batch kernel (see the module doc).
pub const FLOPS_PER_SAMPLE_STEP: f64 = 247.0;

/// Surrogate draws of the QoI row (the target: under 0.2 s on 2 cores).
const QOI_DRAWS: u64 = 20_000;

/// Options of `gearuq bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Monte Carlo samples for the paper case.
    #[arg(long, default_value_t = 100_000)]
    pub samples: u64,
    /// Also run every case on one thread.
    #[arg(long)]
    pub single_thread: bool,
    /// Repetitions of each case (the best time is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
}

struct Row {
    method: String,
    size: String,
    seconds: f64,
    sample_steps: f64,
    flops: f64,
    threads: usize,
}

/// The best wall time of `repeat` (at least one) runs of `solve` in `pool`, and the last run's output.
fn best_of<T>(repeat: usize, pool: &rayon::ThreadPool, solve: impl Fn() -> T + Send + Sync) -> (f64, T)
where
    T: Send,
{
    let mut best = f64::INFINITY;
    let mut output = None;
    for _ in 0..repeat.max(1) {
        let began = Instant::now();
        let out = pool.install(&solve);
        best = best.min(began.elapsed().as_secs_f64());
        output = Some(out);
    }
    (best, output.expect("at least one repetition"))
}

/// Runs the benchmarks and prints the table.
/// The row of a method that runs `runs` systems of `steps` steps each through the batch kernel.
fn runs_row(method: String, runs: f64, steps: f64, seconds: f64, threads: usize) -> Row {
    let sample_steps = runs * steps;
    Row {
        method,
        size: format!("{runs} runs x {steps} steps"),
        seconds,
        sample_steps,
        flops: sample_steps * FLOPS_PER_SAMPLE_STEP,
        threads,
    }
}

pub fn run(args: BenchArgs) -> std::process::ExitCode {
    let spec_json = include_str!("../examples/paper-sigma10.json");
    let mut spec = jobs::parse_spec(spec_json.as_bytes(), &Limits::default()).expect("the paper spec is valid");
    spec.solvers = vec![
        SolverSpec::Pc { order: 8, label: "pc-8".into(), draws: None, seed: None },
        SolverSpec::Collocation { nodes: 64, label: "collocation-64".into(), draws: None, seed: None },
        SolverSpec::Mc {
            samples: args.samples,
            seed: 2015,
            label: format!("mc-{}", args.samples),
            sampling: Default::default(),
            replicates: None,
            sensitivity_runs: None,
        },
    ];
    let prepared = prepare(&spec).expect("the paper spec prepares");
    let problem = Problem {
        system: &prepared.model,
        inputs: &prepared.inputs,
        schedule: &prepared.schedule,
        outputs: &prepared.outputs,
    };
    let steps = prepared.schedule.steps as f64;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut thread_counts = vec![cores];
    if args.single_thread && cores > 1 {
        thread_counts.push(1);
    }
    let mut rows = Vec::new();
    for &threads in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        for solver in &spec.solvers {
            let method = jobs::runner::method(solver);
            let (best, out) = best_of(args.repeat, &pool, || uq::solve(&problem, &method, &Unattended));
            let out = match out {
                Ok(o) => o,
                Err(e) => {
                    eprintln!("{}: {e}", solver.label());
                    return std::process::ExitCode::from(1);
                }
            };
            let (size, sample_steps, flops) = match solver {
                SolverSpec::Pc { order, .. } => {
                    let n = out.system_size as f64;
                    (format!("order {order}, {} unknowns", out.system_size), steps, 4.0 * n * n * steps)
                }
                _ => {
                    let ss = out.runs as f64 * steps;
                    (format!("{} runs x {} steps", out.runs, steps), ss, ss * FLOPS_PER_SAMPLE_STEP)
                }
            };
            rows.push(Row { method: solver.label().to_string(), size, seconds: best, sample_steps, flops, threads });
        }
    }
    // The adaptive row: `examples/adaptive-sigma10.json`'s solver (tolerance 1e-3) with its nodes through the
    // batch kernel, and the same solve with each node on the reference step loop (the path before it).
    for &threads in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        let settings = uq::adaptive::Settings { tolerance: 1e-3, max_runs: 20_000 };
        for (label, integration) in
            [("adaptive-1e-3 10 %", Integration::Batch), ("adaptive-1e-3 per node", Integration::PerNode)]
        {
            let (best, out) = best_of(args.repeat, &pool, || {
                uq::adaptive::solve_integrated(&problem, &Request::default(), settings, &Unattended, integration)
            });
            let runs = match out {
                Ok(o) => o.runs as f64,
                Err(e) => {
                    eprintln!("{label}: {e}");
                    return std::process::ExitCode::from(1);
                }
            };
            rows.push(runs_row(label.into(), runs, steps, best, threads));
        }
    }
    // The Monte Carlo QoI rows: mc-N with the contact check alone (what a job without quantities runs), and with
    // a job's usual QoIs and its contact check; their cost over bare mc-N is printed below the table.
    let window = Window::default_for(spec.time.mesh_periods, spec.time.steps_per_period);
    let statistic = |output, statistic| Quantity::Statistic { output, statistic };
    let qois = [
        statistic(Output::Dte, Statistic::Rms),
        Quantity::DynamicFactor,
        Quantity::ContactLoss,
        statistic(Output::MeshForce, Statistic::MaxAbs),
    ];
    let contact_request = Request { contact_window: Some(window), ..Request::default() };
    let qoi_request = Request {
        quantities: qois
            .iter()
            .map(|&quantity| Wanted { qoi: Qoi { quantity, window }, thresholds: Vec::new() })
            .collect(),
        ..contact_request.clone()
    };
    let bare_label = format!("mc-{}", args.samples);
    let contact_label = format!("mc-{} + contact check", args.samples);
    let qoi_label = format!("mc-{} + QoIs", args.samples);
    for &threads in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        for (label, request) in [(&contact_label, &contact_request), (&qoi_label, &qoi_request)] {
            let method = uq::Method::MonteCarlo { samples: args.samples, seed: 2015 };
            let (best, out) = best_of(args.repeat, &pool, || uq::solve_with(&problem, &method, request, &Unattended));
            let runs = match out {
                Ok(o) => o.runs as f64,
                Err(e) => {
                    eprintln!("{label}: {e}");
                    return std::process::ExitCode::from(1);
                }
            };
            rows.push(runs_row(label.clone(), runs, steps, best, threads));
        }
    }
    let seconds_of = |rows: &[Row], label: &str, threads: usize| {
        rows.iter().find(|r| r.threads == threads && r.method == label).map(|r| r.seconds)
    };
    let qoi_ratios: Vec<(usize, f64, f64)> = thread_counts
        .iter()
        .filter_map(|&threads| {
            let qoi = seconds_of(&rows, &qoi_label, threads)?;
            let bare = seconds_of(&rows, &bare_label, threads)?;
            let contact = seconds_of(&rows, &contact_label, threads)?;
            Some((threads, qoi / bare, qoi / contact))
        })
        .collect();
    // The backlash row: the same Monte Carlo samples with `model.mesh_contact = "backlash"` (b = 1e-4 m), and
    // its cost over the linear row's.
    let mut ratios = Vec::new();
    for &threads in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        let mut backlash = spec.clone();
        backlash.model.mesh_contact = jobs::MeshContactSpec::Backlash;
        backlash.model.backlash = Some(jobs::DEFAULT_BACKLASH);
        let prepared = prepare(&backlash).expect("the backlash spec prepares");
        let problem = prepared.problem();
        let method = uq::Method::MonteCarlo { samples: args.samples, seed: 2015 };
        let (best, out) = best_of(args.repeat, &pool, || uq::solve(&problem, &method, &Unattended));
        if let Err(e) = out {
            eprintln!("mc-{} backlash: {e}", args.samples);
            return std::process::ExitCode::from(1);
        }
        if let Some(linear) = seconds_of(&rows, &bare_label, threads) {
            ratios.push((threads, best / linear));
        }
        rows.push(runs_row(format!("mc-{} backlash", args.samples), args.samples as f64, steps, best, threads));
    }
    // The QoI row: pc-8 with 20,000 draws of its expansion's rms(dte) over the default window (the solve
    // included: the draws are what it adds).
    for &threads in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        let quantity = Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms };
        let request = Request {
            quantities: vec![Wanted { qoi: Qoi { quantity, window }, thresholds: Vec::new() }],
            draws: QOI_DRAWS,
            ..Request::default()
        };
        let (best, out) = best_of(args.repeat, &pool, || {
            uq::solve_with(&problem, &uq::Method::Pc { order: 8 }, &request, &Unattended)
        });
        if let Err(e) = out {
            eprintln!("pc-8 rms(dte): {e}");
            return std::process::ExitCode::from(1);
        }
        let draw_steps = QOI_DRAWS as f64 * window.len() as f64;
        rows.push(Row {
            method: "pc-8 rms(dte)".into(),
            size: format!("{QOI_DRAWS} draws x {} steps", window.len()),
            seconds: best,
            sample_steps: draw_steps,
            // A draw-step is one dot product of the 9 basis values: 18 flops.
            flops: draw_steps * 18.0,
            threads,
        });
    }
    // The sweep row: the target is under 2 s on 2 cores.
    for &threads in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        let mut best = f64::INFINITY;
        let mut runs = 0;
        for _ in 0..args.repeat.max(1) {
            let began = Instant::now();
            match pool.install(sweep_case) {
                Ok(r) => runs = r,
                Err(e) => {
                    eprintln!("sweep: {e}");
                    return std::process::ExitCode::from(1);
                }
            }
            best = best.min(began.elapsed().as_secs_f64());
        }
        let steps = (SWEEP_PERIODS * 100) as f64;
        let sample_steps = runs as f64 * steps;
        rows.push(Row {
            method: format!("sweep-{SWEEP_POINTS} col-16"),
            size: format!("{runs} runs x {steps} steps"),
            seconds: best,
            sample_steps,
            flops: sample_steps * FLOPS_PER_SAMPLE_STEP,
            threads,
        });
    }
    println!("case: paper-sigma10 (wheel_radius ~ Normal(1, 0.1), 100 mesh periods, 10,001 points, 8 outputs); {cores} cores");
    println!("batch kernel: {} (GEARUQ_SIMD={})", active_isa().describe(), Isa::CHOICES.replace(", ", "|"));
    println!(
        "{:<26} {:<32} {:>10} {:>16} {:>10} {:>8}",
        "method", "size", "wall s", "sample-steps/s", "GFLOP/s", "threads"
    );
    for r in rows {
        println!(
            "{:<26} {:<32} {:>10.4} {:>16.3e} {:>10.2} {:>8}",
            r.method,
            r.size,
            r.seconds,
            r.sample_steps / r.seconds,
            r.flops / r.seconds / 1e9,
            r.threads
        );
    }
    for (threads, over_bare, over_contact) in qoi_ratios {
        println!(
            "QoIs / bare Monte Carlo wall time, {threads} threads: {over_bare:.2}; QoIs / contact check alone: \
             {over_contact:.2} (aim: at most 1.10)"
        );
    }
    for (threads, ratio) in ratios {
        println!("backlash / linear Monte Carlo wall time, {threads} threads: {ratio:.2} (aim: at most 1.5)");
    }
    std::process::ExitCode::SUCCESS
}

/// Points and mesh periods of the sweep row.
const SWEEP_POINTS: u32 = 100;
const SWEEP_PERIODS: u32 = 20;

/// The sweep row's job, through the job layer as `gearuq run` runs it: the preset on 20 mesh periods from 500
/// to 6,000 rpm, wheel radius std 2 %, 16-node collocation, the default QoIs. Returns the runs it made.
fn sweep_case() -> Result<u64, String> {
    let spec = serde_json::json!({
        "time": { "mesh_periods": SWEEP_PERIODS },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } } ],
        "solvers": [ { "method": "collocation", "nodes": 16 } ],
        "sweep": { "parameter": "motor_speed_rpm", "from": 500, "to": 6000, "points": SWEEP_POINTS }
    });
    let spec = jobs::validate_value(&spec, &Limits::default()).map_err(|e| format!("{e:?}"))?;
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result =
        jobs::run_job(&spec, "bench", &jobs::JobControl::local(&|_| {}, &cancel)).map_err(|e| e.to_string())?;
    Ok(result.solvers.iter().map(|s| s.runs).sum())
}

//! The numerical core against closed forms, convergence rates and cross-method agreement.
#![allow(clippy::needless_range_loop)] // index loops over grid points read like the formulas they check

use gearuq::dynamics::{LinearSystem, Schedule};
use gearuq::jobs::{self, JobControl, Limits};
use gearuq::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use gearuq::uq::quadrature::gauss;
use gearuq::uq::{
    basis::Family, relative_l2, solve, Distribution, Method, ParametricSystem, Problem, Smoothness, Unattended,
};
use nalgebra::{DMatrix, DVector};

use crate::common::Oscillator;

/// One unit mass, free and undamped, under the constant force `load`, from rest: `u'' = load`.
pub(crate) fn unit_mass_under(load: f64) -> LinearSystem {
    LinearSystem {
        mass: DMatrix::from_element(1, 1, 1.0),
        damping: DMatrix::zeros(1, 1),
        stiffness: vec![DMatrix::zeros(1, 1)],
        load: DVector::from_element(1, load),
        reference: DVector::zeros(1),
        initial_displacement: DVector::zeros(1),
        initial_velocity: DVector::zeros(1),
    }
}

/// u'' = x^3 from rest: u(t) = x^3 t^2 / 2 exactly (average acceleration is exact for constant acceleration).
pub(crate) struct CubicLoad;

impl ParametricSystem for CubicLoad {
    fn dimension(&self) -> usize {
        1
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, v: &[f64]) -> Result<LinearSystem, String> {
        Ok(unit_mass_under(v[0].powi(3)))
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: Some(3), reference: Some(0) }
    }
    fn input_name(&self, _: usize) -> String {
        "x".into()
    }
}

pub(crate) const OMEGA0: f64 = 2.0 * std::f64::consts::PI;
pub(crate) const SIGMA: f64 = 0.05 * OMEGA0;

pub(crate) fn oscillator_schedule() -> Schedule {
    Schedule::constant(2e-3, 1000) // 2 s, 1001 points
}

/// The exact mean of the Newmark solution: x_j = cos(j theta(w)), theta = 2 atan(w dt / 2), averaged over w
/// by a 200-node Gauss-Hermite rule (the integrand is entire, so this is exact to round-off).
pub(crate) fn discrete_exact_mean_and_std(s: &Schedule) -> (Vec<f64>, Vec<f64>) {
    let rule = gauss(Family::Hermite, 120);
    let mut mean = vec![0.0; s.points()];
    let mut second = vec![0.0; s.points()];
    for (xi, w) in rule.nodes.iter().zip(&rule.weights) {
        let omega = OMEGA0 + SIGMA * xi;
        let theta = 2.0 * (omega * s.dt / 2.0).atan();
        for j in 0..s.points() {
            let x = (j as f64 * theta).cos();
            mean[j] += w * x;
            second[j] += w * x * x;
        }
    }
    let std = mean.iter().zip(&second).map(|(m, s2)| (s2 - m * m).max(0.0).sqrt()).collect();
    (mean, std)
}

/// The z-scores of a Monte Carlo series' mean and std against exact ones, at every grid point but the first
/// (where both are exact), by the series' own standard errors.
pub(crate) fn z_scores(series: &gearuq::uq::Series, mean: &[f64], std: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (se_m, se_s) = (series.mean_stderr.as_ref().unwrap(), series.std_stderr.as_ref().unwrap());
    let z = |got: &[f64], want: &[f64], se: &[f64]| -> Vec<f64> {
        (1..want.len()).map(|j| (got[j] - want[j]) / se[j]).collect()
    };
    (z(&series.mean, mean, se_m), z(&series.std, std, se_s))
}

pub(crate) fn oscillator_problem<'a>(s: &'a Schedule, inputs: &'a [Distribution]) -> Problem<'a> {
    Problem { system: &Oscillator { inputs: 1 }, inputs, schedule: s, outputs: &[0] }
}

#[test]
fn oscillator_mean_matches_gaussian_closed_form() {
    // E[cos(w t)] = cos(w0 t) exp(-sigma^2 t^2 / 2) for w ~ N(w0, sigma^2); Newmark's phase error is O(dt^2).
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }];
    let out = solve(&oscillator_problem(&s, &inputs), &Method::Collocation { nodes: 40 }, &Unattended).unwrap();
    let (exact_discrete, _) = discrete_exact_mean_and_std(&s);
    for j in 0..s.points() {
        let t = j as f64 * s.dt;
        let closed = (OMEGA0 * t).cos() * (-SIGMA * SIGMA * t * t / 2.0).exp();
        assert!((out.series[0].mean[j] - closed).abs() < 2e-4, "t={t}: {} vs {closed}", out.series[0].mean[j]);
        assert!(
            (out.series[0].mean[j] - exact_discrete[j]).abs() < 1e-12,
            "t={t}: {} vs {}",
            out.series[0].mean[j],
            exact_discrete[j]
        );
    }
}

#[test]
fn pc_error_falls_with_order_on_a_smooth_case() {
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }];
    let problem = oscillator_problem(&s, &inputs);
    let (mean, std) = discrete_exact_mean_and_std(&s);
    let exact = [gearuq::uq::Series { mean, std, ..Default::default() }];
    let errors: Vec<f64> = [2, 4, 6, 8, 10]
        .iter()
        .map(|&order| relative_l2(&solve(&problem, &Method::Pc { order }, &Unattended).unwrap().series, &exact))
        .collect();
    for w in errors.windows(2) {
        assert!(w[1] < 0.3 * w[0], "errors {errors:?} do not fall fast enough");
    }
    assert!(errors[4] < 1e-4, "{errors:?}");
}

#[test]
fn pc_reproduces_a_gaussian_moment_to_round_off() {
    // u(T) = x^3 T^2 / 2, x ~ N(mu, s^2): E[x^3] = mu^3 + 3 mu s^2,
    // E[x^6] = mu^6 + 15 mu^4 s^2 + 45 mu^2 s^4 + 15 s^6.
    let (mu, sd) = (1.3, 0.4);
    let s = Schedule::constant(0.01, 100);
    let inputs = [Distribution::Normal { mean: mu, std: sd }];
    let problem = Problem { system: &CubicLoad, inputs: &inputs, schedule: &s, outputs: &[0] };
    let t = 1.0;
    let m3 = mu.powi(3) + 3.0 * mu * sd * sd;
    let m6 = mu.powi(6) + 15.0 * mu.powi(4) * sd * sd + 45.0 * mu * mu * sd.powi(4) + 15.0 * sd.powi(6);
    let (mean, std) = (m3 * t * t / 2.0, (m6 - m3 * m3).sqrt() * t * t / 2.0);
    for order in [3, 5, 8] {
        let out = solve(&problem, &Method::Pc { order }, &Unattended).unwrap();
        let (pm, ps) = (out.series[0].mean[100], out.series[0].std[100]);
        assert!((pm - mean).abs() <= 1e-12 * mean, "order {order}: mean {pm} vs {mean}");
        assert!((ps - std).abs() <= 1e-12 * std, "order {order}: std {ps} vs {std}");
    }
    // Order 2 cannot represent x^3: its variance falls short by exactly the cubic mode's energy, 6 s^6 (T^2/2)^2.
    let out = solve(&problem, &Method::Pc { order: 2 }, &Unattended).unwrap();
    let missing = std * std - out.series[0].std[100].powi(2);
    assert!((missing - 6.0 * sd.powi(6) * 0.25).abs() < 1e-12, "{missing}");
}

#[test]
fn uniform_input_uses_legendre_and_is_exact_too() {
    // x ~ U[0.5, 2]: E[x^3] = (b^4 - a^4) / (4 (b - a)).
    let (a, b) = (0.5_f64, 2.0_f64);
    let s = Schedule::constant(0.01, 100);
    let inputs = [Distribution::Uniform { low: a, high: b }];
    let problem = Problem { system: &CubicLoad, inputs: &inputs, schedule: &s, outputs: &[0] };
    let m3 = (b.powi(4) - a.powi(4)) / (4.0 * (b - a));
    let m6 = (b.powi(7) - a.powi(7)) / (7.0 * (b - a));
    for method in [Method::Pc { order: 3 }, Method::Collocation { nodes: 4 }] {
        let out = solve(&problem, &method, &Unattended).unwrap();
        assert!((out.series[0].mean[100] - m3 / 2.0).abs() < 1e-13, "{method:?}");
        assert!((out.series[0].std[100] - (m6 - m3 * m3).sqrt() / 2.0).abs() < 1e-13, "{method:?}");
    }
}

#[test]
fn monte_carlo_sits_within_its_standard_errors_of_the_exact_mean() {
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }];
    let out =
        solve(&oscillator_problem(&s, &inputs), &Method::MonteCarlo { samples: 4000, seed: 3 }, &Unattended).unwrap();
    let (mean, std) = discrete_exact_mean_and_std(&s);
    let (z_mean, z_std) = z_scores(&out.series[0], &mean, &std);
    // Correlated along t, so look at the worst z and the rms z: an honest standard error keeps both moderate.
    for (name, z) in [("mean", &z_mean), ("std", &z_std)] {
        let worst = z.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let rms = (z.iter().map(|x| x * x).sum::<f64>() / z.len() as f64).sqrt();
        assert!(worst < 4.5 && rms < 2.5 && rms > 0.1, "{name}: worst z {worst}, rms z {rms}");
    }
    assert_eq!(out.samples, Some(4000));
}

#[test]
fn monte_carlo_is_bitwise_identical_whatever_the_thread_count() {
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }];
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            solve(&oscillator_problem(&s, &inputs), &Method::MonteCarlo { samples: 3000, seed: 99 }, &Unattended)
                .unwrap()
        })
    };
    let (one, many) = (run(1), run(5));
    let bits = |o: &gearuq::uq::SolverOutput| -> Vec<u64> {
        o.series
            .iter()
            .flat_map(|s| s.mean.iter().chain(&s.std).chain(s.std_stderr.as_ref().unwrap()))
            .map(|x| x.to_bits())
            .collect()
    };
    assert_eq!(bits(&one), bits(&many));
    // And another seed gives other numbers.
    let other =
        solve(&oscillator_problem(&s, &inputs), &Method::MonteCarlo { samples: 3000, seed: 100 }, &Unattended).unwrap();
    assert_ne!(bits(&one), bits(&other));
}

/// A run split into sample batches (as workers of a split job run them) equals the one-process run bit for
/// bit when every batch hands back its per-chunk moments and they are folded in chunk order.
#[test]
fn monte_carlo_blocks_folded_in_order_equal_one_run_bit_for_bit() {
    use gearuq::uq::monte_carlo::{block_moments, blocks, fold_blocks, moments, output, BLOCK_SAMPLES};
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }];
    let problem = oscillator_problem(&s, &inputs);
    // Two whole blocks and a short third one.
    let samples = 2 * BLOCK_SAMPLES + 1000;
    assert_eq!(blocks(samples), 3);
    let one = moments(&problem, samples, 99, &Unattended).unwrap();
    assert_eq!(one.count, samples);
    // Each block computed on its own, as the batches of a split run are (here: last first).
    let mut parts: Vec<_> =
        (0..3).rev().map(|b| (b, block_moments(&problem, samples, b, 99, &Unattended).unwrap())).collect();
    parts.sort_by_key(|&(b, _)| b);
    let folded = fold_blocks(one.mean.len(), parts.iter().map(|(_, m)| m));
    assert_eq!(folded, one);
    let bits = |o: &gearuq::uq::SolverOutput| -> Vec<u64> {
        o.series.iter().flat_map(|s| s.mean.iter().chain(&s.std)).map(|x| x.to_bits()).collect()
    };
    let solved = solve(&problem, &Method::MonteCarlo { samples, seed: 99 }, &Unattended).unwrap();
    assert_eq!(bits(&output(&problem, &folded)), bits(&solved));
    // Why the fold order is fixed: merging the same blocks in another grouping is off in the last bits.
    let mut tail = parts[1].1.clone();
    tail.merge(&parts[2].1);
    let mut regrouped = parts[0].1.clone();
    regrouped.merge(&tail);
    assert_ne!(regrouped, one, "another grouping of the merges happened to reproduce the block-order fold");
    // A block past the run is refused, not silently empty.
    assert!(block_moments(&problem, samples, 3, 99, &Unattended).is_err());
}

/// A split run with QoIs: each block hands back its samples' QoI values with its moments, and the blocks
/// folded in block order give `solve_with`'s moments, distributions and contact warning bit for bit.
#[test]
fn monte_carlo_blocks_with_quantities_fold_to_one_run_bit_for_bit() {
    use gearuq::uq::monte_carlo::{block_with, blocks, moments_with, output_with, Block, BLOCK_SAMPLES};
    use gearuq::uq::qoi::{Output, Qoi, Quantity, Request, Statistic, Wanted, Window};
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: 5, steps_per_period: 20 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius]);
    let inputs = [Distribution::Normal { mean: 1.0, std: 0.05 }];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &[0, 6] };
    let window = Window::default_for(5, 20);
    let rms = Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms };
    let request = Request {
        outputs: vec![Output::MeshForce],
        quantities: vec![
            Wanted { qoi: Qoi { quantity: rms, window }, thresholds: vec![] },
            Wanted { qoi: Qoi { quantity: Quantity::DynamicFactor, window }, thresholds: vec![1.5, 2.0] },
        ],
        contact_window: Some(window),
        ..Request::default()
    };
    let samples = 2 * BLOCK_SAMPLES + 700;
    assert_eq!(blocks(samples), 3);
    let (one, values) = moments_with(&problem, &request, samples, 4, &Unattended).unwrap();
    let parts: Vec<Block> =
        (0..3).map(|b| block_with(&problem, &request, samples, b, 4, &Unattended).unwrap()).collect();
    // One value per sample and wanted QoI, never more: the contact check's stay behind.
    assert_eq!(parts.iter().map(|b| b.values.len()).collect::<Vec<_>>(), vec![2, 2, 2]);
    assert_eq!(parts[2].values[0].len(), 700);
    let folded = Block::fold(&parts);
    assert_eq!(folded.moments, one);
    assert_eq!(folded.values[..], values[..2]);
    let solved =
        gearuq::uq::solve_with(&problem, &Method::MonteCarlo { samples, seed: 4 }, &request, &Unattended).unwrap();
    let mut split = output_with(&problem, &request, &folded.moments, Some(&folded.values));
    // As the service's split runs do: the tail check on the folded moments.
    split.warnings.extend(gearuq::uq::tail_mass::warnings(&problem, &folded.moments));
    assert_eq!(split.quantities, solved.quantities);
    assert_eq!(split.quantities.len(), 2);
    assert_eq!(split.warnings, solved.warnings);
    assert!(split.warnings.iter().any(|w| w.starts_with("contact loss")), "{:?}", split.warnings);
    assert_eq!(split.contact_probability, solved.contact_probability);
}

fn gear_problem_parts(periods: u32, std: f64) -> (GearModel, Vec<Distribution>, Schedule) {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: periods, steps_per_period: 100 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius]);
    (model, vec![Distribution::Normal { mean: 1.0, std }], sched)
}

#[test]
fn gear_monte_carlo_agrees_with_collocation_within_standard_errors() {
    let (model, inputs, sched) = gear_problem_parts(20, 0.05);
    let outputs = [0, 1, 4, 6];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
    // Over 20 periods the early transients make the response oscillate fast in s: 128 nodes converge it.
    let col = solve(&problem, &Method::Collocation { nodes: 128 }, &Unattended).unwrap();
    let mc = solve(&problem, &Method::MonteCarlo { samples: 3000, seed: 5 }, &Unattended).unwrap();
    // Far below the Monte Carlo standard errors (about 2 % of the std for 3,000 samples).
    assert!(col.error_estimate.unwrap() < 5e-3, "collocation not converged: {:?}", col.error_estimate);
    for (c, m) in col.series.iter().zip(&mc.series) {
        let se = m.mean_stderr.as_ref().unwrap();
        let z: Vec<f64> = (1..sched.points()).map(|j| (m.mean[j] - c.mean[j]) / se[j]).collect();
        let rms = (z.iter().map(|x| x * x).sum::<f64>() / z.len() as f64).sqrt();
        assert!(rms < 2.5, "rms z {rms}");
        let ses = m.std_stderr.as_ref().unwrap();
        let zs: Vec<f64> = (1..sched.points()).map(|j| (m.std[j] - c.std[j]) / ses[j]).collect();
        let rms_s = (zs.iter().map(|x| x * x).sum::<f64>() / zs.len() as f64).sqrt();
        assert!(rms_s < 2.5, "rms z of std {rms_s}");
    }
}

#[test]
fn gear_pc_converges_to_collocation_at_small_spread() {
    // At 2 % the response is smooth in s over a short run: PC error falls with order.
    let (model, inputs, sched) = gear_problem_parts(20, 0.02);
    let outputs = [0, 5];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
    let truth = solve(&problem, &Method::Collocation { nodes: 64 }, &Unattended).unwrap();
    assert!(truth.error_estimate.unwrap() < 1e-7);
    let errs: Vec<f64> = [1, 2, 4, 6, 8]
        .iter()
        .map(|&order| relative_l2(&solve(&problem, &Method::Pc { order }, &Unattended).unwrap().series, &truth.series))
        .collect();
    for w in errs.windows(2) {
        assert!(w[1] < 0.7 * w[0], "{errs:?}");
    }
    assert!(errs[4] < 0.02, "{errs:?}");
}

#[test]
fn pc_with_uncertain_stiffness_matches_collocation() {
    // The static deflection is rational in kc: its projection needs a converged rule (docs/MODEL.md).
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: 5, steps_per_period: 100 });
    let model = GearModel::linear(base, vec![Parameter::MeshStiffnessMean]);
    let inputs = [Distribution::Uniform { low: 1.9e8, high: 2.1e8 }];
    let outputs = [0, 4, 7];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
    let truth = solve(&problem, &Method::Collocation { nodes: 20 }, &Unattended).unwrap();
    let pc = solve(&problem, &Method::Pc { order: 8 }, &Unattended).unwrap();
    let e = relative_l2(&pc.series, &truth.series);
    assert!(e < 1e-6, "{e}");
}

#[test]
fn undamped_gear_divergence_is_reported_with_sample_counts_and_values() {
    let mut base = ParameterSet::guerine2015();
    base.set(Parameter::RayleighAlpha, 0.0);
    base.set(Parameter::RayleighBeta, 0.0);
    let sched = schedule(&base, TimeGrid { mesh_periods: 100, steps_per_period: 100 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius]);
    let inputs = [Distribution::Normal { mean: 1.0, std: 0.1 }];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &[0] };
    let err = solve(&problem, &Method::MonteCarlo { samples: 400, seed: 1 }, &Unattended).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("of 400 samples diverged"), "{msg}");
    assert!(msg.contains("wheel_radius = "), "{msg}");
}

#[test]
fn job_runner_produces_finite_series_for_the_quick_example() {
    let body = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/quick.json")).unwrap();
    let spec = jobs::parse_spec(&body, &Limits::default()).unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let last = std::sync::Mutex::new(0.0);
    let on_progress = |f: f64| *last.lock().unwrap() = f;
    let result = jobs::run_job(&spec, "test", &JobControl::local(&on_progress, &cancel)).unwrap();
    assert_eq!(result.t.len(), 2001);
    assert!(result.is_finite());
    assert_eq!(*last.lock().unwrap(), 1.0);
    let labels: Vec<_> = result.solvers.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(labels, ["pc-4", "collocation-16", "mc-2000"]);
    for s in &result.solvers {
        assert_eq!(s.series.keys().collect::<Vec<_>>(), ["x1", "y1"]);
        assert_eq!(s.series["x1"].mean[0], 0.0, "the dynamic component starts at zero");
    }
}

#[test]
fn cancellation_stops_a_job() {
    let body = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/quick.json")).unwrap();
    let spec = jobs::parse_spec(&body, &Limits::default()).unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(true);
    let err = jobs::run_job(&spec, "test", &JobControl::local(&|_| {}, &cancel)).unwrap_err();
    assert_eq!(err, jobs::RunError::Cancelled);
}

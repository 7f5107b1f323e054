//! Adaptive multi-element collocation and the Floquet stability scan, against closed forms and direct
//! integration.

use gearuq::dynamics::{LinearSystem, Schedule};
use gearuq::model::{gear_system, schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use gearuq::uq::stability::{integrated_growth, max_multiplier, newmark_monodromy, reduced_system, spectral_radius};
use gearuq::uq::{self, Details, Distribution, Method, Problem, Series, Unattended};

use crate::common::Oscillator;

/// Newmark's average acceleration is the trapezoidal rule: the undamped oscillator turns by exactly
/// `2 atan(w dt / 2)` per step, so `q_j = cos(j theta)`.
fn discrete(w: f64, dt: f64, j: usize) -> f64 {
    (j as f64 * 2.0 * (w * dt / 2.0).atan()).cos()
}

/// Composite Gauss-Legendre (the 8-point rule, hard-coded) on `[a, b]` in `elements` pieces.
fn composite(a: f64, b: f64, elements: usize) -> Vec<(f64, f64)> {
    const X: [f64; 4] =
        [0.183_434_642_495_649_8, 0.525_532_409_916_329, 0.796_666_477_413_626_7, 0.960_289_856_497_536_3];
    const W: [f64; 4] =
        [0.362_683_783_378_362, 0.313_706_645_877_887_3, 0.222_381_034_453_374_5, 0.101_228_536_290_376_3];
    let h = (b - a) / elements as f64;
    let mut out = Vec::new();
    for e in 0..elements {
        let c = a + h * (e as f64 + 0.5);
        for (x, w) in X.iter().zip(&W) {
            out.push((c - 0.5 * h * x, 0.5 * h * w));
            out.push((c + 0.5 * h * x, 0.5 * h * w));
        }
    }
    out
}

/// The exact mean and std of the discrete solution, by fine quadrature of the closed form.
fn oscillator_truth(inputs: &[Distribution], schedule: &Schedule) -> Vec<Series> {
    let (normal, uniform) = if inputs.len() == 1 { (1200, 100) } else { (150, 25) };
    let rules: Vec<Vec<(f64, f64)>> = inputs
        .iter()
        .map(|d| match d {
            Distribution::Normal { .. } => composite(-9.0, 9.0, normal)
                .into_iter()
                .map(|(x, w)| (x, w * (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()))
                .collect(),
            Distribution::Uniform { .. } => {
                composite(-1.0, 1.0, uniform).into_iter().map(|(x, w)| (x, 0.5 * w)).collect()
            }
            other => unreachable!("the adaptive checks use normal and uniform inputs, not {other:?}"),
        })
        .collect();
    let mut nodes: Vec<(Vec<f64>, f64)> = vec![(Vec::new(), 1.0)];
    for rule in &rules {
        nodes = nodes
            .iter()
            .flat_map(|(xs, w)| {
                rule.iter().map(move |&(x, v)| {
                    let mut p = xs.clone();
                    p.push(x);
                    (p, w * v)
                })
            })
            .collect();
    }
    let points = schedule.points();
    let (mut m1, mut m2) = (vec![0.0; points], vec![0.0; points]);
    for (xi, w) in &nodes {
        let omega: f64 = xi.iter().zip(inputs).map(|(&x, d)| d.from_germ(x)).product();
        for j in 0..points {
            let q = discrete(omega, schedule.dt, j);
            m1[j] += w * q;
            m2[j] += w * q * q;
        }
    }
    let std = m1.iter().zip(&m2).map(|(m, s)| (s - m * m).max(0.0).sqrt()).collect();
    vec![Series { mean: m1, std, ..Series::default() }]
}

fn adaptive(problem: &Problem, tolerance: f64) -> uq::SolverOutput {
    uq::solve(problem, &Method::Adaptive { tolerance, max_runs: 50_000 }, &Unattended).unwrap()
}

#[test]
fn adaptive_reaches_the_tolerance_on_the_oscillator_with_a_gaussian_frequency() {
    let system = Oscillator { inputs: 1 };
    // Over t = 30 the phase spreads by 14 rad per std of the germ: the response is a rough function of it.
    let inputs = [Distribution::Normal { mean: std::f64::consts::PI, std: 0.15 * std::f64::consts::PI }];
    let schedule = Schedule::constant(0.01, 3000);
    let problem = Problem { system: &system, inputs: &inputs, schedule: &schedule, outputs: &[0] };
    let truth = oscillator_truth(&inputs, &schedule);
    // The discrete mean follows the continuous closed form cos(w0 t) exp(-s^2 t^2 / 2) early on.
    let t = 1.0;
    let closed = (std::f64::consts::PI * t).cos() * (-0.5 * (0.15 * std::f64::consts::PI * t).powi(2)).exp();
    assert!((truth[0].mean[100] - closed).abs() < 2e-3, "{} vs {closed}", truth[0].mean[100]);
    for tolerance in [1e-2, 1e-4, 1e-6] {
        let out = adaptive(&problem, tolerance);
        let error = uq::relative_l2(&out.series, &truth);
        let estimate = out.error_estimate.unwrap();
        eprintln!(
            "oscillator tolerance {tolerance:e}: {} runs, true error {error:.2e}, estimate {estimate:.2e}",
            out.runs
        );
        assert!(estimate <= tolerance, "tolerance {tolerance}: estimate {estimate}");
        assert!(error <= estimate, "tolerance {tolerance}: true error {error} above the estimate {estimate}");
        let Some(Details::Adaptive(d)) = &out.details else { panic!("no adaptive details") };
        assert!(d.converged);
        let mass: f64 = d.elements.iter().map(|e| e.probability).sum::<f64>() + d.tail_probability;
        assert!((mass - 1.0).abs() < 1e-12, "{mass}");
        assert_eq!(out.runs % 15, 0);
    }
}

#[test]
fn adaptive_handles_two_germs_normal_and_uniform() {
    let system = Oscillator { inputs: 2 };
    let inputs = [
        Distribution::Normal { mean: std::f64::consts::PI, std: 0.05 * std::f64::consts::PI },
        Distribution::Uniform { low: 0.9, high: 1.1 },
    ];
    let schedule = Schedule::constant(0.01, 400);
    let problem = Problem { system: &system, inputs: &inputs, schedule: &schedule, outputs: &[0] };
    let truth = oscillator_truth(&inputs, &schedule);
    let out = adaptive(&problem, 1e-4);
    let error = uq::relative_l2(&out.series, &truth);
    let estimate = out.error_estimate.unwrap();
    eprintln!("two germs: {} runs, true error {error:.2e}, estimate {estimate:.2e}", out.runs);
    assert!(estimate <= 1e-4 && error <= estimate, "error {error}, estimate {estimate}");
    assert_eq!(out.runs % 225, 0);
}

#[test]
fn adaptive_refuses_a_budget_below_its_initial_partition() {
    let system = Oscillator { inputs: 1 };
    let inputs = [Distribution::Normal { mean: 3.0, std: 0.3 }];
    let schedule = Schedule::constant(0.01, 10);
    let problem = Problem { system: &system, inputs: &inputs, schedule: &schedule, outputs: &[0] };
    let e = uq::solve(&problem, &Method::Adaptive { tolerance: 1e-3, max_runs: 50 }, &Unattended).unwrap_err();
    assert!(e.to_string().contains("120 runs"), "{e}");
}

fn gear(s: f64, damped: bool) -> (LinearSystem, Schedule) {
    let mut p = ParameterSet::guerine2015();
    p.set(Parameter::WheelRadius, s);
    if !damped {
        p.set(Parameter::RayleighAlpha, 0.0);
        p.set(Parameter::RayleighBeta, 0.0);
    }
    let sched = schedule(&p, TimeGrid { mesh_periods: 1, steps_per_period: 100 });
    (gear_system(&p).unwrap(), sched)
}

#[test]
fn floquet_multipliers_exclude_the_rigid_mode_and_match_direct_integration() {
    // Damped and away from any tongue: every non-rigid multiplier is strictly inside the unit circle, so the
    // rigid mode's multiplier 1 was left out.
    let (system, sched) = gear(1.0, true);
    let rho = max_multiplier(&system, &sched, false).unwrap();
    assert!(rho < 0.999 && rho > 0.5, "{rho}");
    assert_eq!(reduced_system(&system).unwrap().dof(), 7);
    // Inside the undamped tongues near 0.94 and 1.20, and the damped one near 1.46.
    for (s, damped) in [(0.94, false), (1.206, false), (1.46, true)] {
        let (system, sched) = gear(s, damped);
        let exact = max_multiplier(&system, &sched, false).unwrap();
        let newmark = spectral_radius(&newmark_monodromy(&reduced_system(&system).unwrap(), &sched).unwrap());
        let grown = integrated_growth(&system, &sched, 200).unwrap();
        eprintln!("s = {s}: exact {exact:.6}, Newmark {newmark:.6}, integrated {grown:.6}");
        assert!(exact > 1.05, "s = {s}: {exact}");
        assert!((exact / newmark - 1.0).abs() < 0.01, "s = {s}: exact {exact} vs Newmark {newmark}");
        assert!((grown / newmark - 1.0).abs() < 2e-3, "s = {s}: integrated {grown} vs Newmark {newmark}");
    }
}

/// A gear whose stiffnesses all vanish (the fuzzer's stiffnesses of 5e-324 underflow to that) has only rigid
/// modes: the multipliers are refused with a reason, where nalgebra used to panic on an empty basis.
#[test]
fn a_system_with_no_elastic_mode_has_no_multipliers_and_says_why() {
    let (mut system, sched) = gear(1.0, true);
    for k in system.stiffness.iter_mut() {
        k.fill(0.0);
    }
    let why = reduced_system(&system).unwrap_err();
    assert!(why.contains("every mode of the system is rigid"), "{why}");
    let why = max_multiplier(&system, &sched, true).unwrap_err();
    assert!(why.contains("every mode of the system is rigid"), "{why}");
}

fn stability(damped: bool) -> Vec<[f64; 2]> {
    let mut base = ParameterSet::guerine2015();
    if !damped {
        base.set(Parameter::RayleighAlpha, 0.0);
        base.set(Parameter::RayleighBeta, 0.0);
    }
    let sched = schedule(&base, TimeGrid { mesh_periods: 1, steps_per_period: 100 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius]);
    let inputs = [Distribution::Normal { mean: 1.0, std: 0.1 }];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &[] };
    let out =
        uq::solve(&problem, &Method::Stability { points: 241, sigmas: 6.0, newmark: false }, &Unattended).unwrap();
    assert!(out.series.is_empty());
    let Some(Details::Stability(maps)) = out.details else { panic!("no stability map") };
    let map = &maps[0];
    assert_eq!(map.parameter, "wheel_radius");
    assert!(map.values.windows(2).all(|w| w[0] < w[1]));
    let expected: f64 = map.unstable_intervals.iter().map(|&(a, b)| inputs[0].probability(a, b)).sum();
    assert!((map.probability_unstable - expected).abs() < 1e-15);
    if damped {
        assert!(map.probability_unstable > 1e-6 && map.probability_unstable < 1e-5, "{}", map.probability_unstable);
    }
    for c in &map.checks {
        assert!((c.integrated / c.newmark_multiplier - 1.0).abs() < 0.01, "{c:?}");
    }
    map.unstable_intervals.iter().map(|&(a, b)| [a, b]).collect()
}

#[test]
fn stability_scan_finds_the_undamped_tongues_near_094_and_120() {
    let intervals = stability(false);
    for s in [0.94, 1.206] {
        assert!(intervals.iter().any(|&[a, b]| a < s && s < b), "{s} not in {intervals:?}");
    }
    let near = |s: f64| intervals.iter().find(|&&[a, b]| a < s && s < b).copied().unwrap();
    let [a, b] = near(0.94);
    assert!(a > 0.92 && b < 0.96 && b - a > 0.005, "{a} {b}");
    let [a, b] = near(1.206);
    assert!(a > 1.18 && b < 1.23 && b - a > 0.01, "{a} {b}");
}

#[test]
fn stability_scan_finds_the_single_damped_tongue_near_144_to_148() {
    let intervals = stability(true);
    assert_eq!(intervals.len(), 1, "{intervals:?}");
    let [a, b] = intervals[0];
    assert!((1.43..1.45).contains(&a) && (1.47..1.49).contains(&b), "{a} {b}");
}

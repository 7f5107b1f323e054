//! The gear quantities and QoIs through every solver: closed forms on a plucked oscillator, `dte` against
//! `L^T q` of the samples, Monte Carlo quantiles against numpy's definition, and the methods against each
//! other on the paper's 2 % case.

use nalgebra::{DMatrix, DVector};

use super::*;
use crate::dynamics::{integrate, LinearSystem, Schedule};
use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use crate::uq::monte_carlo::sample_germs;
use crate::uq::{solve, solve_with, Distribution, Method, ParametricSystem, Problem, Smoothness, Unattended};

/// `x'' + w^2 x = 0` from rest at the uncertain amplitude `x(0) = a`: `x = a cos(w t)`, so the window's
/// maximum from step 0 is `a` itself, a Gaussian QoI when a is normal.
struct Plucked;

impl ParametricSystem for Plucked {
    fn dimension(&self) -> usize {
        1
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String> {
        Ok(LinearSystem {
            mass: DMatrix::from_element(1, 1, 1.0),
            damping: DMatrix::zeros(1, 1),
            stiffness: vec![DMatrix::from_element(1, 1, (2.0 * std::f64::consts::PI).powi(2))],
            load: DVector::zeros(1),
            reference: DVector::zeros(1),
            initial_displacement: DVector::from_element(1, values[0]),
            initial_velocity: DVector::zeros(1),
        })
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: Some(0), reference: Some(1) }
    }
    fn input_name(&self, _: usize) -> String {
        "amplitude".into()
    }
    fn mesh(&self, _: &[f64], _: &LinearSystem) -> Option<Mesh> {
        Some(Mesh { line: vec![2.0], stiffness: vec![1.0], static_deflection: 1.0, static_force: 1.0, backlash: None })
    }
}

const A: Distribution = Distribution::Normal { mean: 1.0, std: 0.1 };

fn plucked_schedule() -> Schedule {
    Schedule::constant(0.01, 500)
}

fn peak_request(thresholds: Vec<f64>) -> Request {
    let window = Window { first: 0, last: 500 };
    let qoi =
        Qoi { quantity: Quantity::Statistic { output: Output::Coordinate(0), statistic: Statistic::Max }, window };
    Request { quantities: vec![Wanted { qoi, thresholds }], draws: 40_000, ..Request::default() }
}

fn normal_exceedance(t: f64) -> f64 {
    0.5 * crate::uq::distributions::erfc((t - 1.0) / (0.1 * std::f64::consts::SQRT_2))
}

#[test]
fn a_gaussian_qoi_exceeds_its_thresholds_as_the_closed_form_says() {
    let sched = plucked_schedule();
    let inputs = [A];
    let problem = Problem { system: &Plucked, inputs: &inputs, schedule: &sched, outputs: &[0] };
    let thresholds = vec![0.9, 1.0, 1.15, 1.25];
    let request = peak_request(thresholds.clone());
    // Collocation's interpolant holds its edge value beyond its outermost node, so its nodes must reach past
    // the largest threshold (2.5 std): 6 Gauss-Hermite nodes reach 3.32 std (4 would stop at 2.33).
    for method in
        [Method::Pc { order: 2 }, Method::Collocation { nodes: 6 }, Method::MonteCarlo { samples: 20_000, seed: 3 }]
    {
        let out = solve_with(&problem, &method, &request, &Unattended).unwrap();
        let s = &out.quantities[0];
        assert_eq!(
            s.from,
            if matches!(method, Method::MonteCarlo { .. }) { Source::Samples } else { Source::Surrogate }
        );
        let tol = if s.from == Source::Samples { 4.0 * 0.1 / (20_000f64).sqrt() } else { 1e-9 };
        assert!((s.mean - 1.0).abs() < tol, "{method:?}: mean {}", s.mean);
        assert!((s.std - 0.1).abs() < 4.0 * tol.max(1e-9), "{method:?}: std {}", s.std);
        for (e, &t) in s.exceedance.iter().zip(&thresholds) {
            let exact = normal_exceedance(t);
            match e.ci95 {
                Some((lo, hi)) => {
                    assert!(lo <= exact && exact <= hi, "{method:?} t = {t}: {exact} not in [{lo}, {hi}]")
                }
                None => {
                    let sigma = (exact * (1.0 - exact) / s.draws as f64).sqrt();
                    assert!(
                        (e.probability - exact).abs() < 4.0 * sigma + 1e-12,
                        "{method:?} t = {t}: {}",
                        e.probability
                    );
                }
            }
        }
        let median = s.quantiles.iter().find(|q| q.probability == 0.5).unwrap();
        assert!((median.value - 1.0).abs() < 0.01, "{method:?}: median {}", median.value);
    }
}

#[test]
fn quantiles_interpolate_linearly_between_order_statistics_as_numpy_does() {
    let mut x = vec![3.0, 1.0, 4.0, 1.5, 9.0, 2.6, 5.0];
    x.sort_by(f64::total_cmp);
    // numpy.quantile(x, p) (method "linear") for DEFAULT_PROBABILITIES.
    let numpy = [1.03, 1.15, 2.05, 3.0, 4.5, 7.8, 8.76];
    for (&p, &expected) in DEFAULT_PROBABILITIES.iter().zip(&numpy) {
        assert!((quantile(&x, p) - expected).abs() < 1e-12, "p = {p}: {}", quantile(&x, p));
    }
    // Monte Carlo's quantiles are those of its samples' QoIs, each a deterministic run.
    let sched = plucked_schedule();
    let inputs = [A];
    let problem = Problem { system: &Plucked, inputs: &inputs, schedule: &sched, outputs: &[0] };
    let request = peak_request(vec![1.1]);
    let out = solve_with(&problem, &Method::MonteCarlo { samples: 301, seed: 9 }, &request, &Unattended).unwrap();
    let qoi = request.quantities[0].qoi;
    let mut direct: Vec<f64> = (0..301)
        .map(|i| evaluate_at(&Plucked, &problem.values_at(&sample_germs(&problem, 9, i)), &sched, &[qoi]).unwrap()[0])
        .collect();
    direct.sort_by(f64::total_cmp);
    for q in &out.quantities[0].quantiles {
        assert_eq!(q.value, quantile(&direct, q.probability), "p = {}", q.probability);
        let (lo, hi) = q.ci95.unwrap();
        assert!(lo <= q.value && q.value <= hi);
    }
    let h = &out.quantities[0].histogram;
    assert_eq!(h.density.len(), HISTOGRAM_BINS);
    let mass: f64 = h.density.iter().zip(h.edges.windows(2)).map(|(d, e)| d * (e[1] - e[0])).sum();
    assert!((mass - 1.0).abs() < 1e-12);
    assert_eq!(wilson(0, 10).0, 0.0);
    assert_eq!(histogram(&[2.0, 2.0]).edges, vec![1.5, 2.5]);
}

fn gear_problem_parts(periods: u32) -> (GearModel, Schedule, [Distribution; 1]) {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: periods, steps_per_period: 100 });
    (GearModel::linear(base, vec![Parameter::WheelRadius]), sched, [Distribution::Normal { mean: 1.0, std: 0.02 }])
}

#[test]
fn monte_carlo_dte_is_the_line_of_action_times_the_samples_coordinates() {
    let (model, sched, inputs) = gear_problem_parts(5);
    let outputs: Vec<usize> = (0..8).collect();
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
    let request = Request { outputs: vec![Output::Dte, Output::MeshForce], ..Request::default() };
    let samples = 40;
    let method = Method::MonteCarlo { samples, seed: 5 };
    let plain = solve(&problem, &method, &Unattended).unwrap();
    let out = solve_with(&problem, &method, &request, &Unattended).unwrap();
    // The coordinates are untouched by tracking, bit for bit.
    assert_eq!(plain.series, out.series);
    let points = sched.points();
    let (mut dte, mut force) = (vec![Vec::new(); points], vec![Vec::new(); points]);
    for i in 0..samples {
        let values = problem.values_at(&sample_germs(&problem, 5, i));
        let system = model.system_at(&values).unwrap();
        let mesh = model.mesh(&values, &system).unwrap();
        for (j, q) in integrate(&system, &sched).unwrap().iter().enumerate() {
            dte[j].push(mesh.dte(q.as_slice()));
            force[j].push(mesh.force(sched.level(j), q.as_slice()));
        }
    }
    for (k, columns) in [dte, force].iter().enumerate() {
        let series = &out.derived[k];
        let scale = columns.iter().flatten().fold(0.0_f64, |m, x| m.max(x.abs()));
        for (j, column) in columns.iter().enumerate() {
            let (mean, std) = sample_moments(column);
            assert!((series.mean[j] - mean).abs() < 1e-9 * scale, "output {k} point {j}: {} vs {mean}", series.mean[j]);
            assert!(
                (series.std[j] - std).abs() < 1e-7 * scale.max(std),
                "output {k} point {j}: {} vs {std}",
                series.std[j]
            );
        }
    }
}

#[test]
fn every_method_agrees_on_dte_and_its_rms_on_the_two_percent_case_and_warns_of_contact_loss() {
    let (model, sched, inputs) = gear_problem_parts(10);
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &[0] };
    let window = Window::default_for(10, 100);
    let rms = Qoi { quantity: Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms }, window };
    let request = Request {
        outputs: vec![Output::Dte],
        quantities: vec![Wanted { qoi: rms, thresholds: vec![] }],
        contact_window: Some(window),
        draws: 4000,
        ..Request::default()
    };
    let methods = [
        Method::Pc { order: 8 },
        Method::Collocation { nodes: 24 },
        Method::Adaptive { tolerance: 1e-4, max_runs: 20_000 },
        Method::MonteCarlo { samples: 2000, seed: 1 },
    ];
    let outs: Vec<_> = methods.iter().map(|m| solve_with(&problem, m, &request, &Unattended).unwrap()).collect();
    let truth = &outs[2];
    for (m, out) in methods.iter().zip(&outs) {
        let mc = matches!(m, Method::MonteCarlo { .. });
        let l2 = crate::uq::relative_l2(&out.derived, &truth.derived);
        // PC's own error on this grid (its coordinates are 0.5 % off at order 8) carries into dte alike.
        let pc = matches!(m, Method::Pc { .. });
        assert!(
            l2 < if mc {
                0.1
            } else if pc {
                1e-2
            } else {
                2e-3
            },
            "{m:?}: dte series {l2}"
        );
        let (s, t) = (&out.quantities[0], &truth.quantities[0]);
        let tol = if mc {
            4.0 * t.std / 2000f64.sqrt()
        } else if pc {
            1e-3 * t.mean
        } else {
            1e-4 * t.mean
        };
        assert!((s.mean - t.mean).abs() < tol, "{m:?}: rms(dte) mean {} vs {}", s.mean, t.mean);
        let tol = if mc {
            0.1
        } else if pc {
            0.05
        } else {
            1e-2
        };
        assert!((s.std - t.std).abs() < tol * t.std, "{m:?}: std {} vs {}", s.std, t.std);
        let median = |x: &Summary| x.quantiles.iter().find(|q| q.probability == 0.5).unwrap().value;
        assert!((median(s) - median(t)).abs() < 0.05 * t.std + 0.1 * t.std, "{m:?}: median");
        // The nominal gear at 1500 rpm loses contact: every solver warns.
        assert!(out.contact_probability.unwrap() > 0.5, "{m:?}");
        assert!(out.warnings.iter().any(|w| w.starts_with("contact loss")), "{m:?}: {:?}", out.warnings);
    }
}

//! The non-Gaussian, non-uniform inputs through every solver: moments of `x^3` against closed forms, and the
//! gear with a log-normal and a beta input, where pc, collocation, Monte Carlo and adaptive agree.

use gearuq::dynamics::Schedule;
use gearuq::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use gearuq::uq::{relative_l2, solve, Distribution, Method, Problem, Unattended};

use crate::numerics::CubicLoad;

/// `E[x^k]` for k = 0..=6, from a composite Gauss-Legendre rule on the density in x (a code path of its own).
fn raw_moments_by_density(density: impl Fn(f64) -> f64, lo: f64, hi: f64, cuts: &[f64]) -> [f64; 7] {
    let rule = gearuq::uq::quadrature::gauss(gearuq::uq::basis::Family::Legendre, 40);
    let mut edges = vec![lo];
    edges.extend_from_slice(cuts);
    edges.push(hi);
    let mut m = [0.0; 7];
    for e in edges.windows(2) {
        let (c, h) = (0.5 * (e[0] + e[1]), 0.5 * (e[1] - e[0]));
        for (x, w) in rule.nodes.iter().zip(&rule.weights) {
            let x = c + h * x;
            let f = density(x) * 2.0 * h * w;
            for (k, mk) in m.iter_mut().enumerate() {
                *mk += f * x.powi(k as i32);
            }
        }
    }
    m
}

/// `E[x^3]` and `E[x^6]` in closed form for the affine and log-normal kinds.
fn closed_moments(d: &Distribution) -> (f64, f64) {
    let binomial = |low: f64, width: f64, unit: &dyn Fn(usize) -> f64, k: usize| -> f64 {
        // E[(low + width B)^k] = sum_j C(k, j) low^(k - j) width^j E[B^j].
        let mut c = 1.0;
        let mut sum = 0.0;
        for j in 0..=k {
            sum += c * low.powi((k - j) as i32) * width.powi(j as i32) * unit(j);
            c = c * (k - j) as f64 / (j + 1) as f64;
        }
        sum
    };
    match *d {
        Distribution::Beta { alpha, beta, low, high } => {
            let unit = |j: usize| (0..j).map(|i| (alpha + i as f64) / (alpha + beta + i as f64)).product::<f64>();
            (binomial(low, high - low, &unit, 3), binomial(low, high - low, &unit, 6))
        }
        Distribution::Gamma { shape, scale, low } => {
            let unit = |j: usize| (0..j).map(|i| shape + i as f64).product::<f64>();
            (binomial(low, scale, &unit, 3), binomial(low, scale, &unit, 6))
        }
        Distribution::LogNormal { mean, std } => {
            let s2 = (1.0 + std * std / (mean * mean)).ln();
            let mu = mean.ln() - 0.5 * s2;
            ((3.0 * mu + 4.5 * s2).exp(), (6.0 * mu + 18.0 * s2).exp())
        }
        _ => unreachable!(),
    }
}

/// u(1) = x^3 / 2 under CubicLoad: its mean and std from `E[x^3]` and `E[x^6]`.
fn cubic_statistics(m3: f64, m6: f64) -> (f64, f64) {
    (m3 / 2.0, (m6 - m3 * m3).sqrt() / 2.0)
}

#[test]
fn every_kind_gives_the_closed_form_moments_of_a_cubic_through_every_solver() {
    let s = Schedule::constant(0.01, 100);
    let tri = (0.5, 0.8, 1.6);
    let tri_density = |x: f64| {
        let (l, m, h) = tri;
        if x <= m {
            2.0 * (x - l) / ((h - l) * (m - l))
        } else {
            2.0 * (h - x) / ((h - l) * (h - m))
        }
    };
    let (tm, ts, tl, th) = (1.0, 0.3, 0.7, 1.8);
    let tn_mass = gearuq::uq::special::normal_interval((tl - tm) / ts, (th - tm) / ts);
    let tn_density = |x: f64| gearuq::uq::special::normal_pdf((x - tm) / ts) / (ts * tn_mass);
    let tri_m = raw_moments_by_density(tri_density, tri.0, tri.2, &[tri.1]);
    let tn_m = raw_moments_by_density(tn_density, tl, th, &[]);
    let cases: Vec<(Distribution, (f64, f64), f64)> = vec![
        (Distribution::Beta { alpha: 2.0, beta: 5.0, low: 0.5, high: 1.5 }, (0.0, 0.0), 1e-13),
        (Distribution::Beta { alpha: 0.5, beta: 0.8, low: 0.5, high: 1.5 }, (0.0, 0.0), 1e-13),
        (Distribution::Gamma { shape: 3.0, scale: 0.2, low: 0.4 }, (0.0, 0.0), 1e-12),
        (Distribution::LogNormal { mean: 1.0, std: 0.2 }, (0.0, 0.0), 1e-10),
        (Distribution::Triangular { low: tri.0, mode: tri.1, high: tri.2 }, (tri_m[3], tri_m[6]), 1e-3),
        (Distribution::TruncatedNormal { mean: tm, std: ts, low: tl, high: th }, (tn_m[3], tn_m[6]), 1e-9),
    ];
    for (d, given, tol) in cases {
        let (m3, m6) = if given.0 == 0.0 { closed_moments(&d) } else { given };
        let (mean, std) = cubic_statistics(m3, m6);
        let inputs = [d];
        let problem = Problem { system: &CubicLoad, inputs: &inputs, schedule: &s, outputs: &[0] };
        // Affine kinds are exact at order 3 / four nodes; the others converge (the triangular's kink slowly).
        let (order, nodes) = if d.affine() { (3, 4) } else { (12, 64) };
        // PC's mean is its quadrature's; its std also carries the truncation of a non-polynomial x(xi)^3.
        let pc_std_tol = if d.affine() { tol } else { tol.max(1e-3) };
        for (method, std_tol) in [(Method::Pc { order }, pc_std_tol), (Method::Collocation { nodes }, tol)] {
            let out = solve(&problem, &method, &Unattended).unwrap();
            let (pm, ps) = (out.series[0].mean[100], out.series[0].std[100]);
            assert!((pm - mean).abs() <= tol * mean, "{d:?} {method:?}: mean {pm} vs {mean}");
            assert!((ps - std).abs() <= std_tol * std, "{d:?} {method:?}: std {ps} vs {std}");
        }
        let mc = solve(&problem, &Method::MonteCarlo { samples: 20_000, seed: 3 }, &Unattended).unwrap();
        let z = (mc.series[0].mean[100] - mean) / mc.series[0].mean_stderr.as_ref().unwrap()[100];
        let zs = (mc.series[0].std[100] - std) / mc.series[0].std_stderr.as_ref().unwrap()[100];
        assert!(z.abs() < 4.0 && zs.abs() < 4.0, "{d:?} mc: z {z}, z of std {zs}");
        let ad = solve(&problem, &Method::Adaptive { tolerance: 1e-6, max_runs: 20_000 }, &Unattended).unwrap();
        let (am, asd) = (ad.series[0].mean[100], ad.series[0].std[100]);
        assert!((am - mean).abs() <= 1e-5 * mean && (asd - std).abs() <= 1e-4 * std, "{d:?} adaptive: {am} {asd}");
    }
}

#[test]
fn gear_with_a_lognormal_stiffness_and_a_beta_radius_agrees_across_solvers() {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: 5, steps_per_period: 100 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius, Parameter::MeshStiffnessMean]);
    let inputs = [
        Distribution::Beta { alpha: 2.0, beta: 3.0, low: 0.97, high: 1.03 },
        Distribution::LogNormal { mean: 2e8, std: 6e6 },
    ];
    let outputs = [0, 4, 7];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
    let truth = solve(&problem, &Method::Collocation { nodes: 24 }, &Unattended).unwrap();
    assert!(truth.error_estimate.unwrap() < 1e-5, "collocation not converged: {:?}", truth.error_estimate);
    // Galerkin converges slowly on the gear's oscillating response (as with normal inputs), but it converges.
    let errors: Vec<f64> = [2, 4, 6, 8]
        .iter()
        .map(|&order| relative_l2(&solve(&problem, &Method::Pc { order }, &Unattended).unwrap().series, &truth.series))
        .collect();
    for w in errors.windows(2) {
        assert!(w[1] < 0.6 * w[0], "pc errors against collocation-24: {errors:?}");
    }
    assert!(errors[3] < 1e-3, "pc errors against collocation-24: {errors:?}");
    let mc = solve(&problem, &Method::MonteCarlo { samples: 4000, seed: 9 }, &Unattended).unwrap();
    for (c, m) in truth.series.iter().zip(&mc.series) {
        let se = m.mean_stderr.as_ref().unwrap();
        let z: Vec<f64> = (1..sched.points()).map(|j| (m.mean[j] - c.mean[j]) / se[j]).collect();
        let rms = (z.iter().map(|x| x * x).sum::<f64>() / z.len() as f64).sqrt();
        assert!(rms < 2.5, "rms z {rms}");
    }
    let ad = solve(&problem, &Method::Adaptive { tolerance: 1e-4, max_runs: 20_000 }, &Unattended).unwrap();
    let e = relative_l2(&ad.series, &truth.series);
    assert!(e < 1e-3, "adaptive vs collocation-24: {e}");
}

#[test]
fn a_correlated_case_agrees_across_pc_collocation_and_monte_carlo() {
    use gearuq::uq::copula::Copula;
    let marginals = vec![
        Distribution::Normal { mean: 2.0 * std::f64::consts::PI, std: 0.05 * 2.0 * std::f64::consts::PI },
        Distribution::Beta { alpha: 2.0, beta: 3.0, low: 0.95, high: 1.05 },
    ];
    let r = vec![vec![1.0, 0.6], vec![0.6, 1.0]];
    let copula = Copula::new(crate::common::Oscillator { inputs: 2 }, marginals.clone(), &r).unwrap();
    let germs = copula.germs();
    let s = Schedule::constant(2e-3, 500); // 1 s
    let problem = Problem { system: &copula, inputs: &germs, schedule: &s, outputs: &[0] };
    let col = solve(&problem, &Method::Collocation { nodes: 24 }, &Unattended).unwrap();
    assert!(col.error_estimate.unwrap() < 1e-8, "{:?}", col.error_estimate);
    let pc = solve(&problem, &Method::Pc { order: 8 }, &Unattended).unwrap();
    let e = relative_l2(&pc.series, &col.series);
    assert!(e < 1e-4, "pc-8 vs collocation-24: {e}");
    let mc = solve(&problem, &Method::MonteCarlo { samples: 20_000, seed: 4 }, &Unattended).unwrap();
    let (c, m) = (&col.series[0], &mc.series[0]);
    let rms = |f: &dyn Fn(usize) -> f64| ((1..s.points()).map(|j| f(j).powi(2)).sum::<f64>() / 500.0).sqrt();
    let z = rms(&|j| (m.mean[j] - c.mean[j]) / m.mean_stderr.as_ref().unwrap()[j]);
    let zs = rms(&|j| (m.std[j] - c.std[j]) / m.std_stderr.as_ref().unwrap()[j]);
    assert!(z < 2.5 && zs < 2.5, "mc: rms z of the mean {z}, of the std {zs}");
    // The correlation matters: the independent inputs give another std (the frequencies' product spreads more
    // when they move together).
    let independent =
        Problem { system: &crate::common::Oscillator { inputs: 2 }, inputs: &marginals, schedule: &s, outputs: &[0] };
    let ind = solve(&independent, &Method::Collocation { nodes: 24 }, &Unattended).unwrap();
    assert!(relative_l2(&ind.series, &col.series) > 0.05, "{}", relative_l2(&ind.series, &col.series));
}

#[test]
fn a_correlated_job_runs_through_the_runner_and_its_solvers_agree() {
    use gearuq::jobs::{self, JobControl, Limits};
    let body = br#"{
        "time": { "mesh_periods": 5, "steps_per_period": 100 },
        "uncertain": [
            { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.01 } },
            { "parameter": "mesh_stiffness_mean", "distribution": { "kind": "lognormal", "mean": 2e8, "std": 4e6 } }
        ],
        "correlation": [[1.0, -0.5], [-0.5, 1.0]],
        "solvers": [{ "method": "pc", "order": 8 }, { "method": "collocation", "nodes": 16 }, { "method": "mc", "samples": 3000 }],
        "outputs": ["x1", "theta22"]
    }"#;
    let spec = jobs::parse_spec(body, &Limits::default()).unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = jobs::run_job(&spec, "t", &JobControl::local(&|_| {}, &cancel)).unwrap();
    assert!(result.is_finite());
    let series = |k: usize| -> Vec<gearuq::uq::Series> {
        result.solvers[k]
            .series
            .values()
            .map(|s| gearuq::uq::Series { mean: s.mean.clone(), std: s.std.clone(), ..Default::default() })
            .collect()
    };
    let (pc, col) = (series(0), series(1));
    assert!(result.solvers[1].error_estimate.unwrap() < 1e-6, "{:?}", result.solvers[1].error_estimate);
    let e = relative_l2(&pc, &col);
    assert!(e < 1e-3, "pc-8 vs collocation-16: {e}");
    let mc = &result.solvers[2].series["x1"];
    let se = mc.mean_stderr.as_ref().unwrap();
    let z = (1..501).map(|j| ((mc.mean[j] - col[0].mean[j]) / se[j]).powi(2)).sum::<f64>() / 500.0;
    assert!(z.sqrt() < 2.5, "rms z {}", z.sqrt());
}

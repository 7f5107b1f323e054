//! Monte Carlo's `sampling`: Latin hypercube and scrambled Sobol designs in replicates, against the oscillator's
//! exact moments and random sampling's error; their thread-count independence; the spec's checks.

use gearuq::jobs::{self, JobControl, Limits};
use gearuq::uq::designs::Sampling;
use gearuq::uq::{solve, Distribution, Method, SolverOutput, Unattended};
use serde_json::{json, Value};

use crate::numerics::{discrete_exact_mean_and_std, oscillator_problem, oscillator_schedule, z_scores, OMEGA0, SIGMA};

fn design(sampling: Sampling, samples: u64, seed: u64) -> Method {
    Method::Replicated { sampling, samples, replicates: 16, seed }
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.collect();
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn designs_sit_within_their_replicate_standard_errors_and_far_below_random_error() {
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }];
    let problem = oscillator_problem(&s, &inputs);
    let (mean, std) = discrete_exact_mean_and_std(&s);
    let n = 1600;
    let random = solve(&problem, &Method::MonteCarlo { samples: n, seed: 3 }, &Unattended).unwrap();
    let random_se = rms(random.series[0].mean_stderr.as_ref().unwrap()[1..].iter().copied());
    for sampling in [Sampling::Lhs, Sampling::Sobol] {
        let out = solve(&problem, &design(sampling, n, 3), &Unattended).unwrap();
        assert_eq!((out.samples, out.runs), (Some(n), n));
        let series = &out.series[0];
        let (z_mean, z_std) = z_scores(series, &mean, &std);
        // 16 replicates: z is Student's t with 15 degrees of freedom, correlated along t.
        for (name, z) in [("mean", &z_mean), ("std", &z_std)] {
            let worst = z.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
            assert!(worst < 6.0 && rms(z.iter().copied()) < 2.5, "{sampling:?} {name}: worst z {worst}");
        }
        // The design's mean error (and its standard error) are far below random sampling's at the same N.
        let error = rms((1..s.points()).map(|j| series.mean[j] - mean[j]));
        let own_se = rms(series.mean_stderr.as_ref().unwrap()[1..].iter().copied());
        assert!(
            error < random_se / 5.0 && own_se < random_se / 5.0,
            "{sampling:?}: {error:.2e} {own_se:.2e} vs {random_se:.2e}"
        );
    }
}

fn bits(o: &SolverOutput) -> Vec<u64> {
    o.series
        .iter()
        .flat_map(|s| {
            s.mean.iter().chain(&s.std).chain(s.mean_stderr.as_ref().unwrap()).chain(s.std_stderr.as_ref().unwrap())
        })
        .map(|x| x.to_bits())
        .collect()
}

#[test]
fn designs_are_bitwise_identical_whatever_the_thread_count() {
    let s = oscillator_schedule();
    let inputs = [Distribution::Normal { mean: OMEGA0, std: SIGMA }, Distribution::Uniform { low: 0.0, high: 0.2 }];
    let problem = gearuq::uq::Problem {
        system: &crate::common::Oscillator { inputs: 2 },
        inputs: &inputs,
        schedule: &s,
        outputs: &[0],
    };
    for sampling in [Sampling::Lhs, Sampling::Sobol] {
        // 16 replicates of 40 samples: replicate boundaries fall inside chunks of the run's cut.
        let run = |threads: usize, seed: u64| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| solve(&problem, &design(sampling, 640, seed), &Unattended).unwrap())
        };
        let one = run(1, 99);
        assert_eq!(bits(&one), bits(&run(3, 99)), "{sampling:?}");
        assert_ne!(bits(&one), bits(&run(1, 100)), "{sampling:?}: another seed gave the same numbers");
    }
}

fn refusals(body: Value) -> Vec<(String, String)> {
    match jobs::parse_spec(&serde_json::to_vec(&body).unwrap(), &Limits::default()) {
        Ok(_) => Vec::new(),
        Err(errors) => errors.into_iter().map(|e| (e.path, e.message)).collect(),
    }
}

fn spec_with(mc: Value) -> Value {
    json!({
        "time": { "mesh_periods": 5, "steps_per_period": 40 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } } ],
        "solvers": [mc],
        "outputs": ["x1"]
    })
}

#[test]
fn sampling_is_normalised_and_bad_sampling_is_refused_with_its_path() {
    let parse = |mc: Value| jobs::parse_spec(&serde_json::to_vec(&spec_with(mc)).unwrap(), &Limits::default());
    // Random sampling, the default, stays out of the normalised spec, so existing specs keep their form.
    let random = parse(json!({ "method": "mc", "samples": 100 })).unwrap();
    let text = serde_json::to_value(&random).unwrap();
    assert_eq!(text["solvers"][0], json!({ "method": "mc", "samples": 100, "seed": 0, "label": "mc-100" }));
    let explicit = parse(json!({ "method": "mc", "samples": 100, "sampling": "random" })).unwrap();
    assert_eq!(explicit, random);
    // A design gets its replicates, and the normalised spec validates to itself.
    let lhs = parse(json!({ "method": "mc", "samples": 160, "sampling": "lhs" })).unwrap();
    let text = serde_json::to_value(&lhs).unwrap();
    assert_eq!(text["solvers"][0]["sampling"], "lhs");
    assert_eq!(text["solvers"][0]["replicates"], 16);
    assert_eq!(jobs::validate_value(&text, &Limits::default()).unwrap(), lhs);
    let cases = [
        (json!({ "method": "mc", "samples": 100, "sampling": "halton" }), "solvers[0].sampling", "unknown sampling"),
        (json!({ "method": "mc", "samples": 100, "sampling": 3 }), "solvers[0].sampling", "must be a string"),
        (json!({ "method": "mc", "samples": 100, "replicates": 4 }), "solvers[0].replicates", "lhs and sobol"),
        (json!({ "method": "mc", "samples": 100, "sampling": "lhs" }), "solvers[0].samples", "multiple"),
        (
            json!({ "method": "mc", "samples": 100, "sampling": "sobol", "replicates": 8 }),
            "solvers[0].replicates",
            "multiple",
        ),
        (
            json!({ "method": "mc", "samples": 100, "sampling": "sobol", "replicates": 1 }),
            "solvers[0].replicates",
            "from 2",
        ),
        (
            json!({ "method": "mc", "samples": 20, "sampling": "lhs", "replicates": 20 }),
            "solvers[0].replicates",
            "each needs 2",
        ),
    ];
    for (mc, path, words) in cases {
        let errors = refusals(spec_with(mc.clone()));
        assert!(errors.iter().any(|(p, m)| p == path && m.contains(words)), "{mc}: {errors:?}");
    }
    // Pick-freeze needs independent draws.
    let mut spec = spec_with(json!({ "method": "mc", "samples": 160, "sampling": "sobol" }));
    spec["sensitivity"] = json!(true);
    let errors = refusals(spec);
    assert!(errors.iter().any(|(p, m)| p == "solvers[0].sampling" && m.contains("pick-freeze")), "{errors:?}");
}

#[test]
fn a_sobol_job_on_the_gear_reports_replicate_intervals_for_its_quantities() {
    let mut spec =
        spec_with(json!({ "method": "mc", "samples": 128, "sampling": "sobol", "replicates": 8, "seed": 5 }));
    spec["quantities"] = json!([{ "output": "dte", "statistic": "rms", "thresholds": [1e-5] }]);
    let spec = jobs::parse_spec(&serde_json::to_vec(&spec).unwrap(), &Limits::default()).unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = jobs::run_job(&spec, "j", &JobControl::local(&|_| {}, &cancel)).unwrap();
    let solver = &result.solvers[0];
    assert_eq!((solver.samples, solver.runs), (Some(128), 128));
    let x1 = &solver.series["x1"];
    assert!(x1.mean_stderr.as_ref().unwrap()[100] > 0.0 && x1.std_stderr.as_ref().unwrap()[100] > 0.0);
    let q = &solver.quantities.as_ref().unwrap()["rms(dte)"];
    assert_eq!(q.draws, 128);
    for (p, [lo, hi]) in q.quantiles_ci95.as_ref().unwrap() {
        let v = q.quantiles[p];
        assert!(lo < &v && &v < hi, "{p}: {v} not inside [{lo}, {hi}]");
        // Symmetric about the estimate: the replicates' spread, not order statistics.
        assert!(((hi - v) - (v - lo)).abs() <= 1e-9 * (hi - lo), "{p}: [{lo}, {hi}] around {v}");
    }
}

/// `u'' = x^k` from rest: `u(t) = x^k t^2 / 2`, exactly on the Newmark grid.
struct PowerLoad(i32);

impl gearuq::uq::ParametricSystem for PowerLoad {
    fn dimension(&self) -> usize {
        1
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, v: &[f64]) -> Result<gearuq::dynamics::LinearSystem, String> {
        Ok(crate::numerics::unit_mass_under(v[0].powi(self.0)))
    }
    fn smoothness(&self, _: usize) -> gearuq::uq::Smoothness {
        gearuq::uq::Smoothness { matrices: Some(self.0 as u32), reference: Some(0) }
    }
    fn input_name(&self, _: usize) -> String {
        "x".into()
    }
}

#[test]
fn the_tail_check_matches_a_closed_form_tail_and_warns_only_where_the_tail_is_heavy() {
    use gearuq::uq::special::{normal_cdf, normal_pdf};
    use gearuq::uq::{monte_carlo, qoi::Request, tail_mass};
    let s = gearuq::dynamics::Schedule::constant(0.01, 100);
    let inputs = [Distribution::Normal { mean: 0.0, std: 1.0 }];
    let n = 1000;
    for (power, heavy) in [(3, true), (1, false)] {
        let system = PowerLoad(power);
        let problem = gearuq::uq::Problem { system: &system, inputs: &inputs, schedule: &s, outputs: &[0] };
        let (moments, _) = monte_carlo::moments_with(&problem, &Request::default(), n, 1, &Unattended).unwrap();
        let tails = tail_mass::tails(&problem, &moments);
        assert_eq!(tails.len(), 1);
        let tail = &tails[0];
        // 1000 samples reach Phi^-1(1 - 1/2000) = 3.2905.
        assert!((tail.beyond - 3.290_526_731_491_926).abs() < 1e-9, "{}", tail.beyond);
        // Int_{|x| > t} (c x^k - m)^2 phi = 2 c^2 I_2k(t) + 2 m^2 Q(t) (the odd term cancels), with
        // I_j = t^(j-1) phi(t) + (j - 1) I_(j-2), I_0 = Q(t), about the run's own mean m.
        let t = tail.beyond;
        let mut i = vec![normal_cdf(-t), normal_pdf(t)];
        for j in 2..=2 * power as usize {
            i.push(t.powi(j as i32 - 1) * normal_pdf(t) + (j - 1) as f64 * i[j - 2]);
        }
        let exact: f64 = (0..s.points())
            .map(|j| {
                let c = (j as f64 * s.dt).powi(2) / 2.0;
                let m = moments.mean[j];
                2.0 * c * c * i[2 * power as usize] + 2.0 * m * m * normal_cdf(-t)
            })
            .sum();
        assert!((tail.variance - exact).abs() < 1e-9 * exact, "x^{power}: {} vs {exact}", tail.variance);
        let out = solve(&problem, &Method::MonteCarlo { samples: n, seed: 1 }, &Unattended).unwrap();
        let warned = out.warnings.iter().any(|w| w.starts_with(tail_mass::TAIL_MASS_WARNING));
        assert_eq!(warned, heavy, "x^{power}: share {:.4}, {:?}", tail.share(), out.warnings);
        if heavy {
            // x^3 keeps 2 I_6(t) / 15 = 14.7 % of its variance beyond t (the share is of the samples' variance,
            // itself noisy at kurtosis 46); the warning says so.
            let ratio = tail.share() / (2.0 * i[6] / 15.0);
            assert!((0.5..2.0).contains(&ratio), "share {} vs {}", tail.share(), 2.0 * i[6] / 15.0);
            assert!(out.warnings[0].contains("raise the std series by about"), "{}", out.warnings[0]);
            // The std would rise by sqrt(1 + share) - 1 at every grid point alike (x^3 scales all of them).
            assert!((tail.shortfall - ((1.0 + tail.share()).sqrt() - 1.0)).abs() < 1e-3, "{}", tail.shortfall);
        }
    }
}

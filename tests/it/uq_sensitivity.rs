//! Sobol indices through the solvers: an additive two-germ system (`S_i = ST_i`, summing to 1), one germ
//! (`S = ST = 1`), QoIs with closed-form indices (Ishigami, a bilinear load), and gear jobs with
//! `sensitivity: true` through the runner.

use gearuq::dynamics::{LinearSystem, Schedule};
use gearuq::uq::qoi::Request;
use gearuq::uq::{solve_with_indices, Distribution, Method, ParametricSystem, Problem, Smoothness, Unattended};

use crate::numerics::{unit_mass_under, CubicLoad};

/// u'' = x0^3 + 2 x1^2 from rest: u(t) = (x0^3 + 2 x1^2) t^2 / 2, additive in the two inputs.
struct AdditiveLoad;

impl ParametricSystem for AdditiveLoad {
    fn dimension(&self) -> usize {
        2
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, v: &[f64]) -> Result<LinearSystem, String> {
        Ok(unit_mass_under(v[0].powi(3) + 2.0 * v[1] * v[1]))
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: Some(3), reference: Some(0) }
    }
    fn input_name(&self, i: usize) -> String {
        format!("x{i}")
    }
}

#[test]
fn an_additive_two_germ_system_has_equal_indices_summing_to_one_by_every_estimator() {
    let s = Schedule::constant(0.01, 100);
    let inputs = [Distribution::Normal { mean: 1.0, std: 0.3 }, Distribution::Uniform { low: 0.5, high: 1.5 }];
    let problem = Problem { system: &AdditiveLoad, inputs: &inputs, schedule: &s, outputs: &[0] };
    // Var(x0^3) with x0 ~ N(1, 0.09) and Var(2 x1^2) with x1 ~ U[0.5, 1.5], in closed form.
    let (m, v) = (1.0_f64, 0.09_f64);
    let e3 = m.powi(3) + 3.0 * m * v;
    let e6 = m.powi(6) + 15.0 * m.powi(4) * v + 45.0 * m * m * v * v + 15.0 * v.powi(3);
    let v0 = e6 - e3 * e3;
    let (a, b) = (0.5_f64, 1.5_f64);
    let (e2, e4) = ((b.powi(3) - a.powi(3)) / 3.0, (b.powi(5) - a.powi(5)) / 5.0);
    let v1 = 4.0 * (e4 - e2 * e2);
    let exact = [v0 / (v0 + v1), v1 / (v0 + v1)];
    for method in [Method::Pc { order: 3 }, Method::Collocation { nodes: 4 }] {
        let out = solve_with_indices(&problem, &method, &Request::default(), &Unattended).unwrap();
        let idx = &out.sensitivity.as_ref().unwrap().series[0];
        for i in 0..2 {
            assert!((idx.first_order[i] - idx.total[i]).abs() < 1e-12, "{method:?}: {idx:?}");
            assert!((idx.first_order[i] - exact[i]).abs() < 1e-12, "{method:?}: {idx:?} vs {exact:?}");
        }
        assert!((idx.first_order.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{method:?}: {idx:?}");
    }
    let out = solve_with_indices(
        &problem,
        &Method::MonteCarlo { samples: 20_000, seed: 2 },
        &Request::default(),
        &Unattended,
    )
    .unwrap();
    assert_eq!(out.runs, 80_000);
    assert_eq!(out.samples, Some(40_000));
    let idx = &out.sensitivity.as_ref().unwrap().series[0];
    for (i, &want) in exact.iter().enumerate() {
        for (name, ci) in [("first", &idx.first_order_ci95), ("total", &idx.total_ci95)] {
            let [lo, hi] = ci.as_ref().unwrap()[i];
            assert!(lo <= want && want <= hi, "{name} {i}: {want} not in [{lo}, {hi}]");
        }
    }
}

#[test]
fn one_germ_has_unit_indices() {
    let s = Schedule::constant(0.01, 100);
    let inputs = [Distribution::Beta { alpha: 2.0, beta: 3.0, low: 0.5, high: 1.5 }];
    let problem = Problem { system: &CubicLoad, inputs: &inputs, schedule: &s, outputs: &[0] };
    for method in [Method::Pc { order: 3 }, Method::Collocation { nodes: 4 }] {
        let out = solve_with_indices(&problem, &method, &Request::default(), &Unattended).unwrap();
        let idx = &out.sensitivity.as_ref().unwrap().series[0];
        assert!((idx.first_order[0] - 1.0).abs() < 1e-12 && (idx.total[0] - 1.0).abs() < 1e-12, "{idx:?}");
    }
    let out = solve_with_indices(
        &problem,
        &Method::Adaptive { tolerance: 1e-3, max_runs: 20_000 },
        &Request::default(),
        &Unattended,
    )
    .unwrap();
    assert!(out.sensitivity.is_none());
    assert!(out.warnings.iter().any(|w| w.contains("no Sobol indices")), "{:?}", out.warnings);
}

#[test]
fn a_gear_job_with_sensitivity_reports_indices_per_solver_and_output() {
    use gearuq::jobs::{self, JobControl, Limits, SolverSpec};
    let body = br#"{
        "time": { "mesh_periods": 5, "steps_per_period": 100 },
        "uncertain": [
            { "parameter": "wheel_radius", "distribution": { "kind": "beta", "alpha": 2, "beta": 2, "low": 0.98, "high": 1.02 } },
            { "parameter": "mesh_stiffness_mean", "distribution": { "kind": "lognormal", "mean": 2e8, "std": 4e6 } }
        ],
        "sensitivity": true,
        "solvers": [{ "method": "pc", "order": 6 }, { "method": "collocation", "nodes": 10 },
                    { "method": "mc", "samples": 500 }, { "method": "adaptive" }],
        "outputs": ["x1", "theta22"]
    }"#;
    let spec = jobs::parse_spec(body, &Limits::default()).unwrap();
    assert!(matches!(spec.solvers[2], SolverSpec::Mc { sensitivity_runs: Some(2000), .. }));
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = jobs::run_job(&spec, "t", &JobControl::local(&|_| {}, &cancel)).unwrap();
    let pc = result.solvers[0].sensitivity.as_ref().unwrap();
    let col = result.solvers[1].sensitivity.as_ref().unwrap();
    let mc = result.solvers[2].sensitivity.as_ref().unwrap();
    assert!(result.solvers[3].sensitivity.is_none());
    assert_eq!(pc.parameters, ["wheel_radius", "mesh_stiffness_mean"]);
    assert_eq!(pc.outputs.keys().collect::<Vec<_>>(), ["x1", "theta22"]);
    for (name, p) in &pc.outputs {
        let c = &col.outputs[name];
        for i in 0..2 {
            assert!((p.first_order[i] - c.first_order[i]).abs() < 2e-2, "{name}: pc {p:?} vs collocation {c:?}");
            assert!((p.total[i] - c.total[i]).abs() < 2e-2, "{name}: pc {p:?} vs collocation {c:?}");
            assert!(c.first_order[i] <= c.total[i] + 1e-12, "{name}: {c:?}");
        }
        let m = &mc.outputs[name];
        assert_eq!(m.first_order_ci95.as_ref().unwrap().len(), 2);
        assert!(p.first_order_ci95.is_none());
    }
    let text = serde_json::to_value(&result).unwrap();
    assert!(text["solvers"][2]["sensitivity"]["outputs"]["x1"]["total_ci95"].is_array(), "{}", text["solvers"][2]);
    // The contact check runs with pick-freeze too, with no quantity asked (the preset's gear loses contact).
    let mc = &result.solvers[2];
    assert!(mc.warnings.iter().any(|w| w.contains("contact loss")), "{:?}", mc.warnings);
    assert_eq!(mc.runs, 2000);
}

#[test]
fn a_gear_job_gives_indices_of_its_derived_series_and_quantities_alike_by_pc_and_collocation() {
    use gearuq::jobs::{self, JobControl, Limits};
    let body = br#"{
        "time": { "mesh_periods": 5, "steps_per_period": 100 },
        "uncertain": [
            { "parameter": "wheel_radius", "distribution": { "kind": "beta", "alpha": 2, "beta": 2, "low": 0.98, "high": 1.02 } },
            { "parameter": "mesh_stiffness_mean", "distribution": { "kind": "lognormal", "mean": 2e8, "std": 4e6 } }
        ],
        "sensitivity": true,
        "quantities": [{ "output": "dte", "statistic": "rms" }, { "output": "dynamic_factor" }],
        "solvers": [{ "method": "pc", "order": 6 }, { "method": "collocation", "nodes": 10 },
                    { "method": "mc", "samples": 500 }],
        "outputs": ["x1", "dte", "theta22"]
    }"#;
    let spec = jobs::parse_spec(body, &Limits::default()).unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = jobs::run_job(&spec, "t", &JobControl::local(&|_| {}, &cancel)).unwrap();
    let (pc, col) = (result.solvers[0].sensitivity.as_ref().unwrap(), result.solvers[1].sensitivity.as_ref().unwrap());
    let series: Vec<&String> = result.solvers[0].series.keys().collect();
    assert_eq!(pc.outputs.keys().collect::<Vec<_>>(), series, "the indices follow `series`");
    assert!(series.contains(&&"dte".to_string()), "{series:?}");
    let labels =
        |s: &gearuq::jobs::SensitivityResult| s.quantities.as_ref().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(labels(pc), ["rms(dte)", "dynamic_factor"]);
    assert_eq!(labels(col), labels(pc));
    // Measured: dte agrees to 1e-6, rms(dte) to 5e-5, the dynamic factor (a maximum, with kinks) to 2.4e-3.
    let pairs = [
        (&pc.outputs["dte"], &col.outputs["dte"], 1e-5),
        (&pc.quantities.as_ref().unwrap()["rms(dte)"], &col.quantities.as_ref().unwrap()["rms(dte)"], 1e-3),
        (&pc.quantities.as_ref().unwrap()["dynamic_factor"], &col.quantities.as_ref().unwrap()["dynamic_factor"], 1e-2),
    ];
    for (p, c, tolerance) in pairs {
        for i in 0..2 {
            assert!((p.first_order[i] - c.first_order[i]).abs() < tolerance, "pc {p:?} vs collocation {c:?}");
            assert!((p.total[i] - c.total[i]).abs() < tolerance, "pc {p:?} vs collocation {c:?}");
        }
    }
    let mc = &result.solvers[2];
    assert_eq!(mc.runs, 2000, "N (d + 2) runs, the quantities' included");
    assert_eq!(mc.quantities.as_ref().unwrap()["rms(dte)"].draws, 1000);
    let q = &mc.sensitivity.as_ref().unwrap().quantities.as_ref().unwrap()["dynamic_factor"];
    assert_eq!(q.first_order_ci95.as_ref().unwrap().len(), 2);
}

//! Sobol indices of QoIs through the solvers, on test doubles whose QoI is a known function of the germs:
//! u'' = f(x) from rest gives u(t) = f(x) t^2 / 2 exactly (average acceleration is exact for a constant
//! acceleration), so with f > 0 the QoIs `max(x0)` and `rms(x0)` over a window are f(x) times a constant and have
//! the indices of f. f is the Ishigami function (shifted positive), a bilinear polynomial, and one germ's cube.

use gearuq::dynamics::{LinearSystem, Schedule};
use gearuq::uq::qoi::{Output, Qoi, Quantity, Request, Statistic, Wanted, Window};
use gearuq::uq::sensitivity::Indices;
use gearuq::uq::{
    solve_with_indices, Distribution, Method, ParametricSystem, Problem, Smoothness, SolverOutput, Unattended,
};

use crate::numerics::{unit_mass_under, CubicLoad};

/// The Ishigami function (a = 7, b = 0.1) on [-pi, pi]^3.
fn ishigami(x: &[f64]) -> f64 {
    x[0].sin() + 7.0 * x[1].sin().powi(2) + 0.1 * x[2].powi(4) * x[0].sin()
}

/// Its closed-form first-order and total indices.
fn ishigami_indices() -> ([f64; 3], [f64; 3]) {
    let (a, b, pi4) = (7.0_f64, 0.1_f64, std::f64::consts::PI.powi(4));
    let v1 = 0.5 * (1.0 + b * pi4 / 5.0).powi(2);
    let v2 = a * a / 8.0;
    let v13 = b * b * pi4 * pi4 * (1.0 / 18.0 - 1.0 / 50.0);
    let v = v1 + v2 + v13;
    ([v1 / v, v2 / v, 0.0], [(v1 + v13) / v, v2 / v, v13 / v])
}

/// u'' = ishigami(x) + 11 (at least 0.26 on the cube) from rest.
struct IshigamiLoad;

impl ParametricSystem for IshigamiLoad {
    fn dimension(&self) -> usize {
        3
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, v: &[f64]) -> Result<LinearSystem, String> {
        Ok(unit_mass_under(ishigami(v) + 11.0))
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: None, reference: Some(0) }
    }
    fn input_name(&self, i: usize) -> String {
        format!("x{i}")
    }
}

/// u'' = 3 + x0 + 2 x1 + x0 x1 (at least 1 on [-1, 1]^2) from rest: with uniform inputs, Var = 1/3 + 4/3 + 1/9,
/// so S = (3/16, 3/4) and ST = (1/4, 13/16).
struct BilinearLoad;

impl ParametricSystem for BilinearLoad {
    fn dimension(&self) -> usize {
        2
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, v: &[f64]) -> Result<LinearSystem, String> {
        Ok(unit_mass_under(3.0 + v[0] + 2.0 * v[1] + v[0] * v[1]))
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: Some(1), reference: Some(0) }
    }
    fn input_name(&self, i: usize) -> String {
        format!("x{i}")
    }
}

/// `max(x0)` and `rms(x0)` over steps 5 to 10.
fn request() -> Request {
    let qoi = |statistic| Wanted {
        qoi: Qoi {
            quantity: Quantity::Statistic { output: Output::Coordinate(0), statistic },
            window: Window { first: 5, last: 10 },
        },
        thresholds: vec![],
    };
    Request { quantities: vec![qoi(Statistic::Max), qoi(Statistic::Rms)], ..Request::default() }
}

fn quantity_indices(out: &SolverOutput) -> &[Indices] {
    let s = out.sensitivity.as_ref().expect("indices");
    assert_eq!(s.quantities.len(), 2, "{s:?}");
    &s.quantities
}

fn assert_close(idx: &Indices, s: &[f64], st: &[f64], tolerance: f64, what: &str) {
    for i in 0..s.len() {
        assert!((idx.first_order[i] - s[i]).abs() < tolerance, "{what} S{i}: {idx:?} vs {s:?}");
        assert!((idx.total[i] - st[i]).abs() < tolerance, "{what} ST{i}: {idx:?} vs {st:?}");
    }
}

fn assert_within_intervals(idx: &Indices, s: &[f64], st: &[f64], what: &str) {
    let (fc, tc) = (idx.first_order_ci95.as_ref().unwrap(), idx.total_ci95.as_ref().unwrap());
    for i in 0..s.len() {
        assert!(fc[i][0] <= s[i] && s[i] <= fc[i][1], "{what} S{i} = {} not in {:?} ({idx:?})", s[i], fc[i]);
        assert!(tc[i][0] <= st[i] && st[i] <= tc[i][1], "{what} ST{i} = {} not in {:?} ({idx:?})", st[i], tc[i]);
    }
}

#[test]
fn ishigami_qoi_indices_by_collocation_match_the_closed_form_and_mc_holds_them() {
    let schedule = Schedule::constant(0.1, 10);
    let pi = std::f64::consts::PI;
    let inputs = [Distribution::Uniform { low: -pi, high: pi }; 3];
    let problem = Problem { system: &IshigamiLoad, inputs: &inputs, schedule: &schedule, outputs: &[0] };
    let (s, st) = ishigami_indices();
    let out = solve_with_indices(&problem, &Method::Collocation { nodes: 40 }, &request(), &Unattended).unwrap();
    for (k, idx) in quantity_indices(&out).iter().enumerate() {
        assert_close(idx, &s, &st, 1e-6, &format!("collocation QoI {k}"));
    }
    // The series u(t_j) is f t_j^2 / 2 at every step: the same indices, aggregated over the grid.
    assert_close(&out.sensitivity.as_ref().unwrap().series[0], &s, &st, 1e-6, "collocation series");

    let samples = 20_000;
    let out = solve_with_indices(&problem, &Method::MonteCarlo { samples, seed: 4 }, &request(), &Unattended).unwrap();
    assert_eq!(out.runs, samples * 5, "N (d + 2) runs, and no others");
    assert_eq!(out.quantities.len(), 2);
    assert_eq!(out.quantities[0].draws, 2 * samples, "the QoI distributions come from A and B");
    for (k, idx) in quantity_indices(&out).iter().enumerate() {
        assert_within_intervals(idx, &s, &st, &format!("mc QoI {k}"));
    }
}

#[test]
fn a_bilinear_qoi_has_its_exact_indices_by_pc_and_collocation_and_mc_holds_them() {
    let schedule = Schedule::constant(0.1, 10);
    let inputs = [Distribution::Uniform { low: -1.0, high: 1.0 }; 2];
    let problem = Problem { system: &BilinearLoad, inputs: &inputs, schedule: &schedule, outputs: &[0] };
    let (s, st) = ([3.0 / 16.0, 0.75], [0.25, 13.0 / 16.0]);
    for method in [Method::Pc { order: 2 }, Method::Pc { order: 4 }, Method::Collocation { nodes: 3 }] {
        let out = solve_with_indices(&problem, &method, &request(), &Unattended).unwrap();
        for (k, idx) in quantity_indices(&out).iter().enumerate() {
            assert_close(idx, &s, &st, 1e-12, &format!("{method:?} QoI {k}"));
        }
        assert_close(&out.sensitivity.as_ref().unwrap().series[0], &s, &st, 1e-12, &format!("{method:?} series"));
    }
    // Order 1 has no x0 x1 mode: its QoI projection is additive, S = ST, and its variance lacks Var(x0 x1).
    let out = solve_with_indices(&problem, &Method::Pc { order: 1 }, &request(), &Unattended).unwrap();
    let idx = &quantity_indices(&out)[0];
    assert_close(idx, &[0.2, 0.8], &[0.2, 0.8], 1e-12, "pc-1 QoI");

    let out = solve_with_indices(&problem, &Method::MonteCarlo { samples: 20_000, seed: 9 }, &request(), &Unattended)
        .unwrap();
    for (k, idx) in quantity_indices(&out).iter().enumerate() {
        assert_within_intervals(idx, &s, &st, &format!("mc QoI {k}"));
    }
}

#[test]
fn one_germ_qoi_indices_are_one() {
    let schedule = Schedule::constant(0.1, 10);
    let inputs = [Distribution::Beta { alpha: 2.0, beta: 3.0, low: 0.5, high: 1.5 }];
    let problem = Problem { system: &CubicLoad, inputs: &inputs, schedule: &schedule, outputs: &[0] };
    for method in [Method::Pc { order: 3 }, Method::Collocation { nodes: 4 }] {
        let out = solve_with_indices(&problem, &method, &request(), &Unattended).unwrap();
        for idx in quantity_indices(&out) {
            assert_close(idx, &[1.0], &[1.0], 1e-12, &format!("{method:?}"));
            assert!(idx.variance > 0.0, "{idx:?}");
        }
    }
    let out =
        solve_with_indices(&problem, &Method::MonteCarlo { samples: 5_000, seed: 1 }, &request(), &Unattended).unwrap();
    for idx in quantity_indices(&out) {
        assert_within_intervals(idx, &[1.0], &[1.0], "mc");
    }
}

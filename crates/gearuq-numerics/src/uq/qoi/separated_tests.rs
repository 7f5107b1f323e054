//! The `separated` series: its Monte Carlo mean is the share of samples whose deflection `L^T Q` is negative,
//! counted from the samples' own paths; a gear whose teeth never part has it 0 for every solver; its bits do not
//! depend on the thread count.

use super::*;
use crate::dynamics::Schedule;
use crate::model::{schedule, GearModel, MeshContact, Parameter, ParameterSet, TimeGrid};
use crate::uq::monte_carlo::sample_germs;
use crate::uq::{solve_with, Distribution, Method, ParametricSystem, Problem, SolverOutput, Unattended};

const INPUTS: [Distribution; 1] = [Distribution::Normal { mean: 1.0, std: 0.04 }];

fn gear(base: ParameterSet, contact: MeshContact, periods: u32) -> (GearModel, Schedule) {
    let sched = schedule(&base, TimeGrid { mesh_periods: periods, steps_per_period: 50 });
    (GearModel { base, uncertain: vec![Parameter::WheelRadius], contact }, sched)
}

fn separated_only() -> Request {
    Request { outputs: vec![Output::Dte, Output::Separated], ..Request::default() }
}

fn solve(model: &GearModel, sched: &Schedule, method: &Method) -> SolverOutput {
    let problem = Problem { system: model, inputs: &INPUTS, schedule: sched, outputs: &[0] };
    solve_with(&problem, method, &separated_only(), &Unattended).unwrap()
}

#[test]
fn monte_carlo_separated_is_the_share_of_samples_whose_deflection_is_negative() {
    let samples = 60;
    for contact in [MeshContact::Linear, MeshContact::Backlash(1e-4)] {
        let (model, sched) = gear(ParameterSet::guerine2015(), contact, 6);
        let out = solve(&model, &sched, &Method::MonteCarlo { samples, seed: 7 });
        let problem = Problem { system: &model, inputs: &INPUTS, schedule: &sched, outputs: &[0] };
        // Each sample's path, with its own mesh (the backlash integrator for the backlash mesh).
        let mut apart = vec![0_u32; sched.points()];
        for i in 0..samples {
            let values = problem.values_at(&sample_germs(&problem, 7, i));
            let system = model.system_at(&values).unwrap();
            let mesh = model.mesh(&values, &system).unwrap();
            let path = integrate_meshed(&system, Some(&mesh), &sched).unwrap();
            for (j, q) in path.chunks_exact(8).enumerate() {
                apart[j] += u32::from(mesh.deflection(q) < 0.0);
            }
        }
        let series = &out.derived[1];
        let n = samples as f64;
        let mut mixed = 0;
        for (j, &k) in apart.iter().enumerate() {
            let p = k as f64 / n;
            // The n - 1 sample form of a 0/1 variable: n/(n-1) p (1 - p).
            let std = (n / (n - 1.0) * p * (1.0 - p)).sqrt();
            assert!((series.mean[j] - p).abs() < 1e-12, "{contact:?} step {j}: {} vs {p}", series.mean[j]);
            assert!((series.std[j] - std).abs() < 1e-12, "{contact:?} step {j}: std {} vs {std}", series.std[j]);
            mixed += usize::from(k > 0 && k < samples as u32);
        }
        // The 4 % case at 1500 rpm parts its teeth on some samples only at many steps: the test sees both.
        assert!(mixed > 20, "{contact:?}: only {mixed} steps where some samples but not all are apart");
    }
}

#[test]
fn a_gear_whose_teeth_never_part_has_separated_zero_everywhere_for_every_solver() {
    // Ten times the preset's damping keeps every sample's teeth in contact (`contact_tests`).
    let mut base = ParameterSet::guerine2015();
    base.set(Parameter::RayleighAlpha, 500.0);
    base.set(Parameter::RayleighBeta, 5e-5);
    let linear = [
        Method::MonteCarlo { samples: 40, seed: 3 },
        Method::Collocation { nodes: 5 },
        Method::Pc { order: 3 },
        Method::Adaptive { tolerance: 1e-2, max_runs: 2000 },
    ];
    let backlash = &linear[..2];
    for (contact, methods) in [(MeshContact::Linear, &linear[..]), (MeshContact::Backlash(1e-4), backlash)] {
        let (model, sched) = gear(base.clone(), contact, 10);
        for method in methods {
            let out = solve(&model, &sched, method);
            let (dte, separated) = (&out.derived[0], &out.derived[1]);
            assert_eq!(separated.mean.len(), sched.points());
            assert!(separated.mean.iter().chain(&separated.std).all(|&x| x == 0.0), "{contact:?} {method:?}");
            // Not a series of zeros by accident: the response around it moves and varies.
            assert!(dte.std.iter().any(|&s| s > 0.0), "{contact:?} {method:?}");
        }
    }
}

#[test]
fn separated_is_bitwise_the_same_whatever_the_thread_count() {
    let (model, sched) = gear(ParameterSet::guerine2015(), MeshContact::Backlash(1e-4), 6);
    let run = |threads: usize, method: &Method| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let out = pool.install(|| solve(&model, &sched, method));
        out.derived.iter().flat_map(|s| s.mean.iter().chain(&s.std)).map(|x| x.to_bits()).collect::<Vec<u64>>()
    };
    for method in [Method::MonteCarlo { samples: 50, seed: 2 }, Method::Collocation { nodes: 9 }] {
        let one = run(1, &method);
        assert_eq!(one, run(3, &method), "{method:?}");
        assert!(one.iter().any(|&b| f64::from_bits(b) != 0.0));
    }
}

#[test]
fn adaptive_reports_separated_without_letting_it_govern_the_refinement() {
    let (model, sched) = gear(ParameterSet::guerine2015(), MeshContact::Backlash(1e-4), 6);
    let problem = Problem { system: &model, inputs: &INPUTS, schedule: &sched, outputs: &[0] };
    let method = Method::Adaptive { tolerance: 1e-2, max_runs: 2000 };
    let plain = Request { outputs: vec![Output::Dte], ..Request::default() };
    let without = solve_with(&problem, &method, &plain, &Unattended).unwrap();
    let with = solve_with(&problem, &method, &separated_only(), &Unattended).unwrap();
    // The same partition, runs and estimate: an indicator that jumps at every step would otherwise refine on.
    assert_eq!(with.runs, without.runs);
    assert_eq!(with.error_estimate.map(f64::to_bits), without.error_estimate.map(f64::to_bits));
    let bits = |s: &crate::uq::Series| s.mean.iter().chain(&s.std).map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&with.series[0]), bits(&without.series[0]));
    assert_eq!(bits(&with.derived[0]), bits(&without.derived[0]));
    // And the probability it reports agrees with Monte Carlo's share of samples apart, to its sampling error.
    let mc = solve(&model, &sched, &Method::MonteCarlo { samples: 400, seed: 1 });
    let (p, q) = (&with.derived[1].mean, &mc.derived[1].mean);
    assert!(p.iter().all(|x| (-1e-9..=1.0 + 1e-9).contains(x)));
    let steps = p.iter().zip(q).filter(|(a, b)| (*a - *b).abs() > 4.0 * (0.25_f64 / 400.0).sqrt()).count();
    assert!(p.iter().any(|&x| x > 0.05), "the teeth part");
    assert!(steps * 50 < p.len(), "{steps} of {} steps off by more than 4 standard errors", p.len());
}

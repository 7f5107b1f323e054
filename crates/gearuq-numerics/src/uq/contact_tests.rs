//! The backlash mesh through the solvers: the linear model's bits where the teeth never separate, a mesh
//! force that cannot pull where they do, the methods against each other, and the linear-only methods refused.

use crate::dynamics::Schedule;
use crate::model::{schedule, GearModel, MeshContact, Parameter, ParameterSet, TimeGrid};
use crate::uq::qoi::{Output, Qoi, Quantity, Request, Statistic, Wanted, Window};
use crate::uq::{solve_with, Distribution, Method, Problem, SolveError, SolverOutput, Unattended};

const INPUTS: [Distribution; 1] = [Distribution::Normal { mean: 1.0, std: 0.02 }];

fn gear(base: ParameterSet, contact: MeshContact, periods: u32) -> (GearModel, Schedule) {
    let sched = schedule(&base, TimeGrid { mesh_periods: periods, steps_per_period: 100 });
    (GearModel { base, uncertain: vec![Parameter::WheelRadius], contact }, sched)
}

/// `min(mesh_force)`, `rms(dte)`, `dynamic_factor` and `contact_loss` over the last 20 % of `periods`, with the
/// `dte` and `mesh_force` series and the contact check.
fn request(periods: u32) -> Request {
    let window = Window::default_for(periods, 100);
    let qoi = |quantity| Wanted { qoi: Qoi { quantity, window }, thresholds: Vec::new() };
    Request {
        outputs: vec![Output::Dte, Output::MeshForce],
        quantities: vec![
            qoi(Quantity::Statistic { output: Output::MeshForce, statistic: Statistic::Min }),
            qoi(Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms }),
            qoi(Quantity::DynamicFactor),
            qoi(Quantity::ContactLoss),
        ],
        draws: 2000,
        contact_window: Some(window),
        ..Request::default()
    }
}

fn run(model: &GearModel, sched: &Schedule, method: &Method) -> Result<SolverOutput, SolveError> {
    let outputs: Vec<usize> = (0..8).collect();
    let problem = Problem { system: model, inputs: &INPUTS, schedule: sched, outputs: &outputs };
    solve_with(&problem, method, &request(sched.steps as u32 / 100), &Unattended)
}

fn bits(out: &SolverOutput) -> Vec<u64> {
    let series = out.series.iter().chain(&out.derived).flat_map(|s| s.mean.iter().chain(&s.std));
    let quantities = out.quantities.iter().flat_map(|q| [q.mean, q.std]);
    series.copied().chain(quantities).map(f64::to_bits).collect()
}

#[test]
fn a_gear_that_never_separates_gives_the_linear_models_bits_in_mc_and_collocation() {
    // Ten times the preset's damping keeps every sample's teeth in contact.
    let mut base = ParameterSet::guerine2015();
    base.set(Parameter::RayleighAlpha, 500.0);
    base.set(Parameter::RayleighBeta, 5e-5);
    let (linear, sched) = gear(base.clone(), MeshContact::Linear, 10);
    let (backlash, _) = gear(base, MeshContact::Backlash(1e-4), 10);
    for method in [Method::MonteCarlo { samples: 40, seed: 3 }, Method::Collocation { nodes: 5 }] {
        let (a, b) = (run(&linear, &sched, &method).unwrap(), run(&backlash, &sched, &method).unwrap());
        assert_eq!(a.contact_probability, Some(0.0), "{method:?}");
        assert_eq!(bits(&a), bits(&b), "{method:?}");
    }
}

#[test]
fn a_gear_that_never_separates_gives_the_linear_models_bits_in_adaptive_collocation() {
    // The same heavy damping: adaptive runs its nodes through the batch kernel's contact path, which in
    // permanent drive contact is the linear split form step for step.
    let mut base = ParameterSet::guerine2015();
    base.set(Parameter::RayleighAlpha, 500.0);
    base.set(Parameter::RayleighBeta, 5e-5);
    let (linear, sched) = gear(base.clone(), MeshContact::Linear, 10);
    let (backlash, _) = gear(base, MeshContact::Backlash(1e-4), 10);
    let method = Method::Adaptive { tolerance: 1e-3, max_runs: 2000 };
    let (a, b) = (run(&linear, &sched, &method).unwrap(), run(&backlash, &sched, &method).unwrap());
    assert_eq!(a.contact_probability, Some(0.0));
    assert_eq!(a.runs, b.runs);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.error_estimate.map(f64::to_bits), b.error_estimate.map(f64::to_bits));
}

#[test]
fn the_backlash_mesh_never_pulls_and_every_method_sees_the_contact_loss() {
    let base = ParameterSet::guerine2015();
    let (linear, sched) = gear(base.clone(), MeshContact::Linear, 20);
    let (backlash, _) = gear(base, MeshContact::Backlash(1e-4), 20);
    let lin = run(&linear, &sched, &Method::MonteCarlo { samples: 64, seed: 1 }).unwrap();
    // The linear mesh pulls (negative force) where the teeth part, and warns.
    assert!(lin.quantities[0].mean < 0.0, "linear min(mesh_force) {}", lin.quantities[0].mean);
    assert!(lin.warnings.iter().any(|w| w.starts_with("contact loss")), "{:?}", lin.warnings);
    let methods = [
        Method::MonteCarlo { samples: 64, seed: 1 },
        Method::Collocation { nodes: 8 },
        Method::Adaptive { tolerance: 1e-2, max_runs: 3000 },
    ];
    let outs: Vec<SolverOutput> = methods.iter().map(|m| run(&backlash, &sched, m).unwrap()).collect();
    for (m, out) in methods.iter().zip(&outs) {
        let [min_force, rms, factor, lost] = [0, 1, 2, 3].map(|k| &out.quantities[k]);
        // Apart, the force is exactly zero; the back flanks (1e-4 m away) are out of reach here. Monte Carlo's
        // quantile is a sample's; the others' come from interpolants through their nodes' values.
        let least = min_force.quantiles[0].value;
        if matches!(m, Method::MonteCarlo { .. }) {
            assert_eq!(least, 0.0, "min(mesh_force) {:?}", min_force.quantiles);
        } else {
            assert!(least.abs() < 1.0, "{m:?}: min(mesh_force) {:?}", min_force.quantiles);
        }
        assert!(lost.mean > 0.0 && lost.mean < 1.0, "{m:?}: contact_loss {}", lost.mean);
        assert!(out.contact_probability.unwrap() > 0.5, "{m:?}");
        // The backlash mesh represents the separation: no validity warning.
        assert!(!out.warnings.iter().any(|w| w.starts_with("contact loss")), "{m:?}: {:?}", out.warnings);
        assert!(rms.mean > 0.0 && factor.mean > 1.0, "{m:?}");
        let force = &out.derived[1];
        assert!(force.mean.iter().all(|&f| f >= 0.0), "{m:?}: a mean mesh force below zero");
    }
    // Collocation and adaptive agree on the moments of rms(dte); Monte Carlo within its error.
    let (mc, col, ada) = (&outs[0].quantities[1], &outs[1].quantities[1], &outs[2].quantities[1]);
    println!(
        "backlash rms(dte): mc {} +- {}, collocation {} ({}), adaptive {} ({})",
        mc.mean, mc.std, col.mean, col.std, ada.mean, ada.std
    );
    assert!((col.mean - ada.mean).abs() < 1e-2 * ada.mean, "collocation {} vs adaptive {}", col.mean, ada.mean);
    assert!(
        (mc.mean - ada.mean).abs() < 4.0 * ada.std / 8.0 + 1e-3 * ada.mean,
        "mc {} vs adaptive {}",
        mc.mean,
        ada.mean
    );
}

#[test]
fn pc_and_stability_are_refused_for_a_backlash_mesh_naming_the_methods_that_apply() {
    let (backlash, sched) = gear(ParameterSet::guerine2015(), MeshContact::Backlash(1e-4), 2);
    for method in [Method::Pc { order: 2 }, Method::Stability { points: 5, sigmas: 3.0, newmark: false }] {
        match run(&backlash, &sched, &method) {
            Err(SolveError::Invalid(why)) => {
                assert!(why.contains("mc, collocation and adaptive"), "{why}");
            }
            other => panic!("{method:?} on a backlash mesh: {other:?}"),
        }
    }
}

#[test]
fn monte_carlo_runs_a_chunk_in_the_order_of_its_values_and_lists_them_as_drawn() {
    // A chunk runs its samples sorted by their values, so one more sample lands somewhere in the middle of
    // the sorted batch and moves the lanes of those after it. Each sample's QoI values must still come back
    // at its own index: the first 16 of a 17-sample run are the 16-sample run's, bit for bit, and they are
    // not in the order of the radius (the draws are not sorted, so the test sees the order restored).
    let (backlash, sched) = gear(ParameterSet::guerine2015(), MeshContact::Backlash(1e-4), 10);
    let outputs: Vec<usize> = (0..8).collect();
    let problem = Problem { system: &backlash, inputs: &INPUTS, schedule: &sched, outputs: &outputs };
    let values = |samples| {
        let (_, values) =
            crate::uq::monte_carlo::moments_with(&problem, &request(10), samples, 7, &Unattended).unwrap();
        values
    };
    let (sixteen, seventeen) = (values(16), values(17));
    assert_eq!(sixteen.len(), 5, "the four QoIs and the contact check");
    let rms = &seventeen[1];
    assert_eq!(rms.len(), 17);
    assert!(rms.windows(2).any(|w| w[0] > w[1]) && rms.windows(2).any(|w| w[0] < w[1]), "{rms:?}");
    for (a, b) in sixteen.iter().zip(&seventeen) {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a), bits(&b[..16]));
    }
}

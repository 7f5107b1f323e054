//! The nodes through the batch kernel: the reference step loop's results to round-off, the same bits under
//! every instruction set and thread count, and node failures still named node by node.

use super::*;
use crate::dynamics::batch::tests::ISA_CHOICE;
use crate::dynamics::batch::{active_isa, set_isa, Isa};
use crate::dynamics::{LinearSystem, Schedule};
use crate::model::{schedule, GearModel, MeshContact, Parameter, ParameterSet, TimeGrid};
use crate::uq::qoi::{Wanted, Window};
use crate::uq::{ParametricSystem, Smoothness, Unattended};

const PERIODS: u32 = 10;

/// The paper's gear on 10 mesh periods.
fn gear(contact: MeshContact) -> (GearModel, Schedule) {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: PERIODS, steps_per_period: 100 });
    (GearModel { base, uncertain: vec![Parameter::WheelRadius], contact }, sched)
}

/// The derived series, two QoIs and the contact check: every tracked path of a node.
fn tracked() -> Request {
    let window = Window::default_for(PERIODS, 100);
    let qoi = |quantity| Wanted { qoi: Qoi { quantity, window }, thresholds: Vec::new() };
    Request {
        outputs: vec![Output::Dte, Output::MeshForce],
        quantities: vec![
            qoi(Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms }),
            qoi(Quantity::DynamicFactor),
        ],
        draws: 200,
        contact_window: Some(window),
        ..Request::default()
    }
}

const OUTPUTS: [usize; 3] = [0, 1, 5];

/// The adaptive solve to 1e-3 of the wheel radius at 10 % std (2 % for a backlash mesh, whose far nodes at
/// 10 % would be gears the mesh model was not made for).
fn solve_gear(model: &GearModel, sched: &Schedule, request: &Request, integration: Integration) -> SolverOutput {
    let std = if model.contact == MeshContact::Linear { 0.1 } else { 0.02 };
    let inputs = [Distribution::Normal { mean: 1.0, std }];
    let problem = Problem { system: model, inputs: &inputs, schedule: sched, outputs: &OUTPUTS };
    let settings = Settings { tolerance: 1e-3, max_runs: 5000 };
    solve_integrated(&problem, request, settings, &Unattended, integration).unwrap()
}

/// Every number a solve reports, as bits.
fn bits(out: &SolverOutput) -> Vec<u64> {
    let series = out.series.iter().chain(&out.derived).flat_map(|s| s.mean.iter().chain(&s.std));
    let quantities = out.quantities.iter().flat_map(|q| {
        [q.mean, q.std, q.error_estimate.unwrap_or(f64::NAN)].into_iter().chain(q.quantiles.iter().map(|p| p.value))
    });
    let estimate = [out.error_estimate.unwrap_or(f64::NAN), out.contact_probability.unwrap_or(f64::NAN)];
    series.copied().chain(quantities).chain(estimate).map(f64::to_bits).collect()
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn batch_runs_give_the_reference_step_loops_results_to_round_off() {
    let (model, sched) = gear(MeshContact::Linear);
    for request in [Request::default(), tracked()] {
        let batch = solve_gear(&model, &sched, &request, Integration::Batch);
        let alone = solve_gear(&model, &sched, &request, Integration::PerNode);
        // The same partition: round-off does not move a refinement decision here.
        assert_eq!(batch.runs, alone.runs);
        let (Some(crate::uq::Details::Adaptive(a)), Some(crate::uq::Details::Adaptive(b))) =
            (&batch.details, &alone.details)
        else {
            panic!("adaptive details")
        };
        assert_eq!(a.elements.len(), b.elements.len());
        let series = crate::uq::relative_l2(&batch.series, &alone.series);
        let derived = crate::uq::relative_l2(&batch.derived, &alone.derived);
        let estimate = relative(batch.error_estimate.unwrap(), alone.error_estimate.unwrap());
        eprintln!("batch against per node: series {series:.1e}, derived {derived:.1e}, estimate {estimate:.1e}");
        // The estimate sums Gauss-Kronrod differences, each a small difference of two rules' moments: the
        // paths' round-off weighs more there (measured: 1.4e-9 on the tracked request).
        assert!(series < 1e-10 && derived < 1e-10 && estimate < 1e-8, "{series:e} {derived:e} {estimate:e}");
        for (k, (p, q)) in batch.quantities.iter().zip(&alone.quantities).enumerate() {
            let (m, s) = (relative(p.mean, q.mean), relative(p.std, q.std));
            assert!(m < 1e-10 && s < 1e-10, "quantity {k}: mean {m:e}, std {s:e}");
        }
    }
}

#[test]
fn adaptive_gives_the_same_bits_under_every_instruction_set_and_thread_count() {
    let _guard = ISA_CHOICE.lock().unwrap_or_else(|e| e.into_inner());
    let before = active_isa();
    // The linear mesh, and a backlash mesh whose teeth part (the kernel's contact path).
    for contact in [MeshContact::Linear, MeshContact::Backlash(1e-4)] {
        let (model, sched) = gear(contact);
        let run = |isa: Isa, threads: usize| {
            assert_eq!(set_isa(isa), Ok(isa));
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            bits(&pool.install(|| solve_gear(&model, &sched, &tracked(), Integration::Batch)))
        };
        let portable = run(Isa::Portable, 2);
        assert_eq!(run(Isa::Portable, 1), portable, "{contact:?}: one thread");
        // Three threads: the assessment's runs of entries (one per thread) do not divide the entries evenly.
        assert_eq!(run(Isa::Portable, 3), portable, "{contact:?}: three threads");
        for isa in [Isa::Avx512, Isa::Avx2, Isa::Neon] {
            if isa.supported() {
                assert_eq!(run(isa, 2), portable, "{contact:?}: {isa}");
            } else {
                eprintln!("skipped {isa}: this CPU cannot run it");
            }
        }
    }
    set_isa(before).unwrap();
}

/// `u'' + c u' + (2 pi)^2 u = f`, with the damping `c` the input: negative damping grows without bound.
struct Damped;

impl ParametricSystem for Damped {
    fn dimension(&self) -> usize {
        1
    }
    fn dof(&self) -> usize {
        2
    }
    fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String> {
        use nalgebra::{DMatrix, DVector};
        let k = 4.0 * std::f64::consts::PI * std::f64::consts::PI;
        // A second unknown at rest feeds the square-wave load through the two stiffness levels.
        let level = |a: f64| DMatrix::from_row_slice(2, 2, &[k, a, 0.0, 1.0]);
        Ok(LinearSystem {
            mass: DMatrix::identity(2, 2),
            damping: DMatrix::from_diagonal(&DVector::from_vec(vec![values[0], 1.0])),
            stiffness: vec![level(0.01), level(-0.01)],
            load: DVector::from_vec(vec![0.0, 1.0]),
            reference: DVector::from_vec(vec![0.0, 1.0]),
            initial_displacement: DVector::zeros(2),
            initial_velocity: DVector::zeros(2),
        })
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: Some(1), reference: Some(0) }
    }
    fn input_name(&self, _: usize) -> String {
        "damping".into()
    }
}

#[test]
fn diverging_nodes_are_named_one_by_one_on_either_path() {
    let sched = Schedule { dt: 0.01, steps: 10_000, pattern: (0..100).map(|i| u8::from(i >= 50)).collect() };
    // Damping from -0.5 to 1.5: the lowest quarter grows (by up to e^25 over the 100 s).
    let inputs = [Distribution::Uniform { low: -0.5, high: 1.5 }];
    let problem = Problem { system: &Damped, inputs: &inputs, schedule: &sched, outputs: &[0] };
    let settings = Settings { tolerance: 1e-3, max_runs: 300 };
    for integration in [Integration::Batch, Integration::PerNode] {
        let error = solve_integrated(&problem, &Request::default(), settings, &Unattended, integration).unwrap_err();
        let SolveError::Diverged(why) = error else { panic!("{integration:?}: {error:?}") };
        assert!(why.contains("node ") && why.contains("grew past the divergence bound"), "{why}");
        // Only negative damping diverges: the failing nodes' values span part of [-0.5, 0).
        let span = why.split("the failing values span damping in [").nth(1).expect("the span of the failures");
        let (lo, hi) = span.trim_end_matches(']').split_once(", ").unwrap();
        let (lo, hi): (f64, f64) = (lo.parse().unwrap(), hi.parse().unwrap());
        assert!(-0.5 <= lo && lo <= hi && hi < 0.0, "{integration:?}: {why}");
    }
}

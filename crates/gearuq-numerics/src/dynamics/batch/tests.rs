//! The batch kernel against the reference integrator and textbook Newmark, and its two instruction-set paths
//! against each other.

use super::driver::{accumulate_batch_with, avx512_detected, Form};
use super::{StepPlan, Stepper};
use crate::dynamics::{LinearSystem, Schedule};
use crate::model::{gear_system, schedule, Parameter, ParameterSet, TimeGrid};
use nalgebra::DVector;

fn gear(s: f64) -> (LinearSystem, Schedule) {
    let mut p = ParameterSet::guerine2015();
    p.set(Parameter::WheelRadius, s);
    (gear_system(&p).unwrap(), schedule(&p, TimeGrid { mesh_periods: 5, steps_per_period: 100 }))
}

/// Runs one system through the batch kernel in the given form; the first and second power sums.
fn batch_path(system: &LinearSystem, sched: &Schedule, form: Form) -> Vec<f64> {
    let plan = StepPlan::new(sched, 2);
    let stepper = Stepper::<8>::new(system, sched).unwrap();
    let zero = vec![0.0; sched.points() * 8];
    let mut sums = vec![0.0; sched.points() * 32];
    let out = accumulate_batch_with(std::slice::from_ref(&stepper), &[1.0], &plan, &zero, &mut sums, true, form);
    assert!(out.iter().all(Result::is_ok));
    sums
}

/// Asserts that the first and second power sums of one unit-weight system, `sums`, are `path` and its square,
/// to 1e-12 of the path's largest entry.
fn assert_tracks(sums: &[f64], path: &[DVector<f64>]) {
    let scale = path.iter().map(|q| q.amax()).fold(0.0, f64::max);
    for (j, q) in path.iter().enumerate() {
        for i in 0..8 {
            let first_power = sums[j * 32 + i];
            assert!((first_power - q[i]).abs() <= 1e-12 * scale, "point {j} coord {i}");
            assert!((sums[j * 32 + 8 + i] - q[i] * q[i]).abs() <= 1e-12 * scale * scale);
        }
    }
}

#[test]
fn the_gear_has_the_split_form_and_a_dense_system_does_not() {
    let (system, sched) = gear(1.07);
    assert!(Stepper::<8>::new(&system, &sched).unwrap().split.is_some());
    // A coupling between the blocks that no single rank-one term explains: the dense form.
    let mut coupled = system.clone();
    for k in coupled.stiffness.iter_mut() {
        k[(0, 3)] += 1e5;
        k[(3, 0)] += 1e5;
        k[(1, 6)] += 2e4;
        k[(6, 1)] += 2e4;
    }
    assert!(Stepper::<8>::new(&coupled, &sched).unwrap().split.is_none());
}

#[test]
fn dense_batch_stepper_matches_the_reference_integrator() {
    // The dense form applies the reference's own operators: agreement to round-off in the order of sums.
    let (system, sched) = gear(1.07);
    let path = crate::dynamics::integrate(&system, &sched).unwrap();
    let sums = batch_path(&system, &sched, Form::Dense);
    assert_tracks(&sums, &path);
}

#[test]
fn split_batch_stepper_matches_textbook_newmark() {
    // The split form rounds differently from the reference's precomputed `P u` (and less: its increment
    // form never builds `a0 M u`), so it is held to the textbook effective-stiffness scheme of MODEL.md,
    // solved afresh every step, at the bound the dense form meets against the reference. Measured on this
    // case: split vs textbook 3.4e-13, reference vs textbook 1.7e-12 (1.3e-10 and 3.6e-10 over the
    // paper's 100 periods).
    let (system, sched) = gear(1.07);
    assert!(Stepper::<8>::new(&system, &sched).unwrap().split.is_some());
    let path = crate::dynamics::newmark::tests::textbook(&system, &sched);
    let sums = batch_path(&system, &sched, Form::Best);
    assert_tracks(&sums, &path);
}

#[test]
fn vector_and_portable_paths_give_the_same_bits() {
    if !avx512_detected() {
        eprintln!("skipped: this CPU has no AVX-512");
        return;
    }
    let systems: Vec<(LinearSystem, Schedule)> = (0..13).map(|k| gear(0.9 + 0.017 * k as f64)).collect();
    let sched = &systems[0].1;
    let plan = StepPlan::new(sched, 2);
    let steppers: Vec<Stepper<8>> = systems.iter().map(|(s, _)| Stepper::new(s, sched).unwrap()).collect();
    let weights: Vec<f64> = (0..13).map(|k| 1.0 + k as f64 / 7.0).collect();
    let reference: Vec<f64> = (0..sched.points() * 8).map(|e| 1e-7 * (e as f64).sin()).collect();
    let run = |simd: bool, form: Form| {
        let mut sums = vec![0.0; sched.points() * 32];
        let out = accumulate_batch_with(&steppers, &weights, &plan, &reference, &mut sums, simd, form);
        assert!(out.iter().all(Result::is_ok));
        sums.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    for form in [Form::Best, Form::Dense] {
        assert_eq!(run(true, form), run(false, form), "{form:?}");
    }
}

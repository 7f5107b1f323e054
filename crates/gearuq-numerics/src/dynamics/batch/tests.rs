//! The batch kernel against the reference integrator and textbook Newmark, its instruction-set paths against
//! each other, and the choice of instruction set.

use super::driver::{accumulate_batch_with, run_batch, trace_batch_with, Form};
use super::isa::Kernel;
use super::{active_isa, set_isa, Isa, IsaError, Observed, StepPlan, Stepper};
use crate::dynamics::{DynamicsError, LinearSystem, Schedule};
use crate::model::{gear_system, schedule, Parameter, ParameterSet, TimeGrid};
use nalgebra::DVector;

pub(super) fn gear(s: f64) -> (LinearSystem, Schedule) {
    let mut p = ParameterSet::guerine2015();
    p.set(Parameter::WheelRadius, s);
    (gear_system(&p).unwrap(), schedule(&p, TimeGrid { mesh_periods: 5, steps_per_period: 100 }))
}

/// The steppers of `count` gears over wheel radii from 0.9 by `step`, and their schedule.
pub(super) fn gear_steppers(count: usize, step: f64) -> (Vec<Stepper<8>>, Schedule) {
    let systems: Vec<(LinearSystem, Schedule)> = (0..count).map(|k| gear(0.9 + step * k as f64)).collect();
    let sched = systems[0].1.clone();
    (systems.iter().map(|(s, _)| Stepper::new(s, &sched).unwrap()).collect(), sched)
}

/// Runs one system through the batch kernel in the given form; the first and second power sums.
fn batch_path(system: &LinearSystem, sched: &Schedule, form: Form) -> Vec<f64> {
    let plan = StepPlan::new(sched, 2);
    let stepper = Stepper::<8>::new(system, sched).unwrap();
    let zero = vec![0.0; sched.points() * 8];
    let mut sums = vec![0.0; sched.points() * 32];
    let out =
        accumulate_batch_with(std::slice::from_ref(&stepper), &[1.0], &plan, &zero, &mut sums, Kernel::Portable, form);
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
    // form never builds `a0 M u`), so it is held to the textbook effective-stiffness scheme of docs/MODEL.md,
    // solved afresh every step, at the bound the dense form meets against the reference. Measured on this
    // case: split vs textbook 3.4e-13, reference vs textbook 1.7e-12 (1.3e-10 and 3.6e-10 over the
    // paper's 100 periods).
    let (system, sched) = gear(1.07);
    assert!(Stepper::<8>::new(&system, &sched).unwrap().split.is_some());
    let path = crate::dynamics::newmark::tests::textbook(&system, &sched);
    let sums = batch_path(&system, &sched, Form::Best);
    assert_tracks(&sums, &path);
}

/// The power sums' bits of a batch of 61 gears (seven full groups of eight and five lanes of a last one), in
/// both forms, from `kernel` and from the portable kernel's baseline build: asserts they are the same, or says
/// the test skipped if this CPU lacks `missing`.
fn assert_same_bits_as_portable(kernel: Kernel, missing: &str) {
    if !kernel.supported() {
        eprintln!("skipped: this CPU has no {missing}");
        return;
    }
    let count = 61;
    let (steppers, sched) = gear_steppers(count, 0.004);
    let sched = &sched;
    let plan = StepPlan::new(sched, 2);
    let weights: Vec<f64> = (0..count).map(|k| 1.0 + k as f64 / 7.0).collect();
    let reference: Vec<f64> = (0..sched.points() * 8).map(|e| 1e-7 * (e as f64).sin()).collect();
    let run = |kernel: Kernel, form: Form| {
        let mut sums = vec![0.0; sched.points() * 32];
        let out = accumulate_batch_with(&steppers, &weights, &plan, &reference, &mut sums, kernel, form);
        assert!(out.iter().all(Result::is_ok));
        sums.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    for form in [Form::Best, Form::Dense] {
        assert_eq!(run(kernel, form), run(Kernel::Portable, form), "{kernel:?}, {form:?}");
    }
}

#[test]
fn avx512_and_portable_paths_give_the_same_bits() {
    assert_same_bits_as_portable(Kernel::Avx512, "AVX-512");
}

#[test]
fn avx2_and_portable_paths_give_the_same_bits() {
    assert_same_bits_as_portable(Kernel::Avx2, "AVX2/FMA");
}

#[test]
fn neon_and_portable_paths_give_the_same_bits() {
    assert_same_bits_as_portable(Kernel::Neon, "NEON (it is not aarch64)");
}

#[test]
fn the_portable_fma_build_and_the_baseline_build_give_the_same_bits() {
    assert_same_bits_as_portable(Kernel::PortableFma, "FMA (or is not x86-64: the FMA build is x86-64's)");
}

/// Every lane's state at every point of a batch, as bits (`[point][system][coordinate]`), and the outcomes: from
/// the summing path (unit-ish weights, a nonzero reference, sums kept) when `sums`, else from [`trace_batch_with`].
pub(super) fn traced_bits(
    steppers: &[Stepper<8>],
    sched: &Schedule,
    kernel: Kernel,
    form: Form,
    sums: bool,
) -> (Vec<u64>, Vec<Result<(), DynamicsError>>) {
    let count = steppers.len();
    let plan = StepPlan::new(sched, 2);
    let mut bits = vec![u64::MAX; sched.points() * count * 8];
    let mut seen = 0;
    let mut observe = |o: Observed<'_, 8>| {
        for (point, lanes) in o.iter() {
            for l in 0..o.used {
                for (i, row) in lanes.iter().enumerate() {
                    bits[(point * count + o.first + l) * 8 + i] = row[l].to_bits();
                }
            }
            seen += o.used;
        }
    };
    let observer = (0..=sched.steps, &mut observe as &mut dyn FnMut(Observed<'_, 8>));
    let out = if sums {
        let weights: Vec<f64> = (0..count).map(|k| 1.0 + k as f64 / 7.0).collect();
        let reference: Vec<f64> = (0..sched.points() * 8).map(|e| 1e-7 * (e as f64).sin()).collect();
        let mut sums = vec![0.0; sched.points() * 32];
        run_batch(steppers, &weights, &plan, &reference, Some(&mut sums), kernel, form, Some(observer))
    } else {
        trace_batch_with(steppers, &plan, observer, kernel, form)
    };
    assert_eq!(seen, sched.points() * count, "every system seen once at every point");
    (bits, out)
}

/// Asserts that a batch of 61 gears without power sums ([`trace_batch_with`]) passes through the summing
/// path's states bit for bit, in both forms, with `kernel` (and that the states are those of the portable
/// kernel's), or says the test skipped if this CPU lacks `missing`.
fn assert_no_sums_path_keeps_the_states(kernel: Kernel, missing: &str) {
    if !kernel.supported() {
        eprintln!("skipped: this CPU has no {missing}");
        return;
    }
    let count = 61;
    let (steppers, sched) = gear_steppers(count, 0.004);
    let sched = &sched;
    for form in [Form::Best, Form::Dense] {
        let (with_sums, out_sums) = traced_bits(&steppers, sched, kernel, form, true);
        let (without, out) = traced_bits(&steppers, sched, kernel, form, false);
        assert!(out_sums.iter().chain(&out).all(Result::is_ok), "{kernel:?}, {form:?}");
        assert!(with_sums == without, "{kernel:?}, {form:?}: the states differ without the sums");
        // The states move (not a path stuck at its start), and every kernel gives the portable one's.
        assert_ne!(without[..8], without[without.len() - 8..]);
        assert!(without == traced_bits(&steppers, sched, Kernel::Portable, form, false).0, "{kernel:?}, {form:?}");
    }
}

#[test]
fn the_portable_path_without_sums_keeps_the_states() {
    assert_no_sums_path_keeps_the_states(Kernel::Portable, "(the portable kernel runs everywhere)");
}

#[test]
fn the_portable_fma_path_without_sums_keeps_the_states() {
    assert_no_sums_path_keeps_the_states(Kernel::PortableFma, "FMA (or is not x86-64)");
}

#[test]
fn the_avx512_path_without_sums_keeps_the_states() {
    assert_no_sums_path_keeps_the_states(Kernel::Avx512, "AVX-512");
}

#[test]
fn the_avx2_path_without_sums_keeps_the_states() {
    assert_no_sums_path_keeps_the_states(Kernel::Avx2, "AVX2/FMA");
}

#[test]
fn the_neon_path_without_sums_keeps_the_states() {
    assert_no_sums_path_keeps_the_states(Kernel::Neon, "NEON (it is not aarch64)");
}

#[test]
fn lanes_to_rows_transposes_under_every_instruction_set() {
    let _guard = ISA_CHOICE.lock().unwrap_or_else(|e| e.into_inner());
    // Distinct values, NaN and signed zeros among them: the moves keep every bit.
    let mut lanes: [[f64; 8]; 8] = std::array::from_fn(|i| std::array::from_fn(|l| (10 * i + l) as f64 + 0.25));
    (lanes[2][5], lanes[7][0], lanes[0][3]) = (f64::NAN, -0.0, f64::NEG_INFINITY);
    let want: [[u64; 8]; 8] = std::array::from_fn(|l| std::array::from_fn(|i| lanes[i][l].to_bits()));
    let mut plain = [[0.0; 8]; 8];
    super::transpose::portable(&lanes, &mut plain);
    assert_eq!(plain.map(|r| r.map(f64::to_bits)), want);
    let before = active_isa();
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
        if !isa.supported() {
            eprintln!("skipped {isa}: this CPU cannot run it");
            continue;
        }
        set_isa(isa).unwrap();
        let mut rows = [[1.0; 8]; 8];
        super::lanes_to_rows(&lanes, &mut rows);
        assert_eq!(rows.map(|r| r.map(f64::to_bits)), want, "{isa}");
        // A part-filled group: its lanes' rows only, the rest of the buffer untouched.
        let mut rows = [[1.0; 8]; 9];
        super::lanes_to_rows(&lanes, &mut rows[..5]);
        assert_eq!(rows[..5].iter().map(|r| r.map(f64::to_bits)).collect::<Vec<_>>(), want[..5], "{isa}");
        assert!(rows[5..].iter().flatten().all(|&x| x == 1.0), "{isa}");
    }
    set_isa(before).unwrap();
}

/// Serialises the tests that change the process-wide instruction set (the others only read it, and every
/// choice gives them the same bits).
pub(crate) static ISA_CHOICE: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn monte_carlo_gives_the_same_bits_under_every_instruction_set() {
    use crate::model::{GearModel, Parameter};
    use crate::uq::{solve, Distribution, Method, Problem, Unattended};
    let _guard = ISA_CHOICE.lock().unwrap_or_else(|e| e.into_inner());
    let (_, sched) = gear(1.0);
    let model = GearModel::linear(ParameterSet::guerine2015(), vec![Parameter::WheelRadius]);
    let inputs = [Distribution::Normal { mean: 1.0, std: 0.1 }];
    let outputs = [0, 1, 5];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
    // One full chunk of 256 and a last one of 44: five groups and four lanes.
    let method = Method::MonteCarlo { samples: 300, seed: 7 };
    let before = active_isa();
    let bits = |isa: Isa| {
        assert_eq!(set_isa(isa), Ok(isa));
        let out = solve(&problem, &method, &Unattended).unwrap();
        let series = out.series.iter().flat_map(|s| s.mean.iter().chain(&s.std));
        series.map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    let portable = bits(Isa::Portable);
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Neon] {
        if isa.supported() {
            assert_eq!(bits(isa), portable, "{isa}");
        } else {
            eprintln!("skipped {isa}: this CPU cannot run it");
        }
    }
    set_isa(before).unwrap();
}

#[test]
fn gearuq_simd_values_parse_and_resolve() {
    assert_eq!(Isa::from_env_value("auto"), Ok(Isa::Auto));
    assert_eq!(Isa::from_env_value(" AVX2 "), Ok(Isa::Avx2));
    assert_eq!(Isa::from_env_value("avx512"), Ok(Isa::Avx512));
    assert_eq!(Isa::from_env_value("portable"), Ok(Isa::Portable));
    assert_eq!(Isa::from_env_value(""), Ok(Isa::Auto));
    let unknown = Isa::from_env_value("sse2").unwrap_err();
    assert_eq!(unknown, IsaError::Unknown("sse2".into()));
    assert!(unknown.to_string().contains("auto, avx512, avx2, neon, portable"), "{unknown}");
    assert_eq!(Isa::from_env_value("neon"), Ok(Isa::Neon));
    assert_eq!(Isa::Auto.resolve(), Ok(Isa::best()));
    assert_eq!(Isa::Portable.resolve(), Ok(Isa::Portable));
    assert_ne!(Isa::best(), Isa::Auto);
    assert_eq!(Isa::Neon.supported(), cfg!(target_arch = "aarch64"));
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Neon] {
        assert_eq!(isa.resolve().is_ok(), isa.supported());
    }
    assert!(IsaError::Unsupported(Isa::Avx512).to_string().contains("AVX-512F"));
    assert_ne!(active_isa(), Isa::Auto);
}

#[test]
fn the_split_step_equals_the_dense_step_on_the_gear() {
    // The check that replaced the comparison with the dense operators passes the gear's split, and that split
    // is still the dense step to 1e-10 of each operator's largest entry (the dense ones built on demand).
    for radius in [0.8, 1.0, 1.07, 1.3] {
        let (system, sched) = gear(radius);
        let stepper = Stepper::<8>::new(&system, &sched).unwrap();
        let split = stepper.split.as_ref().expect("the gear has the split form");
        let dense = stepper.dense().unwrap();
        assert!(split.agrees_with(&dense.transition, &dense.velocity_gain, &dense.forcing, 1e-10), "radius {radius}");
    }
}

#[test]
fn a_split_that_does_not_solve_the_system_falls_back_to_the_dense_form() {
    let (system, sched) = gear(1.07);
    let candidate = super::split::candidate::<8>(&system, sched.dt).expect("the gear has the split form");
    assert!(super::split::verified(candidate.clone(), &system, sched.dt).is_some());
    // One coefficient of each kind off by 1e-7 of the largest of its kind (for the blocks' partner entries, of
    // the largest block entry): each is caught.
    fn largest(x: &[f64]) -> f64 {
        x.iter().fold(0.0_f64, |m, y| m.max(y.abs()))
    }
    fn nudge(x: &mut [f64], i: usize) {
        x[i] += 1e-7 * largest(x);
    }
    let perturbations: [fn(&mut super::split::Fused<8>); 7] = [
        |f| nudge(&mut f.position_diag, 2),
        |f| f.position_pair[5] += 1e-7 * largest(&f.position_diag).max(largest(&f.position_pair)),
        |f| f.velocity_pair[3] += 1e-7 * largest(&f.velocity_diag).max(largest(&f.velocity_pair)),
        |f| nudge(&mut f.mesh[1], 6),
        |f| nudge(&mut f.correction[1], 4),
        |f| nudge(&mut f.shift[2], 0),
        |f| nudge(&mut f.position_dot[3], 7),
    ];
    for (k, perturb) in perturbations.iter().enumerate() {
        let mut wrong = candidate.clone();
        perturb(&mut wrong);
        assert!(super::split::verified(wrong.clone(), &system, sched.dt).is_none(), "perturbation {k} passed");
        // Given that split, the stepper keeps the dense form, which is the reference integrator's step.
        let stepper = Stepper::<8>::checked(&system, &sched).unwrap().linear(&system, sched.dt, Some(wrong)).unwrap();
        assert!(stepper.split.is_none() && stepper.deferred.is_none(), "perturbation {k}");
        if k == 0 {
            let plan = StepPlan::new(&sched, 2);
            let zero = vec![0.0; sched.points() * 8];
            let mut sums = vec![0.0; sched.points() * 32];
            let out = accumulate_batch_with(&[stepper], &[1.0], &plan, &zero, &mut sums, Kernel::Portable, Form::Best);
            assert!(out.iter().all(Result::is_ok));
            assert_tracks(&sums, &crate::dynamics::integrate(&system, &sched).unwrap());
        }
    }
}

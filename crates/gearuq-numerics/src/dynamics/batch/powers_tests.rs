//! The power sums added a bunch of groups at a time ([`super::powers`]) against the kernels' own, group by
//! group: the same bits, and an observer sees the same calls.

use super::driver::{run_batch_bunched, Form, Observed};
use super::isa::Kernel;
use super::tests::gear_steppers;
use super::{StepPlan, Stepper};
use crate::dynamics::Schedule;

/// What an observer was handed, call by call: the group's first system, its lanes, the first point, and
/// every state's bits.
type Calls = Vec<(usize, usize, usize, Vec<u64>)>;

/// The bits of the power sums (and, with `observe`, the observer's calls) of a batch run with its sums
/// added `bunch` groups at a time (1: by the kernels), the sums starting at `start`.
#[allow(clippy::too_many_arguments)]
fn run(
    steppers: &[Stepper<8>],
    weights: &[f64],
    sched: &Schedule,
    reference: &[f64],
    start: f64,
    kernel: Kernel,
    form: Form,
    bunch: usize,
    observe: bool,
) -> (Vec<u64>, Calls) {
    let plan = StepPlan::new(sched, 2);
    let mut sums = vec![start; sched.points() * 32];
    let mut calls = Calls::new();
    let mut record = |o: Observed<'_, 8>| {
        let bits =
            o.iter().flat_map(|(_, lanes)| lanes.iter().flat_map(|row| row[..o.used].iter().map(|x| x.to_bits())));
        calls.push((o.first, o.used, o.start, bits.collect()));
    };
    // Part of the grid only: tiles with and without a wanted point, one tile wanted in part.
    let observer = (90..=203, &mut record as &mut dyn FnMut(Observed<'_, 8>));
    let observer = observe.then_some(observer);
    let out = run_batch_bunched(steppers, weights, &plan, reference, Some(&mut sums), kernel, form, observer, bunch);
    assert!(out.iter().all(Result::is_ok), "{kernel:?}, {form:?}, bunch {bunch}");
    (sums.iter().map(|x| x.to_bits()).collect(), calls)
}

/// Asserts that a batch of 21 gears (two full groups and five lanes of a third) with distinct weights gives the
/// same power sums and observer calls in bunches of 2, 3 and 4 groups as group by group, in both forms, with
/// `kernel`; and so does a batch of zero weights whose every deviation is negative into sums that start at
/// -0.0 (every contribution a signed zero: the first bunch of a tile must add to +0.0, not start from its
/// first contribution). Says the test skipped if this CPU lacks `missing`.
fn assert_bunches_give_the_group_by_group_bits(kernel: Kernel, missing: &str) {
    if !kernel.supported() {
        eprintln!("skipped: this CPU has no {missing}");
        return;
    }
    let count = 21;
    let (steppers, sched) = gear_steppers(count, 0.01);
    let sched = &sched;
    let weights: Vec<f64> = (0..count).map(|k| (1.0 + k as f64 / 3.0) * if k % 4 == 1 { -1.0 } else { 1.0 }).collect();
    let reference: Vec<f64> = (0..sched.points() * 8).map(|e| 1e-7 * (e as f64).sin()).collect();
    let above: Vec<f64> = vec![1.0; sched.points() * 8];
    let zero = vec![0.0; count];
    for form in [Form::Best, Form::Dense] {
        for observe in [false, true] {
            let one = run(&steppers, &weights, sched, &reference, 0.0, kernel, form, 1, observe);
            let zeros = run(&steppers, &zero, sched, &above, -0.0, kernel, form, 1, observe);
            // Not vacuous: the sums vary, the observer saw every system at its wanted points (114 of them).
            assert!(one.0.iter().filter(|&&b| b != 0).count() > sched.points() * 30, "{kernel:?}, {form:?}");
            assert_eq!(one.1.iter().map(|c| c.3.len()).sum::<usize>(), if observe { 114 * count * 8 } else { 0 });
            for bunch in [2, 3, 4] {
                let label = format!("{kernel:?}, {form:?}, bunch {bunch}, observed {observe}");
                assert!(
                    run(&steppers, &weights, sched, &reference, 0.0, kernel, form, bunch, observe) == one,
                    "{label}"
                );
                assert!(run(&steppers, &zero, sched, &above, -0.0, kernel, form, bunch, observe) == zeros, "{label}");
            }
        }
    }
}

#[test]
fn bunched_portable_sums_give_the_group_by_group_bits() {
    assert_bunches_give_the_group_by_group_bits(Kernel::Portable, "(the portable kernel runs everywhere)");
}

#[test]
fn bunched_portable_fma_sums_give_the_group_by_group_bits() {
    assert_bunches_give_the_group_by_group_bits(Kernel::PortableFma, "FMA (or is not x86-64)");
}

#[test]
fn bunched_avx512_sums_give_the_group_by_group_bits() {
    assert_bunches_give_the_group_by_group_bits(Kernel::Avx512, "AVX-512");
}

#[test]
fn bunched_avx2_sums_give_the_group_by_group_bits() {
    assert_bunches_give_the_group_by_group_bits(Kernel::Avx2, "AVX2/FMA");
}

#[test]
fn bunched_neon_sums_give_the_group_by_group_bits() {
    assert_bunches_give_the_group_by_group_bits(Kernel::Neon, "NEON (it is not aarch64)");
}

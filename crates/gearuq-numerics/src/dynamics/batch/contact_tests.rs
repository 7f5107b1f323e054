//! The batch kernel with a backlash mesh: against closed forms (a one-sided spring), the reference backlash
//! integrator, the linear kernel where the teeth never separate, and across instruction sets.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};

use super::driver::{accumulate_batch_with, run_batch_bunched, Form};
use super::isa::Kernel;
use super::{StepPlan, Stepper};
use crate::dynamics::backlash::tests::period_of;
use crate::dynamics::{integrate_backlash, BacklashSystem, Contact, DynamicsError, LinearSystem, Schedule};
use crate::model::{gear_mesh, gear_system, schedule, Parameter, ParameterSet, TimeGrid};

/// Runs `steppers` (unit weights, zero reference) through the batch kernel; the power sums' bits and outcomes.
fn run(steppers: &[Stepper<8>], sched: &Schedule, kernel: Kernel) -> (Vec<f64>, Vec<Result<(), DynamicsError>>) {
    let plan = StepPlan::new(sched, 2);
    let weights: Vec<f64> = (0..steppers.len()).map(|k| 1.0 + k as f64 / 7.0).collect();
    let zero = vec![0.0; sched.points() * 8];
    let mut sums = vec![0.0; sched.points() * 32];
    let out = accumulate_batch_with(steppers, &weights, &plan, &zero, &mut sums, kernel, Form::Best);
    (sums, out)
}

/// Coordinate i of the path of the first (unit-weight) system of a batch run, from its first power sums.
fn path(sums: &[f64], i: usize) -> Vec<f64> {
    sums.chunks(32).map(|p| p[i]).collect()
}

/// Two unit masses on grounded springs `ks` (coordinates 0 and 2; the other six sit still on their own
/// springs) joined by a one-sided spring `k` along `L = e0 - e2`, with a clearance out of reach. Started
/// antisymmetric (`q0 = -q2 = 1/2`), `r = q0 - q2` swings as a bilinear oscillator: `w_d^2 = ks + 2k` while
/// `r >= 0`, `w_a^2 = ks` while apart, free period `pi/w_d + pi/w_a`. A second, unused stiffness level gives
/// the batch its split form (the schedule stays on level 0).
fn two_mass(ks: f64, k: f64) -> BacklashSystem {
    let structural = DMatrix::from_diagonal(&DVector::from_vec(vec![ks, 3.0, ks, 5.0, 7.0, 11.0, 13.0, 17.0]));
    let mut line = DVector::zeros(8);
    (line[0], line[2]) = (1.0, -1.0);
    let mut initial = DVector::zeros(8);
    (initial[0], initial[2]) = (0.5, -0.5);
    let linear = LinearSystem {
        mass: DMatrix::identity(8, 8),
        damping: DMatrix::zeros(8, 8),
        stiffness: vec![
            BacklashSystem::with_mesh(&structural, &line, k),
            BacklashSystem::with_mesh(&structural, &line, 0.5 * k),
        ],
        load: DVector::zeros(8),
        reference: DVector::zeros(8),
        initial_displacement: initial,
        initial_velocity: DVector::zeros(8),
    };
    BacklashSystem::from_linear(linear, line, vec![k, 0.5 * k], 1e3).unwrap()
}

#[test]
fn bilinear_oscillator_in_the_batch_reaches_its_period_and_energy_at_second_order() {
    let (wa, wd) = (2.0 * PI, 2.0 * PI * 1.7);
    let (ks, k) = (wa * wa, (wd * wd - wa * wa) / 2.0);
    let exact = PI / wd + PI / wa;
    let system = two_mass(ks, k);
    // Steps per period not whole, so contact changes fall at every phase within a step.
    let base = 100.0 + (5.0_f64.sqrt() - 1.0) / 2.0;
    let measure = |per_period: f64| {
        let dt = exact / per_period;
        let sched = Schedule::constant(dt, (40.0 * per_period) as usize);
        let stepper = Stepper::<8>::with_backlash(&system, &sched).unwrap();
        let (sums, out) = run(std::slice::from_ref(&stepper), &sched, Kernel::Portable);
        assert!(out[0].is_ok(), "{out:?}");
        let (q0, q2) = (path(&sums, 0), path(&sums, 2));
        let r: Vec<f64> = q0.iter().zip(&q2).map(|(a, b)| a - b).collect();
        // The energy, with v from the trapezoidal rule as the scheme forms it.
        let (mut v0, mut v2) = (0.0, 0.0);
        let mut energy = Vec::with_capacity(r.len());
        for j in 0..r.len() {
            if j > 0 {
                v0 = 2.0 / dt * (q0[j] - q0[j - 1]) - v0;
                v2 = 2.0 / dt * (q2[j] - q2[j - 1]) - v2;
            }
            let h = r[j].max(0.0);
            energy.push(0.5 * (v0 * v0 + v2 * v2) + 0.5 * ks * (q0[j] * q0[j] + q2[j] * q2[j]) + 0.5 * k * h * h);
        }
        let mut jump = 0.0_f64;
        for j in 0..r.len() - 1 {
            let change = (energy[j + 1] - energy[j]).abs() / energy[0];
            if (r[j] >= 0.0) == (r[j + 1] >= 0.0) {
                // Round-off of the path and of v rebuilt from it: far below a change of state's jump.
                assert!(change < 1e-10, "step {j}: energy moved by {change:e} within one state");
            } else {
                jump = jump.max(change);
            }
        }
        ((period_of(&r, dt) - exact).abs() / exact, jump)
    };
    let runs: Vec<(f64, f64)> = (0..3).map(|m| measure(base * f64::from(1 << m))).collect();
    println!("batch bilinear (period error, energy jump at a change): {runs:?}");
    assert!(runs[0].0 < 1e-3, "{runs:?}");
    for m in 0..2 {
        let (period, jump) = (runs[m].0 / runs[m + 1].0, runs[m].1 / runs[m + 1].1);
        assert!((period - 4.0).abs() < 0.6 && (jump - 4.0).abs() < 0.6, "ratios {period} {jump}");
    }
}

fn gear(p: &ParameterSet, periods: u32) -> (BacklashSystem, Schedule) {
    gear_with_backlash(p, periods, 1e-4)
}

fn gear_with_backlash(p: &ParameterSet, periods: u32, backlash: f64) -> (BacklashSystem, Schedule) {
    let linear = gear_system(p).unwrap();
    let mesh = gear_mesh(p, &linear);
    let system = BacklashSystem::from_linear(linear, DVector::from_vec(mesh.line), mesh.stiffness, backlash).unwrap();
    (system, schedule(p, TimeGrid { mesh_periods: periods, steps_per_period: 100 }))
}

/// `count` gears of `periods` mesh periods over a range of wheel radii from 0.85 by `step`, and their schedule.
fn radius_range(count: usize, step: f64, periods: u32) -> (Vec<BacklashSystem>, Schedule) {
    let systems = (0..count)
        .map(|k| {
            let mut p = ParameterSet::guerine2015();
            p.set(Parameter::WheelRadius, 0.85 + step * k as f64);
            gear(&p, periods).0
        })
        .collect();
    (systems, gear(&ParameterSet::guerine2015(), periods).1)
}

/// The vector and FMA kernels, each with what a CPU that cannot run it lacks.
const OTHER_KERNELS: [(Kernel, &str); 4] = [
    (Kernel::Avx512, "AVX-512F"),
    (Kernel::Avx2, "AVX2/FMA"),
    (Kernel::Neon, "NEON (it is not aarch64)"),
    (Kernel::PortableFma, "FMA (or is not x86-64)"),
];

/// Runs `steppers` under every kernel this CPU has and asserts each gives the portable kernel's bits and
/// outcomes (saying which it skipped); returns the portable run.
fn assert_same_bits_under_every_kernel(
    steppers: &[Stepper<8>],
    sched: &Schedule,
) -> (Vec<f64>, Vec<Result<(), DynamicsError>>) {
    let portable = run(steppers, sched, Kernel::Portable);
    let bits = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (kernel, missing) in OTHER_KERNELS {
        if !kernel.supported() {
            eprintln!("skipped {kernel:?}: this CPU has no {missing}");
            continue;
        }
        let other = run(steppers, sched, kernel);
        assert_eq!(bits(&other.0), bits(&portable.0), "{kernel:?}");
        assert_eq!(format!("{:?}", other.1), format!("{:?}", portable.1), "{kernel:?}");
    }
    portable
}

/// The steps at which the reference backlash integrator's run of `system` changes contact state, and the
/// states it visits.
fn contact_changes(system: &BacklashSystem, sched: &Schedule) -> (Vec<usize>, Vec<Contact>) {
    let mesh = integrate_backlash(system, sched).unwrap().mesh;
    let changes = (1..mesh.len()).filter(|&j| mesh[j].contact != mesh[j - 1].contact).collect();
    let mut seen: Vec<Contact> = mesh.iter().map(|m| m.contact).collect();
    seen.sort_by_key(|c| c.index());
    seen.dedup();
    (changes, seen)
}

#[test]
fn gear_that_separates_follows_the_reference_backlash_integrator() {
    let p = ParameterSet::guerine2015();
    let (system, sched) = gear(&p, 20);
    let reference = integrate_backlash(&system, &sched).unwrap();
    let changes = reference.mesh.windows(2).filter(|w| w[0].contact != w[1].contact).count();
    assert!(changes >= 4, "the preset gear should lose and regain contact ({changes} changes)");
    let stepper = Stepper::<8>::with_backlash(&system, &sched).unwrap();
    let (sums, out) = run(std::slice::from_ref(&stepper), &sched, Kernel::Portable);
    assert!(out[0].is_ok());
    let scale = reference.displacement.iter().map(|q| q.amax()).fold(0.0, f64::max);
    let mut worst = 0.0_f64;
    for i in 0..8 {
        for (x, q) in path(&sums, i).iter().zip(&reference.displacement) {
            worst = worst.max((x - q[i]).abs() / scale);
        }
    }
    // The split form rounds differently from the reference's dense operators: agreement to round-off, and
    // no step classified differently (that would show as a difference of the deflection's own size).
    println!("batch vs reference backlash integrator: {changes} contact changes, largest difference {worst:.2e}");
    assert!(worst < 1e-9, "{worst:e}");
    // The batch's states are those of its own deflections: apart wherever delta < 0, and only there.
    let line = &system.line;
    let deflection = |j: usize| (0..8).map(|i| line[i] * path(&sums, i)[j]).sum::<f64>() + system.static_deflection();
    let apart = (0..sched.points()).filter(|&j| deflection(j) < 0.0).count();
    let apart_reference = reference.mesh.iter().filter(|m| m.contact == Contact::Apart).count();
    assert_eq!(apart, apart_reference);
}

#[test]
fn gear_that_never_separates_gives_the_linear_kernels_bits() {
    let mut p = ParameterSet::guerine2015();
    p.set(Parameter::RayleighAlpha, 500.0);
    p.set(Parameter::RayleighBeta, 5e-5);
    let (system, sched) = gear(&p, 20);
    assert!(integrate_backlash(&system, &sched).unwrap().mesh.iter().all(|m| m.contact == Contact::Drive));
    for kernel in [Kernel::Portable, Kernel::Avx512, Kernel::Avx2, Kernel::Neon, Kernel::PortableFma] {
        if !kernel.supported() {
            eprintln!("skipped {kernel:?}: this CPU cannot run it");
            continue;
        }
        let backlash = run(&[Stepper::<8>::with_backlash(&system, &sched).unwrap()], &sched, kernel);
        let linear = run(&[Stepper::<8>::new(&system.linear, &sched).unwrap()], &sched, kernel);
        let bits = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&backlash.0), bits(&linear.0), "{kernel:?}");
    }
}

#[test]
fn a_contact_split_with_a_wrong_row_of_a_shared_level_is_refused() {
    // Drive and back contact share their displacement rows, so the check works out the displacement residual
    // of a back-contact pair only where its rows differ from the drive pair's: a wrong row there must still
    // be caught (and the load rows, which differ, are each checked).
    let (system, sched) = gear(&ParameterSet::guerine2015(), 1);
    let dt = sched.dt;
    let candidate = super::split::contact_candidate::<8>(&system, dt).expect("the gear has the split form");
    let states = candidate.correction.len();
    assert_eq!(states, 3 * system.linear.stiffness.len());
    assert!(super::split::verified_with_contact(candidate.clone(), &system, dt).is_some());
    // Level 3 l + s: s = 0 drive, 2 back. Pairs from * states + to.
    let (drive1, back0, back1) = (3, 2, 5);
    fn nudge(x: &mut [f64], i: usize) {
        x[i] += 1e-7 * x.iter().fold(0.0_f64, |m, y| m.max(y.abs()));
    }
    let perturbations: [&dyn Fn(&mut super::split::Fused<8>); 5] = [
        &|f| nudge(&mut f.mesh[back0 * states], 6),
        &|f| nudge(&mut f.position_dot[back0 * states + back1], 3),
        &|f| nudge(&mut f.mesh[drive1 * states + back1], 1),
        &|f| nudge(&mut f.correction[back1], 4),
        &|f| nudge(&mut f.shift[back1 * states + back0], 0),
    ];
    for (k, perturb) in perturbations.iter().enumerate() {
        let mut wrong = candidate.clone();
        perturb(&mut wrong);
        assert!(super::split::verified_with_contact(wrong, &system, dt).is_none(), "perturbation {k} passed");
    }
}

#[test]
fn backlash_batches_give_the_same_bits_under_every_instruction_set() {
    // 21 gears over a radius range (two full groups and five lanes of a third), some separating more than
    // others, so the lanes of a group change state on different steps: the vector kernels' steps whose lanes
    // are in different states (their rows blended from several level pairs) and their re-solves.
    let (systems, sched) = radius_range(21, 0.015, 10);
    let changes: Vec<Vec<usize>> = systems.iter().map(|s| contact_changes(s, &sched).0).collect();
    let separating = changes[..8].iter().filter(|c| !c.is_empty()).count();
    assert!(separating >= 2 && changes[..8].iter().any(|c| c != &changes[0]), "{changes:?}");
    let steppers: Vec<Stepper<8>> = systems.iter().map(|s| Stepper::<8>::with_backlash(s, &sched).unwrap()).collect();
    let portable = assert_same_bits_under_every_kernel(&steppers, &sched);
    assert!(portable.1.iter().all(Result::is_ok));
}

#[test]
fn backlash_batches_on_the_back_flanks_give_the_same_bits_under_every_instruction_set() {
    // Clearances from so small that the teeth cross them and strike the back flanks to the preset's, which
    // they never cross, different in each lane of a group (two groups of eight and one lane of a third), so
    // a group holds all three states at once.
    let p = ParameterSet::guerine2015();
    let backlash = |k: usize| 2e-7 * 3.0_f64.powi((k % 8) as i32);
    let systems: Vec<BacklashSystem> = (0..17).map(|k| gear_with_backlash(&p, 10, backlash(k)).0).collect();
    let (_, sched) = gear(&p, 10);
    let seen: Vec<Vec<Contact>> = systems.iter().map(|s| contact_changes(s, &sched).1).collect();
    println!("contact states visited, lane by lane: {seen:?}");
    assert!(seen[..8].iter().any(|s| s.contains(&Contact::Back)), "{seen:?}");
    assert!(seen[..8].iter().any(|s| !s.contains(&Contact::Back)), "{seen:?}");
    let steppers: Vec<Stepper<8>> = systems.iter().map(|s| Stepper::<8>::with_backlash(s, &sched).unwrap()).collect();
    let portable = assert_same_bits_under_every_kernel(&steppers, &sched);
    assert!(portable.1.iter().all(Result::is_ok), "{:?}", portable.1);
}

#[test]
fn a_lane_whose_contact_cannot_settle_fails_alone_under_every_instruction_set() {
    // The one-sided spring of `two_mass` with a negative grounded stiffness: Khat is negative definite apart
    // and positive in drive, so at the first step whose drive solve lands below delta = 0 the solves alternate
    // drive, apart, drive... (as the reference integrator's own test of it). Such lanes alternate with lanes
    // of a stiff, settled spring in one group: each fails at its step, the others run on.
    let dt = 0.01;
    let a0 = crate::dynamics::NewmarkConstants::new(dt).a0;
    let sched = Schedule::constant(dt, 100);
    let flipping = two_mass(-2.0 * a0, 1.25 * a0);
    let settled = two_mass(4.0, 1.0);
    let expected = match integrate_backlash(&flipping, &sched) {
        Err(DynamicsError::ContactUnsettled { step, solves }) => (step, solves),
        other => panic!("the reference integrator should fail to settle, got {other:?}"),
    };
    let systems: Vec<&BacklashSystem> = (0..11).map(|k| if k % 3 == 1 { &flipping } else { &settled }).collect();
    let steppers: Vec<Stepper<8>> = systems.iter().map(|s| Stepper::<8>::with_backlash(s, &sched).unwrap()).collect();
    let portable = assert_same_bits_under_every_kernel(&steppers, &sched);
    for (k, outcome) in portable.1.iter().enumerate() {
        match outcome {
            Err(DynamicsError::ContactUnsettled { step, solves }) if k % 3 == 1 => {
                assert_eq!((*step, *solves), expected, "lane {k}");
            }
            Ok(()) if k % 3 != 1 => {}
            other => panic!("lane {k}: {other:?}"),
        }
    }
}

#[test]
fn backlash_batches_without_sums_keep_the_states_under_every_instruction_set() {
    // A backlash batch run for its states alone skips its kernels' sums: the states and outcomes are those of
    // the summing path, lane for lane, whatever the kernel.
    use super::tests::traced_bits;
    let (systems, sched) = radius_range(11, 0.03, 4);
    let steppers: Vec<Stepper<8>> = systems.iter().map(|s| Stepper::<8>::with_backlash(s, &sched).unwrap()).collect();
    let portable = traced_bits(&steppers, &sched, Kernel::Portable, Form::Best, true);
    assert!(portable.1.iter().all(Result::is_ok));
    for (kernel, missing) in [(Kernel::Portable, "")].into_iter().chain(OTHER_KERNELS) {
        if !kernel.supported() {
            eprintln!("skipped {kernel:?}: this CPU has no {missing}");
            continue;
        }
        let (bits, out) = traced_bits(&steppers, &sched, kernel, Form::Best, false);
        assert!(bits == portable.0, "{kernel:?}: the states differ without the sums");
        assert_eq!(format!("{out:?}"), format!("{:?}", portable.1), "{kernel:?}");
    }
}

#[test]
fn backlash_sums_added_a_bunch_of_groups_at_a_time_give_the_kernels_own_bits_under_every_instruction_set() {
    // The driver runs backlash groups without their kernels' sums, traced, and adds the sums of four groups at
    // once from the traces (`powers.rs`): against the kernels' own sums, group by group (bunch 1), the same
    // bits, for gears whose lanes separate on different steps (two full groups and five lanes of a third).
    let (systems, sched) = radius_range(21, 0.015, 6);
    assert!(systems.iter().filter(|s| !contact_changes(s, &sched).0.is_empty()).count() >= 4);
    let steppers: Vec<Stepper<8>> = systems.iter().map(|s| Stepper::<8>::with_backlash(s, &sched).unwrap()).collect();
    let plan = StepPlan::new(&sched, 2);
    let weights: Vec<f64> = (0..21).map(|k| (1.0 + k as f64 / 5.0) * if k % 3 == 2 { -1.0 } else { 1.0 }).collect();
    let reference: Vec<f64> = (0..sched.points() * 8).map(|e| 1e-7 * (e as f64 * 0.37).cos()).collect();
    let run = |kernel: Kernel, bunch: usize| {
        let mut sums = vec![0.0; sched.points() * 32];
        let out =
            run_batch_bunched(&steppers, &weights, &plan, &reference, Some(&mut sums), kernel, Form::Best, None, bunch);
        assert!(out.iter().all(Result::is_ok), "{kernel:?}, bunch {bunch}");
        sums.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    for (kernel, missing) in [(Kernel::Portable, "")].into_iter().chain(OTHER_KERNELS) {
        if !kernel.supported() {
            eprintln!("skipped {kernel:?}: this CPU has no {missing}");
            continue;
        }
        let one = run(kernel, 1);
        assert!(one.iter().filter(|&&b| b != 0).count() > sched.points() * 30, "{kernel:?}: the sums vary");
        for bunch in [2, 4] {
            assert!(run(kernel, bunch) == one, "{kernel:?}, bunch {bunch}");
        }
    }
}

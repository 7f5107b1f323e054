use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};

use super::*;
use crate::dynamics::integrate;
use crate::model::{gear_mesh, gear_system, schedule, Parameter, ParameterSet, TimeGrid};

/// A unit mass on a spring `structural` with a mesh spring `mesh` behind a clearance `backlash`, from
/// `q(0) = q0`, `q'(0) = v0`, with no load and no static deflection (so `delta = q`).
fn oscillator(structural: f64, mesh: f64, backlash: f64, q0: f64, v0: f64) -> BacklashSystem {
    let ks = DMatrix::from_element(1, 1, structural);
    let line = DVector::from_element(1, 1.0);
    let linear = LinearSystem {
        mass: DMatrix::from_element(1, 1, 1.0),
        damping: DMatrix::zeros(1, 1),
        stiffness: vec![BacklashSystem::with_mesh(&ks, &line, mesh)],
        load: DVector::zeros(1),
        reference: DVector::zeros(1),
        initial_displacement: DVector::from_element(1, q0),
        initial_velocity: DVector::from_element(1, v0),
    };
    BacklashSystem { linear, structural: ks, line, mesh_stiffness: vec![mesh], backlash }
}

/// The period from the drive-to-apart crossings of `delta = 0` (linear interpolation within a step): the
/// least-squares slope of crossing time against crossing number, so that the phase-dependent error of single
/// crossings averages out instead of resting on the first and last.
fn period(run: &BacklashTrajectory, dt: f64) -> f64 {
    let deflections: Vec<f64> = run.mesh.iter().map(|m| m.deflection).collect();
    period_of(&deflections, dt)
}

/// [`period`] of a series of deflections, one per grid point.
pub(crate) fn period_of(deflections: &[f64], dt: f64) -> f64 {
    let mut crossings = Vec::new();
    for (j, w) in deflections.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        if a >= 0.0 && b < 0.0 {
            crossings.push((j as f64 + a / (a - b)) * dt);
        }
    }
    assert!(crossings.len() >= 3, "only {} crossings", crossings.len());
    let n = crossings.len() as f64;
    let (mean_k, mean_t) = ((n - 1.0) / 2.0, crossings.iter().sum::<f64>() / n);
    let (mut num, mut den) = (0.0, 0.0);
    for (k, t) in crossings.iter().enumerate() {
        num += (k as f64 - mean_k) * (t - mean_t);
        den += (k as f64 - mean_k).powi(2);
    }
    num / den
}

/// The energy `m v^2 / 2 + Ks q^2 / 2 + k h(delta)^2 / 2` at every point of a one-degree run, with v from the
/// trapezoidal rule as the integrator forms it.
fn energies(system: &BacklashSystem, run: &BacklashTrajectory, dt: f64) -> Vec<f64> {
    let (ks, k, b) = (system.structural[(0, 0)], system.mesh_stiffness[0], system.backlash);
    let mut v = system.linear.initial_velocity[0];
    let mut out = Vec::with_capacity(run.mesh.len());
    for (j, point) in run.mesh.iter().enumerate() {
        if j > 0 {
            v = 2.0 / dt * (run.displacement[j][0] - run.displacement[j - 1][0]) - v;
        }
        let q = run.displacement[j][0];
        let h = point.contact.force(1.0, point.deflection, b);
        out.push(0.5 * v * v + 0.5 * ks * q * q + 0.5 * k * h * h);
    }
    out
}

fn assert_consistent(run: &BacklashTrajectory, backlash: f64) {
    for (j, p) in run.mesh.iter().enumerate() {
        assert_eq!(p.contact, Contact::classify(p.deflection, backlash), "step {j}: {p:?}");
        match p.contact {
            Contact::Drive => assert!(p.deflection >= 0.0, "step {j}: {p:?}"),
            Contact::Apart => assert!(p.deflection < 0.0 && p.deflection > -backlash && p.force == 0.0, "{j}: {p:?}"),
            Contact::Back => assert!(p.deflection <= -backlash && p.force <= 0.0, "step {j}: {p:?}"),
        }
    }
}

#[test]
fn classification_follows_the_three_ranges_of_h() {
    let b = 1e-4;
    assert_eq!(Contact::classify(0.0, b), Contact::Drive);
    assert_eq!(Contact::classify(-1e-12, b), Contact::Apart);
    assert_eq!(Contact::classify(-b, b), Contact::Back);
    assert_eq!(Contact::classify(-2e-4, b), Contact::Back);
    assert_eq!(Contact::Drive.force(2.0, 3.0, b), 6.0);
    assert_eq!(Contact::Apart.force(2.0, -5e-5, b), 0.0);
    assert_eq!(Contact::Back.force(2.0, -3e-4, b), 2.0 * (-3e-4 + b));
    for (i, c) in Contact::ALL.iter().enumerate() {
        assert_eq!(c.index(), i);
    }
}

#[test]
fn settling_counts_solves_and_gives_up_after_twenty() {
    let b = 1.0;
    // Drive assumed, the drive solve lands apart, the apart solve agrees: two solves.
    assert_eq!(settle(Contact::Drive, b, |s| if s == Contact::Drive { -0.5 } else { -0.25 }), Ok((Contact::Apart, 2)));
    // Apart, then back, then back agrees: three solves.
    let deflection = |s| match s {
        Contact::Drive => -0.5,
        Contact::Apart => -2.0,
        Contact::Back => -3.0,
    };
    assert_eq!(settle(Contact::Drive, b, deflection), Ok((Contact::Back, 3)));
    // A state that flips on every solve: exactly MAX_CONTACT_SOLVES solves, then failure.
    let mut solves = 0;
    let flip = settle(Contact::Drive, b, |s| {
        solves += 1;
        if s == Contact::Drive {
            -0.5
        } else {
            0.5
        }
    });
    assert_eq!(flip, Err(MAX_CONTACT_SOLVES));
    assert_eq!(solves, MAX_CONTACT_SOLVES);
}

/// What one oscillator run at `periods` periods of `exact` (s), `steps` steps per period, gives: the relative
/// period error, the largest relative energy jump over a step that changes the contact state, and the largest
/// relative energy drift from the start. Checks the states against the deflections and that the energy stays
/// put to round-off over every step that keeps its state.
fn measure(system: &BacklashSystem, exact: f64, steps: f64, periods: usize) -> [f64; 3] {
    let dt = exact / steps;
    let schedule = Schedule::constant(dt, (periods as f64 * steps) as usize);
    let run = integrate_backlash(system, &schedule).unwrap();
    assert_consistent(&run, system.backlash);
    let energy = energies(system, &run, dt);
    let e0 = energy[0];
    let mut at_changes = 0.0_f64;
    for j in 0..schedule.steps {
        let jump = (energy[j + 1] - energy[j]).abs() / e0;
        if run.mesh[j].contact == run.mesh[j + 1].contact {
            // Within one state the step is linear, and average acceleration keeps a linear system's energy.
            assert!(jump < 1e-12, "step {j}: energy moved by {jump:e} within one state");
        } else {
            at_changes = at_changes.max(jump);
        }
    }
    let drift = energy.iter().map(|e| (e - e0).abs() / e0).fold(0.0, f64::max);
    [(period(&run, dt) - exact).abs() / exact, at_changes, drift]
}

/// `measure` at dt, dt/2 and dt/4, printed; returns the ratios of successive errors, `[error][refinement]`.
/// Steps per period are not whole, so the changes of state fall at every phase within a step over the run
/// (the energy jump of one change depends on where in its step the contact changed).
fn refine(name: &str, system: &BacklashSystem, exact: f64) -> [[f64; 2]; 3] {
    let base = 100.0 + (5.0_f64.sqrt() - 1.0) / 2.0;
    let runs: Vec<[f64; 3]> = (0..3).map(|k| measure(system, exact, base * f64::from(1 << k), 40)).collect();
    for (k, [period, jump, drift]) in runs.iter().enumerate() {
        println!(
            "{name} dt/{}: period error {period:.3e}, energy jump at a change {jump:.3e}, drift {drift:.3e}",
            1 << k
        );
    }
    let ratio = |e: usize, k: usize| runs[k][e] / runs[k + 1][e];
    let ratios = [[ratio(0, 0), ratio(0, 1)], [ratio(1, 0), ratio(1, 1)], [ratio(2, 0), ratio(2, 1)]];
    println!("{name} ratios (period, jump, drift): {ratios:.3?}");
    ratios
}

#[test]
fn bilinear_spring_period_and_energy_are_second_order() {
    // Stiffness w_d^2 in drive contact, w_a^2 apart (the back flanks out of reach): T = pi/w_d + pi/w_a.
    let (wa, wd) = (2.0 * PI, 2.0 * PI * 1.7);
    let exact = PI / wd + PI / wa;
    let system = oscillator(wa * wa, wd * wd - wa * wa, 1e3, 1.0, 0.0);
    let [period, jump, drift] = refine("bilinear", &system, exact);
    assert!(measure(&system, exact, 100.0, 20)[0] < 1e-3);
    for r in period.iter().chain(&jump) {
        assert!((r - 4.0).abs() < 0.6, "ratios {period:?} {jump:?}");
    }
    // The drift sums jumps of alternating sign (drive to apart gains, apart to drive loses): it shrinks too.
    assert!(drift.iter().all(|r| *r > 2.0), "drift ratios {drift:?}");
}

#[test]
fn gap_oscillator_period_and_energy_are_second_order() {
    // No spring apart: drive half-oscillation pi/w, flight across the gap b at speed v0, back half-oscillation
    // pi/w, flight back: T = 2 pi/w + 2 b/v0. Every state is visited.
    let (w, b, v0) = (2.0 * PI, 0.3, 1.0);
    let exact = 2.0 * PI / w + 2.0 * b / v0;
    let system = oscillator(0.0, w * w, b, 0.0, v0);
    let run = integrate_backlash(&system, &Schedule::constant(exact / 100.0, 300)).unwrap();
    for c in Contact::ALL {
        assert!(run.mesh.iter().any(|p| p.contact == c), "{c:?} never visited");
    }
    let [period, jump, drift] = refine("gap", &system, exact);
    // The energy jump of each change is second order. The flight time 2 b / v follows the speed, which carries
    // the sum of the jumps so far (signed, phase-dependent), so the period error shrinks at least as fast but
    // less regularly than the bilinear spring's.
    for r in &jump {
        assert!((r - 4.0).abs() < 0.6, "jump ratios {jump:?}");
    }
    for r in period.iter().chain(&drift) {
        assert!(*r > 2.0, "period {period:?} drift {drift:?}");
    }
}

fn preset_backlash(p: &ParameterSet, periods: u32, backlash: f64) -> (BacklashSystem, Schedule) {
    let linear = gear_system(p).unwrap();
    let mesh = gear_mesh(p, &linear);
    let system = BacklashSystem::from_linear(linear, DVector::from_vec(mesh.line), mesh.stiffness, backlash).unwrap();
    (system, schedule(p, TimeGrid { mesh_periods: periods, steps_per_period: 100 }))
}

#[test]
fn gear_that_never_separates_equals_the_linear_model_bit_for_bit() {
    // Ten times the preset's damping keeps the teeth in drive contact at 1500 rpm.
    let mut p = ParameterSet::guerine2015();
    p.set(Parameter::RayleighAlpha, 500.0);
    p.set(Parameter::RayleighBeta, 5e-5);
    let (system, schedule) = preset_backlash(&p, 100, 1e-4);
    let run = integrate_backlash(&system, &schedule).unwrap();
    assert!(run.mesh.iter().all(|m| m.contact == Contact::Drive));
    let linear = integrate(&gear_system(&p).unwrap(), &schedule).unwrap();
    assert_eq!(run.displacement.len(), linear.len());
    for (j, (a, b)) in run.displacement.iter().zip(&linear).enumerate() {
        for i in 0..8 {
            assert_eq!(a[i].to_bits(), b[i].to_bits(), "step {j}, coordinate {i}: {} vs {}", a[i], b[i]);
        }
    }
    // The mesh force is the linear model's `k_j L^T Q` there.
    let mesh = gear_mesh(&p, &gear_system(&p).unwrap());
    for (j, (m, q)) in run.mesh.iter().zip(&linear).enumerate() {
        assert_eq!(m.force.to_bits(), mesh.force(schedule.level(j), q.as_slice()).to_bits(), "step {j}");
    }
}

#[test]
fn preset_gear_separates_and_its_state_always_matches_its_deflection() {
    // At the preset's operating point the linear model's mesh force goes negative: with backlash it cannot.
    let p = ParameterSet::guerine2015();
    let (system, schedule) = preset_backlash(&p, 100, 1e-4);
    let run = integrate_backlash(&system, &schedule).unwrap();
    assert_consistent(&run, system.backlash);
    let apart = run.mesh.iter().filter(|m| m.contact == Contact::Apart).count();
    assert!(apart > 0, "the preset gear should separate");
    let linear = integrate(&gear_system(&p).unwrap(), &schedule).unwrap();
    let mesh = gear_mesh(&p, &gear_system(&p).unwrap());
    let linear_min =
        (0..schedule.points()).map(|j| mesh.force(schedule.level(j), linear[j].as_slice())).fold(0.0, f64::min);
    let backlash_min = run.mesh.iter().map(|m| m.force).fold(f64::INFINITY, f64::min);
    println!("preset: {apart} steps apart; min mesh force over the run: linear {linear_min:.1} N, backlash {backlash_min:.1} N");
    assert!(linear_min < -100.0, "{linear_min}");
    assert!(backlash_min >= 0.0 || run.mesh.iter().any(|m| m.contact == Contact::Back), "{backlash_min}");
    // Up to the first separation both runs take the same steps, so they agree bit for bit.
    let first = run.mesh.iter().position(|m| m.contact != Contact::Drive).unwrap();
    assert!(first > 0);
    for (j, (a, b)) in run.displacement.iter().zip(&linear).take(first).enumerate() {
        assert_eq!(a, b, "step {j}");
    }
    assert_ne!(run.displacement[first], linear[first]);
}

#[test]
fn a_contact_state_that_cannot_settle_fails_naming_its_step() {
    // Ks so negative that Khat apart is negative definite while Khat in drive is positive: the solves alternate
    // drive -> apart -> drive at the first step whose drive solve lands below delta = 0.
    let dt = 0.01;
    let a0 = NewmarkConstants::new(dt).a0;
    let system = oscillator(-2.0 * a0, 2.5 * a0, 1e3, 1.0, 0.0);
    let schedule = Schedule::constant(dt, 100);
    // In drive contact alone the system oscillates: the linear run shows where it first crosses zero.
    let linear = integrate(&system.linear, &schedule).unwrap();
    let expected = linear.iter().position(|q| q[0] < 0.0).expect("the drive-contact run crosses zero");
    match integrate_backlash(&system, &schedule) {
        Err(DynamicsError::ContactUnsettled { step, solves }) => {
            assert_eq!((step, solves), (expected, MAX_CONTACT_SOLVES));
        }
        other => panic!("expected an unsettled contact state, got {other:?}"),
    }
}

#[test]
fn bad_systems_are_refused() {
    let mut system = oscillator(1.0, 2.0, -1e-4, 0.0, 0.0);
    assert!(matches!(system.check(), Err(DynamicsError::Shape(m)) if m.contains("backlash")));
    system.backlash = 1e-4;
    system.check().unwrap();
    system.mesh_stiffness[0] = 3.0;
    assert!(matches!(system.check(), Err(DynamicsError::Shape(m)) if m.contains("level 0")));
    system.mesh_stiffness.push(1.0);
    assert!(matches!(BacklashIntegrator::new(&system, &Schedule::constant(0.1, 1)), Err(DynamicsError::Shape(_))));
}

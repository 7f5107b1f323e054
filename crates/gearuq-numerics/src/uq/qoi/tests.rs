//! Closed forms: the gear's static mesh force, `dte = L^T q`, and the statistics of a steady sine.

use nalgebra::{DMatrix, DVector};

use super::*;
use crate::dynamics::{integrate, LinearSystem, Schedule};
use crate::model::{gear_mesh, gear_system, schedule, Parameter, ParameterSet, TimeGrid, COORDINATES};

fn flatten(path: &[DVector<f64>]) -> Vec<f64> {
    path.iter().flat_map(|q| q.iter().copied()).collect()
}

#[test]
fn the_static_mesh_force_is_the_torque_over_the_base_radius() {
    let p = ParameterSet::guerine2015();
    let system = gear_system(&p).unwrap();
    let mesh = gear_mesh(&p, &system);
    let (kc, eps) = (p.get(Parameter::MeshStiffnessMean), p.get(Parameter::ContactRatio));
    let rb12 = p.get(Parameter::Module) * p.get(Parameter::TeethPinion) / 2.0 * 20f64.to_radians().cos();
    let cm = p.get(Parameter::MotorTorque);
    assert!((mesh.static_force - cm / rb12).abs() < 1e-12 * mesh.static_force);
    assert!((mesh.static_force - 2660.44).abs() < 0.005, "{}", mesh.static_force);
    // kc L^T Qs: the static deflection carries exactly the transmitted load (13.30 um at kc = 2e8).
    assert!((kc * mesh.static_deflection - cm / rb12).abs() < 1e-9 * cm / rb12, "{}", kc * mesh.static_deflection);
    assert!((mesh.static_deflection - 13.30e-6).abs() < 0.005e-6);
    // At t = 0 the state is Qs under kmax: 2 Cm / (eps rb12).
    let zero = [0.0; 8];
    assert!((mesh.force(0, &zero) - 2.0 * cm / (eps * rb12)).abs() < 1e-9 * cm / rb12);
    assert!((mesh.force(1, &zero) - cm / (eps * rb12)).abs() < 1e-9 * cm / rb12);
}

#[test]
fn dte_is_the_line_of_action_times_q_and_the_nominal_gear_loses_contact() {
    let p = ParameterSet::guerine2015();
    let system = gear_system(&p).unwrap();
    let mesh = gear_mesh(&p, &system);
    let sched = schedule(&p, TimeGrid::GUERINE2015);
    let path = integrate(&system, &sched).unwrap();
    let flat = flatten(&path);
    let alpha = 20f64.to_radians();
    let (rb12, rb21) = (0.08 * alpha.cos(), 0.1 * alpha.cos());
    let line = [alpha.sin(), alpha.cos(), -alpha.sin(), -alpha.cos(), 0.0, rb12, -rb21, 0.0];
    let window = Window::default_for(100, 100);
    let (mut max, mut min_force) = (f64::NEG_INFINITY, f64::INFINITY);
    for (j, q) in path.iter().enumerate() {
        let by_hand: f64 = line.iter().zip(q.iter()).map(|(l, x)| l * x).sum();
        let dte = Output::Dte.value(Some(&mesh), sched.level(j), q.as_slice());
        assert!((dte - by_hand).abs() <= 1e-12 * (1e-9 + by_hand.abs()), "step {j}: {dte} vs {by_hand}");
        if j >= window.first {
            max = max.max(dte);
        }
        let force = Output::MeshForce.value(Some(&mesh), sched.level(j), q.as_slice());
        if j >= window.first {
            min_force = min_force.min(force);
        }
    }
    let qoi = Qoi { quantity: Quantity::Statistic { output: Output::Dte, statistic: Statistic::Max }, window };
    assert_eq!(evaluate(&qoi, Some(&mesh), &sched, &flat).unwrap(), max);
    // The nominal gear at 1500 rpm loses contact: its mesh force reaches -644 N in the steady-state window
    // (-1303 N in the start-up transient).
    assert!((min_force + 644.0).abs() < 1.0, "{min_force}");
    let loss = Qoi { quantity: Quantity::ContactLoss, window: Window { first: 0, last: sched.steps } };
    let share = evaluate(&loss, Some(&mesh), &sched, &flat).unwrap();
    assert!(share > 0.0 && share < 0.5, "{share}");
    assert_eq!(qoi.label(&COORDINATES), "max(dte)");
    assert!(matches!(evaluate(&qoi, None, &sched, &flat), Err(QoiError::NoMesh(_))));
}

/// `x'' + w^2 x = 0` from `x(0) = a`: the steady sine `a cos(w t)`, a whole number of periods per window.
fn sine(omega: f64, amplitude: f64, steps_per_period: usize, periods: usize) -> (LinearSystem, Schedule) {
    let system = LinearSystem {
        mass: DMatrix::from_element(1, 1, 1.0),
        damping: DMatrix::zeros(1, 1),
        stiffness: vec![DMatrix::from_element(1, 1, omega * omega)],
        load: DVector::zeros(1),
        reference: DVector::zeros(1),
        initial_displacement: DVector::from_element(1, amplitude),
        initial_velocity: DVector::zeros(1),
    };
    let period = 2.0 * std::f64::consts::PI / omega;
    (system, Schedule::constant(period / steps_per_period as f64, steps_per_period * periods))
}

#[test]
fn statistics_of_a_steady_sine_on_the_one_degree_oscillator() {
    let (a, spp, periods) = (2.5e-6, 1000, 50);
    let (system, sched) = sine(2.0 * std::f64::consts::PI * 50.0, a, spp, periods);
    let flat = flatten(&integrate(&system, &sched).unwrap());
    let window = Window::periods(40, 50, spp as u32);
    assert_eq!(Window::default_for(periods as u32, spp as u32), window);
    let of = |statistic| {
        let qoi = Qoi { quantity: Quantity::Statistic { output: Output::Coordinate(0), statistic }, window };
        evaluate(&qoi, None, &sched, &flat).unwrap()
    };
    // Newmark's average acceleration keeps the amplitude and stretches the period by (w dt)^2 / 12 = 3.3e-6.
    let rms = of(Statistic::Rms);
    assert!((rms / (a / 2f64.sqrt()) - 1.0).abs() < 1e-4, "{rms}");
    assert!((of(Statistic::Max) / a - 1.0).abs() < 1e-4);
    assert!((of(Statistic::Min) / a + 1.0).abs() < 1e-4);
    assert!((of(Statistic::MaxAbs) / a - 1.0).abs() < 1e-4);
    assert!((of(Statistic::PeakToPeak) / (2.0 * a) - 1.0).abs() < 1e-4);
    // A mesh with static deflection a / 2 on the oscillator: the force k (x + a/2) peaks at three times its
    // static value and is negative where cos < -1/2, a third of the time.
    let k = 1e8;
    let mesh = Mesh {
        line: vec![1.0],
        stiffness: vec![k],
        static_deflection: a / 2.0,
        static_force: k * a / 2.0,
        backlash: None,
    };
    let df = evaluate(&Qoi { quantity: Quantity::DynamicFactor, window }, Some(&mesh), &sched, &flat).unwrap();
    assert!((df - 3.0).abs() < 1e-3, "{df}");
    let loss = evaluate(&Qoi { quantity: Quantity::ContactLoss, window }, Some(&mesh), &sched, &flat).unwrap();
    assert!((loss - 1.0 / 3.0).abs() < 2e-3, "{loss}");
}

#[test]
fn windows_outside_the_run_or_empty_are_refused() {
    let (system, sched) = sine(1.0, 1.0, 10, 5);
    let flat = flatten(&integrate(&system, &sched).unwrap());
    for window in [Window::periods(3, 6, 10), Window::periods(3, 3, 10), Window { first: 30, last: 20 }] {
        let qoi =
            Qoi { quantity: Quantity::Statistic { output: Output::Coordinate(0), statistic: Statistic::Rms }, window };
        assert!(matches!(evaluate(&qoi, None, &sched, &flat), Err(QoiError::Window { .. })), "{window:?}");
    }
    assert_eq!(Window::default_periods(7), (5, 7));
    assert_eq!(Statistic::from_name("peak_to_peak"), Some(Statistic::PeakToPeak));
    assert_eq!(Statistic::from_name("mean"), None);
}

#[test]
fn qois_of_one_deterministic_run_of_the_gear_model() {
    use crate::model::GearModel;
    let model = GearModel::linear(ParameterSet::guerine2015(), vec![Parameter::WheelRadius]);
    let sched = schedule(&model.base, TimeGrid::GUERINE2015);
    let window = Window::default_for(100, 100);
    let qois = [
        Qoi { quantity: Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms }, window },
        Qoi { quantity: Quantity::DynamicFactor, window },
    ];
    let values = evaluate_at(&model, &[1.0], &sched, &qois).unwrap();
    let system = gear_system(&model.base).unwrap();
    let mesh = gear_mesh(&model.base, &system);
    let flat = flatten(&integrate(&system, &sched).unwrap());
    let dte = series(Output::Dte, Some(&mesh), &sched, &flat).unwrap();
    let rms = (dte[window.first..=window.last].iter().map(|y| y * y).sum::<f64>() / window.len() as f64).sqrt();
    assert!((values[0] - rms).abs() < 1e-12 * rms);
    let force = series(Output::MeshForce, Some(&mesh), &sched, &flat).unwrap();
    let peak = force[window.first..=window.last].iter().fold(f64::NEG_INFINITY, |m, &f| m.max(f));
    assert_eq!(values[1], peak / mesh.static_force);
    assert!(values[1] > 1.0, "{}", values[1]);
}

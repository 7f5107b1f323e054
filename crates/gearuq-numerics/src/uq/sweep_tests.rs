//! The sweep against closed forms: the steady-state RMS of a damped oscillator under a square-wave force,
//! against the forcing frequency (the peak where it must be, its height set by the damping), and the natural
//! frequencies of small systems.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};

use super::*;
use crate::dynamics::{LinearSystem, Schedule};
use crate::uq::qoi::{Output, Qoi, Quantity, Statistic, Wanted, Window};
use crate::uq::{Distribution, ParametricSystem, Smoothness, Unattended};

const MASS: f64 = 1.0;
/// Natural frequency 1 Hz.
const STIFFNESS: f64 = 4.0 * PI * PI;
/// Damping ratio.
const ZETA: f64 = 0.05;
/// The square wave's amplitude per unit of the input.
const FORCE: f64 = 0.01;
const PERIODS: u32 = 100;
const STEPS_PER_PERIOD: u32 = 200;

/// `m u'' + c u' + k u = x f(t)`, f a square wave of amplitude FORCE (-1 over the first half of each period,
/// +1 over the second), x the input. The square wave comes from the two stiffness levels: a second unknown v,
/// whose own equation `v'' + v' + v = 0` keeps it at rest, feeds `K_l [0, 1]^T` into u's row through the
/// reference state `[0, 1]`: the dynamic load `F - K_l reference` is `[-a_l, 0]` with `a_l = +-x FORCE`.
struct SquareWaveOscillator;

impl ParametricSystem for SquareWaveOscillator {
    fn dimension(&self) -> usize {
        1
    }
    fn dof(&self) -> usize {
        2
    }
    fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String> {
        let a = values[0] * FORCE;
        let c = 2.0 * ZETA * (STIFFNESS * MASS).sqrt();
        let level = |a: f64| DMatrix::from_row_slice(2, 2, &[STIFFNESS, a, 0.0, 1.0]);
        Ok(LinearSystem {
            mass: DMatrix::from_diagonal(&DVector::from_vec(vec![MASS, 1.0])),
            damping: DMatrix::from_diagonal(&DVector::from_vec(vec![c, 1.0])),
            stiffness: vec![level(a), level(-a)],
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
        "amplitude".into()
    }
}

/// The square wave's schedule at forcing frequency `f` (Hz): level 0 over the first half of each period.
fn schedule_at(f: f64) -> Schedule {
    let spp = STEPS_PER_PERIOD as usize;
    Schedule {
        dt: 1.0 / (f * spp as f64),
        steps: PERIODS as usize * spp,
        pattern: (0..spp).map(|i| u8::from(i >= spp / 2)).collect(),
    }
}

/// The steady-state RMS of u at forcing frequency `f` for input 1: the square wave is
/// `(4 FORCE / pi) sum_{n odd} sin(n w t) / n`, each harmonic answered with amplitude
/// `F_n / sqrt((k - m n^2 w^2)^2 + (c n w)^2)`, and the harmonics are orthogonal over a period.
fn closed_form_rms(f: f64) -> f64 {
    let (w, c) = (2.0 * PI * f, 2.0 * ZETA * (STIFFNESS * MASS).sqrt());
    let power: f64 = (1..2000)
        .step_by(2)
        .map(|n| {
            let n = n as f64;
            let amplitude =
                4.0 * FORCE / (PI * n) / ((STIFFNESS - MASS * n * n * w * w).powi(2) + (c * n * w).powi(2)).sqrt();
            amplitude * amplitude / 2.0
        })
        .sum();
    power.sqrt()
}

fn rms_request() -> Request {
    let (from, to) = Window::default_periods(PERIODS);
    let qoi = Qoi {
        quantity: Quantity::Statistic { output: Output::Coordinate(0), statistic: Statistic::Rms },
        window: Window::periods(from, to, STEPS_PER_PERIOD),
    };
    Request { quantities: vec![Wanted { qoi, thresholds: vec![] }], draws: 2_000, ..Request::default() }
}

#[test]
fn square_wave_resonance_curve_matches_its_closed_form() {
    let frequencies = values(0.7, 1.3, 61, Spacing::Linear);
    let inputs = [Distribution::Uniform { low: 0.5, high: 1.5 }];
    let outcomes = run(
        &frequencies,
        |f, solve| {
            let schedule = schedule_at(f);
            solve(&Problem { system: &SquareWaveOscillator, inputs: &inputs, schedule: &schedule, outputs: &[] })
        },
        &Method::Collocation { nodes: 3 },
        &rms_request(),
        &Unattended,
    )
    .unwrap();
    let mut curve = Vec::new();
    for (&f, outcome) in frequencies.iter().zip(&outcomes) {
        let PointOutcome::Done { quantities, .. } = outcome else { panic!("{f} Hz diverged: {outcome:?}") };
        let (mean, std) = (quantities[0].mean, quantities[0].std);
        let exact = closed_form_rms(f);
        // Newmark's period error ((w dt)^2 / 12 = 8e-5) moves the flanks of a 5 % damped peak by about 0.2 %.
        assert!((mean - exact).abs() < 5e-3 * exact, "{f} Hz: RMS {mean} against {exact}");
        // The RMS is linear in the amplitude: std / mean is that of Uniform(0.5, 1.5), 1 / sqrt(12).
        assert!((std / mean - 1.0 / 12f64.sqrt()).abs() < 1e-9, "{f} Hz: std {std}, mean {mean}");
        curve.push(mean);
    }
    let argmax = |v: &[f64]| (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap();
    let exact: Vec<f64> = frequencies.iter().map(|&f| closed_form_rms(f)).collect();
    let peak = argmax(&curve);
    assert_eq!(peak, argmax(&exact), "peak at {} Hz", frequencies[peak]);
    // The displacement resonance of a damped oscillator is at f_n sqrt(1 - 2 zeta^2) = 0.9975 Hz.
    assert!((frequencies[peak] - (1.0 - 2.0 * ZETA * ZETA).sqrt()).abs() <= 0.005, "{}", frequencies[peak]);
    // Its height is set by the damping: the fundamental's amplitude (4 F / pi) / (2 zeta k sqrt(1 - zeta^2)),
    // RMS over sqrt 2; the odd harmonics add 0.01 % of the power.
    let height = 4.0 * FORCE / PI / (2.0 * ZETA * STIFFNESS * (1.0 - ZETA * ZETA).sqrt()) / 2f64.sqrt();
    let best = curve.iter().copied().fold(0.0, f64::max);
    assert!((best - height).abs() < 5e-3 * height, "peak RMS {best} against {height}");
}

#[test]
fn a_diverging_point_is_an_outcome_and_the_others_are_kept() {
    // Negative damping grows without bound at every speed, but only the point asked to diverge has it.
    struct Unstable;
    impl ParametricSystem for Unstable {
        fn dimension(&self) -> usize {
            1
        }
        fn dof(&self) -> usize {
            2
        }
        fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String> {
            let mut s = SquareWaveOscillator.system_at(values)?;
            s.damping[(0, 0)] = -1.0;
            Ok(s)
        }
        fn smoothness(&self, _: usize) -> Smoothness {
            Smoothness { matrices: Some(1), reference: Some(0) }
        }
        fn input_name(&self, _: usize) -> String {
            "amplitude".into()
        }
    }
    let inputs = [Distribution::Uniform { low: 0.5, high: 1.5 }];
    let outcomes = run(
        &[0.8, 1.0, 1.2],
        |f, solve| {
            let schedule = schedule_at(f);
            let system: &dyn ParametricSystem = if f == 1.0 { &Unstable } else { &SquareWaveOscillator };
            solve(&Problem { system, inputs: &inputs, schedule: &schedule, outputs: &[] })
        },
        &Method::MonteCarlo { samples: 20, seed: 3 },
        &rms_request(),
        &Unattended,
    )
    .unwrap();
    assert!(matches!(outcomes[0], PointOutcome::Done { .. }), "{:?}", outcomes[0]);
    let PointOutcome::Diverged(why) = &outcomes[1] else { panic!("{:?}", outcomes[1]) };
    assert!(why.contains("amplitude"), "the message names the values: {why}");
    assert!(matches!(outcomes[2], PointOutcome::Done { .. }), "{:?}", outcomes[2]);
}

#[test]
fn values_include_both_ends_with_even_or_geometric_steps() {
    let lin = values(500.0, 6000.0, 56, Spacing::Linear);
    assert_eq!((lin.len(), lin[0], lin[55]), (56, 500.0, 6000.0));
    assert!(lin.windows(2).all(|w| (w[1] - w[0] - 100.0).abs() < 1e-9), "{lin:?}");
    let log = values(100.0, 10_000.0, 5, Spacing::Log);
    assert_eq!((log[0], log[4]), (100.0, 10_000.0));
    for (x, want) in log.iter().zip([100.0, 316.227_766_016_837_9, 1000.0, 3_162.277_660_168_379, 10_000.0]) {
        assert!((x - want).abs() < 1e-9 * want, "{log:?}");
    }
}

#[test]
fn natural_frequencies_of_small_systems_are_their_closed_forms() {
    // Two unit masses between three unit springs: w^2 = 1 and 3.
    let m = DMatrix::identity(2, 2);
    let k = DMatrix::from_row_slice(2, 2, &[2.0, -1.0, -1.0, 2.0]);
    let f = natural_frequencies(&m, &k).unwrap();
    let hz = |w2: f64| w2.sqrt() / (2.0 * PI);
    assert!((f[0] - hz(1.0)).abs() < 1e-14 && (f[1] - hz(3.0)).abs() < 1e-14, "{f:?}");
    // A free pair of masses 1 and 2 on one spring: a rigid mode at 0 and w^2 = k (1/m1 + 1/m2) = 1.5.
    let m = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 2.0]));
    let k = DMatrix::from_row_slice(2, 2, &[1.0, -1.0, -1.0, 1.0]);
    let f = natural_frequencies(&m, &k).unwrap();
    assert_eq!(f[0], 0.0);
    assert!((f[1] - hz(1.5)).abs() < 1e-14, "{f:?}");
    assert!(natural_frequencies(&DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, -1.0])), &k).is_err());
}

#[test]
fn crossings_are_where_a_mesh_harmonic_meets_a_frequency() {
    let c = crossings(&[0.0, 1000.0], 40.0, 3);
    let rpm: Vec<f64> = c.iter().map(|c| c.rpm).collect();
    assert_eq!(rpm, [1500.0, 750.0, 500.0]);
    assert!(c.iter().all(|c| c.frequency == 1000.0));
}

//! The tracker's lane form against the QoIs' definition: the values and derived power sums it keeps from the
//! batch kernel's observer equal, bit for bit, those of [`evaluate`] and [`Tracker::observe`] on the very
//! states the kernel reported.

use super::track::{Tracker, Tracking};
use super::*;
use crate::dynamics::batch::{accumulate_batch_observed, Observed, StepPlan, Stepper};
use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use crate::uq::ParametricSystem;

/// Every statistic of a coordinate, `dte`, `mesh_force` and `separated` (which the API refuses as a quantity's
/// output, but the numerics define), the dynamic factor and contact loss, over windows that start at point 0,
/// end at the last point, or lie inside; then two QoIs again, as a job's contact check repeats its
/// `contact_loss` (the lane form accumulates a repeated QoI once and both read it).
fn every_qoi(steps: usize) -> Vec<Qoi> {
    let windows = [Window { first: 0, last: steps / 3 }, Window { first: steps / 2, last: steps }];
    let mut qois = Vec::new();
    for (k, output) in [Output::Coordinate(0), Output::Coordinate(5), Output::Dte, Output::MeshForce, Output::Separated]
        .into_iter()
        .enumerate()
    {
        for statistic in [Statistic::Rms, Statistic::PeakToPeak, Statistic::Max, Statistic::Min, Statistic::MaxAbs] {
            qois.push(Qoi { quantity: Quantity::Statistic { output, statistic }, window: windows[k % 2] });
        }
    }
    for window in windows {
        qois.push(Qoi { quantity: Quantity::DynamicFactor, window });
        qois.push(Qoi { quantity: Quantity::ContactLoss, window });
    }
    qois.push(qois[2]);
    qois.push(qois[qois.len() - 2]);
    qois
}

#[test]
fn lane_form_qois_and_derived_sums_equal_the_definition_on_the_kernels_own_states_bit_for_bit() {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: 6, steps_per_period: 50 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius]);
    // Eleven runs: one full group of eight and a group of three.
    let values: Vec<Vec<f64>> = (0..11).map(|i| vec![0.9 + 0.02 * i as f64]).collect();
    let systems: Vec<_> = values.iter().map(|v| model.system_at(v).unwrap()).collect();
    let meshes: Vec<Option<Mesh>> = values.iter().zip(&systems).map(|(v, s)| model.mesh(v, s)).collect();
    let steppers: Vec<Stepper<8>> = systems.iter().map(|s| Stepper::new(s, &sched).unwrap()).collect();
    let weights = vec![1.0; systems.len()];
    let plan = StepPlan::new(&sched, systems[0].stiffness.len());
    let points = sched.points();
    let outputs = [Output::Dte, Output::MeshForce, Output::Separated];
    let derived_reference: Vec<f64> = (0..points * outputs.len()).map(|e| 1e-7 * (e % 7) as f64).collect();
    let qois = every_qoi(sched.steps);
    let what = Tracking { outputs: &outputs, reference: &derived_reference, qois: &qois };
    let mut lanes = Tracker::new(what, &sched, meshes.clone(), &weights);
    let runs: Vec<usize> = (0..systems.len()).collect();
    let mut paths = vec![vec![0.0; points * 8]; systems.len()];
    let mut sums = vec![0.0; points * 4 * 8];
    let reference = vec![0.0; points * 8];
    let mut observe = |seen: Observed<'_, 8>| {
        for (point, lanes) in seen.iter() {
            for l in 0..seen.used {
                for i in 0..8 {
                    paths[seen.first + l][point * 8 + i] = lanes[i][l];
                }
            }
        }
        lanes.observe_lanes(seen, &runs);
    };
    let outcomes =
        accumulate_batch_observed(&steppers, &weights, &plan, &reference, &mut sums, (0..=sched.steps, &mut observe));
    assert!(outcomes.iter().all(|o| o.is_ok()));
    let mut one_by_one = Tracker::new(what, &sched, meshes.clone(), &weights);
    for (run, path) in paths.iter().enumerate() {
        for j in 0..points {
            one_by_one.observe(run, j, &path[j * 8..(j + 1) * 8]);
        }
        lanes.finish(1.0);
        one_by_one.finish(1.0);
        let got: Vec<f64> = lanes.qoi_values(run).collect();
        for (qoi, &value) in qois.iter().zip(&got) {
            let definition = evaluate(qoi, meshes[run].as_ref(), &sched, path).unwrap();
            assert_eq!(value.to_bits(), definition.to_bits(), "run {run}, {qoi:?}: {value} vs {definition}");
        }
        // The contact QoIs are not all zero and not all one: both branches of the indicator ran.
        assert!(got.iter().all(|v| v.is_finite()));
    }
    let lost: Vec<f64> = (0..systems.len()).map(|r| lanes.qoi_values(r).last().unwrap()).collect();
    assert!(lost.iter().any(|&x| x > 0.0 && x < 1.0), "{lost:?}");
    assert_eq!(lanes.sums.sums.len(), one_by_one.sums.sums.len());
    for (a, b) in lanes.sums.sums.iter().zip(&one_by_one.sums.sums) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
    assert!(lanes.sums.sums.iter().any(|&x| x != 0.0));
}

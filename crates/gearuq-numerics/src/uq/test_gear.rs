//! The case most solver tests run: the paper's gear (`guerine2015`, linear mesh) with the wheel radius
//! uncertain at 10 %, on a short grid of 100 steps per mesh period.

use crate::dynamics::Schedule;
use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use crate::uq::Distribution;

/// The wheel radius, Normal(1, 0.1): the paper's 10 % case.
pub(crate) const RADIUS_AT_10_PERCENT: [Distribution; 1] = [Distribution::Normal { mean: 1.0, std: 0.1 }];

/// The gear's eight coordinates, as a problem's outputs.
pub(crate) const ALL_COORDINATES: [usize; 8] = [0, 1, 2, 3, 4, 5, 6, 7];

/// The linear gear with the wheel radius uncertain, and its schedule of `periods` mesh periods.
pub(crate) fn paper_gear(periods: u32) -> (GearModel, Schedule) {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: periods, steps_per_period: 100 });
    (GearModel::linear(base, vec![Parameter::WheelRadius]), sched)
}

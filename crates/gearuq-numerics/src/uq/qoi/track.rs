//! Streaming the gear quantities and QoIs of many runs at once: the derived outputs' power sums and each
//! run's QoI accumulators, fed point by point by the sampling engine (never a stored path).

use std::ops::RangeInclusive;

use super::lanes::{LaneGroup, LaneMesh};
use super::{Accumulator, Mesh, Output, Qoi};
use crate::dynamics::batch::{Observed, LANES};
use crate::dynamics::Schedule;
use crate::uq::statistics::PowerSums;

/// What to track in a batch of runs: derived series (their nominal values as the power sums' reference) and
/// QoIs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tracking<'a> {
    /// The derived outputs whose mean and std series are wanted.
    pub outputs: &'a [Output],
    /// Their nominal series, `points * outputs.len()`, point-major.
    pub reference: &'a [f64],
    /// The QoIs wanted of every run.
    pub qois: &'a [Qoi],
}

impl Tracking<'_> {
    /// Whether there is anything to track.
    pub(crate) fn is_empty(&self) -> bool {
        self.outputs.is_empty() && self.qois.is_empty()
    }

    /// The grid points the tracker must see, or None if none.
    pub(crate) fn points(&self, schedule: &Schedule) -> Option<RangeInclusive<usize>> {
        if !self.outputs.is_empty() {
            return Some(0..=schedule.steps);
        }
        let first = self.qois.iter().map(|q| q.window.first).min()?;
        let last = self.qois.iter().map(|q| q.window.last).max()?;
        Some(first..=last)
    }
}

/// The tracked state of one batch: derived power sums, and the QoIs of each run: in lane form for the groups
/// the batch kernel reports ([`Tracker::observe_lanes`]), one [`Accumulator`] per (run, QoI) otherwise.
pub(crate) struct Tracker<'a> {
    what: Tracking<'a>,
    schedule: &'a Schedule,
    meshes: Vec<Option<Mesh>>,
    weights: Vec<f64>,
    /// Power sums of the derived outputs about their reference.
    pub sums: PowerSums,
    /// `accumulators[run * qois + k]`, for the runs tracked one by one.
    accumulators: Vec<Accumulator>,
    values: Vec<f64>,
    /// Each batch group's state, by group index, set on first sight.
    groups: Vec<GroupState>,
    /// Where each run's lane-form QoIs are: (group, lane), or None for a run tracked one by one.
    slots: Vec<Option<(usize, usize)>>,
}

/// How one batch group is tracked.
enum GroupState {
    /// Not seen yet.
    Unseen,
    /// In lane form.
    Lanes(Box<LaneGroup>),
    /// Run by run (a run of the group has no mesh or a mesh of another shape).
    PerRun,
}

impl<'a> Tracker<'a> {
    /// A tracker for runs with these meshes and weights (one each, in batch order).
    pub(crate) fn new(what: Tracking<'a>, schedule: &'a Schedule, meshes: Vec<Option<Mesh>>, weights: &[f64]) -> Self {
        let sums = PowerSums::new(schedule.points(), what.outputs.len());
        Self::with_sums(what, schedule, meshes, weights, sums)
    }

    /// [`Tracker::new`] summing the derived outputs into `sums` (empty, of `points x outputs`: memory a caller
    /// keeps from an earlier batch).
    pub(crate) fn with_sums(
        what: Tracking<'a>,
        schedule: &'a Schedule,
        meshes: Vec<Option<Mesh>>,
        weights: &[f64],
        sums: PowerSums,
    ) -> Self {
        assert!(sums.points == schedule.points() && sums.coords == what.outputs.len(), "sums of another shape");
        debug_assert!(sums.weight == 0.0 && sums.sums.iter().all(|&s| s == 0.0), "the derived sums start empty");
        let accumulators =
            meshes.iter().flat_map(|_| what.qois.iter().map(|q| Accumulator::new(*q))).collect::<Vec<_>>();
        Tracker {
            what,
            schedule,
            sums,
            weights: weights.to_vec(),
            slots: vec![None; meshes.len()],
            meshes,
            accumulators,
            values: vec![0.0; what.outputs.len()],
            groups: Vec::new(),
        }
    }

    /// The grid points this tracker must see, or None if none.
    pub(crate) fn points(&self, schedule: &Schedule) -> Option<RangeInclusive<usize>> {
        self.what.points(schedule)
    }

    /// Adds run `run`'s state `q` at grid point `point`.
    #[inline]
    pub(crate) fn observe(&mut self, run: usize, point: usize, q: &[f64]) {
        let level = self.schedule.level(point);
        let mesh = self.meshes[run].as_ref();
        if !self.what.outputs.is_empty() {
            for (y, output) in self.values.iter_mut().zip(self.what.outputs) {
                *y = output.value(mesh, level, q);
            }
            let o = self.what.outputs.len();
            let reference = &self.what.reference[point * o..(point + 1) * o];
            self.sums.add_point(point, &self.values, reference, self.weights[run]);
        }
        let k = self.what.qois.len();
        for acc in &mut self.accumulators[run * k..(run + 1) * k] {
            acc.observe(point, level, q, mesh);
        }
    }

    /// Adds one group's lanes at a run of points, as the batch stepper reports them; `runs[b]` maps the batch's
    /// system b to this tracker's run. The group's QoIs are kept in lane form ([`LaneGroup`]), whose values
    /// equal [`Tracker::observe`]'s bit for bit; a group with a run without a mesh goes run by run.
    pub(crate) fn observe_lanes<const N: usize>(&mut self, seen: Observed<'_, N>, runs: &[usize]) {
        let used = seen.used.min(LANES);
        let group = &runs[seen.first..seen.first + used];
        let g = seen.first / LANES;
        if self.groups.len() <= g {
            self.groups.resize_with(g + 1, || GroupState::Unseen);
        }
        if matches!(self.groups[g], GroupState::Unseen) {
            let meshes: Vec<Option<&Mesh>> = group.iter().map(|&r| self.meshes[r].as_ref()).collect();
            self.groups[g] = match LaneMesh::new(&meshes, N) {
                Some(mesh) => {
                    for (lane, &run) in group.iter().enumerate() {
                        self.slots[run] = Some((g, lane));
                    }
                    GroupState::Lanes(Box::new(LaneGroup::new(mesh, self.what.qois)))
                }
                None => GroupState::PerRun,
            };
        }
        match &mut self.groups[g] {
            GroupState::Lanes(lanes) => {
                let o = self.what.outputs.len();
                if o > 0 {
                    for (point, q) in seen.iter() {
                        let at = lanes.series(self.schedule.level(point), q);
                        let reference = &self.what.reference[point * o..(point + 1) * o];
                        for (l, &run) in group.iter().enumerate() {
                            for (y, &output) in self.values.iter_mut().zip(self.what.outputs) {
                                *y = at.value(output, l);
                            }
                            self.sums.add_point(point, &self.values, reference, self.weights[run]);
                        }
                    }
                }
                lanes.observe(self.what.qois, &seen, self.schedule);
            }
            GroupState::PerRun => {
                let mut q = [0.0; N];
                for (point, lanes) in seen.iter() {
                    for (l, &run) in group.iter().enumerate() {
                        for (i, x) in q.iter_mut().enumerate() {
                            *x = lanes[i][l];
                        }
                        self.observe(run, point, &q);
                    }
                }
            }
            GroupState::Unseen => unreachable!("set above"),
        }
    }

    /// Counts a finished run of weight `w` in the derived sums (call once per run that succeeded).
    pub(crate) fn finish(&mut self, w: f64) {
        self.sums.finish_trajectory(w);
    }

    /// The QoI values of run `run`, one per QoI.
    pub(crate) fn qoi_values(&self, run: usize) -> impl Iterator<Item = f64> + '_ {
        let k = self.what.qois.len();
        let lanes = match self.slots[run] {
            Some((g, lane)) => match &self.groups[g] {
                GroupState::Lanes(group) => Some((group, lane)),
                _ => None,
            },
            None => None,
        };
        (0..k).map(move |c| match lanes {
            Some((group, lane)) => group.value(self.what.qois, c, lane),
            None => self.accumulators[run * k + c].value(),
        })
    }
}

//! Streaming the gear quantities and QoIs of many runs at once: the derived outputs' power sums and each
//! run's QoI accumulators, fed point by point by the sampling engine (never a stored path).

use std::ops::RangeInclusive;

use super::{force_of, Accumulator, Mesh, Output, Qoi, Quantity};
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

/// The tracked state of one batch: derived power sums and one accumulator per (run, QoI).
pub(crate) struct Tracker<'a> {
    what: Tracking<'a>,
    schedule: &'a Schedule,
    meshes: Vec<Option<Mesh>>,
    weights: Vec<f64>,
    /// Power sums of the derived outputs about their reference.
    pub sums: PowerSums,
    /// `accumulators[run * qois + k]`.
    accumulators: Vec<Accumulator>,
    values: Vec<f64>,
    /// Each group's meshes in lane form, built on first use.
    lanes: Vec<Option<LaneMesh>>,
}

/// A group's meshes side by side: entry l of each array is lane l's.
struct LaneMesh {
    line: Vec<[f64; LANES]>,
    stiffness: Vec<[f64; LANES]>,
    static_deflection: [f64; LANES],
    static_force: [f64; LANES],
    /// The group's backlash (every run of a problem has the same mesh contact).
    backlash: Option<f64>,
}

impl<'a> Tracker<'a> {
    /// A tracker for runs with these meshes and weights (one each, in batch order).
    pub(crate) fn new(what: Tracking<'a>, schedule: &'a Schedule, meshes: Vec<Option<Mesh>>, weights: &[f64]) -> Self {
        let accumulators =
            meshes.iter().flat_map(|_| what.qois.iter().map(|q| Accumulator::new(*q))).collect::<Vec<_>>();
        Tracker {
            what,
            schedule,
            sums: PowerSums::new(schedule.points(), what.outputs.len()),
            weights: weights.to_vec(),
            meshes,
            accumulators,
            values: vec![0.0; what.outputs.len()],
            lanes: Vec::new(),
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

    /// Adds one group's lanes at a point, as the batch stepper reports them; `runs[b]` maps the batch's
    /// system b to this tracker's run. The mesh quantities are formed lane by lane, in the order
    /// [`Mesh::dte`] uses, so they equal [`Tracker::observe`]'s bit for bit.
    pub(crate) fn observe_lanes<const N: usize>(&mut self, seen: Observed<'_, N>, runs: &[usize]) {
        let used = seen.used.min(LANES);
        let group = &runs[seen.first..seen.first + used];
        if lane_mesh::<N>(&mut self.lanes, &self.meshes, seen.first / LANES, group).is_none() {
            let mut q = [0.0; N];
            for (l, &run) in group.iter().enumerate() {
                for (i, x) in q.iter_mut().enumerate() {
                    *x = seen.lanes[i][l];
                }
                self.observe(run, seen.point, &q);
            }
            return;
        }
        let mesh = self.lanes[seen.first / LANES].as_ref().expect("built above");
        let level = self.schedule.level(seen.point);
        let mut dte = [0.0; LANES];
        for (row, q) in mesh.line.iter().zip(seen.lanes.iter()) {
            for l in 0..LANES {
                dte[l] += row[l] * q[l];
            }
        }
        let stiffness = mesh.stiffness[level];
        let value = |output: Output, l: usize| match output {
            Output::Coordinate(i) => seen.lanes[i][l],
            Output::Dte => dte[l],
            Output::MeshForce => force_of(stiffness[l], dte[l] + mesh.static_deflection[l], mesh.backlash),
        };
        let o = self.what.outputs.len();
        if o > 0 {
            let reference = &self.what.reference[seen.point * o..(seen.point + 1) * o];
            for (l, &run) in group.iter().enumerate() {
                for (y, &output) in self.values.iter_mut().zip(self.what.outputs) {
                    *y = value(output, l);
                }
                self.sums.add_point(seen.point, &self.values, reference, self.weights[run]);
            }
        }
        let k = self.what.qois.len();
        for (c, qoi) in self.what.qois.iter().enumerate() {
            if seen.point < qoi.window.first || seen.point > qoi.window.last {
                continue;
            }
            for (l, &run) in group.iter().enumerate() {
                let acc = &mut self.accumulators[run * k + c];
                match qoi.quantity {
                    Quantity::Statistic { output, .. } => acc.add(value(output, l)),
                    Quantity::DynamicFactor => acc.add(value(Output::MeshForce, l) / mesh.static_force[l]),
                    Quantity::ContactLoss => acc.add_contact(dte[l] + mesh.static_deflection[l] < 0.0),
                }
            }
        }
    }

    /// Counts a finished run of weight `w` in the derived sums (call once per run that succeeded).
    pub(crate) fn finish(&mut self, w: f64) {
        self.sums.finish_trajectory(w);
    }

    /// The QoI values of run `run`, one per QoI.
    pub(crate) fn qoi_values(&self, run: usize) -> impl Iterator<Item = f64> + '_ {
        let k = self.what.qois.len();
        self.accumulators[run * k..(run + 1) * k].iter().map(|a| a.value())
    }
}

/// The meshes of group `g` (its runs `group`) in lane form, built on first use; None if a run has none.
fn lane_mesh<'l, const N: usize>(
    lanes: &'l mut Vec<Option<LaneMesh>>,
    meshes: &[Option<Mesh>],
    g: usize,
    group: &[usize],
) -> Option<&'l LaneMesh> {
    if lanes.len() <= g {
        lanes.resize_with(g + 1, || None);
    }
    if lanes[g].is_none() {
        let meshes: Option<Vec<&Mesh>> = group.iter().map(|&r| meshes[r].as_ref()).collect();
        let meshes = meshes?;
        let levels = meshes[0].stiffness.len();
        let backlash = meshes[0].backlash;
        if meshes.iter().any(|m| m.line.len() != N || m.stiffness.len() != levels || m.backlash != backlash) {
            return None;
        }
        let lane =
            |f: &dyn Fn(&Mesh) -> f64| -> [f64; LANES] { std::array::from_fn(|l| meshes.get(l).map_or(0.0, |m| f(m))) };
        lanes[g] = Some(LaneMesh {
            line: (0..N).map(|i| lane(&|m| m.line[i])).collect(),
            stiffness: (0..levels).map(|v| lane(&|m| m.stiffness[v])).collect(),
            static_deflection: lane(&|m| m.static_deflection),
            static_force: lane(&|m| m.static_force),
            backlash,
        });
    }
    lanes[g].as_ref()
}

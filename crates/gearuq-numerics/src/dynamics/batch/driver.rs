//! The accumulation driver: the stepping plan of a schedule ([`StepPlan`]), the time tiles, the groups of a
//! batch, and the kernel that runs each tile (the instruction set chosen for the batch: see [`super::isa`]).

use super::dispatch::group_tile;
use super::isa::{active_isa, Kernel};
use super::lanes::{Aligned, Coords, Group, LANES};
use super::powers::add_traced_powers;
use super::Stepper;
use crate::dynamics::backlash::MAX_CONTACT_SOLVES;
use crate::dynamics::{DynamicsError, Schedule};
use std::ops::{Range, RangeInclusive};

/// Which operators each step uses, precomputed once per schedule.
#[derive(Debug, Clone)]
pub struct StepPlan {
    /// `pair[j]`: the level pair of the step from point j to j + 1 (`from * levels + to`).
    pub pair: Vec<u16>,
    /// `to[j]`: the level at point j + 1.
    pub to: Vec<u16>,
    /// Maximal runs of steps with the same level pair: their operators stay in registers.
    segments: Vec<Segment>,
}

/// Steps `start..end` all use level pair `pair` (destination level `to`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Segment {
    pub(super) start: usize,
    pub(super) end: usize,
    pub(super) pair: u16,
    pub(super) to: u16,
}

/// One time tile, as the kernels see it: steps `start..end` (their points go to `lane_sums[0..]`, point
/// `start + 1` first), the plan's segments from the one holding step `start` on, the reference trajectory by
/// point, and `a2 / 2`.
#[derive(Clone, Copy)]
pub(super) struct Tile<'a, const N: usize> {
    pub(super) segments: &'a [Segment],
    pub(super) start: usize,
    pub(super) end: usize,
    pub(super) reference: &'a [[f64; N]],
    pub(super) half_a2: f64,
}

impl<'a, const N: usize> Tile<'a, N> {
    /// Each segment that crosses the tile, with its steps inside the tile.
    pub(super) fn runs(self) -> impl Iterator<Item = (&'a Segment, Range<usize>)> {
        let Tile { segments, start, end, .. } = self;
        segments
            .iter()
            .take_while(move |seg| seg.start < end)
            .map(move |seg| (seg, seg.start.max(start)..seg.end.min(end)))
    }
}

impl StepPlan {
    /// The plan of `schedule` for systems with `levels` stiffness levels.
    pub fn new(schedule: &Schedule, levels: usize) -> Self {
        let pair: Vec<u16> =
            (0..schedule.steps).map(|j| (schedule.level(j) * levels + schedule.level(j + 1)) as u16).collect();
        let to: Vec<u16> = (0..schedule.steps).map(|j| schedule.level(j + 1) as u16).collect();
        let mut segments: Vec<Segment> = Vec::new();
        for j in 0..schedule.steps {
            match segments.last_mut() {
                Some(seg) if seg.pair == pair[j] => seg.end = j + 1,
                _ => segments.push(Segment { start: j, end: j + 1, pair: pair[j], to: to[j] }),
            }
        }
        StepPlan { pair, to, segments }
    }

    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.pair.len()
    }
}

/// Steps per time tile: every group of a batch crosses one tile before the next, so the tile's per-lane power
/// sums (16 points x 4 powers x N x 8 lanes) stay in cache instead of streaming megabytes per system.
const TILE_STEPS: usize = 16;

/// Groups whose power sums are added together from their traces ([`add_traced_powers`]): each tile's
/// sums are loaded and stored once per bunch instead of once per group. The traces (4 x 16 x 512 bytes for the
/// gear) and the tile's sums (32 KB) overflow a 32 KB first-level cache into the second, which costs nothing
/// measurable: with them the pass is bound by its multiplies (docs/PERFORMANCE.md has the bunch and tile sizes
/// tried, within the noise of one another from 4 groups on).
const BUNCH: usize = 4;

/// Which form of the step a batch uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Form {
    /// The split form when every system of the batch has one, the dense form otherwise.
    Best,
    /// Always the dense form (tests).
    #[cfg_attr(not(test), allow(dead_code))]
    Dense,
}

/// Integrates every system of a batch over the whole schedule, adding `w_s (q_s - reference)^k` into `sums`
/// (layout of [`crate::uq::statistics::PowerSums`]), and returns each system's outcome.
///
/// Systems are packed [`LANES`] to a group; each lane accumulates on its own within a time tile and the lanes
/// are added in lane order at the tile's end. The sums thus depend only on the batch (its systems and their
/// order), never on threads; and since every multiply-add is an explicit fused one, not on the instruction set.
/// A system that diverges has added a partial, meaningless contribution: the caller fails the whole run.
///
/// The kernel is the one for [`active_isa`], read once at the start of the call.
pub fn accumulate_batch<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: &mut [f64],
) -> Vec<Result<(), DynamicsError>> {
    let kernel = Kernel::for_isa(active_isa()).expect("the active instruction set runs on this CPU");
    accumulate_batch_with(steppers, weights, plan, reference, sums, kernel, Form::Best)
}

/// One group's states at consecutive grid points, as a traced batch reports them: one call per group and time
/// tile (not per point), so an observer pays its per-call work once for the tile's points.
pub struct Observed<'a, const N: usize> {
    /// The index in the batch of the group's first system: lane l is system `first + l`.
    pub first: usize,
    /// How many lanes hold a system.
    pub used: usize,
    /// The first grid point: row k is point `start + k`.
    pub start: usize,
    /// The dynamic component q at each point: `rows[k][i][l]` is coordinate i of lane l's system.
    rows: &'a [Coords<N>],
}

impl<'a, const N: usize> Observed<'a, N> {
    /// The grid points reported (at least one).
    pub fn points(&self) -> Range<usize> {
        self.start..self.start + self.rows.len()
    }

    /// The state at point `point` (one of [`Observed::points`]): `[i][l]` is coordinate i of lane l.
    #[inline(always)]
    pub fn lanes(&self, point: usize) -> &'a [[f64; LANES]; N] {
        &self.rows[point - self.start].0
    }

    /// The states at [`Observed::points`], in order.
    pub(super) fn states(&self) -> &'a [Coords<N>] {
        self.rows
    }

    /// Each point reported, in order, with its state.
    pub fn iter(&self) -> impl Iterator<Item = (usize, &'a [[f64; LANES]; N])> + 'a {
        let start = self.start;
        self.rows.iter().enumerate().map(move |(k, row)| (start + k, &row.0))
    }
}

/// An observer of a traced batch, and the grid points it wants to see.
pub type Observer<'a, const N: usize> = (RangeInclusive<usize>, &'a mut dyn FnMut(Observed<'_, N>));

/// [`accumulate_batch`], also handing each group's state at every point of `observer.0` to `observer.1`
/// (derived outputs, quantities of interest), a tile's wanted points of one group in one call. The power sums
/// and outcomes are bit for bit those of [`accumulate_batch`]: tiles with a wanted point run the same kernels
/// with one extra store per step (none with sums: the groups store every step's state for them anyway).
pub fn accumulate_batch_observed<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: &mut [f64],
    observer: Observer<'_, N>,
) -> Vec<Result<(), DynamicsError>> {
    let kernel = Kernel::for_isa(active_isa()).expect("the active instruction set runs on this CPU");
    run_batch(steppers, weights, plan, reference, Some(sums), kernel, Form::Best, Some(observer))
}

/// Integrates every system of a batch, handing each group's states to `observer` as
/// [`accumulate_batch_observed`] does, without power sums: for a caller that reduces the observed states
/// itself (adaptive collocation). The states and outcomes are bit for bit those of
/// [`accumulate_batch_observed`] (the sums never feed back into the step); the kernels skip the sums' four
/// multiply-adds per coordinate and step, and the driver their traces, pass, per-lane buffer and reduction.
pub fn trace_batch<const N: usize>(
    steppers: &[Stepper<N>],
    plan: &StepPlan,
    observer: Observer<'_, N>,
) -> Vec<Result<(), DynamicsError>> {
    let kernel = Kernel::for_isa(active_isa()).expect("the active instruction set runs on this CPU");
    trace_batch_with(steppers, plan, observer, kernel, Form::Best)
}

/// [`trace_batch`] with the kernel and the form chosen (tests compare it with the summing path).
pub(super) fn trace_batch_with<const N: usize>(
    steppers: &[Stepper<N>],
    plan: &StepPlan,
    observer: Observer<'_, N>,
    kernel: Kernel,
    form: Form,
) -> Vec<Result<(), DynamicsError>> {
    let weights = vec![0.0; steppers.len()];
    // Never read: no power sums are taken (zero-filled allocations are pages mapped on first touch, so it
    // costs no memory traffic).
    let reference = vec![0.0; (plan.steps() + 1) * N];
    run_batch(steppers, &weights, plan, &reference, None, kernel, form, Some(observer))
}

/// [`accumulate_batch`] with the kernel and the form chosen (tests compare them). A kernel this CPU cannot run
/// falls back to the portable one.
pub(super) fn accumulate_batch_with<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: &mut [f64],
    kernel: Kernel,
    form: Form,
) -> Vec<Result<(), DynamicsError>> {
    run_batch(steppers, weights, plan, reference, Some(sums), kernel, form, None)
}

/// The batch loop of [`accumulate_batch_with`], traced for an observer when there is one; without `sums`, the
/// kernels skip the power sums. With sums, the groups run those kernels too, traced, and their sums are added
/// [`BUNCH`] groups at a time from the traces: the bits of the kernels' own sums, group by group, which only the
/// tests still run.
#[allow(clippy::too_many_arguments)]
pub(super) fn run_batch<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: Option<&mut [f64]>,
    kernel: Kernel,
    form: Form,
    observer: Option<Observer<'_, N>>,
) -> Vec<Result<(), DynamicsError>> {
    run_batch_bunched(steppers, weights, plan, reference, sums, kernel, form, observer, BUNCH)
}

/// [`run_batch`] with a batch's power sums added `bunch` groups at a time; 1 leaves them to the kernels, group
/// by group (tests compare the two: the same bits).
#[allow(clippy::too_many_arguments)]
pub(super) fn run_batch_bunched<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: Option<&mut [f64]>,
    kernel: Kernel,
    form: Form,
    mut observer: Option<Observer<'_, N>>,
    bunch: usize,
) -> Vec<Result<(), DynamicsError>> {
    let steps = plan.steps();
    let points = steps + 1;
    assert!(reference.len() == points * N, "the reference does not fit the schedule");
    assert!(sums.as_ref().is_none_or(|s| s.len() == points * 4 * N), "the sums do not fit the schedule");
    assert_eq!(steppers.len(), weights.len());
    if steppers.is_empty() {
        return Vec::new();
    }
    let half_a2 = steppers[0].half_a2;
    // One form for the whole batch: the sums of a batch must not depend on which other systems it holds.
    let split = form == Form::Best && steppers.iter().all(|s| s.split.is_some());
    // A backlash batch runs in the split form whatever the form asked (its steppers all have one).
    let contact = steppers[0].contact.is_some();
    assert!(steppers.iter().all(|s| s.contact.is_some() == contact), "a batch mixes linear and backlash meshes");
    let split = split || contact;
    if !split {
        // A split stepper builds its dense operators only now; one that fails (a singular level the split
        // form did not see) is left out: its lane runs another system's operators with weight 0.
        let failed: Vec<Option<DynamicsError>> = steppers.iter().map(|s| s.dense().err()).collect();
        if let Some(stand_in) = failed.iter().position(Option::is_none) {
            if failed.iter().any(Option::is_some) {
                let kept: Vec<Stepper<N>> = failed
                    .iter()
                    .zip(steppers)
                    .map(|(f, s)| if f.is_some() { &steppers[stand_in] } else { s }.clone())
                    .collect();
                let kept_weights: Vec<f64> =
                    failed.iter().zip(weights).map(|(f, &w)| if f.is_some() { 0.0 } else { w }).collect();
                let outcomes =
                    run_batch_bunched(&kept, &kept_weights, plan, reference, sums, kernel, form, observer, bunch);
                return outcomes.into_iter().zip(failed).map(|(o, f)| f.map_or(o, Err)).collect();
            }
        } else {
            return failed.into_iter().flatten().map(Err).collect();
        }
    }
    let (reference, _) = reference.as_chunks::<N>();
    let mut rows = sums.map(|s| s.as_chunks_mut::<N>().0);
    let mut groups: Vec<Group<N>> =
        steppers.chunks(LANES).zip(weights.chunks(LANES)).map(|(s, w)| Group::new(s, w, split, contact)).collect();
    if let Some(rows) = rows.as_deref_mut() {
        for (s, &w) in steppers.iter().zip(weights) {
            let block: &mut [[f64; N]] = &mut rows[..4];
            for i in 0..N {
                let d = s.initial_displacement[i] - reference[0][i];
                block[0][i] += w * d;
                block[1][i] += w * d * d;
                block[2][i] += w * d * d * d;
                block[3][i] += w * d * d * d * d;
            }
        }
    }
    if let Some((wanted, observe)) = observer.as_mut() {
        if wanted.contains(&0) {
            for (g, group) in groups.iter().enumerate() {
                let rows = std::slice::from_ref(&group.state.u);
                observe(Observed { first: g * LANES, used: group.used, start: 0, rows });
            }
        }
    }
    // The kernels' per-lane sums: none for a batch without sums. A batch with sums runs its groups without
    // them, traced, and adds them a bunch of groups at a time ([`add_traced_powers`]); a backlash group's
    // kernels skip them when handed no buffer, as the linear ones do without `SUMS`.
    let summed = rows.is_some();
    let bunched = bunch > 1 && rows.is_some();
    let mut lane_sums = vec![Aligned([[[0.0; LANES]; N]; 4]); if summed { TILE_STEPS } else { 0 }];
    let step_tile = if summed && !bunched { group_tile::<N, true> } else { group_tile::<N, false> };
    let traced_groups = if bunched { bunch } else { observer.is_some() as usize };
    let mut traces = vec![vec![Aligned([[0.0; LANES]; N]); TILE_STEPS]; traced_groups];
    let mut tile_start = 0;
    while tile_start < steps {
        let tile_end = (tile_start + TILE_STEPS).min(steps);
        let first = plan.segments.partition_point(|seg| seg.end <= tile_start);
        let segments = &plan.segments[first..];
        let tile = Tile { segments, start: tile_start, end: tile_end, reference, half_a2 };
        if rows.is_some() && !bunched {
            for block in lane_sums.iter_mut() {
                **block = [[[0.0; LANES]; N]; 4];
            }
        }
        // Points tile_start + 1 ..= tile_end are this tile's; it is traced if the observer wants one of them.
        let traced = match &observer {
            Some((wanted, _)) => !wanted.is_empty() && *wanted.start() <= tile_end && *wanted.end() > tile_start,
            None => false,
        };
        let mut observed = |g: usize, group: &Group<N>, trace: &[Coords<N>]| {
            let (wanted, observe) = observer.as_mut().expect("a traced tile has an observer");
            // The tile's wanted points, one call for all: row k of the trace is point tile_start + 1 + k.
            let start = (*wanted.start()).max(tile_start + 1);
            let last = (*wanted.end()).min(tile_end);
            let rows = &trace[start - tile_start - 1..last - tile_start];
            observe(Observed { first: g * LANES, used: group.used, start, rows });
        };
        if bunched {
            let points = &reference[tile_start + 1..=tile_end];
            let lane_sums = &mut lane_sums[..tile_end - tile_start];
            for (b, bunch_groups) in groups.chunks_mut(bunch).enumerate() {
                for (group, trace) in bunch_groups.iter_mut().zip(traces.iter_mut()) {
                    step_tile(group, tile, &mut Vec::new(), trace, kernel);
                }
                if traced {
                    // Each group's states as it would have seen them tile by tile: calls in group order.
                    for (k, (group, trace)) in bunch_groups.iter().zip(&traces).enumerate() {
                        observed(b * bunch + k, group, trace);
                    }
                }
                let traces = &traces[..bunch_groups.len()];
                if b == 0 {
                    add_traced_powers::<N, true>(bunch_groups, traces, points, lane_sums, kernel);
                } else {
                    add_traced_powers::<N, false>(bunch_groups, traces, points, lane_sums, kernel);
                }
            }
        } else {
            for (g, group) in groups.iter_mut().enumerate() {
                if traced {
                    step_tile(group, tile, &mut lane_sums, &mut traces[0], kernel);
                    observed(g, group, &traces[0]);
                } else {
                    step_tile(group, tile, &mut lane_sums, &mut Vec::new(), kernel);
                }
            }
        }
        if let Some(rows) = rows.as_deref_mut() {
            for (offset, block) in lane_sums[..tile_end - tile_start].iter().enumerate() {
                let point = tile_start + 1 + offset;
                for (power, row) in block.iter().enumerate() {
                    let target = &mut rows[4 * point + power];
                    for i in 0..N {
                        target[i] += row[i].iter().sum::<f64>();
                    }
                }
            }
        }
        tile_start = tile_end;
    }
    let mut outcomes = Vec::with_capacity(steppers.len());
    for (g, group) in groups.iter().enumerate() {
        let state = &group.state;
        for l in 0..group.used {
            let bound = steppers[g * LANES + l].bound;
            let mut worst = (0..N).map(|i| state.peak[i][l]).fold(0.0_f64, f64::max);
            // The running peak skips NaN, so a NaN that appeared along the way is caught through the final state.
            if (0..N).any(|i| !state.u[i][l].is_finite() || !state.v[i][l].is_finite()) {
                worst = f64::NAN;
            }
            outcomes.push(if state.unsettled[l] != 0 {
                Err(DynamicsError::ContactUnsettled { step: state.unsettled[l], solves: MAX_CONTACT_SOLVES })
            } else if worst.is_finite() && worst <= bound {
                Ok(())
            } else {
                Err(DynamicsError::Diverged { step: steps, magnitude: worst, bound })
            });
        }
    }
    outcomes
}

//! The common case of a box's sums, a traced tile at a time: the gear's eight coordinates as the assessed
//! columns (no derived output) and one germ. [`Acc::add_rows`] takes one point per call through the
//! observer, and that per-point work (the call, the rows stored as deviations and loaded again, the branches
//! per lane) cost several times the kernel's own steps. Here one call takes every point of a tile, through
//! the batch kernel's [`add_deviation_moments`] (the Kronrod weights first, the germ's Gauss weights second,
//! the outer nodes' lanes raising the peaks).
//!
//! The operations are [`Acc::add_rows`]' in its order: each sum takes the lanes in lane order, `d = x - r`,
//! `w d` and `w d d` added (plain multiplies and adds), lanes of Gauss weight zero skipped, the outer lanes
//! raising the columns' peaks. So the bits are the same (`tile::tests::a_tile_gives_the_point_by_point_bits`).

use super::evaluate::Acc;
use super::reduce::GroupWeights;
use super::Context;
use crate::dynamics::batch::{add_deviation_moments, DeviationSums, LaneWeights, Observed};

/// The gear's coordinates: the assessed columns of the fast path.
pub(super) const GEAR: usize = 8;

impl Context<'_> {
    /// Whether a box's sums can go a tile at a time: the gear's eight coordinates in order, no derived output,
    /// one germ.
    pub(super) fn adds_tiles(&self) -> bool {
        self.columns == GEAR
            && self.request.outputs.is_empty()
            && self.problem.inputs.len() == 1
            && self.problem.outputs.iter().enumerate().all(|(c, &i)| c == i)
    }
}

impl Acc {
    /// Adds the group's states at the points `seen` reports into the sums, as [`Acc::add_rows`] point after
    /// point would. With `overwrite` (the box's first group) the sums are written as if they held zeros. Only
    /// for a context that [`Context::adds_tiles`] (so `N` is the gear's eight).
    pub(super) fn add_tile<const N: usize>(
        &mut self,
        ctx: &Context,
        seen: &Observed<'_, N>,
        weights: &GroupWeights,
        overwrite: bool,
    ) {
        debug_assert!(ctx.adds_tiles());
        let used = weights.used();
        let points = seen.points();
        let at = points.start * GEAR..points.end * GEAR;
        let reference = ctx.reference[at.clone()].as_chunks::<GEAR>().0;
        let [k1, k2, g1, g2] =
            [&mut self.k1, &mut self.k2, &mut self.g1[0], &mut self.g2[0]].map(|s| s[at.clone()].as_chunks_mut().0);
        let lanes =
            LaneWeights { first: &weights.kronrod[..used], second: &weights.gauss[0][..used], peaks: &weights.outer };
        let peak = (&mut self.peak[..]).try_into().expect("eight columns");
        let sums = DeviationSums { first: (k1, k2), second: (g1, g2), peak };
        add_deviation_moments(seen, reference, &lanes, sums, overwrite);
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::super::evaluate::Node;
    use super::super::reduce::gather_rows;
    use super::super::{Context, Integration, Settings};
    use super::*;
    use crate::dynamics::batch::{trace_batch, Stepper, LANES};
    use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
    use crate::uq::qoi::Request;
    use crate::uq::sampling::{model_at, Model};
    use crate::uq::{Distribution, Problem};

    /// A tile at a time gives [`Acc::add_rows`]' sums and peaks point by point, bit for bit, on the states of a
    /// real traced batch of 13 nodes (a full group writing over stale sums, NaN and zeros of both signs among
    /// them, then a part-filled group adding), with lanes of Gauss weight zero and outer lanes. (The kernel's
    /// own paths, NaN states among them, are pinned in `dynamics::batch::deviations`.)
    #[test]
    fn a_tile_gives_the_point_by_point_bits() {
        let base = ParameterSet::guerine2015();
        let sched = schedule(&base, TimeGrid { mesh_periods: 2, steps_per_period: 40 });
        let inputs = [Distribution::Normal { mean: 1.0, std: 0.1 }];
        let model = GearModel::linear(base.clone(), vec![Parameter::WheelRadius]);
        let all: Vec<usize> = (0..GEAR).collect();
        let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &all };
        let settings = Settings { tolerance: 1e-3, max_runs: 20_000 };
        let ctx = Context::new(&problem, settings, &Request::default(), Integration::Batch).unwrap();
        assert!(ctx.adds_tiles());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let nodes: Vec<Node> = (0..13)
            .map(|index| Node {
                index,
                values: problem.values_at(&[rng.random::<f64>() * 4.0 - 2.0]),
                wk: rng.random::<f64>(),
                gk: vec![if index % 3 == 1 { 0.0 } else { rng.random::<f64>() }],
                outer: index % 2 == 0,
            })
            .collect();
        let steppers: Vec<Stepper<GEAR>> = nodes
            .iter()
            .map(|n| match model_at(&problem, &n.values).unwrap() {
                Model::Linear(s) => Stepper::new(&s, &sched).unwrap(),
                Model::Backlash(_) => unreachable!("a linear mesh"),
            })
            .collect();
        let groups: Vec<GroupWeights> =
            nodes.chunks(LANES).map(|g| GroupWeights::new(&g.iter().collect::<Vec<_>>())).collect();
        let mut by_point = Acc::new(ctx.entries, 1, GEAR);
        let mut by_tile = Acc::new(ctx.entries, 1, GEAR);
        let stale = [f64::NAN, -0.0, 0.0, 3.5, -1e300];
        for acc in [&mut by_point, &mut by_tile] {
            for sums in [&mut acc.k1, &mut acc.k2, &mut acc.g1[0], &mut acc.g2[0]] {
                sums.iter_mut().enumerate().for_each(|(e, x)| *x = stale[e % stale.len()]);
            }
        }
        let mut rows = vec![0.0; LANES * GEAR];
        let mut calls = 0;
        let mut observe = |seen: Observed<'_, GEAR>| {
            let weights = &groups[seen.first / LANES];
            let overwrite = seen.first == 0;
            for (point, lanes) in seen.iter() {
                gather_rows(lanes, &all, seen.used, &mut rows);
                by_point.add_rows(&ctx, point, weights, &mut rows, overwrite);
            }
            by_tile.add_tile(&ctx, &seen, weights, overwrite);
            calls += 1;
        };
        let observer = (0..=sched.steps, &mut observe as &mut dyn FnMut(Observed<'_, GEAR>));
        assert!(trace_batch(&steppers, &ctx.plan, observer).iter().all(Result::is_ok));
        assert!(calls > 2 * 2, "several tiles of two groups");
        let bits = |acc: &Acc| -> Vec<u64> {
            let all = acc.k1.iter().chain(&acc.k2).chain(&acc.g1[0]).chain(&acc.g2[0]).chain(&acc.peak);
            all.map(|x| x.to_bits()).collect()
        };
        assert_eq!(bits(&by_point), bits(&by_tile));
        assert!(by_tile.k1.iter().chain(&by_tile.g2[0]).all(|x| x.is_finite()), "every entry written");
        assert!(by_tile.peak.iter().all(|&p| p > 0.0));
    }
}

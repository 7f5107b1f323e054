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
//!
//! Such a box, its fifteen nodes in one batch, is also finished a tile at a time ([`Streamed`]): its sums hold
//! one tile instead of the whole path (2.5 MB for the paper's grid), and once the tile's last lane group is
//! added, the tile's part of the leaf is written (f32 moments, Gauss-Kronrod differences, the germ's norms
//! continued entry after entry), as [`Acc::finish`] would write it from the whole box's sums
//! (`tile::tests::a_streamed_box_gives_the_whole_box_leaf`).

use super::evaluate::{add_differences, Acc};
use super::reduce::GroupWeights;
use super::Context;
use crate::dynamics::batch::{add_deviation_moments, DeviationSums, LaneWeights, Observed};

/// The gear's coordinates: the assessed columns of the fast path.
pub(super) const GEAR: usize = 8;

/// Points a tile's sums hold at first: the batch kernel's tile (they grow if a tile is longer).
pub(super) const TILE_POINTS: usize = 16;

/// A box's leaf vectors written tile after tile as its sums fill: its f32 Kronrod moments and Gauss-Kronrod
/// differences, and the germ's difference norms so far (the entries in order, as [`add_differences`] over the
/// whole box takes them).
pub(super) struct Streamed {
    pub(super) k1: Vec<f32>,
    pub(super) k2: Vec<f32>,
    pub(super) d1: Vec<f32>,
    pub(super) d2: Vec<f32>,
    pub(super) norms: (f64, f64),
    /// Which columns enter the error estimate ([`Context::governs`]).
    pub(super) governed: Vec<bool>,
}

impl Streamed {
    /// Hands the vectors back for other leaves (a broken box's).
    pub(super) fn give_back(self, ctx: &Context) {
        for v in [self.k1, self.k2, self.d1, self.d2] {
            ctx.spare_leaf.give(v);
        }
    }
}

impl Context<'_> {
    /// Whether a box's sums can go a tile at a time: the gear's eight coordinates in order, no derived output,
    /// one germ.
    pub(super) fn adds_tiles(&self) -> bool {
        self.columns == GEAR
            && self.request.outputs.is_empty()
            && self.problem.inputs.len() == 1
            && self.problem.outputs.iter().enumerate().all(|(c, &i)| c == i)
    }

    /// Whether a box is finished a tile at a time, its sums holding one tile: its sums go a tile at a time,
    /// and its nodes run in one batch of the kernel (the gear's, one germ: fifteen nodes).
    pub(super) fn streams_boxes(&self) -> bool {
        self.adds_tiles() && self.integration == super::Integration::Batch && self.problem.system.dof() == GEAR
    }
}

impl Acc {
    /// Sums of one tile for a box finished a tile at a time ([`Context::streams_boxes`]), and its leaf's
    /// vectors (every entry written by the tiles before any is read).
    pub(super) fn streamed(ctx: &Context) -> Self {
        let spare = &ctx.spare_leaf;
        let entries = ctx.entries;
        let streamed = Streamed {
            k1: spare.to_overwrite(entries),
            k2: spare.to_overwrite(entries),
            d1: spare.to_overwrite(entries),
            d2: spare.to_overwrite(entries),
            norms: (0.0, 0.0),
            governed: (0..ctx.columns).map(|c| ctx.governs(c)).collect(),
        };
        let tile = || vec![0.0; TILE_POINTS * ctx.columns];
        Acc {
            k1: tile(),
            k2: tile(),
            g1: vec![tile()],
            g2: vec![tile()],
            // Neither the node-by-node row nor the groups' rows: the tiles go through `add_tile`.
            row: Vec::new(),
            rows: Vec::new(),
            qoi: Vec::new(),
            failures: Vec::new(),
            peak: vec![0.0; ctx.columns],
            unwritten: false,
            streamed: Some(streamed),
        }
    }

    /// Adds the group's states at the points `seen` reports into the sums, as [`Acc::add_rows`] point after
    /// point would. With `overwrite` (the box's first group, or a streamed box's first group at every tile)
    /// the sums are written as if they held zeros. Only for a context that [`Context::adds_tiles`] (so `N` is
    /// the gear's eight).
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
        let reference = ctx.reference[points.start * GEAR..points.end * GEAR].as_chunks::<GEAR>().0;
        // A streamed box's sums hold the tile alone, from its first point.
        let first = if self.streamed.is_some() { points.start } else { 0 };
        let at = (points.start - first) * GEAR..(points.end - first) * GEAR;
        if self.k1.len() < at.end {
            for sums in [&mut self.k1, &mut self.k2, &mut self.g1[0], &mut self.g2[0]] {
                sums.resize(at.end, 0.0);
            }
        }
        let [k1, k2, g1, g2] =
            [&mut self.k1, &mut self.k2, &mut self.g1[0], &mut self.g2[0]].map(|s| s[at.clone()].as_chunks_mut().0);
        let lanes =
            LaneWeights { first: &weights.kronrod[..used], second: &weights.gauss[0][..used], peaks: &weights.outer };
        let peak = (&mut self.peak[..]).try_into().expect("eight columns");
        let sums = DeviationSums { first: (k1, k2), second: (g1, g2), peak };
        add_deviation_moments(seen, reference, &lanes, sums, overwrite);
    }

    /// Finishes the leaf at `points` from the tile's sums (every group added): its f32 moments, its
    /// Gauss-Kronrod differences and the germ's norms continued, as [`Acc::finish`] over the whole box would
    /// write and take them. Only for a streamed box ([`Acc::streamed`]).
    pub(super) fn finish_tile(&mut self, points: std::ops::Range<usize>) {
        let leaf = self.streamed.as_mut().expect("a streamed box");
        let n = (points.end - points.start) * GEAR;
        let at = points.start * GEAR..points.end * GEAR;
        let (k1, k2) = (&self.k1[..n], &self.k2[..n]);
        let (d1, d2) = (&mut leaf.d1[at.clone()], &mut leaf.d2[at.clone()]);
        leaf.norms =
            add_differences((k1, k2), (&self.g1[0][..n], &self.g2[0][..n]), &leaf.governed, (d1, d2), true, leaf.norms);
        for (x, &k) in leaf.k1[at.clone()].iter_mut().zip(k1) {
            *x = k as f32;
        }
        for (x, &k) in leaf.k2[at].iter_mut().zip(k2) {
            *x = k as f32;
        }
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
    use crate::dynamics::Schedule;
    use crate::model::GearModel;
    use crate::uq::qoi::Request;
    use crate::uq::sampling::{model_at, Model};
    use crate::uq::test_gear::{paper_gear, ALL_COORDINATES, RADIUS_AT_10_PERCENT};
    use crate::uq::Problem;

    const SETTINGS: Settings = Settings { tolerance: 1e-3, max_runs: 20_000 };

    /// The paper's case at 10 %, its eight coordinates assessed.
    fn problem<'a>(model: &'a GearModel, sched: &'a Schedule) -> Problem<'a> {
        Problem { system: model, inputs: &RADIUS_AT_10_PERCENT, schedule: sched, outputs: &ALL_COORDINATES }
    }

    /// A tile at a time gives [`Acc::add_rows`]' sums and peaks point by point, bit for bit, on the states of a
    /// real traced batch of 13 nodes (a full group writing over stale sums, NaN and zeros of both signs among
    /// them, then a part-filled group adding), with lanes of Gauss weight zero and outer lanes. (The kernel's
    /// own paths, NaN states among them, are pinned in `dynamics::batch::deviations`.)
    #[test]
    fn a_tile_gives_the_point_by_point_bits() {
        let (model, sched) = paper_gear(1);
        let problem = problem(&model, &sched);
        let ctx = Context::new(&problem, SETTINGS, &Request::default(), Integration::Batch).unwrap();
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
                gather_rows(lanes, &ALL_COORDINATES, seen.used, &mut rows);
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

    /// A box finished a tile at a time gives the leaf of the whole box's sums, bit for bit: moments,
    /// differences, the germ's norms and the peaks, for an inner box and one in the outer band, on the paper's
    /// 100 mesh periods, each box's vectors taken over from an earlier leaf.
    #[test]
    fn a_streamed_box_gives_the_whole_box_leaf() {
        use super::super::evaluate::Evaluated;
        let (model, sched) = paper_gear(100);
        let problem = problem(&model, &sched);
        let ctx = Context::new(&problem, SETTINGS, &Request::default(), Integration::Batch).unwrap();
        assert!(ctx.streams_boxes());
        for germ in [vec![(-0.5, 1.0)], vec![(4.0, 8.0)]] {
            // Vectors an earlier leaf left (NaN and zeros of both signs), for both boxes to write over.
            let stale = [f32::NAN, -0.0, 0.0, 2.5];
            for _ in 0..8 {
                ctx.spare_leaf.give((0..ctx.entries).map(|e| stale[e % stale.len()]).collect());
            }
            let leaf = |acc: Acc| match ctx.evaluate_with(&germ, &crate::uq::Unattended, acc).unwrap() {
                Evaluated::Leaf(leaf) => leaf,
                Evaluated::Broken(_) => panic!("the box {germ:?} broke"),
            };
            let (streamed, whole) = (leaf(Acc::streamed(&ctx)), leaf(Acc::new(ctx.entries, 1, GEAR)));
            let f32_bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for (a, b, what) in [
                (&streamed.k1, &whole.k1, "k1"),
                (&streamed.k2, &whole.k2, "k2"),
                (&streamed.d1, &whole.d1, "d1"),
                (&streamed.d2, &whole.d2, "d2"),
            ] {
                assert_eq!(f32_bits(a), f32_bits(b), "{what} of {germ:?}");
            }
            let norm_bits = |v: &[(f64, f64)]| v.iter().map(|(a, b)| (a.to_bits(), b.to_bits())).collect::<Vec<_>>();
            assert_eq!(norm_bits(&streamed.per_germ), norm_bits(&whole.per_germ), "{germ:?}");
            let peak_bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(peak_bits(&streamed.peak), peak_bits(&whole.peak), "{germ:?}");
            assert!(streamed.d1.iter().any(|&d| d > 0.0) && streamed.per_germ[0].0 > 0.0);
            assert_eq!(streamed.peak.iter().any(|&p| p > 0.0), germ[0].0 >= 4.0, "outer nodes raise the peaks");
        }
    }
}

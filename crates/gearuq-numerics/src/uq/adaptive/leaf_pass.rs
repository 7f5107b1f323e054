//! The assessment's one pass over the leaves' Gauss-Kronrod differences: each leaf's weighted differences
//! added into the pointwise bounds E1, E2 and, from the same reads, the leaf's norms (its indicator's mean and
//! std parts). The two were separate passes, each reading every leaf's `d1`, `d2` from memory (about 18 MB a
//! pass at 28 leaves, more than the caches hold together with the rest).
//!
//! The bits are those of the two passes: each entry's bound takes the leaves in order ([`add_leaf_bounds`]
//! entry by entry), and each leaf's norms take the entries in order ([`leaf_norms`] continued run after run
//! from the sums it left). The entries are cut into one run of whole points per part (one part per thread);
//! part `t` continues a leaf's norms from where part `t - 1` left them, so it follows the part before by a few
//! leaves ([`LEAVES_AT_ONCE`]), handed on through a channel. Within a part, a few leaves go together over short
//! stretches of points, so a stretch's bounds, global sums and weights stay in the core's own caches while
//! those leaves' differences stream past.

use std::sync::mpsc::{channel, Receiver, Sender};

use super::norms::{add_leaf_bounds, add_leaves_eight, leaf_norms};

/// The column count of the gear's coordinates, which [`add_leaves_eight`] takes a few leaves at a time.
const EIGHT: usize = 8;

/// Leaves taken together over each stretch, and handed on to the next part together.
const LEAVES_AT_ONCE: usize = 4;

/// Points in a stretch: its bounds, global sums and weights stay in cache while the leaves pass over it.
const STRETCH_POINTS: usize = 256;

/// A leaf's probability and its differences `d1`, `d2` (the entries' `sum_k |K1 - G1_k|`, `sum_k |K2 - G2_k|`).
pub(super) type Differences<'a> = (f64, &'a [f32], &'a [f32]);

/// A leaf's squared norms per column: its mean part and its linearised std part (see [`leaf_norms`]).
pub(super) type LeafNorms = (Vec<f64>, Vec<f64>);

/// What every part reads: the leaves and the assessment's global sums and std weights.
struct Shared<'a> {
    leaves: &'a [Differences<'a>],
    s1: &'a [f64],
    weight: &'a [f64],
    columns: usize,
}

/// One part: its run of entries `at` and its share of the bounds there.
struct Part<'a> {
    at: std::ops::Range<usize>,
    e1: &'a mut [f64],
    e2: &'a mut [f64],
}

/// Adds every leaf's weighted differences into `e1`, `e2` (each entry taking the leaves in order) and returns
/// each leaf's norms over the `columns` columns, as [`add_leaf_bounds`] and [`leaf_norms`] over the whole
/// vectors would, bit for bit, with `parts` parts run in parallel (any count gives the same bits).
pub(super) fn bounds_and_norms(
    leaves: &[Differences],
    (s1, weight): (&[f64], &[f64]),
    columns: usize,
    (e1, e2): (&mut [f64], &mut [f64]),
    parts: usize,
) -> Vec<LeafNorms> {
    if columns == 0 || leaves.is_empty() {
        return leaves.iter().map(|_| (vec![], vec![])).collect();
    }
    let points = e1.len() / columns;
    let per_part = points.div_ceil(parts.max(1)).max(1) * columns;
    let shared = Shared { leaves, s1, weight, columns };
    let mut runs: Vec<Part> = e1
        .chunks_mut(per_part)
        .zip(e2.chunks_mut(per_part))
        .enumerate()
        .map(|(k, (e1, e2))| Part { at: k * per_part..k * per_part + e1.len(), e1, e2 })
        .collect();
    run_parts(&shared, &mut runs, None)
}

/// Runs the first of `parts` here and the rest beside it (rayon's join: the first runs at once on this thread,
/// so a later part waiting for its predecessor's norms always waits on a part already running); the last
/// part's norms are the leaves' whole norms. A part must make no rayon call of its own: a thread waiting
/// inside one may take another job, and a part it takes could wait on the very part suspended beneath it.
fn run_parts(shared: &Shared, parts: &mut [Part], from_before: Option<Receiver<Vec<LeafNorms>>>) -> Vec<LeafNorms> {
    let Some((part, rest)) = parts.split_first_mut() else {
        return Vec::new();
    };
    if rest.is_empty() {
        return run_part(shared, part, from_before, None);
    }
    let (to_next, from_this) = channel();
    let (_, last) =
        rayon::join(|| run_part(shared, part, from_before, Some(to_next)), || run_parts(shared, rest, Some(from_this)));
    last
}

/// One part: the leaves a few at a time, their norms continued from the part before (zeros for the first part)
/// over this part's stretches, then handed to the next part (or returned by the last).
fn run_part(
    shared: &Shared,
    part: &mut Part,
    from_before: Option<Receiver<Vec<LeafNorms>>>,
    to_next: Option<Sender<Vec<LeafNorms>>>,
) -> Vec<LeafNorms> {
    let columns = shared.columns;
    let stretch = STRETCH_POINTS * columns;
    let mut finished = Vec::new();
    for (g, leaves) in shared.leaves.chunks(LEAVES_AT_ONCE).enumerate() {
        let mut norms: Vec<LeafNorms> = match &from_before {
            Some(rx) => rx.recv().expect("the part before hands on every leaf's norms"),
            None => leaves.iter().map(|_| (vec![0.0; columns], vec![0.0; columns])).collect(),
        };
        debug_assert_eq!(norms.len(), leaves.len(), "group {g}");
        // With eight columns, the norms as arrays for `add_leaves_eight` over all the stretches.
        let mut eight: Vec<[[f64; EIGHT]; 2]> = match columns {
            EIGHT => norms
                .iter()
                .map(|(m, s)| [m[..].try_into().expect("eight"), s[..].try_into().expect("eight")])
                .collect(),
            _ => Vec::new(),
        };
        for first in (0..part.e1.len()).step_by(stretch) {
            let local = first..(first + stretch).min(part.e1.len());
            let at = part.at.start + local.start..part.at.start + local.end;
            let (e1, e2) = (&mut part.e1[local.clone()], &mut part.e2[local]);
            let (s1, weight) = (&shared.s1[at.clone()], &shared.weight[at.clone()]);
            if columns == EIGHT {
                add_leaves_eight(leaves, at.start, (e1, e2), (s1, weight), &mut eight);
                continue;
            }
            for (&(p, d1, d2), (m, s)) in leaves.iter().zip(&mut norms) {
                let (d1, d2) = (&d1[at.clone()], &d2[at.clone()]);
                add_leaf_bounds((&mut *e1, &mut *e2), p, (d1, d2));
                leaf_norms(p, (d1, d2), s1, weight, (m, s));
            }
        }
        for ((m, s), [m8, s8]) in norms.iter_mut().zip(&eight) {
            m.copy_from_slice(m8);
            s.copy_from_slice(s8);
        }
        match &to_next {
            // The next part only ends when it has had every leaf; if it has gone (a panic), this one goes on.
            Some(tx) => tx.send(norms).ok().unwrap_or_default(),
            None => finished.extend(norms),
        }
    }
    finished
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Differences in f32 of both signs' magnitudes, zeros, and (when `nan`) one NaN.
    fn differences(n: usize, seed: usize, nan: bool) -> Vec<f32> {
        (0..n)
            .map(|i| match (i * 7 + seed) % 31 {
                0 => 0.0,
                _ if nan && i == 3 * seed + 40 => f32::NAN,
                k => ((i * 7919 + seed * 104_729) % 1000) as f32 / 37.0 + 1e-3 * k as f32,
            })
            .collect()
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The one pass gives the two passes' bits: the bounds leaf after leaf over all entries, each leaf's norms
    /// over all entries (the loops the assessment ran before), for 1 to 5 parts, column counts with part of a
    /// block, one block and a block and a part, leaf counts filling the groups and not, points not a whole
    /// number of stretches.
    #[test]
    fn the_one_pass_gives_the_bounds_and_the_norms_of_the_two() {
        for (columns, points) in [(5, 700), (8, 2 * STRETCH_POINTS + 3), (10, 97)] {
            let n = columns * points;
            let s1: Vec<f64> = (0..n).map(|e| ((e * 613) % 211) as f64 / 17.0 - 6.0).collect();
            let weight: Vec<f64> =
                (0..n).map(|e| if e % 13 == 0 { 0.0 } else { 1.0 / (1.0 + (e % 7) as f64) }).collect();
            let start1: Vec<f64> = (0..n).map(|e| 1e-3 * (e % 5) as f64).collect();
            let start2: Vec<f64> = (0..n).map(|e| 2e-6 * (e % 3) as f64).collect();
            for leaves in [1, 4, 5] {
                let d: Vec<(f64, Vec<f32>, Vec<f32>)> = (0..leaves)
                    .map(|l| (0.01 + 0.1 * l as f64, differences(n, 2 * l, l == 1), differences(n, 2 * l + 1, false)))
                    .collect();
                let given: Vec<Differences> = d.iter().map(|(p, d1, d2)| (*p, &d1[..], &d2[..])).collect();
                // The two passes, entry by entry.
                let (mut x1, mut x2) = (start1.clone(), start2.clone());
                let mut expected = Vec::new();
                for (p, d1, d2) in &d {
                    for e in 0..n {
                        x1[e] += p * d1[e] as f64;
                        x2[e] += p * d2[e] as f64;
                    }
                    let (mut m, mut s) = (vec![0.0; columns], vec![0.0; columns]);
                    for e in 0..n {
                        let o = e % columns;
                        let a = p * d1[e] as f64;
                        let b = p * d2[e] as f64;
                        m[o] += a * a;
                        let ds = (b + 2.0 * s1[e].abs() * a) * weight[e];
                        s[o] += ds * ds;
                    }
                    expected.push((bits(&m), bits(&s)));
                }
                for parts in 1..=5 {
                    let (mut e1, mut e2) = (start1.clone(), start2.clone());
                    let norms = bounds_and_norms(&given, (&s1, &weight), columns, (&mut e1, &mut e2), parts);
                    let got: Vec<_> = norms.iter().map(|(m, s)| (bits(m), bits(s))).collect();
                    let case = format!("{columns} columns, {leaves} leaves, {parts} parts");
                    assert_eq!((bits(&e1), bits(&e2)), (bits(&x1), bits(&x2)), "{case}");
                    assert_eq!(got, expected, "{case}");
                }
                assert!(expected.iter().all(|(m, _)| m.iter().any(|&b| f64::from_bits(b) > 0.0)));
                if leaves > 1 {
                    assert!(f64::from_bits(expected[1].0[46 % columns]).is_nan(), "the NaN reaches its leaf's norm");
                }
            }
        }
    }
}

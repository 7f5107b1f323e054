//! The assessment's loops over the entries (`points * columns`, point-major), compiled for AVX-512 and AVX2
//! as well, with each block of eight columns' sums held in registers over the points.
//!
//! Written point after point with the columns inside and the sums in slices, these loops kept their sums in
//! memory (a store and a reload per entry, each sum waiting on the last) or compiled to scalar SSE2. Here the
//! loops over whole blocks of [`BLOCK`] columns run the points inside, so every column's sums still take the
//! points in order, with the same expressions (plain multiplies, adds, divisions and square roots, no fused
//! multiply-add): the same bits as the entry loops they replace (`norms::tests`). Columns beyond the last
//! whole block take the same per-entry code one by one.

use multiversion::multiversion;

/// Columns taken together: one AVX-512 vector (two AVX2 ones).
const BLOCK: usize = 8;

/// `e1[i] += p * d1[i]` and `e2[i] += p * d2[i]`: one leaf's weighted Gauss-Kronrod differences added into
/// the pointwise bounds (each entry takes the leaves in the caller's order).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn add_leaf_bounds((e1, e2): (&mut [f64], &mut [f64]), p: f64, (d1, d2): (&[f32], &[f32])) {
    for (a, &d) in e1.iter_mut().zip(d1) {
        *a += p * d as f64;
    }
    for (b, &d) in e2.iter_mut().zip(d2) {
        *b += p * d as f64;
    }
}

/// Eight columns (one block a point): a few leaves over a stretch of points at once, [`add_leaf_bounds`]
/// and then [`leaf_norms`] leaf after leaf, with the same operations. The stretch is the leaves' entries from
/// `offset` on, as many as `e1` holds (`s1`, `weight` and `e1`, `e2` are the stretch's own). Per point, the
/// bounds stay in registers while the leaves are added in order, and each leaf's norms (`norms[k]`, eight
/// columns each) take the points in order; done leaf after leaf instead, every leaf read and wrote the
/// stretch's bounds again and read its global sums and weights again, several times the traffic of its own
/// differences.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn add_leaves_eight(
    leaves: &[(f64, &[f32], &[f32])],
    offset: usize,
    (e1, e2): (&mut [f64], &mut [f64]),
    (s1, weight): (&[f64], &[f64]),
    norms: &mut [[[f64; BLOCK]; 2]],
) {
    debug_assert_eq!(leaves.len(), norms.len());
    for at in (0..e1.len()).step_by(BLOCK) {
        let (mut b1, mut b2): ([f64; BLOCK], [f64; BLOCK]) = (block(e1, at), block(e2, at));
        let (x, w) = (block(s1, at), block(weight, at));
        for (&(p, d1, d2), [m, s]) in leaves.iter().zip(norms.iter_mut()) {
            let (a, b) = (block(d1, offset + at), block(d2, offset + at));
            for c in 0..BLOCK {
                b1[c] += p * a[c] as f64;
                b2[c] += p * b[c] as f64;
                let (tm, ts) = norm_terms(p, a[c], b[c], x[c], w[c]);
                m[c] += tm;
                s[c] += ts;
            }
        }
        e1[at..at + BLOCK].copy_from_slice(&b1);
        e2[at..at + BLOCK].copy_from_slice(&b2);
    }
}

/// An entry's variance (clamped at 0) and std from the global sums `s1 = E[d]`, `s2 = E[d^2]`.
#[inline(always)]
fn variance_and_std(s1: f64, s2: f64) -> (f64, f64) {
    let var = (s2 - s1 * s1).max(0.0);
    (var, var.sqrt())
}

/// A leaf's share of the std bound, linearised, `|d std| ~ (|dE2| + 2 |m| |dE1|) / std`, is weighted by
/// `1 / std` (0 where the std is 0).
#[inline(always)]
fn weight_of(std: f64) -> f64 {
    if std > 0.0 {
        1.0 / std
    } else {
        0.0
    }
}

/// Every entry's std weight ([`weight_of`]) from the global sums alone: the leaves' norms need it in the same
/// pass as the bounds, before [`point_statistics`] (which does not write it again).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn std_weights(s1: &[f64], s2: &[f64], weight: &mut [f64]) {
    for ((w, &m), &s2) in weight.iter_mut().zip(s1).zip(s2) {
        *w = weight_of(variance_and_std(m, s2).1);
    }
}

/// The global sums, the pointwise bounds and the nominal path an assessment reads, entry by entry.
pub(super) struct PointInputs<'a> {
    /// `sum_e p_e E_e[d]`, `sum_e p_e E_e[d^2]`.
    pub(super) s1: &'a [f64],
    pub(super) s2: &'a [f64],
    /// The nominal path (the assessed columns).
    pub(super) reference: &'a [f64],
    /// The pointwise bounds E1, E2, the unresolved mass's share included.
    pub(super) e1: &'a [f64],
    pub(super) e2: &'a [f64],
    /// Per column, what the unresolved mass alone adds to E1 and E2.
    pub(super) unresolved: &'a [(f64, f64)],
}

/// What an assessment writes per entry.
pub(super) struct PointOutputs<'a> {
    pub(super) mean: &'a mut [f64],
    pub(super) std: &'a mut [f64],
}

/// Per column, the squared norms over the points an assessment sums.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ColumnSums {
    /// Of the unresolved mass's mean and std bounds.
    pub(super) fmean2: Vec<f64>,
    pub(super) fstd2: Vec<f64>,
    /// Of the mean and std bounds.
    pub(super) dmean2: Vec<f64>,
    pub(super) dstd2: Vec<f64>,
    /// Of the mean, and the sum of the variance.
    pub(super) mean2: Vec<f64>,
    pub(super) std2: Vec<f64>,
}

impl ColumnSums {
    pub(super) fn zeros(columns: usize) -> Self {
        let z = vec![0.0; columns];
        ColumnSums {
            fmean2: z.clone(),
            fstd2: z.clone(),
            dmean2: z.clone(),
            dstd2: z.clone(),
            mean2: z.clone(),
            std2: z,
        }
    }
}

/// One entry's statistics and bounds: `(mean, std)` and its terms of the six sums, in [`ColumnSums`]' order.
#[inline(always)]
fn entry(s1: f64, s2: f64, r: f64, e1: f64, e2: f64, (u1, u2): (f64, f64)) -> ([f64; 2], [f64; 6]) {
    let m = s1;
    let mean = r + m;
    let (var, std) = variance_and_std(m, s2);
    let dvar = e2 + 2.0 * m.abs() * e1 + e1 * e1;
    let dstd = if std > 0.0 { dvar.sqrt().min(dvar / std) } else { dvar.sqrt() };
    let fvar = u2 + 2.0 * m.abs() * u1 + u1 * u1;
    let fstd = if std > 0.0 { fvar.sqrt().min(fvar / std) } else { fvar.sqrt() };
    ([mean, std], [u1 * u1, fstd * fstd, e1 * e1, dstd * dstd, mean * mean, var])
}

/// The block of `s` from `at`.
#[inline(always)]
fn block<T: Copy>(s: &[T], at: usize) -> [T; BLOCK] {
    s[at..at + BLOCK].try_into().expect("a whole block")
}

/// Every entry's mean and std, and the columns' sums over the points (added into `sums`), point
/// after point for every column.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn point_statistics(x: &PointInputs, out: &mut PointOutputs, sums: &mut ColumnSums) {
    let columns = x.unresolved.len();
    if columns == 0 {
        return;
    }
    let points = x.s1.len() / columns;
    let whole = columns - columns % BLOCK;
    for first in (0..whole).step_by(BLOCK) {
        let u: [(f64, f64); BLOCK] = block(x.unresolved, first);
        let mut acc: [[f64; BLOCK]; 6] = [
            block(&sums.fmean2, first),
            block(&sums.fstd2, first),
            block(&sums.dmean2, first),
            block(&sums.dstd2, first),
            block(&sums.mean2, first),
            block(&sums.std2, first),
        ];
        for point in 0..points {
            let at = point * columns + first;
            let (s1, s2, r) = (block(x.s1, at), block(x.s2, at), block(x.reference, at));
            let (e1, e2) = (block(x.e1, at), block(x.e2, at));
            let (mut mean, mut std) = ([0.0; BLOCK], [0.0; BLOCK]);
            for c in 0..BLOCK {
                let ([m, s], terms) = entry(s1[c], s2[c], r[c], e1[c], e2[c], u[c]);
                (mean[c], std[c]) = (m, s);
                for (a, t) in acc.iter_mut().zip(terms) {
                    a[c] += t;
                }
            }
            out.mean[at..at + BLOCK].copy_from_slice(&mean);
            out.std[at..at + BLOCK].copy_from_slice(&std);
        }
        let targets =
            [&mut sums.fmean2, &mut sums.fstd2, &mut sums.dmean2, &mut sums.dstd2, &mut sums.mean2, &mut sums.std2];
        for (t, a) in targets.into_iter().zip(acc) {
            t[first..first + BLOCK].copy_from_slice(&a);
        }
    }
    for point in 0..points {
        for c in whole..columns {
            let e = point * columns + c;
            let ([m, s], terms) = entry(x.s1[e], x.s2[e], x.reference[e], x.e1[e], x.e2[e], x.unresolved[c]);
            (out.mean[e], out.std[e]) = (m, s);
            let targets =
                [&mut sums.fmean2, &mut sums.fstd2, &mut sums.dmean2, &mut sums.dstd2, &mut sums.mean2, &mut sums.std2];
            for (t, v) in targets.into_iter().zip(terms) {
                t[c] += v;
            }
        }
    }
}

/// One entry's terms of a leaf's (probability `p`) norms: its mean part `p d1` and linearised std part `(p
/// d2 + 2 |s1| p d1) w`, squared.
#[inline(always)]
fn norm_terms(p: f64, d1: f32, d2: f32, s1: f64, w: f64) -> (f64, f64) {
    let d1 = p * d1 as f64;
    let d2 = p * d2 as f64;
    let ds = (d2 + 2.0 * s1.abs() * d1) * w;
    (d1 * d1, ds * ds)
}

/// The squared norms, per column, of a leaf's (probability `p`) mean part and linearised std part (see
/// [`norm_terms`]), added into `m` and `s` (`m.len()` columns a point), every column's sums taking the points
/// in order.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn leaf_norms(
    p: f64,
    (d1, d2): (&[f32], &[f32]),
    s1: &[f64],
    weight: &[f64],
    (m, s): (&mut [f64], &mut [f64]),
) {
    let columns = m.len();
    if columns == 0 {
        return;
    }
    let s = &mut s[..columns];
    let points = d1.len() / columns;
    let whole = columns - columns % BLOCK;
    for first in (0..whole).step_by(BLOCK) {
        let (mut bm, mut bs): ([f64; BLOCK], [f64; BLOCK]) = (block(m, first), block(s, first));
        for point in 0..points {
            let at = point * columns + first;
            let (a, b, x, w) = (block(d1, at), block(d2, at), block(s1, at), block(weight, at));
            for c in 0..BLOCK {
                let (tm, ts) = norm_terms(p, a[c], b[c], x[c], w[c]);
                bm[c] += tm;
                bs[c] += ts;
            }
        }
        m[first..first + BLOCK].copy_from_slice(&bm);
        s[first..first + BLOCK].copy_from_slice(&bs);
    }
    for point in 0..points {
        for c in whole..columns {
            let e = point * columns + c;
            let (tm, ts) = norm_terms(p, d1[e], d2[e], s1[e], weight[e]);
            m[c] += tm;
            s[c] += ts;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values of both signs, zeros of both signs, and (when `nan`) one NaN among them.
    fn values(n: usize, seed: usize, nan: bool) -> Vec<f64> {
        (0..n)
            .map(|i| match (i * 7 + seed) % 29 {
                0 => 0.0,
                1 => -0.0,
                _ if nan && i == 47 => f64::NAN,
                k => ((i * 7919 + seed * 104_729) % 1000) as f64 / 37.0 - 13.0 + 1e-9 * k as f64,
            })
            .collect()
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Column counts with part of a block, one block, a block and a part, two blocks and a part.
    const COLUMNS: [usize; 4] = [5, 8, 10, 19];

    #[test]
    fn the_compiled_assessment_gives_the_entry_loops_bits() {
        for columns in COLUMNS {
            let n = columns * 53;
            let (s1, reference, e1) = (values(n, 1, true), values(n, 2, false), values(n, 3, false));
            // E1, E2 >= 0 as the bounds are; s2 below s1^2 in places, so the variance is clamped there.
            let e1: Vec<f64> = e1.iter().map(|x| x.abs()).collect();
            let e2: Vec<f64> = values(n, 4, false).iter().map(|x| x.abs()).collect();
            let s2: Vec<f64> = values(n, 5, false).iter().zip(&s1).map(|(x, m)| m * m + x).collect();
            let unresolved: Vec<(f64, f64)> = (0..columns).map(|c| (1e-3 * c as f64, 2e-6 * c as f64)).collect();
            let inputs =
                PointInputs { s1: &s1, s2: &s2, reference: &reference, e1: &e1, e2: &e2, unresolved: &unresolved };
            let (mut mean, mut std, mut weight) = (vec![9.0; n], vec![9.0; n], vec![9.0; n]);
            std_weights(&s1, &s2, &mut weight);
            let mut sums = ColumnSums::zeros(columns);
            sums.mean2[0] = 0.5;
            let start = sums.clone();
            point_statistics(&inputs, &mut PointOutputs { mean: &mut mean, std: &mut std }, &mut sums);
            // The loop it replaced: point after point, the columns inside.
            let (mut em, mut es, mut ew) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            let ColumnSums { mut fmean2, mut fstd2, mut dmean2, mut dstd2, mut mean2, mut std2 } = start;
            for e in (0..n).step_by(columns) {
                for (o, &(u1, u2)) in unresolved.iter().enumerate() {
                    let e = e + o;
                    let m = s1[e];
                    em[e] = reference[e] + m;
                    let var = (s2[e] - m * m).max(0.0);
                    es[e] = var.sqrt();
                    let dvar = e2[e] + 2.0 * m.abs() * e1[e] + e1[e] * e1[e];
                    let dstd = if es[e] > 0.0 { dvar.sqrt().min(dvar / es[e]) } else { dvar.sqrt() };
                    ew[e] = if es[e] > 0.0 { 1.0 / es[e] } else { 0.0 };
                    let fvar = u2 + 2.0 * m.abs() * u1 + u1 * u1;
                    let fstd = if es[e] > 0.0 { fvar.sqrt().min(fvar / es[e]) } else { fvar.sqrt() };
                    fmean2[o] += u1 * u1;
                    fstd2[o] += fstd * fstd;
                    dmean2[o] += e1[e] * e1[e];
                    dstd2[o] += dstd * dstd;
                    mean2[o] += em[e] * em[e];
                    std2[o] += var;
                }
            }
            // The weights from `std_weights`, before the bounds; the mean and std from `point_statistics`.
            assert_eq!((bits(&mean), bits(&std), bits(&weight)), (bits(&em), bits(&es), bits(&ew)), "{columns}");
            let expected = [fmean2, fstd2, dmean2, dstd2, mean2, std2];
            let got = [sums.fmean2, sums.fstd2, sums.dmean2, sums.dstd2, sums.mean2, sums.std2];
            for (k, (g, x)) in got.iter().zip(&expected).enumerate() {
                assert_eq!(bits(g), bits(x), "{columns} columns, sum {k}");
            }
            // Clamped variances and zero stds were met, and a NaN mean reached its column's norm.
            assert!(std.iter().filter(|&&s| s == 0.0).count() > 0 && std.iter().any(|&s| s > 0.0));
            assert!(got[4].iter().any(|x| x.is_nan()) && got[4].iter().any(|x| x.is_finite()));
        }
    }

    #[test]
    fn the_compiled_leaf_norms_give_the_entry_loops_bits() {
        for columns in COLUMNS {
            let n = columns * 61;
            let d1: Vec<f32> = values(n, 6, true).iter().map(|x| x.abs() as f32).collect();
            let d2: Vec<f32> = values(n, 7, false).iter().map(|x| x.abs() as f32).collect();
            let (s1, weight) = (values(n, 8, false), values(n, 9, false));
            let p = 0.013_7;
            let (mut m, mut s) = (vec![0.25; columns], vec![0.0; columns]);
            let (mut em, mut es) = (m.clone(), s.clone());
            leaf_norms(p, (&d1, &d2), &s1, &weight, (&mut m, &mut s));
            // The loop it replaced: point after point, the columns inside.
            for e in 0..n {
                let o = e % columns;
                let a = p * d1[e] as f64;
                let b = p * d2[e] as f64;
                em[o] += a * a;
                let ds = (b + 2.0 * s1[e].abs() * a) * weight[e];
                es[o] += ds * ds;
            }
            assert_eq!((bits(&m), bits(&s)), (bits(&em), bits(&es)), "{columns} columns");
            assert!(m.iter().any(|x| x.is_nan()) && s.iter().any(|x| x.is_finite() && *x > 0.0));
        }
    }

    #[test]
    fn the_compiled_leaf_bounds_give_the_entry_loops_bits() {
        let n = 1003;
        let (start1, start2) = (values(n, 10, false), values(n, 11, true));
        let d1: Vec<f32> = values(n, 12, false).iter().map(|&x| x as f32).collect();
        let d2: Vec<f32> = values(n, 13, true).iter().map(|&x| x as f32).collect();
        let p = 0.071_3;
        let (mut e1, mut e2) = (start1.clone(), start2.clone());
        add_leaf_bounds((&mut e1, &mut e2), p, (&d1, &d2));
        let x1: Vec<f64> = start1.iter().zip(&d1).map(|(a, &d)| a + p * d as f64).collect();
        let x2: Vec<f64> = start2.iter().zip(&d2).map(|(a, &d)| a + p * d as f64).collect();
        assert_eq!((bits(&e1), bits(&e2)), (bits(&x1), bits(&x2)));
        assert_ne!(e1, start1);
    }
}

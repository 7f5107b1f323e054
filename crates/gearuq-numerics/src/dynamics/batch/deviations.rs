//! A traced tile of the gear's lane group turned into weighted moments of its deviations, lane after lane: at
//! every point, each lane's `d = q - reference` is added with its weight `w` into `Σ w d` and `Σ w d d`, and
//! with a second weight `v` into `Σ v d` and `Σ v d d` (lanes of `v = 0` left out, so a NaN there stays out),
//! and chosen lanes raise each coordinate's peak `|d|`. Adaptive collocation's box sums are this (Kronrod and
//! Gauss weights, outer nodes) for its common case, the gear's eight coordinates and one germ.
//!
//! Each sum takes the lanes in lane order with plain multiplies and adds, so every path gives the portable
//! loop's bits. The AVX-512 path transposes the lanes in registers and keeps the sums and deviations there;
//! compiled from the portable loop, LLVM split the eight-column sums into pieces of two and four and
//! shuffled them at every lane, several times the cost of the kernel's steps it observes.

use super::driver::Observed;
use super::lanes::{Coords, Lanes};
use super::LANES;

/// The gear's coordinates.
const GEAR: usize = 8;

/// Each lane's two weights and the lanes whose deviations raise the peaks.
pub struct LaneWeights<'a> {
    /// `w`, one per lane in use.
    pub first: &'a [f64],
    /// `v`, one per lane in use; a lane of `v = 0` adds nothing to the second sums.
    pub second: &'a [f64],
    /// Lanes (below the number in use) whose `|d|` raises the peaks.
    pub peaks: &'a [usize],
}

/// The sums the points' deviations go into, a row of eight columns per point.
pub struct DeviationSums<'a> {
    /// `Σ w d` and `Σ w d d`.
    pub first: (&'a mut [[f64; GEAR]], &'a mut [[f64; GEAR]]),
    /// `Σ v d` and `Σ v d d`.
    pub second: (&'a mut [[f64; GEAR]], &'a mut [[f64; GEAR]]),
    /// Each column's largest `|d|` at the marked lanes.
    pub peak: &'a mut [f64; GEAR],
}

/// Adds the deviations of `seen`'s lanes in use (the points `seen.points()`, whose reference rows are
/// `reference`, one per point) into `sums` (one row per point), lane after lane. With `overwrite`, the sums
/// are taken as zeros whatever they hold (`0.0 + x` written: the bits of adding into zeros).
pub fn add_deviation_moments<const N: usize>(
    seen: &Observed<'_, N>,
    reference: &[[f64; GEAR]],
    weights: &LaneWeights,
    sums: DeviationSums,
    overwrite: bool,
) {
    assert_eq!(N, GEAR, "the gear's eight coordinates");
    let states = seen.states();
    assert!(reference.len() == states.len() && sums.first.0.len() == states.len(), "one row per point");
    assert!(weights.first.len() == seen.used && weights.second.len() == seen.used);
    assert!(weights.peaks.iter().all(|&l| l < seen.used) && seen.used <= LANES);
    #[cfg(target_arch = "x86_64")]
    if super::isa::active_isa() == super::isa::Isa::Avx512 && super::isa::avx512_detected() {
        // SAFETY: `avx512` needs nothing but AVX-512F, which has just been found on this CPU.
        unsafe { avx512(states, reference, weights, sums, overwrite) };
        return;
    }
    portable(states, reference, weights, sums, overwrite);
}

/// A state of the gear's size as such (the callers have checked `N`).
#[inline(always)]
fn gear<const N: usize>(state: &Coords<N>) -> &[Lanes; GEAR] {
    state[..].try_into().expect("the gear's eight coordinates")
}

/// The plain loops (every target; the reference the AVX-512 path is tested against).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn portable<const N: usize>(
    states: &[Coords<N>],
    reference: &[[f64; GEAR]],
    weights: &LaneWeights,
    sums: DeviationSums,
    overwrite: bool,
) {
    let DeviationSums { first: (k1, k2), second: (g1, g2), peak } = sums;
    for (p, (state, r)) in states.iter().zip(reference).enumerate() {
        let state = gear(state);
        let start = |s: &[f64; GEAR]| if overwrite { [0.0; GEAR] } else { *s };
        let (mut a1, mut a2, mut s1, mut s2) = (start(&k1[p]), start(&k2[p]), start(&g1[p]), start(&g2[p]));
        let mut d = [[0.0; GEAR]; LANES];
        for (l, (&w, &v)) in weights.first.iter().zip(weights.second).enumerate() {
            for c in 0..GEAR {
                d[l][c] = state[c][l] - r[c];
                a1[c] += w * d[l][c];
                a2[c] += w * d[l][c] * d[l][c];
            }
            if v != 0.0 {
                for c in 0..GEAR {
                    s1[c] += v * d[l][c];
                    s2[c] += v * d[l][c] * d[l][c];
                }
            }
        }
        (k1[p], k2[p], g1[p], g2[p]) = (a1, a2, s1, s2);
        for &l in weights.peaks {
            for c in 0..GEAR {
                peak[c] = peak[c].max(d[l][c].abs());
            }
        }
    }
}

/// The portable loops in AVX-512: each point's eight coordinate vectors (a lane each) transposed in
/// registers into one vector of columns per lane, the lanes added in order (a second weight of zero masks
/// its lane's adds out, which leaves the sums as skipping it does), the peaks raised by `max(|d|, peak)` as
/// each marked lane comes, which keeps `peak` where `|d|` is NaN, as `f64::max` does. The portable loop
/// raises them after the point's sums, but the peak is the largest of the same non-NaN values in either
/// order (all `|d|`, so no zero of the other sign), and `peak` itself is never NaN (it starts at zero).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn avx512<const N: usize>(
    states: &[Coords<N>],
    reference: &[[f64; GEAR]],
    weights: &LaneWeights,
    sums: DeviationSums,
    overwrite: bool,
) {
    use super::avx512::{load8, store8, transposed};
    use std::arch::x86_64::*;
    let DeviationSums { first: (k1, k2), second: (g1, g2), peak } = sums;
    let used = weights.first.len();
    let w: [__m512d; LANES] = std::array::from_fn(|l| _mm512_set1_pd(weights.first.get(l).copied().unwrap_or(0.0)));
    let v: [__m512d; LANES] = std::array::from_fn(|l| _mm512_set1_pd(weights.second.get(l).copied().unwrap_or(0.0)));
    let gauss: [__mmask8; LANES] =
        std::array::from_fn(|l| if weights.second.get(l).is_some_and(|&v| v != 0.0) { 0xff } else { 0 });
    let marked: [bool; LANES] = std::array::from_fn(|l| weights.peaks.contains(&l));
    let mut peaks = load8(peak);
    for (p, (state, r)) in states.iter().zip(reference).enumerate() {
        let state = gear(state);
        let rows = transposed(std::array::from_fn(|c| load8(&state[c])));
        let r = load8(r);
        let start = |s: &[f64; GEAR]| if overwrite { _mm512_setzero_pd() } else { load8(s) };
        let (mut a1, mut a2, mut s1, mut s2) = (start(&k1[p]), start(&k2[p]), start(&g1[p]), start(&g2[p]));
        for l in 0..LANES {
            if l < used {
                let d = _mm512_sub_pd(rows[l], r);
                let wd = _mm512_mul_pd(w[l], d);
                a1 = _mm512_add_pd(a1, wd);
                a2 = _mm512_add_pd(a2, _mm512_mul_pd(wd, d));
                let vd = _mm512_mul_pd(v[l], d);
                s1 = _mm512_mask_add_pd(s1, gauss[l], s1, vd);
                s2 = _mm512_mask_add_pd(s2, gauss[l], s2, _mm512_mul_pd(vd, d));
                if marked[l] {
                    peaks = _mm512_max_pd(_mm512_abs_pd(d), peaks);
                }
            }
        }
        store8(&mut k1[p], a1);
        store8(&mut k2[p], a2);
        store8(&mut g1[p], s1);
        store8(&mut g2[p], s2);
    }
    store8(peak, peaks);
}

// Only x86_64 has a path other than the portable one to pin.
#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::super::lanes::Aligned;
    use super::*;

    /// Values of both signs and magnitudes, zeros of both signs, and NaN where `nan` says.
    fn value(k: usize) -> f64 {
        match k % 23 {
            0 => 0.0,
            1 => -0.0,
            m => ((k * 7919) % 1000) as f64 * 1e-3 * if m % 2 == 0 { 1.0 } else { -1.0 },
        }
    }

    /// The AVX-512 path gives the portable loops' bits: full and part-filled groups, lanes of second weight
    /// zero (one of them NaN, kept out of the second sums), marked lanes, sums written over (stale NaN among
    /// them) or added into.
    #[test]
    fn the_avx512_path_gives_the_portable_bits() {
        if !super::super::isa::avx512_detected() {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        }
        let points = 21;
        for (used, overwrite) in [(LANES, true), (5, false), (LANES, false), (1, true)] {
            let states: Vec<Coords<GEAR>> =
                (0..points)
                    .map(|p| {
                        Aligned(std::array::from_fn(|c| {
                            std::array::from_fn(|l| {
                                if (p, c, l) == (4, 2, 1) {
                                    f64::NAN
                                } else {
                                    value(p * 97 + c * 11 + l)
                                }
                            })
                        }))
                    })
                    .collect();
            let reference: Vec<[f64; GEAR]> = (0..points).map(|p| std::array::from_fn(|c| value(p + 3 * c))).collect();
            let first: Vec<f64> = (0..used).map(|l| 0.1 + l as f64 * 0.37).collect();
            let second: Vec<f64> = (0..used).map(|l| if l % 3 == 1 { 0.0 } else { 0.2 + l as f64 }).collect();
            let peaks: Vec<usize> = (0..used).filter(|l| l % 2 == 0).collect();
            let weights = LaneWeights { first: &first, second: &second, peaks: &peaks };
            let stale: Vec<[f64; GEAR]> = (0..points)
                .map(|p| std::array::from_fn(|c| if c == 3 { f64::NAN } else { value(p * 5 + c) }))
                .collect();
            let run = |avx: bool| -> Vec<u64> {
                let mut s = [stale.clone(), stale.clone(), stale.clone(), stale.clone()];
                let mut peak = [0.0; GEAR];
                let [k1, k2, g1, g2] = &mut s;
                let sums = DeviationSums { first: (k1, k2), second: (g1, g2), peak: &mut peak };
                if avx {
                    // SAFETY: AVX-512F was found on this CPU above.
                    unsafe { avx512(&states, &reference, &weights, sums, overwrite) };
                } else {
                    portable(&states, &reference, &weights, sums, overwrite);
                }
                s.iter().flatten().flatten().chain(&peak).map(|x| x.to_bits()).collect()
            };
            let (expected, got) = (run(false), run(true));
            assert_eq!(got, expected, "{used} lanes, overwrite {overwrite}");
            let nans = expected.iter().filter(|&&b| f64::from_bits(b).is_nan()).count();
            // Lane 1's NaN reaches its point's first sums (and stale NaN the sums added into), no more.
            assert_eq!(nans > 0, used > 1 || !overwrite, "{nans} NaN sums");
            assert!(nans < expected.len() / 4, "{nans} NaN sums");
        }
    }
}

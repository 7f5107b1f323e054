//! The pick-freeze estimator of [`super`]: Saltelli 2010 first order, Jansen 1999 total, with 95 % intervals,
//! of series and scalars alike.

use rayon::prelude::*;

use super::{share, Indices, Layout};
use crate::uq::qoi::sample_moments;
use crate::uq::statistics::{Moments, PowerSums};

/// Base samples per task of the pick-freeze estimator (a fixed split, merged in order).
const PICK_FREEZE_CHUNK: u64 = 64;

/// What the pick-freeze estimator gives: the indices, and the moments and scalars of the A and B samples.
pub struct PickFreeze {
    /// One entry per output of the layout: the series, then the scalars.
    pub indices: Vec<Indices>,
    /// Moments of the 2N samples of A and B, per series entry (`points * series`).
    pub moments: Moments,
    /// Per scalar, its value in the 2N samples of A and B, in draw order (A's row 0, B's row 0, A's row 1, ...).
    pub scalars: Vec<Vec<f64>>,
}

/// Running sums of one chunk: per (germ, output) sums of the Saltelli and Jansen terms and their squares.
struct Terms {
    u: Vec<f64>,
    u2: Vec<f64>,
    v: Vec<f64>,
    v2: Vec<f64>,
}

impl Terms {
    fn new(size: usize) -> Self {
        Terms { u: vec![0.0; size], u2: vec![0.0; size], v: vec![0.0; size], v2: vec![0.0; size] }
    }
}

/// What one chunk of base samples hands back.
struct Part {
    moments: Moments,
    terms: Terms,
    scalars: Vec<Vec<f64>>,
}

/// Pick-freeze indices from `samples` base samples: `germs(k)` is the k-th independent draw of the germs (A's
/// row n is draw 2n, B's draw 2n + 1), `f` the output vector (as `layout` says), `reference` a vector of the
/// same layout to centre on (the nominal run). Costs `samples (d + 2)` runs. First order
/// `mean(f(B) (f(A_B^i) - f(A)))`, total `mean((f(A) - f(A_B^i))^2) / 2`, each summed over the grid for a
/// series and divided by the (summed) variance of A and B together (n - 1 form); the intervals are +/- 1.96
/// standard errors of the numerator's mean, over that variance.
pub fn pick_freeze<E: Send>(
    d: usize,
    samples: u64,
    layout: Layout,
    reference: &[f64],
    germs: impl Fn(u64) -> Vec<f64> + Sync,
    f: impl Fn(&[f64]) -> Result<Vec<f64>, E> + Sync,
) -> Result<PickFreeze, E> {
    let (points, series, scalars) = (layout.points, layout.series, layout.scalars);
    let (entries, outputs, grid) = (layout.entries(), layout.outputs(), layout.grid());
    let chunks: Vec<(u64, u64)> =
        (0..samples).step_by(PICK_FREEZE_CHUNK as usize).map(|s| (s, (s + PICK_FREEZE_CHUNK).min(samples))).collect();
    let parts: Vec<Result<Part, E>> = chunks
        .par_iter()
        .map(|&(start, end)| {
            let mut sums = PowerSums::new(points, series);
            let mut t = Terms::new(d * outputs);
            let mut values = vec![Vec::with_capacity(2 * (end - start) as usize); scalars];
            for n in start..end {
                let (a, b) = (germs(2 * n), germs(2 * n + 1));
                let (ya, yb) = (f(&a)?, f(&b)?);
                for y in [&ya, &yb] {
                    for p in 0..points {
                        sums.add_point(p, &y[p * series..(p + 1) * series], &reference[p * series..], 1.0);
                    }
                    sums.finish_trajectory(1.0);
                    for (k, column) in values.iter_mut().enumerate() {
                        column.push(y[grid + k]);
                    }
                }
                for i in 0..d {
                    let mut ab = a.clone();
                    ab[i] = b[i];
                    let yab = f(&ab)?;
                    let (mut u, mut v) = (vec![0.0; outputs], vec![0.0; outputs]);
                    for e in 0..entries {
                        let r = reference[e];
                        let (fa, fb, fab) = (ya[e] - r, yb[e] - r, yab[e] - r);
                        let o = layout.output(e);
                        u[o] += fb * (fab - fa);
                        v[o] += 0.5 * (fa - fab) * (fa - fab);
                    }
                    for o in 0..outputs {
                        let k = i * outputs + o;
                        t.u[k] += u[o];
                        t.u2[k] += u[o] * u[o];
                        t.v[k] += v[o];
                        t.v2[k] += v[o] * v[o];
                    }
                }
            }
            Ok(Part { moments: Moments::from_power_sums(&sums, &reference[..grid]), terms: t, scalars: values })
        })
        .collect();
    let mut moments = Moments::empty(grid);
    let size = d * outputs;
    let mut t = Terms::new(size);
    let mut values = vec![Vec::with_capacity(2 * samples as usize); scalars];
    for part in parts {
        let part = part?;
        moments.merge(&part.moments);
        for k in 0..size {
            t.u[k] += part.terms.u[k];
            t.u2[k] += part.terms.u2[k];
            t.v[k] += part.terms.v[k];
            t.v2[k] += part.terms.v2[k];
        }
        for (all, v) in values.iter_mut().zip(part.scalars) {
            all.extend(v);
        }
    }
    let st = moments.sample_statistics();
    let mut variance = vec![0.0; outputs];
    for (e, s) in st.std.iter().enumerate() {
        variance[layout.output(e)] += s * s;
    }
    for (k, column) in values.iter().enumerate() {
        let std = sample_moments(column).1;
        variance[series + k] = std * std;
    }
    let n = samples as f64;
    let interval = |sum: f64, sum2: f64, total: f64| -> (f64, [f64; 2]) {
        let mean = sum / n;
        let spread = ((sum2 / n - mean * mean).max(0.0) * n / (n - 1.0)).sqrt();
        let half = 1.96 * spread / n.sqrt();
        (share(mean, total), [share(mean - half, total), share(mean + half, total)])
    };
    let indices = (0..outputs)
        .map(|o| {
            let firsts: Vec<(f64, [f64; 2])> =
                (0..d).map(|i| interval(t.u[i * outputs + o], t.u2[i * outputs + o], variance[o])).collect();
            let totals: Vec<(f64, [f64; 2])> =
                (0..d).map(|i| interval(t.v[i * outputs + o], t.v2[i * outputs + o], variance[o])).collect();
            Indices {
                first_order: firsts.iter().map(|x| x.0).collect(),
                total: totals.iter().map(|x| x.0).collect(),
                first_order_ci95: Some(firsts.iter().map(|x| x.1).collect()),
                total_ci95: Some(totals.iter().map(|x| x.1).collect()),
                variance: variance[o],
            }
        })
        .collect();
    Ok(PickFreeze { indices, moments, scalars: values })
}

//! A QoI's distribution from a sample of its values: quantiles (numpy's linear interpolation), a histogram,
//! exceedance probabilities, and for Monte Carlo samples the 95 % intervals (Wilson for probabilities, order
//! statistics for quantiles).

use super::request::{Exceedance, Histogram, Quantile, Source, Summary, Wanted};

/// Bins of every QoI histogram.
pub const HISTOGRAM_BINS: usize = 40;
/// The two-sided 95 % normal quantile.
const Z95: f64 = 1.959963984540054;

/// The p-quantile of sorted values by linear interpolation between order statistics (numpy's default):
/// `h = (n - 1) p`, `x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h])`.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 1 {
        return sorted[0];
    }
    let h = (n - 1) as f64 * p;
    let lo = (h.floor() as usize).min(n - 1);
    let hi = (lo + 1).min(n - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Wilson's 95 % interval for `k` successes of `n`.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z95 * Z95;
    let denominator = 1.0 + z2 / n;
    let center = (p + z2 / (2.0 * n)) / denominator;
    let half = Z95 / denominator * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((center - half).max(0.0), (center + half).min(1.0))
}

/// A 95 % interval for the p-quantile from order statistics: ranks `n p -+ 1.96 sqrt(n p (1 - p))` (the
/// binomial's normal approximation), rounded outwards and clamped to the sample.
pub fn quantile_interval(sorted: &[f64], p: f64) -> (f64, f64) {
    let n = sorted.len() as f64;
    let spread = Z95 * (n * p * (1.0 - p)).sqrt();
    let lo = ((n * p - spread).floor().max(1.0) as usize).min(sorted.len());
    let hi = ((n * p + spread).ceil().max(1.0) as usize).min(sorted.len());
    (sorted[lo - 1], sorted[hi - 1])
}

/// The density histogram of sorted values: [`HISTOGRAM_BINS`] equal bins from the smallest to the largest,
/// the last bin closed; one bin of width 1 around the value if all are equal.
pub fn histogram(sorted: &[f64]) -> Histogram {
    let (lo, hi) = (sorted[0], sorted[sorted.len() - 1]);
    let n = sorted.len() as f64;
    if hi <= lo {
        return Histogram { edges: vec![lo - 0.5, lo + 0.5], density: vec![1.0] };
    }
    let width = (hi - lo) / HISTOGRAM_BINS as f64;
    let edges: Vec<f64> = (0..=HISTOGRAM_BINS).map(|b| lo + (hi - lo) * b as f64 / HISTOGRAM_BINS as f64).collect();
    let mut counts = vec![0usize; HISTOGRAM_BINS];
    for &x in sorted {
        let b = (((x - lo) / width) as usize).min(HISTOGRAM_BINS - 1);
        counts[b] += 1;
    }
    Histogram { edges, density: counts.iter().map(|&c| c as f64 / (n * width)).collect() }
}

/// Mean and sample standard deviation (n - 1) of values, two-pass.
pub fn sample_moments(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let m2: f64 = values.iter().map(|x| (x - mean) * (x - mean)).sum();
    (mean, (m2 / (n - 1.0)).sqrt())
}

/// The distribution of a QoI from its values (non-empty): Monte Carlo samples (`Source::Samples`, with
/// 95 % intervals and the sample moments) or surrogate draws (`Source::Surrogate`, moments given by the
/// method's own rule).
pub fn summarize(
    values: &[f64],
    wanted: &Wanted,
    probabilities: &[f64],
    from: Source,
    moments: Option<(f64, f64)>,
) -> Summary {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let samples = from == Source::Samples;
    let (mean, std) = moments.unwrap_or_else(|| sample_moments(values));
    let quantiles = probabilities
        .iter()
        .map(|&p| Quantile {
            probability: p,
            value: quantile(&sorted, p),
            ci95: samples.then(|| quantile_interval(&sorted, p)),
        })
        .collect();
    let exceedance = wanted
        .thresholds
        .iter()
        .map(|&t| {
            // Strict: the values above t are those after the last one <= t.
            let k = sorted.len() - sorted.partition_point(|&x| x <= t);
            Exceedance {
                threshold: t,
                probability: k as f64 / sorted.len() as f64,
                ci95: samples.then(|| wilson(k, sorted.len())),
            }
        })
        .collect();
    let draws = values.len() as u64;
    Summary { mean, std, quantiles, histogram: histogram(&sorted), exceedance, from, draws, error_estimate: None }
}

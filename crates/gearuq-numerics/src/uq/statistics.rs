//! Streaming, mergeable moments of trajectories: mean, M2, M3, M4 at every (grid point, coordinate).
//!
//! A chunk of samples is accumulated as power sums of `x - reference` (the reference is a nearby trajectory, so
//! the sums do not cancel), turned into central moments at the end of the chunk, and chunks are merged with
//! Chan's and Pebay's pairwise formulas in a fixed order. The result therefore depends only on how samples are
//! cut into chunks, never on how many threads ran them.

use multiversion::multiversion;

/// Weighted power sums `sum w`, `sum w d^k` (k = 1..4) of deviations `d = x - reference`, per (point, coordinate).
///
/// Layout: `sums[(point * 4 + k) * coords + coord]` holds the sum of `w d^(k+1)`, so one point's sums are one
/// contiguous block, the shape the batch integrator writes.
#[derive(Debug, Clone)]
pub struct PowerSums {
    /// Number of grid points.
    pub points: usize,
    /// Number of coordinates per point.
    pub coords: usize,
    /// Total weight (the sample count for Monte Carlo).
    pub weight: f64,
    /// Number of trajectories added.
    pub count: u64,
    /// The sums, laid out as above.
    pub sums: Vec<f64>,
}

impl PowerSums {
    /// Empty sums.
    pub fn new(points: usize, coords: usize) -> Self {
        PowerSums { points, coords, weight: 0.0, count: 0, sums: vec![0.0; 4 * points * coords] }
    }

    /// Empty sums in `buffer`'s memory (its contents are cleared): a buffer kept from earlier sums is already
    /// mapped, so zeroing it costs no page faults.
    pub fn reusing(mut buffer: Vec<f64>, points: usize, coords: usize) -> Self {
        buffer.clear();
        buffer.resize(4 * points * coords, 0.0);
        PowerSums { points, coords, weight: 0.0, count: 0, sums: buffer }
    }

    /// Adds the values `x` (one per coordinate) of one trajectory at `point`, with weight `w`.
    #[inline]
    pub fn add_point(&mut self, point: usize, x: &[f64], reference: &[f64], w: f64) {
        let c = self.coords;
        let block = &mut self.sums[point * 4 * c..(point + 1) * 4 * c];
        for i in 0..c {
            let d = x[i] - reference[i];
            let d2 = d * d;
            block[i] += w * d;
            block[c + i] += w * d2;
            block[2 * c + i] += w * d2 * d;
            block[3 * c + i] += w * d2 * d2;
        }
    }

    /// Counts one finished trajectory of weight `w`.
    pub fn finish_trajectory(&mut self, w: f64) {
        self.weight += w;
        self.count += 1;
    }
}

/// Central moments per entry: `mean`, and the sums `M2, M3, M4` of `w (x - mean)^k` (not divided by the weight).
#[derive(Debug, Clone, PartialEq)]
pub struct Moments {
    /// Total weight (sample count for Monte Carlo).
    pub weight: f64,
    /// Number of trajectories.
    pub count: u64,
    /// Mean of each entry.
    pub mean: Vec<f64>,
    /// Sum of w (x - mean)^2.
    pub m2: Vec<f64>,
    /// Sum of w (x - mean)^3.
    pub m3: Vec<f64>,
    /// Sum of w (x - mean)^4.
    pub m4: Vec<f64>,
}

impl Moments {
    /// No samples yet.
    pub fn empty(entries: usize) -> Self {
        Moments {
            weight: 0.0,
            count: 0,
            mean: vec![0.0; entries],
            m2: vec![0.0; entries],
            m3: vec![0.0; entries],
            m4: vec![0.0; entries],
        }
    }

    /// Central moments of a chunk from its power sums about `reference` (`points * coords`, point-major).
    pub fn from_power_sums(p: &PowerSums, reference: &[f64]) -> Self {
        let mut out = Moments::empty(p.points * p.coords);
        out.weight = p.weight;
        out.count = p.count;
        out.write_power_sums(0, p, reference);
        out
    }

    /// Writes [`Moments::from_power_sums`]'s entries of `p` into entries `offset..offset + points * coords`,
    /// the same bits, leaving the weight, the count and the other entries alone: a chunk's moments of several
    /// kinds of sums (coordinates, derived outputs) laid out one after the other in memory kept from earlier
    /// chunks, instead of fresh moments joined by [`Moments::concat`].
    pub fn write_power_sums(&mut self, offset: usize, p: &PowerSums, reference: &[f64]) {
        let c = p.coords;
        let entries = offset..offset + p.points * c;
        if p.weight == 0.0 {
            for v in [&mut self.mean, &mut self.m2, &mut self.m3, &mut self.m4] {
                v[entries.clone()].fill(0.0);
            }
            return;
        }
        let n = p.weight;
        let (mean, m2) = (&mut self.mean[entries.clone()], &mut self.m2[entries.clone()]);
        let (m3, m4) = (&mut self.m3[entries.clone()], &mut self.m4[entries]);
        for j in 0..p.points {
            let block = &p.sums[j * 4 * c..(j + 1) * 4 * c];
            for i in 0..c {
                let e = j * c + i;
                let (s1, s2, s3, s4) = (block[i], block[c + i], block[2 * c + i], block[3 * c + i]);
                let m = s1 / n;
                mean[e] = reference[e] + m;
                m2[e] = (s2 - m * s1).max(0.0);
                m3[e] = s3 - 3.0 * m * s2 + 2.0 * n * m * m * m;
                m4[e] = (s4 - 4.0 * m * s3 + 6.0 * m * m * s2 - 3.0 * n * m * m * m * m).max(0.0);
            }
        }
    }

    /// `self`'s entries followed by `other`'s, for moments of the same runs (same weight and count).
    pub fn concat(mut self, other: &Moments) -> Moments {
        debug_assert!(self.count == other.count || other.mean.is_empty() || self.mean.is_empty());
        if self.mean.is_empty() {
            self.weight = other.weight;
            self.count = other.count;
        }
        self.mean.extend_from_slice(&other.mean);
        self.m2.extend_from_slice(&other.m2);
        self.m3.extend_from_slice(&other.m3);
        self.m4.extend_from_slice(&other.m4);
        self
    }

    /// Merges `other` into `self` (Chan et al. for M2, Pebay 2008 for M3 and M4).
    pub fn merge(&mut self, other: &Moments) {
        if other.weight == 0.0 {
            return;
        }
        if self.weight == 0.0 {
            *self = other.clone();
            return;
        }
        let (na, nb) = (self.weight, other.weight);
        let n = na + nb;
        for e in 0..self.mean.len() {
            let delta = other.mean[e] - self.mean[e];
            let d2 = delta * delta;
            let (m2a, m2b, m3a, m3b) = (self.m2[e], other.m2[e], self.m3[e], other.m3[e]);
            self.mean[e] += delta * nb / n;
            self.m4[e] += other.m4[e]
                + d2 * d2 * na * nb * (na * na - na * nb + nb * nb) / (n * n * n)
                + 6.0 * d2 * (na * na * m2b + nb * nb * m2a) / (n * n)
                + 4.0 * delta * (na * m3b - nb * m3a) / n;
            self.m3[e] += m3b + d2 * delta * na * nb * (na - nb) / (n * n) + 3.0 * delta * (na * m2b - nb * m2a) / n;
            self.m2[e] += m2b + d2 * na * nb / n;
        }
        self.weight = n;
        self.count += other.count;
    }

    /// Sample statistics for unit-weight samples: mean, std (n - 1), and the standard error of each.
    ///
    /// The standard error of the std comes from the sample's fourth central moment:
    /// `Var(s^2) = (mu4 - (n - 3)/(n - 1) s^4) / n`, and `se(s) = sqrt(Var(s^2)) / (2 s)` (delta method).
    pub fn sample_statistics(&self) -> SampleStatistics {
        let n = self.weight;
        let entries = self.mean.len();
        let mut st = SampleStatistics {
            mean: self.mean.clone(),
            std: vec![0.0; entries],
            mean_stderr: vec![0.0; entries],
            std_stderr: vec![0.0; entries],
        };
        if n < 2.0 {
            return st;
        }
        for e in 0..entries {
            let var = self.m2[e] / (n - 1.0);
            let s = var.sqrt();
            st.std[e] = s;
            st.mean_stderr[e] = (var / n).sqrt();
            let mu4 = self.m4[e] / n;
            let var_of_var = ((mu4 - (n - 3.0) / (n - 1.0) * var * var) / n).max(0.0);
            st.std_stderr[e] = if s > 0.0 { var_of_var.sqrt() / (2.0 * s) } else { 0.0 };
        }
        st
    }

    /// Population statistics for quadrature weights that sum to one: mean and std.
    pub fn quadrature_statistics(&self) -> (Vec<f64>, Vec<f64>) {
        let std = self.m2.iter().map(|&m2| (m2 / self.weight).max(0.0).sqrt()).collect();
        (self.mean.clone(), std)
    }
}

/// Grid points per task of [`quadrature_mean_std`]'s pass: enough entries per task to hide the fan-out.
const POINTS_PER_TASK: usize = 512;

/// The mean and std per entry of a quadrature rule whose runs were summed in `blocks` (power sums about
/// `reference`, weights summing to one over all blocks): what [`Moments::from_power_sums`] of each block,
/// [`Moments::merge`]d in block order into [`Moments::empty`], then [`Moments::quadrature_statistics`] give, bit
/// for bit, in one pass over the blocks with no moments in between. The third and fourth moments are left out:
/// the statistics do not read them, and a merge's mean and M2 do not depend on them. Each entry is computed on
/// its own, the blocks in order, so splitting the points between threads does not change a bit.
pub fn quadrature_mean_std(blocks: &[&PowerSums], reference: &[f64]) -> (Vec<f64>, Vec<f64>) {
    use rayon::prelude::*;
    let Some(first) = blocks.first() else { return (Vec::new(), Vec::new()) };
    let (points, c) = (first.points, first.coords);
    assert!(blocks.iter().all(|b| b.points == points && b.coords == c), "blocks of different shapes");
    assert_eq!(reference.len(), points * c, "the reference does not fit the sums");
    if points * c == 0 {
        return (Vec::new(), Vec::new());
    }
    // Blocks without weight (all their runs failed) are skipped by the merge; the total weight is the
    // merge's running sum, in block order.
    let weighted: Vec<&PowerSums> = blocks.iter().copied().filter(|b| b.weight != 0.0).collect();
    let total = weighted.iter().skip(1).fold(weighted.first().map_or(0.0, |b| b.weight), |na, b| na + b.weight);
    let (mut mean, mut std) = (vec![0.0; points * c], vec![0.0; points * c]);
    let chunk = POINTS_PER_TASK * c;
    mean.par_chunks_mut(chunk).zip(std.par_chunks_mut(chunk)).enumerate().for_each(|(task, (mean, std))| {
        let entries = task * chunk..task * chunk + mean.len();
        let mut na = 0.0;
        for (b, p) in weighted.iter().enumerate() {
            let first = b == 0;
            let nb = p.weight;
            let n = if first { nb } else { na + nb };
            let sums = &p.sums[entries.start * 4..entries.end * 4];
            merge_block(first, (na, nb, n), (sums, &reference[entries.clone()]), mean, std, c);
            na = n;
        }
        for m2 in std.iter_mut() {
            *m2 = (*m2 / total).max(0.0).sqrt();
        }
    });
    (mean, std)
}

/// One block of [`quadrature_mean_std`] over a run of points: its mean and M2 per entry by the expressions of
/// [`Moments::from_power_sums`], merged into `mean` and `m2` (the first block: written there) by those of
/// [`Moments::merge`] with the weights `(na, nb, na + nb)`, term for term. The loop runs across a point's
/// coordinates, compiled for AVX-512 and AVX2 as well (plain divides, multiplies and adds: the same bits).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn merge_block(
    first: bool,
    (na, nb, n): (f64, f64, f64),
    (sums, reference): (&[f64], &[f64]),
    mean: &mut [f64],
    m2: &mut [f64],
    c: usize,
) {
    let points = sums.chunks_exact(4 * c).zip(reference.chunks_exact(c));
    for (((block, reference), mean), m2) in points.zip(mean.chunks_exact_mut(c)).zip(m2.chunks_exact_mut(c)) {
        let (s1, s2) = (&block[..c], &block[c..2 * c]);
        if first {
            for i in 0..c {
                let m = s1[i] / nb;
                mean[i] = reference[i] + m;
                m2[i] = (s2[i] - m * s1[i]).max(0.0);
            }
        } else {
            for i in 0..c {
                let m = s1[i] / nb;
                let (mean_b, m2_b) = (reference[i] + m, (s2[i] - m * s1[i]).max(0.0));
                let delta = mean_b - mean[i];
                let d2 = delta * delta;
                mean[i] += delta * nb / n;
                m2[i] += m2_b + d2 * na * nb / n;
            }
        }
    }
}

/// Monte Carlo statistics per entry.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleStatistics {
    /// Sample mean.
    pub mean: Vec<f64>,
    /// Sample standard deviation (n - 1).
    pub std: Vec<f64>,
    /// Standard error of the mean.
    pub mean_stderr: Vec<f64>,
    /// Standard error of the standard deviation.
    pub std_stderr: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn direct(xs: &[f64]) -> (f64, f64, f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        let c = |k: i32| xs.iter().map(|x| (x - m).powi(k)).sum::<f64>();
        (m, c(2), c(3), c(4))
    }

    #[test]
    fn chunked_merge_matches_two_pass_moments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f64> = (0..1000).map(|_| 1e-3 + 2e-6 * rng.random::<f64>().powi(2)).collect();
        let reference = [1e-3];
        let mut total = Moments::empty(1);
        for chunk in xs.chunks(137) {
            let mut p = PowerSums::new(1, 1);
            for &x in chunk {
                p.add_point(0, &[x], &reference, 1.0);
                p.finish_trajectory(1.0);
            }
            total.merge(&Moments::from_power_sums(&p, &reference));
        }
        let (m, m2, m3, m4) = direct(&xs);
        assert!((total.mean[0] - m).abs() <= 1e-14 * m.abs());
        assert!((total.m2[0] - m2).abs() <= 1e-10 * m2);
        assert!((total.m3[0] - m3).abs() <= 1e-8 * m3.abs().max(1e-30));
        assert!((total.m4[0] - m4).abs() <= 1e-8 * m4);
        assert_eq!(total.count, 1000);
    }

    #[test]
    fn quadrature_mean_std_is_the_merged_moments_statistics_bit_for_bit_on_any_pool() {
        // Three blocks of weighted runs (one whose runs all failed: no weight), more points than one task takes
        // and a part task at the end.
        let (points, coords) = (POINTS_PER_TASK * 2 + 77, 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let reference: Vec<f64> = (0..points * coords).map(|e| 1e-3 * (e as f64).sin()).collect();
        let blocks: Vec<PowerSums> = [5, 0, 7]
            .iter()
            .map(|&runs| {
                let mut p = PowerSums::new(points, coords);
                for _ in 0..runs {
                    let w = 0.05 * rng.random::<f64>();
                    for j in 0..points {
                        let r = &reference[j * coords..(j + 1) * coords];
                        let x: Vec<f64> = r.iter().map(|&r| r + 1e-5 * rng.random::<f64>()).collect();
                        p.add_point(j, &x, r, w);
                    }
                    p.finish_trajectory(w);
                }
                p
            })
            .collect();
        let mut merged = Moments::empty(points * coords);
        for b in &blocks {
            merged.merge(&Moments::from_power_sums(b, &reference));
        }
        let expected = merged.quadrature_statistics();
        let bits = |(m, s): (Vec<f64>, Vec<f64>)| m.iter().chain(&s).map(|x| x.to_bits()).collect::<Vec<_>>();
        let refs: Vec<&PowerSums> = blocks.iter().collect();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let got = pool.install(|| quadrature_mean_std(&refs, &reference));
            assert_eq!(bits(got), bits(expected.clone()), "{threads} threads");
        }
        assert!(expected.1.iter().all(|&s| s > 0.0));
        // No weight at all: the empty moments' zeros.
        let none = quadrature_mean_std(&[&blocks[1]], &reference);
        assert!(none.0.iter().chain(&none.1).all(|&x| x == 0.0));
    }

    #[test]
    fn std_stderr_of_gaussian_sample_is_near_sigma_over_sqrt_2n() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let n = 200_000;
        let mut p = PowerSums::new(1, 1);
        for _ in 0..n {
            let x: f64 = rng.sample(rand_distr::StandardNormal);
            p.add_point(0, &[3.0 * x], &[0.0], 1.0);
            p.finish_trajectory(1.0);
        }
        let st = Moments::from_power_sums(&p, &[0.0]).sample_statistics();
        assert!((st.std[0] - 3.0).abs() < 4.0 * 3.0 / (2.0 * n as f64).sqrt());
        let expected = 3.0 / (2.0 * n as f64).sqrt();
        assert!((st.std_stderr[0] / expected - 1.0).abs() < 0.02, "{} vs {expected}", st.std_stderr[0]);
        assert!((st.mean_stderr[0] / (3.0 / (n as f64).sqrt()) - 1.0).abs() < 0.01);
    }
}

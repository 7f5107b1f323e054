//! Streaming, mergeable moments of trajectories: mean, M2, M3, M4 at every (grid point, coordinate).
//!
//! A chunk of samples is accumulated as power sums of `x - reference` (the reference is a nearby trajectory, so
//! the sums do not cancel), turned into central moments at the end of the chunk, and chunks are merged with
//! Chan's and Pebay's pairwise formulas in a fixed order. The result therefore depends only on how samples are
//! cut into chunks, never on how many threads ran them.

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
        let c = p.coords;
        let mut out = Moments::empty(p.points * c);
        out.weight = p.weight;
        out.count = p.count;
        if p.weight == 0.0 {
            return out;
        }
        let n = p.weight;
        for j in 0..p.points {
            let block = &p.sums[j * 4 * c..(j + 1) * 4 * c];
            for i in 0..c {
                let e = j * c + i;
                let (s1, s2, s3, s4) = (block[i], block[c + i], block[2 * c + i], block[3 * c + i]);
                let m = s1 / n;
                out.mean[e] = reference[e] + m;
                out.m2[e] = (s2 - m * s1).max(0.0);
                out.m3[e] = s3 - 3.0 * m * s2 + 2.0 * n * m * m * m;
                out.m4[e] = (s4 - 4.0 * m * s3 + 6.0 * m * m * s2 - 3.0 * n * m * m * m * m).max(0.0);
            }
        }
        out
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

//! Monte Carlo on a randomised design (Latin hypercube or scrambled Sobol points, [`super::designs`]) run as R
//! independent replicates of M = N / R points.
//!
//! A design's points are not independent, so the i.i.d. formulas for the standard errors do not apply (they
//! overstate a Latin hypercube's and a Sobol design's error, by far for smooth responses). What is independent
//! is the replicates: each is its own design from its own randomisation, so the R replicate estimates of a
//! mean or a std are i.i.d., and their spread over sqrt(R) is an honest standard error of their average. The
//! reported mean and std are those of all N samples pooled (the mean equals the replicates' average).
//!
//! Samples run in the chunks of [`super::monte_carlo::CHUNK`], cut at replicate boundaries; a replicate's chunks
//! merge in order, and each finished replicate is folded into the pooled moments and the spread of the
//! estimates, in replicate order, and dropped: the result is bitwise the same whatever the thread count, and
//! memory does not grow with N (apart from the QoIs' values, one number per sample, as for random sampling).

use super::designs::{Design, Sampling};
use super::monte_carlo::{output_from, Sampler, CHUNK};
use super::qoi::{quantile, Request};
use super::sampling::describe_failures;
use super::special::{beta_i, invert_cdf, ln_gamma};
use super::statistics::{Moments, SampleStatistics};
use super::{Control, Problem, SolveError, SolverOutput};

/// Replicates when the spec gives none.
pub const DEFAULT_REPLICATES: u64 = 16;

/// The running spread of the replicates' estimates of every entry's mean and std: sums of their deviations
/// from the first replicate's (so the sums do not cancel).
struct Spread {
    count: u64,
    first: Option<(Vec<f64>, Vec<f64>)>,
    /// Sums of `d`, `d^2` of the mean's deviations, then of the std's.
    sums: [Vec<f64>; 4],
}

impl Spread {
    fn new(entries: usize) -> Self {
        Spread { count: 0, first: None, sums: std::array::from_fn(|_| vec![0.0; entries]) }
    }

    fn add(&mut self, st: &SampleStatistics) {
        self.count += 1;
        let (first_mean, first_std) = self.first.get_or_insert_with(|| (st.mean.clone(), st.std.clone()));
        for e in 0..st.mean.len() {
            let (dm, ds) = (st.mean[e] - first_mean[e], st.std[e] - first_std[e]);
            self.sums[0][e] += dm;
            self.sums[1][e] += dm * dm;
            self.sums[2][e] += ds;
            self.sums[3][e] += ds * ds;
        }
    }

    /// The standard errors of the replicates' average mean and std: their sample std over sqrt(R).
    fn stderr(&self) -> (Vec<f64>, Vec<f64>) {
        let r = self.count as f64;
        let se = |s1: &[f64], s2: &[f64]| -> Vec<f64> {
            s1.iter().zip(s2).map(|(a, b)| ((b - a * a / r).max(0.0) / (r - 1.0) / r).sqrt()).collect()
        };
        (se(&self.sums[0], &self.sums[1]), se(&self.sums[2], &self.sums[3]))
    }
}

/// Checks a replicated run's sizes: at least 2 replicates, `samples` a multiple of them, at least 2 samples in
/// each (a replicate's std needs two).
pub fn check_sizes(samples: u64, replicates: u64) -> Result<u64, String> {
    if replicates < 2 {
        return Err(format!("{replicates} replicates: the standard errors need at least 2"));
    }
    if !samples.is_multiple_of(replicates) {
        return Err(format!("{samples} samples are not a multiple of the {replicates} replicates"));
    }
    let per = samples / replicates;
    if per < 2 {
        return Err(format!("{samples} samples in {replicates} replicates leave {per} per replicate; each needs 2"));
    }
    Ok(per)
}

/// Solves the problem by Monte Carlo on `sampling`'s design: `samples` samples in `replicates` replicates, with
/// `request`'s derived outputs, QoIs and contact check.
pub fn solve_with(
    problem: &Problem,
    request: &Request,
    sampling: Sampling,
    (samples, replicates): (u64, u64),
    seed: u64,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    let per = check_sizes(samples, replicates).map_err(SolveError::Invalid)?;
    let design = Design::new(sampling, problem.inputs.len(), per, seed).map_err(SolveError::Invalid)?;
    let sampler = Sampler::with_design(problem, request, seed, Some(design))?;
    let entries = sampler.entries();
    let chunks: Vec<(u64, u64)> = (0..replicates)
        .flat_map(|r| {
            let end = (r + 1) * per;
            (r * per..end).step_by(CHUNK as usize).map(move |s| (s, (s + CHUNK).min(end)))
        })
        .collect();
    let mut spread = Spread::new(entries);
    let mut pooled = Moments::empty(entries);
    let mut replicate = (0, Moments::empty(entries));
    let mut failures = Vec::new();
    let mut values: Vec<Vec<f64>> = Vec::new();
    let finish = |m: &Moments, spread: &mut Spread, pooled: &mut Moments| {
        spread.add(&m.sample_statistics());
        pooled.merge(m);
    };
    sampler.run_each(&chunks, control, (0, chunks.len() as u64), |i, chunk| {
        let r = chunks[i].0 / per;
        if r != replicate.0 {
            finish(&replicate.1, &mut spread, &mut pooled);
            replicate = (r, Moments::empty(entries));
        }
        replicate.1.merge(&chunk.moments);
        failures.extend(chunk.failures);
        values.resize(values.len().max(chunk.values.len()), Vec::new());
        for (all, v) in values.iter_mut().zip(chunk.values) {
            all.extend(v);
        }
    })?;
    if !failures.is_empty() {
        return Err(SolveError::Diverged(describe_failures(problem, &failures, samples, "sample")));
    }
    finish(&replicate.1, &mut spread, &mut pooled);
    let mut st = pooled.sample_statistics();
    (st.mean_stderr, st.std_stderr) = spread.stderr();
    let mut out = output_from(problem, &sampler.request, &st, pooled.count, Some(&values));
    replicate_intervals(&mut out, &values, per);
    out.warnings.extend(super::tail_mass::warnings(problem, &pooled));
    Ok(out)
}

/// Replaces the QoIs' 95 % intervals, which for i.i.d. samples come from order statistics and Wilson's
/// formula, by the replicates' own: the estimate plus or minus Student's t (R - 1 degrees of freedom) times the
/// spread of the R replicate estimates over sqrt(R).
fn replicate_intervals(out: &mut SolverOutput, values: &[Vec<f64>], per: u64) {
    for (summary, v) in out.quantities.iter_mut().zip(values) {
        let replicates: Vec<Vec<f64>> = v
            .chunks(per as usize)
            .map(|c| {
                let mut sorted = c.to_vec();
                sorted.sort_by(f64::total_cmp);
                sorted
            })
            .collect();
        let r = replicates.len() as f64;
        let t = student_t_975(r - 1.0);
        let half = |estimates: Vec<f64>| -> f64 {
            let mean = estimates.iter().sum::<f64>() / r;
            let var = estimates.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / (r - 1.0);
            t * (var / r).sqrt()
        };
        for q in &mut summary.quantiles {
            let h = half(replicates.iter().map(|s| quantile(s, q.probability)).collect());
            q.ci95 = Some((q.value - h, q.value + h));
        }
        for e in &mut summary.exceedance {
            let share = |s: &Vec<f64>| (s.len() - s.partition_point(|&x| x <= e.threshold)) as f64 / s.len() as f64;
            let h = half(replicates.iter().map(share).collect());
            e.ci95 = Some(((e.probability - h).max(0.0), (e.probability + h).min(1.0)));
        }
    }
}

/// Student's t quantile at 0.975 for `dof` degrees of freedom: `P(|T| > t) = 0.05` is `I_x(dof/2, 1/2) = 0.05`
/// at `x = dof / (dof + t^2)`.
pub fn student_t_975(dof: f64) -> f64 {
    let (a, b) = (0.5 * dof, 0.5);
    let log_beta = ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b);
    let density = |x: f64| ((a - 1.0) * x.ln() + (b - 1.0) * (1.0 - x).ln() - log_beta).exp();
    let x = invert_cdf(|x| beta_i(a, b, x), density, 0.05, 0.0, 1.0);
    (dof * (1.0 - x) / x).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn student_t_quantiles_match_the_tables() {
        for (dof, t) in [(1.0, 12.706_204_736), (4.0, 2.776_445_105), (15.0, 2.131_449_546), (1000.0, 1.962_339_08)] {
            assert!((student_t_975(dof) - t).abs() < 1e-7 * t, "{dof}: {}", student_t_975(dof));
        }
    }

    #[test]
    fn sizes_that_do_not_split_into_replicates_are_refused() {
        assert_eq!(check_sizes(1600, 16), Ok(100));
        assert!(check_sizes(1000, 16).unwrap_err().contains("multiple"));
        assert!(check_sizes(1000, 1).unwrap_err().contains("at least 2"));
        assert!(check_sizes(16, 16).unwrap_err().contains("each needs 2"));
    }
}

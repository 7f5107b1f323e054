//! Monte Carlo: seeded samples of the germs, one deterministic run each, streamed into mergeable moments.
//!
//! Sample i draws its germs from ChaCha8 seeded with the job's seed, on stream i: a sample's values do not
//! depend on which thread runs it or how samples are batched. Samples are cut into fixed chunks of
//! [`CHUNK`]; each chunk accumulates on its own, and chunks are merged in index order. The result is therefore
//! bitwise the same for a seed whatever the number of threads.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::statistics::{Moments, PowerSums};
use super::{system_at, Control, Problem, Series, SolveError, SolverOutput};
use crate::dynamics::batch::{accumulate_batch, StepPlan, Stepper};
use crate::dynamics::{DynamicsError, LinearSystem, Schedule};

/// Samples per chunk: the unit of parallel work and of merging. Changing it changes results in the last bits.
pub const CHUNK: u64 = 256;

/// The germs of sample `index` for a seed.
pub fn sample_germs(problem: &Problem, seed: u64, index: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    problem.inputs.iter().map(|d| d.sample_germ(&mut rng)).collect()
}

/// A trajectory accumulator for systems of the problem's size: the fast fixed-size stepper for the sizes that
/// have one, the reference integrator otherwise.
pub(crate) struct Runner<'a> {
    schedule: &'a Schedule,
    plan: StepPlan,
    dof: usize,
}

impl<'a> Runner<'a> {
    pub(crate) fn new(schedule: &'a Schedule, levels: usize, dof: usize) -> Self {
        Runner { schedule, plan: StepPlan::new(schedule, levels), dof }
    }

    /// Integrates a batch of systems together (the fast path tiles time across them) and adds their weighted
    /// power sums about `reference` into `sums`; one outcome per system, in order.
    pub(crate) fn accumulate_batch(
        &self,
        systems: &[LinearSystem],
        weights: &[f64],
        reference: &[f64],
        sums: &mut PowerSums,
    ) -> Vec<Result<(), DynamicsError>> {
        fn fixed<const N: usize>(
            runner: &Runner,
            systems: &[LinearSystem],
            weights: &[f64],
            reference: &[f64],
            sums: &mut PowerSums,
        ) -> Vec<Result<(), DynamicsError>> {
            let built: Vec<Result<Stepper<N>, DynamicsError>> =
                systems.iter().map(|s| Stepper::<N>::new(s, runner.schedule)).collect();
            let (mut steppers, mut kept) = (Vec::new(), Vec::new());
            for (b, &w) in built.iter().zip(weights) {
                if let Ok(s) = b {
                    steppers.push(s.clone());
                    kept.push(w);
                }
            }
            let mut outcomes = accumulate_batch(&steppers, &kept, &runner.plan, reference, &mut sums.sums).into_iter();
            built
                .into_iter()
                .zip(weights)
                .map(|(b, &w)| {
                    let outcome = b.and_then(|_| outcomes.next().expect("one outcome per stepper"));
                    if outcome.is_ok() {
                        sums.finish_trajectory(w);
                    }
                    outcome
                })
                .collect()
        }
        match self.dof {
            8 => fixed::<8>(self, systems, weights, reference, sums),
            1 => fixed::<1>(self, systems, weights, reference, sums),
            2 => fixed::<2>(self, systems, weights, reference, sums),
            _ => systems.iter().zip(weights).map(|(s, &w)| self.accumulate(s, reference, w, sums)).collect(),
        }
    }

    /// Integrates `system` and adds its weighted power sums about `reference` into `sums`.
    pub(crate) fn accumulate(
        &self,
        system: &LinearSystem,
        reference: &[f64],
        weight: f64,
        sums: &mut PowerSums,
    ) -> Result<(), DynamicsError> {
        match self.dof {
            8 => Stepper::<8>::new(system, self.schedule)?.accumulate(&self.plan, reference, weight, &mut sums.sums)?,
            1 => Stepper::<1>::new(system, self.schedule)?.accumulate(&self.plan, reference, weight, &mut sums.sums)?,
            2 => Stepper::<2>::new(system, self.schedule)?.accumulate(&self.plan, reference, weight, &mut sums.sums)?,
            n => {
                let integrator = crate::dynamics::Integrator::new(system, self.schedule)?;
                integrator.run(self.schedule, |j, q| {
                    sums.add_point(j, q.as_slice(), &reference[j * n..(j + 1) * n], weight);
                    true
                })?;
            }
        }
        sums.finish_trajectory(weight);
        Ok(())
    }
}

/// The trajectory at the inputs' means, flattened point-major: the shift that keeps power sums from cancelling.
/// Zero where the nominal system itself cannot be integrated.
pub(crate) fn nominal_reference(problem: &Problem) -> Vec<f64> {
    let n = problem.system.dof();
    let zero = vec![0.0; problem.schedule.points() * n];
    let values = problem.values_at(&vec![0.0; problem.inputs.len()]);
    let Ok(system) = problem.system.system_at(&values) else { return zero };
    match crate::dynamics::integrate(&system, problem.schedule) {
        Ok(path) => path.iter().flat_map(|q| q.iter().copied()).collect(),
        Err(_) => zero,
    }
}

/// A sample that could not be integrated.
#[derive(Debug, Clone)]
pub(crate) struct Failure {
    pub index: u64,
    pub values: Vec<f64>,
    pub reason: String,
}

/// Describes failed samples or nodes: how many, which values, and the range they span.
pub(crate) fn describe_failures(problem: &Problem, failures: &[Failure], total: u64, what: &str) -> String {
    let shown: Vec<String> = failures
        .iter()
        .take(5)
        .map(|f| format!("{what} {} at {}: {}", f.index, problem.describe(&f.values), f.reason))
        .collect();
    let mut ranges = Vec::new();
    for i in 0..problem.inputs.len() {
        let lo = failures.iter().map(|f| f.values[i]).fold(f64::INFINITY, f64::min);
        let hi = failures.iter().map(|f| f.values[i]).fold(f64::NEG_INFINITY, f64::max);
        ranges.push(format!("{} in [{lo:.6}, {hi:.6}]", problem.system.input_name(i)));
    }
    format!(
        "{} of {total} {what}s diverged or could not be integrated ({}); the failing values span {}",
        failures.len(),
        shown.join("; "),
        ranges.join(", ")
    )
}

fn classify(e: DynamicsError) -> String {
    match e {
        DynamicsError::Diverged { step, magnitude, .. } => format!("diverged by step {step} (|q| = {magnitude:.3e})"),
        other => other.to_string(),
    }
}

/// Runs samples `[start, end)` and returns their moments (and failures).
fn run_chunk(
    problem: &Problem,
    runner: &Runner,
    reference: &[f64],
    seed: u64,
    start: u64,
    end: u64,
    control: &dyn Control,
) -> Result<(Moments, Vec<Failure>), SolveError> {
    let n = problem.system.dof();
    let mut sums = PowerSums::new(problem.schedule.points(), n);
    let mut failures = Vec::new();
    let mut systems = Vec::with_capacity((end - start) as usize);
    let mut accepted = Vec::with_capacity(systems.capacity());
    for index in start..end {
        if control.cancelled() {
            return Err(SolveError::Cancelled);
        }
        let values = problem.values_at(&sample_germs(problem, seed, index));
        match system_at(problem, &values) {
            Ok(system) => {
                systems.push(system);
                accepted.push((index, values));
            }
            Err(e) => failures.push(Failure { index, values, reason: e.to_string() }),
        }
    }
    let weights = vec![1.0; systems.len()];
    let outcomes = runner.accumulate_batch(&systems, &weights, reference, &mut sums);
    for ((index, values), outcome) in accepted.into_iter().zip(outcomes) {
        if let Err(e) = outcome {
            failures.push(Failure { index, values, reason: classify(e) });
        }
    }
    Ok((Moments::from_power_sums(&sums, reference), failures))
}

/// Solves the problem by Monte Carlo with `samples` samples.
pub fn solve(problem: &Problem, samples: u64, seed: u64, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    if samples < 2 {
        return Err(SolveError::Invalid("Monte Carlo needs at least 2 samples".into()));
    }
    let moments = moments(problem, 0, samples, seed, control)?;
    Ok(output(problem, &moments))
}

/// The merged moments of samples `[first, first + count)`, reduced as one run reduces them: chunk by chunk,
/// each merged into the running total in chunk order.
///
/// Merging the totals of two sample ranges is *not* the same reduction: floating-point merges do not
/// associate, so `(c0 + c1) + (c2 + c3)` differs in the last bits from `((c0 + c1) + c2) + c3`. A run split
/// into batches reproduces a one-process run bit for bit only by keeping each batch's per-chunk moments
/// ([`chunk_moments`]) and folding every chunk in index order ([`fold_chunks`]).
pub fn moments(
    problem: &Problem,
    first: u64,
    count: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<Moments, SolveError> {
    let mut total = Moments::empty(problem.schedule.points() * problem.system.dof());
    for_each_chunk(problem, first, count, seed, control, |m| total.merge(&m))?;
    Ok(total)
}

/// The moments of every chunk of samples `[first, first + count)`, unmerged, in chunk order: what a batch of a
/// split run hands back. `first` must be a multiple of [`CHUNK`] so its chunks are the one-process run's.
pub fn chunk_moments(
    problem: &Problem,
    first: u64,
    count: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<Vec<Moments>, SolveError> {
    debug_assert_eq!(first % CHUNK, 0, "a batch must start on a chunk boundary");
    let mut chunks = Vec::new();
    for_each_chunk(problem, first, count, seed, control, |m| chunks.push(m))?;
    Ok(chunks)
}

/// Folds chunk moments in the order given, as one run does: with every chunk of samples `0..n` in index order,
/// the result equals [`moments`]`(problem, 0, n, ...)` bit for bit.
pub fn fold_chunks<'a>(entries: usize, chunks: impl IntoIterator<Item = &'a Moments>) -> Moments {
    let mut total = Moments::empty(entries);
    for m in chunks {
        total.merge(m);
    }
    total
}

/// Runs the chunks of samples `[first, first + count)` in parallel waves and hands each chunk's moments to
/// `take` in chunk order; fails with every diverged sample once all ran.
fn for_each_chunk(
    problem: &Problem,
    first: u64,
    count: u64,
    seed: u64,
    control: &dyn Control,
    mut take: impl FnMut(Moments),
) -> Result<(), SolveError> {
    let n = problem.system.dof();
    let nominal = system_at(problem, &problem.values_at(&vec![0.0; problem.inputs.len()]))?;
    let runner = Runner::new(problem.schedule, nominal.stiffness.len(), n);
    let reference = nominal_reference(problem);
    let end = first + count;
    let chunks: Vec<(u64, u64)> = (first..end).step_by(CHUNK as usize).map(|s| (s, (s + CHUNK).min(end))).collect();
    let wave = rayon::current_num_threads().max(1) * 2;
    let mut failures = Vec::new();
    for (w, group) in chunks.chunks(wave).enumerate() {
        let results: Vec<_> =
            group.par_iter().map(|&(s, e)| run_chunk(problem, &runner, &reference, seed, s, e, control)).collect();
        for r in results {
            let (m, f) = r?;
            take(m);
            failures.extend(f);
        }
        control.report(((w + 1) * wave).min(chunks.len()) as f64 / chunks.len() as f64);
    }
    if !failures.is_empty() {
        return Err(SolveError::Diverged(describe_failures(problem, &failures, count, "sample")));
    }
    Ok(())
}

/// The Monte Carlo output of merged moments.
pub fn output(problem: &Problem, moments: &Moments) -> SolverOutput {
    let n = problem.system.dof();
    let st = moments.sample_statistics();
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v.iter().skip(i).step_by(n).copied().collect() };
    let series = problem
        .outputs
        .iter()
        .map(|&i| Series {
            mean: pick(&st.mean, i),
            std: pick(&st.std, i),
            mean_stderr: Some(pick(&st.mean_stderr, i)),
            std_stderr: Some(pick(&st.std_stderr, i)),
        })
        .collect();
    SolverOutput {
        series,
        samples: Some(moments.count),
        runs: moments.count,
        error_estimate: None,
        system_size: n,
        warnings: Vec::new(),
        details: None,
    }
}

//! Monte Carlo: seeded samples of the germs, one deterministic run each, streamed into mergeable moments.
//!
//! Sample i draws its germs from ChaCha8 seeded with the job's seed, on stream i: a sample's values do not
//! depend on which thread runs it or how samples are batched. Samples are cut into fixed chunks of
//! [`CHUNK`]; each chunk accumulates on its own, and chunks are merged in index order. The result is therefore
//! bitwise the same for a seed whatever the number of threads.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::sampling::{describe_failures, nominal_reference, Failure, Runner};
use super::statistics::{Moments, PowerSums};
use super::{system_at, Control, Problem, Series, SolveError, SolverOutput};
use crate::dynamics::DynamicsError;

/// Samples per chunk: the unit of parallel work and of merging. Changing it changes results in the last bits.
pub const CHUNK: u64 = 256;

/// The germs of sample `index` for a seed.
pub fn sample_germs(problem: &Problem, seed: u64, index: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    problem.inputs.iter().map(|d| d.sample_germ(&mut rng)).collect()
}

/// The reason a sample failed, for messages.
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
    let moments = moments(problem, samples, seed, control)?;
    Ok(output(problem, &moments))
}

/// Chunks per block. A block is the unit a run can be split into (one batch of a split run per block); its
/// moments are what a batch hands back. Changing it changes results in the last bits, as [`CHUNK`] does.
pub const BLOCK_CHUNKS: u64 = 32;
/// Samples per block.
pub const BLOCK_SAMPLES: u64 = CHUNK * BLOCK_CHUNKS;

/// Number of blocks of a run of `samples` (the last one may be short).
pub fn blocks(samples: u64) -> u64 {
    samples.div_ceil(BLOCK_SAMPLES)
}

/// The samples `[first, end)` of block `block` of a run of `samples`.
pub fn block_range(samples: u64, block: u64) -> (u64, u64) {
    let first = block * BLOCK_SAMPLES;
    (first.min(samples), (first + BLOCK_SAMPLES).min(samples))
}

/// The merged moments of a run of `samples`, reduced in the one order every run uses: within a block, chunk
/// by chunk in index order; then block by block in index order.
///
/// Floating-point merges do not associate (`(a + b) + c` differs from `a + (b + c)` in the last bits), so a
/// run split into batches reproduces this bit for bit only because its batches are whole blocks: each batch
/// hands back its block's moments ([`block_moments`]) and the merge folds the blocks in index order
/// ([`fold_blocks`]). Failures of every block are reported together once all ran.
pub fn moments(problem: &Problem, samples: u64, seed: u64, control: &dyn Control) -> Result<Moments, SolveError> {
    let sampler = Sampler::new(problem, seed)?;
    let total_chunks = samples.div_ceil(CHUNK);
    let mut blocks_moments = Vec::new();
    let mut failures = Vec::new();
    for block in 0..blocks(samples) {
        let (first, end) = block_range(samples, block);
        let (m, f) = sampler.run(first, end, control, (first / CHUNK, total_chunks))?;
        blocks_moments.push(m);
        failures.extend(f);
    }
    if !failures.is_empty() {
        return Err(SolveError::Diverged(describe_failures(problem, &failures, samples, "sample")));
    }
    Ok(fold_blocks(sampler.entries(), &blocks_moments))
}

/// The moments of block `block` of a run of `samples`: what one batch of a split run computes. Fails with the
/// block's diverged samples (their indices are the run's).
pub fn block_moments(
    problem: &Problem,
    samples: u64,
    block: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<Moments, SolveError> {
    let (first, end) = block_range(samples, block);
    if first >= end {
        return Err(SolveError::Invalid(format!("block {block} is past the run's {samples} samples")));
    }
    let sampler = Sampler::new(problem, seed)?;
    let (m, failures) = sampler.run(first, end, control, (0, (end - first).div_ceil(CHUNK)))?;
    if !failures.is_empty() {
        let what =
            format!("{}; samples {first} to {}", describe_failures(problem, &failures, end - first, "sample"), end - 1);
        return Err(SolveError::Diverged(what));
    }
    Ok(m)
}

/// Folds block moments in the order given, as one run does: with every block of a run in index order, the
/// result equals [`moments`] of that run bit for bit.
pub fn fold_blocks<'a>(entries: usize, blocks: impl IntoIterator<Item = &'a Moments>) -> Moments {
    let mut total = Moments::empty(entries);
    for m in blocks {
        total.merge(m);
    }
    total
}

/// What every chunk of a run shares: the fast runner and the nominal trajectory the power sums are taken
/// about.
struct Sampler<'a> {
    problem: &'a Problem<'a>,
    runner: Runner<'a>,
    reference: Vec<f64>,
    seed: u64,
}

impl<'a> Sampler<'a> {
    fn new(problem: &'a Problem<'a>, seed: u64) -> Result<Self, SolveError> {
        let nominal = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
        let runner = Runner::new(problem.schedule, nominal.stiffness.len(), problem.system.dof());
        Ok(Sampler { problem, runner, reference: nominal_reference(problem), seed })
    }

    fn entries(&self) -> usize {
        self.problem.schedule.points() * self.problem.system.dof()
    }

    /// Runs the chunks of samples `[first, end)` in parallel waves and folds their moments in chunk order;
    /// returns them with the samples that failed. Progress is reported as `done_before` plus the chunks done
    /// here, out of `total_chunks`.
    fn run(
        &self,
        first: u64,
        end: u64,
        control: &dyn Control,
        (done_before, total_chunks): (u64, u64),
    ) -> Result<(Moments, Vec<Failure>), SolveError> {
        let chunks: Vec<(u64, u64)> = (first..end).step_by(CHUNK as usize).map(|s| (s, (s + CHUNK).min(end))).collect();
        let wave = rayon::current_num_threads().max(1) * 2;
        let mut total = Moments::empty(self.entries());
        let mut failures = Vec::new();
        for (w, group) in chunks.chunks(wave).enumerate() {
            let results: Vec<_> = group
                .par_iter()
                .map(|&(s, e)| run_chunk(self.problem, &self.runner, &self.reference, self.seed, s, e, control))
                .collect();
            for r in results {
                let (m, f) = r?;
                total.merge(&m);
                failures.extend(f);
            }
            let done = done_before + ((w + 1) * wave).min(chunks.len()) as u64;
            control.report(done as f64 / total_chunks.max(1) as f64);
        }
        Ok((total, failures))
    }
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
        sensitivity: None,
    }
}

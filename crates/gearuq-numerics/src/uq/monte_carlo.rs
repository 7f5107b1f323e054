//! Monte Carlo: seeded samples of the germs, one deterministic run each, streamed into mergeable moments.
//!
//! Sample i draws its germs from ChaCha8 seeded with the job's seed, on stream i: a sample's values do not
//! depend on which thread runs it or how samples are batched. Samples are cut into fixed chunks of
//! [`CHUNK`]; each chunk accumulates on its own (its samples in the order of their values: [`in_batch_order`]),
//! and chunks are merged in index order. The result is therefore bitwise the same for a seed whatever the
//! number of threads.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::chunk_memory::ChunkMemory;
use super::designs::Design;
use super::qoi::{summarize, Qoi, Request, Source, Tracker, Tracking};
use super::sampling::{
    checked_request, describe_failures, model_at, nominal_derived, nominal_reference, Failure, Model, Runner,
};
use super::statistics::{Moments, PowerSums, SampleStatistics};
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

/// What a chunk or block of samples hands back: its moments (coordinates, then the derived outputs, then
/// the contact-loss indicator when there is one), each tracked QoI's values in sample order, the failures.
pub(super) struct Chunk {
    pub(super) moments: Moments,
    pub(super) values: Vec<Vec<f64>>,
    pub(super) failures: Vec<Failure>,
}

/// Runs samples `[start, end)` and returns their moments, QoI values and failures.
fn run_chunk(sampler: &Sampler, start: u64, end: u64, control: &dyn Control) -> Result<Chunk, SolveError> {
    let Sampler { problem, runner, reference, .. } = sampler;
    let (points, n) = (problem.schedule.points(), problem.system.dof());
    let mut sums = sampler.memory.sums(points, n);
    let mut failures = Vec::new();
    let mut systems = Vec::with_capacity((end - start) as usize);
    let mut accepted = Vec::with_capacity(systems.capacity());
    for index in start..end {
        if control.cancelled() {
            return Err(SolveError::Cancelled);
        }
        let values = problem.values_at(&sampler.germs(index));
        match model_at(problem, &values) {
            Ok(system) => {
                systems.push(system);
                accepted.push((index, values));
            }
            Err(e) => failures.push(Failure { index, values, reason: e.to_string() }),
        }
    }
    in_batch_order(&mut systems, &mut accepted);
    let weights = vec![1.0; systems.len()];
    let tracking = sampler.tracking();
    let mut tracker = (!tracking.is_empty()).then(|| {
        let meshes = accepted.iter().zip(&systems).map(|((_, v), s)| problem.system.mesh(v, s.linear())).collect();
        let derived = sampler.memory.sums(points, sampler.request.outputs.len());
        Tracker::with_sums(tracking, problem.schedule, meshes, &weights, derived)
    });
    let outcomes = runner.accumulate_batch_tracked(&systems, &weights, reference, &mut sums, tracker.as_mut());
    // The runs back in sample order, so that failures and each quantity's values are listed as drawn.
    let mut runs: Vec<_> = accepted.into_iter().zip(outcomes).enumerate().collect();
    runs.sort_by_key(|(_, ((index, _), _))| *index);
    let mut kept = Vec::with_capacity(runs.len());
    for (run, ((index, values), outcome)) in runs {
        match outcome {
            Ok(()) => kept.push(run),
            Err(e) => failures.push(Failure { index, values, reason: classify(e) }),
        }
    }
    // Coordinates, then the derived outputs, then the contact indicator, each written in place.
    let mut moments = sampler.memory.moments(sampler.entries());
    (moments.weight, moments.count) = (sums.weight, sums.count);
    moments.write_power_sums(0, &sums, reference);
    sampler.memory.give_sums(sums);
    let mut values = vec![Vec::with_capacity(kept.len()); sampler.qois.len()];
    if let Some(t) = tracker {
        let coordinates = points * n;
        moments.write_power_sums(coordinates, &t.sums, &sampler.derived);
        for &run in &kept {
            for (column, v) in values.iter_mut().zip(t.qoi_values(run)) {
                column.push(v);
            }
        }
        if sampler.request.contact_window.is_some() {
            let lost = values.last().expect("the contact QoI is tracked last");
            let indicator = coordinates + points * sampler.request.outputs.len();
            moments.write_power_sums(indicator, &indicator_sums(lost), &[0.0]);
        }
        sampler.memory.give_sums(t.sums);
    }
    Ok(Chunk { moments, values, failures })
}

/// Puts a chunk's samples in the order of their values (lexicographic, the first uncertain parameter first),
/// so that gears that lose and regain contact at about the same steps share a lane group. A backlash group
/// solves a step again whenever any of its lanes changes contact state, and steps lanes in two states with
/// each lane's own rows: with the samples as drawn, almost every group mixes states at every mesh period, and
/// a backlash run took 1.25 times as long (docs/PERFORMANCE.md). The order changes only the order in which the
/// chunk's sums are added, so the moments move at round-off and stay independent of the thread count. Linear
/// samples are ordered the same way, so that a backlash mesh whose teeth never separate keeps the linear
/// model's bits (`contact_tests`).
fn in_batch_order(systems: &mut Vec<Model>, accepted: &mut Vec<(u64, Vec<f64>)>) {
    let mut runs: Vec<_> = systems.drain(..).zip(accepted.drain(..)).collect();
    runs.sort_by(|(_, (a, x)), (_, (b, y))| {
        x.iter().zip(y).map(|(p, q)| p.total_cmp(q)).find(|o| o.is_ne()).unwrap_or(a.cmp(b))
    });
    (*systems, *accepted) = runs.into_iter().unzip();
}

/// The power sums about 0 of the indicator `contact_loss > 0` of each sample: its mean is the share that lost
/// contact.
fn indicator_sums(lost: &[f64]) -> PowerSums {
    let mut sums = PowerSums::new(1, 1);
    for &share in lost {
        sums.add_point(0, &[if share > 0.0 { 1.0 } else { 0.0 }], &[0.0], 1.0);
        sums.finish_trajectory(1.0);
    }
    sums
}

/// Solves the problem by Monte Carlo with `samples` samples.
pub fn solve(problem: &Problem, samples: u64, seed: u64, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    solve_with(problem, &Request::default(), samples, seed, control)
}

/// [`solve`], with the derived outputs, QoIs and contact check of `request`.
pub fn solve_with(
    problem: &Problem,
    request: &Request,
    samples: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    if samples < 2 {
        return Err(SolveError::Invalid("Monte Carlo needs at least 2 samples".into()));
    }
    let (moments, values) = moments_with(problem, request, samples, seed, control)?;
    let mut out = output_with(problem, request, &moments, Some(&values));
    out.warnings.extend(super::tail_mass::warnings(problem, &moments));
    Ok(out)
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
    Ok(moments_with(problem, &Request::default(), samples, seed, control)?.0)
}

/// [`moments`] with `request`'s derived outputs and contact check appended to the moments, and the values
/// of every tracked QoI ([`Request::tracked_qois`]), one per sample in sample order.
pub fn moments_with(
    problem: &Problem,
    request: &Request,
    samples: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<(Moments, Vec<Vec<f64>>), SolveError> {
    let sampler = Sampler::new(problem, request, seed)?;
    let total_chunks = samples.div_ceil(CHUNK);
    // Folded as the blocks come, which is `fold_blocks` of them all, bit for bit, without holding them.
    let mut total = Moments::empty(sampler.entries());
    let mut failures = Vec::new();
    let mut values = vec![Vec::new(); sampler.qois.len()];
    for block in 0..blocks(samples) {
        let (first, end) = block_range(samples, block);
        let chunk = sampler.run(first, end, control, (first / CHUNK, total_chunks))?;
        sampler.memory.merge_into(&mut total, chunk.moments);
        failures.extend(chunk.failures);
        for (all, v) in values.iter_mut().zip(chunk.values) {
            all.extend(v);
        }
    }
    if !failures.is_empty() {
        return Err(SolveError::Diverged(describe_failures(problem, &failures, samples, "sample")));
    }
    Ok((total, values))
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
    block_moments_with(problem, &Request::default(), samples, block, seed, control)
}

/// [`block_moments`] with `request`'s derived outputs and contact check appended, as [`moments_with`]
/// appends them.
pub fn block_moments_with(
    problem: &Problem,
    request: &Request,
    samples: u64,
    block: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<Moments, SolveError> {
    Ok(block_with(problem, request, samples, block, seed, control)?.moments)
}

/// What one block of a split run hands back: its moments ([`block_moments_with`]) and the values of each of
/// the request's wanted QoIs ([`Request::quantities`]), one per sample in sample order.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// The block's moments, laid out as [`moments_with`] makes them.
    pub moments: Moments,
    /// `values[k][i]`: wanted QoI k of the block's sample i.
    pub values: Vec<Vec<f64>>,
}

impl Block {
    /// Folds blocks in the order given into the run's moments and QoI values: with every block of a run in
    /// index order, they equal [`moments_with`]'s bit for bit (its values cut to the wanted QoIs).
    pub fn fold<'a>(blocks: impl IntoIterator<Item = &'a Block>) -> Block {
        let mut total = Block { moments: Moments::empty(0), values: Vec::new() };
        for block in blocks {
            total.merge(block);
        }
        total
    }

    /// Appends the next block: its moments merged, its values after these.
    pub fn merge(&mut self, next: &Block) {
        // Merging into an empty total takes the first block as it is, so the start needs no size.
        self.moments.merge(&next.moments);
        if self.values.len() < next.values.len() {
            self.values.resize(next.values.len(), Vec::new());
        }
        for (all, v) in self.values.iter_mut().zip(&next.values) {
            all.extend_from_slice(v);
        }
    }
}

/// Block `block` of a run of `samples` with `request`: its moments and its samples' values of the wanted QoIs
/// (bounded by [`BLOCK_SAMPLES`] per QoI). Fails with the block's diverged samples (their indices are the run's).
pub fn block_with(
    problem: &Problem,
    request: &Request,
    samples: u64,
    block: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<Block, SolveError> {
    let (first, end) = block_range(samples, block);
    if first >= end {
        return Err(SolveError::Invalid(format!("block {block} is past the run's {samples} samples")));
    }
    let sampler = Sampler::new(problem, request, seed)?;
    let chunk = sampler.run(first, end, control, (0, (end - first).div_ceil(CHUNK)))?;
    let failures = chunk.failures;
    if !failures.is_empty() {
        let what =
            format!("{}; samples {first} to {}", describe_failures(problem, &failures, end - first, "sample"), end - 1);
        return Err(SolveError::Diverged(what));
    }
    // The contact check's values stay behind: the block's moments carry its indicator.
    let mut values = chunk.values;
    values.truncate(request.quantities.len());
    Ok(Block { moments: chunk.moments, values })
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

/// What every chunk of a run shares: the fast runner, the nominal trajectory the power sums are taken
/// about (coordinates and derived outputs), what to track, and where the samples are.
pub(super) struct Sampler<'a> {
    problem: &'a Problem<'a>,
    runner: Runner<'a>,
    reference: Vec<f64>,
    derived: Vec<f64>,
    pub(super) request: Request,
    qois: Vec<Qoi>,
    seed: u64,
    /// A randomised design's points (sample `r M + k` is point k of replicate r); None for the seed's stream.
    design: Option<Design>,
    /// Buffers finished chunks hand on to the next ones.
    memory: ChunkMemory,
}

impl<'a> Sampler<'a> {
    fn new(problem: &'a Problem<'a>, request: &Request, seed: u64) -> Result<Self, SolveError> {
        Self::with_design(problem, request, seed, None)
    }

    /// A sampler whose samples are `design`'s points (the seed's stream when None).
    pub(super) fn with_design(
        problem: &'a Problem<'a>,
        request: &Request,
        seed: u64,
        design: Option<Design>,
    ) -> Result<Self, SolveError> {
        let nominal = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
        let runner = Runner::new(problem.schedule, nominal.stiffness.len(), problem.system.dof());
        let request = checked_request(problem, request, &nominal)?;
        let reference = nominal_reference(problem);
        let derived = nominal_derived(problem, &request.outputs, &reference);
        let qois = request.tracked_qois();
        Ok(Sampler { problem, runner, reference, derived, request, qois, seed, design, memory: ChunkMemory::default() })
    }

    /// The germs of sample `index`.
    fn germs(&self, index: u64) -> Vec<f64> {
        match &self.design {
            None => sample_germs(self.problem, self.seed, index),
            Some(d) => d.germs(self.problem.inputs, index / d.per_replicate(), index % d.per_replicate()),
        }
    }

    fn tracking(&self) -> Tracking<'_> {
        Tracking { outputs: &self.request.outputs, reference: &self.derived, qois: &self.qois }
    }

    /// Entries of the moments: coordinates, derived outputs, and the contact indicator.
    pub(super) fn entries(&self) -> usize {
        let points = self.problem.schedule.points();
        points * (self.problem.system.dof() + self.request.outputs.len())
            + usize::from(self.request.contact_window.is_some())
    }

    /// Runs the chunks of samples `[first, end)` in parallel waves and folds their moments in chunk order;
    /// returns them with the QoI values and the samples that failed. Progress is reported as `done_before`
    /// plus the chunks done here, out of `total_chunks`.
    fn run(
        &self,
        first: u64,
        end: u64,
        control: &dyn Control,
        (done_before, total_chunks): (u64, u64),
    ) -> Result<Chunk, SolveError> {
        let chunks: Vec<(u64, u64)> = (first..end).step_by(CHUNK as usize).map(|s| (s, (s + CHUNK).min(end))).collect();
        let mut total = self.memory.moments(self.entries());
        let mut failures = Vec::new();
        let mut values = vec![Vec::new(); self.qois.len()];
        self.run_each(&chunks, control, (done_before, total_chunks), |_, chunk| {
            self.memory.merge_into(&mut total, chunk.moments);
            failures.extend(chunk.failures);
            for (all, v) in values.iter_mut().zip(chunk.values) {
                all.extend(v);
            }
        })?;
        Ok(Chunk { moments: total, values, failures })
    }

    /// Runs `chunks` (sample ranges) in parallel waves and hands each one's result to `each` with its position,
    /// in the order given, whatever the thread count.
    pub(super) fn run_each(
        &self,
        chunks: &[(u64, u64)],
        control: &dyn Control,
        (done_before, total_chunks): (u64, u64),
        mut each: impl FnMut(usize, Chunk),
    ) -> Result<(), SolveError> {
        let wave = rayon::current_num_threads().max(1) * 2;
        for (w, group) in chunks.chunks(wave).enumerate() {
            let results: Vec<_> = group.par_iter().map(|&(s, e)| run_chunk(self, s, e, control)).collect();
            for (k, r) in results.into_iter().enumerate() {
                each(w * wave + k, r?);
            }
            let done = done_before + ((w + 1) * wave).min(chunks.len()) as u64;
            control.report(done as f64 / total_chunks.max(1) as f64);
        }
        Ok(())
    }
}

/// The Monte Carlo output of merged moments.
pub fn output(problem: &Problem, moments: &Moments) -> SolverOutput {
    output_with(problem, &Request::default(), moments, None)
}

/// The Monte Carlo output of merged moments laid out as [`moments_with`] makes them for `request`, with
/// the QoI distributions when the wanted QoIs' values are given (in sample order: [`moments_with`]'s, or the
/// blocks' of a split run, [`Block::fold`]).
pub fn output_with(
    problem: &Problem,
    request: &Request,
    moments: &Moments,
    values: Option<&[Vec<f64>]>,
) -> SolverOutput {
    output_from(problem, request, &moments.sample_statistics(), moments.count, values)
}

/// The Monte Carlo output of the statistics `st` of `count` samples, laid out as [`moments_with`] makes them.
pub(super) fn output_from(
    problem: &Problem,
    request: &Request,
    st: &SampleStatistics,
    count: u64,
    values: Option<&[Vec<f64>]>,
) -> SolverOutput {
    let n = problem.system.dof();
    let points = problem.schedule.points();
    let coordinates = points * n;
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v[..coordinates].iter().skip(i).step_by(n).copied().collect() };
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
    let nd = request.outputs.len();
    let derived_part = |v: &[f64], k: usize| -> Vec<f64> {
        v[coordinates..coordinates + points * nd].iter().skip(k).step_by(nd).copied().collect()
    };
    // A system without a mesh has no contact check, whatever the request says (see `checked_request`).
    let has_contact = st.mean.len() > coordinates + points * nd;
    let derived = (0..if st.mean.len() >= coordinates + points * nd { nd } else { 0 })
        .map(|k| Series {
            mean: derived_part(&st.mean, k),
            std: derived_part(&st.std, k),
            mean_stderr: Some(derived_part(&st.mean_stderr, k)),
            std_stderr: Some(derived_part(&st.std_stderr, k)),
        })
        .collect();
    let contact_probability = has_contact.then(|| *st.mean.last().expect("the contact indicator"));
    let quantities = match values {
        Some(values) if !values.is_empty() && values[0].len() >= 2 => request
            .quantities
            .iter()
            .zip(values)
            .map(|(wanted, v)| summarize(v, wanted, &request.probabilities, Source::Samples, None))
            .collect(),
        _ => Vec::new(),
    };
    let mut out = SolverOutput {
        series,
        samples: Some(count),
        runs: count,
        error_estimate: None,
        system_size: n,
        warnings: Vec::new(),
        details: None,
        sensitivity: None,
        derived,
        quantities,
        contact_probability,
    };
    out.warn_contact_loss();
    out
}

#[cfg(test)]
#[path = "monte_carlo_memory_tests.rs"]
mod memory_tests;

//! The sampling engine the non-intrusive solvers share (Monte Carlo, collocation, adaptive collocation): a
//! runner that integrates many systems into weighted power sums, the nominal trajectory those sums are taken
//! about, and the record and description of the runs that failed.

use super::statistics::PowerSums;
use super::Problem;
use crate::dynamics::batch::{accumulate_batch, StepPlan, Stepper};
use crate::dynamics::{DynamicsError, LinearSystem, Schedule};

/// A trajectory accumulator for systems of the problem's size: the fast fixed-size stepper for the sizes that
/// have one, the reference integrator otherwise.
pub(crate) struct Runner<'a> {
    schedule: &'a Schedule,
    plan: StepPlan,
    dof: usize,
}

impl<'a> Runner<'a> {
    /// A runner for `schedule` with `levels` stiffness levels and systems of `dof` degrees of freedom.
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
    let values = problem.values_at(&problem.nominal_germ());
    let Ok(system) = problem.system.system_at(&values) else { return zero };
    match crate::dynamics::integrate(&system, problem.schedule) {
        Ok(path) => path.iter().flat_map(|q| q.iter().copied()).collect(),
        Err(_) => zero,
    }
}

/// A sample or node whose system could not be built or integrated.
#[derive(Debug, Clone)]
pub(crate) struct Failure {
    /// The sample's or node's index in its run.
    pub index: u64,
    /// The input values there, in the inputs' own units.
    pub values: Vec<f64>,
    /// Why it failed.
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

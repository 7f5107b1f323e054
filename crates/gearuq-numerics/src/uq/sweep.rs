//! Speed sweeps: a whole uncertainty study at each value of one deterministic parameter, keeping per point
//! the distributions of the QoIs only (never a series), and the natural frequencies that say where the
//! resonances of the curve fall.
//!
//! The points are independent: [`point`] runs one solver at one point, so a caller may spread the points
//! over threads, workers or processes and put them back in point order; [`run`] runs them all here, in order.

use nalgebra::DMatrix;

use super::qoi::{Request, Summary};
use super::{solve_with, Control, Method, Problem, SolveError};

/// How `from`, `to` and `points` give the swept values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spacing {
    /// `from + k (to - from) / (points - 1)`.
    Linear,
    /// `from (to / from)^(k / (points - 1))`; both ends positive.
    Log,
}

/// The `points` values from `from` to `to`, both ends included (`points >= 2`; for [`Spacing::Log`] both ends
/// positive). The ends are exactly `from` and `to`.
pub fn values(from: f64, to: f64, points: usize, spacing: Spacing) -> Vec<f64> {
    assert!(points >= 2, "a sweep has at least two points");
    let last = (points - 1) as f64;
    (0..points)
        .map(|k| match k {
            0 => from,
            k if k == points - 1 => to,
            k => match spacing {
                Spacing::Linear => from + k as f64 * (to - from) / last,
                Spacing::Log => from * (to / from).powf(k as f64 / last),
            },
        })
        .collect()
}

/// The natural frequencies, in Hz and ascending, of `stiffness` against the symmetric positive definite
/// `mass`: `sqrt(lambda) / (2 pi)` for the eigenvalues of `K v = lambda M v` (by the Cholesky factor of M, so
/// the problem is a symmetric one). Eigenvalues below 1e-10 of the largest (rigid-body modes, up to round-off)
/// and negative ones give 0.
pub fn natural_frequencies(mass: &DMatrix<f64>, stiffness: &DMatrix<f64>) -> Result<Vec<f64>, String> {
    let chol = mass.clone().cholesky().ok_or("the mass matrix is not positive definite")?;
    let l = chol.l();
    // A = L^-1 K L^-T, symmetric; solve twice with the triangular factor rather than invert it.
    let left = l.solve_lower_triangular(stiffness).ok_or("the mass matrix is singular")?;
    let a = l.solve_lower_triangular(&left.transpose()).ok_or("the mass matrix is singular")?;
    let a = (&a + a.transpose()) * 0.5;
    let mut lambda: Vec<f64> = a.symmetric_eigen().eigenvalues.iter().copied().collect();
    if lambda.iter().any(|x| !x.is_finite()) {
        return Err("the eigenproblem has a non-finite eigenvalue".into());
    }
    lambda.sort_by(f64::total_cmp);
    let largest = lambda.last().copied().unwrap_or(0.0).max(0.0);
    Ok(lambda
        .iter()
        .map(|&x| if x <= 1e-10 * largest { 0.0 } else { x.sqrt() / (2.0 * std::f64::consts::PI) })
        .collect())
}

/// Where a harmonic of the mesh frequency meets a natural frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// The natural frequency, Hz.
    pub frequency: f64,
    /// The harmonic h of the mesh frequency (1 for the mesh frequency itself).
    pub harmonic: u32,
    /// The motor speed at which `h rpm Z12 / 60` equals the frequency, rpm.
    pub rpm: f64,
}

/// The speeds `rpm = 60 f / (h teeth)` at which harmonic h = 1..=`harmonics` of the mesh frequency of a
/// pinion with `teeth` teeth meets each non-zero natural frequency f, in the order of the frequencies then
/// the harmonics.
pub fn crossings(frequencies: &[f64], teeth: f64, harmonics: u32) -> Vec<Crossing> {
    frequencies
        .iter()
        .filter(|&&f| f > 0.0)
        .flat_map(|&frequency| {
            (1..=harmonics).map(move |harmonic| Crossing {
                frequency,
                harmonic,
                rpm: 60.0 * frequency / (harmonic as f64 * teeth),
            })
        })
        .collect()
}

/// What one solver gave at one point.
#[derive(Debug, Clone, PartialEq)]
pub enum PointOutcome {
    /// The distributions of the request's QoIs, in order, with the runs it took and the solver's warnings.
    Done {
        /// One summary per QoI of the request.
        quantities: Vec<Summary>,
        /// Deterministic runs made.
        runs: u64,
        /// Size of each integrated system.
        system_size: usize,
        /// The solver's caveats.
        warnings: Vec<String>,
    },
    /// The run diverged (by the rule of any run); the message names how many samples and which values.
    Diverged(String),
}

/// Runs `method` on `problem` (one point of a sweep) for the QoIs of `request`: a divergence is an outcome, not
/// an error, so the other points of the sweep are kept. Series are not kept: ask for no outputs in `problem`
/// and `request` to spend nothing on them.
pub fn point(
    problem: &Problem,
    method: &Method,
    request: &Request,
    control: &dyn Control,
) -> Result<PointOutcome, SolveError> {
    match solve_with(problem, method, request, control) {
        Ok(out) => Ok(PointOutcome::Done {
            quantities: out.quantities,
            runs: out.runs,
            system_size: out.system_size,
            warnings: out.warnings,
        }),
        Err(SolveError::Diverged(why)) => Ok(PointOutcome::Diverged(why)),
        Err(e) => Err(e),
    }
}

/// Runs a whole sweep here, point after point: `problem_at(value)` builds each point's problem (its own time
/// grid) and hands it to the closure given, which [`point`] then solves. Cancellation is checked between points
/// (and inside each by the solver). Progress counts the points.
pub fn run<F>(
    values: &[f64],
    problem_at: F,
    method: &Method,
    request: &Request,
    control: &dyn Control,
) -> Result<Vec<PointOutcome>, SolveError>
where
    F: Fn(f64, &mut dyn FnMut(&Problem) -> Result<PointOutcome, SolveError>) -> Result<PointOutcome, SolveError>,
{
    let mut outcomes = Vec::with_capacity(values.len());
    for (k, &value) in values.iter().enumerate() {
        if control.cancelled() {
            return Err(SolveError::Cancelled);
        }
        let inner = Scaled { outer: control, start: k as f64, points: values.len() as f64 };
        outcomes.push(problem_at(value, &mut |problem| point(problem, method, request, &inner))?);
        control.report((k + 1) as f64 / values.len() as f64);
    }
    Ok(outcomes)
}

/// A point's control: its fraction scaled into the sweep's.
struct Scaled<'a> {
    outer: &'a dyn Control,
    start: f64,
    points: f64,
}

impl Control for Scaled<'_> {
    fn report(&self, fraction: f64) {
        self.outer.report((self.start + fraction.clamp(0.0, 1.0)) / self.points);
    }
    fn cancelled(&self) -> bool {
        self.outer.cancelled()
    }
}

#[cfg(test)]
#[path = "sweep_tests.rs"]
mod tests;

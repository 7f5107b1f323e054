//! Parametric stability: Floquet multipliers of the one-mesh-period monodromy matrix, scanned over each
//! uncertain parameter's range.
//!
//! - **Period map.** The stiffness is piecewise constant on the integer schedule, so over one pattern period the
//!   homogeneous first-order system `z' = A_l z`, `A_l = [[0, I], [-M^-1 K_l, -M^-1 C]]`, has the exact
//!   monodromy `Phi = exp(A_{l_r} n_r dt) ... exp(A_{l_1} n_1 dt)`, a product over the pattern's runs of equal
//!   levels (`n_r` steps each: for the gear, 74 steps at kmax then 26 at kmin). These are the exact exponentials
//!   of the continuous model, independent of the Newmark step; the Newmark discrete period map is also
//!   available ([`newmark_monodromy`]) and agrees closely (tests), and the growth of a long direct integration
//!   matches the largest multiplier (tests, and the `checks` this solver reports).
//! - **Rigid modes.** A common null vector `r` of every stiffness level (the gear's rigid torsional mode) gives
//!   multipliers 1 and `exp(-alpha T)` that say nothing about stability. With Rayleigh damping the coordinate
//!   `r^T M q` decouples exactly, so the system is reduced to the M-orthogonal complement of the rigid modes
//!   before the multipliers are computed.
//! - **Scan.** An even grid in germ space (`+/- sigmas` std for a normal, the support for a uniform), refined by
//!   bisection wherever the largest multiplier crosses `1 + THRESHOLD`, to locate each interval's ends to
//!   `1e-7` in the germ. The probability of instability is the distribution's mass on the unstable intervals.
//! - **Several germs.** Each parameter is scanned with the others at their means (a one-at-a-time map, not a
//!   joint one); its probability is the marginal probability under that parameter's distribution.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::basis::Family;
use super::special::normal_cdf;
use super::{system_at, Control, Problem, SolveError, SolverOutput};
use crate::dynamics::{Integrator, LinearSystem, Schedule};

/// A multiplier modulus above `1 + THRESHOLD` counts as unstable (undamped stable modes sit at 1 to round-off).
pub const THRESHOLD: f64 = 1e-7;

/// Settings of the scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Grid points per parameter before refinement.
    pub points: usize,
    /// Half-width of the scanned range of a normal parameter, in standard deviations.
    pub sigmas: f64,
    /// Scan the Newmark scheme's period map (what the time integration does) instead of the exact one.
    pub newmark: bool,
}

/// A direct-integration check of one multiplier.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// The parameter value.
    pub value: f64,
    /// The largest multiplier modulus from the monodromy matrix.
    pub multiplier: f64,
    /// The largest multiplier modulus of the Newmark scheme's one-period map (rigid modes excluded).
    pub newmark_multiplier: f64,
    /// The per-period growth factor of the integrated response over the second half of a long run.
    pub integrated: f64,
}

/// The stability map of one parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// The parameter's name.
    pub parameter: String,
    /// Scanned values (parameter units), ascending.
    pub values: Vec<f64>,
    /// Largest Floquet multiplier modulus at each value (rigid modes excluded).
    pub max_multiplier: Vec<f64>,
    /// Unstable intervals, parameter units.
    pub unstable_intervals: Vec<(f64, f64)>,
    /// Probability that the parameter falls in an unstable interval.
    pub probability_unstable: f64,
    /// Scanned range, parameter units.
    pub range: (f64, f64),
    /// Direct-integration checks at the most unstable value of each interval.
    pub checks: Vec<Check>,
}

/// A system reduced to the complement of its rigid modes, in first-order form per stiffness level.
struct Reduced {
    state: Vec<DMatrix<f64>>,
}

/// The rigid modes (a common null space of every stiffness level), as columns.
fn rigid_modes(system: &LinearSystem) -> DMatrix<f64> {
    let n = system.dof();
    // A common null vector of every level is one of their sum of squares K^T K.
    let mut gram = DMatrix::<f64>::zeros(n, n);
    for k in &system.stiffness {
        gram += k.transpose() * k;
    }
    let eig = gram.symmetric_eigen();
    let scale = eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
    let cols: Vec<DVector<f64>> = (0..n)
        .filter(|&i| eig.eigenvalues[i].abs() <= 1e-18 * scale)
        .map(|i| eig.eigenvectors.column(i).into_owned())
        .collect();
    if cols.is_empty() {
        DMatrix::zeros(n, 0)
    } else {
        DMatrix::from_columns(&cols)
    }
}

/// The system restricted to the M-orthogonal complement of its rigid modes (exact with Rayleigh damping: the
/// rigid coordinate `r^T M q` decouples), unloaded. An error when no elastic mode is left (every stiffness
/// level vanishes, as in a degenerate gear whose stiffnesses underflow): such a system has no multipliers.
pub fn reduced_system(system: &LinearSystem) -> Result<LinearSystem, String> {
    let n = system.dof();
    let rigid = rigid_modes(system);
    // V: an orthonormal basis of { q : (M r)^T q = 0 }.
    let basis = if rigid.ncols() == 0 {
        DMatrix::identity(n, n)
    } else {
        let mr = &system.mass * &rigid;
        let q = mr.qr().q();
        let projector = DMatrix::identity(n, n) - &q * q.transpose();
        let eig = projector.symmetric_eigen();
        let cols: Vec<DVector<f64>> =
            (0..n).filter(|&i| eig.eigenvalues[i] > 0.5).map(|i| eig.eigenvectors.column(i).into_owned()).collect();
        if cols.is_empty() {
            return Err(
                "every mode of the system is rigid (its stiffness vanishes): it has no Floquet multipliers".into()
            );
        }
        DMatrix::from_columns(&cols)
    };
    let m = basis.ncols();
    let congruence = |a: &DMatrix<f64>| basis.transpose() * a * &basis;
    Ok(LinearSystem {
        mass: congruence(&system.mass),
        damping: congruence(&system.damping),
        stiffness: system.stiffness.iter().map(congruence).collect(),
        load: DVector::zeros(m),
        reference: DVector::zeros(m),
        initial_displacement: DVector::zeros(m),
        initial_velocity: DVector::zeros(m),
    })
}

fn reduce(system: &LinearSystem) -> Result<Reduced, String> {
    let reduced = reduced_system(system)?;
    let m = reduced.dof();
    let inv = reduced.mass.clone().try_inverse().ok_or("the reduced mass matrix is singular")?;
    let damping = &inv * &reduced.damping;
    let state = reduced
        .stiffness
        .iter()
        .map(|k| {
            let stiff = &inv * k;
            let mut a = DMatrix::<f64>::zeros(2 * m, 2 * m);
            a.view_mut((0, m), (m, m)).copy_from(&DMatrix::identity(m, m));
            a.view_mut((m, 0), (m, m)).copy_from(&(-stiff));
            a.view_mut((m, m), (m, m)).copy_from(&(-&damping));
            a
        })
        .collect();
    Ok(Reduced { state })
}

/// The runs of equal levels in one pattern period: (level, steps).
fn runs(schedule: &Schedule) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for &l in &schedule.pattern {
        match out.last_mut() {
            Some((level, count)) if *level == l as usize => *count += 1,
            _ => out.push((l as usize, 1)),
        }
    }
    out
}

/// The exact one-period monodromy matrix of the homogeneous system, rigid modes removed.
pub fn monodromy(system: &LinearSystem, schedule: &Schedule) -> Result<DMatrix<f64>, String> {
    let reduced = reduce(system)?;
    let size = reduced.state[0].nrows();
    let mut phi = DMatrix::<f64>::identity(size, size);
    for (level, steps) in runs(schedule) {
        let a = reduced.state.get(level).ok_or("the schedule uses a level the system lacks")?;
        phi = (a * (steps as f64 * schedule.dt)).exp() * phi;
    }
    Ok(phi)
}

/// The one-period map of the Newmark scheme (state `[u, v]`) of `system` as given (pass [`reduced_system`] to
/// leave the rigid modes out), for cross-checks.
pub fn newmark_monodromy(system: &LinearSystem, schedule: &Schedule) -> Result<DMatrix<f64>, String> {
    let n = system.dof();
    let levels = system.stiffness.len();
    let integrator = Integrator::new(system, schedule).map_err(|e| e.to_string())?;
    let parts = integrator.parts();
    let mut phi = DMatrix::<f64>::identity(2 * n, 2 * n);
    let period = schedule.pattern.len();
    for j in 0..period {
        let (from, to) = (schedule.level(j), schedule.level(j + 1));
        let p = &parts.transition[from * levels + to];
        let r = &parts.velocity_gain[to];
        let h = parts.half_a2;
        let mut step = DMatrix::<f64>::zeros(2 * n, 2 * n);
        step.view_mut((0, 0), (n, n)).copy_from(p);
        step.view_mut((0, n), (n, n)).copy_from(r);
        let eye = DMatrix::<f64>::identity(n, n);
        step.view_mut((n, 0), (n, n)).copy_from(&((p - &eye) * h));
        step.view_mut((n, n), (n, n)).copy_from(&(r * h - &eye));
        phi = step * phi;
    }
    Ok(phi)
}

/// The largest modulus of the eigenvalues of a real matrix; infinite when an entry is not finite.
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    // nalgebra's Schur iteration has no iteration bound here, and on a NaN entry it never converges: a period
    // map that overflowed would hang its worker (the OpenAPI fuzzer found one on a degenerate gear).
    if !m.iter().all(|x| x.is_finite()) {
        return f64::INFINITY;
    }
    m.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
}

/// The largest Floquet multiplier modulus (rigid modes excluded) of `system`: of the exact period map, or of
/// the Newmark scheme's when `newmark`.
pub fn max_multiplier(system: &LinearSystem, schedule: &Schedule, newmark: bool) -> Result<f64, String> {
    let phi =
        if newmark { newmark_monodromy(&reduced_system(system)?, schedule)? } else { monodromy(system, schedule)? };
    if !phi.iter().all(|x| x.is_finite()) {
        return Err("the period map is not finite (it overflowed over one mesh period): no multipliers".into());
    }
    Ok(spectral_radius(&phi))
}

/// Per-period growth of a long direct integration of the free (unloaded) system by the Newmark scheme:
/// `(max|q| over the last quarter / max|q| over the third quarter)^(1 / quarter)`, from an initial
/// displacement with no rigid component.
pub fn integrated_growth(system: &LinearSystem, schedule: &Schedule, periods: usize) -> Result<f64, String> {
    let n = system.dof();
    let period = schedule.pattern.len();
    let long = Schedule { dt: schedule.dt, steps: periods * period, pattern: schedule.pattern.clone() };
    let mut free = system.clone();
    free.load = DVector::zeros(n);
    free.reference = DVector::zeros(n);
    free.initial_velocity = DVector::zeros(n);
    let mut q0 = DVector::from_fn(n, |i, _| 1.0 + 0.1 * i as f64);
    let rigid = rigid_modes(system);
    for r in rigid.column_iter() {
        let mr = &system.mass * r;
        q0 -= r * (mr.dot(&q0) / mr.dot(&r));
    }
    free.initial_displacement = q0;
    let plan = crate::dynamics::batch::StepPlan::new(&long, system.stiffness.len());
    let outputs: Vec<usize> = (0..n).collect();
    let mut path = vec![0.0; long.points() * n];
    // Growth past the divergence bound is expected here: the path is complete either way.
    let _ = crate::dynamics::trajectory::trajectory(&free, &long, &plan, &outputs, &mut path);
    let quarter = (periods / 4).max(1);
    let (mut third, mut last) = (0.0_f64, 0.0_f64);
    for (j, row) in path.chunks(n).enumerate() {
        let p = j / period;
        let m = row.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        if p >= 2 * quarter && p < 3 * quarter {
            third = third.max(m);
        } else if p >= 3 * quarter {
            last = last.max(m);
        }
    }
    let g = (last / third).powf(1.0 / quarter as f64);
    if g.is_finite() {
        Ok(g)
    } else {
        Err("the integrated response overflowed".into())
    }
}

/// Scans one parameter (the others at their means).
fn scan(problem: &Problem, input: usize, settings: Settings, control: &dyn Control) -> Result<Map, SolveError> {
    let dist = problem.inputs[input];
    let (lo, hi) = match dist.family() {
        Family::Hermite => (-settings.sigmas, settings.sigmas),
        // The germ range of the same probability as the Gaussian's +/- sigmas.
        Family::Laguerre { .. } => {
            let (p, q) = (normal_cdf(settings.sigmas), normal_cdf(-settings.sigmas));
            (dist.germ_quantile(q, p), dist.germ_quantile(p, q))
        }
        Family::Legendre | Family::Jacobi { .. } => (-1.0, 1.0),
    };
    let rho = |x: f64| -> Result<f64, SolveError> {
        if control.cancelled() {
            return Err(SolveError::Cancelled);
        }
        let mut xi = problem.nominal_germ();
        xi[input] = x;
        let values = problem.values_at(&xi);
        let system = system_at(problem, &values)?;
        max_multiplier(&system, problem.schedule, settings.newmark)
            .map_err(|reason| SolveError::Model { at: problem.describe(&values), reason })
    };
    let n = settings.points.max(2);
    let grid: Vec<f64> = (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect();
    let values: Vec<f64> = grid.par_iter().map(|&x| rho(x)).collect::<Result<_, _>>()?;
    let unstable = |r: f64| r > 1.0 + THRESHOLD;
    // Bisect every sign change to 1e-7 in the germ, adding the points to the scan.
    let mut extra: Vec<(f64, f64)> = Vec::new();
    let mut edges: Vec<(usize, f64)> = Vec::new();
    let changes: Vec<usize> = (0..n - 1).filter(|&i| unstable(values[i]) != unstable(values[i + 1])).collect();
    let located: Vec<(f64, Vec<(f64, f64)>)> = changes
        .par_iter()
        .map(|&i| {
            let (mut a, mut b) = (grid[i], grid[i + 1]);
            let left_unstable = unstable(values[i]);
            let mut seen = Vec::new();
            while b - a > 1e-7 {
                let m = 0.5 * (a + b);
                let r = rho(m)?;
                seen.push((m, r));
                if unstable(r) == left_unstable {
                    a = m;
                } else {
                    b = m;
                }
            }
            Ok((if left_unstable { a } else { b }, seen))
        })
        .collect::<Result<_, SolveError>>()?;
    for (&i, (edge, seen)) in changes.iter().zip(located) {
        edges.push((i, edge));
        extra.extend(seen);
    }
    control.report(1.0);
    let mut points: Vec<(f64, f64)> = grid.iter().copied().zip(values.iter().copied()).chain(extra).collect();
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Unstable germ intervals, from the located edges.
    let mut intervals: Vec<(f64, f64)> = Vec::new();
    let mut start = if unstable(values[0]) { Some(lo) } else { None };
    for &(i, edge) in &edges {
        if unstable(values[i]) {
            if let Some(s) = start.take() {
                intervals.push((s, edge));
            }
        } else {
            start = Some(edge);
        }
    }
    if let Some(s) = start {
        intervals.push((s, hi));
    }
    let to_value = |x: f64| dist.from_germ(x);
    let unstable_intervals: Vec<(f64, f64)> = intervals.iter().map(|&(a, b)| (to_value(a), to_value(b))).collect();
    let probability_unstable = unstable_intervals.iter().map(|&(a, b)| dist.probability(a, b)).sum::<f64>() + 0.0;
    // One direct-integration check per interval, at its most unstable scanned point.
    let mut checks = Vec::new();
    for &(a, b) in &intervals {
        let Some(&(x, r)) = points.iter().filter(|p| p.0 >= a && p.0 <= b).max_by(|p, q| p.1.total_cmp(&q.1)) else {
            continue;
        };
        let mut xi = problem.nominal_germ();
        xi[input] = x;
        let values = problem.values_at(&xi);
        let system = system_at(problem, &values)?;
        // Enough periods for the growth to dominate, few enough to stay under the divergence bound.
        let periods = ((8.0 / r.ln().max(1e-3)) as usize).clamp(40, 2000);
        let newmark = reduced_system(&system)
            .and_then(|reduced| newmark_monodromy(&reduced, problem.schedule))
            .map(|m| spectral_radius(&m))
            .unwrap_or(f64::NAN);
        if let Ok(g) = integrated_growth(&system, problem.schedule, periods) {
            checks.push(Check { value: to_value(x), multiplier: r, newmark_multiplier: newmark, integrated: g });
        }
    }
    Ok(Map {
        parameter: problem.system.input_name(input),
        values: points.iter().map(|p| to_value(p.0)).collect(),
        max_multiplier: points.iter().map(|p| p.1).collect(),
        unstable_intervals,
        probability_unstable,
        range: (to_value(lo), to_value(hi)),
        checks,
    })
}

/// Scans every uncertain parameter and returns the maps (no series).
pub fn solve(problem: &Problem, settings: Settings, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    if settings.points < 2 || !(settings.sigmas > 0.0 && settings.sigmas.is_finite()) {
        return Err(SolveError::Invalid("a stability scan needs at least 2 points and a positive range".into()));
    }
    let mut maps = Vec::new();
    let dim = problem.inputs.len();
    for input in 0..dim {
        struct Part<'a> {
            control: &'a dyn Control,
            start: f64,
            share: f64,
        }
        impl Control for Part<'_> {
            fn report(&self, f: f64) {
                self.control.report(self.start + self.share * f);
            }
            fn cancelled(&self) -> bool {
                self.control.cancelled()
            }
        }
        let part = Part { control, start: input as f64 / dim as f64, share: 1.0 / dim as f64 };
        maps.push(scan(problem, input, settings, &part)?);
    }
    let runs = maps.iter().map(|m| m.values.len() as u64).sum();
    Ok(SolverOutput {
        series: Vec::new(),
        samples: None,
        runs,
        error_estimate: None,
        system_size: problem.system.dof(),
        warnings: Vec::new(),
        details: Some(super::Details::Stability(maps)),
        ..SolverOutput::default()
    })
}

#[cfg(test)]
mod tests {
    use super::spectral_radius;
    use nalgebra::DMatrix;

    #[test]
    fn spectral_radius_of_a_rotation_and_a_scaling_and_of_a_matrix_that_is_not_finite() {
        // Eigenvalues 0.6 +/- 0.8i (modulus 1) and -2.
        let m = DMatrix::from_row_slice(3, 3, &[0.6, -0.8, 0.0, 0.8, 0.6, 0.0, 0.0, 0.0, -2.0]);
        assert!((spectral_radius(&m) - 2.0).abs() < 1e-14);
        // A NaN entry once hung the Schur iteration; it answers at once now.
        let mut bad = m.clone();
        bad[(1, 2)] = f64::NAN;
        assert_eq!(spectral_radius(&bad), f64::INFINITY);
    }
}

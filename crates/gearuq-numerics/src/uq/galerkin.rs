//! Intrusive polynomial chaos: the Galerkin projection of docs/MODEL.md, integrated as one coupled system.
//!
//! `Q(t, xi) = sum_n U_n(t) psi_n(xi)`; projecting on every `psi_m` gives block matrices
//! `Mhat[m, n] = E[M psi_m psi_n]` (likewise C and each stiffness level), `Fhat_m = E[F psi_m]`, and the modes
//! `S_m = E[Qs psi_m]` of the static deflection. The dynamic modes `u = U - S` obey
//! `Mhat u'' + Chat u' + Khat_l u = Fhat - Khat_l S`, from rest: the same Newmark code as one sample.
//! Then `mean = u_0`, `var = sum_{n >= 1} u_n^2`.

use nalgebra::{DMatrix, DVector};

use super::basis::Basis;
use super::pc_quantities::PcQuantities;
use super::qoi::Request;
use super::quadrature::TensorRule;
use super::sensitivity::ModeSums;
use super::{system_at, Control, Problem, Sensitivity, Series, SolveError, SolverOutput};
use crate::dynamics::{DynamicsError, Integrator, LinearSystem};

/// Extra Gauss nodes per germ for a matrix entry that is not polynomial in it (an entire function such as
/// sin of the pressure angle): Gauss converges geometrically, so this many reach round-off.
const NON_POLYNOMIAL_MATRIX_NODES: usize = 16;

/// Extra Gauss nodes per germ where the parameter is not an affine function of its germ (a log-normal's
/// exponential, an inverse CDF through a uniform germ): such maps have singularities near the germ's support
/// (the normal quantile's at probability 0), so their rules converge more slowly than an entire function's.
const NON_AFFINE_NODES: usize = 48;

/// Extra Gauss nodes per germ for the static deflection when it is a rational function of the germ (an
/// uncertain stiffness), by the number of such germs: converged to round-off for one or two germs (the test
/// `static_projection_is_converged` checks it), and bounded in total for more.
fn non_polynomial_reference_nodes(germs: usize) -> usize {
    match germs {
        0 | 1 => 16,
        2 => 12,
        3 => 8,
        4 => 6,
        _ => 4,
    }
}

/// Gauss nodes per germ that integrate `psi_m psi_n A(xi)` exactly when A has degree `degree`.
fn exact_nodes(order: usize, degree: u32) -> usize {
    order + (degree as usize + 2) / 2
}

/// The projected (Galerkin) system and its basis.
pub struct Projection {
    /// The basis.
    pub basis: Basis,
    /// The coupled system, mode-major: entry `(m * dof + i)` is mode m of coordinate i.
    pub system: LinearSystem,
}

/// Projects the problem's system on the total-degree basis of `order`.
#[allow(clippy::needless_range_loop)] // the loops mirror the symmetric (m, k) sums of the formula
pub fn project(problem: &Problem, order: usize) -> Result<Projection, SolveError> {
    let d = problem.inputs.len();
    let families: Vec<_> = problem.inputs.iter().map(|i| i.family()).collect();
    let basis = Basis::total_degree(families.clone(), order);
    // A parameter that is not an affine function of its germ (log-normal, inverse-CDF maps) makes even
    // polynomial matrices non-polynomial in the germ.
    let smooth: Vec<_> = (0..d)
        .map(|i| {
            let s = problem.system.smoothness(i);
            if problem.inputs[i].affine() {
                s
            } else {
                super::Smoothness { matrices: None, reference: None }
            }
        })
        .collect();
    let matrix_nodes: Vec<usize> = smooth
        .iter()
        .map(|s| s.matrices.map_or(order + NON_POLYNOMIAL_MATRIX_NODES, |deg| exact_nodes(order, deg)))
        .collect();
    let rough = smooth.iter().filter(|s| s.reference.is_none()).count();
    let mut reference_nodes: Vec<usize> = smooth
        .iter()
        .map(|s| s.reference.map_or(order + non_polynomial_reference_nodes(rough), |deg| exact_nodes(order, deg)))
        .collect();
    let mut matrix_nodes = matrix_nodes;
    for (i, input) in problem.inputs.iter().enumerate() {
        if !input.affine() {
            matrix_nodes[i] = order + NON_AFFINE_NODES;
            reference_nodes[i] = order + NON_AFFINE_NODES;
        }
    }

    let n = problem.system.dof();
    let nb = basis.len();
    let size = n * nb;
    let nominal = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
    let levels = nominal.stiffness.len();
    let mut mass = DMatrix::zeros(size, size);
    let mut damping = DMatrix::zeros(size, size);
    let mut stiffness = vec![DMatrix::zeros(size, size); levels];
    let mut load = DVector::zeros(size);

    let rule = TensorRule::gauss(&families, &matrix_nodes);
    for (xi, &w) in rule.nodes.iter().zip(&rule.weights) {
        let sys = system_at(problem, &problem.values_at(xi))?;
        let psi = basis.eval(xi);
        for m in 0..nb {
            let wm = w * psi[m];
            load.rows_mut(m * n, n).axpy(wm, &sys.load, 1.0);
            for k in m..nb {
                let c = wm * psi[k];
                if c == 0.0 {
                    continue;
                }
                add_block(&mut mass, m * n, k * n, c, &sys.mass);
                add_block(&mut damping, m * n, k * n, c, &sys.damping);
                for (l, kl) in sys.stiffness.iter().enumerate() {
                    add_block(&mut stiffness[l], m * n, k * n, c, kl);
                }
            }
        }
    }
    for mat in std::iter::once(&mut mass).chain(std::iter::once(&mut damping)).chain(stiffness.iter_mut()) {
        for m in 0..nb {
            for k in m + 1..nb {
                let block = mat.view((m * n, k * n), (n, n)).transpose();
                mat.view_mut((k * n, m * n), (n, n)).copy_from(&block);
            }
        }
    }

    let mut reference = DVector::zeros(size);
    let mut initial_displacement = DVector::zeros(size);
    let mut initial_velocity = DVector::zeros(size);
    let rule = TensorRule::gauss(&problem.inputs.iter().map(|i| i.family()).collect::<Vec<_>>(), &reference_nodes);
    for (xi, &w) in rule.nodes.iter().zip(&rule.weights) {
        let sys = system_at(problem, &problem.values_at(xi))?;
        let psi = basis.eval(xi);
        for m in 0..nb {
            reference.rows_mut(m * n, n).axpy(w * psi[m], &sys.reference, 1.0);
            initial_displacement.rows_mut(m * n, n).axpy(w * psi[m], &sys.initial_displacement, 1.0);
            initial_velocity.rows_mut(m * n, n).axpy(w * psi[m], &sys.initial_velocity, 1.0);
        }
    }
    Ok(Projection {
        basis,
        system: LinearSystem { mass, damping, stiffness, load, reference, initial_displacement, initial_velocity },
    })
}

/// `target[row.., col..] += c * block`.
fn add_block(target: &mut DMatrix<f64>, row: usize, col: usize, c: f64, block: &DMatrix<f64>) {
    let mut view = target.view_mut((row, col), block.shape());
    view.zip_apply(block, |t, b| *t += c * b);
}

/// Solves the problem by intrusive PC of total order `order`.
pub fn solve(problem: &Problem, order: usize, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    solve_with(problem, &Request::default(), order, control)
}

/// [`solve`], with the derived outputs, QoIs and contact check of `request` (see [`super::pc_quantities`]).
pub fn solve_with(
    problem: &Problem,
    request: &Request,
    order: usize,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    solve_indexed(problem, request, order, false, control)
}

/// [`solve_with`], with the Sobol indices when `indices`: of the coordinate series from the modes, of the
/// derived series and QoIs from their projections on the basis (`pc_quantities`).
pub fn solve_indexed(
    problem: &Problem,
    request: &Request,
    order: usize,
    indices: bool,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    let projection = project(problem, order)?;
    let mut extras = PcQuantities::new(problem, request, &projection.basis, indices)?;
    let integrator = Integrator::new(&projection.system, problem.schedule).map_err(SolveError::Dynamics)?;
    let n = problem.system.dof();
    let nb = projection.basis.len();
    // Modes of the highest total degree, whose energy estimates the truncation error.
    let top: Vec<bool> = projection.basis.indices.iter().map(|a| a.iter().sum::<usize>() == order).collect();
    let points = problem.schedule.points();
    let mut series: Vec<Series> = problem
        .outputs
        .iter()
        .map(|_| Series { mean: Vec::with_capacity(points), std: Vec::with_capacity(points), ..Series::default() })
        .collect();
    let mut truncated_std: Vec<Vec<f64>> = vec![Vec::with_capacity(points); problem.outputs.len()];
    let report_every = (points / 200).max(1);
    let d = problem.inputs.len();
    let mut mode_sums: Option<Vec<ModeSums>> = indices.then(|| vec![ModeSums::new(d); problem.outputs.len()]);
    let result = integrator.run(problem.schedule, |j, u| {
        if let Some(sums) = mode_sums.as_mut() {
            for (o, &i) in problem.outputs.iter().enumerate() {
                for m in 1..nb {
                    sums[o].add(&projection.basis.indices[m], u[m * n + i]);
                }
            }
        }
        for (o, &i) in problem.outputs.iter().enumerate() {
            let mut var = 0.0;
            let mut var_top = 0.0;
            for m in 1..nb {
                let c = u[m * n + i];
                var += c * c;
                if top[m] {
                    var_top += c * c;
                }
            }
            series[o].mean.push(u[i]);
            series[o].std.push(var.sqrt());
            truncated_std[o].push((var - var_top).max(0.0).sqrt());
        }
        if let Some(x) = extras.as_mut() {
            x.observe(j, u.as_slice());
        }
        if j % report_every == 0 {
            control.report(j as f64 / points as f64);
            if control.cancelled() {
                return false;
            }
        }
        true
    });
    match result {
        Ok(()) => {}
        Err(DynamicsError::Cancelled) => return Err(SolveError::Cancelled),
        Err(DynamicsError::Diverged { step, magnitude, .. }) => {
            return Err(SolveError::Diverged(format!(
            "the Galerkin system of order {order} diverged at t = {:.6e} s (step {step}, |mode| = {magnitude:.3e}): \
                 the projected system is unstable; the inputs' range probably reaches a parametric instability \
                 (run the stability solver to see where)",
            step as f64 * problem.schedule.dt
        )))
        }
        Err(e) => return Err(SolveError::Dynamics(e)),
    }
    let error_estimate = if order == 0 {
        None
    } else {
        let truncated: Vec<Series> = series
            .iter()
            .zip(&truncated_std)
            .map(|(s, t)| Series { mean: s.mean.clone(), std: t.clone(), ..Series::default() })
            .collect();
        Some(super::relative_l2(&truncated, &series))
    };
    let mut out = SolverOutput {
        series,
        samples: None,
        runs: 1,
        error_estimate,
        system_size: n * nb,
        warnings: Vec::new(),
        details: None,
        sensitivity: mode_sums
            .map(|sums| Sensitivity { series: sums.iter().map(ModeSums::finish).collect(), ..Sensitivity::default() }),
        ..SolverOutput::default()
    };
    if let Some(x) = extras {
        x.finish(&mut out);
    }
    out.warn_contact_loss();
    Ok(out)
}

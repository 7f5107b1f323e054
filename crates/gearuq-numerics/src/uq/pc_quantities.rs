//! Gear quantities and QoIs of an intrusive PC run, from its expansion `q(t, xi) = sum_m u_m(t) psi_m(xi)`:
//! derived series by a Gauss rule over the germs (order + 1 nodes per germ where the mesh does not depend on
//! the germs, so the rule is exact; order + 16 where it does), QoI moments by the Gauss rule of order + 1
//! nodes per germ applied to the QoI of the expansion's trajectory at its nodes, and QoI distributions by
//! seeded draws of the expansion. With Sobol indices asked for, the derived series and the QoIs, which are
//! not linear in the modes (except `dte` with a fixed mesh), are projected on the basis: the derived series
//! at each step by their Gauss rule, the QoIs by a finer one ([`projection_nodes`]); the indices are those of
//! the projections, surrogate indices.

use rayon::prelude::*;

use super::basis::Basis;
use super::qoi::{
    draw_germs, rule_moments, rule_probability, surrogate_summaries, Accumulator, Mesh, Output, Qoi, Quantity, Request,
};
use super::quadrature::TensorRule;
use super::sampling::{checked_request, nominal_derived, nominal_reference};
use super::sensitivity::{Indices, ModeSums};
use super::statistics::{Moments, PowerSums};
use super::{system_at, Problem, Series, SolveError, SolverOutput};
use crate::dynamics::Schedule;

/// Extra Gauss nodes per germ for derived series whose mesh depends on the germs (not polynomial in them).
const NON_POLYNOMIAL_MESH_NODES: usize = 16;

/// The most nodes in all of the rule that projects the QoIs on the basis for their indices.
const PROJECTION_BUDGET: usize = 40_000;

/// Gauss nodes per germ of the rule that projects the QoIs on the basis of `order` in `d` germs: 2 (order + 1),
/// so that the components of a QoI up to degree 3 order + 3 in each germ are projected without aliasing,
/// fewer where that rule would pass [`PROJECTION_BUDGET`] nodes (never fewer than the moments' order + 1).
pub(crate) fn projection_nodes(order: usize, d: usize) -> usize {
    let fits = |m: usize| (m as f64).powi(d as i32) <= PROJECTION_BUDGET as f64;
    (order + 1..=2 * (order + 1)).rev().find(|&m| fits(m)).unwrap_or(order + 1)
}

/// The derived series' projection on the basis, step by step, for their indices.
struct DerivedProjection {
    /// `coefficients[k * modes + m]`: mode m of output k at the current step.
    coefficients: Vec<f64>,
    sums: Vec<ModeSums>,
}

/// Germ points at which the expansion is evaluated step by step, with what each needs.
struct Nodes {
    psi: Vec<Vec<f64>>,
    meshes: Vec<Option<Mesh>>,
    weights: Vec<f64>,
}

impl Nodes {
    fn of_rule(problem: &Problem, basis: &Basis, rule: &TensorRule) -> Result<Self, SolveError> {
        let mut meshes = Vec::with_capacity(rule.len());
        for xi in &rule.nodes {
            let values = problem.values_at(xi);
            let system = system_at(problem, &values)?;
            meshes.push(problem.system.mesh(&values, &system));
        }
        Ok(Nodes { psi: rule.nodes.iter().map(|xi| basis.eval(xi)).collect(), meshes, weights: rule.weights.clone() })
    }
}

/// What a PC run tracks while it integrates.
pub(crate) struct PcQuantities<'a> {
    problem: &'a Problem<'a>,
    request: Request,
    basis: &'a Basis,
    qois: Vec<Qoi>,
    derived_reference: Vec<f64>,
    derived_nodes: Nodes,
    qoi_nodes: Nodes,
    nominal_mesh: Option<Mesh>,
    fixed_mesh: bool,
    /// The modes at every step of the QoIs' windows, `(step - first) * size + entry`.
    window_modes: Vec<f64>,
    window: Option<(usize, usize)>,
    q: Vec<f64>,
    derived_sums: Option<PowerSums>,
    values: Vec<f64>,
    qoi_accumulators: Vec<Accumulator>,
    projection: Option<DerivedProjection>,
    indices: bool,
}

impl<'a> PcQuantities<'a> {
    /// The tracking of `request` for a PC run of `basis`, or None if nothing is asked; with the projections the
    /// Sobol indices need when `indices`.
    pub(crate) fn new(
        problem: &'a Problem<'a>,
        request: &Request,
        basis: &'a Basis,
        indices: bool,
    ) -> Result<Option<Self>, SolveError> {
        let d = problem.inputs.len();
        let nominal_values = problem.values_at(&problem.nominal_germ());
        let nominal = system_at(problem, &nominal_values)?;
        let request = checked_request(problem, request, &nominal)?;
        if request.is_empty() {
            return Ok(None);
        }
        let families: Vec<_> = problem.inputs.iter().map(|i| i.family()).collect();
        let qoi_rule = TensorRule::gauss(&families, &vec![basis.order + 1; d]);
        let qoi_nodes = Nodes::of_rule(problem, basis, &qoi_rule)?;
        let nominal_mesh = problem.system.mesh(&nominal_values, &nominal);
        let fixed_mesh = qoi_nodes.meshes.iter().all(|m| *m == nominal_mesh);
        let extra = if fixed_mesh { 1 } else { 1 + NON_POLYNOMIAL_MESH_NODES };
        let derived_nodes = if request.outputs.is_empty() {
            Nodes { psi: Vec::new(), meshes: Vec::new(), weights: Vec::new() }
        } else {
            Nodes::of_rule(problem, basis, &TensorRule::gauss(&families, &vec![basis.order + extra; d]))?
        };
        let derived_reference = nominal_derived(problem, &request.outputs, &nominal_reference(problem));
        let qois = request.tracked_qois();
        let derived_sums =
            (!request.outputs.is_empty()).then(|| PowerSums::new(problem.schedule.points(), request.outputs.len()));
        let values = vec![0.0; request.outputs.len()];
        let window = qois.iter().map(|q| q.window.first).min().zip(qois.iter().map(|q| q.window.last).max());
        let qoi_accumulators =
            qoi_nodes.psi.iter().flat_map(|_| qois.iter().map(|q| Accumulator::new(*q))).collect::<Vec<_>>();
        let projection = (indices && !request.outputs.is_empty()).then(|| DerivedProjection {
            coefficients: vec![0.0; request.outputs.len() * basis.len()],
            sums: vec![ModeSums::new(d); request.outputs.len()],
        });
        Ok(Some(PcQuantities {
            problem,
            request,
            basis,
            qois,
            derived_reference,
            derived_nodes,
            qoi_nodes,
            nominal_mesh,
            fixed_mesh,
            window_modes: Vec::new(),
            window,
            q: vec![0.0; problem.system.dof()],
            derived_sums,
            values,
            qoi_accumulators,
            projection,
            indices,
        }))
    }

    /// The expansion's dynamic component at a germ point with basis values `psi`, from the modes `u`.
    fn expand(q: &mut [f64], u: &[f64], psi: &[f64]) {
        let n = q.len();
        q.fill(0.0);
        for (m, &p) in psi.iter().enumerate() {
            for (i, x) in q.iter_mut().enumerate() {
                *x += u[m * n + i] * p;
            }
        }
    }

    /// Adds step `j`'s modes `u`.
    pub(crate) fn observe(&mut self, j: usize, u: &[f64]) {
        let schedule: &Schedule = self.problem.schedule;
        if let Some(sums) = self.derived_sums.as_mut() {
            let outputs = &self.request.outputs;
            let o = outputs.len();
            let reference = &self.derived_reference[j * o..(j + 1) * o];
            for p in 0..self.derived_nodes.psi.len() {
                Self::expand(&mut self.q, u, &self.derived_nodes.psi[p]);
                let mesh = self.derived_nodes.meshes[p].as_ref();
                for (y, output) in self.values.iter_mut().zip(outputs) {
                    *y = output.value(mesh, schedule.level(j), &self.q);
                }
                let w = self.derived_nodes.weights[p];
                sums.add_point(j, &self.values, reference, w);
                if let Some(projection) = self.projection.as_mut() {
                    // Centred on the nominal value: the modes above the constant stay, the sums cancel less.
                    let psi = &self.derived_nodes.psi[p];
                    for (k, c) in projection.coefficients.chunks_exact_mut(psi.len()).enumerate() {
                        let y = w * (self.values[k] - reference[k]);
                        c.iter_mut().zip(psi).for_each(|(c, p)| *c += y * p);
                    }
                }
            }
            if let Some(projection) = self.projection.as_mut() {
                let nb = self.basis.len();
                for (c, sums) in projection.coefficients.chunks_exact_mut(nb).zip(&mut projection.sums) {
                    for (alpha, &coefficient) in self.basis.indices.iter().zip(c.iter()).skip(1) {
                        sums.add(alpha, coefficient);
                    }
                    c.fill(0.0);
                }
            }
        }
        if let Some((first, last)) = self.window {
            if j >= first && j <= last {
                let k = self.qois.len();
                for p in 0..self.qoi_nodes.psi.len() {
                    Self::expand(&mut self.q, u, &self.qoi_nodes.psi[p]);
                    let mesh = self.qoi_nodes.meshes[p].as_ref();
                    let level = self.problem.schedule.level(j);
                    for acc in &mut self.qoi_accumulators[p * k..(p + 1) * k] {
                        acc.observe(j, level, &self.q, mesh);
                    }
                }
                if !self.request.quantities.is_empty() {
                    self.window_modes.extend_from_slice(u);
                }
            }
        }
    }

    /// The derived series, QoI summaries and contact probability, into `out`; with the indices, theirs into
    /// `out.sensitivity` (which the caller has set).
    pub(crate) fn finish(mut self, out: &mut SolverOutput) {
        let o = self.request.outputs.len();
        if o > 0 {
            let mut sums = self.derived_sums.take().expect("derived outputs were tracked");
            sums.weight = self.derived_nodes.weights.iter().sum();
            sums.count = self.derived_nodes.weights.len() as u64;
            let (mean, std) = Moments::from_power_sums(&sums, &self.derived_reference).quadrature_statistics();
            let pick = |v: &[f64], k: usize| -> Vec<f64> { v.iter().skip(k).step_by(o).copied().collect() };
            out.derived =
                (0..o).map(|k| Series { mean: pick(&mean, k), std: pick(&std, k), ..Series::default() }).collect();
        }
        let k = self.qois.len();
        let wanted = self.request.quantities.len();
        let at_nodes = |c: usize| -> Vec<f64> {
            (0..self.qoi_nodes.psi.len()).map(|p| self.qoi_accumulators[p * k + c].value()).collect()
        };
        if self.request.contact_window.is_some() {
            out.contact_probability = Some(rule_probability(&at_nodes(k - 1), &self.qoi_nodes.weights));
        }
        if let (true, Some(s)) = (self.indices, out.sensitivity.as_mut()) {
            if let Some(projection) = &self.projection {
                s.derived = projection.sums.iter().map(ModeSums::finish).collect();
            }
            s.quantities = self.quantity_indices(wanted);
        }
        if wanted == 0 {
            return;
        }
        let moments: Vec<(f64, f64)> =
            (0..wanted).map(|c| rule_moments(&at_nodes(c), &self.qoi_nodes.weights)).collect();
        let germs = draw_germs(self.problem, self.request.seed, self.request.draws);
        let draws = self.values_at(&germs, wanted);
        out.quantities = surrogate_summaries(&self.request, &moments, draws);
    }

    /// The indices of the first `wanted` QoIs of the expansion: each QoI at the nodes of a Gauss rule of
    /// [`projection_nodes`] per germ, projected on the basis (centred on its rule mean, which leaves the modes
    /// above the constant as they are and keeps their sums from cancelling); the indices of that projection.
    fn quantity_indices(&self, wanted: usize) -> Vec<Indices> {
        if wanted == 0 {
            return Vec::new();
        }
        let families: Vec<_> = self.problem.inputs.iter().map(|i| i.family()).collect();
        let m = projection_nodes(self.basis.order, families.len());
        let rule = TensorRule::gauss(&families, &vec![m; families.len()]);
        let values = self.values_at(&rule.nodes, wanted);
        let psi: Vec<Vec<f64>> = rule.nodes.par_iter().map(|xi| self.basis.eval(xi)).collect();
        values
            .iter()
            .map(|v| {
                let mean: f64 = v.iter().zip(&rule.weights).map(|(y, w)| w * y).sum();
                let mut modes = vec![0.0; self.basis.len()];
                for ((y, w), p) in v.iter().zip(&rule.weights).zip(&psi) {
                    let y = w * (y - mean);
                    modes.iter_mut().zip(p).for_each(|(c, p)| *c += y * p);
                }
                let mut sums = ModeSums::new(families.len());
                for (alpha, &c) in self.basis.indices.iter().zip(&modes).skip(1) {
                    sums.add(alpha, c);
                }
                sums.finish()
            })
            .collect()
    }

    /// Where the mesh does not depend on the germs, each QoI's per-step value is linear in the modes: its
    /// coefficients at every step of its window (`(step - first) * modes + m`), so that a draw costs one dot
    /// product of the basis per step.
    fn coefficients(&self, qoi: &Qoi, mesh: &Mesh) -> Vec<f64> {
        let (first, n, nb) = (self.window.expect("a window").0, self.problem.system.dof(), self.basis.len());
        let size = nb * n;
        let mut out = Vec::with_capacity(qoi.window.len() * nb);
        for j in qoi.window.first..=qoi.window.last {
            let u = &self.window_modes[(j - first) * size..(j - first + 1) * size];
            let k = mesh.stiffness[self.problem.schedule.level(j)];
            for m in 0..nb {
                let mode = &u[m * n..(m + 1) * n];
                let constant = if m == 0 { mesh.static_deflection } else { 0.0 };
                out.push(match qoi.quantity {
                    Quantity::Statistic { output: Output::Coordinate(i), .. } => mode[i],
                    Quantity::Statistic { output: Output::Dte, .. } => mesh.dte(mode),
                    Quantity::Statistic { output: Output::MeshForce, .. } => k * (mesh.dte(mode) + constant),
                    Quantity::DynamicFactor => k * (mesh.dte(mode) + constant) / mesh.static_force,
                    // The deflection, whose sign gives the indicator (see `values_linear`).
                    Quantity::ContactLoss | Quantity::Statistic { output: Output::Separated, .. } => {
                        mesh.dte(mode) + constant
                    }
                });
            }
        }
        out
    }

    /// The first `wanted` QoIs of the expansion at the germ points `germs`, per QoI.
    fn values_at(&self, germs: &[Vec<f64>], wanted: usize) -> Vec<Vec<f64>> {
        let Some((first, last)) = self.window else { return vec![Vec::new(); wanted] };
        if let (true, Some(mesh)) = (self.fixed_mesh, self.nominal_mesh.as_ref()) {
            return self.values_linear(germs, wanted, mesh);
        }
        let size = self.basis.len() * self.problem.system.dof();
        let qois = &self.qois[..wanted];
        let per_draw: Vec<Vec<f64>> = germs
            .par_iter()
            .map_init(
                || vec![0.0; self.problem.system.dof()],
                |q, xi| {
                    let psi = self.basis.eval(xi);
                    let own;
                    let mesh = if self.fixed_mesh {
                        self.nominal_mesh.as_ref()
                    } else {
                        let values = self.problem.values_at(xi);
                        own = self
                            .problem
                            .system
                            .system_at(&values)
                            .ok()
                            .and_then(|s| self.problem.system.mesh(&values, &s));
                        own.as_ref()
                    };
                    let mut accs: Vec<Accumulator> = qois.iter().map(|q| Accumulator::new(*q)).collect();
                    for j in first..=last {
                        let u = &self.window_modes[(j - first) * size..(j - first + 1) * size];
                        Self::expand(q, u, &psi);
                        let level = self.problem.schedule.level(j);
                        for acc in accs.iter_mut() {
                            if acc.qoi().quantity.needs_mesh() && mesh.is_none() {
                                continue;
                            }
                            acc.observe(j, level, q, mesh);
                        }
                    }
                    accs.iter().map(Accumulator::value).collect()
                },
            )
            .collect();
        (0..wanted).map(|c| per_draw.iter().map(|v| v[c]).collect()).collect()
    }

    /// [`PcQuantities::values_at`] where the mesh is the same for every germ: by [`PcQuantities::coefficients`],
    /// in blocks of draws ([`super::pc_draws`]).
    fn values_linear(&self, germs: &[Vec<f64>], wanted: usize, mesh: &Mesh) -> Vec<Vec<f64>> {
        let qois = &self.qois[..wanted];
        let tables: Vec<Vec<f64>> = qois.iter().map(|q| self.coefficients(q, mesh)).collect();
        super::pc_draws::fixed_mesh_values(self.basis, qois, &tables, germs)
    }
}

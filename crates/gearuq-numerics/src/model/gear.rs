use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use super::{ModelError, Parameter, ParameterSet};
use crate::dynamics::{LinearSystem, Schedule};
use crate::uq::qoi::{Mesh, Output};
use crate::uq::{ParametricSystem, Smoothness};

/// A generalised coordinate of the gear, in the order of Q.
pub type Coordinate = usize;

/// The output names of Q's coordinates, in order (m, m, m, m, rad, rad, rad, rad).
pub const COORDINATES: [&str; 8] = ["x1", "y1", "x2", "y2", "theta11", "theta12", "theta21", "theta22"];

/// Every output name, in report order: the coordinates of Q, then the gear quantities `dte` (m), `mesh_force`
/// (N) and `separated` (1 where the teeth are apart, else 0).
pub const OUTPUTS: [&str; 11] =
    ["x1", "y1", "x2", "y2", "theta11", "theta12", "theta21", "theta22", "dte", "mesh_force", "separated"];

/// The output of an API name: a coordinate, `dte`, `mesh_force` or `separated`.
pub fn output_by_name(name: &str) -> Option<Output> {
    match name {
        "dte" => Some(Output::Dte),
        "mesh_force" => Some(Output::MeshForce),
        "separated" => Some(Output::Separated),
        _ => COORDINATES.iter().position(|c| *c == name).map(Output::Coordinate),
    }
}

/// The time grid: whole mesh periods, a whole number of steps in each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimeGrid {
    /// Number of mesh periods simulated.
    pub mesh_periods: u32,
    /// Steps per mesh period.
    pub steps_per_period: u32,
}

impl TimeGrid {
    /// The preset's grid: 100 periods of 100 steps.
    pub const GUERINE2015: TimeGrid = TimeGrid { mesh_periods: 100, steps_per_period: 100 };
}

pub(super) type M8 = SMatrix<f64, 8, 8>;
type V8 = SVector<f64, 8>;

pub(super) struct Geometry {
    pub(super) mass: V8,
    pub(super) line_of_action: V8,
    rb12: f64,
    rb21: f64,
}

pub(super) fn geometry(p: &ParameterSet) -> Geometry {
    use Parameter::*;
    let alpha = p.get(PressureAngleDeg).to_radians();
    let r12 = p.get(Module) * p.get(TeethPinion) / 2.0;
    let r21 = p.get(Module) * p.get(TeethWheel) / 2.0;
    let (rb12, rb21) = (r12 * alpha.cos(), r21 * alpha.cos());
    let s = p.get(WheelRadius);
    let (rho, width) = (p.get(Density), p.get(Width));
    let m1 = rho * std::f64::consts::PI * (s * r12).powi(2) * width;
    let m2 = rho * std::f64::consts::PI * (s * r21).powi(2) * width;
    let i1 = m1 * (s * r12).powi(2) / 2.0;
    let i2 = m2 * (s * r21).powi(2) / 2.0;
    let (sa, ca) = alpha.sin_cos();
    Geometry {
        mass: V8::from([m1, m1, m2, m2, i1, i1, i2, i2]),
        line_of_action: V8::from([sa, ca, -sa, -ca, 0.0, rb12, -rb21, 0.0]),
        rb12,
        rb21,
    }
}

pub(super) fn structural_stiffness(p: &ParameterSet) -> M8 {
    use Parameter::*;
    let mut ks = M8::zeros();
    ks[(0, 0)] = p.get(BearingStiffnessX1);
    ks[(1, 1)] = p.get(BearingStiffnessY1);
    ks[(2, 2)] = p.get(BearingStiffnessX2);
    ks[(3, 3)] = p.get(BearingStiffnessY2);
    for (a, k) in [(4, p.get(ShaftStiffness1)), (6, p.get(ShaftStiffness2))] {
        ks[(a, a)] += k;
        ks[(a + 1, a + 1)] += k;
        ks[(a, a + 1)] -= k;
        ks[(a + 1, a)] -= k;
    }
    ks
}

/// The matrices of docs/MODEL.md for one parameter set, with the static deflection as reference.
pub fn gear_system(p: &ParameterSet) -> Result<LinearSystem, ModelError> {
    use Parameter::*;
    // Domains are checked where a spec is validated, not here: quadrature nodes far in a Gaussian tail may
    // take values no physical gear has, and the projection still needs the (polynomial) matrices there.
    if !(p.get(MotorSpeedRpm) > 0.0 && p.get(TeethPinion) > 0.0 && p.get(Module) > 0.0) {
        let (parameter, value) = (Module, p.get(Module));
        return Err(ModelError::OutOfDomain {
            parameter,
            value,
            reason: "the geometry needs a positive module".into(),
        });
    }
    let g = geometry(p);
    let ks = structural_stiffness(p);
    let kc = p.get(MeshStiffnessMean);
    let eps = p.get(ContactRatio);
    let llt = g.line_of_action * g.line_of_action.transpose();
    let k_bar = ks + llt * kc;
    let k_levels = [ks + llt * (2.0 * kc / eps), ks + llt * (kc / eps)];
    let mass = M8::from_diagonal(&g.mass);
    let damping = mass * p.get(RayleighAlpha) + k_bar * p.get(RayleighBeta);
    let torque = p.get(MotorTorque);
    let load = V8::from([0.0, 0.0, 0.0, 0.0, torque, 0.0, 0.0, -torque * g.rb21 / g.rb12]);
    let reference = static_deflection(&k_bar, &load, g.rb12, g.rb21)?;
    let dynamic = |m: &M8| DMatrix::from_column_slice(8, 8, m.as_slice());
    let vector = |v: &V8| DVector::from_column_slice(v.as_slice());
    Ok(LinearSystem {
        mass: dynamic(&mass),
        damping: dynamic(&damping),
        stiffness: k_levels.iter().map(dynamic).collect(),
        load: vector(&load),
        reference: vector(&reference),
        initial_displacement: DVector::zeros(8),
        initial_velocity: DVector::zeros(8),
    })
}

/// The mesh of one parameter set for the gear quantities: the line of action, the stiffness levels `kmax`
/// and `kmin` (in the schedule's level order), `L^T Qs` of `system`'s static deflection, and `Cm / rb12`.
pub fn gear_mesh(p: &ParameterSet, system: &LinearSystem) -> Mesh {
    use Parameter::*;
    let g = geometry(p);
    let (kc, eps) = (p.get(MeshStiffnessMean), p.get(ContactRatio));
    let line: Vec<f64> = g.line_of_action.iter().copied().collect();
    let mut mesh = Mesh {
        line,
        stiffness: vec![2.0 * kc / eps, kc / eps],
        static_deflection: 0.0,
        static_force: 0.0,
        backlash: None,
    };
    mesh.static_deflection = mesh.dte(system.reference.as_slice());
    mesh.static_force = p.get(MotorTorque) / g.rb12;
    mesh
}

/// Solves `K_bar Qs = F` on the complement of the rigid torsional mode (both shafts turning together), which
/// K_bar does not see and F does not load: adding `gamma r r^T` makes the matrix regular and picks the solution
/// with no rigid component.
fn static_deflection(k_bar: &M8, load: &V8, rb12: f64, rb21: f64) -> Result<V8, ModelError> {
    let rigid = V8::from([0.0, 0.0, 0.0, 0.0, rb21, rb21, rb12, rb12]).normalize();
    let gamma = k_bar.diagonal().iter().map(|d| d.abs()).fold(0.0, f64::max);
    let regular = k_bar + rigid * rigid.transpose() * gamma;
    let qs = regular.lu().solve(load).ok_or(ModelError::SingularStatics)?;
    if qs.iter().all(|x| x.is_finite()) {
        Ok(qs)
    } else {
        Err(ModelError::SingularStatics)
    }
}

/// The time grid and stiffness schedule: level 0 (`kmax`, two pairs in contact) while
/// `(j mod spp) < (eps - 1) spp`, level 1 (`kmin`) otherwise, decided on the integer step index.
pub fn schedule(p: &ParameterSet, grid: TimeGrid) -> Schedule {
    use Parameter::*;
    let spp = grid.steps_per_period as usize;
    let mesh_period = 60.0 / (p.get(MotorSpeedRpm) * p.get(TeethPinion));
    let two_pairs = (p.get(ContactRatio) - 1.0) * spp as f64;
    Schedule {
        dt: mesh_period / spp as f64,
        steps: grid.mesh_periods as usize * spp,
        pattern: (0..spp).map(|i| if (i as f64) < two_pairs { 0 } else { 1 }).collect(),
    }
}

/// How the teeth carry the mesh force (docs/MODEL.md, *Contact loss*).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum MeshContact {
    /// The paper's linear mesh: `k_j L L^T Q`, which pulls the teeth together even where they would separate.
    #[default]
    Linear,
    /// The backlash mesh `k_j L h(L^T Q)`, with this total clearance along the line of action (m, > 0).
    Backlash(f64),
}

/// The gear with some parameters uncertain: a [`ParametricSystem`] over those parameters' values.
#[derive(Debug, Clone)]
pub struct GearModel {
    /// Values of the parameters that are not uncertain (and nominal values of those that are).
    pub base: ParameterSet,
    /// The uncertain parameters, in the order of the inputs.
    pub uncertain: Vec<Parameter>,
    /// The mesh's contact model; the solvers read it through the [`Mesh`] it gives.
    pub contact: MeshContact,
}

impl GearModel {
    /// The gear with the paper's linear mesh.
    pub fn linear(base: ParameterSet, uncertain: Vec<Parameter>) -> Self {
        GearModel { base, uncertain, contact: MeshContact::Linear }
    }

    /// The parameter set with the uncertain parameters set to `values`.
    pub fn parameters_at(&self, values: &[f64]) -> ParameterSet {
        let mut p = self.base.clone();
        for (&param, &v) in self.uncertain.iter().zip(values) {
            p.set(param, v);
        }
        p
    }
}

impl ParametricSystem for GearModel {
    fn dimension(&self) -> usize {
        self.uncertain.len()
    }

    fn dof(&self) -> usize {
        8
    }

    fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String> {
        gear_system(&self.parameters_at(values)).map_err(|e| e.to_string())
    }

    fn smoothness(&self, input: usize) -> Smoothness {
        match self.uncertain[input].variability() {
            super::Variability::Uncertain { matrices, static_state } => {
                Smoothness { matrices, reference: static_state }
            }
            super::Variability::Fixed(_) => Smoothness { matrices: None, reference: None },
        }
    }

    fn input_name(&self, input: usize) -> String {
        self.uncertain[input].name().to_string()
    }

    fn mesh(&self, values: &[f64], system: &LinearSystem) -> Option<Mesh> {
        let mut mesh = gear_mesh(&self.parameters_at(values), system);
        if let MeshContact::Backlash(b) = self.contact {
            mesh.backlash = Some(b);
        }
        Some(mesh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preset() -> ParameterSet {
        ParameterSet::guerine2015()
    }

    #[test]
    fn stiffness_is_symmetric_with_one_rigid_mode_and_torsional_rows_summing_to_zero() {
        let sys = gear_system(&preset()).unwrap();
        for k in &sys.stiffness {
            assert!((k - k.transpose()).amax() == 0.0);
            let eig = k.clone().symmetric_eigenvalues();
            let max = eig.amax();
            let near_zero = eig.iter().filter(|e| e.abs() < 1e-9 * max).count();
            assert_eq!(near_zero, 1, "{eig}");
        }
        // Shaft terms alone: each torsional row of Ks sums to zero.
        let ks = structural_stiffness(&preset());
        for row in 4..8 {
            assert_eq!(ks.row(row).sum(), 0.0);
        }
    }

    #[test]
    fn mesh_stiffness_levels_average_to_the_mean() {
        let p = preset();
        let sched = schedule(&p, TimeGrid::GUERINE2015);
        let eps = p.get(Parameter::ContactRatio);
        let kc = p.get(Parameter::MeshStiffnessMean);
        let (kmax, kmin) = (2.0 * kc / eps, kc / eps);
        let mean: f64 = sched.pattern.iter().map(|&l| if l == 0 { kmax } else { kmin }).sum::<f64>() / 100.0;
        // 74 of 100 steps at kmax: the integer schedule's mean, close to kc.
        assert_eq!(sched.pattern.iter().filter(|&&l| l == 0).count(), 74);
        assert!((mean - kc).abs() / kc < 0.01);
        assert!((sched.dt - 1e-5).abs() < 1e-20);
        assert_eq!(sched.points(), 10_001);
    }

    #[test]
    fn static_deflection_balances_the_load_and_has_no_rigid_component() {
        let sys = gear_system(&preset()).unwrap();
        let p = preset();
        let kc = p.get(Parameter::MeshStiffnessMean);
        let g = geometry(&p);
        let k_bar = structural_stiffness(&p) + g.line_of_action * g.line_of_action.transpose() * kc;
        let k_bar = DMatrix::from_column_slice(8, 8, k_bar.as_slice());
        let residual = &k_bar * &sys.reference - &sys.load;
        assert!(residual.amax() < 1e-9 * sys.load.amax(), "{residual}");
        let rigid = DVector::from_column_slice(&[0.0, 0.0, 0.0, 0.0, g.rb21, g.rb21, g.rb12, g.rb12]);
        assert!(rigid.dot(&sys.reference).abs() < 1e-12 * sys.reference.norm() * rigid.norm());
        // The load is balanced: no net torque on the rigid mode.
        assert!(rigid.dot(&sys.load).abs() < 1e-12 * sys.load.norm() * rigid.norm());
    }

    #[test]
    fn radius_changes_only_the_mass_and_damping() {
        let mut p = preset();
        let a = gear_system(&p).unwrap();
        p.set(Parameter::WheelRadius, 1.1);
        let b = gear_system(&p).unwrap();
        assert_eq!(a.stiffness, b.stiffness);
        assert_eq!(a.reference, b.reference);
        assert!(((b.mass[(0, 0)] / a.mass[(0, 0)]) - 1.21).abs() < 1e-12);
        assert!(((b.mass[(4, 4)] / a.mass[(4, 4)]) - 1.1f64.powi(4)).abs() < 1e-12);
    }
}

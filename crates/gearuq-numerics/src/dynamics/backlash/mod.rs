//! Newmark average acceleration for a mesh with backlash: the teeth touch on the drive flanks, separate, or
//! touch on the back flanks, and the mesh force is `k_j L h(delta)` with `delta = L^T Q`.
//!
//! Within one contact state the step is linear, so it keeps the reduced form of [`super::newmark`]: with the
//! equilibrium of step n (in step n's state) substituted into the effective load,
//! `u_{n+1} = Khat_{s'}^-1 (g_s + g_{s'} + (a0 M + a1 C - K_s) u_n + a2 M v_n)`, where a state s is a stiffness
//! level with a contact state, `K_s = Ks + c k_l L L^T` and `g_s = F - K_s Qs - c k_l o L` (`(c, o)` is `(1, 0)`
//! in drive contact, `(0, 0)` apart, `(1, b)` on the back flanks). Each `Khat_s` is factorised once. The state of
//! step n+1 comes from a fixed-point iteration started at step n's state; in drive contact the operators and
//! their order of use are those of the linear integrator, so a run that never separates reproduces its bits.

use nalgebra::{DMatrix, DVector};

use super::newmark::step_products;
use super::{DynamicsError, LinearSystem, NewmarkConstants, Schedule};

#[cfg(test)]
pub(crate) mod tests;

/// The most linear solves one step may take to find its contact state before the run fails.
pub const MAX_CONTACT_SOLVES: usize = 20;

/// Which flanks of the teeth touch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Contact {
    /// Drive flanks in contact: `delta >= 0`, `h(delta) = delta`.
    Drive,
    /// Teeth apart: `-b < delta < 0`, `h(delta) = 0`.
    Apart,
    /// Back flanks in contact: `delta <= -b`, `h(delta) = delta + b`.
    Back,
}

impl Contact {
    /// Every state, in the order of [`Contact::index`].
    pub const ALL: [Contact; 3] = [Contact::Drive, Contact::Apart, Contact::Back];

    /// The state a mesh deflection `delta` (m) belongs to, for a backlash `backlash` (m).
    #[inline]
    pub fn classify(delta: f64, backlash: f64) -> Contact {
        if delta >= 0.0 {
            Contact::Drive
        } else if delta <= -backlash {
            Contact::Back
        } else {
            Contact::Apart
        }
    }

    /// The position of this state in [`Contact::ALL`].
    #[inline]
    pub fn index(self) -> usize {
        self as usize
    }

    /// The mesh force `k h(delta)` (N) as this state reads it, for mesh stiffness `stiffness`.
    #[inline]
    pub fn force(self, stiffness: f64, delta: f64, backlash: f64) -> f64 {
        match self {
            Contact::Drive => stiffness * delta,
            Contact::Apart => 0.0,
            Contact::Back => stiffness * (delta + backlash),
        }
    }
}

/// A linear system whose mesh term has backlash: the drive-contact system plus what the other states need.
#[derive(Debug, Clone)]
pub struct BacklashSystem {
    /// The system with the drive flanks in contact (the paper's linear model): M, C, F, Qs as reference, the
    /// initial state, and one stiffness `Ks + k_l L L^T` per level.
    pub linear: LinearSystem,
    /// The stiffness without the mesh, Ks (the stiffness while the teeth are apart).
    pub structural: DMatrix<f64>,
    /// The mesh direction (line of action) L.
    pub line: DVector<f64>,
    /// The mesh stiffness `k_l` of each stiffness level, in the order of `linear.stiffness`.
    pub mesh_stiffness: Vec<f64>,
    /// The total clearance b along L (m), at least 0.
    pub backlash: f64,
}

impl BacklashSystem {
    /// `structural + (L L^T) k`: the drive-contact stiffness of a level with mesh stiffness `k`.
    pub fn with_mesh(structural: &DMatrix<f64>, line: &DVector<f64>, k: f64) -> DMatrix<f64> {
        structural + (line * line.transpose()) * k
    }

    /// The system from its drive-contact form, with Ks recovered from level 0 as `K_0 - k_0 L L^T`.
    pub fn from_linear(
        linear: LinearSystem,
        line: DVector<f64>,
        mesh_stiffness: Vec<f64>,
        backlash: f64,
    ) -> Result<Self, DynamicsError> {
        let (Some(first), Some(&k0)) = (linear.stiffness.first(), mesh_stiffness.first()) else {
            return Err(DynamicsError::Shape("at least one stiffness level is needed".into()));
        };
        if line.len() != linear.dof() {
            return Err(DynamicsError::Shape(format!("the mesh direction must have {} entries", linear.dof())));
        }
        let structural = first - (&line * line.transpose()) * k0;
        let system = BacklashSystem { linear, structural, line, mesh_stiffness, backlash };
        system.check()?;
        Ok(system)
    }

    /// Checks shapes, the backlash, and that every level's stiffness is `Ks + k_l L L^T` to round-off.
    pub fn check(&self) -> Result<(), DynamicsError> {
        self.linear.check()?;
        let n = self.linear.dof();
        if self.structural.nrows() != n || self.structural.ncols() != n || self.line.len() != n {
            return Err(DynamicsError::Shape(format!("Ks must be {n}x{n} and L must have {n} entries")));
        }
        if self.mesh_stiffness.len() != self.linear.stiffness.len() {
            return Err(DynamicsError::Shape(format!(
                "{} mesh stiffnesses for {} stiffness levels",
                self.mesh_stiffness.len(),
                self.linear.stiffness.len()
            )));
        }
        if !(self.backlash >= 0.0 && self.backlash.is_finite()) {
            return Err(DynamicsError::Shape(format!("the backlash must be finite and >= 0, got {}", self.backlash)));
        }
        for (l, (k, &km)) in self.linear.stiffness.iter().zip(&self.mesh_stiffness).enumerate() {
            // [`Self::with_mesh`] entry by entry, in its arithmetic, without building the matrices (this runs
            // for every sample of a backlash run, and the three matrices a level were most of its time).
            let (mut largest, mut expected_largest, mut worst) = (0.0_f64, 0.0_f64, 0.0_f64);
            for j in 0..n {
                for i in 0..n {
                    let expected = self.structural[(i, j)] + self.line[i] * self.line[j] * km;
                    largest = largest.max(k[(i, j)].abs());
                    expected_largest = expected_largest.max(expected.abs());
                    worst = worst.max((k[(i, j)] - expected).abs());
                }
            }
            if worst > 1e-12 * largest.max(expected_largest) {
                return Err(DynamicsError::Shape(format!("stiffness level {l} is not Ks + k_{l} L L^T")));
            }
        }
        Ok(())
    }

    /// The static deflection along the mesh, `L^T Qs`, summed as the gear quantities sum it.
    pub fn static_deflection(&self) -> f64 {
        dot(&self.line, &self.linear.reference)
    }

    /// The stiffness and dynamic load of level `level` in state `contact`: `(K_s, F - K_s Qs - c k_l o L)`.
    pub(crate) fn state(&self, level: usize, contact: Contact) -> (DMatrix<f64>, DVector<f64>) {
        let stiffness = match contact {
            Contact::Drive | Contact::Back => &self.linear.stiffness[level],
            Contact::Apart => &self.structural,
        };
        (stiffness.clone(), self.state_load(level, contact))
    }

    /// The dynamic load of level `level` in state `contact` (that of [`Self::state`]), without the stiffness.
    pub(crate) fn state_load(&self, level: usize, contact: Contact) -> DVector<f64> {
        let linear = &self.linear;
        match contact {
            // Exactly the linear model's loads, so drive contact reproduces its bits.
            Contact::Drive => linear.dynamic_load(level),
            Contact::Apart => &linear.load - &self.structural * &linear.reference,
            Contact::Back => linear.dynamic_load(level) - &self.line * (self.mesh_stiffness[level] * self.backlash),
        }
    }
}

/// `L^T q` summed in order with plain multiply-adds, exactly as `uq::qoi::Mesh::dte`, so that the contact state
/// and `contact_loss` classify the same deflection (`mul_add` would be a software call in builds without FMA).
#[inline]
fn dot(line: &DVector<f64>, q: &DVector<f64>) -> f64 {
    let mut sum = 0.0;
    for (l, x) in line.iter().zip(q.iter()) {
        sum += l * x;
    }
    sum
}

/// The fixed-point iteration for one step's contact state: from `assumed`, `solve(state)` gives the deflection
/// with that state assumed; the first state whose solution belongs to it is returned with the solves it took.
/// Fails with the number of solves once [`MAX_CONTACT_SOLVES`] have not settled.
pub(crate) fn settle(
    mut assumed: Contact,
    backlash: f64,
    mut solve: impl FnMut(Contact) -> f64,
) -> Result<(Contact, usize), usize> {
    for solves in 1..=MAX_CONTACT_SOLVES {
        let class = Contact::classify(solve(assumed), backlash);
        if class == assumed {
            return Ok((assumed, solves));
        }
        assumed = class;
    }
    Err(MAX_CONTACT_SOLVES)
}

/// Precomputed step operators for one backlash system on one schedule, one per (level, contact state).
pub struct BacklashIntegrator {
    /// Number of (level, state) pairs: `levels * 3`, state index `level * 3 + contact.index()`.
    states: usize,
    /// `transition[s * states + s']`: `Khat_{s'}^-1 (a0 M + a1 C - K_s)`.
    transition: Vec<DMatrix<f64>>,
    /// `velocity_gain[s']`: `a2 Khat_{s'}^-1 M`.
    velocity_gain: Vec<DMatrix<f64>>,
    /// `forcing[s * states + s']`: `Khat_{s'}^-1 (g_s + g_{s'})`.
    forcing: Vec<DVector<f64>>,
    line: DVector<f64>,
    mesh_stiffness: Vec<f64>,
    static_deflection: f64,
    backlash: f64,
    initial_displacement: DVector<f64>,
    initial_velocity: DVector<f64>,
    half_a2: f64,
    bound: f64,
}

impl BacklashIntegrator {
    /// Factorises `Khat` of every (level, contact state) once and builds the step operators.
    pub fn new(system: &BacklashSystem, schedule: &Schedule) -> Result<Self, DynamicsError> {
        system.check()?;
        let linear = &system.linear;
        let levels = schedule.check_levels(linear)?;
        let c = NewmarkConstants::new(schedule.dt);
        // The same expressions as the linear integrator's, in the same order.
        let inertial = &linear.mass * c.a0 + &linear.damping * c.a1;
        let states: Vec<(DMatrix<f64>, DVector<f64>)> =
            (0..levels).flat_map(|l| Contact::ALL.map(|s| system.state(l, s))).collect();
        let mut lus = Vec::with_capacity(states.len());
        let mut velocity_gain = Vec::with_capacity(states.len());
        for (s, (k, _)) in states.iter().enumerate() {
            let level = s / 3;
            let lu = (&inertial + k).lu();
            if !lu.is_invertible() {
                return Err(DynamicsError::Singular { level });
            }
            velocity_gain.push(lu.solve(&(&linear.mass * c.a2)).ok_or(DynamicsError::Singular { level })?);
            lus.push(lu);
        }
        let mut transition = Vec::with_capacity(states.len() * states.len());
        let mut forcing = Vec::with_capacity(states.len() * states.len());
        for (k, g) in &states {
            let back = &inertial - k;
            for (to, lu) in lus.iter().enumerate() {
                let level = to / 3;
                transition.push(lu.solve(&back).ok_or(DynamicsError::Singular { level })?);
                forcing.push(lu.solve(&(g + &states[to].1)).ok_or(DynamicsError::Singular { level })?);
            }
        }
        Ok(BacklashIntegrator {
            states: states.len(),
            transition,
            velocity_gain,
            forcing,
            line: system.line.clone(),
            mesh_stiffness: system.mesh_stiffness.clone(),
            static_deflection: system.static_deflection(),
            backlash: system.backlash,
            initial_displacement: linear.initial_displacement.clone(),
            initial_velocity: linear.initial_velocity.clone(),
            half_a2: 0.5 * c.a2,
            bound: schedule.divergence_bound(linear),
        })
    }

    /// The total mesh deflection `L^T q + L^T Qs` of a dynamic component `q`.
    #[inline]
    fn deflection(&self, q: &DVector<f64>) -> f64 {
        dot(&self.line, q) + self.static_deflection
    }

    /// Runs the whole schedule; `observe(j, q_j, point)` sees the dynamic component, its contact state and
    /// mesh force at every grid point, `j = 0` first, and returns false to stop early (cancellation).
    pub fn run(
        &self,
        schedule: &Schedule,
        mut observe: impl FnMut(usize, &DVector<f64>, MeshPoint) -> bool,
    ) -> Result<(), DynamicsError> {
        let n = self.initial_displacement.len();
        let mut u = self.initial_displacement.clone();
        let mut v = self.initial_velocity.clone();
        let mut next = DVector::<f64>::zeros(n);
        let delta = self.deflection(&u);
        let mut contact = Contact::classify(delta, self.backlash);
        if !observe(0, &u, self.point(schedule.level(0), contact, delta)) {
            return Err(DynamicsError::Cancelled);
        }
        for j in 0..schedule.steps {
            let from = schedule.level(j) * 3 + contact.index();
            let to_level = schedule.level(j + 1);
            let settled = settle(contact, self.backlash, |assumed| {
                let to = to_level * 3 + assumed.index();
                let pair = from * self.states + to;
                next.copy_from(&self.forcing[pair]);
                step_products(&mut next, &self.transition[pair], &u, &self.velocity_gain[to], &v);
                self.deflection(&next)
            });
            contact = match settled {
                Ok((state, _)) => state,
                Err(solves) => return Err(DynamicsError::ContactUnsettled { step: j + 1, solves }),
            };
            // `next` holds the last solve, the one whose state agreed. v_{j+1} = (2/dt)(u_{j+1} - u_j) - v_j.
            let mut magnitude = 0.0_f64;
            for i in 0..n {
                v[i] = self.half_a2 * (next[i] - u[i]) - v[i];
                magnitude = magnitude.max(next[i].abs());
            }
            std::mem::swap(&mut u, &mut next);
            if magnitude.is_nan() || magnitude > self.bound {
                return Err(DynamicsError::Diverged { step: j + 1, magnitude, bound: self.bound });
            }
            let delta = self.deflection(&u);
            if !observe(j + 1, &u, self.point(to_level, contact, delta)) {
                return Err(DynamicsError::Cancelled);
            }
        }
        Ok(())
    }

    fn point(&self, level: usize, contact: Contact, deflection: f64) -> MeshPoint {
        let force = contact.force(self.mesh_stiffness[level], deflection, self.backlash);
        MeshPoint { contact, deflection, force }
    }
}

/// The mesh at one grid point of a backlash run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshPoint {
    /// The contact state of the step (always the class of `deflection`).
    pub contact: Contact,
    /// The total mesh deflection `delta_j = L^T Q(t_j)` (m).
    pub deflection: f64,
    /// The mesh force `k_j h(delta_j)` (N), `k_j` the mesh stiffness of step j's level.
    pub force: f64,
}

/// A whole backlash run: the dynamic component and the mesh at every grid point.
#[derive(Debug, Clone, PartialEq)]
pub struct BacklashTrajectory {
    /// The dynamic component `q(t_j) = Q(t_j) - Qs` (`points x dof`, as [`super::integrate`] returns it).
    pub displacement: Vec<DVector<f64>>,
    /// The contact state, deflection and mesh force at every grid point.
    pub mesh: Vec<MeshPoint>,
}

/// Integrates `system` over `schedule` with the backlash mesh and records every grid point.
pub fn integrate_backlash(system: &BacklashSystem, schedule: &Schedule) -> Result<BacklashTrajectory, DynamicsError> {
    let integrator = BacklashIntegrator::new(system, schedule)?;
    let mut displacement = Vec::with_capacity(schedule.points());
    let mut mesh = Vec::with_capacity(schedule.points());
    integrator.run(schedule, |_, q, point| {
        displacement.push(q.clone());
        mesh.push(point);
        true
    })?;
    Ok(BacklashTrajectory { displacement, mesh })
}

//! The Newmark step of [`super::newmark`] for many small systems, one after another, accumulating the
//! power sums of their trajectories as it goes (Monte Carlo and collocation never store a path).
//!
//! Two forms of the same step. The dense form applies the precomputed operators of [`super::Integrator`]:
//! `u' = P u + R v + f`, two N x N products. The split form is for systems like the gear, whose matrices are
//! 2x2-block-diagonal except for one rank-one term that switches with the level (the mesh, `k_l L L^T`):
//! with `K_l = Kb + kappa_l L L^T`, `Khat_l = S + mu_l L L^T` (Kb, S 2x2-block-diagonal) and M diagonal, the
//! step from level l to l' in increment form is
//!
//! `y = a2 M v + g_l + g_l' - 2 Kb u - (kappa_l + kappa_l') L (L . u)`, `z = S^-1 y`,
//! `du = z - c_l' (L . z)`, `u' = u + du`, `v' = (2/dt) du - v`
//!
//! (`Khat_l' du = y`: the effective-stiffness equation minus `Khat_l' u`; Sherman-Morrison gives
//! `c_l' = mu_l' S^-1 L / (1 + mu_l' L^T S^-1 L)`); the kernels run it folded ([`Fused`](split::Fused)).
//! About 8 N fused multiply-adds instead of 2 N^2, a third of the operator data, and more accurate than
//! `P u`: the large `a0 M u` never forms, so rounding is relative to the increment, not to u.
//! [`Stepper::new`] finds the split from the matrices alone (checking that its blocks and rank-one term
//! reproduce them to round-off, and that its step solves the effective-stiffness equations `Khat_l' du = y`
//! to 1e-10 of their terms, row by row, for probe states) and falls back to the dense form for any system
//! without it. A split stepper builds the dense operators (N x N solves for every level pair, more than the
//! rest of its setup) only if a batch runs in the dense form.
//!
//! For the gear (N = 8) a coordinate of eight systems is one 512-bit vector, or two 256-bit ones; the hot
//! loops are compiled for AVX-512 and for AVX2 with FMA, and the one that runs is chosen at run time (the
//! best this CPU has, or the one [`set_isa`] forces), so the binary runs on any x86-64. Every kernel gives
//! the same bits. On aarch64 the linear kernels are also compiled for NEON (two lanes per vector), the
//! backlash groups run the portable loops there, which have the FMA instruction inline (it is in aarch64's
//! baseline).
//!
//! What lives where:
//! - `split.rs`: finding the split form from the matrices (the 2x2 blocks and the rank-one term, the block
//!   solve, the Sherman-Morrison correction) and folding it; `split_check.rs`: checking the result by its
//!   residual in the effective-stiffness equations it solves;
//! - `lanes.rs`: the lane layout, eight systems side by side in cache-line-aligned structure-of-arrays form;
//! - `driver.rs`: the stepping plan, the time tiles and the accumulation of the power sums (or, for a caller
//!   that reduces the observed states itself, none: [`trace_batch`]); `dispatch.rs`: the dispatch of each
//!   tile to its kernel (a vector kernel only where the CPU has it, checked at run time); `powers.rs`: a
//!   batch's power sums, four groups at a time from their traced tiles (the kernels' own sums, group by group,
//!   give the same bits: `powers_tests.rs`);
//! - `isa.rs`: the instruction sets ([`Isa`]), what this CPU can run, and the process-wide choice;
//! - `avx512.rs`, `avx2.rs`, `neon.rs` and `portable.rs`: the kernels, one tile of one group, giving the same
//!   bits;
//! - `transpose.rs`: a group's state as one row per lane ([`lanes_to_rows`]), for callers that sum lanes in
//!   order;
//! - `contact.rs` (portable), `avx512_contact.rs`, `avx2_contact.rs` and `neon_contact.rs`: the same for a
//!   backlash mesh, each lane finding its contact state step by step;
//! - this file: [`Stepper`], a system's operators in both forms; `tests.rs` and `contact_tests.rs`: the tests of
//!   them all.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx2_contact;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod avx512_contact;
mod contact;
#[cfg(test)]
mod contact_tests;
mod deviations;
mod dispatch;
mod driver;
mod isa;
mod lanes;
#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(target_arch = "aarch64")]
mod neon_contact;
mod portable;
mod powers;
#[cfg(test)]
mod powers_tests;
mod split;
mod split_check;
#[cfg(test)]
pub(crate) mod tests;
mod transpose;

pub use deviations::{add_deviation_moments, DeviationSums, LaneWeights};
pub use driver::{accumulate_batch, accumulate_batch_observed, trace_batch, Observed, Observer, StepPlan};
pub use isa::{active_isa, set_isa, Isa, IsaError};
pub use lanes::LANES;
pub use transpose::lanes_to_rows;

use std::sync::OnceLock;

use super::{BacklashSystem, DynamicsError, Integrator, LinearSystem, NewmarkConstants, Schedule};
use split::Fused;

/// What a backlash stepper needs besides its operators to find each step's contact state.
#[derive(Clone)]
pub(super) struct ContactMesh<const N: usize> {
    /// The line of action L (not the split form's scaled direction): `delta = L^T q + L^T Qs`.
    line: [f64; N],
    /// `L^T Qs`.
    static_deflection: f64,
    /// b (m).
    backlash: f64,
    /// The linear system's stiffness levels (the split form has three times as many).
    levels: usize,
}

/// The dense step operators of one N-DOF system, column-major fixed-size arrays (those of [`Integrator`]).
#[derive(Clone)]
pub(super) struct DenseOps<const N: usize> {
    /// `transition[pair][k]`: column k of P for the level pair.
    pub(super) transition: Vec<[[f64; N]; N]>,
    /// `velocity_gain[level][k]`: column k of R for the destination level.
    pub(super) velocity_gain: Vec<[[f64; N]; N]>,
    /// `forcing[pair]`.
    pub(super) forcing: Vec<[f64; N]>,
}

impl<const N: usize> DenseOps<N> {
    /// The reference integrator's operators for `system` with steps of `dt`.
    fn build(system: &LinearSystem, dt: f64) -> Result<Self, DynamicsError> {
        // The operators depend on the step, not on the schedule's length or pattern.
        let integrator = Integrator::new(system, &Schedule::constant(dt, 0))?;
        let parts = integrator.parts();
        let columns = |m: &nalgebra::DMatrix<f64>| {
            let mut out = [[0.0; N]; N];
            for (k, col) in out.iter_mut().enumerate() {
                for (i, x) in col.iter_mut().enumerate() {
                    *x = m[(i, k)];
                }
            }
            out
        };
        Ok(DenseOps {
            transition: parts.transition.iter().map(columns).collect(),
            velocity_gain: parts.velocity_gain.iter().map(columns).collect(),
            forcing: parts.forcing.iter().map(|f| std::array::from_fn(|i| f[i])).collect(),
        })
    }
}

/// Step operators of one N-DOF system: the split form when it has one, the dense form otherwise.
#[derive(Clone)]
pub struct Stepper<const N: usize> {
    /// The dense operators: built with the stepper when it has no split form; otherwise built from `deferred`
    /// only if a batch runs in the dense form (one that holds a system without a split, or a test), since
    /// building them costs more than the rest of the setup together.
    dense: OnceLock<Result<DenseOps<N>, DynamicsError>>,
    /// The linear system and step a split stepper's dense operators would be built from.
    deferred: Option<Box<(LinearSystem, f64)>>,
    /// The split form of the step, when the system has one (with a backlash mesh: of its levels `3 l + s`).
    split: Option<Fused<N>>,
    /// The backlash mesh, for a stepper built by [`Stepper::with_backlash`].
    contact: Option<ContactMesh<N>>,
    initial_displacement: [f64; N],
    initial_velocity: [f64; N],
    half_a2: f64,
    bound: f64,
}

impl<const N: usize> Stepper<N> {
    /// Builds the step operators: the split form if the system has one that passes its check, else the
    /// reference integrator's dense operators.
    pub fn new(system: &LinearSystem, schedule: &Schedule) -> Result<Self, DynamicsError> {
        let stepper = Stepper::<N>::checked(system, schedule)?;
        let candidate = split::candidate(system, schedule.dt);
        stepper.linear(system, schedule.dt, candidate)
    }

    /// This stepper with `candidate` as its split form if it passes the check ([`split::verified`]), with the
    /// dense operators otherwise.
    fn linear(mut self, system: &LinearSystem, dt: f64, candidate: Option<Fused<N>>) -> Result<Self, DynamicsError> {
        match candidate.and_then(|c| split::verified(c, system, dt)) {
            Some(split) => {
                self.split = Some(split);
                self.deferred = Some(Box::new((system.clone(), dt)));
            }
            None => self.dense = OnceLock::from(Ok(DenseOps::build(system, dt)?)),
        }
        Ok(self)
    }

    /// The stepper's parts that do not depend on the form, after the checks the reference integrator makes
    /// (the sizes, and that the schedule's levels exist); no operators yet.
    fn checked(system: &LinearSystem, schedule: &Schedule) -> Result<Self, DynamicsError> {
        if system.dof() != N {
            return Err(DynamicsError::Shape(format!("a {N}-DOF stepper for a {}-DOF system", system.dof())));
        }
        system.check()?;
        schedule.check_levels(system)?;
        Ok(Stepper {
            dense: OnceLock::new(),
            deferred: None,
            split: None,
            contact: None,
            initial_displacement: std::array::from_fn(|i| system.initial_displacement[i]),
            initial_velocity: std::array::from_fn(|i| system.initial_velocity[i]),
            // As the reference integrator computes them, so that both forms give its bits where they did.
            half_a2: 0.5 * NewmarkConstants::new(schedule.dt).a2,
            bound: schedule.divergence_bound(system),
        })
    }

    /// The dense operators, built now if they were deferred; the error of building them if that failed.
    pub(super) fn dense(&self) -> Result<&DenseOps<N>, DynamicsError> {
        let built = self.dense.get_or_init(|| match &self.deferred {
            Some(source) => DenseOps::build(&source.0, source.1),
            None => Err(DynamicsError::Shape("a stepper without its dense operators or their system".into())),
        });
        built.as_ref().map_err(Clone::clone)
    }

    /// The stepper of a system with a backlash mesh: the split form over the levels `3 l + s` (stiffness level
    /// l, contact state s), each lane finding its state step by step as [`super::backlash`] does. Fails with
    /// [`DynamicsError::Shape`] for a system without a split form (run it with the reference integrator), or
    /// with the error of the dense operators if the linear system has none.
    pub fn with_backlash(system: &BacklashSystem, schedule: &Schedule) -> Result<Self, DynamicsError> {
        system.check()?;
        let mut stepper = Stepper::<N>::checked(&system.linear, schedule)?;
        let Some(split) = split::find_with_contact(system, schedule.dt) else {
            // The dense operators only to report why, as before (a singular level), when they cannot be built.
            DenseOps::<N>::build(&system.linear, schedule.dt)?;
            return Err(DynamicsError::Shape("the batch kernel runs a backlash mesh only in the split form".into()));
        };
        stepper.split = Some(split);
        stepper.contact = Some(ContactMesh {
            line: std::array::from_fn(|i| system.line[i]),
            static_deflection: system.static_deflection(),
            backlash: system.backlash,
            levels: system.linear.stiffness.len(),
        });
        Ok(stepper)
    }

    /// Integrates this one system and adds its power sums (see [`accumulate_batch`]).
    pub fn accumulate(
        &self,
        plan: &StepPlan,
        reference: &[f64],
        weight: f64,
        sums: &mut [f64],
    ) -> Result<(), DynamicsError> {
        accumulate_batch(std::slice::from_ref(self), &[weight], plan, reference, sums).pop().expect("one outcome")
    }
}

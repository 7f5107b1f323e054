//! Gear quantities and quantities of interest (QoIs).
//!
//! Three derived series besides the coordinates, computed from a sample's dynamic component `q(t_j)`:
//! - `dte`, the dynamic transmission error `L^T q` along the line of action;
//! - `mesh_force`, the total mesh force `k_j L^T Q = k_j (L^T q + L^T Qs)`, static load included;
//! - `separated`, 1 where the mesh deflection `L^T Q < 0` (teeth not in drive contact), else 0: its mean is
//!   the probability that the teeth are apart at a step.
//!
//! A QoI is one number per run: a statistic of one output over a window of mesh periods (`rms`,
//! `peak_to_peak`, `max`, `min`, `max_abs`), the `dynamic_factor` (peak mesh force over the static one), or
//! `contact_loss` (the share of the window's steps where `L^T Q < 0`, where real teeth would separate).
//! [`Accumulator`] streams one run's steps into a QoI's value without keeping the path, so a Monte Carlo run
//! keeps one number per sample and QoI; [`evaluate`] applies it to one recorded trajectory,
//! [`evaluate_at`] to one deterministic run of a [`ParametricSystem`](super::ParametricSystem) at given inputs.

mod definition;
mod evaluate;
mod lanes;
mod request;
#[cfg(test)]
mod separated_tests;
#[cfg(test)]
mod solver_tests;
mod summary;
mod surrogate;
#[cfg(test)]
mod surrogate_tests;
#[cfg(test)]
mod tests;
mod track;
#[cfg(test)]
mod track_tests;

pub use definition::{separated, Output, Qoi, Quantity, Statistic, Window};
pub use evaluate::{evaluate, evaluate_at, integrate_meshed, series, Accumulator};
pub use request::{
    Exceedance, Histogram, Quantile, Request, Source, Summary, Wanted, CONTACT_WARNING, DEFAULT_DRAWS,
    DEFAULT_PROBABILITIES,
};
pub use summary::{histogram, quantile, quantile_interval, sample_moments, summarize, wilson, HISTOGRAM_BINS};
pub(crate) use surrogate::{draw_germs, rule_moments, rule_probability, surrogate_summaries, TensorInterpolant};
pub(crate) use track::{Tracker, Tracking};

/// What the derived outputs need of one sample's system: its line of action, mesh stiffness levels and
/// static state.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// The line of action L, one entry per degree of freedom.
    pub line: Vec<f64>,
    /// The mesh stiffness of each stiffness level of the schedule (`kmax`, `kmin` for the gear).
    pub stiffness: Vec<f64>,
    /// The static mesh deflection `L^T Qs` (m).
    pub static_deflection: f64,
    /// The static mesh force `Cm / rb12` (N), the dynamic factor's denominator.
    pub static_force: f64,
    /// The backlash b (m) of a backlash mesh (`model.mesh_contact = "backlash"`), whose force is
    /// `k_j h(delta)`; None for the paper's linear mesh, whose force is `k_j delta`.
    pub backlash: Option<f64>,
}

impl Mesh {
    /// The dynamic transmission error `L^T q` of the dynamic component `q`.
    #[inline]
    pub fn dte(&self, q: &[f64]) -> f64 {
        // Plain multiply-adds: this code is not compiled per instruction set, and `mul_add` would call a
        // software fma where the build has no FMA.
        let mut sum = 0.0;
        for (l, x) in self.line.iter().zip(q) {
            sum += l * x;
        }
        sum
    }

    /// The total mesh deflection `L^T Q = L^T q + L^T Qs`; negative where the teeth would separate.
    #[inline]
    pub fn deflection(&self, q: &[f64]) -> f64 {
        self.dte(q) + self.static_deflection
    }

    /// The total mesh force (N) at stiffness level `level`: `k_level L^T Q` for the linear mesh, `k_level
    /// h(L^T Q)` for a backlash mesh.
    #[inline]
    pub fn force(&self, level: usize, q: &[f64]) -> f64 {
        force_of(self.stiffness[level], self.deflection(q), self.backlash)
    }
}

/// The mesh force of stiffness `k` at deflection `delta`: `k delta` for the linear mesh (`backlash` None),
/// `k h(delta)` for a backlash mesh, in the contact state `delta` belongs to.
#[inline]
pub fn force_of(k: f64, delta: f64, backlash: Option<f64>) -> f64 {
    match backlash {
        None => k * delta,
        Some(b) => crate::dynamics::Contact::classify(delta, b).force(k, delta, b),
    }
}

/// Why a QoI cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QoiError {
    /// The QoI needs the mesh (a gear quantity) and the system has none.
    #[error("{0} needs a mesh (line of action and stiffness levels), and this system has none")]
    NoMesh(String),
    /// The window lies outside the run or is empty.
    #[error("the window, steps {first} to {last}, is not inside the run's {steps} steps or is empty")]
    Window {
        /// The first step of the window.
        first: usize,
        /// The last step of the window (inclusive).
        last: usize,
        /// The run's number of steps.
        steps: usize,
    },
    /// A coordinate that the system does not have.
    #[error("coordinate {0} does not exist")]
    Coordinate(usize),
    /// The trajectory does not have the schedule's shape.
    #[error("the trajectory has {got} values, the schedule needs {expected}")]
    Shape {
        /// Values given.
        got: usize,
        /// Values needed.
        expected: usize,
    },
}

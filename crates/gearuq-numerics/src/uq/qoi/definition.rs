//! What a QoI is: an output, a statistic and a window of steps.

use super::{Mesh, QoiError};
use crate::dynamics::Schedule;

/// A series that a QoI or a result may be taken of: one coordinate of q, or a gear quantity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Output {
    /// The dynamic component of coordinate `i`.
    Coordinate(usize),
    /// The dynamic transmission error `L^T q` (m).
    Dte,
    /// The total mesh force `k_j L^T Q` (N).
    MeshForce,
    /// 1 where the mesh deflection `L^T Q < 0` (the teeth are not in drive contact), else 0: its mean is the
    /// probability that the teeth are apart at a step. An indicator, so no statistic of a window is taken of
    /// it ([`Output::is_indicator`]): the window's share of such steps is the `contact_loss` QoI.
    Separated,
}

impl Output {
    /// The output's value at a step of stiffness level `level`, from the dynamic component `q`.
    ///
    /// Panics if a gear quantity is asked of a system without a mesh: [`Output::needs_mesh`] tells beforehand.
    #[inline]
    pub fn value(&self, mesh: Option<&Mesh>, level: usize, q: &[f64]) -> f64 {
        match *self {
            Output::Coordinate(i) => q[i],
            Output::Dte => mesh.expect("dte needs a mesh").dte(q),
            Output::MeshForce => mesh.expect("mesh_force needs a mesh").force(level, q),
            Output::Separated => separated(mesh.expect("separated needs a mesh").deflection(q)),
        }
    }

    /// Whether the output is an indicator (0 or 1 per step), of which a QoI takes no statistic.
    pub fn is_indicator(&self) -> bool {
        matches!(self, Output::Separated)
    }

    /// Whether the output is a gear quantity, which needs the system's [`Mesh`].
    pub fn needs_mesh(&self) -> bool {
        !matches!(self, Output::Coordinate(_))
    }
}

/// The `separated` indicator of a mesh deflection: 1 where `delta < 0` (as `contact_loss` counts), else 0.
#[inline]
pub fn separated(delta: f64) -> f64 {
    if delta < 0.0 {
        1.0
    } else {
        0.0
    }
}

/// A statistic of one output over the window's steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Statistic {
    /// `sqrt(mean of y^2)`, no mean removed.
    Rms,
    /// `max - min`.
    PeakToPeak,
    /// The largest value.
    Max,
    /// The smallest value.
    Min,
    /// The largest `|y|`.
    MaxAbs,
}

impl Statistic {
    /// The statistic's API name (`rms`, `peak_to_peak`, `max`, `min`, `max_abs`).
    pub fn name(&self) -> &'static str {
        match self {
            Statistic::Rms => "rms",
            Statistic::PeakToPeak => "peak_to_peak",
            Statistic::Max => "max",
            Statistic::Min => "min",
            Statistic::MaxAbs => "max_abs",
        }
    }

    /// The statistic of an API name, if it is one.
    pub fn from_name(name: &str) -> Option<Self> {
        [Statistic::Rms, Statistic::PeakToPeak, Statistic::Max, Statistic::Min, Statistic::MaxAbs]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// What one number of a run measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// A statistic of an output.
    Statistic {
        /// The output.
        output: Output,
        /// The statistic.
        statistic: Statistic,
    },
    /// The largest `mesh_force / static_force` over the window.
    DynamicFactor,
    /// The share of the window's steps with mesh deflection `L^T Q < 0`.
    ContactLoss,
}

impl Quantity {
    /// The values a run can give, `(low, high)`: RMS, peak-to-peak and largest magnitude are at least 0, the
    /// contact-loss share is in [0, 1], anything else is unbounded.
    pub fn range(&self) -> (f64, f64) {
        match self {
            Quantity::Statistic { statistic: Statistic::Rms | Statistic::PeakToPeak | Statistic::MaxAbs, .. } => {
                (0.0, f64::INFINITY)
            }
            Quantity::ContactLoss => (0.0, 1.0),
            Quantity::Statistic { .. } | Quantity::DynamicFactor => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }

    /// Whether the quantity needs the system's [`Mesh`].
    pub fn needs_mesh(&self) -> bool {
        match self {
            Quantity::Statistic { output, .. } => output.needs_mesh(),
            Quantity::DynamicFactor | Quantity::ContactLoss => true,
        }
    }
}

/// Steps `first..=last` of the grid, a whole number of mesh periods for a spec's window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Window {
    /// The first step (inclusive).
    pub first: usize,
    /// The last step (inclusive).
    pub last: usize,
}

impl Window {
    /// Mesh periods `from_period` to `to_period`: steps `from_period * spp` to `to_period * spp`, inclusive.
    pub fn periods(from_period: u32, to_period: u32, steps_per_period: u32) -> Self {
        let spp = steps_per_period as usize;
        Window { first: from_period as usize * spp, last: to_period as usize * spp }
    }

    /// The default window's periods: `floor(0.8 * mesh_periods)` to `mesh_periods`, the steady state.
    pub fn default_periods(mesh_periods: u32) -> (u32, u32) {
        // Integer arithmetic, so the floor is exact: 4 * m / 5 = floor(0.8 m).
        ((mesh_periods as u64 * 4 / 5) as u32, mesh_periods)
    }

    /// The default window in steps.
    pub fn default_for(mesh_periods: u32, steps_per_period: u32) -> Self {
        let (from, to) = Window::default_periods(mesh_periods);
        Window::periods(from, to, steps_per_period)
    }

    /// Number of steps in the window.
    pub fn len(&self) -> usize {
        (self.last + 1).saturating_sub(self.first)
    }

    /// Whether the window holds no step.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks that the window is non-empty (more than one step) and inside the schedule's grid.
    pub fn check(&self, schedule: &Schedule) -> Result<(), QoiError> {
        if self.first < self.last && self.last <= schedule.steps {
            Ok(())
        } else {
            Err(QoiError::Window { first: self.first, last: self.last, steps: schedule.steps })
        }
    }
}

/// A quantity over a window: one number per run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Qoi {
    /// What is measured.
    pub quantity: Quantity,
    /// Over which steps.
    pub window: Window,
}

impl Qoi {
    /// The default label: `rms(dte)`, `max_abs(x1)`, `dynamic_factor`, `contact_loss`, with `names` giving
    /// the coordinates' names.
    pub fn label(&self, names: &[&str]) -> String {
        match self.quantity {
            Quantity::Statistic { output, statistic } => {
                let output = match output {
                    Output::Coordinate(i) => names.get(i).map_or_else(|| format!("q{i}"), |n| n.to_string()),
                    Output::Dte => "dte".into(),
                    Output::MeshForce => "mesh_force".into(),
                    Output::Separated => "separated".into(),
                };
                format!("{}({output})", statistic.name())
            }
            Quantity::DynamicFactor => "dynamic_factor".into(),
            Quantity::ContactLoss => "contact_loss".into(),
        }
    }
}

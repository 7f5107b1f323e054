//! A QoI's value from one run's steps, streamed: [`Accumulator`] keeps a handful of numbers, never the path.

use super::{Mesh, Output, Qoi, QoiError, Quantity, Statistic};
use crate::dynamics::{integrate, integrate_backlash, BacklashSystem, DynamicsError, LinearSystem, Schedule};
use crate::uq::{ParametricSystem, SolveError};

/// The running state of one QoI over one run: feed it every step with [`Accumulator::observe`] (steps outside
/// the window are ignored), then read [`Accumulator::value`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accumulator {
    qoi: Qoi,
    steps: usize,
    sum_squares: f64,
    max: f64,
    min: f64,
    max_abs: f64,
    lost: usize,
}

impl Accumulator {
    /// A fresh accumulator for `qoi`.
    pub fn new(qoi: Qoi) -> Self {
        Accumulator {
            qoi,
            steps: 0,
            sum_squares: 0.0,
            max: f64::NEG_INFINITY,
            min: f64::INFINITY,
            max_abs: 0.0,
            lost: 0,
        }
    }

    /// The QoI being accumulated.
    pub fn qoi(&self) -> &Qoi {
        &self.qoi
    }

    /// Adds step `step` (at stiffness level `level`, dynamic component `q`); ignores steps outside the window.
    #[inline]
    pub fn observe(&mut self, step: usize, level: usize, q: &[f64], mesh: Option<&Mesh>) {
        let window = self.qoi.window;
        if step < window.first || step > window.last {
            return;
        }
        let y = match self.qoi.quantity {
            Quantity::Statistic { output, .. } => output.value(mesh, level, q),
            Quantity::DynamicFactor => {
                let mesh = mesh.expect("dynamic_factor needs a mesh");
                mesh.force(level, q) / mesh.static_force
            }
            Quantity::ContactLoss => {
                let mesh = mesh.expect("contact_loss needs a mesh");
                self.steps += 1;
                self.lost += usize::from(mesh.deflection(q) < 0.0);
                return;
            }
        };
        self.add(y);
    }

    /// Adds one value of the QoI's output directly (the caller computed it: see [`Output::value`]).
    #[inline]
    pub fn add(&mut self, y: f64) {
        self.steps += 1;
        self.sum_squares += y * y;
        self.max = self.max.max(y);
        self.min = self.min.min(y);
        self.max_abs = self.max_abs.max(y.abs());
    }

    /// Adds one step of `contact_loss` directly: whether the mesh deflection was negative.
    #[inline]
    pub fn add_contact(&mut self, lost: bool) {
        self.steps += 1;
        self.lost += usize::from(lost);
    }

    /// The QoI's value over the steps seen (0 before any step).
    pub fn value(&self) -> f64 {
        if self.steps == 0 {
            return 0.0;
        }
        match self.qoi.quantity {
            Quantity::Statistic { statistic, .. } => match statistic {
                Statistic::Rms => (self.sum_squares / self.steps as f64).sqrt(),
                Statistic::PeakToPeak => self.max - self.min,
                Statistic::Max => self.max,
                Statistic::Min => self.min,
                Statistic::MaxAbs => self.max_abs,
            },
            Quantity::DynamicFactor => self.max,
            Quantity::ContactLoss => self.lost as f64 / self.steps as f64,
        }
    }
}

/// The QoI of one deterministic trajectory: `path` holds the dynamic component of every coordinate at every
/// grid point (`schedule.points() * dof`, point-major), `mesh` the system's mesh where the QoI needs one.
pub fn evaluate(qoi: &Qoi, mesh: Option<&Mesh>, schedule: &Schedule, path: &[f64]) -> Result<f64, QoiError> {
    let points = schedule.points();
    if path.is_empty() || !path.len().is_multiple_of(points) {
        return Err(QoiError::Shape { got: path.len(), expected: points });
    }
    let dof = path.len() / points;
    qoi.window.check(schedule)?;
    if qoi.quantity.needs_mesh() && mesh.is_none() {
        return Err(QoiError::NoMesh(qoi.label(&[])));
    }
    if let Quantity::Statistic { output: Output::Coordinate(i), .. } = qoi.quantity {
        if i >= dof {
            return Err(QoiError::Coordinate(i));
        }
    }
    if let Some(m) = mesh {
        if m.line.len() != dof {
            return Err(QoiError::Shape { got: m.line.len(), expected: dof });
        }
    }
    let mut acc = Accumulator::new(*qoi);
    for j in qoi.window.first..=qoi.window.last {
        acc.observe(j, schedule.level(j), &path[j * dof..(j + 1) * dof], mesh);
    }
    Ok(acc.value())
}

/// One output's series along a recorded trajectory (`path` as in [`evaluate`]): a coordinate, `dte`,
/// `mesh_force` or `separated` at every grid point.
pub fn series(output: Output, mesh: Option<&Mesh>, schedule: &Schedule, path: &[f64]) -> Result<Vec<f64>, QoiError> {
    let points = schedule.points();
    if path.is_empty() || !path.len().is_multiple_of(points) {
        return Err(QoiError::Shape { got: path.len(), expected: points });
    }
    let dof = path.len() / points;
    match output {
        Output::Coordinate(i) if i >= dof => return Err(QoiError::Coordinate(i)),
        _ if output.needs_mesh() && mesh.is_none() => {
            return Err(QoiError::NoMesh(format!("{output:?}")));
        }
        _ => {}
    }
    Ok((0..points).map(|j| output.value(mesh, schedule.level(j), &path[j * dof..(j + 1) * dof])).collect())
}

/// The QoIs of one deterministic run of `system` at input `values` (in the inputs' own units): builds the
/// system and its mesh, integrates it with the reference integrator, and evaluates each QoI in order.
pub fn evaluate_at(
    system: &dyn ParametricSystem,
    values: &[f64],
    schedule: &Schedule,
    qois: &[Qoi],
) -> Result<Vec<f64>, SolveError> {
    let linear = system.system_at(values).map_err(|reason| SolveError::Model { at: format!("{values:?}"), reason })?;
    let mesh = system.mesh(values, &linear);
    let flat = integrate_meshed(&linear, mesh.as_ref(), schedule).map_err(SolveError::Dynamics)?;
    qois.iter()
        .map(|qoi| evaluate(qoi, mesh.as_ref(), schedule, &flat).map_err(|e| SolveError::Invalid(e.to_string())))
        .collect()
}

/// The whole path of `system` (the dynamic component, point-major) with its mesh's contact model: the
/// reference integrator for the linear mesh, the backlash one where `mesh` has backlash.
pub fn integrate_meshed(
    system: &LinearSystem,
    mesh: Option<&Mesh>,
    schedule: &Schedule,
) -> Result<Vec<f64>, DynamicsError> {
    let path = match mesh.and_then(|m| m.backlash.map(|b| (m, b))) {
        None => integrate(system, schedule)?,
        Some((m, b)) => {
            let line = nalgebra::DVector::from_vec(m.line.clone());
            let backlash = BacklashSystem::from_linear(system.clone(), line, m.stiffness.clone(), b)?;
            integrate_backlash(&backlash, schedule)?.displacement
        }
    };
    Ok(path.iter().flat_map(|q| q.iter().copied()).collect())
}

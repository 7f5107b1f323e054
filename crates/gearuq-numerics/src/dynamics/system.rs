use nalgebra::{DMatrix, DVector};

use super::DynamicsError;

/// A deterministic linear second-order system with switching stiffness.
///
/// The integrated unknown is the dynamic component `q = Q - reference`, which obeys
/// `M q'' + C q' + K_l q = F - K_l reference` while level `l` is active.
#[derive(Debug, Clone)]
pub struct LinearSystem {
    /// Mass matrix M.
    pub mass: DMatrix<f64>,
    /// Damping matrix C.
    pub damping: DMatrix<f64>,
    /// Stiffness matrix of each level.
    pub stiffness: Vec<DMatrix<f64>>,
    /// External load F.
    pub load: DVector<f64>,
    /// The reference state subtracted from the output (the static deflection Qs for the gear).
    pub reference: DVector<f64>,
    /// q(0).
    pub initial_displacement: DVector<f64>,
    /// q'(0).
    pub initial_velocity: DVector<f64>,
}

impl LinearSystem {
    /// Number of degrees of freedom.
    pub fn dof(&self) -> usize {
        self.mass.nrows()
    }

    /// The load that drives the dynamic component at level `l`: `F - K_l reference`.
    pub fn dynamic_load(&self, level: usize) -> DVector<f64> {
        &self.load - &self.stiffness[level] * &self.reference
    }

    /// The size against which divergence is judged over a run of length `duration`: the largest entry of the
    /// reference, of the initial displacement, or of what the initial velocity covers in that time; for a
    /// system forced from rest with no reference, the free-mass response `|M^-1 g| duration^2 / 2` to its loads.
    pub fn scale(&self, duration: f64) -> f64 {
        let inf = |v: &DVector<f64>| v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let own = inf(&self.reference).max(inf(&self.initial_displacement)).max(inf(&self.initial_velocity) * duration);
        if own > 0.0 {
            return own;
        }
        let forced = match self.mass.clone().lu().try_inverse() {
            Some(inverse) => (0..self.stiffness.len())
                .map(|l| inf(&(&inverse * self.dynamic_load(l))) * duration * duration / 2.0)
                .fold(0.0, f64::max),
            None => 0.0,
        };
        forced.max(f64::MIN_POSITIVE)
    }

    /// Checks that every matrix and vector has the system's size.
    pub fn check(&self) -> Result<(), DynamicsError> {
        let n = self.dof();
        let square = |m: &DMatrix<f64>| m.nrows() == n && m.ncols() == n;
        if !square(&self.mass) || !square(&self.damping) || !self.stiffness.iter().all(square) {
            return Err(DynamicsError::Shape(format!("every matrix must be {n}x{n}")));
        }
        if self.stiffness.is_empty() {
            return Err(DynamicsError::Shape("at least one stiffness level is needed".into()));
        }
        for v in [&self.load, &self.reference, &self.initial_displacement, &self.initial_velocity] {
            if v.len() != n {
                return Err(DynamicsError::Shape(format!("every vector must have {n} entries")));
            }
        }
        Ok(())
    }
}

/// The time grid and which stiffness level is active at each step.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Time step.
    pub dt: f64,
    /// Number of steps; the grid has `steps + 1` points `t_j = j dt`.
    pub steps: usize,
    /// Level active at step j is `pattern[j % pattern.len()]`.
    pub pattern: Vec<u8>,
}

impl Schedule {
    /// A schedule that never switches.
    pub fn constant(dt: f64, steps: usize) -> Self {
        Schedule { dt, steps, pattern: vec![0] }
    }

    /// The level active at step `j`.
    #[inline]
    pub fn level(&self, j: usize) -> usize {
        self.pattern[j % self.pattern.len()] as usize
    }

    /// Number of levels the pattern uses (its largest index plus one).
    pub fn levels(&self) -> usize {
        self.pattern.iter().copied().max().map_or(1, |m| m as usize + 1)
    }

    /// The time of every grid point.
    pub fn times(&self) -> Vec<f64> {
        (0..=self.steps).map(|j| j as f64 * self.dt).collect()
    }

    /// Number of grid points.
    pub fn points(&self) -> usize {
        self.steps + 1
    }

    /// That `system` has every stiffness level this schedule steps through (the first check of each
    /// integrator); the system's number of levels.
    pub(crate) fn check_levels(&self, system: &LinearSystem) -> Result<usize, DynamicsError> {
        let levels = system.stiffness.len();
        if self.levels() > levels {
            return Err(DynamicsError::Shape(format!(
                "the schedule uses {} levels, the system has {levels}",
                self.levels()
            )));
        }
        Ok(levels)
    }

    /// The |u| past which a run of `system` over this schedule counts as diverged
    /// ([`super::DIVERGENCE_FACTOR`] times the system's scale over the run).
    pub(crate) fn divergence_bound(&self, system: &LinearSystem) -> f64 {
        super::DIVERGENCE_FACTOR * system.scale(self.steps as f64 * self.dt)
    }
}

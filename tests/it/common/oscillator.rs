//! The one-degree oscillator whose response has closed forms: the fixture the solvers are checked against.

use gearuq::dynamics::LinearSystem;
use gearuq::uq::{ParametricSystem, Smoothness};
use nalgebra::{DMatrix, DVector};

/// `q'' + w^2 q = 0`, `q(0) = 1`, `q'(0) = 0`, with the frequency `w` the product of the `inputs` uncertain inputs.
pub struct Oscillator {
    /// How many inputs multiply into the frequency.
    pub inputs: usize,
}

impl ParametricSystem for Oscillator {
    fn dimension(&self) -> usize {
        self.inputs
    }
    fn dof(&self) -> usize {
        1
    }
    fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String> {
        let w: f64 = values.iter().product();
        Ok(LinearSystem {
            mass: DMatrix::from_element(1, 1, 1.0),
            damping: DMatrix::zeros(1, 1),
            stiffness: vec![DMatrix::from_element(1, 1, w * w)],
            load: DVector::zeros(1),
            reference: DVector::zeros(1),
            initial_displacement: DVector::from_element(1, 1.0),
            initial_velocity: DVector::zeros(1),
        })
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        Smoothness { matrices: Some(2), reference: Some(0) }
    }
    fn input_name(&self, i: usize) -> String {
        format!("w{i}")
    }
}

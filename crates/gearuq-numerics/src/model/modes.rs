//! The gear's natural frequencies: where the mesh frequency (or a harmonic of it) excites a resonance.

use nalgebra::DMatrix;

use super::gear::{geometry, structural_stiffness};
use super::{Parameter, ParameterSet};
use crate::uq::sweep;

/// The natural frequencies (Hz, ascending) of the gear's mean stiffness `Ks + kc L L^T` against M, for one
/// parameter set; the first is the rigid torsional mode, 0.
pub fn natural_frequencies(p: &ParameterSet) -> Result<Vec<f64>, String> {
    let g = geometry(p);
    let k_bar =
        structural_stiffness(p) + g.line_of_action * g.line_of_action.transpose() * p.get(Parameter::MeshStiffnessMean);
    let mass = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(g.mass.as_slice()));
    sweep::natural_frequencies(&mass, &DMatrix::from_column_slice(8, 8, k_bar.as_slice()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_presets_frequencies_are_those_of_the_model_page() {
        let f = natural_frequencies(&ParameterSet::guerine2015()).unwrap();
        let expected = [0.0, 166.8, 226.5, 254.0, 283.1, 420.9, 644.3, 2724.7];
        for (got, want) in f.iter().zip(expected) {
            assert!((got - want).abs() < 0.05, "{f:?}");
        }
        // The mesh mode meets the mesh frequency near 4,090 rpm (40 teeth).
        let rpm = sweep::crossings(&f, 40.0, 1).last().unwrap().rpm;
        assert!((rpm - 4087.0).abs() < 1.0, "{rpm}");
    }

    #[test]
    fn a_stiffer_mesh_raises_the_mesh_mode() {
        let mut p = ParameterSet::guerine2015();
        p.set(Parameter::MeshStiffnessMean, 4e8);
        let stiff = natural_frequencies(&p).unwrap();
        let nominal = natural_frequencies(&ParameterSet::guerine2015()).unwrap();
        assert!(stiff[7] > 1.3 * nominal[7], "{stiff:?} {nominal:?}");
    }
}

//! Correlated inputs through a Gaussian copula: independent Gaussian germs xi, normal scores `z = C xi` with
//! `C C^T = R` (Cholesky), parameter `i = F_i^-1(Phi(z_i))`.
//!
//! The copula is itself a [`ParametricSystem`] over the independent germs, wrapping the system over the
//! parameters, so every solver runs on it unchanged: its inputs are standard normals (Hermite), whatever the
//! marginals.

use nalgebra::DMatrix;

use super::{Distribution, ParametricSystem, Smoothness};
use crate::dynamics::LinearSystem;

/// Why a matrix is not a correlation matrix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CorrelationError {
    /// Not `d x d` for d parameters.
    #[error("must be {expected} x {expected} (one row and column per uncertain parameter), not {rows} x {columns}")]
    Shape {
        /// The number of parameters.
        expected: usize,
        /// Rows given.
        rows: usize,
        /// Columns of the first row that has the wrong length (or of the first row).
        columns: usize,
    },
    /// A diagonal entry that is not 1.
    #[error("diagonal entry [{0}][{0}] is {1}; a correlation matrix has a unit diagonal")]
    Diagonal(usize, f64),
    /// An entry outside [-1, 1].
    #[error("entry [{0}][{1}] is {2}; correlations lie in [-1, 1]")]
    Range(usize, usize, f64),
    /// `R[i][j] != R[j][i]`.
    #[error("entry [{0}][{1}] = {2} differs from [{1}][{0}] = {3}; a correlation matrix is symmetric")]
    Asymmetric(usize, usize, f64, f64),
    /// The Cholesky factorisation meets a pivot that is not positive.
    #[error(
        "is not positive definite: the Cholesky factorisation fails at row {row} (pivot {pivot:.3e}), so no \
         joint distribution has these correlations (parameter {row} is, within round-off, determined by or \
         incompatible with the ones before it)"
    )]
    NotPositiveDefinite {
        /// The row where it fails.
        row: usize,
        /// The pivot (its square before the root), at most the tolerance.
        pivot: f64,
    },
}

/// Pivots at or below this are refused: the factor would amplify round-off by more than 1e6.
const PIVOT_TOLERANCE: f64 = 1e-12;

/// Tolerance on symmetry: entries written with fewer digits on one side still agree to this.
const SYMMETRY_TOLERANCE: f64 = 1e-12;

/// Checks `r` is a d x d correlation matrix and returns its lower-triangular Cholesky factor.
#[allow(clippy::needless_range_loop)] // (i, j) indexes r and its transpose alike
pub fn cholesky(r: &[Vec<f64>], d: usize) -> Result<DMatrix<f64>, CorrelationError> {
    if r.len() != d || r.iter().any(|row| row.len() != d) {
        let columns = r.iter().map(Vec::len).find(|&l| l != d).unwrap_or(r.first().map_or(0, Vec::len));
        return Err(CorrelationError::Shape { expected: d, rows: r.len(), columns });
    }
    for i in 0..d {
        if r[i][i] != 1.0 {
            return Err(CorrelationError::Diagonal(i, r[i][i]));
        }
        for j in 0..d {
            if !(-1.0..=1.0).contains(&r[i][j]) {
                return Err(CorrelationError::Range(i, j, r[i][j]));
            }
            if (r[i][j] - r[j][i]).abs() > SYMMETRY_TOLERANCE {
                return Err(CorrelationError::Asymmetric(i, j, r[i][j], r[j][i]));
            }
        }
    }
    let mut c = DMatrix::<f64>::zeros(d, d);
    for i in 0..d {
        for j in 0..=i {
            // The symmetric part, so a matrix asymmetric within the tolerance is read one way.
            let mut s = 0.5 * (r[i][j] + r[j][i]);
            for k in 0..j {
                s -= c[(i, k)] * c[(j, k)];
            }
            if i == j {
                if s <= PIVOT_TOLERANCE {
                    return Err(CorrelationError::NotPositiveDefinite { row: i, pivot: s });
                }
                c[(i, i)] = s.sqrt();
            } else {
                c[(i, j)] = s / c[(j, j)];
            }
        }
    }
    Ok(c)
}

/// A system over the parameters seen through a Gaussian copula: a system over independent Gaussian germs.
pub struct Copula<S> {
    /// The system over the parameters.
    pub inner: S,
    /// Each parameter's marginal distribution.
    pub marginals: Vec<Distribution>,
    /// The lower-triangular Cholesky factor of the correlation matrix.
    pub factor: DMatrix<f64>,
}

impl<S: ParametricSystem> Copula<S> {
    /// The copula of `correlation` over `inner` with the given marginals (checked by [`cholesky`]).
    pub fn new(inner: S, marginals: Vec<Distribution>, correlation: &[Vec<f64>]) -> Result<Self, CorrelationError> {
        let factor = cholesky(correlation, marginals.len())?;
        Ok(Copula { inner, marginals, factor })
    }

    /// The copula's own inputs: independent standard normal germs, one per parameter.
    pub fn germs(&self) -> Vec<Distribution> {
        vec![Distribution::Normal { mean: 0.0, std: 1.0 }; self.marginals.len()]
    }

    /// The parameter values at the independent germs `xi`.
    pub fn values(&self, xi: &[f64]) -> Vec<f64> {
        (0..self.marginals.len())
            .map(|i| {
                let z: f64 = (0..=i).map(|k| self.factor[(i, k)] * xi[k]).sum();
                self.marginals[i].from_normal_score(z)
            })
            .collect()
    }
}

impl<S: ParametricSystem> ParametricSystem for Copula<S> {
    fn dimension(&self) -> usize {
        self.marginals.len()
    }
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn system_at(&self, xi: &[f64]) -> Result<LinearSystem, String> {
        self.inner.system_at(&self.values(xi))
    }
    fn smoothness(&self, _: usize) -> Smoothness {
        // Each germ moves several parameters, through non-linear marginals: treat as smooth, not polynomial.
        Smoothness { matrices: None, reference: None }
    }
    fn input_name(&self, i: usize) -> String {
        format!("copula germ {i} (of {})", self.inner.input_name(i))
    }
    fn mesh(&self, xi: &[f64], system: &LinearSystem) -> Option<super::qoi::Mesh> {
        // The wrapped system's mesh at the parameters these germs map to (as `system` was built).
        self.inner.mesh(&self.values(xi), system)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uq::basis::Family;
    use crate::uq::quadrature::TensorRule;

    #[test]
    fn bad_matrices_are_refused_with_their_reason() {
        let e = |r: Vec<Vec<f64>>| cholesky(&r, 2).unwrap_err();
        assert!(matches!(e(vec![vec![1.0, 0.2]]), CorrelationError::Shape { expected: 2, rows: 1, .. }));
        assert_eq!(e(vec![vec![1.0, 0.2], vec![0.2, 0.9]]), CorrelationError::Diagonal(1, 0.9));
        assert_eq!(e(vec![vec![1.0, 0.2], vec![0.3, 1.0]]), CorrelationError::Asymmetric(0, 1, 0.2, 0.3));
        assert_eq!(e(vec![vec![1.0, 1.5], vec![1.5, 1.0]]), CorrelationError::Range(0, 1, 1.5));
        assert!(matches!(
            e(vec![vec![1.0, 1.0], vec![1.0, 1.0]]),
            CorrelationError::NotPositiveDefinite { row: 1, .. }
        ));
        // Three pairwise-valid correlations that no joint distribution has.
        let r = vec![vec![1.0, 0.9, -0.9], vec![0.9, 1.0, 0.9], vec![-0.9, 0.9, 1.0]];
        assert!(matches!(cholesky(&r, 3).unwrap_err(), CorrelationError::NotPositiveDefinite { row: 2, .. }));
    }

    #[test]
    fn normal_scores_have_the_correlation_and_parameters_their_marginal_means() {
        let r = vec![vec![1.0, 0.6, 0.2], vec![0.6, 1.0, -0.3], vec![0.2, -0.3, 1.0]];
        let marginals = vec![
            Distribution::Normal { mean: 1.0, std: 0.1 },
            Distribution::LogNormal { mean: 2.0, std: 0.3 },
            Distribution::Beta { alpha: 2.0, beta: 3.0, low: 0.0, high: 1.0 },
        ];
        struct Nothing;
        impl ParametricSystem for Nothing {
            fn dimension(&self) -> usize {
                3
            }
            fn dof(&self) -> usize {
                1
            }
            fn system_at(&self, _: &[f64]) -> Result<LinearSystem, String> {
                Err("unused".into())
            }
            fn smoothness(&self, _: usize) -> Smoothness {
                Smoothness { matrices: None, reference: None }
            }
            fn input_name(&self, i: usize) -> String {
                format!("p{i}")
            }
        }
        let copula = Copula::new(Nothing, marginals.clone(), &r).unwrap();
        let rule = TensorRule::gauss(&[Family::Hermite; 3], &[30, 30, 30]);
        let mut mean = [0.0; 3];
        let mut zz = [[0.0; 3]; 3];
        for (xi, w) in rule.nodes.iter().zip(&rule.weights) {
            let v = copula.values(xi);
            for i in 0..3 {
                mean[i] += w * v[i];
                let zi: f64 = (0..=i).map(|k| copula.factor[(i, k)] * xi[k]).sum();
                for (j, zij) in zz[i].iter_mut().enumerate() {
                    let zj: f64 = (0..=j).map(|k| copula.factor[(j, k)] * xi[k]).sum();
                    *zij += w * zi * zj;
                }
            }
        }
        for i in 0..3 {
            assert!((mean[i] - marginals[i].mean()).abs() < 1e-10 * marginals[i].mean().abs(), "{i}: {}", mean[i]);
            for j in 0..3 {
                assert!((zz[i][j] - r[i][j]).abs() < 1e-13, "{i} {j}: {}", zz[i][j]);
            }
        }
    }
}

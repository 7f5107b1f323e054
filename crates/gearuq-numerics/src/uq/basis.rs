//! Orthonormal polynomial families and the total-degree multi-index basis built from them.

/// A family of polynomials orthonormal under a germ's probability measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Family {
    /// Probabilists' Hermite, normalised: `psi_n = He_n / sqrt(n!)`, Gaussian germ.
    Hermite,
    /// Legendre, normalised under the uniform density 1/2 on [-1, 1]: `psi_n = sqrt(2n + 1) P_n`.
    Legendre,
    /// Jacobi `P^(a, b)`, normalised under the density proportional to `(1 - x)^a (1 + x)^b` on [-1, 1]
    /// (a beta germ: `a = beta - 1`, `b = alpha - 1`).
    Jacobi {
        /// The exponent of `(1 - x)`, greater than -1.
        a: f64,
        /// The exponent of `(1 + x)`, greater than -1.
        b: f64,
    },
    /// Generalised Laguerre `L^(a)`, normalised under the density proportional to `x^a e^-x` on `[0, inf)`
    /// (a Gamma(a + 1, 1) germ).
    Laguerre {
        /// The exponent of x, greater than -1.
        a: f64,
    },
}

impl Family {
    /// Off-diagonal of the Jacobi matrix: `x psi_n = b_{n+1} psi_{n+1} + a_n psi_n + b_n psi_{n-1}`.
    #[inline]
    pub fn b(self, n: usize) -> f64 {
        let k = n as f64;
        match self {
            Family::Hermite => k.sqrt(),
            Family::Legendre => k / (4.0 * k * k - 1.0).sqrt(),
            Family::Jacobi { a, b } => {
                let s = 2.0 * k + a + b;
                if n == 1 {
                    // The general form has the factor (k + a + b) / (s - 1), which is 0/0 when a + b = -1.
                    (4.0 * (1.0 + a) * (1.0 + b) / (s * s * (s + 1.0))).sqrt()
                } else {
                    (4.0 * k * (k + a) * (k + b) * (k + a + b) / (s * s * (s + 1.0) * (s - 1.0))).sqrt()
                }
            }
            Family::Laguerre { a } => (k * (k + a)).sqrt(),
        }
    }

    /// Diagonal of the Jacobi matrix, `a_n = E[x psi_n^2]`: zero for the symmetric Hermite and Legendre.
    #[inline]
    pub fn a(self, n: usize) -> f64 {
        let k = n as f64;
        match self {
            Family::Hermite | Family::Legendre => 0.0,
            Family::Jacobi { a, b } => {
                let s = 2.0 * k + a + b;
                if n == 0 {
                    // (b^2 - a^2) / (s (s + 2)) with the factor (b + a) / s cancelled, which is 0/0 when a + b = 0.
                    (b - a) / (a + b + 2.0)
                } else {
                    (b * b - a * a) / (s * (s + 2.0))
                }
            }
            Family::Laguerre { a } => 2.0 * k + a + 1.0,
        }
    }

    /// Whether the measure is symmetric about 0 (so its Gauss rules can be symmetrised).
    pub fn symmetric(self) -> bool {
        matches!(self, Family::Hermite | Family::Legendre)
    }

    /// `psi_0(x) .. psi_degree(x)` into `out` (length `degree + 1`).
    pub fn eval_into(self, x: f64, out: &mut [f64]) {
        let degree = out.len() - 1;
        out[0] = 1.0;
        if degree == 0 {
            return;
        }
        if self.symmetric() {
            out[1] = x / self.b(1);
            for n in 1..degree {
                out[n + 1] = (x * out[n] - self.b(n) * out[n - 1]) / self.b(n + 1);
            }
        } else {
            out[1] = (x - self.a(0)) / self.b(1);
            for n in 1..degree {
                out[n + 1] = ((x - self.a(n)) * out[n] - self.b(n) * out[n - 1]) / self.b(n + 1);
            }
        }
    }

    /// `psi_0(x) .. psi_degree(x)`.
    pub fn eval(self, x: f64, degree: usize) -> Vec<f64> {
        let mut out = vec![0.0; degree + 1];
        self.eval_into(x, &mut out);
        out
    }
}

/// The total-degree basis `{ prod_i psi_{alpha_i}(xi_i) : |alpha| <= order }`, graded (degree 0 first).
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    /// The family of each germ.
    pub families: Vec<Family>,
    /// The total order.
    pub order: usize,
    /// Multi-indices, graded by total degree; index 0 is the constant.
    pub indices: Vec<Vec<usize>>,
}

impl Basis {
    /// The total-degree basis of `order` over the given germs.
    pub fn total_degree(families: Vec<Family>, order: usize) -> Self {
        let d = families.len();
        let mut indices = Vec::new();
        for degree in 0..=order {
            let mut current = vec![0; d];
            push_with_degree(&mut indices, &mut current, 0, degree);
        }
        Basis { families, order, indices }
    }

    /// Number of basis functions: C(d + order, order).
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Whether the basis is empty (never, for a constructed basis).
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// The number of basis functions of the total-degree basis, without building it.
    pub fn size(dimension: usize, order: usize) -> u128 {
        let mut c: u128 = 1;
        for k in 1..=dimension as u128 {
            c = c * (order as u128 + k) / k;
        }
        c
    }

    /// Every basis function at the point `xi`.
    pub fn eval(&self, xi: &[f64]) -> Vec<f64> {
        let per_germ: Vec<Vec<f64>> = self.families.iter().zip(xi).map(|(f, &x)| f.eval(x, self.order)).collect();
        self.indices.iter().map(|alpha| alpha.iter().enumerate().map(|(i, &a)| per_germ[i][a]).product()).collect()
    }
}

fn push_with_degree(out: &mut Vec<Vec<usize>>, current: &mut Vec<usize>, position: usize, remaining: usize) {
    if position + 1 == current.len() {
        current[position] = remaining;
        out.push(current.clone());
        return;
    }
    if current.is_empty() {
        if remaining == 0 {
            out.push(Vec::new());
        }
        return;
    }
    for a in (0..=remaining).rev() {
        current[position] = a;
        push_with_degree(out, current, position + 1, remaining - a);
    }
    current[position] = 0;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_matches_explicit_polynomials() {
        let x: f64 = 0.7;
        let p = Family::Hermite.eval(x, 4);
        let explicit = [
            1.0,
            x,
            (x * x - 1.0) / 2f64.sqrt(),
            (x.powi(3) - 3.0 * x) / 6f64.sqrt(),
            (x.powi(4) - 6.0 * x * x + 3.0) / 24f64.sqrt(),
        ];
        for (a, b) in p.iter().zip(explicit) {
            assert!((a - b).abs() < 1e-14);
        }
    }

    #[test]
    fn legendre_matches_explicit_polynomials() {
        let x: f64 = -0.3;
        let p = Family::Legendre.eval(x, 3);
        let explicit =
            [1.0, 3f64.sqrt() * x, 5f64.sqrt() * (1.5 * x * x - 0.5), 7f64.sqrt() * (2.5 * x.powi(3) - 1.5 * x)];
        for (a, b) in p.iter().zip(explicit) {
            assert!((a - b).abs() < 1e-14);
        }
    }

    #[test]
    fn total_degree_basis_has_binomial_size_and_graded_order() {
        let b = Basis::total_degree(vec![Family::Hermite, Family::Legendre, Family::Hermite], 4);
        assert_eq!(b.len(), 35);
        assert_eq!(Basis::size(3, 4), 35);
        assert_eq!(b.indices[0], vec![0, 0, 0]);
        let degrees: Vec<usize> = b.indices.iter().map(|a| a.iter().sum()).collect();
        assert!(degrees.windows(2).all(|w| w[0] <= w[1]));
        let mut sorted = b.indices.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 35);
        assert_eq!(Basis::size(6, 12), 18564);
    }
}

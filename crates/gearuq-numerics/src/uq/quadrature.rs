//! Gauss quadrature for the germs' measures, and tensor products of it.
//!
//! Nodes come from the Golub-Welsch eigenproblem of the Jacobi matrix (nalgebra's symmetric eigensolver), then
//! are polished by Newton's method on the three-term recurrence, and the weights are taken from the
//! Christoffel function `1 / sum_k psi_k(x)^2`: accurate to round-off even for the tiny weights of Hermite's
//! outer nodes, which the eigenvector components alone would not give.
//!
//! Also the 15-point Gauss-Kronrod rule with its embedded 7-point Gauss rule, on an interval of a germ and
//! weighted by the germ's density: the per-element rule of adaptive collocation, where the difference of the
//! two nested rules estimates the quadrature error at no extra run.

use nalgebra::DMatrix;

use super::basis::Family;
use super::Distribution;

/// A one-dimensional rule: nodes and weights summing to one.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// Nodes, ascending.
    pub nodes: Vec<f64>,
    /// Weights (a probability measure: they sum to one).
    pub weights: Vec<f64>,
}

/// The n-point Gauss rule for the family's measure: exact for polynomials of degree `2n - 1`.
pub fn gauss(family: Family, n: usize) -> Rule {
    assert!(n >= 1, "a Gauss rule needs at least one node");
    let mut jacobi = DMatrix::<f64>::zeros(n, n);
    if !family.symmetric() {
        for i in 0..n {
            jacobi[(i, i)] = family.a(i);
        }
    }
    for i in 1..n {
        let b = family.b(i);
        jacobi[(i, i - 1)] = b;
        jacobi[(i - 1, i)] = b;
    }
    let mut nodes: Vec<f64> = jacobi.symmetric_eigenvalues().iter().copied().collect();
    nodes.sort_by(f64::total_cmp);
    let mut psi = vec![0.0; n + 1];
    let mut weights = Vec::with_capacity(n);
    for x in nodes.iter_mut() {
        for _ in 0..3 {
            // psi_n(x) and its derivative by the recurrence differentiated.
            let (mut p0, mut p1) = (0.0_f64, 1.0_f64);
            let (mut d0, mut d1) = (0.0_f64, 0.0_f64);
            for k in 0..n {
                let bk1 = family.b(k + 1);
                let bk = if k == 0 { 0.0 } else { family.b(k) };
                // The symmetric families keep their original expression, so their rules stay bit for bit.
                let (p2, d2) = if family.symmetric() {
                    ((*x * p1 - bk * p0) / bk1, (p1 + *x * d1 - bk * d0) / bk1)
                } else {
                    let xa = *x - family.a(k);
                    ((xa * p1 - bk * p0) / bk1, (p1 + xa * d1 - bk * d0) / bk1)
                };
                p0 = p1;
                p1 = p2;
                d0 = d1;
                d1 = d2;
            }
            if d1 != 0.0 {
                let step = p1 / d1;
                *x -= step;
                if step.abs() <= 1e-16 * x.abs().max(1.0) {
                    break;
                }
            }
        }
        family.eval_into(*x, &mut psi[..n]);
        weights.push(1.0 / psi[..n].iter().map(|p| p * p).sum::<f64>());
    }
    if family.symmetric() {
        // Both measures are symmetric: symmetrise to remove round-off asymmetry.
        for i in 0..n / 2 {
            let j = n - 1 - i;
            let x = 0.5 * (nodes[j] - nodes[i]);
            let w = 0.5 * (weights[i] + weights[j]);
            nodes[i] = -x;
            nodes[j] = x;
            weights[i] = w;
            weights[j] = w;
        }
        if n % 2 == 1 {
            nodes[n / 2] = 0.0;
        }
    }
    let total: f64 = weights.iter().sum();
    for w in weights.iter_mut() {
        *w /= total;
    }
    Rule { nodes, weights }
}

/// A tensor-product rule over several germs.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorRule {
    /// Every node, `dimension` coordinates each.
    pub nodes: Vec<Vec<f64>>,
    /// Product weights, summing to one.
    pub weights: Vec<f64>,
}

impl TensorRule {
    /// The tensor product of `rules` (the last germ varies fastest).
    pub fn new(rules: &[Rule]) -> Self {
        let mut nodes = vec![Vec::new()];
        let mut weights = vec![1.0];
        for rule in rules {
            let mut n2 = Vec::with_capacity(nodes.len() * rule.nodes.len());
            let mut w2 = Vec::with_capacity(nodes.len() * rule.nodes.len());
            for (node, w) in nodes.iter().zip(&weights) {
                for (x, wx) in rule.nodes.iter().zip(&rule.weights) {
                    let mut p = node.clone();
                    p.push(*x);
                    n2.push(p);
                    w2.push(w * wx);
                }
            }
            nodes = n2;
            weights = w2;
        }
        TensorRule { nodes, weights }
    }

    /// Gauss rules of the given sizes for the given families, tensorised.
    pub fn gauss(families: &[Family], sizes: &[usize]) -> Self {
        let rules: Vec<Rule> = families.iter().zip(sizes).map(|(&f, &n)| gauss(f, n)).collect();
        TensorRule::new(&rules)
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Whether there are no nodes.
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }
}

/// Nodes of the Gauss-Kronrod rule.
pub(crate) const KRONROD_NODES: usize = 15;

/// Kronrod 15-point abscissae on [-1, 1], non-negative half, descending (QUADPACK's qk15).
const XGK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
/// Kronrod 15-point weights for [`XGK`].
const WGK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_2,
    0.140_653_259_715_525_9,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_8,
];
/// Gauss 7-point weights of the odd-indexed entries of [`XGK`] (1, 3, 5, 7).
const WG: [f64; 4] =
    [0.129_484_966_168_869_7, 0.279_705_391_489_276_7, 0.381_830_050_505_118_9, 0.417_959_183_673_469_4];

/// The 15 Kronrod nodes on [-1, 1], ascending, with Kronrod and Gauss weights (0 off the Gauss nodes).
fn kronrod_rule() -> [(f64, f64, f64); KRONROD_NODES] {
    let mut out = [(0.0, 0.0, 0.0); KRONROD_NODES];
    for i in 0..8 {
        let g = if i % 2 == 1 { WG[i / 2] } else { 0.0 };
        out[i] = (-XGK[i], WGK[i], g);
        out[KRONROD_NODES - 1 - i] = (XGK[i], WGK[i], g);
    }
    out
}

/// The Gauss-Kronrod rule on the germ interval `[a, b]` for the germ's conditional measure: nodes, normalised
/// Kronrod weights, normalised Gauss weights (0 off the Gauss nodes).
pub(crate) fn kronrod_interval(d: &Distribution, a: f64, b: f64) -> Vec<(f64, f64, f64)> {
    let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
    let mut rule: Vec<(f64, f64, f64)> = kronrod_rule()
        .iter()
        .map(|&(x, wk, wg)| {
            let xi = c + h * x;
            let rho = d.germ_density(xi);
            (xi, wk * rho, wg * rho)
        })
        .collect();
    let (sk, sg): (f64, f64) = rule.iter().fold((0.0, 0.0), |(a, b), r| (a + r.1, b + r.2));
    for r in rule.iter_mut() {
        r.1 /= sk;
        r.2 /= sg;
    }
    rule
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_hermite_integrates_gaussian_moments_exactly() {
        // E[xi^(2k)] = (2k - 1)!! for a standard Gaussian.
        let rule = gauss(Family::Hermite, 10);
        let mut double_factorial = 1.0;
        for k in 0..10 {
            if k > 0 {
                double_factorial *= (2 * k - 1) as f64;
            }
            let m: f64 = rule.nodes.iter().zip(&rule.weights).map(|(x, w)| w * x.powi(2 * k)).sum();
            assert!((m - double_factorial).abs() <= 1e-12 * double_factorial, "k={k}: {m} vs {double_factorial}");
        }
    }

    #[test]
    fn gauss_legendre_integrates_uniform_moments_exactly() {
        let rule = gauss(Family::Legendre, 6);
        for k in 0..12 {
            let m: f64 = rule.nodes.iter().zip(&rule.weights).map(|(x, w)| w * x.powi(k)).sum();
            let exact = if k % 2 == 0 { 1.0 / (k as f64 + 1.0) } else { 0.0 };
            assert!((m - exact).abs() < 1e-15, "k={k}");
        }
    }

    #[test]
    fn basis_is_orthonormal_under_its_rule() {
        for family in [Family::Hermite, Family::Legendre] {
            let rule = gauss(family, 40);
            for m in 0..30 {
                for n in 0..30 {
                    let g: f64 = rule
                        .nodes
                        .iter()
                        .zip(&rule.weights)
                        .map(|(&x, w)| {
                            let p = family.eval(x, 30);
                            w * p[m] * p[n]
                        })
                        .sum();
                    let exact = if m == n { 1.0 } else { 0.0 };
                    assert!((g - exact).abs() < 1e-12, "{family:?} {m} {n}: {g}");
                }
            }
        }
    }

    #[test]
    fn known_hermite_nodes() {
        let rule = gauss(Family::Hermite, 3);
        assert!((rule.nodes[2] - 3f64.sqrt()).abs() < 1e-15);
        assert!((rule.weights[1] - 2.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn kronrod_rule_contains_gauss_and_is_exact_to_degree_22() {
        let rule = kronrod_rule();
        let g7 = gauss(Family::Legendre, 7);
        let gauss_nodes: Vec<(f64, f64)> = rule.iter().filter(|r| r.2 > 0.0).map(|r| (r.0, r.2)).collect();
        assert_eq!(gauss_nodes.len(), 7);
        for ((x, w), (y, v)) in gauss_nodes.iter().zip(g7.nodes.iter().zip(&g7.weights)) {
            assert!((x - y).abs() < 1e-15 && (w / 2.0 - v).abs() < 1e-15, "{x} {y} {w} {v}");
        }
        for k in 0..=22 {
            let m: f64 = rule.iter().map(|r| r.1 * r.0.powi(k)).sum();
            let exact = if k % 2 == 0 { 2.0 / (k as f64 + 1.0) } else { 0.0 };
            assert!((m - exact).abs() < 1e-14, "degree {k}: {m} vs {exact}");
        }
    }
}

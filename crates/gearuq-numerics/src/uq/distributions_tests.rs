//! Every distribution's mean and variance, by quadrature over its own germ, against the closed forms; the
//! Jacobi and Laguerre germs' moments and the orthonormality of their polynomials.

use super::*;
use crate::uq::quadrature::{gauss, Rule};

/// `E[g(x)]` and the variance of x, by the germ's Gauss rule (composite over `cuts` of a uniform germ).
fn germ_moments(d: &Distribution, nodes: usize, cuts: &[f64]) -> (f64, f64) {
    let mut points = Vec::new();
    if cuts.len() == 3 {
        // Pieces [c0, c1] and [c1, c2] with a square-root end at c0 and c2: xi = end +- length s^2 makes the
        // integrand smooth in s.
        let base = gauss(Family::Legendre, nodes);
        for (end, length) in [(cuts[0], cuts[1] - cuts[0]), (cuts[2], cuts[1] - cuts[2])] {
            for (s, w) in base.nodes.iter().zip(&base.weights) {
                let s = 0.5 * (s + 1.0);
                points.push((end + length * s * s, 0.5 * w * (2.0 * length.abs() * s)));
            }
        }
    } else if cuts.is_empty() {
        let Rule { nodes: x, weights: w } = gauss(d.family(), nodes);
        points.extend(x.into_iter().zip(w));
    } else {
        let base = gauss(Family::Legendre, nodes);
        for c in cuts.windows(2) {
            let (mid, half) = (0.5 * (c[0] + c[1]), 0.5 * (c[1] - c[0]));
            for (x, w) in base.nodes.iter().zip(&base.weights) {
                points.push((mid + half * x, w * half));
            }
        }
    }
    let mean: f64 = points.iter().map(|(x, w)| w * d.from_germ(*x)).sum();
    let var: f64 = points.iter().map(|(x, w)| w * (d.from_germ(*x) - mean).powi(2)).sum();
    (mean, var)
}

fn assert_close(what: &str, got: f64, want: f64, tol: f64) {
    assert!((got - want).abs() <= tol * want.abs().max(1e-300), "{what}: {got} vs {want}");
}

#[test]
fn every_distribution_has_its_closed_form_mean_and_variance_over_its_germ() {
    let cases: Vec<(Distribution, usize, Vec<f64>)> = vec![
        (Distribution::Normal { mean: 1.0, std: 0.1 }, 4, vec![]),
        (Distribution::Uniform { low: 0.9, high: 1.3 }, 4, vec![]),
        (Distribution::LogNormal { mean: 2e8, std: 3e7 }, 40, vec![]),
        (Distribution::TruncatedNormal { mean: 1.0, std: 0.2, low: 0.8, high: 1.5 }, 60, vec![]),
        (Distribution::TruncatedNormal { mean: 0.0, std: 1.0, low: 3.0, high: 4.0 }, 60, vec![]),
        (Distribution::Beta { alpha: 2.0, beta: 5.0, low: 0.9, high: 1.1 }, 6, vec![]),
        (Distribution::Beta { alpha: 0.5, beta: 0.7, low: 1.0, high: 3.0 }, 6, vec![]),
        (Distribution::Gamma { shape: 3.5, scale: 2e7, low: 1e8 }, 6, vec![]),
        (Distribution::Gamma { shape: 0.6, scale: 1.0, low: 0.0 }, 6, vec![]),
        // The triangular's quantile has a square-root kink at the mode: split the germ there.
        (Distribution::Triangular { low: 0.9, mode: 1.0, high: 1.2 }, 30, vec![-1.0, -1.0 + 2.0 / 3.0, 1.0]),
    ];
    for (d, nodes, cuts) in cases {
        let (mean, var) = germ_moments(&d, nodes, &cuts);
        assert_close(&format!("{d:?} mean"), mean, d.mean(), 1e-10);
        assert_close(&format!("{d:?} variance"), var, d.variance(), 1e-10);
    }
    let ln = Distribution::LogNormal { mean: 2e8, std: 3e7 };
    assert_eq!(ln.variance(), 9e14);
}

#[test]
fn every_quantile_inverts_its_cdf_and_the_normal_score_is_monotone() {
    let ds = [
        Distribution::LogNormal { mean: 1.0, std: 0.3 },
        Distribution::TruncatedNormal { mean: 1.0, std: 0.2, low: 0.8, high: 1.5 },
        Distribution::Beta { alpha: 2.0, beta: 5.0, low: 0.9, high: 1.1 },
        Distribution::Gamma { shape: 3.5, scale: 2.0, low: 1.0 },
        Distribution::Triangular { low: 0.9, mode: 1.0, high: 1.2 },
        Distribution::Uniform { low: 0.9, high: 1.3 },
    ];
    for d in ds {
        let mut last = f64::NEG_INFINITY;
        for z in [-6.0, -2.0, -0.3, 0.0, 0.7, 2.5, 6.0] {
            let x = d.from_normal_score(z);
            assert!(x > last, "{d:?} at {z}");
            last = x;
            let p = normal_cdf(z);
            assert!((d.cdf(x) - p).abs() < 1e-12, "{d:?} at {z}: {} vs {p}", d.cdf(x));
        }
    }
}

#[test]
fn jacobi_and_laguerre_rules_integrate_beta_and_gamma_moments_exactly() {
    for (alpha, beta) in [(2.0, 5.0), (0.5, 0.7), (1.0, 1.0), (3.0, 0.5)] {
        let d = Distribution::Beta { alpha, beta, low: -1.0, high: 1.0 };
        let rule = gauss(d.family(), 10);
        let mut exact = 1.0;
        for k in 0..19 {
            // E[B^k] = prod_{j<k} (alpha + j) / (alpha + beta + j), B = (xi + 1) / 2.
            let m: f64 = rule.nodes.iter().zip(&rule.weights).map(|(x, w)| w * (0.5 * (x + 1.0)).powi(k)).sum();
            assert_close(&format!("beta({alpha}, {beta}) moment {k}"), m, exact, 1e-12);
            exact *= (alpha + k as f64) / (alpha + beta + k as f64);
        }
        let mean: f64 = rule.nodes.iter().zip(&rule.weights).map(|(x, w)| w * x).sum();
        assert!((mean - d.germ_mean()).abs() < 1e-14);
    }
    for shape in [0.6, 1.0, 3.5] {
        let d = Distribution::Gamma { shape, scale: 1.0, low: 0.0 };
        let rule = gauss(d.family(), 10);
        let mut exact = 1.0;
        for k in 0..19 {
            let m: f64 = rule.nodes.iter().zip(&rule.weights).map(|(x, w)| w * x.powi(k)).sum();
            assert_close(&format!("gamma({shape}) moment {k}"), m, exact, 1e-11);
            exact *= shape + k as f64;
        }
    }
}

#[test]
fn jacobi_and_laguerre_polynomials_are_orthonormal() {
    for family in [
        Family::Jacobi { a: 4.0, b: 1.0 },
        Family::Jacobi { a: -0.5, b: -0.3 },
        Family::Jacobi { a: -0.5, b: -0.5 },
        Family::Laguerre { a: 2.5 },
        Family::Laguerre { a: -0.4 },
    ] {
        let rule = gauss(family, 30);
        for m in 0..20 {
            for n in 0..20 {
                let g: f64 = rule
                    .nodes
                    .iter()
                    .zip(&rule.weights)
                    .map(|(&x, w)| w * family.eval(x, 20)[m] * family.eval(x, 20)[n])
                    .sum();
                let exact = if m == n { 1.0 } else { 0.0 };
                assert!((g - exact).abs() < 1e-10, "{family:?} {m} {n}: {g}");
            }
        }
    }
}

#[test]
fn jacobi_and_laguerre_germ_probabilities_add_up_and_match_their_rules() {
    let beta = Distribution::Beta { alpha: 2.0, beta: 3.0, low: 0.0, high: 1.0 };
    let cuts = [-1.0, -0.4, 0.1, 0.9, 1.0];
    let total: f64 = cuts.windows(2).map(|w| beta.germ_probability(w[0], w[1])).sum();
    assert!((total - 1.0).abs() < 1e-15);
    // Germ density (1 - x)^2 (1 + x) / (4/3): P(xi < 0) = int_{-1}^0 = (11/12) / (4/3) = 11/16.
    assert!((beta.germ_probability(-1.0, 0.0) - 11.0 / 16.0).abs() < 1e-15);
    let gamma = Distribution::Gamma { shape: 2.0, scale: 1.0, low: 0.0 };
    let cuts = [0.0, 0.5, 2.0, 3.0, 10.0, 80.0];
    let total: f64 = cuts.windows(2).map(|w| gamma.germ_probability(w[0], w[1])).sum();
    assert!((total - 1.0).abs() < 1e-15);
    assert!((gamma.germ_probability(3.0, f64::INFINITY) - 4.0 * (-3.0_f64).exp()).abs() < 1e-16);
    assert_eq!(gamma.germ_mean(), 2.0);
    assert_eq!(gamma.germ_support(), (0.0, f64::INFINITY));
}

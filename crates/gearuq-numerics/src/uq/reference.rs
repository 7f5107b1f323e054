//! Reference solutions for measurements: composite Gauss-Legendre in one germ, through the collocation code
//! path (batch stepper and mergeable moments), independent of the adaptive solver's bookkeeping. The accuracy
//! tables of the docs and the adaptive solver's tests measure against these.
use super::basis::Family;
use super::quadrature::{gauss, TensorRule};
use super::{Distribution, Problem, Series};

/// The composite rule on `[-half, half]` (normal) or `[-1, 1]` (uniform): `elements` equal elements of
/// `nodes` Gauss-Legendre nodes each, weighted by the exact density (weights sum to the covered mass).
pub fn composite(d: &Distribution, half: f64, elements: usize, nodes: usize) -> TensorRule {
    let gl = gauss(Family::Legendre, nodes);
    let (a, b) = match d.family() {
        Family::Hermite => (-half, half),
        _ => (-1.0, 1.0),
    };
    let h = (b - a) / elements as f64;
    let mut rule = TensorRule { nodes: Vec::new(), weights: Vec::new() };
    for e in 0..elements {
        let c = a + h * (e as f64 + 0.5);
        for (x, w) in gl.nodes.iter().zip(&gl.weights) {
            let xi = c + 0.5 * h * x;
            let density = match d.family() {
                Family::Hermite => (-0.5 * xi * xi).exp() / (2.0 * std::f64::consts::PI).sqrt(),
                Family::Legendre => 0.5,
                _ => unimplemented!("the composite reference covers the Gaussian and uniform germs"),
            };
            rule.nodes.push(vec![xi]);
            rule.weights.push(w * h * density);
        }
    }
    rule
}

/// Mean and std series by the composite rule.
pub fn statistics(problem: &Problem, rule: &TensorRule) -> Vec<Series> {
    super::collocation::rule_statistics(problem, rule, &super::Unattended, (0.0, 1.0)).unwrap().0
}

//! The estimators on functions with closed-form indices: the Ishigami function, an additive model, one germ.

use super::*;
use crate::uq::basis::{Basis, Family};
use crate::uq::quadrature::{gauss, TensorRule};

const A: f64 = 7.0;
const B: f64 = 0.1;

/// Ishigami on germs in [-1, 1]^3 (x = pi xi).
fn ishigami(xi: &[f64]) -> f64 {
    let pi = std::f64::consts::PI;
    let (x1, x2, x3) = (pi * xi[0], pi * xi[1], pi * xi[2]);
    x1.sin() + A * x2.sin().powi(2) + B * x3.powi(4) * x1.sin()
}

/// Its closed-form first-order and total indices.
fn ishigami_indices() -> ([f64; 3], [f64; 3]) {
    let pi4 = std::f64::consts::PI.powi(4);
    let v1 = 0.5 * (1.0 + B * pi4 / 5.0).powi(2);
    let v2 = A * A / 8.0;
    let v13 = B * B * pi4 * pi4 * (1.0 / 18.0 - 1.0 / 50.0);
    let v = v1 + v2 + v13;
    ([v1 / v, v2 / v, 0.0], [(v1 + v13) / v, v2 / v, v13 / v])
}

fn legendre(n: usize) -> Rule {
    gauss(Family::Legendre, n)
}

#[test]
fn ishigami_by_conditional_quadrature_matches_its_closed_form() {
    let (s, st) = ishigami_indices();
    let rules = vec![legendre(40), legendre(40), legendre(40)];
    let out = tensor(&rules, Layout::series(1, 1), |xi| Ok::<_, ()>(vec![ishigami(xi)])).unwrap();
    for i in 0..3 {
        assert!((out[0].first_order[i] - s[i]).abs() < 1e-6, "S{i}: {} vs {}", out[0].first_order[i], s[i]);
        assert!((out[0].total[i] - st[i]).abs() < 1e-6, "ST{i}: {} vs {}", out[0].total[i], st[i]);
    }
}

#[test]
fn ishigami_from_chaos_modes_matches_its_closed_form() {
    let (s, st) = ishigami_indices();
    let basis = Basis::total_degree(vec![Family::Legendre; 3], 20);
    let rule = TensorRule::gauss(&[Family::Legendre; 3], &[26, 26, 26]);
    let mut modes = vec![0.0; basis.len()];
    for (xi, w) in rule.nodes.iter().zip(&rule.weights) {
        let y = ishigami(xi);
        for (m, p) in modes.iter_mut().zip(basis.eval(xi)) {
            *m += w * y * p;
        }
    }
    let mut sums = ModeSums::new(3);
    for (alpha, &c) in basis.indices.iter().zip(&modes).skip(1) {
        sums.add(alpha, c);
    }
    let out = sums.finish();
    for i in 0..3 {
        assert!((out.first_order[i] - s[i]).abs() < 1e-6, "S{i}: {} vs {}", out.first_order[i], s[i]);
        assert!((out.total[i] - st[i]).abs() < 1e-6, "ST{i}: {} vs {}", out.total[i], st[i]);
    }
}

#[test]
fn ishigami_by_pick_freeze_holds_the_closed_form_in_its_intervals() {
    use rand::{Rng, SeedableRng};
    let (s, st) = ishigami_indices();
    let draw = |k: u64| -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        rng.set_stream(k);
        (0..3).map(|_| rng.random_range(-1.0..=1.0)).collect()
    };
    let out = pick_freeze(3, 40_000, Layout::series(1, 1), &[0.0], draw, |xi| Ok::<_, ()>(vec![ishigami(xi)])).unwrap();
    let idx = &out.indices[0];
    let (fc, tc) = (idx.first_order_ci95.as_ref().unwrap(), idx.total_ci95.as_ref().unwrap());
    for i in 0..3 {
        assert!(fc[i][0] <= s[i] && s[i] <= fc[i][1], "S{i} = {} not in {:?} ({})", s[i], fc[i], idx.first_order[i]);
        assert!(tc[i][0] <= st[i] && st[i] <= tc[i][1], "ST{i} = {} not in {:?} ({})", st[i], tc[i], idx.total[i]);
        assert!(fc[i][1] - fc[i][0] < 0.05 && tc[i][1] - tc[i][0] < 0.05, "{fc:?} {tc:?}");
    }
    assert_eq!(out.moments.count, 80_000);
}

#[test]
fn an_additive_model_has_equal_first_and_total_indices_summing_to_one() {
    // Y_j = g1(x1) + g2(x2) at two grid points, two outputs.
    let f = |xi: &[f64]| -> Result<Vec<f64>, ()> {
        let (a, b) = ((2.0 * xi[0]).sin() + xi[0].powi(3), (xi[1] * 1.5).exp());
        Ok(vec![a + b, a - 2.0 * b, 3.0 * a, b])
    };
    let rules = vec![gauss(Family::Hermite, 30), legendre(20)];
    let out = tensor(&rules, Layout::series(2, 2), f).unwrap();
    for idx in &out {
        for i in 0..2 {
            assert!((idx.first_order[i] - idx.total[i]).abs() < 1e-12, "{idx:?}");
        }
        assert!((idx.first_order.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{idx:?}");
    }
    // The modes of an additive model involve one germ each.
    let mut sums = ModeSums::new(2);
    for (alpha, c) in [(vec![1, 0], 0.3), (vec![0, 2], -0.7), (vec![3, 0], 0.1)] {
        sums.add(&alpha, c);
    }
    let idx = sums.finish();
    assert_eq!(idx.first_order, idx.total);
    assert!((idx.first_order.iter().sum::<f64>() - 1.0).abs() < 1e-15);
}

#[test]
fn one_germ_has_unit_indices_and_a_constant_output_zero() {
    let rules = vec![gauss(Family::Hermite, 12)];
    let out = tensor(&rules, Layout::series(1, 2), |xi| Ok::<_, ()>(vec![xi[0].sin(), 4.0])).unwrap();
    assert!((out[0].first_order[0] - 1.0).abs() < 1e-14 && (out[0].total[0] - 1.0).abs() < 1e-14, "{:?}", out[0]);
    assert_eq!(out[1].first_order, vec![0.0]);
    assert_eq!(out[1].total, vec![0.0]);
    let mut sums = ModeSums::new(1);
    sums.add(&[2], 0.4);
    assert_eq!(sums.finish().first_order, vec![1.0]);
    assert_eq!(sums.finish().total, vec![1.0]);
}

#[test]
fn scalars_after_series_get_their_own_indices_by_both_estimators() {
    // A series of two points, x0 + 2 x1 and 3 x0 (one germ each), then the scalar Ishigami.
    let (s, st) = ishigami_indices();
    let f = |xi: &[f64]| -> Result<Vec<f64>, ()> { Ok(vec![xi[0] + 2.0 * xi[1], 3.0 * xi[0], ishigami(xi)]) };
    let layout = Layout { points: 2, series: 1, scalars: 1 };
    assert_eq!((layout.entries(), layout.outputs(), layout.output(1), layout.output(2)), (3, 2, 0, 1));
    let rules = vec![legendre(40), legendre(40), legendre(40)];
    let out = tensor(&rules, layout, f).unwrap();
    // The series: Var(x0 + 2 x1) + Var(3 x0) = (1 + 4 + 9) / 3, of which x0 has 10 / 3.
    assert!((out[0].first_order[0] - 10.0 / 14.0).abs() < 1e-12 && out[0].total[2].abs() < 1e-12, "{:?}", out[0]);
    assert!((out[0].variance - 14.0 / 3.0).abs() < 1e-12, "{:?}", out[0]);
    for i in 0..3 {
        assert!((out[1].first_order[i] - s[i]).abs() < 1e-6 && (out[1].total[i] - st[i]).abs() < 1e-6, "{:?}", out[1]);
    }
    use rand::{Rng, SeedableRng};
    let draw = |k: u64| -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        rng.set_stream(k);
        (0..3).map(|_| rng.random_range(-1.0..=1.0)).collect()
    };
    let out = pick_freeze(3, 20_000, layout, &[0.0, 0.0, 3.5], draw, f).unwrap();
    assert_eq!(out.scalars.len(), 1);
    assert_eq!(out.scalars[0].len(), 40_000);
    assert_eq!(out.scalars[0][1], ishigami(&draw(1)), "B's row 0 is draw 1");
    assert_eq!(out.moments.mean.len(), 2);
    let idx = &out.indices[1];
    let (fc, tc) = (idx.first_order_ci95.as_ref().unwrap(), idx.total_ci95.as_ref().unwrap());
    for i in 0..3 {
        assert!(fc[i][0] <= s[i] && s[i] <= fc[i][1], "S{i} = {} not in {:?}", s[i], fc[i]);
        assert!(tc[i][0] <= st[i] && st[i] <= tc[i][1], "ST{i} = {} not in {:?}", st[i], tc[i]);
    }
}

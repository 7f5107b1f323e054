//! The surrogates' QoI draws: the tensor interpolant is exact at its nodes and for polynomials inside their
//! hull, and holds the edge value beyond it; collocation's draws stay inside a QoI's range where the
//! polynomial through its nodes, extrapolated, went negative.

use super::*;
use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
use crate::uq::quadrature::gauss;
use crate::uq::{solve_with, Distribution, Method, Problem, Unattended};

/// Degree 3 in x and 2 in y, two columns: what 4 x 3 nodes interpolate exactly.
fn cubic_by_quadratic(x: f64, y: f64) -> [f64; 2] {
    [1.0 + 2.0 * x - x.powi(3) + x * y * y, 0.5 * y - x * x * y + 0.25]
}

#[test]
fn the_interpolant_is_exact_at_nodes_and_for_polynomials_inside_the_hull_and_holds_the_edge_beyond() {
    let axes = vec![vec![-1.5, -0.3, 0.4, 2.0], vec![0.0, 1.0, 3.0]];
    // Tensor order: the last germ fastest.
    let mut values = Vec::new();
    for &x in &axes[0] {
        for &y in &axes[1] {
            values.extend(cubic_by_quadratic(x, y));
        }
    }
    let interpolant = TensorInterpolant::new(axes.clone());
    for &x in &axes[0] {
        for &y in &axes[1] {
            assert_eq!(interpolant.eval(&values, 2, &[x, y]), cubic_by_quadratic(x, y), "node ({x}, {y})");
        }
    }
    for i in 0..=20 {
        for j in 0..=10 {
            let (x, y) = (-1.5 + 3.5 * i as f64 / 20.0, 3.0 * j as f64 / 10.0);
            let got = interpolant.eval(&values, 2, &[x, y]);
            for (g, e) in got.iter().zip(cubic_by_quadratic(x, y)) {
                assert!((g - e).abs() < 1e-12 * (1.0 + e.abs()), "({x}, {y}): {g} vs {e}");
            }
        }
    }
    // Beyond the hull, the value at the nearest point of the hull, not the polynomial's (which at x = 4 is
    // -51 + 4 y^2 in the first column).
    assert_eq!(interpolant.eval(&values, 2, &[4.0, 0.5]), interpolant.eval(&values, 2, &[2.0, 0.5]));
    assert_eq!(interpolant.eval(&values, 2, &[-7.0, 9.0]), cubic_by_quadratic(-1.5, 3.0));
    assert_eq!(interpolant.eval(&values, 2, &[0.1, -2.0]), interpolant.eval(&values, 2, &[0.1, 0.0]));
}

/// The Lagrange polynomial through (`nodes`, `values`) at x, extrapolating beyond the nodes: what the draws
/// used before they held the edge value.
fn lagrange(nodes: &[f64], values: &[f64], x: f64) -> f64 {
    (0..nodes.len())
        .map(|i| {
            let basis: f64 =
                (0..nodes.len()).filter(|&k| k != i).map(|k| (x - nodes[k]) / (nodes[i] - nodes[k])).product();
            values[i] * basis
        })
        .sum()
}

/// The smallest and largest of `values`.
fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

#[test]
fn collocation_5_draws_on_a_five_percent_radius_hold_the_edge_and_stay_inside_each_qois_range() {
    let base = ParameterSet::guerine2015();
    let sched = schedule(&base, TimeGrid { mesh_periods: 100, steps_per_period: 100 });
    let model = GearModel::linear(base, vec![Parameter::WheelRadius]);
    let inputs = [Distribution::Normal { mean: 1.0, std: 0.05 }];
    let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &[] };
    let window = Window::default_for(100, 100);
    let rms = Qoi { quantity: Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms }, window };
    let loss = Qoi { quantity: Quantity::ContactLoss, window };
    let request = Request {
        quantities: vec![Wanted { qoi: rms, thresholds: vec![0.0] }, Wanted { qoi: loss, thresholds: vec![0.0] }],
        ..Request::default()
    };
    let out = solve_with(&problem, &Method::Collocation { nodes: 5 }, &request, &Unattended).unwrap();
    let rule = gauss(inputs[0].family(), 5);
    let at_nodes: Vec<Vec<f64>> = rule
        .nodes
        .iter()
        .map(|&x| evaluate_at(&model, &problem.values_at(&[x]), &sched, &[rms, loss]).unwrap())
        .collect();
    let germs: Vec<f64> = draw_germs(&problem, 0, request.draws).iter().map(|g| g[0]).collect();
    let (first, last) = (rule.nodes[0], rule.nodes[4]);
    assert!(germs.iter().any(|&x| x < first) && germs.iter().any(|&x| x > last));
    for (k, (s, wanted)) in out.quantities.iter().zip(&request.quantities).enumerate() {
        let column: Vec<f64> = at_nodes.iter().map(|v| v[k]).collect();
        // Before: the polynomial through the nodes, at the draws beyond them, went below zero (rms(dte) to
        // -8.8e-5 m, contact_loss to -2.4).
        let (before, _) = span(germs.iter().map(|&x| lagrange(&rule.nodes, &column, x)));
        assert!(before < 0.0, "QoI {k}: the extrapolated polynomial's lowest draw is {before}");
        // Now: each draw is the polynomial at the germ moved into the nodes' hull, kept in the QoI's range.
        let (range_lo, range_hi) = wanted.qoi.quantity.range();
        let mut expected: Vec<f64> = germs
            .iter()
            .map(|&x| lagrange(&rule.nodes, &column, x.clamp(first, last)).clamp(range_lo, range_hi))
            .collect();
        expected.sort_by(f64::total_cmp);
        let (lowest, highest) = (expected[0], expected[expected.len() - 1]);
        let tol = 1e-12 * (highest - lowest);
        let (low_edge, high_edge) = (s.histogram.edges[0], *s.histogram.edges.last().unwrap());
        assert!(low_edge >= 0.0, "QoI {k}: a draw of {low_edge}");
        assert!(k == 0 || high_edge <= 1.0, "QoI {k}: a draw of {high_edge}");
        assert!((low_edge - lowest).abs() <= tol, "QoI {k}: lowest draw {low_edge} vs {lowest}");
        assert!((high_edge - highest).abs() <= tol, "QoI {k}: highest draw {high_edge} vs {highest}");
        for q in &s.quantiles {
            let e = quantile(&expected, q.probability);
            assert!((q.value - e).abs() <= tol, "QoI {k} p = {}: {} vs {e}", q.probability, q.value);
        }
        // The draws span no more than the polynomial does inside the hull: a little past the nodes' own values
        // (it overshoots them between nodes), far from the extrapolation's.
        let (node_lo, node_hi) = span(column.iter().copied());
        let spread = node_hi - node_lo;
        assert!(
            lowest >= node_lo - 0.1 * spread && highest <= node_hi + 0.1 * spread,
            "QoI {k}: [{lowest}, {highest}]"
        );
        // The moments are the rule's over the nodes, as before.
        let (mean, std) = rule_moments(&column, &rule.weights);
        assert!((s.mean - mean).abs() <= 1e-12 * mean.abs() && (s.std - std).abs() <= 1e-10 * std, "QoI {k}");
        assert_eq!(s.draws, request.draws);
    }
}

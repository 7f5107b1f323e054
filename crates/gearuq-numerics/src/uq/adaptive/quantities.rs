//! The QoIs of an adaptive solve: moments by every element's Kronrod rule (weighted by the element's
//! probability), distributions by seeded draws of the interpolant of the element each draw falls in.

use rayon::prelude::*;

use super::evaluate::{node, IntervalRule, Leaf};
use super::{Context, NODES};
use crate::uq::qoi::{draw_germs, rule_moments, rule_probability, surrogate_summaries, Summary, TensorInterpolant};
use crate::uq::quadrature::kronrod_interval;

/// The wanted QoIs' summaries (each with its moments' error estimate, `errors[k]`) and the contact probability,
/// from the leaves' node values.
pub(super) fn summaries(ctx: &Context, leaves: &[Leaf], errors: &[f64]) -> (Vec<Summary>, Option<f64>) {
    let tracked = ctx.qois.len();
    if tracked == 0 || leaves.iter().any(|l| l.qoi_values.is_empty()) {
        return (Vec::new(), None);
    }
    let inputs = ctx.problem.inputs;
    let dim = inputs.len();
    let count = NODES.pow(dim as u32);
    let rules: Vec<Vec<IntervalRule>> = leaves
        .iter()
        .map(|l| l.germ.iter().zip(inputs).map(|(&(a, b), d)| kronrod_interval(d, a, b)).collect())
        .collect();
    let mut weights = Vec::with_capacity(leaves.len() * count);
    for (leaf, rule) in leaves.iter().zip(&rules) {
        weights.extend((0..count).map(|index| leaf.probability * node(rule, index).1));
    }
    let column = |k: usize| -> Vec<f64> {
        leaves.iter().flat_map(|l| (0..count).map(move |i| l.qoi_values[i * tracked + k])).collect()
    };
    let contact = ctx.request.contact_window.map(|_| rule_probability(&column(tracked - 1), &weights));
    let wanted = ctx.request.quantities.len();
    if wanted == 0 {
        return (Vec::new(), contact);
    }
    let moments: Vec<(f64, f64)> = (0..wanted).map(|k| rule_moments(&column(k), &weights)).collect();
    let interpolants: Vec<TensorInterpolant> = rules
        .iter()
        .map(|rule| TensorInterpolant::new(rule.iter().map(|r| r.iter().map(|x| x.0).collect()).collect()))
        .collect();
    let germs = draw_germs(ctx.problem, ctx.request.seed, ctx.request.draws);
    // A draw outside every leaf (beyond the truncation, or in an excluded box) has no interpolant: left out.
    let drawn: Vec<Option<Vec<f64>>> = germs
        .par_iter()
        .map(|xi| {
            let e = leaves.iter().position(|l| l.germ.iter().zip(xi).all(|(&(a, b), &x)| a <= x && x <= b))?;
            Some(interpolants[e].eval(&leaves[e].qoi_values, tracked, xi))
        })
        .collect();
    let draws: Vec<Vec<f64>> = (0..wanted).map(|k| drawn.iter().flatten().map(|v| v[k]).collect()).collect();
    let mut summaries = surrogate_summaries(&ctx.request, &moments, draws);
    if summaries.len() == errors.len() {
        for (s, &e) in summaries.iter_mut().zip(errors) {
            s.error_estimate = Some(e);
        }
    }
    (summaries, contact)
}

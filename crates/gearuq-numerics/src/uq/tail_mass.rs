//! Does a Monte Carlo std miss variance that lives in the Gaussian germs' far tails?
//!
//! N samples reach, on each Gaussian germ, about `t = Phi^-1(1 - 1/(2N))` standard deviations: beyond it lies
//! a probability of 1/N, which a run sees about once, and most runs not at all. A response that is huge there
//! (a damped resonance tongue a few std out) carries variance the samples almost never show, and the i.i.d.
//! standard errors, computed from the same samples, do not show it either. The check runs deterministic nodes
//! beyond t along each Gaussian germ's axis (the other germs at their means), the nodes of Gauss rules for the
//! Gaussian density on each tail `|xi| > t`. They give the tail's variance at every grid point and coordinate;
//! added to the Monte Carlo variance, it says how much the std series would rise, in relative L2 over the grid
//! (the accuracy tables' norm), the largest over the coordinate series. A sum of variance over the grid would
//! be the wrong test: it is dominated by the early, large-variance transient, while a tongue matters where the
//! std is small. The check never changes the Monte Carlo numbers; it only says when they are likely low.
//!
//! A resonance tongue can be narrow (on the paper's 10 % case it spans about 0.3 std around 4.6 std), so the
//! tail is cut into panels, each with its own 4-node Gauss rule, more of them the more samples the run had:
//! one panel per 2,000 samples (1 to 64 per tail, the last one reaching to infinity), so the check costs 8 runs
//! per germ below 4,000 samples and about 0.4 % of the samples above.

use nalgebra::DMatrix;

use super::basis::Family;
use super::quadrature::gauss;
use super::sampling::{model_at, Runner};
use super::special::{normal_cdf, normal_pdf, normal_quantile};
use super::statistics::{Moments, PowerSums};
use super::Problem;

/// Nodes of the Gauss rule on each panel of a tail.
const TAIL_NODES: usize = 4;
/// Samples per tail panel, and the most panels per tail.
const SAMPLES_PER_PANEL: u64 = 2_000;
const MAX_PANELS: u64 = 64;
/// The panels cover `(t, t + TAIL_SPAN)`, the last reaching on to infinity.
const TAIL_SPAN: f64 = 3.0;
/// The relative rise of the std series past which the tail earns a warning.
const WARN_SHORTFALL: f64 = 0.01;
/// A linear response keeps a share `g = 2 (t phi(t) + Q(t))` of its variance beyond t (its std would rise by
/// `sqrt(1 + g) - 1`), which the samples see as well as they see any of it; the warning waits for a tail that
/// does this many times that.
const LINEAR_MARGIN: f64 = 2.0;

/// The tail `|xi| > t` of one Gaussian germ and the variance it carries.
#[derive(Debug, Clone, PartialEq)]
pub struct Tail {
    /// The germ's index in the problem's inputs.
    pub germ: usize,
    /// Where the samples stop reaching: `Phi^-1(1 - 1/(2N))`.
    pub beyond: f64,
    /// `sum over grid and outputs of E[(y - mean)^2; |xi| > t]`, by the tail rules, the others at their means.
    pub variance: f64,
    /// The Monte Carlo variance summed the same way.
    pub sampled: f64,
    /// How much the std series would rise with the tail's variance added to the Monte Carlo variance at each
    /// grid point: the relative L2 change, the largest over the coordinate series (the accuracy tables' norm).
    pub shortfall: f64,
    /// Runs the check made along this germ.
    pub runs: usize,
    /// Tail nodes whose run failed (diverged or could not be built), with why.
    pub failed: Vec<(f64, String)>,
}

impl Tail {
    /// The tail's variance as a share of the Monte Carlo variance.
    pub fn share(&self) -> f64 {
        if self.sampled > 0.0 {
            self.variance / self.sampled
        } else {
            0.0
        }
    }

    /// The share a response linear in the germ keeps beyond `beyond`.
    pub fn linear_share(&self) -> f64 {
        2.0 * (self.beyond * normal_pdf(self.beyond) + normal_cdf(-self.beyond))
    }

    /// Whether the tail is likely missing from the Monte Carlo std.
    pub fn missing(&self) -> bool {
        let linear = (1.0 + self.linear_share()).sqrt() - 1.0;
        !self.failed.is_empty() || self.shortfall > WARN_SHORTFALL.max(LINEAR_MARGIN * linear)
    }

    /// The warning, in the words of the result.
    pub fn warning(&self, name: &str, samples: u64) -> String {
        let share = self.share();
        let failed = if self.failed.is_empty() {
            String::new()
        } else {
            let at: Vec<String> = self.failed.iter().take(3).map(|(x, why)| format!("xi = {x:.3}: {why}")).collect();
            format!("; runs out there failed ({}), so the share is unknown and may be large", at.join("; "))
        };
        format!(
            "{TAIL_MASS_WARNING} where {name}'s germ is beyond +/- {:.2} std, which {samples} samples reach only about \
             once, {} runs along that germ (the others at their means) find variance that would raise the std \
             series by about {:.1} % (relative L2, the largest over the coordinates; {:.2} % of the variance summed \
             over them): the mc std is likely low by that much{failed}. adaptive (which integrates the tails to 8 \
             std) or far more samples resolve it",
            self.beyond,
            self.runs,
            100.0 * self.shortfall,
            100.0 * share,
        )
    }
}

/// How the tail-mass warning begins.
pub const TAIL_MASS_WARNING: &str = "tail mass:";

/// The n-point Gauss rule for the standard normal density restricted to `(t, inf)`, weights summing to
/// `Q(t)`.
pub fn upper_tail_rule(t: f64, n: usize) -> Vec<(f64, f64)> {
    panel_rule(t, f64::INFINITY, n)
}

/// The upper tail's rule of the check for a run of `samples`: panels of `(t, t + TAIL_SPAN)` (the last one to
/// infinity), a 4-node Gauss rule on each.
pub fn tail_rule(t: f64, samples: u64) -> Vec<(f64, f64)> {
    let panels = (samples / SAMPLES_PER_PANEL).clamp(1, MAX_PANELS) as usize;
    let h = TAIL_SPAN / panels as f64;
    (0..panels)
        .flat_map(|p| {
            let b = if p + 1 == panels { f64::INFINITY } else { t + (p + 1) as f64 * h };
            panel_rule(t + p as f64 * h, b, TAIL_NODES)
        })
        .collect()
}

/// The n-point Gauss rule for the standard normal density restricted to `(a, b)` (b may be infinite),
/// weights summing to its mass there: Stieltjes' procedure on a fine composite Gauss-Legendre discretisation of
/// that measure (over `(a, a + 12)` for an infinite b, beyond which it has less than `e^-72` of its mass
/// relative to its start), then Golub-Welsch.
fn panel_rule(a: f64, b: f64, n: usize) -> Vec<(f64, f64)> {
    let t = a;
    let panel = gauss(Family::Legendre, 8);
    let (panels, span) = if b.is_finite() { (16, b - a) } else { (48, 12.0) };
    let h = span / panels as f64;
    let mut z = Vec::with_capacity(panels * 8);
    let mut w = Vec::with_capacity(panels * 8);
    for p in 0..panels {
        let c = t + (p as f64 + 0.5) * h;
        for (x, wx) in panel.nodes.iter().zip(&panel.weights) {
            let node = c + 0.5 * h * x;
            z.push(node);
            // Legendre weights sum to one over [-1, 1]: the panel's length is h.
            w.push(wx * h * normal_pdf(node));
        }
    }
    // Stieltjes: the recurrence of the polynomials orthogonal for the discrete measure, centred on t.
    let (mut alpha, mut beta) = (vec![0.0; n], vec![0.0; n]);
    let mut p_prev = vec![0.0; z.len()];
    let mut p = vec![1.0; z.len()];
    let mut norm_prev = 1.0;
    for k in 0..n {
        let norm: f64 = w.iter().zip(&p).map(|(w, p)| w * p * p).sum();
        alpha[k] = w.iter().zip(&p).zip(&z).map(|((w, p), z)| w * p * p * (z - t)).sum::<f64>() / norm;
        beta[k] = if k == 0 { norm } else { norm / norm_prev };
        let next: Vec<f64> = (0..z.len())
            .map(|i| (z[i] - t - alpha[k]) * p[i] - if k == 0 { 0.0 } else { beta[k] * p_prev[i] })
            .collect();
        p_prev = std::mem::replace(&mut p, next);
        norm_prev = norm;
    }
    let mut jacobi = DMatrix::<f64>::zeros(n, n);
    for k in 0..n {
        jacobi[(k, k)] = alpha[k];
        if k > 0 {
            jacobi[(k, k - 1)] = beta[k].sqrt();
            jacobi[(k - 1, k)] = beta[k].sqrt();
        }
    }
    let eigen = jacobi.symmetric_eigen();
    let mass = if b.is_finite() { super::special::normal_interval(a, b) } else { normal_cdf(-a) };
    let mut rule: Vec<(f64, f64)> =
        (0..n).map(|i| (t + eigen.eigenvalues[i], eigen.eigenvectors[(0, i)].powi(2) * mass)).collect();
    rule.sort_by(|a, b| a.0.total_cmp(&b.0));
    rule
}

/// The tails of every Gaussian germ of `problem` for a Monte Carlo run whose merged moments are `moments`
/// (laid out as [`super::monte_carlo::moments_with`] makes them: the coordinates first).
pub fn tails(problem: &Problem, moments: &Moments) -> Vec<Tail> {
    let n = problem.system.dof();
    let points = problem.schedule.points();
    if moments.count < 2 || moments.mean.len() < points * n {
        return Vec::new();
    }
    let beyond = -normal_quantile(0.5 / moments.count as f64);
    let mean = &moments.mean[..points * n];
    let entries = |j: usize| problem.outputs.iter().map(move |&o| j * n + o);
    let sampled: f64 = (0..points).flat_map(entries).map(|e| moments.m2[e] / (moments.count - 1) as f64).sum();
    let upper = tail_rule(beyond, moments.count);
    let nominal = problem.nominal_germ();
    let mut out = Vec::new();
    for (germ, d) in problem.inputs.iter().enumerate() {
        if d.family() != Family::Hermite {
            continue;
        }
        let nodes: Vec<(f64, f64)> = upper.iter().flat_map(|&(x, w)| [(-x, w), (x, w)]).collect();
        let mut models = Vec::new();
        let mut weights = Vec::new();
        let mut at = Vec::new();
        let mut failed = Vec::new();
        for &(x, w) in &nodes {
            let mut xi = nominal.clone();
            xi[germ] = x;
            match model_at(problem, &problem.values_at(&xi)) {
                Ok(m) => {
                    models.push(m);
                    weights.push(w);
                    at.push(x);
                }
                Err(e) => failed.push((x, e.to_string())),
            }
        }
        let Some(first) = models.first() else {
            out.push(Tail { germ, beyond, variance: 0.0, sampled, shortfall: 0.0, runs: 0, failed });
            continue;
        };
        let runner = Runner::new(problem.schedule, first.linear().stiffness.len(), n);
        let mut sums = PowerSums::new(points, n);
        let outcomes = runner.accumulate_batch_tracked(&models, &weights, mean, &mut sums, None);
        for (x, outcome) in at.iter().zip(outcomes) {
            if let Err(e) = outcome {
                failed.push((*x, e.to_string()));
            }
        }
        // The weighted sums of (y - mean)^2, per grid point and output: the tail's variance.
        let tail_at = |j: usize, o: usize| sums.sums[(j * 4 + 1) * n + o];
        let variance: f64 = (0..points).flat_map(|j| problem.outputs.iter().map(move |&o| tail_at(j, o))).sum();
        let shortfall = problem
            .outputs
            .iter()
            .map(|&o| {
                let (mut rise, mut norm) = (0.0, 0.0);
                for j in 0..points {
                    let var = moments.m2[j * n + o] / (moments.count - 1) as f64;
                    let d = (var + tail_at(j, o)).sqrt() - var.sqrt();
                    rise += d * d;
                    norm += var;
                }
                if norm > 0.0 {
                    (rise / norm).sqrt()
                } else {
                    0.0
                }
            })
            .fold(0.0, f64::max);
        let runs = nodes.len();
        out.push(Tail { germ, beyond, variance, sampled, shortfall, runs, failed });
    }
    out
}

/// The tail-mass warnings of a Monte Carlo run with merged moments `moments`: one per Gaussian germ whose far
/// tail likely carries variance the samples missed.
pub fn warnings(problem: &Problem, moments: &Moments) -> Vec<String> {
    tails(problem, moments)
        .into_iter()
        .filter(Tail::missing)
        .map(|t| t.warning(&problem.system.input_name(t.germ), moments.count))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tail_rule_integrates_the_tails_moments() {
        // Int_t^inf x^k phi = t^(k-1) phi(t) + (k - 1) Int x^(k-2) phi; a 4-node rule is exact to degree 7.
        for t in [0.5, 3.29, 4.42] {
            let rule = upper_tail_rule(t, TAIL_NODES);
            let mut exact = vec![normal_cdf(-t), normal_pdf(t)];
            for k in 2..8 {
                exact.push(t.powi(k as i32 - 1) * normal_pdf(t) + (k - 1) as f64 * exact[k - 2]);
            }
            for (k, e) in exact.iter().enumerate() {
                let got: f64 = rule.iter().map(|(x, w)| w * x.powi(k as i32)).sum();
                assert!((got - e).abs() < 1e-10 * e, "t {t}, k {k}: {got} vs {e}");
            }
            assert!(rule.iter().all(|&(x, w)| x > t && w > 0.0));
        }
    }

    #[test]
    fn a_panel_rule_and_the_composite_tail_integrate_their_moments() {
        // Int_a^b x^k phi = a^(k-1) phi(a) - b^(k-1) phi(b) + (k - 1) Int_a^b x^(k-2) phi.
        let (a, b) = (4.4, 4.5);
        let rule = panel_rule(a, b, TAIL_NODES);
        let mut exact = vec![super::super::special::normal_interval(a, b), normal_pdf(a) - normal_pdf(b)];
        for k in 2..8 {
            let j = a.powi(k as i32 - 1) * normal_pdf(a) - b.powi(k as i32 - 1) * normal_pdf(b);
            exact.push(j + (k - 1) as f64 * exact[k - 2]);
        }
        for (k, e) in exact.iter().enumerate() {
            let got: f64 = rule.iter().map(|(x, w)| w * x.powi(k as i32)).sum();
            assert!((got - e).abs() < 1e-10 * e.abs(), "k {k}: {got} vs {e}");
        }
        // 100,000 samples: 50 panels of 4 nodes, covering the whole tail's mass and second moment.
        let t = 4.417;
        let tail = tail_rule(t, 100_000);
        assert_eq!(tail.len(), 200);
        let mass: f64 = tail.iter().map(|p| p.1).sum();
        let second: f64 = tail.iter().map(|(x, w)| w * x * x).sum();
        assert!((mass / normal_cdf(-t) - 1.0).abs() < 1e-12, "{mass}");
        assert!((second / (t * normal_pdf(t) + normal_cdf(-t)) - 1.0).abs() < 1e-10, "{second}");
        assert!(tail.windows(2).all(|w| w[0].0 < w[1].0) && tail[199].0 > t + 3.0);
    }
}

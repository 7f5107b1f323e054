//! What a solver is asked for beyond the coordinate series, and what it hands back: derived series, QoI
//! distributions, the contact-loss check.

use super::{Output, Qoi, Quantity, Window};

/// The default quantile probabilities: 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99.
pub const DEFAULT_PROBABILITIES: [f64; 7] = [0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99];
/// The default number of surrogate draws (pc, collocation, adaptive).
pub const DEFAULT_DRAWS: u64 = 20_000;
/// The contact-loss probability above which every solver warns.
pub const CONTACT_WARNING: f64 = 1e-3;

/// One QoI as asked for: the QoI and the thresholds of its exceedance probabilities.
#[derive(Debug, Clone, PartialEq)]
pub struct Wanted {
    /// The QoI.
    pub qoi: Qoi,
    /// Thresholds t of `P(QoI > t)`.
    pub thresholds: Vec<f64>,
}

/// What a solver computes beyond the coordinate series.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Derived series (`dte`, `mesh_force`) whose mean and std are wanted, in order.
    pub outputs: Vec<Output>,
    /// QoIs whose distributions are wanted, in order.
    pub quantities: Vec<Wanted>,
    /// The quantiles' probabilities.
    pub probabilities: Vec<f64>,
    /// Surrogate draws for the methods that sample their surrogate.
    pub draws: u64,
    /// Seed of the surrogate draws.
    pub seed: u64,
    /// The window of the contact-loss check, or None for no check (a system without a mesh).
    pub contact_window: Option<Window>,
}

impl Default for Request {
    fn default() -> Self {
        Request {
            outputs: Vec::new(),
            quantities: Vec::new(),
            probabilities: DEFAULT_PROBABILITIES.to_vec(),
            draws: DEFAULT_DRAWS,
            seed: 0,
            contact_window: None,
        }
    }
}

impl Request {
    /// Whether nothing beyond the coordinates is asked.
    pub fn is_empty(&self) -> bool {
        self.outputs.is_empty() && self.quantities.is_empty() && self.contact_window.is_none()
    }

    /// Every QoI to accumulate per run: the wanted ones, then the contact-loss check's, if any.
    pub fn tracked_qois(&self) -> Vec<Qoi> {
        let mut qois: Vec<Qoi> = self.quantities.iter().map(|w| w.qoi).collect();
        if let Some(window) = self.contact_window {
            qois.push(Qoi { quantity: Quantity::ContactLoss, window });
        }
        qois
    }
}

/// Where a QoI's distribution came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The method's own samples (Monte Carlo).
    Samples,
    /// Seeded draws of the method's surrogate (pc, collocation, adaptive).
    Surrogate,
}

/// One quantile of a QoI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantile {
    /// The probability p.
    pub probability: f64,
    /// The p-quantile (numpy's linear interpolation between order statistics).
    pub value: f64,
    /// A 95 % interval from order statistics (Monte Carlo only).
    pub ci95: Option<(f64, f64)>,
}

/// A density histogram: 40 equal bins between the smallest and largest value, the last closed.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    /// Bin edges (bins + 1).
    pub edges: Vec<f64>,
    /// Density in each bin (integrates to 1).
    pub density: Vec<f64>,
}

/// One exceedance probability of a QoI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exceedance {
    /// The threshold t.
    pub threshold: f64,
    /// `P(QoI > t)`.
    pub probability: f64,
    /// Wilson's 95 % interval (Monte Carlo only).
    pub ci95: Option<(f64, f64)>,
}

/// A QoI's distribution, as a solver reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// The mean (from the method's own rule, or the samples).
    pub mean: f64,
    /// The standard deviation (n - 1 form for samples).
    pub std: f64,
    /// The quantiles, one per asked probability.
    pub quantiles: Vec<Quantile>,
    /// The histogram of the samples or draws.
    pub histogram: Histogram,
    /// The exceedance probabilities, one per threshold.
    pub exceedance: Vec<Exceedance>,
    /// Samples or surrogate.
    pub from: Source,
    /// How many samples or draws the distribution was taken from.
    pub draws: u64,
    /// The method's estimate of the relative error of `mean` and `std` (the larger), where it has one (the
    /// adaptive solver, whose tolerance governs it).
    pub error_estimate: Option<f64>,
}

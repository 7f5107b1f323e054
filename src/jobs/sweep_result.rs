//! A sweep's part of the result document: each solver's curve (per point QoI statistics, `null` where the
//! point diverged), the nominal gear's natural frequencies and where the mesh harmonics meet them; and what one
//! point hands back wherever a worker computed it ([`PointResult`]).

use indexmap::IndexMap;
use serde::{Deserialize, Serialize, Serializer};

use super::result::SolverResult;

/// One solver's sweep curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SweepResult {
    /// The swept parameter's API name.
    pub parameter: String,
    /// The swept values, in order: the index of every array.
    pub values: Vec<f64>,
    /// Whether the point's run diverged (its entries are then `null`; the solver's warnings name the samples).
    pub diverged: Vec<bool>,
    /// Per quantity label: mean, std and quantiles at each point.
    #[schema(value_type = Object)]
    pub quantities: IndexMap<String, SweepQuantity>,
    /// The mesh frequency `rpm Z12 / 60` at each point, Hz.
    pub mesh_frequency_hz: Vec<f64>,
    /// The natural frequencies (Hz, ascending; the first is the rigid torsional mode, 0) of the nominal gear
    /// (uncertain parameters at their means) at each point: of `Ks + kc L L^T` against M.
    pub natural_frequencies_hz: Vec<Vec<f64>>,
    /// Where harmonic 1 to 3 of the mesh frequency meets a natural frequency inside the swept range.
    pub resonances: Vec<Resonance>,
}

/// The statistics of one quantity along the sweep (`null` at a diverged point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SweepQuantity {
    /// The mean at each point.
    pub mean: Vec<Option<f64>>,
    /// The standard deviation at each point.
    pub std: Vec<Option<f64>>,
    /// Per probability (keyed as the `quantities` of a solver entry): the quantile at each point.
    #[schema(value_type = Object)]
    pub quantiles: IndexMap<String, Vec<Option<f64>>>,
}

/// A resonance of the nominal gear in the swept range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Resonance {
    /// The swept parameter's value there (for `motor_speed_rpm`, exactly `60 f / (h Z12)`; otherwise
    /// interpolated linearly between the two points it falls between).
    pub value: f64,
    /// The harmonic h of the mesh frequency.
    pub harmonic: u32,
    /// The natural frequency met, Hz.
    pub frequency_hz: f64,
    /// Which natural frequency (its index in `natural_frequencies_hz`, 0 the rigid mode).
    pub mode: usize,
}

impl SweepResult {
    /// Whether every number is finite (`null` entries are absent numbers, not NaN).
    pub fn is_finite(&self) -> bool {
        let arrays = self
            .quantities
            .values()
            .flat_map(|q| [&q.mean, &q.std].into_iter().chain(q.quantiles.values()).flat_map(|a| a.iter().flatten()));
        self.values
            .iter()
            .chain(&self.mesh_frequency_hz)
            .chain(self.natural_frequencies_hz.iter().flatten())
            .chain(arrays)
            .all(|x| x.is_finite())
            && self.resonances.iter().all(|r| r.value.is_finite() && r.frequency_hz.is_finite())
    }
}

/// What one point of a sweep gave: the nominal gear's frequencies there and every solver's outcome, in spec
/// order. The unit a worker computes and stores for the job's worker to fold in point order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointResult {
    /// The mesh frequency at the point, Hz.
    pub mesh_frequency_hz: f64,
    /// The nominal gear's natural frequencies at the point, Hz.
    pub natural_frequencies_hz: Vec<f64>,
    /// One outcome per solver of the spec.
    pub solvers: Vec<PointSolver>,
}

/// One solver at one point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointSolver {
    /// Wall time, s.
    pub elapsed_s: f64,
    /// Deterministic runs made.
    pub runs: u64,
    /// Unknowns of each integrated system.
    pub system_size: usize,
    /// The solver's caveats at this point.
    pub warnings: Vec<String>,
    /// Per quantity of the spec: mean, std and the quantiles in the spec's probability order; None when the
    /// point diverged.
    pub quantities: Option<Vec<PointQuantity>>,
    /// Why the point diverged (how many samples, which values), when it did.
    pub diverged: Option<String>,
}

/// One quantity's statistics at one point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointQuantity {
    /// The mean.
    pub mean: f64,
    /// The standard deviation.
    pub std: f64,
    /// The quantiles, in the spec's probability order.
    pub quantiles: Vec<f64>,
}

/// Serialises the solver entries; a sweep's entries leave `series` out (they have none, and the contract says
/// they carry `sweep` instead).
pub(super) fn serialize_solvers<S: Serializer>(solvers: &[SolverResult], serializer: S) -> Result<S::Ok, S::Error> {
    use serde::ser::{Error, SerializeSeq};
    let mut seq = serializer.serialize_seq(Some(solvers.len()))?;
    for s in solvers {
        if s.sweep.is_some() && s.series.is_empty() {
            let mut value = serde_json::to_value(s).map_err(S::Error::custom)?;
            if let Some(map) = value.as_object_mut() {
                map.remove("series");
            }
            seq.serialize_element(&value)?;
        } else {
            seq.serialize_element(s)?;
        }
    }
    seq.end()
}

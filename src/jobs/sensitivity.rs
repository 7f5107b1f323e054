//! The numerics' Sobol indices as a solver entry's `sensitivity` object: the coordinate and derived series under
//! their output names (in the spec's `outputs` order), the quantities under their labels, and a warning for
//! each of them whose variance is zero (its indices are then 0).

use indexmap::IndexMap;

use super::result::{IndicesResult, SensitivityResult};
use super::spec::JobSpec;
use crate::model::output_by_name;
use crate::uq::sensitivity::Indices;
use crate::uq::Sensitivity;

/// The result's `sensitivity` of a solver's indices; `warnings` gets one line per output or quantity of zero
/// variance.
pub fn result(spec: &JobSpec, indices: Sensitivity, warnings: &mut Vec<String>) -> SensitivityResult {
    let (mut coordinates, mut derived) = (indices.series.into_iter(), indices.derived.into_iter());
    let outputs: Vec<(String, Indices)> = spec
        .outputs
        .iter()
        .filter_map(|name| {
            let i = match output_by_name(name) {
                Some(o) if o.needs_mesh() => derived.next(),
                _ => coordinates.next(),
            }?;
            Some((name.clone(), i))
        })
        .collect();
    let quantities: Vec<(String, Indices)> =
        spec.quantities.iter().map(|q| q.label.clone()).zip(indices.quantities).collect();
    let deterministic: Vec<&str> =
        outputs.iter().chain(&quantities).filter(|(_, i)| i.variance == 0.0).map(|(n, _)| n.as_str()).collect();
    if !deterministic.is_empty() {
        warnings.push(format!(
            "sensitivity: {} {} no variance over the uncertain parameters, so {} Sobol indices are 0",
            deterministic.join(", "),
            if deterministic.len() == 1 { "has" } else { "have" },
            if deterministic.len() == 1 { "its" } else { "their" },
        ));
    }
    let map = |all: Vec<(String, Indices)>| -> IndexMap<String, IndicesResult> {
        all.into_iter()
            .map(|(name, i)| {
                let result = IndicesResult {
                    first_order: i.first_order,
                    total: i.total,
                    first_order_ci95: i.first_order_ci95,
                    total_ci95: i.total_ci95,
                };
                (name, result)
            })
            .collect()
    };
    SensitivityResult {
        parameters: spec.uncertain.iter().map(|u| u.parameter.clone()).collect(),
        outputs: map(outputs),
        quantities: (!spec.quantities.is_empty() && !quantities.is_empty()).then(|| map(quantities)),
    }
}

//! `correlation` (a Gaussian copula over the uncertain parameters) and `sensitivity` (Sobol indices), and how
//! they bear on the solvers: stability scans one parameter at a time and refuses a correlation; Sobol indices
//! need independent inputs; Monte Carlo's pick-freeze estimators cost samples x (parameters + 2) runs.

use serde_json::{Map, Value};

use super::checker::{kind, Checker};
use crate::jobs::spec::{Limits, SolverSpec};
use crate::uq::copula::{cholesky, CorrelationError};

/// The valid `correlation` and `sensitivity`, with the Monte Carlo solvers' `sensitivity_runs` filled in.
pub(super) fn validate_coupling(
    c: &mut Checker,
    root: &Map<String, Value>,
    parameters: usize,
    solvers: &mut [SolverSpec],
    steps: u64,
    limits: &Limits,
) -> (Option<Vec<Vec<f64>>>, bool) {
    let correlation = root.get("correlation").and_then(|v| correlation(c, v, parameters));
    let sensitivity = match root.get("sensitivity") {
        None => false,
        Some(Value::Bool(b)) => *b,
        Some(v) => {
            c.error("sensitivity", format!("must be true or false, not {}", kind(v)));
            false
        }
    };
    if sensitivity && root.get("correlation").is_some() {
        c.error(
            "sensitivity",
            "Sobol indices need independent inputs: with a correlation, Var(E[Y | xi_i]) mixes the parameters' \
             effects, so sensitivity cannot be combined with correlation",
        );
    }
    if correlation.is_some() {
        for (i, s) in solvers.iter().enumerate() {
            if let SolverSpec::Stability { .. } = s {
                c.error(
                    format!("solvers[{i}].method"),
                    "stability scans one parameter with the others at their means, which a correlation does not \
                     define; leave out correlation or this solver",
                );
            }
        }
    }
    if sensitivity {
        let d = parameters.max(1) as u64;
        for (i, s) in solvers.iter_mut().enumerate() {
            if let SolverSpec::Mc { sampling, .. } = s {
                if !sampling.is_random() {
                    c.error(
                        format!("solvers[{i}].sampling"),
                        format!(
                            "Sobol indices come from pick-freeze, whose A and B samples must be independent draws; \
                             {} sampling places its samples as one design, so use random sampling with sensitivity",
                            sampling.sampling().name()
                        ),
                    );
                }
            }
            if let SolverSpec::Mc { samples, sensitivity_runs, .. } = s {
                let runs = samples.saturating_mul(d + 2);
                *sensitivity_runs = Some(runs);
                let cost = runs.saturating_mul(steps);
                if cost > limits.max_sample_steps {
                    c.error(
                        format!("solvers[{i}].samples"),
                        format!(
                            "with sensitivity, {samples} samples cost {runs} runs (samples x (parameters + 2)), \
                             {cost} sample-steps, over the limit of {} (max_sample_steps)",
                            limits.max_sample_steps
                        ),
                    );
                }
            }
        }
    }
    (correlation, sensitivity)
}

/// The `correlation` matrix, when it is a valid one for `parameters` uncertain parameters.
fn correlation(c: &mut Checker, v: &Value, parameters: usize) -> Option<Vec<Vec<f64>>> {
    let Some(rows) = v.as_array() else {
        c.error("correlation", format!("must be an array of rows, not {}", kind(v)));
        return None;
    };
    let mut matrix = Vec::with_capacity(rows.len());
    let mut ok = true;
    for (i, row) in rows.iter().enumerate() {
        let Some(entries) = row.as_array() else {
            c.error(format!("correlation[{i}]"), format!("must be an array of numbers, not {}", kind(row)));
            ok = false;
            continue;
        };
        let mut out = Vec::with_capacity(entries.len());
        for (j, x) in entries.iter().enumerate() {
            match x.as_f64().filter(|x| x.is_finite()) {
                Some(x) => out.push(x),
                None => {
                    c.error(format!("correlation[{i}][{j}]"), format!("must be a finite number, not {}", kind(x)));
                    ok = false;
                }
            }
        }
        matrix.push(out);
    }
    if !ok {
        return None;
    }
    match cholesky(&matrix, parameters) {
        Ok(_) => Some(matrix),
        Err(e) => {
            let path = match e {
                CorrelationError::Diagonal(i, _) => format!("correlation[{i}][{i}]"),
                CorrelationError::Range(i, j, _) | CorrelationError::Asymmetric(i, j, ..) => {
                    format!("correlation[{i}][{j}]")
                }
                CorrelationError::Shape { .. } | CorrelationError::NotPositiveDefinite { .. } => "correlation".into(),
            };
            c.error(path, e.to_string());
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use serde_json::{json, Value};

    use super::super::{validate_value, FieldError};
    use crate::jobs::spec::{Limits, SolverSpec};

    fn two(extra: Value) -> Result<crate::jobs::spec::JobSpec, Vec<FieldError>> {
        let mut v = json!({
            "uncertain": [
                { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } },
                { "parameter": "mesh_stiffness_mean", "distribution": { "kind": "lognormal", "mean": 2e8, "std": 1e7 } }
            ],
            "solvers": [{ "method": "mc", "samples": 100 }, { "method": "pc", "order": 2 }]
        });
        for (k, x) in extra.as_object().unwrap() {
            v[k] = x.clone();
        }
        validate_value(&v, &Limits::default())
    }

    fn only_error(extra: Value) -> FieldError {
        let e = two(extra).unwrap_err();
        assert_eq!(e.len(), 1, "{e:?}");
        e[0].clone()
    }

    #[test]
    fn a_correlation_is_kept_and_sensitivity_states_the_monte_carlo_runs() {
        let s = two(json!({ "correlation": [[1.0, 0.3], [0.3, 1.0]] })).unwrap();
        assert_eq!(s.correlation, Some(vec![vec![1.0, 0.3], vec![0.3, 1.0]]));
        let s = two(json!({ "sensitivity": true })).unwrap();
        assert!(s.sensitivity);
        assert!(matches!(s.solvers[0], SolverSpec::Mc { sensitivity_runs: Some(400), .. }), "{:?}", s.solvers[0]);
        // The normalised spec validates again to itself.
        let again = validate_value(&serde_json::to_value(&s).unwrap(), &Limits::default()).unwrap();
        assert_eq!(again, s);
        let plain = two(json!({})).unwrap();
        let text = serde_json::to_value(&plain).unwrap();
        assert!(text.get("sensitivity").is_none() && text.get("correlation").is_none(), "{text}");
    }

    #[test]
    fn bad_correlations_are_refused_saying_which_entry_and_why() {
        let cases = [
            (json!([[1.0, 0.3]]), "correlation", "2 x 2"),
            (json!([[1.0, 0.3], [0.2, 1.0]]), "correlation[0][1]", "symmetric"),
            (json!([[1.0, 0.3], [0.3, 0.5]]), "correlation[1][1]", "unit diagonal"),
            (json!([[1.0, 1.2], [1.2, 1.0]]), "correlation[0][1]", "[-1, 1]"),
            (json!([[1.0, 1.0], [1.0, 1.0]]), "correlation", "positive definite"),
            (json!([[1.0, "x"], [0.3, 1.0]]), "correlation[0][1]", "finite number"),
            (json!({ "a": 1 }), "correlation", "array of rows"),
        ];
        for (r, path, words) in cases {
            let e = only_error(json!({ "correlation": r }));
            assert_eq!(e.path, path, "{r}: {}", e.message);
            assert!(e.message.contains(words), "{r}: {}", e.message);
        }
    }

    #[test]
    fn sensitivity_with_a_correlation_and_stability_with_a_correlation_are_refused() {
        let e = only_error(json!({ "sensitivity": true, "correlation": [[1.0, 0.3], [0.3, 1.0]] }));
        assert_eq!(e.path, "sensitivity");
        assert!(e.message.contains("independent"), "{}", e.message);
        let e = only_error(json!({ "correlation": [[1.0, 0.3], [0.3, 1.0]], "solvers": [{ "method": "stability" }] }));
        assert_eq!(e.path, "solvers[0].method");
        let e = only_error(json!({ "sensitivity": "yes" }));
        assert_eq!(e.path, "sensitivity");
        let e = only_error(json!({ "sensitivity": true, "solvers": [{ "method": "mc", "samples": 1000000 }] }));
        assert_eq!(e.path, "solvers[0].samples");
        assert!(e.message.contains("max_sample_steps"), "{}", e.message);
    }
}

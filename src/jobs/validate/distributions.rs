//! One `uncertain[].distribution`: its kind's fields and their rules, and its range inside the parameter's
//! domain.

use serde_json::{Map, Value};

use super::checker::{join, kind, Checker};
use crate::jobs::spec::DistributionSpec;
use crate::model::{Domain, Parameter};
use crate::uq::special::normal_interval;

/// How far (in standard deviations, or normal scores for the unbounded kinds) a distribution must stay inside
/// its parameter's domain.
const NORMAL_DOMAIN_SIGMAS: f64 = 5.0;

/// The least probability a truncated normal's bounds may keep of its parent normal.
pub(crate) const TRUNCATED_MASS: f64 = 1e-12;

/// The kinds, for messages.
const KINDS: &str = "normal, uniform, lognormal, truncated_normal, beta, gamma or triangular";

/// The entry's `distribution` at `dpath`, when it is a valid one.
pub(super) fn distribution(c: &mut Checker, dv: &Value, dpath: &str) -> Option<DistributionSpec> {
    let Some(dmap) = dv.as_object() else {
        c.error(dpath, format!("must be an object, not {}", kind(dv)));
        return None;
    };
    match dmap.get("kind").and_then(Value::as_str) {
        Some("normal") => {
            c.object(dv, dpath, &["kind", "mean", "std"]);
            let (mean, std) = (c.number(dmap, dpath, "mean"), c.number(dmap, dpath, "std"));
            match (mean, std) {
                (Some(_), Some(s)) if s <= 0.0 => {
                    c.error(join(dpath, "std"), "must be greater than 0");
                    None
                }
                (Some(m), Some(s)) => Some(DistributionSpec::Normal { mean: m, std: s }),
                _ => None,
            }
        }
        Some("uniform") => {
            c.object(dv, dpath, &["kind", "low", "high"]);
            let (low, high) = (c.number(dmap, dpath, "low"), c.number(dmap, dpath, "high"));
            match (low, high) {
                (Some(l), Some(h)) if l >= h => {
                    c.error(join(dpath, "high"), format!("must be greater than low ({l})"));
                    None
                }
                (Some(l), Some(h)) => Some(DistributionSpec::Uniform { low: l, high: h }),
                _ => None,
            }
        }
        Some("lognormal") => {
            c.object(dv, dpath, &["kind", "mean", "std"]);
            let mean = positive(c, dmap, dpath, "mean", "a log-normal parameter is positive, so is its mean");
            let std = positive(c, dmap, dpath, "std", "");
            Some(DistributionSpec::Lognormal { mean: mean?, std: std? })
        }
        Some("truncated_normal") => {
            c.object(dv, dpath, &["kind", "mean", "std", "low", "high"]);
            let mean = c.number(dmap, dpath, "mean");
            let std = positive(c, dmap, dpath, "std", "");
            let (low, high) = bounds(c, dmap, dpath)?;
            let (mean, std) = (mean?, std?);
            let mass = normal_interval((low - mean) / std, (high - mean) / std);
            if mass < TRUNCATED_MASS {
                c.error(
                    dpath,
                    format!(
                        "low and high keep {mass:.1e} of the parent normal's probability; at least {TRUNCATED_MASS:e} \
                         is needed for the truncated distribution to be computed"
                    ),
                );
                return None;
            }
            Some(DistributionSpec::TruncatedNormal { mean, std, low, high })
        }
        Some("beta") => {
            c.object(dv, dpath, &["kind", "alpha", "beta", "low", "high"]);
            let alpha = positive(c, dmap, dpath, "alpha", "");
            let beta = positive(c, dmap, dpath, "beta", "");
            let (low, high) = bounds(c, dmap, dpath)?;
            Some(DistributionSpec::Beta { alpha: alpha?, beta: beta?, low, high })
        }
        Some("gamma") => {
            c.object(dv, dpath, &["kind", "shape", "scale", "low"]);
            let shape = positive(c, dmap, dpath, "shape", "");
            let scale = positive(c, dmap, dpath, "scale", "");
            let low = if dmap.contains_key("low") { c.number(dmap, dpath, "low") } else { Some(0.0) };
            Some(DistributionSpec::Gamma { shape: shape?, scale: scale?, low: low? })
        }
        Some("triangular") => {
            c.object(dv, dpath, &["kind", "low", "mode", "high"]);
            let mode = c.number(dmap, dpath, "mode");
            let (low, high) = bounds(c, dmap, dpath)?;
            let mode = mode?;
            if !(low..=high).contains(&mode) {
                c.error(join(dpath, "mode"), format!("must be in [low, high] = [{low}, {high}]; got {mode}"));
                return None;
            }
            Some(DistributionSpec::Triangular { low, mode, high })
        }
        Some(other) => {
            c.error(join(dpath, "kind"), format!("unknown distribution {other:?}; expected {KINDS}"));
            None
        }
        None => {
            c.error(join(dpath, "kind"), format!("is required: {KINDS}"));
            None
        }
    }
}

/// The number `key`, which must be greater than 0 (`why` says why, where it is not obvious).
fn positive(c: &mut Checker, map: &Map<String, Value>, path: &str, key: &str, why: &str) -> Option<f64> {
    let x = c.number(map, path, key)?;
    if x <= 0.0 {
        let why = if why.is_empty() { String::new() } else { format!(" ({why})") };
        c.error(join(path, key), format!("must be greater than 0{why}; got {x}"));
        return None;
    }
    Some(x)
}

/// `low` and `high`, `low < high`.
fn bounds(c: &mut Checker, map: &Map<String, Value>, path: &str) -> Option<(f64, f64)> {
    let (low, high) = (c.number(map, path, "low"), c.number(map, path, "high"));
    let (low, high) = (low?, high?);
    if low >= high {
        c.error(join(path, "high"), format!("must be greater than low ({low})"));
        return None;
    }
    Some((low, high))
}

/// The distribution's range must stay in the parameter's domain: a bounded kind's `low` and `high`; a
/// normal's mean +/- [`NORMAL_DOMAIN_SIGMAS`] std; a log-normal's or gamma's quantiles at those normal scores
/// (a gamma's `low` may be the domain's open end, which it never reaches). One problem names the first end
/// outside it.
pub(super) fn check_domain(c: &mut Checker, p: Parameter, d: DistributionSpec, dpath: &str) {
    let score = |z: f64| d.distribution().from_normal_score(z);
    let (lo, hi, what) = match d {
        DistributionSpec::Normal { mean, std } => (
            mean - NORMAL_DOMAIN_SIGMAS * std,
            mean + NORMAL_DOMAIN_SIGMAS * std,
            format!("mean +/- {NORMAL_DOMAIN_SIGMAS} std"),
        ),
        DistributionSpec::Uniform { low, high }
        | DistributionSpec::TruncatedNormal { low, high, .. }
        | DistributionSpec::Beta { low, high, .. }
        | DistributionSpec::Triangular { low, high, .. } => (low, high, "low and high".to_string()),
        DistributionSpec::Lognormal { .. } => (
            score(-NORMAL_DOMAIN_SIGMAS),
            score(NORMAL_DOMAIN_SIGMAS),
            format!("the quantiles at normal scores +/- {NORMAL_DOMAIN_SIGMAS}"),
        ),
        DistributionSpec::Gamma { low, .. } => {
            let open_end = match p.domain() {
                Domain::Positive => low == 0.0,
                Domain::Open(a, _) => low == a,
                _ => false,
            };
            let lo = if open_end { score(-NORMAL_DOMAIN_SIGMAS) } else { low };
            (lo, score(NORMAL_DOMAIN_SIGMAS), format!("low and the quantile at normal score {NORMAL_DOMAIN_SIGMAS}"))
        }
    };
    for x in [lo, hi] {
        if let Err(why) = p.check(x) {
            c.error(dpath, format!("{what} must stay in {}'s domain, but {x} {why}", p.name()));
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use serde_json::{json, Value};

    use super::super::{validate_value, FieldError};
    use crate::jobs::spec::{DistributionSpec, Limits};

    /// The spec with one uncertain `parameter` of `distribution`, validated.
    fn validate(parameter: &str, distribution: Value) -> Result<DistributionSpec, Vec<FieldError>> {
        let v = json!({
            "uncertain": [{ "parameter": parameter, "distribution": distribution }],
            "solvers": [{ "method": "collocation", "nodes": 4 }]
        });
        validate_value(&v, &Limits::default()).map(|s| s.uncertain[0].distribution)
    }

    /// The one problem of a refused distribution: its path and message.
    fn refused(parameter: &str, distribution: Value) -> (String, String) {
        let e = validate(parameter, distribution).unwrap_err();
        assert_eq!(e.len(), 1, "{e:?}");
        (e[0].path.clone(), e[0].message.clone())
    }

    #[test]
    fn every_kind_is_accepted_and_a_gamma_gets_its_default_low() {
        let ok = [
            ("mesh_stiffness_mean", json!({ "kind": "lognormal", "mean": 2e8, "std": 2e7 })),
            ("wheel_radius", json!({ "kind": "truncated_normal", "mean": 1.0, "std": 0.1, "low": 0.9, "high": 1.2 })),
            ("wheel_radius", json!({ "kind": "beta", "alpha": 2, "beta": 3, "low": 0.9, "high": 1.1 })),
            ("wheel_radius", json!({ "kind": "triangular", "low": 0.9, "mode": 0.9, "high": 1.1 })),
            ("mesh_stiffness_mean", json!({ "kind": "gamma", "shape": 50, "scale": 4e6, "low": 1e6 })),
        ];
        for (p, d) in ok {
            validate(p, d.clone()).unwrap_or_else(|e| panic!("{d}: {e:?}"));
        }
        // A gamma from the domain's open end 0 never reaches it.
        let g = validate("mesh_stiffness_mean", json!({ "kind": "gamma", "shape": 50, "scale": 4e6 })).unwrap();
        assert_eq!(g, DistributionSpec::Gamma { shape: 50.0, scale: 4e6, low: 0.0 });
        let text = serde_json::to_value(g).unwrap();
        assert_eq!(text, json!({ "kind": "gamma", "shape": 50.0, "scale": 4e6, "low": 0.0 }));
        let t = serde_json::to_value(
            validate(
                "wheel_radius",
                json!({ "kind": "truncated_normal", "mean": 1, "std": 0.1, "low": 0.9, "high": 1.2 }),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(t["kind"], "truncated_normal");
    }

    #[test]
    fn a_distribution_outside_the_domain_or_with_bad_parameters_is_refused_with_its_path() {
        let d = "uncertain[0].distribution";
        let cases = [
            // A stiffness that can go negative.
            ("mesh_stiffness_mean", json!({ "kind": "uniform", "low": -1e7, "high": 3e8 }), d.to_string(), "domain"),
            (
                "mesh_stiffness_mean",
                json!({ "kind": "beta", "alpha": 2, "beta": 2, "low": -1e7, "high": 3e8 }),
                d.to_string(),
                "domain",
            ),
            ("wheel_radius", json!({ "kind": "lognormal", "mean": 0, "std": 0.1 }), format!("{d}.mean"), "positive"),
            ("wheel_radius", json!({ "kind": "lognormal", "mean": -1, "std": 0.1 }), format!("{d}.mean"), "positive"),
            ("wheel_radius", json!({ "kind": "lognormal", "mean": 1, "std": 0 }), format!("{d}.std"), "greater than 0"),
            (
                "wheel_radius",
                json!({ "kind": "beta", "alpha": 0, "beta": 2, "low": 0.9, "high": 1.1 }),
                format!("{d}.alpha"),
                "greater than 0",
            ),
            (
                "wheel_radius",
                json!({ "kind": "beta", "alpha": 2, "beta": -1, "low": 0.9, "high": 1.1 }),
                format!("{d}.beta"),
                "greater than 0",
            ),
            (
                "wheel_radius",
                json!({ "kind": "beta", "alpha": 2, "beta": 2, "low": 1.1, "high": 1.1 }),
                format!("{d}.high"),
                "greater than low",
            ),
            (
                "wheel_radius",
                json!({ "kind": "gamma", "shape": 0, "scale": 0.1 }),
                format!("{d}.shape"),
                "greater than 0",
            ),
            (
                "wheel_radius",
                json!({ "kind": "gamma", "shape": 2, "scale": -0.1 }),
                format!("{d}.scale"),
                "greater than 0",
            ),
            (
                "wheel_radius",
                json!({ "kind": "gamma", "shape": 2, "scale": 0.1, "low": -0.5 }),
                d.to_string(),
                "domain",
            ),
            (
                "wheel_radius",
                json!({ "kind": "triangular", "low": 0.9, "mode": 1.2, "high": 1.1 }),
                format!("{d}.mode"),
                "[low, high]",
            ),
            (
                "wheel_radius",
                json!({ "kind": "truncated_normal", "mean": 1, "std": 0.1, "low": 1.2, "high": 1.0 }),
                format!("{d}.high"),
                "greater than low",
            ),
            // Bounds 50 std above the mean keep about 1e-545 of the parent's probability.
            (
                "wheel_radius",
                json!({ "kind": "truncated_normal", "mean": 1, "std": 0.01, "low": 1.5, "high": 1.6 }),
                d.to_string(),
                "1e-12",
            ),
            ("wheel_radius", json!({ "kind": "weibull", "shape": 2 }), format!("{d}.kind"), "truncated_normal"),
        ];
        for (p, dist, path, words) in cases {
            let (got, message) = refused(p, dist.clone());
            assert_eq!(got, path, "{dist}: {message}");
            assert!(message.contains(words), "{dist}: {message}");
        }
    }
}

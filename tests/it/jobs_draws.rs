//! A solver's own surrogate `draws` and `seed`: validated with their paths, left out of the normalised spec
//! when not given, and each solver's QoI distributions drawn as many times as it says.

use gearuq::jobs::{self, JobControl, Limits};
use serde_json::{json, Value};

const UNCERTAIN: &str =
    r#"[{ "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.05 } }]"#;

fn spec_with(solvers: Value, draws: Option<u64>) -> Value {
    let mut spec = json!({
        "time": { "mesh_periods": 20, "steps_per_period": 50 },
        "uncertain": serde_json::from_str::<Value>(UNCERTAIN).unwrap(),
        "solvers": solvers,
        "quantities": [{ "output": "dte", "statistic": "rms" }],
        "outputs": ["x1"]
    });
    if let Some(d) = draws {
        spec["draws"] = json!(d);
    }
    spec
}

fn refused(spec: &Value) -> Vec<(String, String)> {
    let errors = jobs::validate_value(spec, &Limits::default()).expect_err("the spec is refused");
    errors.into_iter().map(|e| (e.path, e.message)).collect()
}

#[test]
fn solver_draws_and_seed_are_kept_and_a_spec_without_them_normalises_as_before() {
    let spec = jobs::validate_value(
        &spec_with(
            json!([{ "method": "pc", "order": 2, "draws": 500 },
                   { "method": "collocation", "nodes": 3, "draws": 1500, "seed": 3 },
                   { "method": "adaptive", "seed": 9 }]),
            None,
        ),
        &Limits::default(),
    )
    .unwrap();
    let own: Vec<_> = spec.solvers.iter().map(|s| s.surrogate_draws()).collect();
    assert_eq!(own, [(Some(500), None), (Some(1500), Some(3)), (None, Some(9))]);
    let normalised = serde_json::to_value(&spec).unwrap();
    assert_eq!(normalised["solvers"][0], json!({ "method": "pc", "order": 2, "label": "pc-2", "draws": 500 }));
    assert_eq!(normalised["solvers"][2]["seed"], 9);
    // The normalised spec round-trips through the store's serde form.
    assert_eq!(serde_json::from_value::<jobs::JobSpec>(normalised).unwrap(), spec);

    // Without them, the solvers' normalised objects carry neither key: the form (and its hash) is unchanged.
    let plain = jobs::validate_value(
        &spec_with(json!([{ "method": "pc", "order": 2 }, { "method": "collocation", "nodes": 3 }]), None),
        &Limits::default(),
    )
    .unwrap();
    let normalised = serde_json::to_value(&plain).unwrap();
    assert_eq!(
        normalised["solvers"],
        json!([{ "method": "pc", "order": 2, "label": "pc-2" }, { "method": "collocation", "nodes": 3, "label": "collocation-3" }])
    );
    assert_eq!(normalised["draws"], 20_000);
}

#[test]
fn bad_solver_draws_and_seeds_are_refused_with_their_paths() {
    let errors = refused(&spec_with(
        json!([{ "method": "pc", "order": 2, "draws": 5 },
               { "method": "collocation", "nodes": 3, "draws": "many" },
               { "method": "mc", "samples": 100, "draws": 1000 },
               { "method": "adaptive", "seed": -1 },
               { "method": "stability", "draws": 1000 },
               { "method": "pc", "order": 1, "draws": 2_000_000, "label": "big" }]),
        Some(1000),
    ));
    let message = |path: &str| -> &str {
        &errors.iter().find(|(p, _)| p == path).unwrap_or_else(|| panic!("{path} missing from {errors:?}")).1
    };
    assert!(message("solvers[0].draws").contains("from 100 to 1000000; got 5"), "{errors:?}");
    assert!(message("solvers[1].draws").contains("not a string"), "{errors:?}");
    assert!(message("solvers[2].draws").contains("from its samples"), "{errors:?}");
    assert!(message("solvers[3].seed").contains("whole number"), "{errors:?}");
    assert!(message("solvers[4].draws").contains("unknown field"), "{errors:?}");
    assert!(message("solvers[5].draws").contains("got 2000000"), "{errors:?}");
    assert_eq!(errors.len(), 6, "{errors:?}");
}

#[test]
fn each_solver_draws_its_own_count_and_the_others_the_jobs() {
    let spec = jobs::validate_value(
        &spec_with(
            json!([{ "method": "pc", "order": 2, "draws": 300, "label": "a" },
                   { "method": "pc", "order": 2, "draws": 700, "seed": 5, "label": "b" },
                   { "method": "collocation", "nodes": 3 },
                   { "method": "mc", "samples": 50, "seed": 1 }]),
            Some(1000),
        ),
        &Limits::default(),
    )
    .unwrap();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let result = jobs::run_job(&spec, "draws", &JobControl::local(&|_| {}, &cancel)).unwrap();
    let rms: Vec<_> = result.solvers.iter().map(|s| s.quantities.as_ref().unwrap()["rms(dte)"].clone()).collect();
    let draws: Vec<u64> = rms.iter().map(|q| q.draws).collect();
    assert_eq!(draws, [300, 700, 1000, 50]);
    let from: Vec<&str> = rms.iter().map(|q| q.from.as_str()).collect();
    assert_eq!(from, ["surrogate", "surrogate", "surrogate", "samples"]);
    // The moments come from the method's rule, not the draws: the two pc-2 agree bit for bit; their
    // distributions, from other draws, do not.
    assert_eq!((rms[0].mean, rms[0].std), (rms[1].mean, rms[1].std));
    assert_ne!(rms[0].quantiles, rms[1].quantiles);
}

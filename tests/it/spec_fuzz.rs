//! The spec parser and validator never panic, whatever the bytes or JSON shape, and what they accept is a
//! fixed point: a normalised spec validates to itself. The generators know every method and every key of
//! `src/jobs/spec.rs`, so validation reaches each method's checks and limits.

use gearuq::jobs::{parse_spec, validate_value, Limits};
use std::collections::BTreeSet;

use gearuq::model::{Parameter, Variability, COORDINATES};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::TestRunner;
use serde_json::{json, Map, Value};

/// The methods, and one the validator does not know.
const METHODS: &[&str] = &["pc", "mc", "collocation", "adaptive", "stability", "magic"];
/// Every key of every solver (each method's own, plus the shared `method` and `label`).
const SOLVER_KEYS: &[&str] = &[
    "order",
    "samples",
    "seed",
    "sampling",
    "replicates",
    "draws",
    "nodes",
    "tolerance",
    "max_runs",
    "points",
    "sigmas",
    "scheme",
    "label",
];
/// Every top-level key of a spec.
const TOP_KEYS: &[&str] = &["name", "preset", "model", "time", "uncertain", "solvers", "outputs"];

/// The keys a method reads besides `method` and `label`.
fn own_keys(method: &str) -> &'static [&'static str] {
    match method {
        "pc" => &["order", "draws", "seed"],
        "mc" => &["samples", "seed", "sampling", "replicates"],
        "collocation" => &["nodes", "draws", "seed"],
        "adaptive" => &["tolerance", "max_runs", "draws", "seed"],
        "stability" => &["points", "sigmas", "scheme"],
        _ => &[],
    }
}

fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|n| json!(n)),
        any::<f64>().prop_filter("finite", |x| x.is_finite()).prop_map(|x| json!(x)),
        prop_oneof![
            prop::sample::select(METHODS).prop_map(str::to_string),
            prop::sample::select(&["normal", "uniform", "exact", "newmark", "guerine2015"][..])
                .prop_map(str::to_string),
            Just("wheel_radius".to_string()),
            Just("x1".to_string()),
            ".{0,12}"
        ]
        .prop_map(Value::String),
    ];
    leaf.prop_recursive(5, 64, 8, |inner| {
        let keys = prop_oneof![
            Just("method".to_string()),
            prop::sample::select(SOLVER_KEYS).prop_map(str::to_string),
            prop::sample::select(TOP_KEYS).prop_map(str::to_string),
            prop::sample::select(&["kind", "mean", "std", "low", "high", "parameter", "distribution"][..])
                .prop_map(str::to_string),
            prop::sample::select(&["mesh_periods", "steps_per_period"][..]).prop_map(str::to_string),
            "[a-z_]{1,8}"
        ];
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::btree_map(keys, inner, 0..5).prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// A spec with its top-level fields drawn from arbitrary JSON, so validation goes deep.
fn spec_shaped() -> impl Strategy<Value = Value> {
    (json_value(), json_value(), json_value(), json_value(), json_value()).prop_map(|(u, s, t, m, o)| {
        json!({ "uncertain": [ { "parameter": "wheel_radius", "distribution": u } ], "solvers": [s], "time": t, "model": m, "outputs": o })
    })
}

/// A value for a solver key: mostly within its limits (or at one), sometimes anything.
fn solver_value(key: &'static str) -> BoxedStrategy<Value> {
    fn whole(usual: std::ops::Range<u64>, edges: &'static [u64]) -> BoxedStrategy<Value> {
        prop_oneof![4 => usual.prop_map(|n| json!(n)), 1 => prop::sample::select(edges).prop_map(|n| json!(n))].boxed()
    }
    let near = match key {
        "order" => whole(0..9, &[16, 17, 40]),
        "samples" => whole(2..3_000, &[0, 1, 10_000_001]),
        "seed" => any::<u64>().prop_map(|n| json!(n)).boxed(),
        "draws" => whole(100..30_000, &[0, 99, 1_000_000, 1_000_001]),
        "sampling" => {
            prop::sample::select(&["random", "lhs", "sobol", "sobol", "halton"][..]).prop_map(|s| json!(s)).boxed()
        }
        "replicates" => whole(2..20, &[0, 1, 16, 10_000_001]),
        "nodes" => whole(1..10, &[0, 4096, 4097]),
        "tolerance" => prop_oneof![
            4 => (1e-6f64..0.5).prop_map(|x| json!(x)),
            1 => prop::sample::select(&[0.0, 1e-9, 1e-8, 0.5, 0.6][..]).prop_map(|x| json!(x)),
        ]
        .boxed(),
        "max_runs" => whole(500..50_000, &[0, 1, 100, 1_000_001]),
        "points" => whole(2..300, &[0, 1, 100_001, 100_002]),
        "sigmas" => {
            prop_oneof![4 => (0.1f64..10.0).prop_map(|x| json!(x)), 1 => (-1.0f64..12.0).prop_map(|x| json!(x))].boxed()
        }
        "scheme" => prop::sample::select(&["exact", "newmark", "newmark", "rk4"][..]).prop_map(|s| json!(s)).boxed(),
        "label" => prop_oneof![
            8 => "[a-z0-9-]{1,12}".prop_map(|s| json!(s)),
            1 => prop::sample::select(&["a", ""][..]).prop_map(|s| json!(s)),
            1 => Just(json!("l".repeat(65))),
        ]
        .boxed(),
        _ => unreachable!("not a solver key: {key}"),
    };
    prop_oneof![19 => near, 1 => json_value()].boxed()
}

/// A solver: a method (rarely none or an unknown one), most of its own keys, now and then another method's.
fn solver() -> impl Strategy<Value = Value> {
    let method = prop_oneof![
        19 => prop::sample::select(&METHODS[..5]).prop_map(Some),
        1 => prop_oneof![Just(None), Just(Some("magic"))],
    ];
    method.prop_flat_map(|method| {
        let own = method.map_or(&[][..], own_keys);
        let keys: Vec<BoxedStrategy<Option<(&'static str, Value)>>> = SOLVER_KEYS
            .iter()
            .map(|&key| {
                let p = if own.contains(&key) {
                    0.8
                } else if key == "label" {
                    0.4
                } else {
                    0.01
                };
                prop::option::weighted(p, solver_value(key).prop_map(move |v| (key, v))).boxed()
            })
            .collect();
        keys.prop_map(move |fields| {
            let mut map: Map<String, Value> = fields.into_iter().flatten().map(|(k, v)| (k.to_string(), v)).collect();
            if let Some(m) = method {
                map.insert("method".into(), json!(m));
            }
            Value::Object(map)
        })
    })
}

/// A distribution: normal or uniform on a parameter's usual scale (now and then too wide, or at a scale
/// outside the parameter's domain), or one of no known kind.
fn distribution() -> impl Strategy<Value = Value> {
    let scale = prop::sample::select(&[1.0, 1.0, 1e-3, 2e8][..]);
    prop_oneof![
        4 => (scale.clone(), 0.5f64..1.5, prop_oneof![9 => 0.001f64..0.09, 1 => -0.1f64..0.5])
            .prop_map(|(s, mean, std)| json!({ "kind": "normal", "mean": mean * s, "std": std * s })),
        4 => (scale, 0.5f64..1.5, prop_oneof![9 => 0.01f64..0.5, 1 => -0.1f64..0.01])
            .prop_map(|(s, low, width)| json!({ "kind": "uniform", "low": low * s, "high": (low + width) * s })),
        1 => json_value().prop_map(|kind| json!({ "kind": kind, "mean": 1.0, "std": 0.1 })),
    ]
}

/// An uncertain parameter: mostly one that may be uncertain, sometimes a fixed or an unknown one.
fn uncertain_entry() -> impl Strategy<Value = Value> {
    let uncertain: Vec<&'static str> = Parameter::ALL
        .iter()
        .filter(|p| matches!(p.variability(), Variability::Uncertain { .. }))
        .map(|p| p.name())
        .collect();
    let name = prop_oneof![
        18 => prop::sample::select(uncertain).prop_map(str::to_string),
        1 => prop::sample::select(Parameter::ALL).prop_map(|p| p.name().to_string()),
        1 => "[a-z_]{1,8}",
    ];
    (name, distribution())
        .prop_map(|(parameter, distribution)| json!({ "parameter": parameter, "distribution": distribution }))
}

/// A spec with every top-level key optional and each drawn near what validation accepts.
fn spec() -> impl Strategy<Value = Value> {
    let name = prop_oneof![9 => "[a-z ]{0,12}".prop_map(|s| json!(s)), 1 => Just(json!("n".repeat(201)))];
    let preset = prop_oneof![9 => Just(json!("guerine2015")), 1 => Just(json!("other"))];
    let model = prop::collection::btree_map(
        prop::sample::select(Parameter::ALL).prop_map(|p| p.name().to_string()),
        prop_oneof![9 => (0.5f64..2.0).prop_map(|x| json!(x)), 1 => (-1.0f64..0.0).prop_map(|x| json!(x))],
        0..3,
    )
    .prop_map(|m| json!(m));
    let count = |usual: std::ops::Range<u64>| prop_oneof![9 => usual, 1 => 0u64..2];
    let time = (prop::option::of(count(1..120)), prop::option::of(count(2..120))).prop_map(|(periods, steps)| {
        let mut t = Map::new();
        if let Some(p) = periods {
            t.insert("mesh_periods".into(), json!(p));
        }
        if let Some(s) = steps {
            t.insert("steps_per_period".into(), json!(s));
        }
        Value::Object(t)
    });
    let list = |item: BoxedStrategy<Value>| {
        prop_oneof![
            9 => prop::collection::vec(item.clone(), 1..3),
            1 => prop::collection::vec(item, 0..7),
        ]
        .prop_map(Value::Array)
    };
    let uncertain = list(uncertain_entry().boxed());
    let solvers = list(solver().boxed());
    let outputs = prop::collection::vec(
        prop_oneof![19 => prop::sample::select(&COORDINATES[..]).prop_map(|c| json!(c)), 1 => Just(json!("z9"))],
        0..5,
    )
    .prop_map(Value::Array);
    (
        prop::option::weighted(0.3, name),
        prop::option::weighted(0.3, preset),
        prop::option::weighted(0.3, model),
        prop::option::weighted(0.5, time),
        prop::option::weighted(0.98, uncertain),
        prop::option::weighted(0.98, solvers),
        prop::option::weighted(0.4, outputs),
    )
        .prop_map(|(name, preset, model, time, uncertain, solvers, outputs)| {
            let fields = [name, preset, model, time, uncertain, solvers, outputs];
            let map: Map<String, Value> =
                TOP_KEYS.iter().zip(fields).filter_map(|(k, v)| v.map(|v| (k.to_string(), v))).collect();
            Value::Object(map)
        })
}

/// The spec generator is worth its cases: in a fixed sample, every method is accepted, every solver key and
/// every top-level key appears in an accepted spec, and refusals come too.
#[test]
fn the_spec_generator_reaches_every_method_and_key() {
    let mut runner = TestRunner::deterministic();
    let strategy = spec();
    let (mut methods, mut keys, mut top) = (BTreeSet::new(), BTreeSet::new(), BTreeSet::new());
    let (mut accepted, mut refused) = (0, 0);
    for _ in 0..2000 {
        let v = strategy.new_tree(&mut runner).expect("a spec").current();
        if validate_value(&v, &Limits::default()).is_err() {
            refused += 1;
            continue;
        }
        accepted += 1;
        top.extend(v.as_object().unwrap().keys().cloned());
        for s in v["solvers"].as_array().unwrap() {
            methods.insert(s["method"].as_str().unwrap().to_string());
            keys.extend(s.as_object().unwrap().keys().cloned());
        }
    }
    for m in &METHODS[..5] {
        assert!(methods.contains(*m), "no accepted {m} solver in {accepted} accepted specs");
    }
    for k in SOLVER_KEYS {
        assert!(keys.contains(*k), "no accepted solver with {k} in {accepted} accepted specs");
    }
    for k in TOP_KEYS {
        assert!(top.contains(*k), "no accepted spec with {k} in {accepted} accepted specs");
    }
    assert!(accepted >= 200 && refused >= 200, "{accepted} accepted, {refused} refused");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn parse_spec_never_panics_on_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_spec(&bytes, &Limits::default());
    }

    #[test]
    fn validate_never_panics_on_any_json(v in json_value()) {
        let _ = validate_value(&v, &Limits::default());
    }

    #[test]
    fn validate_never_panics_on_spec_shaped_json(v in spec_shaped()) {
        match validate_value(&v, &Limits::default()) {
            Ok(spec) => prop_assert!(!spec.solvers.is_empty()),
            Err(errors) => prop_assert!(!errors.is_empty()),
        }
    }

    #[test]
    fn an_accepted_spec_validates_to_itself(v in spec()) {
        match validate_value(&v, &Limits::default()) {
            Ok(spec) => {
                prop_assert!(!spec.solvers.is_empty());
                let again = validate_value(&serde_json::to_value(&spec).unwrap(), &Limits::default());
                prop_assert_eq!(again, Ok(spec));
            }
            Err(errors) => prop_assert!(!errors.is_empty()),
        }
    }
}

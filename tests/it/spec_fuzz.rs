//! The spec parser and validator never panic, whatever the bytes or JSON shape.

use gearuq::jobs::{parse_spec, validate_value, Limits};
use proptest::prelude::*;
use serde_json::{json, Value};

fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|n| json!(n)),
        any::<f64>().prop_filter("finite", |x| x.is_finite()).prop_map(|x| json!(x)),
        prop_oneof![
            Just("pc".to_string()),
            Just("mc".to_string()),
            Just("collocation".to_string()),
            Just("normal".to_string()),
            Just("uniform".to_string()),
            Just("wheel_radius".to_string()),
            Just("x1".to_string()),
            ".{0,12}"
        ]
        .prop_map(Value::String),
    ];
    leaf.prop_recursive(5, 64, 8, |inner| {
        let keys = prop_oneof![
            Just("method".to_string()),
            Just("order".to_string()),
            Just("samples".to_string()),
            Just("seed".to_string()),
            Just("nodes".to_string()),
            Just("label".to_string()),
            Just("kind".to_string()),
            Just("mean".to_string()),
            Just("std".to_string()),
            Just("low".to_string()),
            Just("high".to_string()),
            Just("parameter".to_string()),
            Just("distribution".to_string()),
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
}

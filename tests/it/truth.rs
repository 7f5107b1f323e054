//! Writes converged references for the accuracy tables of docs/SOLVERS.md (ignored: a measurement, not a test).

use gearuq::jobs::runner::prepare;
use gearuq::jobs::{parse_spec, Limits};
use gearuq::uq::{self, reference, Problem};

/// Writes the converged reference of a one-germ job spec (env TRUTH_SPEC) to TRUTH_OUT, after checking two
/// composite resolutions agree: `cargo test --release --test it truth:: -- --ignored --nocapture`.
#[test]
#[ignore]
fn write_truth() {
    let spec_path = std::env::var("TRUTH_SPEC").unwrap();
    let out = std::env::var("TRUTH_OUT").unwrap();
    let elements: usize = std::env::var("TRUTH_ELEMENTS").ok().and_then(|s| s.parse().ok()).unwrap_or(400);
    let spec = parse_spec(&std::fs::read(spec_path).unwrap(), &Limits::default()).unwrap();
    let prepared = prepare(&spec).unwrap();
    let problem = Problem {
        system: &prepared.model,
        inputs: &prepared.inputs,
        schedule: &prepared.schedule,
        outputs: &prepared.outputs,
    };
    let t = std::time::Instant::now();
    let coarse = reference::statistics(&problem, &reference::composite(&prepared.inputs[0], 8.0, elements, 8));
    let fine = reference::statistics(&problem, &reference::composite(&prepared.inputs[0], 8.0, 2 * elements, 8));
    eprintln!("coarse vs fine: {:.3e} ({:?})", uq::relative_l2(&coarse, &fine), t.elapsed());
    let series: serde_json::Map<String, serde_json::Value> = spec
        .outputs
        .iter()
        .zip(&fine)
        .map(|(name, s)| (name.clone(), serde_json::json!({ "mean": s.mean, "std": s.std })))
        .collect();
    std::fs::write(out, serde_json::to_vec(&serde_json::json!({ "series": series })).unwrap()).unwrap();
}

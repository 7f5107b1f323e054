//! Speed sweeps end to end: the curve through `gearuq run` and through the service (split over workers, equal
//! bit for bit), a point past the stability limit kept as diverged, cancel between points, the CSV, and every
//! refusal with its field path.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use gearuq::jobs::{self, JobControl, Limits, RunError};
use serde_json::{json, Value};

use crate::common::{config, run_cli, TestServer};

/// A small sweep: 4 speeds on a 10-period grid, Monte Carlo and collocation.
fn sweep_spec() -> Value {
    json!({
        "name": "sweep",
        "time": { "mesh_periods": 10, "steps_per_period": 40 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } } ],
        "solvers": [ { "method": "mc", "samples": 300, "seed": 5 }, { "method": "collocation", "nodes": 5 } ],
        "sweep": { "parameter": "motor_speed_rpm", "from": 1000, "to": 3000, "points": 4 }
    })
}

fn parse(spec: &Value) -> jobs::JobSpec {
    jobs::validate_value(spec, &Limits::default()).unwrap_or_else(|e| panic!("{e:?}"))
}

#[test]
fn a_sweep_keeps_default_quantities_per_point_with_the_gears_resonances() {
    let spec = parse(&json!({
        "time": { "mesh_periods": 10, "steps_per_period": 40 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.02 } } ],
        "solvers": [ { "method": "collocation", "nodes": 4 } ],
        "sweep": { "parameter": "motor_speed_rpm", "from": 500, "to": 6000, "points": 12, "spacing": "log" }
    }));
    let labels: Vec<&str> = spec.quantities.iter().map(|q| q.label.as_str()).collect();
    assert_eq!(labels, ["rms(dte)", "dynamic_factor"]);
    let cancel = AtomicBool::new(false);
    let result = jobs::run_job(&spec, "j", &JobControl::local(&|_| {}, &cancel)).unwrap();
    assert!(result.t.is_empty());
    let sweep = result.solvers[0].sweep.as_ref().unwrap();
    assert_eq!(sweep.values.len(), 12);
    assert!((sweep.values[11] - 6000.0).abs() < 1e-9 && sweep.values[0] == 500.0);
    // Log spacing: a constant ratio.
    let ratio = sweep.values[1] / sweep.values[0];
    assert!(sweep.values.windows(2).all(|w| (w[1] / w[0] - ratio).abs() < 1e-12), "{:?}", sweep.values);
    let rms = &sweep.quantities["rms(dte)"];
    assert_eq!(rms.quantiles.keys().collect::<Vec<_>>(), ["0.01", "0.05", "0.25", "0.5", "0.75", "0.95", "0.99"]);
    for (k, m) in rms.mean.iter().enumerate() {
        let (m, s) = (m.unwrap(), rms.std[k].unwrap());
        assert!(m > 0.0 && s > 0.0 && m < 1e-4, "point {k}: {m} {s}");
        let (q05, q95) = (rms.quantiles["0.05"][k].unwrap(), rms.quantiles["0.95"][k].unwrap());
        assert!(q05 < q95, "point {k}");
    }
    // The dynamic factor is the peak mesh load over the static one: above 1 at every speed.
    assert!(sweep.quantities["dynamic_factor"].mean.iter().all(|d| d.unwrap() > 1.0));
    // The nominal gear's frequencies do not depend on the speed; the mesh frequency does (40 teeth).
    let modes = [0.0, 166.8, 226.5, 254.0, 283.1, 420.9, 644.3, 2724.7];
    for (k, f) in sweep.natural_frequencies_hz.iter().enumerate() {
        assert!(f.iter().zip(modes).all(|(a, b)| (a - b).abs() < 0.05), "{f:?}");
        assert!((sweep.mesh_frequency_hz[k] - sweep.values[k] * 40.0 / 60.0).abs() < 1e-9);
    }
    // The mesh mode meets the mesh frequency at 60 * 2724.7 / 40 = 4087 rpm, its second harmonic at half that.
    let mesh_mode: Vec<(u32, f64)> =
        sweep.resonances.iter().filter(|r| r.mode == 7).map(|r| (r.harmonic, r.value)).collect();
    assert_eq!(mesh_mode.len(), 3, "{:?}", sweep.resonances);
    assert!(mesh_mode.iter().any(|&(h, v)| h == 1 && (v - 4087.0).abs() < 1.0), "{mesh_mode:?}");
    assert!(sweep.resonances.iter().all(|r| (500.0..=6000.0).contains(&r.value)));
}

#[test]
fn a_point_in_the_unstable_band_is_diverged_and_the_others_are_kept() {
    let spec = parse(&json!({
        // The unstable mode grows about 2.5 times every 20 mesh periods: 400 periods take it past ten times the
        // static deflection (the divergence rule) from the start-up transient's size.
        "time": { "mesh_periods": 400, "steps_per_period": 50 },
        "uncertain": [ { "parameter": "wheel_radius", "distribution": { "kind": "normal", "mean": 1.0, "std": 0.002 } } ],
        "solvers": [ { "method": "collocation", "nodes": 3 }, { "method": "mc", "samples": 16, "seed": 2 } ],
        "sweep": { "parameter": "motor_speed_rpm", "values": [3000, 4090, 5000] }
    }));
    let cancel = AtomicBool::new(false);
    let result = jobs::run_job(&spec, "j", &JobControl::local(&|_| {}, &cancel)).unwrap();
    for s in &result.solvers {
        let sweep = s.sweep.as_ref().unwrap();
        assert_eq!(sweep.diverged, [false, true, false], "{}", s.label);
        for q in sweep.quantities.values() {
            assert!(q.mean[1].is_none() && q.std[1].is_none() && q.quantiles.values().all(|v| v[1].is_none()));
            assert!(q.mean[0].is_some_and(f64::is_finite) && q.mean[2].is_some_and(f64::is_finite));
        }
        // The warning names the point and the samples.
        let w = s.warnings.iter().find(|w| w.contains("diverged")).unwrap_or_else(|| panic!("{:?}", s.warnings));
        assert!(w.starts_with("motor_speed_rpm = 4090: diverged: "), "{w}");
        assert!(w.contains("wheel_radius"), "{w}");
    }
    // A diverged point is null in the JSON, and the result has neither `t` nor `series`.
    let json = serde_json::to_value(&result).unwrap();
    assert!(json.get("t").is_none() && json["solvers"][0].get("series").is_none(), "{json}");
    assert!(json["solvers"][0]["sweep"]["quantities"]["rms(dte)"]["mean"][1].is_null());
    assert!(result.is_finite());
}

#[test]
fn cancel_stops_a_sweep_between_points() {
    let mut spec = sweep_spec();
    spec["sweep"] = json!({ "parameter": "motor_speed_rpm", "from": 1000, "to": 3000, "points": 200 });
    let spec = parse(&spec);
    let cancel = AtomicBool::new(false);
    let reports = std::sync::Mutex::new(Vec::new());
    let on_progress = |f: f64| {
        reports.lock().unwrap().push(f);
        if f > 0.0 {
            cancel.store(true, Ordering::Relaxed);
        }
    };
    let outcome = jobs::run_job(&spec, "j", &JobControl::local(&on_progress, &cancel));
    assert_eq!(outcome.unwrap_err(), RunError::Cancelled);
    // Progress counts finished points: the first report is a few points of 200, and it stopped well short.
    let reports = reports.lock().unwrap();
    assert!(reports[0] > 0.0 && reports[0] <= 4.0 / 200.0, "{reports:?}");
    assert!(reports.iter().all(|&f| f < 0.5), "{reports:?}");
}

#[test]
fn bad_sweeps_are_refused_with_their_field_paths() {
    let cases: Vec<(Value, &str, &str)> = vec![
        (json!({ "parameter": "warp_speed", "from": 1, "to": 2, "points": 3 }), "sweep.parameter", "unknown"),
        (json!({ "parameter": "wheel_radius", "from": 0.9, "to": 1.1, "points": 3 }), "sweep.parameter", "uncertain"),
        (json!({ "parameter": "motor_speed_rpm", "from": 500, "to": 600, "points": 1 }), "sweep.points", "from 2"),
        (json!({ "parameter": "motor_speed_rpm", "from": 500, "to": 600, "points": 1001 }), "sweep.points", "to 1000"),
        (json!({ "parameter": "motor_speed_rpm", "from": 500, "to": 600 }), "sweep.points", "required"),
        (json!({ "parameter": "motor_speed_rpm", "values": [500] }), "sweep.values", "2 to 1000"),
        (json!({ "parameter": "motor_speed_rpm", "values": [500, -3] }), "sweep.values[1]", "greater than 0"),
        (
            json!({ "parameter": "motor_speed_rpm", "from": 0, "to": 600, "points": 3, "spacing": "log" }),
            "sweep.from",
            "log",
        ),
        (
            json!({ "parameter": "rayleigh_alpha", "from": 10, "to": -1, "points": 3, "spacing": "log" }),
            "sweep.to",
            "log",
        ),
        (json!({ "parameter": "motor_speed_rpm", "from": 0, "to": 600, "points": 3 }), "sweep", "motor_speed_rpm = 0"),
        (json!({ "parameter": "teeth_pinion", "from": 30, "to": 40, "points": 4 }), "sweep", "whole number"),
        (
            json!({ "parameter": "motor_speed_rpm", "from": 5, "to": 6, "points": 3, "spacing": "cubic" }),
            "sweep.spacing",
            "linear",
        ),
        (json!({ "parameter": "motor_speed_rpm", "values": [1, 2], "from": 1 }), "sweep", "not both"),
        (
            json!({ "parameter": "motor_speed_rpm", "from": 1, "to": 2, "points": 2, "step": 1 }),
            "sweep.step",
            "unknown",
        ),
        (json!({ "from": 1, "to": 2, "points": 2 }), "sweep.parameter", "required"),
    ];
    for (sweep, path, words) in cases {
        let mut spec = sweep_spec();
        spec["sweep"] = sweep.clone();
        let errors = jobs::validate_value(&spec, &Limits::default()).unwrap_err();
        let hit = errors.iter().find(|e| e.path == path).unwrap_or_else(|| panic!("{sweep}: no {path} in {errors:?}"));
        assert!(hit.message.contains(words), "{sweep}: {}", hit.message);
    }
    // What a sweep cannot carry, and a budget that counts every point.
    let mut spec = sweep_spec();
    spec["solvers"] = json!([{ "method": "stability" }]);
    spec["outputs"] = json!(["x1"]);
    spec["sensitivity"] = json!(true);
    let paths: Vec<String> =
        jobs::validate_value(&spec, &Limits::default()).unwrap_err().into_iter().map(|e| e.path).collect();
    for p in ["solvers[0].method", "outputs", "sensitivity"] {
        assert!(paths.iter().any(|x| x == p), "{p} missing from {paths:?}");
    }
    let mut spec = sweep_spec();
    spec["solvers"] = json!([{ "method": "mc", "samples": 100000 }]);
    spec["time"] = json!({ "mesh_periods": 100, "steps_per_period": 100 });
    spec["sweep"] = json!({ "parameter": "motor_speed_rpm", "from": 1000, "to": 3000, "points": 100 });
    let errors = jobs::validate_value(&spec, &Limits::default()).unwrap_err();
    assert!(errors.iter().any(|e| e.message.contains("max_sample_steps")), "{errors:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_split_sweep_equals_gearuq_run_bit_for_bit_and_refuses_bad_ones_over_http() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let server = TestServer::start(config(&db)).await;
    let spec = sweep_spec();
    let id = server.submit_ok(&spec).await;
    let done = server.wait_for(&id, &["succeeded", "failed"], Duration::from_secs(120)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["spec"]["quantities"][1]["label"], "dynamic_factor");
    let (_, result) = server.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert!(result.get("t").is_none(), "{result}");
    let cli = run_cli(&spec, dir.path());
    for (a, b) in result["solvers"].as_array().unwrap().iter().zip(cli["solvers"].as_array().unwrap()) {
        assert!(a.get("series").is_none(), "{a}");
        // serde_json writes the shortest text that reads back as the same f64: equal text is equal bits.
        assert_eq!(a["sweep"], b["sweep"], "solver {}", a["label"]);
        assert_eq!(a["sweep"]["values"].as_array().unwrap().len(), 4);
    }
    // Each point was a unit of work of its own, done once; its stored result freed once the job ended.
    let rows = point_rows(&crate::common::database_url(&db), &id).await;
    assert_eq!(rows, (0..4).map(|k| (k, "done".to_string(), 1, false)).collect::<Vec<_>>());

    // The CSV: one row per point.
    let csv = server.client.get(server.url(&format!("/v1/jobs/{id}/result.csv"))).send().await.unwrap();
    assert_eq!(csv.status(), 200);
    let csv = csv.text().await.unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5, "{csv}");
    assert!(
        lines[0].starts_with("motor_speed_rpm,mc-300.diverged,mc-300.rms(dte).mean,mc-300.rms(dte).std,"),
        "{}",
        lines[0]
    );
    assert!(lines[1].starts_with("1e3,0e0,"), "{}", lines[1]);

    // A refused sweep names its field in the problem+json.
    let mut bad = sweep_spec();
    bad["sweep"]["parameter"] = json!("wheel_radius");
    let r = server.submit(&bad).await;
    assert_eq!(r.status(), 422);
    let problem: Value = r.json().await.unwrap();
    assert!(problem["errors"].as_array().unwrap().iter().any(|e| e["path"] == "sweep.parameter"), "{problem}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_sweep_is_cancelled_between_points() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let mut c = config(&db);
    c.workers = Some(1);
    let server = TestServer::start(c).await;
    let mut spec = sweep_spec();
    spec["time"] = json!({ "mesh_periods": 100, "steps_per_period": 100 });
    spec["sweep"] = json!({ "parameter": "motor_speed_rpm", "from": 1000, "to": 3000, "points": 400 });
    let id = server.submit_ok(&spec).await;
    server.wait_for(&id, &["running"], Duration::from_secs(20)).await;
    // Wait until a point or two are in, so the cancel lands between points of a sweep under way.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while server.get_json(&format!("/v1/jobs/{id}")).await.1["progress"].as_f64().unwrap() == 0.0 {
        assert!(std::time::Instant::now() < deadline, "no point finished");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let r = server.client.post(server.url(&format!("/v1/jobs/{id}/cancel"))).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let job = server.wait_for(&id, &["cancelled", "succeeded", "failed"], Duration::from_secs(30)).await;
    assert_eq!(job["status"], "cancelled", "{job}");
    let rows = point_rows(&crate::common::database_url(&db), &id).await;
    let done = rows.iter().filter(|r| r.1 == "done").count();
    assert!((1..400).contains(&done), "{done} points done");
    server.stop().await;
}

/// The sweep-point rows of a job: (point, status, attempts, result kept).
async fn point_rows(url: &str, job: &str) -> Vec<(i64, String, i64, bool)> {
    let sql = format!(
        "SELECT block, status, attempts, moments IS NOT NULL FROM mc_batches WHERE job_id = $1 AND solver = {} \
         ORDER BY block",
        gearuq::store::SWEEP_POINTS
    );
    if url.starts_with("sqlite:") {
        let pool = sqlx::SqlitePool::connect(url).await.unwrap();
        sqlx::query_as(&sql.replace("$1", "?")).bind(job).fetch_all(&pool).await.unwrap()
    } else {
        let pool = sqlx::PgPool::connect(url).await.unwrap();
        let rows: Vec<(i32, String, i32, bool)> =
            sqlx::query_as(&sql.replace("$1", "$1::uuid")).bind(job).fetch_all(&pool).await.unwrap();
        rows.into_iter().map(|(b, s, a, m)| (b as i64, s, a as i64, m)).collect()
    }
}

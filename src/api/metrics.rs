//! Prometheus metrics, rendered by hand in the text exposition format.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use crate::store::Counts;

/// Upper bounds of the solver duration histogram, s.
const BUCKETS: [f64; 12] = [0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0];

#[derive(Default, Clone)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    count: u64,
    sum: f64,
}

/// The service's counters.
#[derive(Default)]
pub struct Metrics {
    /// Jobs accepted.
    pub submitted: AtomicU64,
    /// Submissions refused (invalid spec, queue full, ...).
    pub refused: AtomicU64,
    /// Jobs a worker is running now.
    pub running_here: AtomicU64,
    solver_seconds: Mutex<BTreeMap<String, Histogram>>,
}

impl Metrics {
    /// Records one solver's wall time.
    pub fn observe_solver(&self, method: &str, seconds: f64) {
        let mut map = self.solver_seconds.lock().expect("metrics lock");
        let h = map.entry(method.to_string()).or_default();
        for (i, b) in BUCKETS.iter().enumerate() {
            if seconds <= *b {
                h.counts[i] += 1;
            }
        }
        h.count += 1;
        h.sum += seconds;
    }

    /// The exposition text.
    pub fn render(&self, counts: &Counts) -> String {
        let mut out = String::new();
        out.push_str("# HELP gearuq_jobs Jobs in the store by status.\n# TYPE gearuq_jobs gauge\n");
        let mut queued = 0;
        for (status, n) in &counts.by_status {
            let _ = writeln!(out, "gearuq_jobs{{status=\"{}\"}} {n}", status.as_str());
            if status.as_str() == "queued" {
                queued = *n;
            }
        }
        let _ = writeln!(out, "# HELP gearuq_queue_depth Jobs waiting for a worker.\n# TYPE gearuq_queue_depth gauge");
        let _ = writeln!(out, "gearuq_queue_depth {queued}");
        let _ = writeln!(
            out,
            "# HELP gearuq_jobs_submitted_total Jobs accepted by this process.\n# TYPE gearuq_jobs_submitted_total counter\ngearuq_jobs_submitted_total {}",
            self.submitted.load(Ordering::Relaxed)
        );
        let _ = writeln!(
            out,
            "# HELP gearuq_submissions_refused_total Submissions refused by this process.\n# TYPE gearuq_submissions_refused_total counter\ngearuq_submissions_refused_total {}",
            self.refused.load(Ordering::Relaxed)
        );
        let _ = writeln!(
            out,
            "# HELP gearuq_workers_busy Jobs running in this process.\n# TYPE gearuq_workers_busy gauge\ngearuq_workers_busy {}",
            self.running_here.load(Ordering::Relaxed)
        );
        out.push_str(
            "# HELP gearuq_solver_duration_seconds Wall time of each solver run.\n# TYPE gearuq_solver_duration_seconds histogram\n",
        );
        let map = self.solver_seconds.lock().expect("metrics lock").clone();
        for (method, h) in map {
            for (b, c) in BUCKETS.iter().zip(h.counts) {
                let _ = writeln!(out, "gearuq_solver_duration_seconds_bucket{{method=\"{method}\",le=\"{b}\"}} {c}");
            }
            let _ =
                writeln!(out, "gearuq_solver_duration_seconds_bucket{{method=\"{method}\",le=\"+Inf\"}} {}", h.count);
            let _ = writeln!(out, "gearuq_solver_duration_seconds_sum{{method=\"{method}\"}} {}", h.sum);
            let _ = writeln!(out, "gearuq_solver_duration_seconds_count{{method=\"{method}\"}} {}", h.count);
        }
        out
    }
}

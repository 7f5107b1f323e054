//! Result views: output selection, downsampling, CSV, and the in-memory cache of decoded results.

use std::collections::{HashMap, VecDeque};
use std::fmt::Write;
use std::sync::{Arc, Mutex, OnceLock};

use axum::body::Bytes;
use axum::http::{header, HeaderMap, HeaderValue, Response};
use sha2::{Digest, Sha256};
use uuid::Uuid;

use super::error::ApiError;
use crate::jobs::{JobResult, SeriesResult};
use crate::model::OUTPUTS;

/// How a client wants a result: some outputs, at most some points.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResultView {
    /// Coordinates to keep (all when `None`).
    pub outputs: Option<Vec<String>>,
    /// Most time points to return (stride downsampling; all when `None`).
    pub max_points: Option<usize>,
}

impl ResultView {
    /// Reads `outputs=x1,y1` and `max_points=N` from query pairs; unknown parameters are refused.
    pub fn from_query(pairs: &[(String, String)]) -> Result<ResultView, ApiError> {
        let mut view = ResultView::default();
        for (key, value) in pairs {
            match key.as_str() {
                "outputs" => {
                    let names: Vec<String> =
                        value.split(',').map(str::trim).filter(|s| !s.is_empty()).map(str::to_owned).collect();
                    if names.is_empty() {
                        return Err(ApiError::bad_field("outputs", "must list at least one output"));
                    }
                    if let Some(bad) = names.iter().find(|n| !OUTPUTS.contains(&n.as_str())) {
                        return Err(ApiError::bad_field(
                            "outputs",
                            format!("unknown output {bad:?}; expected some of {}", OUTPUTS.join(",")),
                        ));
                    }
                    view.outputs = Some(names);
                }
                "max_points" => match value.parse::<usize>() {
                    Ok(n) if n >= 2 => view.max_points = Some(n),
                    _ => {
                        return Err(ApiError::bad_field(
                            "max_points",
                            format!("must be a whole number of at least 2, not {value:?}"),
                        ))
                    }
                },
                other => {
                    return Err(ApiError::bad_field(other, "unknown query parameter; expected outputs, max_points"))
                }
            }
        }
        Ok(view)
    }

    /// Whether the view is the whole result.
    pub fn is_whole(&self) -> bool {
        self.outputs.is_none() && self.max_points.is_none()
    }

    /// The result as this view shows it.
    pub fn apply(&self, result: &JobResult) -> Result<JobResult, ApiError> {
        if let Some(outputs) = &self.outputs {
            // Every solver's series, not the first one's: a stability solver has none, and may come first.
            let mut computed: Vec<&String> = Vec::new();
            for name in result.solvers.iter().flat_map(|s| s.series.keys()) {
                if !computed.contains(&name) {
                    computed.push(name);
                }
            }
            if let Some(missing) = outputs.iter().find(|o| !computed.contains(o)) {
                let list: Vec<&str> = computed.iter().map(|s| s.as_str()).collect();
                return Err(ApiError::bad_field(
                    "outputs",
                    format!("{missing} was not computed by this job; it has {}", list.join(",")),
                ));
            }
        }
        let idx = self.max_points.map(|m| stride_indices(result.t.len(), m));
        let pick = |v: &Vec<f64>| match &idx {
            Some(idx) => idx.iter().filter_map(|&i| v.get(i).copied()).collect(),
            None => v.clone(),
        };
        let solvers = result
            .solvers
            .iter()
            .map(|s| {
                let series = s
                    .series
                    .iter()
                    .filter(|(name, _)| self.outputs.as_ref().is_none_or(|o| o.contains(name)))
                    .map(|(name, r)| {
                        (
                            name.clone(),
                            SeriesResult {
                                mean: pick(&r.mean),
                                std: pick(&r.std),
                                mean_stderr: r.mean_stderr.as_ref().map(pick),
                                std_stderr: r.std_stderr.as_ref().map(pick),
                            },
                        )
                    })
                    .collect();
                crate::jobs::SolverResult { series, ..s.without_series() }
            })
            .collect();
        Ok(JobResult { job_id: result.job_id.clone(), t: pick(&result.t), solvers })
    }
}

/// `Cache-Control` of a succeeded job's result, which never changes. Private: results will be per user.
pub const IMMUTABLE: &str = "private, max-age=31536000, immutable";

/// The codings the compression layer may apply; each gives a representation with its own ETag suffix.
const CODINGS: [&str; 3] = ["gzip", "br", "zstd"];

impl ResultView {
    /// The strong ETag of this view of job `id`'s result in `format` (`json`, `csv`): a hash of the result's
    /// identity (the job, whose result is stored once and never changes; the service version, which fixes
    /// how it is written) and of the view, with the outputs as a set (their order does not change the body).
    pub fn etag(&self, id: Uuid, format: &str) -> String {
        let mut outputs = self.outputs.clone().unwrap_or_default();
        outputs.sort();
        outputs.dedup();
        let identity = format!(
            "{id}\n{}\n{format}\n{}\n{}",
            env!("CARGO_PKG_VERSION"),
            outputs.join(","),
            self.max_points.map_or(String::new(), |m| m.to_string())
        );
        let digest = Sha256::digest(identity.as_bytes());
        let hex: String = digest[..16].iter().map(|b| format!("{b:02x}")).collect();
        format!("\"{hex}\"")
    }
}

/// The entity tag in `If-None-Match` that names `etag` (in any of its codings), if one does: a 304 answers
/// with that tag, the validator of the representation the client holds. `*` matches any existing result.
pub fn if_none_match(headers: &HeaderMap, etag: &str) -> Option<HeaderValue> {
    let base = etag.trim_end_matches('"');
    for value in headers.get_all(header::IF_NONE_MATCH) {
        let Ok(list) = value.to_str() else { continue };
        for tag in list.split(',').map(str::trim) {
            if tag == "*" {
                return HeaderValue::from_str(etag).ok();
            }
            // Weak comparison, as RFC 9110 asks of If-None-Match: W/ does not matter.
            let opaque = tag.strip_prefix("W/").unwrap_or(tag);
            let named = opaque == etag
                || CODINGS.iter().any(|c| opaque.strip_prefix(base).is_some_and(|rest| rest == format!("-{c}\"")));
            if named {
                return HeaderValue::from_str(opaque).ok();
            }
        }
    }
    None
}

/// Gives a compressed response's strong ETag the coding (`"abc"` becomes `"abc-gzip"`): each coding is a
/// different byte sequence, so it needs its own strong validator. Runs outside the compression layer.
pub async fn tag_coding<B>(mut response: Response<B>) -> Response<B> {
    let headers = response.headers_mut();
    let coding = headers.get(header::CONTENT_ENCODING).and_then(|v| v.to_str().ok()).map(str::to_owned);
    let etag = headers.get(header::ETAG).and_then(|v| v.to_str().ok()).map(str::to_owned);
    if let (Some(coding), Some(etag)) = (coding, etag) {
        if CODINGS.contains(&coding.as_str()) && etag.starts_with('"') && etag.ends_with('"') {
            let tagged = format!("{}-{coding}\"", etag.trim_end_matches('"'));
            if let Ok(v) = HeaderValue::from_str(&tagged) {
                headers.insert(header::ETAG, v);
            }
        }
    }
    response
}

/// `m` indices spread evenly over `0..n`, first and last included (stride downsampling: every kept point is
/// a real sample, and `t` and every series keep the same points).
pub fn stride_indices(n: usize, m: usize) -> Vec<usize> {
    if m >= n || n < 2 {
        return (0..n).collect();
    }
    let m = m.max(2);
    (0..m).map(|i| (i * (n - 1) * 2 + (m - 1)) / (2 * (m - 1))).collect()
}

/// The result as CSV (a sweep's: one row per point, [`super::sweep_csv::sweep_csv`]): `t`, then `<label>.<coord>.mean`, `.std` (and `.mean_stderr`, `.std_stderr` for Monte
/// Carlo) for every solver and coordinate.
pub fn to_csv(result: &JobResult) -> String {
    if let Some(csv) = super::sweep_csv::sweep_csv(result) {
        return csv;
    }
    let mut columns: Vec<(String, &Vec<f64>)> = vec![("t".to_string(), &result.t)];
    for s in &result.solvers {
        for (name, r) in &s.series {
            columns.push((format!("{}.{name}.mean", s.label), &r.mean));
            columns.push((format!("{}.{name}.std", s.label), &r.std));
            if let Some(v) = &r.mean_stderr {
                columns.push((format!("{}.{name}.mean_stderr", s.label), v));
            }
            if let Some(v) = &r.std_stderr {
                columns.push((format!("{}.{name}.std_stderr", s.label), v));
            }
        }
    }
    let mut out = String::with_capacity(result.t.len() * columns.len() * 22);
    out.push_str(&columns.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(","));
    out.push('\n');
    for i in 0..result.t.len() {
        for (j, (_, col)) in columns.iter().enumerate() {
            if j > 0 {
                out.push(',');
            }
            if let Some(x) = col.get(i) {
                let _ = write!(out, "{x:e}");
            }
        }
        out.push('\n');
    }
    out
}

/// Most small views (downsampled or filtered JSON) kept per result; dashboards ask the same few again and again.
const VIEWS_PER_RESULT: usize = 16;
/// Views up to this many points are kept; larger ones are rebuilt each time.
const MAX_KEPT_VIEW_POINTS: usize = 20_000;

/// What identifies a view: its outputs and its point count.
type ViewKey = (Option<Vec<String>>, Option<usize>);

/// A decoded result, with its whole JSON (and a few small views) once someone asked for them.
pub struct CachedResult {
    /// The result.
    pub result: JobResult,
    json: OnceLock<Bytes>,
    views: Mutex<HashMap<ViewKey, Bytes>>,
}

impl CachedResult {
    /// The whole result as JSON, serialised once.
    pub fn json(&self) -> Bytes {
        self.json.get_or_init(|| Bytes::from(serde_json::to_vec(&self.result).expect("a result serialises"))).clone()
    }

    /// The result as `view` shows it, as JSON; small views are serialised once.
    pub fn view_json(&self, view: &ResultView) -> Result<Bytes, ApiError> {
        if view.is_whole() {
            return Ok(self.json());
        }
        let key = (view.outputs.clone(), view.max_points);
        if let Some(hit) = self.views.lock().expect("views lock").get(&key) {
            return Ok(hit.clone());
        }
        let shown = view.apply(&self.result)?;
        let json = Bytes::from(serde_json::to_vec(&shown).map_err(|e| ApiError::Internal(e.to_string()))?);
        if shown.t.len() <= MAX_KEPT_VIEW_POINTS {
            let mut views = self.views.lock().expect("views lock");
            if views.len() >= VIEWS_PER_RESULT {
                views.clear();
            }
            views.insert(key, json.clone());
        }
        Ok(json)
    }
}

/// Decoded results kept in memory up to a byte budget, oldest evicted first.
pub struct ResultCache {
    budget: usize,
    inner: Mutex<CacheInner>,
}

#[derive(Default)]
struct CacheInner {
    map: HashMap<Uuid, (Arc<CachedResult>, usize)>,
    order: VecDeque<Uuid>,
    used: usize,
}

impl ResultCache {
    /// A cache of at most `budget` bytes (estimated).
    pub fn new(budget: usize) -> ResultCache {
        ResultCache { budget, inner: Mutex::default() }
    }

    /// The cached result of a job.
    pub fn get(&self, id: Uuid) -> Option<Arc<CachedResult>> {
        self.inner.lock().expect("cache lock").map.get(&id).map(|(r, _)| r.clone())
    }

    /// Forgets a job's result (the job was deleted).
    pub fn remove(&self, id: Uuid) {
        let mut inner = self.inner.lock().expect("cache lock");
        if let Some((_, weight)) = inner.map.remove(&id) {
            inner.used -= weight;
            inner.order.retain(|k| *k != id);
        }
    }

    /// Caches a result and returns it.
    pub fn insert(&self, id: Uuid, result: JobResult) -> Arc<CachedResult> {
        let floats = result.t.len()
            + result
                .solvers
                .iter()
                .flat_map(|s| s.series.values())
                .map(|r| {
                    r.mean.len()
                        + r.std.len()
                        + r.mean_stderr.as_ref().map_or(0, Vec::len)
                        + r.std_stderr.as_ref().map_or(0, Vec::len)
                })
                .sum::<usize>();
        // 8 bytes decoded plus about 22 as JSON text.
        let weight = floats * 30 + 1024;
        let entry = Arc::new(CachedResult { result, json: OnceLock::new(), views: Mutex::default() });
        if weight > self.budget {
            return entry;
        }
        let mut inner = self.inner.lock().expect("cache lock");
        if let Some((_, w)) = inner.map.insert(id, (entry.clone(), weight)) {
            inner.used -= w;
            inner.order.retain(|x| *x != id);
        }
        inner.used += weight;
        inner.order.push_back(id);
        while inner.used > self.budget {
            let Some(old) = inner.order.pop_front() else { break };
            if let Some((_, w)) = inner.map.remove(&old) {
                inner.used -= w;
            }
        }
        entry
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stride_keeps_first_and_last_and_spreads_evenly() {
        assert_eq!(stride_indices(11, 3), vec![0, 5, 10]);
        assert_eq!(stride_indices(10001, 1000).len(), 1000);
        assert_eq!(*stride_indices(10001, 1000).last().unwrap(), 10000);
        assert_eq!(stride_indices(5, 10), vec![0, 1, 2, 3, 4]);
    }

    /// A stability solver (no series) listed first, then a solver with `x1`.
    fn stability_first() -> JobResult {
        let solver = |method: &str, series: serde_json::Value| {
            serde_json::json!({ "label": method, "method": method, "elapsed_s": 0.0, "series": series,
                                "runs": 1, "system_size": 8 })
        };
        serde_json::from_value(serde_json::json!({
            "job_id": "j", "t": [0.0, 1.0, 2.0],
            "solvers": [solver("stability", serde_json::json!({})),
                        solver("mc", serde_json::json!({ "x1": { "mean": [1.0, 2.0, 3.0], "std": [0.1, 0.2, 0.3] } }))]
        }))
        .expect("a result document")
    }

    #[test]
    fn outputs_are_looked_up_in_every_solver_not_only_the_first() {
        let view = ResultView { outputs: Some(vec!["x1".into()]), max_points: Some(2) };
        let shown = view.apply(&stability_first()).expect("x1 is computed by the second solver");
        assert!(shown.solvers[0].series.is_empty());
        assert_eq!(shown.solvers[1].series["x1"].mean, vec![1.0, 3.0]);
        let missing = ResultView { outputs: Some(vec!["y1".into()]), max_points: None };
        match missing.apply(&stability_first()) {
            Err(ApiError::BadRequest { errors, .. }) => {
                assert_eq!(errors[0].path, "outputs");
                assert!(
                    errors[0].message.contains("y1 was not computed by this job; it has x1"),
                    "{}",
                    errors[0].message
                );
            }
            other => panic!("y1: {other:?}"),
        }
    }

    #[test]
    fn view_refuses_bad_query_naming_the_field() {
        let q = |k: &str, v: &str| vec![(k.to_string(), v.to_string())];
        for (k, v) in
            [("max_points", "0"), ("max_points", "abc"), ("max_points", "-3"), ("outputs", "zz"), ("outputs", "")]
        {
            match ResultView::from_query(&q(k, v)) {
                Err(ApiError::BadRequest { errors, .. }) => assert_eq!(errors[0].path, k),
                other => panic!("{k}={v}: {other:?}"),
            }
        }
        assert_eq!(
            ResultView::from_query(&q("outputs", "x1,y1")).unwrap().outputs,
            Some(vec!["x1".to_string(), "y1".to_string()])
        );
    }
}

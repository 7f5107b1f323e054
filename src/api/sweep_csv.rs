//! A sweep's result as CSV: one row per point.

use std::fmt::Write;

use crate::jobs::JobResult;

/// The sweep of `result` as CSV, one row per point: the swept parameter, then for every solver
/// `<label>.diverged` (0 or 1) and, per quantity, `<label>.<quantity>.mean`, `.std` and `.q<probability>`;
/// a diverged point's cells are empty. None when the result is not a sweep's.
pub fn sweep_csv(result: &JobResult) -> Option<String> {
    let first = result.solvers.iter().find_map(|s| s.sweep.as_ref())?;
    let mut names = vec![first.parameter.clone()];
    let mut columns: Vec<Vec<Option<f64>>> = vec![first.values.iter().copied().map(Some).collect()];
    for s in &result.solvers {
        let Some(sweep) = &s.sweep else { continue };
        names.push(format!("{}.diverged", s.label));
        columns.push(sweep.diverged.iter().map(|&d| Some(if d { 1.0 } else { 0.0 })).collect());
        for (q, stats) in &sweep.quantities {
            names.push(format!("{}.{q}.mean", s.label));
            columns.push(stats.mean.clone());
            names.push(format!("{}.{q}.std", s.label));
            columns.push(stats.std.clone());
            for (p, values) in &stats.quantiles {
                names.push(format!("{}.{q}.q{p}", s.label));
                columns.push(values.clone());
            }
        }
    }
    // Labels and quantity names may hold commas or quotes: quote every header cell that needs it.
    let header: Vec<String> = names
        .iter()
        .map(|n| if n.contains([',', '"', '\n']) { format!("\"{}\"", n.replace('"', "\"\"")) } else { n.clone() })
        .collect();
    let mut out = header.join(",");
    out.push('\n');
    for i in 0..first.values.len() {
        for (j, col) in columns.iter().enumerate() {
            if j > 0 {
                out.push(',');
            }
            if let Some(Some(x)) = col.get(i) {
                let _ = write!(out, "{x:e}");
            }
        }
        out.push('\n');
    }
    Some(out)
}

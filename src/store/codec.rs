//! Compact result storage: small JSON metadata plus one deflated blob of little-endian f64 arrays.

use std::io::{Read, Write};

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

use super::StoreError;
use crate::jobs::{JobResult, PointResult, SeriesResult, SolverResult};
use crate::uq::monte_carlo::Block;
use crate::uq::statistics::Moments;

#[derive(Serialize, Deserialize)]
struct Meta {
    job_id: String,
    /// Length of every array in the blob, in blob order.
    lengths: Vec<usize>,
    solvers: Vec<SolverMeta>,
}

#[derive(Serialize, Deserialize)]
struct SolverMeta {
    /// Everything about the solver but its series, so fields added to [`SolverResult`] round-trip untouched.
    head: SolverResult,
    /// Output name and whether it carries the two standard-error arrays, in blob order.
    series: Vec<(String, bool)>,
}

/// Encodes a result as (metadata JSON, deflated arrays). Refuses non-finite numbers.
pub fn encode(result: &JobResult) -> Result<(String, Vec<u8>), StoreError> {
    if !result.is_finite() {
        return Err(StoreError::NonFinite);
    }
    let mut arrays: Vec<&[f64]> = vec![&result.t];
    let mut solvers = Vec::with_capacity(result.solvers.len());
    for s in &result.solvers {
        let mut series = Vec::with_capacity(s.series.len());
        for (name, r) in &s.series {
            arrays.push(&r.mean);
            arrays.push(&r.std);
            let stderr = match (&r.mean_stderr, &r.std_stderr) {
                (Some(m), Some(d)) => {
                    arrays.push(m);
                    arrays.push(d);
                    true
                }
                _ => false,
            };
            series.push((name.clone(), stderr));
        }
        solvers.push(SolverMeta { head: s.without_series(), series });
    }
    let meta = Meta { job_id: result.job_id.clone(), lengths: arrays.iter().map(|a| a.len()).collect(), solvers };
    // Fast compression: results are written once, read often, and f64 noise barely compresses anyway.
    let mut enc = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::fast());
    let mut buf = Vec::with_capacity(arrays.iter().map(|a| a.len() * 8).sum());
    for a in &arrays {
        for x in *a {
            buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    enc.write_all(&buf).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    let data = enc.finish().map_err(|e| StoreError::Corrupt(e.to_string()))?;
    let meta = serde_json::to_string(&meta).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    Ok((meta, data))
}

/// Decodes what [`encode`] wrote.
pub fn decode(meta: &str, data: &[u8]) -> Result<JobResult, StoreError> {
    let corrupt = |e: &dyn std::fmt::Display| StoreError::Corrupt(e.to_string());
    let meta: Meta = serde_json::from_str(meta).map_err(|e| corrupt(&e))?;
    let total: usize = meta.lengths.iter().sum();
    let mut raw = Vec::with_capacity(total * 8);
    flate2::read::DeflateDecoder::new(data).read_to_end(&mut raw).map_err(|e| corrupt(&e))?;
    if raw.len() != total * 8 {
        return Err(StoreError::Corrupt(format!("blob holds {} bytes, metadata says {}", raw.len(), total * 8)));
    }
    let mut floats = raw.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
    let mut lengths = meta.lengths.iter();
    let mut next = || -> Result<Vec<f64>, StoreError> {
        let n = *lengths.next().ok_or_else(|| StoreError::Corrupt("fewer arrays than metadata".into()))?;
        Ok(floats.by_ref().take(n).collect())
    };
    let t = next()?;
    let mut solvers = Vec::with_capacity(meta.solvers.len());
    for s in meta.solvers {
        let mut series = IndexMap::with_capacity(s.series.len());
        for (name, stderr) in s.series {
            let mean = next()?;
            let std = next()?;
            let (mean_stderr, std_stderr) = if stderr { (Some(next()?), Some(next()?)) } else { (None, None) };
            series.insert(name, SeriesResult { mean, std, mean_stderr, std_stderr });
        }
        solvers.push(SolverResult { series, ..s.head });
    }
    Ok(JobResult { job_id: meta.job_id, t, solvers })
}

/// The first bytes of an encoded sweep point, with the format's version.
const POINT_MAGIC: &[u8; 4] = b"GQP1";

/// Encodes one sweep point (a batch's output): the magic, then the point as JSON, deflated (serde_json's
/// float round-trip keeps every bit of every number).
pub fn encode_point(point: &PointResult) -> Result<Vec<u8>, StoreError> {
    let json = serde_json::to_vec(point).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    let mut enc = flate2::write::DeflateEncoder::new(POINT_MAGIC.to_vec(), flate2::Compression::fast());
    enc.write_all(&json).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    enc.finish().map_err(|e| StoreError::Corrupt(e.to_string()))
}

/// Decodes what [`encode_point`] wrote.
pub fn decode_point(data: &[u8]) -> Result<PointResult, StoreError> {
    let corrupt = |what: &dyn std::fmt::Display| StoreError::Corrupt(format!("stored sweep point: {what}"));
    let body = data.strip_prefix(&POINT_MAGIC[..]).ok_or_else(|| corrupt(&"no header"))?;
    let mut json = Vec::new();
    flate2::read::DeflateDecoder::new(body).read_to_end(&mut json).map_err(|e| corrupt(&e))?;
    serde_json::from_slice(&json).map_err(|e| corrupt(&e))
}

/// The first bytes of an encoded block of moments alone (the format before blocks carried QoI values).
const MOMENTS_MAGIC: &[u8; 4] = b"GQM1";
/// The first bytes of an encoded block: its moments, then its QoI values.
const BLOCK_MAGIC: &[u8; 4] = b"GQM2";

/// Encodes one Monte Carlo block (a batch's output), uncompressed (sums of noise do not compress, and the fold
/// reads them back at once): a header (magic, count, weight, entries), the moments' four arrays, then the
/// number of QoIs and, per QoI, its number of values and the values; every number little-endian.
pub fn encode_block(block: &Block) -> Vec<u8> {
    let m = &block.moments;
    let entries = m.mean.len();
    let values: usize = block.values.iter().map(|v| 8 + 8 * v.len()).sum();
    let mut out = Vec::with_capacity(36 + 32 * entries + values);
    out.extend_from_slice(BLOCK_MAGIC);
    out.extend_from_slice(&m.count.to_le_bytes());
    out.extend_from_slice(&m.weight.to_le_bytes());
    out.extend_from_slice(&(entries as u64).to_le_bytes());
    for a in [&m.mean, &m.m2, &m.m3, &m.m4] {
        for x in a {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    out.extend_from_slice(&(block.values.len() as u64).to_le_bytes());
    for v in &block.values {
        out.extend_from_slice(&(v.len() as u64).to_le_bytes());
        for x in v {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    out
}

/// Decodes what [`encode_block`] wrote (or a block of moments alone, stored before blocks had values).
pub fn decode_block(data: &[u8]) -> Result<Block, StoreError> {
    let corrupt = |what: &str| StoreError::Corrupt(format!("stored sample block: {what}"));
    let with_values = data.get(..4) == Some(BLOCK_MAGIC.as_slice());
    if data.len() < 28 || !(with_values || &data[..4] == MOMENTS_MAGIC) {
        return Err(corrupt("no header"));
    }
    let word = |at: usize| -> Option<[u8; 8]> { data.get(at..at + 8).map(|w| w.try_into().expect("8 bytes")) };
    let float = |at: usize| f64::from_le_bytes(word(at).expect("checked"));
    let count = u64::from_le_bytes(word(4).expect("checked"));
    let weight = f64::from_le_bytes(word(12).expect("checked"));
    let entries = u64::from_le_bytes(word(20).expect("checked"));
    let moments_end = entries.checked_mul(32).and_then(|b| b.checked_add(28)).filter(|&e| e <= data.len() as u64);
    let Some(moments_end) = moments_end.map(|e| e as usize) else {
        return Err(corrupt(&format!("{} bytes for {entries} entries", data.len())));
    };
    let entries = entries as usize;
    let array = |k: usize| -> Vec<f64> { (0..entries).map(|i| float(28 + 8 * (entries * k + i))).collect() };
    let moments = Moments { weight, count, mean: array(0), m2: array(1), m3: array(2), m4: array(3) };
    let mut values = Vec::new();
    let mut at = moments_end;
    if with_values {
        let qois = word(at).map(u64::from_le_bytes).ok_or_else(|| corrupt("no QoI count"))?;
        at += 8;
        for _ in 0..qois {
            let n = word(at).map(u64::from_le_bytes).ok_or_else(|| corrupt("a QoI without its length"))?;
            at += 8;
            let end = n.checked_mul(8).and_then(|b| b.checked_add(at as u64)).filter(|&e| e <= data.len() as u64);
            let end = end.ok_or_else(|| corrupt("fewer QoI values than their length says"))? as usize;
            values.push((at..end).step_by(8).map(float).collect());
            at = end;
        }
    }
    if at != data.len() {
        return Err(corrupt(&format!("{} bytes left over", data.len() - at)));
    }
    Ok(Block { moments, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> JobResult {
        let mut series = IndexMap::new();
        series.insert(
            "x1".to_string(),
            SeriesResult {
                mean: vec![1.0, -2.5e-9, 3.0],
                std: vec![0.0, 1e-300, 2.0],
                mean_stderr: Some(vec![0.1, 0.2, 0.3]),
                std_stderr: Some(vec![0.4, 0.5, 0.6]),
            },
        );
        series.insert(
            "y1".to_string(),
            SeriesResult { mean: vec![4.0; 3], std: vec![5.0; 3], mean_stderr: None, std_stderr: None },
        );
        JobResult {
            job_id: "abc".into(),
            t: vec![0.0, 1e-5, 2e-5],
            solvers: vec![SolverResult {
                label: "mc-10".into(),
                method: "mc".into(),
                elapsed_s: 0.5,
                series,
                samples: Some(10),
                error_estimate: Some(0.01),
                runs: 10,
                system_size: 8,
                warnings: vec!["a caveat that must survive the round trip".into()],
                elements: None,
                adaptive: None,
                stability: None,
                stability_others: None,
                sensitivity: None,
                quantities: None,
                sweep: None,
            }],
        }
    }

    #[test]
    fn codec_round_trips_bit_for_bit() {
        let r = sample();
        let (meta, data) = encode(&r).unwrap();
        assert_eq!(decode(&meta, &data).unwrap(), r);
    }

    #[test]
    fn blocks_round_trip_bit_for_bit_and_refuse_a_truncated_blob() {
        let moments = Moments {
            weight: 8192.0,
            count: 8192,
            mean: vec![1.5, -2.5e-300, f64::MIN_POSITIVE],
            m2: vec![0.25, 3.0, 0.0],
            m3: vec![-1e-20, 0.0, 7.0],
            m4: vec![9.0, 1e300, 2.0],
        };
        let block = Block { moments: moments.clone(), values: vec![vec![1e-6, -0.0, 3.5], vec![], vec![2.0]] };
        let data = encode_block(&block);
        assert_eq!(decode_block(&data).unwrap(), block);
        for cut in [8, 16, data.len() - 8] {
            assert!(matches!(decode_block(&data[..data.len() - cut]), Err(StoreError::Corrupt(_))), "cut {cut}");
        }
        assert!(matches!(decode_block(b"nope"), Err(StoreError::Corrupt(_))));
        // A block stored before blocks carried values (moments alone, `GQM1`) reads back with none.
        let mut old = b"GQM1".to_vec();
        old.extend_from_slice(&data[4..28 + 32 * 3]);
        assert_eq!(decode_block(&old).unwrap(), Block { moments, values: Vec::new() });
        old.push(0);
        assert!(matches!(decode_block(&old), Err(StoreError::Corrupt(_))));
    }

    #[test]
    fn codec_refuses_nan() {
        let mut r = sample();
        r.solvers[0].series[0].std[1] = f64::NAN;
        assert!(matches!(encode(&r), Err(StoreError::NonFinite)));
    }
}

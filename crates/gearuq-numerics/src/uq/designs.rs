//! Randomised sample designs for Monte Carlo: Latin hypercube and Owen-scrambled Sobol points, each run as R
//! independent replicates so the spread of the R estimates gives honest standard errors.
//!
//! Every point is computed from `(seed, replicate, index)` alone, never from a stored table of the run, so a
//! design of any size costs no memory and any chunk of it can be computed on any thread. A point is a vector
//! of uniforms in (0, 1), each given with its complement (`p`, `q = 1 - p`, both exact from the integers they
//! come from), which the germs' inverse CDFs take so the upper tail keeps its accuracy.
//!
//! Written by hand, not taken from a crate: the Sobol crates on crates.io either give f32 points and at most
//! 2^16 of them (`sobol_burley`), or a sequential Gray-code iterator without scrambling and without random
//! access by index (`sobol`, `sobol-qmc`, which also pull in a statistics crate for their normal render); the
//! Latin hypercube needs a keyed permutation of any size computed point by point, which no crate offers. The
//! direction numbers are Joe and Kuo's (new-joe-kuo-6.21201, their table's first 16 dimensions), and the
//! scrambling is Owen's nested uniform scramble with a hash as its source of random bits.

use super::special::normal_quantile;
use super::Distribution;

/// How Monte Carlo places its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sampling {
    /// Independent draws from the seeded ChaCha8 stream, one stream per sample.
    Random,
    /// Latin hypercube: in each replicate, each germ's uniform has exactly one point in each of the M strata.
    Lhs,
    /// Owen-scrambled Sobol points: the first M points of the sequence, scrambled anew in each replicate.
    Sobol,
}

impl Sampling {
    /// The API name.
    pub fn name(&self) -> &'static str {
        match self {
            Sampling::Random => "random",
            Sampling::Lhs => "lhs",
            Sampling::Sobol => "sobol",
        }
    }
}

/// The most germs a Sobol design has direction numbers for.
pub const SOBOL_MAX_DIMENSION: usize = 16;

/// Joe and Kuo's primitive polynomials and initial direction numbers for dimensions 2 to 16 (dimension 1 is
/// the van der Corput sequence): `(s, a, m_1 .. m_s)`, degree s, interior coefficients a.
const JOE_KUO: [(u32, u32, &[u32]); SOBOL_MAX_DIMENSION - 1] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
];

/// The 32 direction numbers of Sobol dimension `dim` (0-based): bit b of the index XORs in `v[b]`.
fn direction_numbers(dim: usize) -> [u32; 32] {
    let mut v = [0u32; 32];
    if dim == 0 {
        for (b, x) in v.iter_mut().enumerate() {
            *x = 1 << (31 - b);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[dim - 1];
    let s = s as usize;
    for b in 0..32 {
        let x = if b < s {
            m[b] << (31 - b)
        } else {
            let mut x = v[b - s] ^ (v[b - s] >> s);
            for k in 1..s {
                if (a >> (s - 1 - k)) & 1 == 1 {
                    x ^= v[b - k];
                }
            }
            x
        };
        v[b] = x;
    }
    v
}

/// The unscrambled Sobol point `index` in dimension `dim`, as 32 binary digits.
pub fn sobol_u32(directions: &[u32; 32], index: u32) -> u32 {
    let mut x = 0;
    let mut i = index;
    let mut b = 0;
    while i != 0 {
        if i & 1 == 1 {
            x ^= directions[b];
        }
        i >>= 1;
        b += 1;
    }
    x
}

/// SplitMix64's finaliser: a bijective 64-bit mixer whose output bits each depend on every input bit.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A hash of a key and two words (each mixed in turn, so distinct triples do not collide by cancellation).
fn hash(key: u64, a: u64, b: u64) -> u64 {
    mix(mix(key ^ mix(a.wrapping_add(0x9e37_79b9_7f4a_7c15))) ^ b.wrapping_mul(0xd6e8_feb8_6659_fd93))
}

/// A seeded bijection of `0..n` computed point by point: a balanced Feistel network on the smallest even
/// number of bits covering n, cycle-walked back into range (at most a few steps on average, since the
/// network's domain is under 4n). Six rounds of a full-avalanche round function.
struct Permutation {
    n: u64,
    half_bits: u32,
    key: u64,
}

impl Permutation {
    fn new(n: u64, key: u64) -> Self {
        let bits = 64 - n.saturating_sub(1).leading_zeros();
        Permutation { n, half_bits: bits.div_ceil(2).max(1), key }
    }

    fn apply(&self, mut x: u64) -> u64 {
        let mask = (1u64 << self.half_bits) - 1;
        loop {
            let (mut left, mut right) = (x >> self.half_bits, x & mask);
            for round in 0..6 {
                let f = hash(self.key, round, right) & mask;
                (left, right) = (right, left ^ f);
            }
            x = (left << self.half_bits) | right;
            if x < self.n {
                return x;
            }
        }
    }
}

/// One uniform coordinate with its complement: `p = (whole + fraction) / scale`, `q = 1 - p`, each from the
/// integers so neither loses digits near its end of (0, 1).
fn uniform(whole: u64, fraction: u64, scale: f64, strata: u64) -> (f64, f64) {
    // 53 random bits, offset by half a unit so the fraction lies strictly inside (0, 1).
    let f = ((fraction >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let p = (whole as f64 + f) / scale;
    let q = ((strata - 1 - whole) as f64 + (1.0 - f)) / scale;
    // In the top stratum of 2^32 the sum may round up to the scale; q keeps the tail there.
    (p.min(1.0 - f64::EPSILON / 2.0), q)
}

/// A randomised design of `replicates` independent replicates of `per_replicate` points each, in `dims`
/// dimensions, from `seed`.
#[derive(Debug, Clone)]
pub struct Design {
    sampling: Sampling,
    per_replicate: u64,
    seed: u64,
    directions: Vec<[u32; 32]>,
}

impl Design {
    /// The design, or why it cannot be built (a Sobol design past the dimensions it has numbers for, or more
    /// points per replicate than 32 binary digits index).
    pub fn new(sampling: Sampling, dims: usize, per_replicate: u64, seed: u64) -> Result<Self, String> {
        let directions = match sampling {
            Sampling::Sobol if dims > SOBOL_MAX_DIMENSION => {
                return Err(format!(
                    "Sobol points are defined here for at most {SOBOL_MAX_DIMENSION} germs, not {dims}"
                ))
            }
            Sampling::Sobol if per_replicate > u32::MAX as u64 => {
                return Err(format!("at most {} Sobol points per replicate", u32::MAX))
            }
            Sampling::Sobol => (0..dims).map(direction_numbers).collect(),
            Sampling::Lhs => Vec::new(),
            Sampling::Random => return Err("random sampling is a stream of draws, not a design".into()),
        };
        Ok(Design { sampling, per_replicate, seed, directions })
    }

    /// Points per replicate.
    pub fn per_replicate(&self) -> u64 {
        self.per_replicate
    }

    /// The key of replicate `r`'s randomisation of dimension `dim`, for `purpose` (one per use, so the
    /// permutation, the jitter and the scramble bits are independent).
    fn key(&self, replicate: u64, dim: usize, purpose: u64) -> u64 {
        hash(self.seed, replicate.wrapping_mul(0x1_0000) ^ dim as u64, purpose)
    }

    /// Point `index` of replicate `replicate`: one `(p, 1 - p)` per dimension.
    pub fn uniforms(&self, replicate: u64, index: u64, dims: usize) -> Vec<(f64, f64)> {
        let m = self.per_replicate;
        (0..dims)
            .map(|dim| match self.sampling {
                // `new` builds no random design.
                Sampling::Lhs | Sampling::Random => {
                    let stratum = Permutation::new(m, self.key(replicate, dim, 1)).apply(index);
                    uniform(stratum, hash(self.key(replicate, dim, 2), index, 0), m as f64, m)
                }
                Sampling::Sobol => {
                    let x = sobol_u32(&self.directions[dim], index as u32);
                    let scrambled = owen_scramble(x, self.key(replicate, dim, 3));
                    let tail = hash(self.key(replicate, dim, 4), x as u64, 0);
                    uniform(scrambled as u64, tail, 4_294_967_296.0, 1 << 32)
                }
            })
            .collect()
    }

    /// The germs of point `index` of replicate `replicate`: each uniform through its germ's inverse CDF.
    pub fn germs(&self, inputs: &[Distribution], replicate: u64, index: u64) -> Vec<f64> {
        self.uniforms(replicate, index, inputs.len()).iter().zip(inputs).map(|(&(p, q), d)| germ_at(d, p, q)).collect()
    }
}

/// The germ of `d` at probability `p` (with `q = 1 - p`).
fn germ_at(d: &Distribution, p: f64, q: f64) -> f64 {
    match d.family() {
        // The normal quantile directly from the smaller tail (what `germ_quantile` does, spelled out for speed).
        super::basis::Family::Hermite => {
            if p <= 0.5 {
                normal_quantile(p)
            } else {
                -normal_quantile(q)
            }
        }
        _ => d.germ_quantile(p, q),
    }
}

/// Owen's nested uniform scramble of 32 binary digits: digit k is flipped by a random bit that depends on the
/// key and on the digits above it (the node of the binary tree the point sits in), so points that share their
/// first k digits stay together and the net structure of the points is kept, while each point is uniform.
fn owen_scramble(x: u32, key: u64) -> u32 {
    let mut out = 0u32;
    for level in 0..32u32 {
        let shift = 31 - level;
        // The digits above this one; the level keeps the root (level 0, no digits) apart from prefix 0.
        let prefix = if level == 0 { 0 } else { (x >> (shift + 1)) as u64 };
        let flip = (hash(key, level as u64, prefix) & 1) as u32;
        out |= (((x >> shift) & 1) ^ flip) << shift;
    }
    out
}

#[cfg(test)]
#[path = "designs_tests.rs"]
mod tests;

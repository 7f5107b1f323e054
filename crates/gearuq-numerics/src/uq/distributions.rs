//! Input distributions and their standard germs (the Askey scheme where a family fits): Normal -> Gaussian germ
//! (Hermite), Uniform -> U[-1, 1] (Legendre), Beta -> Jacobi, Gamma -> Laguerre; LogNormal is a function of a
//! Gaussian germ; TruncatedNormal and Triangular map a uniform germ through their inverse CDF.

use rand::Rng;

use super::basis::Family;
use super::special::{
    beta_i, gamma_p, gamma_q, invert_cdf, ln_gamma, normal_cdf, normal_interval, normal_pdf, normal_quantile,
};

/// The distribution of one uncertain parameter, in the parameter's own units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distribution {
    /// Gaussian with the given mean and standard deviation.
    Normal {
        /// The mean.
        mean: f64,
        /// The standard deviation.
        std: f64,
    },
    /// Uniform on `[low, high]`.
    Uniform {
        /// The lower end of the support.
        low: f64,
        /// The upper end of the support.
        high: f64,
    },
    /// Log-normal with the given mean and standard deviation of the parameter itself: `exp(mu + sigma xi)`.
    LogNormal {
        /// The mean of the parameter, greater than 0.
        mean: f64,
        /// The standard deviation of the parameter.
        std: f64,
    },
    /// A normal of the given (parent) mean and std, truncated to `[low, high]`.
    TruncatedNormal {
        /// The parent's mean.
        mean: f64,
        /// The parent's standard deviation.
        std: f64,
        /// The lower bound.
        low: f64,
        /// The upper bound.
        high: f64,
    },
    /// Beta on `[low, high]`: density proportional to `(x - low)^(alpha - 1) (high - x)^(beta - 1)`.
    Beta {
        /// The exponent at `low`, plus one.
        alpha: f64,
        /// The exponent at `high`, plus one.
        beta: f64,
        /// The lower end of the support.
        low: f64,
        /// The upper end of the support.
        high: f64,
    },
    /// Gamma: `low + scale g`, g ~ Gamma(shape, 1).
    Gamma {
        /// The shape.
        shape: f64,
        /// The scale.
        scale: f64,
        /// The lower end of the support.
        low: f64,
    },
    /// Triangular on `[low, high]` with its peak at `mode`.
    Triangular {
        /// The lower end of the support.
        low: f64,
        /// The peak.
        mode: f64,
        /// The upper end of the support.
        high: f64,
    },
}

impl Distribution {
    /// The orthogonal polynomial family of its germ.
    pub fn family(&self) -> Family {
        match *self {
            Distribution::Normal { .. } | Distribution::LogNormal { .. } => Family::Hermite,
            Distribution::Uniform { .. } | Distribution::TruncatedNormal { .. } | Distribution::Triangular { .. } => {
                Family::Legendre
            }
            Distribution::Beta { alpha, beta, .. } => Family::Jacobi { a: beta - 1.0, b: alpha - 1.0 },
            Distribution::Gamma { shape, .. } => Family::Laguerre { a: shape - 1.0 },
        }
    }

    /// Whether the parameter is an affine function of the germ (so polynomial matrices stay polynomial in it).
    pub fn affine(&self) -> bool {
        matches!(
            self,
            Distribution::Normal { .. }
                | Distribution::Uniform { .. }
                | Distribution::Beta { .. }
                | Distribution::Gamma { .. }
        )
    }

    /// The parameter value at germ value `xi`.
    #[inline]
    pub fn from_germ(&self, xi: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, std } => mean + std * xi,
            Distribution::Uniform { low, high } => 0.5 * (low + high) + 0.5 * (high - low) * xi,
            Distribution::LogNormal { .. } => self.from_normal_score(xi),
            Distribution::TruncatedNormal { .. } | Distribution::Triangular { .. } => self.quantile_of_uniform_germ(xi),
            Distribution::Beta { low, high, .. } => low + 0.5 * (high - low) * (xi + 1.0),
            Distribution::Gamma { scale, low, .. } => low + scale * xi,
        }
    }

    /// The parameter at the normal score z: `F^-1(Phi(z))` (the Gaussian copula's map), exact for the
    /// normal and log-normal, through the CDF's tail that keeps its accuracy for the others.
    pub fn from_normal_score(&self, z: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, std } => mean + std * z,
            Distribution::LogNormal { mean, std } => {
                let s2 = (1.0 + std * std / (mean * mean)).ln();
                (mean.ln() - 0.5 * s2 + s2.sqrt() * z).exp()
            }
            _ => self.quantile_tails(normal_cdf(z), normal_cdf(-z)),
        }
    }

    /// The inverse CDF at `p` (with `q = 1 - p`, given separately so the upper tail keeps its accuracy).
    fn quantile_tails(&self, p: f64, q: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, std } => mean + std * normal_quantile(p),
            Distribution::LogNormal { .. } => self.from_normal_score(normal_quantile(p)),
            Distribution::Uniform { low, high } => {
                if p <= 0.5 {
                    low + (high - low) * p
                } else {
                    high - (high - low) * q
                }
            }
            Distribution::TruncatedNormal { mean, std, low, high } => {
                let (za, zb) = ((low - mean) / std, (high - mean) / std);
                if za + zb > 0.0 {
                    // The upper tail, reflected so the probabilities it differences are small.
                    let mass = normal_interval(-zb, -za);
                    mean - std * normal_quantile(normal_cdf(-zb) + q * mass)
                } else {
                    mean + std * normal_quantile(normal_cdf(za) + p * normal_interval(za, zb))
                }
            }
            Distribution::Triangular { low, mode, high } => {
                if p * (high - low) <= mode - low {
                    low + (p * (high - low) * (mode - low)).sqrt()
                } else {
                    high - (q * (high - low) * (high - mode)).sqrt()
                }
            }
            Distribution::Beta { alpha, beta, low, high } => {
                let u = if p <= 0.5 {
                    invert_cdf(|u| beta_i(alpha, beta, u), |u| beta_density(alpha, beta, u), p, 0.0, 1.0)
                } else {
                    1.0 - invert_cdf(|v| beta_i(beta, alpha, v), |v| beta_density(beta, alpha, v), q, 0.0, 1.0)
                };
                low + (high - low) * u
            }
            Distribution::Gamma { shape, scale, low } => {
                let hi = shape + 40.0 * shape.sqrt() + 800.0;
                let g = if p <= 0.5 {
                    invert_cdf(|g| gamma_p(shape, g), |g| gamma_density(shape, g), p, 0.0, hi)
                } else {
                    invert_cdf(|g| -gamma_q(shape, g), |g| gamma_density(shape, g), -q, 0.0, hi)
                };
                low + scale * g
            }
        }
    }

    /// `F^-1((xi + 1) / 2)`: a uniform germ through the inverse CDF.
    fn quantile_of_uniform_germ(&self, xi: f64) -> f64 {
        self.quantile_tails(0.5 * (1.0 + xi), 0.5 * (1.0 - xi))
    }

    /// The CDF of the parameter.
    pub fn cdf(&self, x: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, std } => normal_cdf((x - mean) / std),
            Distribution::Uniform { low, high } => ((x - low) / (high - low)).clamp(0.0, 1.0),
            Distribution::LogNormal { mean, std } => {
                if x <= 0.0 {
                    return 0.0;
                }
                let s2 = (1.0 + std * std / (mean * mean)).ln();
                normal_cdf((x.ln() - mean.ln() + 0.5 * s2) / s2.sqrt())
            }
            Distribution::TruncatedNormal { mean, std, low, high } => {
                let (za, zb) = ((low - mean) / std, (high - mean) / std);
                let z = ((x - mean) / std).clamp(za, zb);
                normal_interval(za, z) / normal_interval(za, zb)
            }
            Distribution::Beta { alpha, beta, low, high } => beta_i(alpha, beta, (x - low) / (high - low)),
            Distribution::Gamma { shape, scale, low } => gamma_p(shape, (x - low) / scale),
            Distribution::Triangular { low, mode, high } => {
                if x <= low {
                    0.0
                } else if x >= high {
                    1.0
                } else if x <= mode {
                    (x - low) * (x - low) / ((high - low) * (mode - low))
                } else {
                    1.0 - (high - x) * (high - x) / ((high - low) * (high - mode))
                }
            }
        }
    }

    /// Draws one germ value.
    #[inline]
    pub fn sample_germ<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match *self {
            Distribution::Normal { .. } | Distribution::LogNormal { .. } => rng.sample(rand_distr::StandardNormal),
            Distribution::Uniform { .. } | Distribution::TruncatedNormal { .. } | Distribution::Triangular { .. } => {
                rng.random_range(-1.0..=1.0)
            }
            Distribution::Beta { alpha, beta, .. } => {
                let b: f64 = rng.sample(rand_distr::Beta::new(alpha, beta).expect("validated beta parameters"));
                2.0 * b - 1.0
            }
            Distribution::Gamma { shape, .. } => {
                rng.sample(rand_distr::Gamma::new(shape, 1.0).expect("validated gamma parameters"))
            }
        }
    }

    /// The germ's support: where its density is positive.
    pub fn germ_support(&self) -> (f64, f64) {
        match self.family() {
            Family::Hermite => (f64::NEG_INFINITY, f64::INFINITY),
            Family::Legendre | Family::Jacobi { .. } => (-1.0, 1.0),
            Family::Laguerre { .. } => (0.0, f64::INFINITY),
        }
    }

    /// The germ's mean: the germ point of the nominal (reference) run. 0 for the symmetric germs.
    pub fn germ_mean(&self) -> f64 {
        match self.family() {
            Family::Hermite | Family::Legendre => 0.0,
            f @ Family::Jacobi { .. } => f.a(0),
            Family::Laguerre { a } => a + 1.0,
        }
    }

    /// The germ's quantile at `p` (with `q = 1 - p` for the upper tail's accuracy).
    pub fn germ_quantile(&self, p: f64, q: f64) -> f64 {
        match self.family() {
            Family::Hermite => {
                if p <= 0.5 {
                    normal_quantile(p)
                } else {
                    -normal_quantile(q)
                }
            }
            Family::Legendre => Distribution::Uniform { low: -1.0, high: 1.0 }.quantile_tails(p, q),
            Family::Jacobi { a, b } => {
                Distribution::Beta { alpha: b + 1.0, beta: a + 1.0, low: -1.0, high: 1.0 }.quantile_tails(p, q)
            }
            Family::Laguerre { a } => Distribution::Gamma { shape: a + 1.0, scale: 1.0, low: 0.0 }.quantile_tails(p, q),
        }
    }

    /// The probability that the parameter lies in `[a, b]`.
    pub fn probability(&self, a: f64, b: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, std } => {
                let z = |x: f64| (x - mean) / std;
                0.5 * (erfc(-z(b) / std::f64::consts::SQRT_2) - erfc(-z(a) / std::f64::consts::SQRT_2))
            }
            Distribution::Uniform { low, high } => ((b.min(high) - a.max(low)) / (high - low)).max(0.0),
            _ => (self.cdf(b) - self.cdf(a)).max(0.0),
        }
    }

    /// The probability that the germ lies in `[a, b]` (in the tails, from the complement that does not cancel).
    pub fn germ_probability(&self, a: f64, b: f64) -> f64 {
        match self.family() {
            Family::Hermite => normal_interval(a, b),
            Family::Legendre => ((b.min(1.0) - a.max(-1.0)) / 2.0).max(0.0),
            Family::Jacobi { a: ja, b: jb } => {
                let u = |x: f64| (0.5 * (x + 1.0)).clamp(0.0, 1.0);
                (beta_i(jb + 1.0, ja + 1.0, u(b)) - beta_i(jb + 1.0, ja + 1.0, u(a))).max(0.0)
            }
            Family::Laguerre { a: la } => {
                let (a, b) = (a.max(0.0), b.max(0.0));
                if a >= la + 1.0 {
                    (gamma_q(la + 1.0, a) - gamma_q(la + 1.0, b)).max(0.0)
                } else {
                    (gamma_p(la + 1.0, b) - gamma_p(la + 1.0, a)).max(0.0)
                }
            }
        }
    }

    /// The germ's density at `xi` up to a constant factor, for rules that are normalised afterwards.
    pub(crate) fn germ_density(&self, xi: f64) -> f64 {
        match self.family() {
            Family::Hermite => (-0.5 * xi * xi).exp(),
            Family::Legendre => 1.0,
            Family::Jacobi { a, b } => (1.0 - xi).max(0.0).powf(a) * (1.0 + xi).max(0.0).powf(b),
            Family::Laguerre { a } => xi.max(0.0).powf(a) * (-xi).exp(),
        }
    }

    /// Mean of the parameter.
    pub fn mean(&self) -> f64 {
        match *self {
            Distribution::Normal { .. } | Distribution::Uniform { .. } => self.from_germ(0.0),
            Distribution::LogNormal { mean, .. } => mean,
            Distribution::TruncatedNormal { mean, std, low, high } => {
                let (za, zb) = ((low - mean) / std, (high - mean) / std);
                mean + std * (normal_pdf(za) - normal_pdf(zb)) / normal_interval(za, zb)
            }
            Distribution::Beta { alpha, beta, low, high } => low + (high - low) * alpha / (alpha + beta),
            Distribution::Gamma { shape, scale, low } => low + shape * scale,
            Distribution::Triangular { low, mode, high } => (low + mode + high) / 3.0,
        }
    }

    /// Variance of the parameter.
    pub fn variance(&self) -> f64 {
        match *self {
            Distribution::Normal { std, .. } | Distribution::LogNormal { std, .. } => std * std,
            Distribution::Uniform { low, high } => (high - low) * (high - low) / 12.0,
            Distribution::TruncatedNormal { mean, std, low, high } => {
                let (za, zb) = ((low - mean) / std, (high - mean) / std);
                let z = normal_interval(za, zb);
                let (pa, pb) = (normal_pdf(za), normal_pdf(zb));
                // phi(+-inf) z = 0: an infinite bound contributes nothing.
                let edge = |z: f64, p: f64| if z.is_finite() { z * p } else { 0.0 };
                let shift = (pa - pb) / z;
                std * std * (1.0 + (edge(za, pa) - edge(zb, pb)) / z - shift * shift)
            }
            Distribution::Beta { alpha, beta, low, high } => {
                let s = alpha + beta;
                (high - low) * (high - low) * alpha * beta / (s * s * (s + 1.0))
            }
            Distribution::Gamma { shape, scale, .. } => shape * scale * scale,
            Distribution::Triangular { low, mode, high } => {
                (low * low + mode * mode + high * high - low * mode - low * high - mode * high) / 18.0
            }
        }
    }
}

/// The Beta(a, b) density on [0, 1].
fn beta_density(a: f64, b: f64, u: f64) -> f64 {
    if u <= 0.0 || u >= 1.0 {
        return 0.0;
    }
    ((a - 1.0) * u.ln() + (b - 1.0) * (1.0 - u).ln() + ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b)).exp()
}

/// The Gamma(shape, 1) density.
fn gamma_density(shape: f64, g: f64) -> f64 {
    if g <= 0.0 {
        return 0.0;
    }
    ((shape - 1.0) * g.ln() - g - ln_gamma(shape)).exp()
}

/// Complementary error function, to about 1e-15 relative (W. J. Cody's rational approximations are what libm
/// would give; Rust's std has no erfc, and one function does not justify a dependency).
pub fn erfc(x: f64) -> f64 {
    // Continued fraction for large |x|, series for small: simple and accurate enough for probabilities.
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.5 {
        // erf by its Taylor series: sum (-1)^n x^(2n+1) / (n! (2n+1)), converges fast for x < 2.5.
        let mut term = x;
        let mut sum = x;
        let x2 = x * x;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -x2 / n;
            sum += term / (2.0 * n + 1.0);
        }
        1.0 - 2.0 / std::f64::consts::PI.sqrt() * sum
    } else {
        // Lentz's continued fraction: erfc(x) = exp(-x^2)/sqrt(pi) * 1/(x + 1/2/(x + 1/(x + 3/2/(x + ...)))).
        let mut f = x;
        for k in (1..60).rev() {
            f = x + (k as f64 / 2.0) / f;
        }
        (-x * x).exp() / (std::f64::consts::PI.sqrt() * f)
    }
}

#[cfg(test)]
#[path = "distributions_tests.rs"]
mod moment_tests;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_matches_known_values() {
        for (x, v) in [
            (0.0, 1.0),
            (0.5, 0.4795001221869535),
            (1.0, 0.15729920705028513),
            (3.0, 2.209049699858544e-5),
            (-1.0, 1.8427007929497148),
        ] {
            assert!((erfc(x) - v).abs() <= 1e-14 * v, "erfc({x}) = {} vs {v}", erfc(x));
        }
    }

    #[test]
    fn probabilities_of_intervals() {
        let d = Distribution::Normal { mean: 1.0, std: 0.1 };
        assert!((d.probability(0.9, 1.1) - 0.6826894921370859).abs() < 1e-13);
        let u = Distribution::Uniform { low: 2.0, high: 4.0 };
        assert_eq!(u.probability(3.0, 10.0), 0.5);
    }

    #[test]
    fn germ_probabilities_add_up() {
        let d = Distribution::Normal { mean: 1.0, std: 0.1 };
        let cuts = [-8.0, -3.0, -0.5, 0.0, 2.0, 8.0];
        let total: f64 = cuts.windows(2).map(|w| d.germ_probability(w[0], w[1])).sum();
        assert!((total - (1.0 - erfc(8.0 / std::f64::consts::SQRT_2))).abs() < 1e-15);
        assert!((d.germ_probability(-1.0, 1.0) - 0.682_689_492_137_085_9).abs() < 1e-14);
    }
}

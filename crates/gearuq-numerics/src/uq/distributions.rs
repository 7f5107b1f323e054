//! Input distributions and their standard germs (the Askey scheme): Normal -> Gaussian germ, Uniform -> U[-1, 1].

use rand::Rng;

use super::basis::Family;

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
}

impl Distribution {
    /// The orthogonal polynomial family of its germ.
    pub fn family(&self) -> Family {
        match self {
            Distribution::Normal { .. } => Family::Hermite,
            Distribution::Uniform { .. } => Family::Legendre,
        }
    }

    /// The parameter value at germ value `xi`.
    #[inline]
    pub fn from_germ(&self, xi: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, std } => mean + std * xi,
            Distribution::Uniform { low, high } => 0.5 * (low + high) + 0.5 * (high - low) * xi,
        }
    }

    /// Draws one germ value.
    #[inline]
    pub fn sample_germ<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match self {
            Distribution::Normal { .. } => rng.sample(rand_distr::StandardNormal),
            Distribution::Uniform { .. } => rng.random_range(-1.0..=1.0),
        }
    }

    /// The germ's support: where its density is positive.
    pub fn germ_support(&self) -> (f64, f64) {
        match self {
            Distribution::Normal { .. } => (f64::NEG_INFINITY, f64::INFINITY),
            Distribution::Uniform { .. } => (-1.0, 1.0),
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
        }
    }

    /// Mean of the parameter.
    pub fn mean(&self) -> f64 {
        self.from_germ(0.0)
    }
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
}

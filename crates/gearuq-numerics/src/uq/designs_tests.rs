use super::*;

/// Which of `strata` equal strata of (0, 1) each `p` falls in, sorted.
fn strata_of(ps: impl Iterator<Item = f64>, strata: u64) -> Vec<u64> {
    let mut s: Vec<u64> = ps.map(|p| (p * strata as f64).floor() as u64).collect();
    s.sort_unstable();
    s
}

#[test]
fn each_latin_hypercube_replicate_has_one_point_per_stratum_in_every_germ() {
    let (m, dims) = (1000, 3);
    let design = Design::new(Sampling::Lhs, dims, m, 7).unwrap();
    let points: Vec<Vec<Vec<(f64, f64)>>> =
        (0..4).map(|r| (0..m).map(|i| design.uniforms(r, i, dims)).collect()).collect();
    for (r, replicate) in points.iter().enumerate() {
        for dim in 0..dims {
            let s = strata_of(replicate.iter().map(|u| u[dim].0), m);
            assert_eq!(s, (0..m).collect::<Vec<_>>(), "replicate {r}, germ {dim}");
            for u in replicate {
                let (p, q) = u[dim];
                assert!(p > 0.0 && p < 1.0 && (p + q - 1.0).abs() < 1e-15, "{p} {q}");
            }
        }
    }
    // The replicates are randomised independently: their strata orders differ.
    assert_ne!(points[0][0][0], points[1][0][0]);
    let order = |r: usize| -> Vec<u64> { points[r].iter().map(|u| (u[0].0 * m as f64) as u64).collect() };
    assert_ne!(order(0), order(1));
    // And germ 0 and germ 1 of one replicate are paired by different permutations.
    let second: Vec<u64> = points[0].iter().map(|u| (u[1].0 * m as f64) as u64).collect();
    assert_ne!(order(0), second);
}

#[test]
fn the_keyed_permutation_is_a_bijection_for_awkward_sizes() {
    for n in [1u64, 2, 3, 5, 17, 1000, 4097] {
        for key in [0u64, 1, 0xdead_beef] {
            let p = Permutation::new(n, key);
            let mut image: Vec<u64> = (0..n).map(|x| p.apply(x)).collect();
            image.sort_unstable();
            assert_eq!(image, (0..n).collect::<Vec<_>>(), "n = {n}, key = {key}");
        }
    }
    let (a, b) = (Permutation::new(1000, 1), Permutation::new(1000, 2));
    assert_ne!((0..1000).map(|x| a.apply(x)).collect::<Vec<_>>(), (0..1000).map(|x| b.apply(x)).collect::<Vec<_>>());
}

#[test]
fn unscrambled_sobol_points_are_the_published_sequence() {
    // The first eight points of dimensions 1 and 2 in Gray-code order, as the Joe-Kuo generator lists them.
    let gray = |i: u32| i ^ (i >> 1);
    let column = |dim: usize| -> Vec<f64> {
        let v = direction_numbers(dim);
        (0..8).map(|i| sobol_u32(&v, gray(i)) as f64 / 4_294_967_296.0).collect()
    };
    assert_eq!(column(0), [0.0, 0.5, 0.75, 0.25, 0.375, 0.875, 0.625, 0.125]);
    assert_eq!(column(1), [0.0, 0.5, 0.25, 0.75, 0.375, 0.875, 0.125, 0.625]);
    assert_eq!(column(2), [0.0, 0.5, 0.25, 0.75, 0.625, 0.125, 0.875, 0.375]);
}

/// Whether `points` (2^m of them, as 32-digit integers in two dimensions) put exactly one point in every
/// elementary box of volume 2^-m: a (0, m, 2)-net in base 2.
fn is_0_m_2_net(points: &[(u32, u32)], m: u32) -> bool {
    (0..=m).all(|a| {
        let mut seen = vec![false; 1 << m];
        points.iter().all(|&(x, y)| {
            // The first a digits of x and the first m - a of y name the box (shifts in u64: 32 is allowed).
            let cell = (((x as u64) >> (32 - a)) << (m - a)) | ((y as u64) >> (32 - (m - a)));
            !std::mem::replace(&mut seen[cell as usize], true)
        })
    })
}

#[test]
fn owen_scrambling_keeps_the_net_structure_and_moves_every_point() {
    let m = 8;
    let (v0, v1) = (direction_numbers(0), direction_numbers(1));
    let plain: Vec<(u32, u32)> = (0..1 << m).map(|i| (sobol_u32(&v0, i), sobol_u32(&v1, i))).collect();
    assert!(is_0_m_2_net(&plain, m));
    for key in [3u64, 4] {
        let scrambled: Vec<(u32, u32)> =
            plain.iter().map(|&(x, y)| (owen_scramble(x, key), owen_scramble(y, key ^ 0x55))).collect();
        assert!(is_0_m_2_net(&scrambled, m), "key {key}");
        assert!(scrambled.iter().zip(&plain).filter(|(s, p)| s == p).count() < 4);
    }
    // Every one of the 16 dimensions stays one point per stratum of 1/2^m after scrambling (the design's path).
    let design = Design::new(Sampling::Sobol, SOBOL_MAX_DIMENSION, 1 << m, 11).unwrap();
    let points: Vec<Vec<(f64, f64)>> = (0..1 << m).map(|i| design.uniforms(2, i, SOBOL_MAX_DIMENSION)).collect();
    for dim in 0..SOBOL_MAX_DIMENSION {
        assert_eq!(strata_of(points.iter().map(|u| u[dim].0), 1 << m), (0..1 << m).collect::<Vec<_>>(), "dim {dim}");
    }
}

#[test]
fn a_scrambled_point_is_uniform_over_replicates() {
    // Point 5 of many replicates: its coordinate is uniform on (0, 1) (mean 1/2, variance 1/12).
    let design = Design::new(Sampling::Sobol, 2, 64, 1).unwrap();
    let n = 20_000;
    let ps: Vec<f64> = (0..n).map(|r| design.uniforms(r, 5, 2)[1].0).collect();
    let mean = ps.iter().sum::<f64>() / n as f64;
    let var = ps.iter().map(|p| (p - mean) * (p - mean)).sum::<f64>() / (n - 1) as f64;
    assert!((mean - 0.5).abs() < 4.0 * (1.0 / 12.0 / n as f64).sqrt(), "{mean}");
    assert!((var - 1.0 / 12.0).abs() < 0.003, "{var}");
}

/// The R replicate estimates of `E[f(xi)]` over Gaussian germs, and their mean.
fn estimates(sampling: Sampling, f: impl Fn(&[f64]) -> f64, dims: usize, n: u64, r: u64, seed: u64) -> (f64, Vec<f64>) {
    let inputs = vec![Distribution::Normal { mean: 0.0, std: 1.0 }; dims];
    let design = Design::new(sampling, dims, n / r, seed).unwrap();
    let per: Vec<f64> =
        (0..r).map(|rep| (0..n / r).map(|i| f(&design.germs(&inputs, rep, i))).sum::<f64>() / (n / r) as f64).collect();
    (per.iter().sum::<f64>() / r as f64, per)
}

#[test]
fn sobol_integrates_smooth_gaussian_moments_far_below_random_error() {
    // E[exp(xi_1)] = e^(1/2) with Var = e^2 - e, and E[xi_2^2] = 1 with Var = 2: random sampling's standard
    // error at N = 4096 is sqrt(Var / N); scrambled Sobol points do far better on both (and on their product).
    let n = 4096;
    // The product, whose heavy tails in two germs at once the points fill less evenly, gains less.
    // (integrand, exact mean, variance, the gain over random sampling asserted)
    type Case<'a> = (&'a dyn Fn(&[f64]) -> f64, f64, f64, f64);
    let cases: [Case; 3] = [
        (&|x| x[0].exp(), 0.5f64.exp(), 1f64.exp().powi(2) - 1f64.exp(), 10.0),
        (&|x| x[1] * x[1], 1.0, 2.0, 10.0),
        (&|x| x[0].exp() * x[1] * x[1], 0.5f64.exp(), 3.0 * 2f64.exp() - 1f64.exp(), 4.0),
    ];
    for (k, (f, exact, var, gain)) in cases.iter().enumerate() {
        let random_se = (var / n as f64).sqrt();
        let errors: Vec<f64> = (0..6).map(|seed| estimates(Sampling::Sobol, f, 2, n, 1, seed).0 - exact).collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        eprintln!("case {k}: sobol rms error {rms:.3e}, random's {random_se:.3e}");
        assert!(rms < random_se / gain, "case {k}: sobol rms error {rms:.3e}, random's {random_se:.3e}");
    }
}

#[test]
fn sobol_beats_random_in_all_sixteen_dimensions() {
    // A smooth product over 16 germs: E[prod (1 + xi_j / 4)] = 1, Var = (1 + 1/16)^16 - 1.
    let f = |x: &[f64]| x.iter().map(|&xi| 1.0 + xi / 4.0).product::<f64>();
    let n = 4096;
    let random_se = ((17.0f64 / 16.0).powi(16) - 1.0).sqrt() / (n as f64).sqrt();
    let errors: Vec<f64> = (0..6).map(|s| estimates(Sampling::Sobol, f, 16, n, 1, s).0 - 1.0).collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(rms < random_se / 3.0, "sobol rms error {rms:.3e}, random's {random_se:.3e}");
}

#[test]
fn latin_hypercube_removes_the_additive_part_of_the_variance() {
    // f = exp(xi_1) + xi_2^2 is additive, which Latin hypercube sampling integrates at far below random error.
    let n = 4096;
    let f = |x: &[f64]| x[0].exp() + x[1] * x[1];
    let random_se = ((1f64.exp().powi(2) - 1f64.exp() + 2.0) / n as f64).sqrt();
    let errors: Vec<f64> = (0..6).map(|s| estimates(Sampling::Lhs, f, 2, n, 1, s).0 - 0.5f64.exp() - 1.0).collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(rms < random_se / 10.0, "lhs rms error {rms:.3e}, random's {random_se:.3e}");
}

#[test]
fn the_replicate_standard_error_covers_the_true_value() {
    // 16 replicates: the estimate sits within a few of its standard errors (spread / sqrt(R)) of the truth,
    // over many seeds, for both designs; and the standard error is honest, not tiny by accident.
    let f = |x: &[f64]| x[0].exp() * (1.0 + x[1]);
    for sampling in [Sampling::Lhs, Sampling::Sobol] {
        let mut z2 = 0.0;
        let seeds = 24;
        for seed in 0..seeds {
            let (est, per) = estimates(sampling, f, 2, 1024, 16, seed);
            let r = per.len() as f64;
            let var = per.iter().map(|e| (e - est) * (e - est)).sum::<f64>() / (r - 1.0);
            let z = (est - 0.5f64.exp()) / (var / r).sqrt();
            assert!(z.abs() < 5.0, "{sampling:?} seed {seed}: z = {z}");
            z2 += z * z;
        }
        // Student's t with 15 degrees of freedom has variance 15/13; the mean of 24 z^2 lies well within 0.3 to 3.
        let mean_z2 = z2 / seeds as f64;
        assert!((0.3..3.0).contains(&mean_z2), "{sampling:?}: mean z^2 {mean_z2}");
    }
}

#[test]
fn a_sobol_design_refuses_what_it_has_no_numbers_for() {
    assert!(Design::new(Sampling::Sobol, SOBOL_MAX_DIMENSION + 1, 8, 0).is_err());
    assert!(Design::new(Sampling::Sobol, 2, 1 << 33, 0).is_err());
    assert!(Design::new(Sampling::Random, 2, 8, 0).is_err());
}

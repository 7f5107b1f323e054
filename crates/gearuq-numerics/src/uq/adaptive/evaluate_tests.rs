//! The tests of [`super`]: the compiled Gauss-Kronrod differences against the entry loop they replaced.

use super::*;

/// Values of both signs, zeros of both signs, and a NaN among them.
fn values(n: usize, seed: usize) -> Vec<f64> {
    (0..n)
        .map(|i| match (i * 7 + seed) % 23 {
            0 => 0.0,
            1 => -0.0,
            2 if i > 40 => f64::NAN,
            k => ((i * 7919 + seed * 104_729) % 1000) as f64 / 37.0 - 13.0 + 1e-9 * k as f64,
        })
        .collect()
}

#[test]
fn the_compiled_differences_give_the_entry_loops_bits() {
    let (columns, points) = (5, 61);
    let n = columns * points;
    let (k1, k2, g1, g2) = (values(n, 1), values(n, 2), values(n, 3), values(n, 4));
    let governed = [true, false, true, true, false];
    let start: Vec<f32> = values(n, 5).iter().map(|&x| x.abs() as f32).collect();
    let (mut d1, mut d2) = (start.clone(), start.clone());
    let (n1, n2) = add_differences((&k1, &k2), (&g1, &g2), &governed, (&mut d1, &mut d2), false, (0.0, 0.0));
    // The first germ writes over what the vectors held (NaN, zeros of both signs): the bits of adding into
    // zeros.
    let stale = [f32::NAN, -0.0, 0.0, 7.25];
    let stale: Vec<f32> = (0..n).map(|e| stale[e % stale.len()]).collect();
    let (mut w1, mut w2) = (stale.clone(), stale);
    let written = add_differences((&k1, &k2), (&g1, &g2), &governed, (&mut w1, &mut w2), true, (0.0, 0.0));
    let (mut x1, mut x2) = (vec![0.0_f32; n], vec![0.0_f32; n]);
    let added = add_differences((&k1, &k2), (&g1, &g2), &governed, (&mut x1, &mut x2), false, (0.0, 0.0));
    let fbits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!((fbits(&w1), fbits(&w2)), (fbits(&x1), fbits(&x2)), "written over stale values");
    assert_eq!((written.0.to_bits(), written.1.to_bits()), (added.0.to_bits(), added.1.to_bits()));
    // In two runs of points, the second continuing the first's norms (a box finished a tile at a time): the
    // same bits.
    let cut = 23 * columns;
    let (mut t1, mut t2) = (vec![0.0_f32; n], vec![0.0_f32; n]);
    let (head1, tail1) = t1.split_at_mut(cut);
    let (head2, tail2) = t2.split_at_mut(cut);
    let half = add_differences(
        (&k1[..cut], &k2[..cut]),
        (&g1[..cut], &g2[..cut]),
        &governed,
        (head1, head2),
        true,
        (0.0, 0.0),
    );
    let (k, g) = ((&k1[cut..], &k2[cut..]), (&g1[cut..], &g2[cut..]));
    let whole = add_differences(k, g, &governed, (tail1, tail2), true, half);
    assert_eq!((fbits(&t1), fbits(&t2)), (fbits(&x1), fbits(&x2)), "in two runs");
    assert_eq!((whole.0.to_bits(), whole.1.to_bits()), (added.0.to_bits(), added.1.to_bits()), "in two runs");
    // The loop it replaced: entry by entry, point-major.
    let (mut e1, mut e2) = (start.clone(), start);
    let (mut m1, mut m2) = (0.0_f64, 0.0_f64);
    for e in 0..n {
        let a = (k1[e] - g1[e]).abs();
        let b = (k2[e] - g2[e]).abs();
        e1[e] += a as f32;
        e2[e] += b as f32;
        if governed[e % columns] {
            m1 += a * a;
            m2 += b * b;
        }
    }
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&d1), bits(&e1));
    assert_eq!(bits(&d2), bits(&e2));
    assert_eq!((n1.to_bits(), n2.to_bits()), (m1.to_bits(), m2.to_bits()));
    assert!(n1.is_nan(), "a NaN difference in a governed column reaches the norm");
    // Without the NaNs the norms are finite and positive.
    let clean = |v: Vec<f64>| v.into_iter().map(|x| if x.is_nan() { 1.5 } else { x }).collect::<Vec<_>>();
    let (k1, g1) = (clean(k1), clean(g1));
    let (n1, _) = add_differences((&k1, &k2), (&g1, &g2), &governed, (&mut d1, &mut d2), false, (0.0, 0.0));
    assert!(n1.is_finite() && n1 > 0.0);
}

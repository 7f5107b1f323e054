//! PC's QoI draws where the mesh is the same for every germ: each QoI's per-step value is a dot product of
//! the basis at the draw with that step's coefficients, so a block of draws is a small matrix product (the
//! window's coefficient rows times the block's basis values), done lane by lane over the block so that the
//! draws' sums run side by side instead of one dependent chain per draw.

use rayon::prelude::*;

use super::basis::Basis;
use super::qoi::{separated, Accumulator, Output, Qoi, Quantity};

/// Draws per block: the lanes of the product's inner loop.
const BLOCK: usize = 8;

/// The QoIs `qois` at the germ points `germs`, per QoI: `tables[k]` holds QoI k's coefficients at every step
/// of its window (`step * basis.len() + m`). Each value has the bits of the per-draw dot product
/// `row.iter().zip(&psi).map(|(c, p)| c * p).sum()` fed to an [`Accumulator`].
pub(crate) fn fixed_mesh_values(basis: &Basis, qois: &[Qoi], tables: &[Vec<f64>], germs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let blocks: Vec<Vec<Vec<f64>>> =
        germs.par_chunks(BLOCK).map(|block| block_values(basis, qois, tables, block)).collect();
    let mut out = vec![Vec::with_capacity(germs.len()); qois.len()];
    for per_draw in blocks.iter().flatten() {
        for (column, &v) in out.iter_mut().zip(per_draw) {
            column.push(v);
        }
    }
    out
}

/// One block's QoI values, per draw.
fn block_values(basis: &Basis, qois: &[Qoi], tables: &[Vec<f64>], block: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let (nb, n) = (basis.len(), block.len());
    // psi[m][b]: basis polynomial m at draw b (0 in the lanes past the block's draws, which are not read).
    let mut psi = vec![[0.0; BLOCK]; nb];
    for (b, xi) in block.iter().enumerate() {
        for (m, p) in basis.eval(xi).into_iter().enumerate() {
            psi[m][b] = p;
        }
    }
    let mut out = vec![Vec::with_capacity(qois.len()); n];
    for (qoi, table) in qois.iter().zip(tables) {
        let mut accs: [Accumulator; BLOCK] = std::array::from_fn(|_| Accumulator::new(*qoi));
        for row in table.chunks_exact(nb) {
            // `Iterator::sum` of f64 folds from -0.0 in order: so does each lane here, for the same bits.
            let mut y = [-0.0; BLOCK];
            for (c, p) in row.iter().zip(&psi) {
                for (y, p) in y.iter_mut().zip(p) {
                    *y += c * p;
                }
            }
            for (acc, &y) in accs.iter_mut().zip(&y).take(n) {
                feed(acc, qoi, y);
            }
        }
        for (values, acc) in out.iter_mut().zip(&accs) {
            values.push(acc.value());
        }
    }
    out
}

/// Adds the expansion's value `y` of the QoI's output at one step: the contact count, the separation
/// indicator, or the value itself.
fn feed(acc: &mut Accumulator, qoi: &Qoi, y: f64) {
    match qoi.quantity {
        Quantity::ContactLoss => acc.add_contact(y < 0.0),
        Quantity::Statistic { output: Output::Separated, .. } => acc.add(separated(y)),
        _ => acc.add(y),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uq::basis::Family;
    use crate::uq::qoi::{Statistic, Window};

    /// The per-draw form the blocks replace: one dot product per step and draw.
    fn per_draw(basis: &Basis, qois: &[Qoi], tables: &[Vec<f64>], germs: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let nb = basis.len();
        let per_draw: Vec<Vec<f64>> = germs
            .iter()
            .map(|xi| {
                let psi = basis.eval(xi);
                qois.iter()
                    .zip(tables)
                    .map(|(qoi, table)| {
                        let mut acc = Accumulator::new(*qoi);
                        for row in table.chunks_exact(nb) {
                            let y: f64 = row.iter().zip(&psi).map(|(c, p)| c * p).sum();
                            feed(&mut acc, qoi, y);
                        }
                        acc.value()
                    })
                    .collect()
            })
            .collect();
        (0..qois.len()).map(|c| per_draw.iter().map(|v| v[c]).collect()).collect()
    }

    #[test]
    fn blocked_draws_equal_the_per_draw_dot_products_bit_for_bit() {
        let window = Window { first: 0, last: 40 };
        let statistic = |statistic| Quantity::Statistic { output: Output::Dte, statistic };
        let qois: Vec<Qoi> = [
            statistic(Statistic::Rms),
            statistic(Statistic::PeakToPeak),
            statistic(Statistic::MaxAbs),
            statistic(Statistic::Min),
            Quantity::DynamicFactor,
            Quantity::ContactLoss,
        ]
        .into_iter()
        .map(|quantity| Qoi { quantity, window })
        .collect();
        for (families, order) in [(vec![Family::Hermite], 8), (vec![Family::Legendre, Family::Hermite], 3)] {
            let basis = Basis::total_degree(families.clone(), order);
            let nb = basis.len();
            // A deterministic spread of coefficients (some exactly zero) and of germs, 29 of them: three full
            // blocks and a partial one.
            let tables: Vec<Vec<f64>> = (0..qois.len())
                .map(|k| {
                    (0..41 * nb).map(|i| ((i * 7 + k * 13) % 17) as f64 * 0.3 - 2.4 + (i as f64).sin() * 1e-3).collect()
                })
                .collect();
            let germs: Vec<Vec<f64>> = (0..29)
                .map(|i| {
                    families.iter().enumerate().map(|(g, _)| ((i * 5 + g * 3) as f64 * 0.77).sin() * 0.95).collect()
                })
                .collect();
            let blocked = fixed_mesh_values(&basis, &qois, &tables, &germs);
            let reference = per_draw(&basis, &qois, &tables, &germs);
            assert_eq!(blocked.len(), qois.len());
            for (b, r) in blocked.iter().zip(&reference) {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(b), bits(r), "{families:?}");
            }
        }
    }
}

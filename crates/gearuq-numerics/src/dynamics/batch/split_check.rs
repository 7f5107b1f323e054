//! The check a folded split form passes before it is used: that it solves the system's own effective-stiffness
//! equations. The split is built from the 2x2 blocks and one rank-one term, each fitted to the matrices to
//! round-off ([`super::split`]); this checks the result of that construction (the block inverses, the
//! Sherman-Morrison corrections, the folding) against the matrices it came from, without inverting them.
//!
//! The step from level l to l' solves `Khat_l' du = y` with `y = g_l + g_l' - (K_l + K_l') u + a2 M v`
//! (see the [module doc](super)). For probe states the check solves with the split form and applies
//! `Khat_l' = K_l' + a0 M + a1 C` to the increment: the residual must be within [`SPLIT_CHECK`] of the size
//! of the terms, row by row (a componentwise backward error). O(N^2) per level pair, where building the dense operators to
//! compare with costs N x N solves per level pair.

use nalgebra::DMatrix;

use super::split::Fused;
use crate::dynamics::NewmarkConstants;

/// How closely the split step must solve the effective-stiffness equations (its residual relative to the size
/// of the terms) for the split to be used: far looser than its round-off (1e-15), far tighter than any mistake.
const SPLIT_CHECK: f64 = 1e-10;

/// The equations each level's step solves, row-major fixed-size arrays.
pub(super) struct Equations<const N: usize> {
    /// Per level: `Khat_l = K_l + a0 M + a1 C`.
    effective: Vec<[[f64; N]; N]>,
    /// Per level: `K_l`.
    stiffness: Vec<[[f64; N]; N]>,
    /// Per level: the dynamic load `g_l`.
    loads: Vec<[f64; N]>,
    /// `a2 M` (diagonal: the split form exists only for a diagonal M).
    momentum: [f64; N],
}

impl<const N: usize> Equations<N> {
    /// The equations of the levels whose stiffness and dynamic load are `stiffness[l]` and `loads[l]`.
    pub(super) fn new(
        mass: &DMatrix<f64>,
        damping: &DMatrix<f64>,
        dt: f64,
        stiffness: &[&DMatrix<f64>],
        loads: &[[f64; N]],
    ) -> Self {
        let c = NewmarkConstants::new(dt);
        let rows = |k: &DMatrix<f64>| -> [[f64; N]; N] { std::array::from_fn(|i| std::array::from_fn(|j| k[(i, j)])) };
        let effective = stiffness
            .iter()
            .map(|k| {
                std::array::from_fn(|i| {
                    std::array::from_fn(|j| c.a0 * mass[(i, j)] + c.a1 * damping[(i, j)] + k[(i, j)])
                })
            })
            .collect();
        Equations {
            effective,
            stiffness: stiffness.iter().map(|k| rows(k)).collect(),
            loads: loads.to_vec(),
            momentum: std::array::from_fn(|i| c.a2 * mass[(i, i)]),
        }
    }
}

impl<const N: usize> Fused<N> {
    /// Whether this split solves `equations` (one per level, as many as its levels) for every level pair, to
    /// [`SPLIT_CHECK`]: the velocity part for a probe v per destination level, and per level pair the
    /// displacement part for a probe u and the load part. Each part is checked on its own, so that none hides
    /// the others' errors under its size. The probe u has no zero entry and a large `L . u`, so that every
    /// coefficient of the step (the blocks, the mesh terms, the corrections) takes part. Levels with the same
    /// equations (a backlash mesh's drive and back contact) share the velocity and displacement parts where
    /// their stored rows are the same bits; every pair's load part is its own.
    pub(super) fn solves(&self, equations: &Equations<N>) -> bool {
        let levels = self.correction.len();
        if equations.effective.len() != levels {
            return false;
        }
        let zero = [0.0; N];
        let norm = |x: &[f64; N]| x.iter().map(|y| y * y).sum::<f64>().sqrt();
        let base: [f64; N] = std::array::from_fn(|i| 1.0 + (i as f64 + 1.0).sqrt() / N as f64);
        let along = (0..N).map(|i| base[i] * self.line[i]).sum::<f64>();
        let reach = norm(&self.line);
        let lift = if reach > 0.0 { along.signum() * norm(&base) / reach } else { 0.0 };
        let probe_u: [f64; N] = std::array::from_fn(|i| base[i] + lift * self.line[i]);
        let probe_v: [f64; N] = std::array::from_fn(|i| if i % 2 == 0 { base[N - 1 - i] } else { -base[N - 1 - i] });
        // Per level, not per pair: `K_l u` and `|K_l| |u|`, from which each pair's right-hand side and its size
        // are sums (a pair's own `(K_l + K_l') u` differs from the sum of the two by round-off only).
        let applied: Vec<([f64; N], [f64; N])> = equations
            .stiffness
            .iter()
            .map(|k| {
                let times = std::array::from_fn(|i| (0..N).map(|j| k[i][j] * probe_u[j]).sum::<f64>());
                let size = std::array::from_fn(|i| (0..N).map(|j| k[i][j].abs() * probe_u[j].abs()).sum::<f64>());
                (times, size)
            })
            .collect();
        // Each level's first level with the same equations and correction, bit for bit (a backlash mesh's drive
        // and back contact share both): a pair between two such levels whose own stored rows equal those of
        // the pair between their first levels has that pair's displacement residual, so it is not worked out
        // twice. Every pair's rows are still checked: by that comparison or by their own residual.
        let first: Vec<usize> =
            (0..levels).map(|l| (0..l).find(|&m| self.same_level(equations, m, l)).unwrap_or(l)).collect();
        let velocity = (0..levels).filter(|&to| first[to] == to).all(|to| {
            let du = self.step(0, to, &zero, &probe_v, false);
            let y: [f64; N] = std::array::from_fn(|i| equations.momentum[i] * probe_v[i]);
            balanced(&equations.effective[to], &du, &y, &y.map(f64::abs))
        });
        let mut displaced = vec![false; levels * levels];
        velocity
            && (0..levels * levels).all(|pair| {
                let (from, to) = (pair / levels, pair % levels);
                let shared = first[from] * levels + first[to];
                displaced[pair] = if shared != pair && self.same_rows(shared, pair) {
                    displaced[shared]
                } else {
                    let du = self.step(from, to, &probe_u, &zero, false);
                    let ((k_from, s_from), (k_to, s_to)) = (&applied[from], &applied[to]);
                    let y: [f64; N] = std::array::from_fn(|i| -(k_from[i] + k_to[i]));
                    let size: [f64; N] = std::array::from_fn(|i| s_from[i] + s_to[i]);
                    balanced(&equations.effective[to], &du, &y, &size)
                };
                let (g_from, g_to) = (&equations.loads[from], &equations.loads[to]);
                let forced = self.step(from, to, &zero, &zero, true);
                let load: [f64; N] = std::array::from_fn(|i| g_from[i] + g_to[i]);
                displaced[pair]
                    && balanced(
                        &equations.effective[to],
                        &forced,
                        &load,
                        &std::array::from_fn(|i| g_from[i].abs() + g_to[i].abs()),
                    )
            })
    }

    /// Whether levels `a` and `b` have the same equations' matrices and the same correction, bit for bit.
    fn same_level(&self, equations: &Equations<N>, a: usize, b: usize) -> bool {
        let (stiffness, effective) = (&equations.stiffness, &equations.effective);
        identical(stiffness[a].as_flattened(), stiffness[b].as_flattened())
            && identical(effective[a].as_flattened(), effective[b].as_flattened())
            && identical(&self.correction[a], &self.correction[b])
    }

    /// Whether level pairs `a` and `b` have the same stored displacement rows (mesh term and `a`), bit for bit.
    fn same_rows(&self, a: usize, b: usize) -> bool {
        identical(&self.mesh[a], &self.mesh[b]) && identical(&self.position_dot[a], &self.position_dot[b])
    }
}

/// Whether `a` and `b` hold the same bits (`==` on f64 has -0 equal to 0 and NaN unequal to itself).
fn identical(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Whether `effective du = y` holds row by row to [`SPLIT_CHECK`] of the row's size, `|effective| |du|` plus
/// `size` (the magnitudes of the terms that make up y). Row by row, not against the largest row: the gear's
/// rows differ in size by orders of magnitude (rotations and translations), and an error in a small row
/// must not hide under a large one. False for anything non-finite.
fn balanced<const N: usize>(effective: &[[f64; N]; N], du: &[f64; N], y: &[f64; N], size: &[f64; N]) -> bool {
    (0..N).all(|i| {
        let row = &effective[i];
        let residual = (0..N).map(|j| row[j] * du[j]).sum::<f64>() - y[i];
        let scale = (0..N).map(|j| (row[j] * du[j]).abs()).sum::<f64>() + size[i];
        residual.is_finite() && scale.is_finite() && residual.abs() <= SPLIT_CHECK * scale
    })
}

//! The split form of one system's step (see the [module doc](super)): finding it from the matrices (the 2x2
//! blocks, the rank-one mesh term, the block solve and the Sherman-Morrison correction), folding it into the
//! coefficients the kernels run ([`Fused`]); `split_check.rs` checks it before it is used.

use nalgebra::DMatrix;

use super::split_check::Equations;
use crate::dynamics::{BacklashSystem, Contact, LinearSystem, NewmarkConstants};

/// The split form of `system`'s step of `dt`, folded, if the system has one, not yet checked: [`verified`]
/// checks it. Call it on a checked system only ([`LinearSystem::check`]).
pub(super) fn candidate<const N: usize>(system: &LinearSystem, dt: f64) -> Option<Fused<N>> {
    Split::new(system, dt)?.fuse()
}

/// `candidate` if it solves `system`'s effective-stiffness equations (see [`super::split_check`]); `None` means
/// the dense form.
pub(super) fn verified<const N: usize>(candidate: Fused<N>, system: &LinearSystem, dt: f64) -> Option<Fused<N>> {
    let stiffness: Vec<&DMatrix<f64>> = system.stiffness.iter().collect();
    let loads: Vec<[f64; N]> = (0..stiffness.len())
        .map(|l| {
            let g = system.dynamic_load(l);
            std::array::from_fn(|i| g[i])
        })
        .collect();
    let equations = Equations::new(&system.mass, &system.damping, dt, &stiffness, &loads);
    Some(candidate).filter(|s| s.solves(&equations))
}

/// The split step of one system (see the [module doc](super)). Coordinates pair up as `(2m, 2m + 1)`: row i of a
/// 2x2-block-diagonal matrix is its diagonal entry and the entry at the partner `i ^ 1`.
#[derive(Clone)]
struct Split<const N: usize> {
    /// `-2 Kb`, diagonal and partner entries of each row.
    stiffness_diag: [f64; N],
    stiffness_pair: [f64; N],
    /// S^-1, likewise.
    solve_diag: [f64; N],
    solve_pair: [f64; N],
    /// `a2 M` (diagonal).
    momentum: [f64; N],
    /// The rank-one direction L.
    line: [f64; N],
    /// `S^-1 L` and `L^T S^-1 L`, for the Sherman-Morrison corrections.
    solved_line: [f64; N],
    reach: f64,
    /// Per level l: `kappa_l`, the coefficient of `L L^T` in `K_l`.
    kappa: Vec<f64>,
    /// Per level l: `mu_l`, the coefficient of `L L^T` in `Khat_l`.
    mu: Vec<f64>,
    /// Per level l: the dynamic load `g_l`.
    loads: Vec<[f64; N]>,
}

/// The split step with its two stages folded into one, the form the kernels run:
///
/// `du = f + W u + V v + lambda s - c_l' t`, `s = L . u`, `t = a . u + b . v + e`
///
/// (`W = S^-1 (-2 Kb)`, `V = S^-1 a2 M`, `f = S^-1 g`, `lambda = S^-1 mesh`; `t = L . z` expanded in u and v).
/// Both dot products depend only on the state, not on each other, which shortens the dependent chain of a
/// step from five stages to three.
#[derive(Clone)]
pub(super) struct Fused<const N: usize> {
    /// W, diagonal and partner entries of each row.
    pub(super) position_diag: [f64; N],
    pub(super) position_pair: [f64; N],
    /// V, likewise.
    pub(super) velocity_diag: [f64; N],
    pub(super) velocity_pair: [f64; N],
    /// L.
    pub(super) line: [f64; N],
    /// b.
    pub(super) velocity_dot: [f64; N],
    /// Per level pair: f, lambda, a, e.
    pub(super) shift: Vec<[f64; N]>,
    pub(super) mesh: Vec<[f64; N]>,
    pub(super) position_dot: Vec<[f64; N]>,
    pub(super) offset: Vec<f64>,
    /// Per destination level: c.
    pub(super) correction: Vec<[f64; N]>,
}

impl<const N: usize> Split<N> {
    /// The folded coefficients (see [`Fused`]).
    fn fuse(&self) -> Option<Fused<N>> {
        let (mesh, load, correction) = self.pairs()?;
        let (sd, sp) = (&self.solve_diag, &self.solve_pair);
        let (kd, kp, m) = (&self.stiffness_diag, &self.stiffness_pair, &self.momentum);
        let solve = |x: &[f64; N]| -> [f64; N] { std::array::from_fn(|i| sd[i] * x[i] + sp[i] * x[i ^ 1]) };
        // r = S^-T L, so that L . (S^-1 y) = r . y.
        let r: [f64; N] = std::array::from_fn(|k| self.line[k] * sd[k] + self.line[k ^ 1] * sp[k ^ 1]);
        let dot = |a: &[f64; N], b: &[f64; N]| (0..N).map(|i| a[i] * b[i]).sum::<f64>();
        Some(Fused {
            position_diag: std::array::from_fn(|i| sd[i] * kd[i] + sp[i] * kp[i ^ 1]),
            position_pair: std::array::from_fn(|i| sd[i] * kp[i] + sp[i] * kd[i ^ 1]),
            velocity_diag: std::array::from_fn(|i| sd[i] * m[i]),
            velocity_pair: std::array::from_fn(|i| sp[i] * m[i ^ 1]),
            line: self.line,
            velocity_dot: std::array::from_fn(|j| r[j] * m[j]),
            shift: load.iter().map(solve).collect(),
            mesh: mesh.iter().map(solve).collect(),
            position_dot: mesh
                .iter()
                .map(|rho| {
                    let along = dot(&r, rho);
                    std::array::from_fn(|j| r[j] * kd[j] + r[j ^ 1] * kp[j ^ 1] + along * self.line[j])
                })
                .collect(),
            offset: load.iter().map(|g| dot(&r, g)).collect(),
            correction,
        })
    }

    /// Per level pair (from l to l'): `-(kappa_l + kappa_l') L` and `g_l + g_l'`; per destination level l': the
    /// correction `c_l' = mu_l' S^-1 L / (1 + mu_l' L^T S^-1 L)`. None if a Sherman-Morrison denominator vanishes.
    #[allow(clippy::type_complexity)]
    fn pairs(&self) -> Option<(Vec<[f64; N]>, Vec<[f64; N]>, Vec<[f64; N]>)> {
        let levels = self.kappa.len();
        let mut correction = Vec::with_capacity(levels);
        for &mu in &self.mu {
            let denominator = 1.0 + mu * self.reach;
            if !(denominator.is_finite() && denominator != 0.0) {
                return None;
            }
            correction.push(std::array::from_fn(|i| mu / denominator * self.solved_line[i]));
        }
        let mut mesh = Vec::with_capacity(levels * levels);
        let mut load = Vec::with_capacity(levels * levels);
        for (from, g) in self.kappa.iter().zip(&self.loads) {
            for (to, h) in self.kappa.iter().zip(&self.loads) {
                let kappa = from + to;
                mesh.push(std::array::from_fn(|i| -kappa * self.line[i]));
                load.push(std::array::from_fn(|i| g[i] + h[i]));
            }
        }
        Some((mesh, load, correction))
    }

    /// The split of the same system with a backlash mesh: each level l becomes three, `3 l + s` for the
    /// contact states s of [`Contact::ALL`], with the stiffness and load of [`BacklashSystem::state`]. Drive
    /// contact keeps level l's own coefficients and load, so its operators are the linear split's bit for bit;
    /// apart, the mesh leaves K (`kappa = 0`) and keeps only its damping in Khat (`mu_l - kappa_l`).
    fn with_contact(&self, system: &BacklashSystem) -> Split<N> {
        let mut out = self.clone();
        let states = self.kappa.len() * 3;
        (out.kappa, out.mu, out.loads) = (Vec::with_capacity(states), Vec::with_capacity(states), Vec::new());
        for (level, (&kappa, &mu)) in self.kappa.iter().zip(&self.mu).enumerate() {
            for contact in Contact::ALL {
                let (kappa_s, mu_s) = match contact {
                    Contact::Drive | Contact::Back => (kappa, mu),
                    Contact::Apart => (0.0, mu - kappa),
                };
                let load = system.state_load(level, contact);
                out.kappa.push(kappa_s);
                out.mu.push(mu_s);
                out.loads.push(std::array::from_fn(|i| load[i]));
            }
        }
        out
    }
}

/// The folded split form of `system`'s backlash step of `dt` (levels `3 l + s`, see [`Split::with_contact`]),
/// if its linear system has a split form and the result solves each contact state's own effective-stiffness
/// equations (see [`super::split_check`]). Call it on a checked system only ([`BacklashSystem::check`]).
pub(super) fn find_with_contact<const N: usize>(system: &BacklashSystem, dt: f64) -> Option<Fused<N>> {
    verified_with_contact(contact_candidate(system, dt)?, system, dt)
}

/// The folded split form of `system`'s backlash step, not yet checked: [`verified_with_contact`] checks it.
pub(super) fn contact_candidate<const N: usize>(system: &BacklashSystem, dt: f64) -> Option<Fused<N>> {
    let split = Split::new(&system.linear, dt)?;
    // Without a switching rank-one term the split has no mesh direction to take away when the teeth part.
    if split.line.iter().all(|&x| x == 0.0) {
        return None;
    }
    split.with_contact(system).fuse()
}

/// `candidate` if it solves the effective-stiffness equations of each of `system`'s contact states.
pub(super) fn verified_with_contact<const N: usize>(
    candidate: Fused<N>,
    system: &BacklashSystem,
    dt: f64,
) -> Option<Fused<N>> {
    let levels = system.linear.stiffness.len();
    let stiffness: Vec<&DMatrix<f64>> = (0..levels)
        .flat_map(|l| {
            Contact::ALL.map(|s| match s {
                Contact::Drive | Contact::Back => &system.linear.stiffness[l],
                Contact::Apart => &system.structural,
            })
        })
        .collect();
    let loads: Vec<[f64; N]> = (0..levels)
        .flat_map(|l| Contact::ALL.map(|s| system.state_load(l, s)))
        .map(|g| std::array::from_fn(|i| g[i]))
        .collect();
    let equations = Equations::new(&system.linear.mass, &system.linear.damping, dt, &stiffness, &loads);
    Some(candidate).filter(|s| s.solves(&equations))
}

/// How far a matrix may be from the split form, relative to its largest entry: a few roundings of the
/// arithmetic that built it. Dropping a remainder this small perturbs the step at round-off.
const SPLIT_TOLERANCE: f64 = 1e-13;

impl<const N: usize> Split<N> {
    /// The split form of `system`'s step of `dt`, if its matrices have it (see the [module doc](super)).
    fn new(system: &LinearSystem, dt: f64) -> Option<Self> {
        use nalgebra::DVector;
        if !N.is_multiple_of(2) || system.dof() != N {
            return None;
        }
        let off_block = |i: usize, j: usize| i / 2 != j / 2;
        let mass = &system.mass;
        if (0..N).any(|i| (0..N).any(|j| i != j && mass[(i, j)] != 0.0)) {
            return None;
        }
        let c = NewmarkConstants::new(dt);
        let levels = system.stiffness.len();
        let k0 = &system.stiffness[0];
        // The switching term: every level differs from level 0 by a multiple of one L L^T.
        let diffs: Vec<DMatrix<f64>> = system.stiffness.iter().map(|k| k - k0).collect();
        let widest = diffs.iter().max_by(|a, b| a.amax().total_cmp(&b.amax())).expect("at least one level");
        let mut line = DVector::<f64>::zeros(N);
        let mut delta = vec![0.0; levels];
        if widest.amax() > 0.0 {
            let j = (0..N).max_by(|&a, &b| widest[(a, a)].abs().total_cmp(&widest[(b, b)].abs())).expect("N > 0");
            if widest[(j, j)] == 0.0 {
                return None;
            }
            line = widest.column(j) / widest[(j, j)].abs().sqrt();
            let llt = &line * line.transpose();
            for (d, diff) in delta.iter_mut().zip(&diffs) {
                *d = diff[(j, j)] / llt[(j, j)];
                if (diff - &llt * *d).amax() > SPLIT_TOLERANCE * widest.amax() {
                    return None;
                }
            }
        }
        let llt = &line * line.transpose();
        // X = (its 2x2 blocks) + coefficient L L^T, the coefficient fitted on the entries off the blocks.
        let split = |x: &DMatrix<f64>| -> Option<(f64, DMatrix<f64>)> {
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..N {
                for j in (0..N).filter(|&j| off_block(i, j)) {
                    num += x[(i, j)] * llt[(i, j)];
                    den += llt[(i, j)] * llt[(i, j)];
                }
            }
            let coefficient = if den > 0.0 { num / den } else { 0.0 };
            let rest = x - &llt * coefficient;
            let worst = (0..N).flat_map(|i| (0..N).map(move |j| (i, j))).filter(|&(i, j)| off_block(i, j));
            if worst.map(|(i, j)| rest[(i, j)].abs()).fold(0.0, f64::max) > SPLIT_TOLERANCE * x.amax() {
                return None;
            }
            Some((coefficient, rest))
        };
        let inertial = mass * c.a0 + &system.damping * c.a1;
        let (mu0, s) = split(&(&inertial + k0))?;
        let (kappa0, kb) = split(k0)?;
        let mut out = Split {
            stiffness_diag: [0.0; N],
            stiffness_pair: [0.0; N],
            solve_diag: [0.0; N],
            solve_pair: [0.0; N],
            momentum: [0.0; N],
            line: [0.0; N],
            solved_line: [0.0; N],
            reach: 0.0,
            kappa: delta.iter().map(|d| kappa0 + d).collect(),
            mu: delta.iter().map(|d| mu0 + d).collect(),
            loads: (0..levels)
                .map(|l| {
                    let g = system.dynamic_load(l);
                    std::array::from_fn(|i| g[i])
                })
                .collect(),
        };
        for b in (0..N).step_by(2) {
            let (a, ab, ba, d) = (s[(b, b)], s[(b, b + 1)], s[(b + 1, b)], s[(b + 1, b + 1)]);
            let det = a * d - ab * ba;
            if !(det.is_finite() && det != 0.0) {
                return None;
            }
            (out.solve_diag[b], out.solve_pair[b]) = (d / det, -ab / det);
            (out.solve_diag[b + 1], out.solve_pair[b + 1]) = (a / det, -ba / det);
        }
        for i in 0..N {
            (out.stiffness_diag[i], out.stiffness_pair[i]) = (-2.0 * kb[(i, i)], -2.0 * kb[(i, i ^ 1)]);
            out.momentum[i] = c.a2 * mass[(i, i)];
            out.line[i] = line[i];
        }
        out.solved_line =
            std::array::from_fn(|i| out.solve_diag[i] * out.line[i] + out.solve_pair[i] * out.line[i ^ 1]);
        out.reach = (0..N).map(|i| out.line[i] * out.solved_line[i]).sum();
        Some(out)
    }
}

impl<const N: usize> Fused<N> {
    /// The increment `u' - u` of one step from level `from` to level `to` (for the check; plain arithmetic,
    /// which is exact enough for it and, unlike `mul_add` without a hardware FMA in the build, cheap).
    pub(super) fn step(&self, from: usize, to: usize, u: &[f64; N], v: &[f64; N], load: bool) -> [f64; N] {
        let pair = from * self.correction.len() + to;
        let dot = |a: &[f64; N], x: &[f64; N]| (0..N).map(|i| a[i] * x[i]).sum::<f64>();
        let s = dot(&self.line, u);
        let (f, e) = if load { (self.shift[pair], self.offset[pair]) } else { ([0.0; N], 0.0) };
        let t = dot(&self.position_dot[pair], u) + dot(&self.velocity_dot, v) + e;
        std::array::from_fn(|i| {
            f[i] + self.position_diag[i] * u[i]
                + self.position_pair[i] * u[i ^ 1]
                + self.velocity_diag[i] * v[i]
                + self.velocity_pair[i] * v[i ^ 1]
                + self.mesh[pair][i] * s
                - self.correction[to][i] * t
        })
    }

    /// Whether this split reproduces the dense operators (`P`, `R` column by column and `f`) to `tolerance` of
    /// their largest entries (the test of the check that replaced this comparison).
    #[cfg(test)]
    pub(super) fn agrees_with(
        &self,
        transition: &[[[f64; N]; N]],
        velocity_gain: &[[[f64; N]; N]],
        forcing: &[[f64; N]],
        tolerance: f64,
    ) -> bool {
        let levels = self.correction.len();
        let amax = |x: &[f64]| x.iter().fold(0.0_f64, |m, y| m.max(y.abs()));
        let close = |a: &[f64; N], b: &[f64; N], within: f64| (0..N).all(|i| (a[i] - b[i]).abs() <= within);
        let zero = [0.0; N];
        (0..levels * levels).all(|pair| {
            let (from, to) = (pair / levels, pair % levels);
            let (p, r) = (&transition[pair], &velocity_gain[to]);
            let (p_tol, r_tol) = (tolerance * amax(p.as_flattened()), tolerance * amax(r.as_flattened()));
            close(&self.step(from, to, &zero, &zero, true), &forcing[pair], tolerance * amax(&forcing[pair]))
                && (0..N).all(|k| {
                    let e: [f64; N] = std::array::from_fn(|i| if i == k { 1.0 } else { 0.0 });
                    let column = self.step(from, to, &e, &zero, false);
                    close(&std::array::from_fn(|i| e[i] + column[i]), &p[k], p_tol)
                        && close(&self.step(from, to, &zero, &e, false), &r[k], r_tol)
                })
        })
    }
}

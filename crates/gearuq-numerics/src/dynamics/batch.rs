//! The Newmark step of [`super::newmark`] for many small systems, one after another, accumulating the
//! power sums of their trajectories as it goes (Monte Carlo and collocation never store a path).
//!
//! Two forms of the same step. The dense form applies the precomputed operators of [`super::Integrator`]:
//! `u' = P u + R v + f`, two N x N products. The split form is for systems like the gear, whose matrices are
//! 2x2-block-diagonal except for one rank-one term that switches with the level (the mesh, `k_l L L^T`):
//! with `K_l = Kb + kappa_l L L^T`, `Khat_l = S + mu_l L L^T` (Kb, S 2x2-block-diagonal) and M diagonal, the
//! step from level l to l' in increment form is
//!
//! `y = a2 M v + g_l + g_l' - 2 Kb u - (kappa_l + kappa_l') L (L . u)`, `z = S^-1 y`,
//! `du = z - c_l' (L . z)`, `u' = u + du`, `v' = (2/dt) du - v`
//!
//! (`Khat_l' du = y`: the effective-stiffness equation minus `Khat_l' u`; Sherman-Morrison gives
//! `c_l' = mu_l' S^-1 L / (1 + mu_l' L^T S^-1 L)`); the kernels run it folded ([`Fused`]). About 8 N fused
//! multiply-adds instead of 2 N^2, a third of the operator data, and more accurate than `P u`: the large
//! `a0 M u` never forms, so rounding is relative to the increment, not to u. [`Stepper::new`] finds the split
//! from the matrices alone (checking it reproduces them to round-off, and the dense operators to 1e-10) and
//! falls back to the dense form for any system without it.
//!
//! For the gear (N = 8) a coordinate of eight systems is one 512-bit vector; the hot loops are compiled for
//! AVX-512 when the processor has it (checked at run time), so the binary runs on any x86-64.

use super::{DynamicsError, Integrator, LinearSystem, NewmarkConstants, Schedule};

/// Step operators of one N-DOF system, column-major fixed-size arrays.
#[derive(Clone)]
pub struct Stepper<const N: usize> {
    /// `transition[pair][k]`: column k of P for the level pair.
    transition: Vec<[[f64; N]; N]>,
    /// `velocity_gain[level][k]`: column k of R for the destination level.
    velocity_gain: Vec<[[f64; N]; N]>,
    /// `forcing[pair]`.
    forcing: Vec<[f64; N]>,
    /// The split form of the step, when the system has one.
    split: Option<Fused<N>>,
    initial_displacement: [f64; N],
    initial_velocity: [f64; N],
    half_a2: f64,
    bound: f64,
}

/// The split step of one system (see the module doc). Coordinates pair up as `(2m, 2m + 1)`: row i of a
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
    /// `mesh[pair] = -(kappa_l + kappa_l') L` for a step from level l to l'.
    mesh: Vec<[f64; N]>,
    /// `correction[l'] = c_l'` for a step into level l'.
    correction: Vec<[f64; N]>,
    /// `load[pair] = g_l + g_l'` (the dynamic loads of the two levels).
    load: Vec<[f64; N]>,
}

/// The split step with its two stages folded into one, the form the kernels run:
///
/// `du = f + W u + V v + lambda s - c_l' t`, `s = L . u`, `t = a . u + b . v + e`
///
/// (`W = S^-1 (-2 Kb)`, `V = S^-1 a2 M`, `f = S^-1 g`, `lambda = S^-1 mesh`; `t = L . z` expanded in u and v).
/// Both dot products depend only on the state, not on each other, which shortens the dependent chain of a
/// step from five stages to three.
#[derive(Clone)]
struct Fused<const N: usize> {
    /// W, diagonal and partner entries of each row.
    position_diag: [f64; N],
    position_pair: [f64; N],
    /// V, likewise.
    velocity_diag: [f64; N],
    velocity_pair: [f64; N],
    /// L.
    line: [f64; N],
    /// b.
    velocity_dot: [f64; N],
    /// Per level pair: f, lambda, a, e.
    shift: Vec<[f64; N]>,
    mesh: Vec<[f64; N]>,
    position_dot: Vec<[f64; N]>,
    offset: Vec<f64>,
    /// Per destination level: c.
    correction: Vec<[f64; N]>,
}

impl<const N: usize> Split<N> {
    /// The folded coefficients (see [`Fused`]).
    fn fuse(&self) -> Fused<N> {
        let (sd, sp) = (&self.solve_diag, &self.solve_pair);
        let (kd, kp, m) = (&self.stiffness_diag, &self.stiffness_pair, &self.momentum);
        let solve = |x: &[f64; N]| -> [f64; N] { std::array::from_fn(|i| sd[i] * x[i] + sp[i] * x[i ^ 1]) };
        // r = S^-T L, so that L . (S^-1 y) = r . y.
        let r: [f64; N] = std::array::from_fn(|k| self.line[k] * sd[k] + self.line[k ^ 1] * sp[k ^ 1]);
        let dot = |a: &[f64; N], b: &[f64; N]| (0..N).map(|i| a[i] * b[i]).sum::<f64>();
        Fused {
            position_diag: std::array::from_fn(|i| sd[i] * kd[i] + sp[i] * kp[i ^ 1]),
            position_pair: std::array::from_fn(|i| sd[i] * kp[i] + sp[i] * kd[i ^ 1]),
            velocity_diag: std::array::from_fn(|i| sd[i] * m[i]),
            velocity_pair: std::array::from_fn(|i| sp[i] * m[i ^ 1]),
            line: self.line,
            velocity_dot: std::array::from_fn(|j| r[j] * m[j]),
            shift: self.load.iter().map(solve).collect(),
            mesh: self.mesh.iter().map(solve).collect(),
            position_dot: self
                .mesh
                .iter()
                .map(|rho| {
                    let along = dot(&r, rho);
                    std::array::from_fn(|j| r[j] * kd[j] + r[j ^ 1] * kp[j ^ 1] + along * self.line[j])
                })
                .collect(),
            offset: self.load.iter().map(|g| dot(&r, g)).collect(),
            correction: self.correction.clone(),
        }
    }
}

/// How far a matrix may be from the split form, relative to its largest entry: a few roundings of the
/// arithmetic that built it. Dropping a remainder this small perturbs the step at round-off.
const SPLIT_TOLERANCE: f64 = 1e-13;

/// How closely the split step must reproduce the dense operators (relative to their largest entry) for the
/// split to be used: far looser than its round-off (1e-15), far tighter than any mistake.
const SPLIT_CHECK: f64 = 1e-10;

/// The pairwise sum of N/2 partial dot products, in a fixed tree (both kernels add in this order).
#[inline(always)]
fn tree_sum(parts: &[f64]) -> f64 {
    match parts.len() {
        0 => 0.0,
        1 => parts[0],
        n => tree_sum(&parts[..n / 2]) + tree_sum(&parts[n / 2..]),
    }
}

impl<const N: usize> Split<N> {
    /// The split form of `system`'s step of `dt`, if its matrices have it (see the module doc).
    fn new(system: &LinearSystem, dt: f64) -> Option<Self> {
        use nalgebra::{DMatrix, DVector};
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
            mesh: Vec::with_capacity(levels * levels),
            correction: Vec::with_capacity(levels),
            load: Vec::with_capacity(levels * levels),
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
        let solved_line: [f64; N] =
            std::array::from_fn(|i| out.solve_diag[i] * out.line[i] + out.solve_pair[i] * out.line[i ^ 1]);
        let reach: f64 = (0..N).map(|i| out.line[i] * solved_line[i]).sum();
        for &d in &delta {
            let mu = mu0 + d;
            let denominator = 1.0 + mu * reach;
            if !(denominator.is_finite() && denominator != 0.0) {
                return None;
            }
            out.correction.push(std::array::from_fn(|i| mu / denominator * solved_line[i]));
        }
        for &from in &delta {
            for &to in &delta {
                let kappa = (kappa0 + from) + (kappa0 + to);
                out.mesh.push(std::array::from_fn(|i| -kappa * out.line[i]));
            }
        }
        let loads: Vec<DVector<f64>> = (0..levels).map(|l| system.dynamic_load(l)).collect();
        for from in &loads {
            for to in &loads {
                out.load.push(std::array::from_fn(|i| from[i] + to[i]));
            }
        }
        Some(out)
    }
}

impl<const N: usize> Fused<N> {
    /// The increment `u' - u` of one step from level `from` to level `to` (for the check; plain arithmetic,
    /// which is exact enough for it and, unlike `mul_add` without a hardware FMA in the build, cheap).
    fn step(&self, from: usize, to: usize, u: &[f64; N], v: &[f64; N], load: bool) -> [f64; N] {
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

    /// Whether this split reproduces the dense operators (`P`, `R` column by column and `f`) to [`SPLIT_CHECK`].
    fn agrees_with(&self, transition: &[[[f64; N]; N]], velocity_gain: &[[[f64; N]; N]], forcing: &[[f64; N]]) -> bool {
        let levels = self.correction.len();
        let amax = |x: &[f64]| x.iter().fold(0.0_f64, |m, y| m.max(y.abs()));
        let close = |a: &[f64; N], b: &[f64; N], tolerance: f64| (0..N).all(|i| (a[i] - b[i]).abs() <= tolerance);
        let zero = [0.0; N];
        (0..levels * levels).all(|pair| {
            let (from, to) = (pair / levels, pair % levels);
            let (p, r) = (&transition[pair], &velocity_gain[to]);
            let (p_tol, r_tol) = (SPLIT_CHECK * amax(p.as_flattened()), SPLIT_CHECK * amax(r.as_flattened()));
            close(&self.step(from, to, &zero, &zero, true), &forcing[pair], SPLIT_CHECK * amax(&forcing[pair]))
                && (0..N).all(|k| {
                    let e: [f64; N] = std::array::from_fn(|i| if i == k { 1.0 } else { 0.0 });
                    let column = self.step(from, to, &e, &zero, false);
                    close(&std::array::from_fn(|i| e[i] + column[i]), &p[k], p_tol)
                        && close(&self.step(from, to, &zero, &e, false), &r[k], r_tol)
                })
        })
    }
}

/// Which operators each step uses, precomputed once per schedule.
#[derive(Debug, Clone)]
pub struct StepPlan {
    /// `pair[j]`: the level pair of the step from point j to j + 1 (`from * levels + to`).
    pub pair: Vec<u16>,
    /// `to[j]`: the level at point j + 1.
    pub to: Vec<u16>,
    /// Maximal runs of steps with the same level pair: their operators stay in registers.
    segments: Vec<Segment>,
}

/// Steps `start..end` all use level pair `pair` (destination level `to`).
#[derive(Debug, Clone, Copy)]
struct Segment {
    start: usize,
    end: usize,
    pair: u16,
    to: u16,
}

impl StepPlan {
    /// The plan of `schedule` for systems with `levels` stiffness levels.
    pub fn new(schedule: &Schedule, levels: usize) -> Self {
        let pair: Vec<u16> =
            (0..schedule.steps).map(|j| (schedule.level(j) * levels + schedule.level(j + 1)) as u16).collect();
        let to: Vec<u16> = (0..schedule.steps).map(|j| schedule.level(j + 1) as u16).collect();
        let mut segments: Vec<Segment> = Vec::new();
        for j in 0..schedule.steps {
            match segments.last_mut() {
                Some(seg) if seg.pair == pair[j] => seg.end = j + 1,
                _ => segments.push(Segment { start: j, end: j + 1, pair: pair[j], to: to[j] }),
            }
        }
        StepPlan { pair, to, segments }
    }

    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.pair.len()
    }
}

/// Systems integrated side by side: lane l of every array belongs to system l of the group.
const LANES: usize = 8;
type Lanes = [f64; LANES];

/// A cache-line-aligned value: every 64-byte vector load of the kernel then touches one cache line, not two
/// (an 8-byte-aligned `[f64; 8]` straddles lines almost always, which halves load throughput and more).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Aligned<T>(T);

impl<T> std::ops::Deref for Aligned<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T> std::ops::DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.0
    }
}

/// Steps per time tile: every group of a batch crosses one tile before the next, so the tile's per-lane power
/// sums (16 points x 4 powers x N x 8 lanes) stay in cache instead of streaming megabytes per system.
const TILE_STEPS: usize = 16;

/// One coordinate-indexed vector of a group: entry i, lane l.
type Coords<const N: usize> = Aligned<[Lanes; N]>;

/// The dense operators of a group, lane-interleaved.
struct Dense<const N: usize> {
    transition: Vec<Aligned<[[Lanes; N]; N]>>,
    velocity_gain: Vec<Aligned<[[Lanes; N]; N]>>,
    forcing: Vec<Coords<N>>,
}

/// The split operators of a group ([`Fused`]'s fields), lane-interleaved.
struct SplitLanes<const N: usize> {
    position_diag: Coords<N>,
    position_pair: Coords<N>,
    velocity_diag: Coords<N>,
    velocity_pair: Coords<N>,
    line: Coords<N>,
    velocity_dot: Coords<N>,
    shift: Vec<Coords<N>>,
    mesh: Vec<Coords<N>>,
    position_dot: Vec<Coords<N>>,
    offset: Vec<Aligned<Lanes>>,
    correction: Vec<Coords<N>>,
}

enum Ops<const N: usize> {
    Dense(Dense<N>),
    Split(SplitLanes<N>),
}

/// The running state of a group.
struct State<const N: usize> {
    weight: Aligned<Lanes>,
    u: Coords<N>,
    v: Coords<N>,
    peak: Coords<N>,
}

/// Up to [`LANES`] systems in structure-of-arrays form: a step for all of them is vertical fused
/// multiply-adds with no shuffles, which is what makes the batch fast.
struct Group<const N: usize> {
    ops: Ops<N>,
    state: State<N>,
    /// How many lanes hold real systems (the rest repeat lane 0 with weight 0).
    used: usize,
}

impl<const N: usize> Group<N> {
    fn new(steppers: &[Stepper<N>], weights: &[f64], split: bool) -> Self {
        let lane = |l: usize| if l < steppers.len() { l } else { 0 };
        let matrices = |pick: &dyn Fn(&Stepper<N>) -> &Vec<[[f64; N]; N]>| -> Vec<Aligned<[[Lanes; N]; N]>> {
            (0..pick(&steppers[0]).len())
                .map(|m| {
                    let mut out = [[[0.0; LANES]; N]; N];
                    for (k, col) in out.iter_mut().enumerate() {
                        for (i, x) in col.iter_mut().enumerate() {
                            for (l, y) in x.iter_mut().enumerate() {
                                *y = pick(&steppers[lane(l)])[m][k][i];
                            }
                        }
                    }
                    Aligned(out)
                })
                .collect()
        };
        let vectors = |pick: &dyn Fn(&Stepper<N>) -> [f64; N]| -> Coords<N> {
            let mut out = [[0.0; LANES]; N];
            for (i, x) in out.iter_mut().enumerate() {
                for (l, y) in x.iter_mut().enumerate() {
                    *y = pick(&steppers[lane(l)])[i];
                }
            }
            Aligned(out)
        };
        let ops = if split {
            fn sp<const N: usize>(s: &Stepper<N>) -> &Fused<N> {
                s.split.as_ref().expect("every stepper of a split batch has one")
            }
            let lists = |pick: &dyn Fn(&Fused<N>) -> &Vec<[f64; N]>| -> Vec<Coords<N>> {
                (0..pick(sp(&steppers[0])).len()).map(|m| vectors(&|s| pick(sp(s))[m])).collect()
            };
            let offset = (0..sp(&steppers[0]).offset.len())
                .map(|m| Aligned(std::array::from_fn(|l| sp(&steppers[lane(l)]).offset[m])))
                .collect();
            Ops::Split(SplitLanes {
                position_diag: vectors(&|s| sp(s).position_diag),
                position_pair: vectors(&|s| sp(s).position_pair),
                velocity_diag: vectors(&|s| sp(s).velocity_diag),
                velocity_pair: vectors(&|s| sp(s).velocity_pair),
                line: vectors(&|s| sp(s).line),
                velocity_dot: vectors(&|s| sp(s).velocity_dot),
                shift: lists(&|s| &s.shift),
                mesh: lists(&|s| &s.mesh),
                position_dot: lists(&|s| &s.position_dot),
                offset,
                correction: lists(&|s| &s.correction),
            })
        } else {
            Ops::Dense(Dense {
                transition: matrices(&|s| &s.transition),
                velocity_gain: matrices(&|s| &s.velocity_gain),
                forcing: (0..steppers[0].forcing.len()).map(|m| vectors(&|s| s.forcing[m])).collect(),
            })
        };
        let mut weight = [0.0; LANES];
        weight[..weights.len()].copy_from_slice(weights);
        Group {
            ops,
            state: State {
                weight: Aligned(weight),
                u: vectors(&|s| s.initial_displacement),
                v: vectors(&|s| s.initial_velocity),
                peak: Aligned([[0.0; LANES]; N]),
            },
            used: steppers.len(),
        }
    }
}

/// Which form of the step a batch uses.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Form {
    /// The split form when every system of the batch has one, the dense form otherwise.
    Best,
    /// Always the dense form (tests).
    #[cfg_attr(not(test), allow(dead_code))]
    Dense,
}

/// Integrates every system of a batch over the whole schedule, adding `w_s (q_s - reference)^k` into `sums`
/// (layout of [`crate::uq::statistics::PowerSums`]), and returns each system's outcome.
///
/// Systems are packed [`LANES`] to a group; each lane accumulates on its own within a time tile and the lanes
/// are added in lane order at the tile's end. The sums thus depend only on the batch (its systems and their
/// order), never on threads; and since every multiply-add is an explicit fused one, not on the instruction set.
/// A system that diverges has added a partial, meaningless contribution: the caller fails the whole run.
pub fn accumulate_batch<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: &mut [f64],
) -> Vec<Result<(), DynamicsError>> {
    accumulate_batch_with(steppers, weights, plan, reference, sums, true, Form::Best)
}

/// [`accumulate_batch`], with the vector path allowed or not and the form chosen (tests compare them).
fn accumulate_batch_with<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: &mut [f64],
    simd: bool,
    form: Form,
) -> Vec<Result<(), DynamicsError>> {
    let steps = plan.steps();
    let points = steps + 1;
    assert!(reference.len() == points * N && sums.len() == points * 4 * N, "buffers do not fit the schedule");
    assert_eq!(steppers.len(), weights.len());
    if steppers.is_empty() {
        return Vec::new();
    }
    let half_a2 = steppers[0].half_a2;
    // One form for the whole batch: the sums of a batch must not depend on which other systems it holds.
    let split = form == Form::Best && steppers.iter().all(|s| s.split.is_some());
    let (reference, _) = reference.as_chunks::<N>();
    let (rows, _) = sums.as_chunks_mut::<N>();
    let mut groups: Vec<Group<N>> =
        steppers.chunks(LANES).zip(weights.chunks(LANES)).map(|(s, w)| Group::new(s, w, split)).collect();
    for (s, &w) in steppers.iter().zip(weights) {
        let block: &mut [[f64; N]] = &mut rows[..4];
        for i in 0..N {
            let d = s.initial_displacement[i] - reference[0][i];
            block[0][i] += w * d;
            block[1][i] += w * d * d;
            block[2][i] += w * d * d * d;
            block[3][i] += w * d * d * d * d;
        }
    }
    let mut lane_sums = vec![Aligned([[[0.0; LANES]; N]; 4]); TILE_STEPS];
    let mut tile_start = 0;
    while tile_start < steps {
        let tile_end = (tile_start + TILE_STEPS).min(steps);
        let first = plan.segments.partition_point(|seg| seg.end <= tile_start);
        let segments = &plan.segments[first..];
        for block in lane_sums.iter_mut() {
            **block = [[[0.0; LANES]; N]; 4];
        }
        for group in groups.iter_mut() {
            match (group as &mut dyn std::any::Any).downcast_mut::<Group<8>>() {
                // The gear's size gets the hot loop compiled per instruction set; other sizes the portable build.
                Some(eight) => {
                    let (ref8, _) = reference.as_flattened().as_chunks::<8>();
                    let lanes8 = (&mut lane_sums as &mut dyn std::any::Any)
                        .downcast_mut::<Vec<Aligned<[[Lanes; 8]; 4]>>>()
                        .expect("same N");
                    tile_eight(eight, segments, tile_start, tile_end, ref8, half_a2, lanes8, simd)
                }
                None => tile(group, segments, tile_start, tile_end, reference, half_a2, &mut lane_sums),
            }
        }
        for (offset, block) in lane_sums[..tile_end - tile_start].iter().enumerate() {
            let point = tile_start + 1 + offset;
            for (power, row) in block.iter().enumerate() {
                let target = &mut rows[4 * point + power];
                for i in 0..N {
                    target[i] += row[i].iter().sum::<f64>();
                }
            }
        }
        tile_start = tile_end;
    }
    let mut outcomes = Vec::with_capacity(steppers.len());
    for (g, group) in groups.iter().enumerate() {
        let state = &group.state;
        for l in 0..group.used {
            let bound = steppers[g * LANES + l].bound;
            let mut worst = (0..N).map(|i| state.peak[i][l]).fold(0.0_f64, f64::max);
            // The running peak skips NaN, so a NaN that appeared along the way is caught through the final state.
            if (0..N).any(|i| !state.u[i][l].is_finite() || !state.v[i][l].is_finite()) {
                worst = f64::NAN;
            }
            outcomes.push(if worst.is_finite() && worst <= bound {
                Ok(())
            } else {
                Err(DynamicsError::Diverged { step: steps, magnitude: worst, bound })
            });
        }
    }
    outcomes
}

#[allow(clippy::too_many_arguments)]
fn tile_eight(
    g: &mut Group<8>,
    segments: &[Segment],
    start: usize,
    end: usize,
    reference: &[[f64; 8]],
    half_a2: f64,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    simd: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if simd && std::arch::is_x86_feature_detected!("avx512f") {
            let Group { ops, state, .. } = g;
            match ops {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                Ops::Dense(d) => unsafe {
                    avx512::dense(d, state, segments, start, end, reference, half_a2, lane_sums)
                },
                // SAFETY: as above.
                Ops::Split(s) => unsafe {
                    avx512::split(s, state, segments, start, end, reference, half_a2, lane_sums)
                },
            }
            return;
        }
    }
    tile(g, segments, start, end, reference, half_a2, lane_sums)
}

/// The N = 8 tiles in AVX-512, one system per lane: the portable tiles' exact sequence of operations (fused
/// multiply-adds where they have `mul_add`, plain ones elsewhere), so both give the same bits.
///
/// Written with intrinsics because LLVM leaves the portable loop scalar (it does not see through the
/// lane-of-array layout), and no stable portable-SIMD API exists yet.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Aligned, Dense, Lanes, Segment, SplitLanes, State};
    use std::arch::x86_64::*;

    // Macros, not closures: a closure is a separate function without the kernels' target features, and the
    // call it would cost per load undoes the vectorisation.
    macro_rules! load {
        ($x:expr) => {
            _mm512_loadu_pd(($x).as_ptr())
        };
    }
    macro_rules! store {
        ($x:expr, $v:expr) => {
            _mm512_storeu_pd(($x).as_mut_ptr(), $v)
        };
    }

    /// Adds step `j`'s weighted powers of `u - reference` into its block of the tile (the portable
    /// `add_powers`).
    #[inline(always)]
    unsafe fn add_powers(u: &[__m512d; 8], w: __m512d, rf: &[f64; 8], block: &mut Aligned<[[Lanes; 8]; 4]>) {
        let [s1, s2, s3, s4] = &mut block.0;
        for i in 0..8 {
            let d = _mm512_sub_pd(u[i], _mm512_set1_pd(rf[i]));
            let wd = _mm512_mul_pd(w, d);
            let wd2 = _mm512_mul_pd(wd, d);
            let (o1, o2, o3, o4) = (load!(&s1[i]), load!(&s2[i]), load!(&s3[i]), load!(&s4[i]));
            store!(&mut s1[i], _mm512_add_pd(o1, wd));
            store!(&mut s2[i], _mm512_add_pd(o2, wd2));
            store!(&mut s3[i], _mm512_fmadd_pd(wd2, d, o3));
            store!(&mut s4[i], _mm512_fmadd_pd(_mm512_mul_pd(wd2, d), d, o4));
        }
    }

    /// Writes the state back, with `|u|` at the tile's end folded into the peak: max_pd keeps the old peak
    /// where |u| is NaN, like the portable path.
    #[inline(always)]
    unsafe fn finish(state: &mut State<8>, u: &[__m512d; 8], v: &[__m512d; 8]) {
        for i in 0..8 {
            store!(&mut state.u[i], u[i]);
            store!(&mut state.v[i], v[i]);
            let peak = _mm512_max_pd(_mm512_abs_pd(u[i]), load!(&state.peak[i]));
            store!(&mut state.peak[i], peak);
        }
    }

    /// The dense step (the portable `dense_tile`).
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn dense(
        ops: &Dense<8>,
        state: &mut State<8>,
        segments: &[Segment],
        start: usize,
        end: usize,
        reference: &[[f64; 8]],
        half_a2: f64,
        lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    ) {
        let mut u = [_mm512_setzero_pd(); 8];
        let mut v = [_mm512_setzero_pd(); 8];
        for i in 0..8 {
            u[i] = load!(&state.u[i]);
            v[i] = load!(&state.v[i]);
        }
        let w = load!(&state.weight);
        let h2 = _mm512_set1_pd(half_a2);
        for seg in segments {
            if seg.start >= end {
                break;
            }
            let (a, b) = (seg.start.max(start), seg.end.min(end));
            let p = &ops.transition[seg.pair as usize];
            let r = &ops.velocity_gain[seg.to as usize];
            let h = &ops.forcing[seg.pair as usize];
            for j in a..b {
                // Opaque per step: see `split`.
                let (p, r, h) = std::hint::black_box((p, r, h));
                let mut next = [_mm512_setzero_pd(); 8];
                let mut from_velocity = [_mm512_setzero_pd(); 8];
                for i in 0..8 {
                    next[i] = load!(&h[i]);
                    from_velocity[i] = _mm512_mul_pd(load!(&r[0][i]), v[0]);
                }
                for k in 0..8 {
                    for i in 0..8 {
                        next[i] = _mm512_fmadd_pd(load!(&p[k][i]), u[k], next[i]);
                        if k > 0 {
                            from_velocity[i] = _mm512_fmadd_pd(load!(&r[k][i]), v[k], from_velocity[i]);
                        }
                    }
                }
                for i in 0..8 {
                    next[i] = _mm512_add_pd(next[i], from_velocity[i]);
                }
                for i in 0..8 {
                    v[i] = _mm512_sub_pd(_mm512_mul_pd(h2, _mm512_sub_pd(next[i], u[i])), v[i]);
                }
                u = next;
                add_powers(&u, w, &reference[j + 1], &mut lane_sums[j - start]);
            }
        }
        finish(state, &u, &v);
    }

    /// `L . x` as the portable `dot`: four partial products, added in a tree.
    #[inline(always)]
    unsafe fn dot(line: &Aligned<[Lanes; 8]>, x: &[__m512d; 8]) -> __m512d {
        let mut part = [_mm512_setzero_pd(); 4];
        for m in 0..4 {
            part[m] =
                _mm512_fmadd_pd(load!(&line[2 * m + 1]), x[2 * m + 1], _mm512_mul_pd(load!(&line[2 * m]), x[2 * m]));
        }
        _mm512_add_pd(_mm512_add_pd(part[0], part[1]), _mm512_add_pd(part[2], part[3]))
    }

    /// The split step (the portable `split_tile`).
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn split(
        ops: &SplitLanes<8>,
        state: &mut State<8>,
        segments: &[Segment],
        start: usize,
        end: usize,
        reference: &[[f64; 8]],
        half_a2: f64,
        lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    ) {
        let mut u = [_mm512_setzero_pd(); 8];
        let mut v = [_mm512_setzero_pd(); 8];
        for i in 0..8 {
            u[i] = load!(&state.u[i]);
            v[i] = load!(&state.v[i]);
        }
        let w = load!(&state.weight);
        let h2 = _mm512_set1_pd(half_a2);
        for seg in segments {
            if seg.start >= end {
                break;
            }
            let (a, b) = (seg.start.max(start), seg.end.min(end));
            let pair = seg.pair as usize;
            let (shift, mesh, position_dot) = (&ops.shift[pair], &ops.mesh[pair], &ops.position_dot[pair]);
            let (offset, correction) = (&ops.offset[pair], &ops.correction[seg.to as usize]);
            for j in a..b {
                // Opaque per step, so LLVM cannot hoist the ~70 invariant operator loads out of the loop: it
                // would spill them to the stack and the state with them (a store-load round trip on the
                // critical path every step). Loading them from `ops` where they are used costs the same.
                let ops = std::hint::black_box(ops);
                let (shift, mesh, position_dot) = std::hint::black_box((shift, mesh, position_dot));
                let (offset, correction) = std::hint::black_box((offset, correction));
                let s = dot(&ops.line, &u);
                let mut part = [_mm512_setzero_pd(); 4];
                for (m, x) in part.iter_mut().enumerate() {
                    let (a, b) = (2 * m, 2 * m + 1);
                    *x = _mm512_mul_pd(load!(&position_dot[a]), u[a]);
                    *x = _mm512_fmadd_pd(load!(&position_dot[b]), u[b], *x);
                    *x = _mm512_fmadd_pd(load!(&ops.velocity_dot[a]), v[a], *x);
                    *x = _mm512_fmadd_pd(load!(&ops.velocity_dot[b]), v[b], *x);
                }
                let t = _mm512_add_pd(_mm512_add_pd(part[0], part[1]), _mm512_add_pd(part[2], part[3]));
                let t = _mm512_add_pd(t, load!(offset));
                // Rows read the partner's old state: the state is updated once every increment is known.
                let mut increment = [_mm512_setzero_pd(); 8];
                for i in 0..8 {
                    let mut du = _mm512_fmadd_pd(load!(&ops.position_diag[i]), u[i], load!(&shift[i]));
                    du = _mm512_fmadd_pd(load!(&ops.position_pair[i]), u[i ^ 1], du);
                    du = _mm512_fmadd_pd(load!(&ops.velocity_diag[i]), v[i], du);
                    du = _mm512_fmadd_pd(load!(&ops.velocity_pair[i]), v[i ^ 1], du);
                    du = _mm512_fmadd_pd(load!(&mesh[i]), s, du);
                    increment[i] = _mm512_fnmadd_pd(load!(&correction[i]), t, du);
                }
                for i in 0..8 {
                    v[i] = _mm512_fmsub_pd(h2, increment[i], v[i]);
                    u[i] = _mm512_add_pd(u[i], increment[i]);
                }
                add_powers(&u, w, &reference[j + 1], &mut lane_sums[j - start]);
            }
        }
        finish(state, &u, &v);
    }
}

/// Steps `start..end` of one group, segment by segment; `lane_sums[0]` is point `start + 1`.
#[inline(always)]
fn tile<const N: usize>(
    g: &mut Group<N>,
    segments: &[Segment],
    start: usize,
    end: usize,
    reference: &[[f64; N]],
    half_a2: f64,
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
) {
    let Group { ops, state, .. } = g;
    let (mut u, mut v) = (state.u.0, state.v.0);
    let w = state.weight.0;
    for seg in segments {
        if seg.start >= end {
            break;
        }
        let (a, b) = (seg.start.max(start), seg.end.min(end));
        let refs = &reference[a + 1..b + 1];
        let acc = &mut lane_sums[a - start..b - start];
        for (rf, block) in refs.iter().zip(acc.iter_mut()) {
            match ops {
                Ops::Dense(d) => dense_step(d, seg, &mut u, &mut v, half_a2),
                Ops::Split(s) => split_step(s, seg, &mut u, &mut v, half_a2),
            }
            add_powers(&u, &w, rf, block);
        }
    }
    // Divergence is judged on |u| at tile ends: exponential growth cannot pass the bound and fall back within
    // a tile, and checking every step would cost a register file the step loop needs.
    for (peak, row) in state.peak.iter_mut().zip(&u) {
        for (p, x) in peak.iter_mut().zip(row) {
            let a = x.abs();
            *p = if a > *p { a } else { *p };
        }
    }
    (state.u.0, state.v.0) = (u, v);
}

/// Adds one point's weighted powers of `u - reference` into its block of the tile.
#[inline(always)]
fn add_powers<const N: usize>(u: &[Lanes; N], w: &Lanes, rf: &[f64; N], block: &mut Aligned<[[Lanes; N]; 4]>) {
    let [s1, s2, s3, s4] = &mut block.0;
    for i in 0..N {
        for l in 0..LANES {
            let d = u[i][l] - rf[i];
            let wd = w[l] * d;
            let wd2 = wd * d;
            s1[i][l] += wd;
            s2[i][l] += wd2;
            s3[i][l] = wd2.mul_add(d, s3[i][l]);
            s4[i][l] = (wd2 * d).mul_add(d, s4[i][l]);
        }
    }
}

/// One dense step of a group: `u' = P u + R v + f`, the position and velocity terms in separate chains.
#[inline(always)]
fn dense_step<const N: usize>(d: &Dense<N>, seg: &Segment, u: &mut [Lanes; N], v: &mut [Lanes; N], half_a2: f64) {
    let p = &d.transition[seg.pair as usize];
    let r = &d.velocity_gain[seg.to as usize];
    let mut next = d.forcing[seg.pair as usize].0;
    let mut from_velocity = [[0.0; LANES]; N];
    for i in 0..N {
        for l in 0..LANES {
            from_velocity[i][l] = r[0][i][l] * v[0][l];
        }
    }
    for k in 0..N {
        for i in 0..N {
            for l in 0..LANES {
                next[i][l] = p[k][i][l].mul_add(u[k][l], next[i][l]);
                if k > 0 {
                    from_velocity[i][l] = r[k][i][l].mul_add(v[k][l], from_velocity[i][l]);
                }
            }
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            next[i][l] += from_velocity[i][l];
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            v[i][l] = half_a2 * (next[i][l] - u[i][l]) - v[i][l];
        }
    }
    *u = next;
}

/// `L . x` per lane: the N/2 partial products `L_2m x_2m + L_2m+1 x_2m+1`, added in [`tree_sum`]'s order.
#[inline(always)]
fn dot<const N: usize>(line: &[Lanes; N], x: &[Lanes; N]) -> Lanes {
    std::array::from_fn(|l| {
        let mut parts = [0.0; N];
        for m in 0..N / 2 {
            parts[m] = line[2 * m + 1][l].mul_add(x[2 * m + 1][l], line[2 * m][l] * x[2 * m][l]);
        }
        tree_sum(&parts[..N / 2])
    })
}

/// One split step of a group (the module doc's formula; [`Split::step`] per lane).
#[inline(always)]
fn split_step<const N: usize>(s: &SplitLanes<N>, seg: &Segment, u: &mut [Lanes; N], v: &mut [Lanes; N], half_a2: f64) {
    let pair = seg.pair as usize;
    let (shift, mesh, position_dot) = (&s.shift[pair], &s.mesh[pair], &s.position_dot[pair]);
    let (offset, correction) = (&s.offset[pair], &s.correction[seg.to as usize]);
    let sum = dot(&s.line, u);
    let t: Lanes = std::array::from_fn(|l| {
        let mut parts = [0.0; N];
        for (m, part) in parts.iter_mut().enumerate().take(N / 2) {
            let (a, b) = (2 * m, 2 * m + 1);
            let x = position_dot[a][l] * u[a][l];
            let x = position_dot[b][l].mul_add(u[b][l], x);
            let x = s.velocity_dot[a][l].mul_add(v[a][l], x);
            *part = s.velocity_dot[b][l].mul_add(v[b][l], x);
        }
        tree_sum(&parts[..N / 2]) + offset[l]
    });
    let mut increment = [[0.0; LANES]; N];
    for i in 0..N {
        for l in 0..LANES {
            let du = s.position_diag[i][l].mul_add(u[i][l], shift[i][l]);
            let du = s.position_pair[i][l].mul_add(u[i ^ 1][l], du);
            let du = s.velocity_diag[i][l].mul_add(v[i][l], du);
            let du = s.velocity_pair[i][l].mul_add(v[i ^ 1][l], du);
            let du = mesh[i][l].mul_add(sum[l], du);
            increment[i][l] = (-correction[i][l]).mul_add(t[l], du);
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            v[i][l] = half_a2.mul_add(increment[i][l], -v[i][l]);
            u[i][l] += increment[i][l];
        }
    }
}

impl<const N: usize> Stepper<N> {
    /// Builds the step operators (the same ones the reference integrator uses).
    pub fn new(system: &LinearSystem, schedule: &Schedule) -> Result<Self, DynamicsError> {
        if system.dof() != N {
            return Err(DynamicsError::Shape(format!("a {N}-DOF stepper for a {}-DOF system", system.dof())));
        }
        let integrator = Integrator::new(system, schedule)?;
        let parts = integrator.parts();
        let columns = |m: &nalgebra::DMatrix<f64>| {
            let mut out = [[0.0; N]; N];
            for (k, col) in out.iter_mut().enumerate() {
                for (i, x) in col.iter_mut().enumerate() {
                    *x = m[(i, k)];
                }
            }
            out
        };
        let vector = |v: &nalgebra::DVector<f64>| {
            let mut out = [0.0; N];
            out.copy_from_slice(v.as_slice());
            out
        };
        let transition: Vec<[[f64; N]; N]> = parts.transition.iter().map(columns).collect();
        let velocity_gain: Vec<[[f64; N]; N]> = parts.velocity_gain.iter().map(columns).collect();
        let forcing: Vec<[f64; N]> = parts.forcing.iter().map(vector).collect();
        let split = Split::new(system, schedule.dt)
            .map(|s| s.fuse())
            .filter(|s| s.agrees_with(&transition, &velocity_gain, &forcing));
        Ok(Stepper {
            transition,
            velocity_gain,
            forcing,
            split,
            initial_displacement: vector(parts.initial_displacement),
            initial_velocity: vector(parts.initial_velocity),
            half_a2: parts.half_a2,
            bound: parts.bound,
        })
    }

    /// Integrates this one system and adds its power sums (see [`accumulate_batch`]).
    pub fn accumulate(
        &self,
        plan: &StepPlan,
        reference: &[f64],
        weight: f64,
        sums: &mut [f64],
    ) -> Result<(), DynamicsError> {
        accumulate_batch(std::slice::from_ref(self), &[weight], plan, reference, sums).pop().expect("one outcome")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{gear_system, schedule, Parameter, ParameterSet, TimeGrid};

    fn gear(s: f64) -> (LinearSystem, Schedule) {
        let mut p = ParameterSet::guerine2015();
        p.set(Parameter::WheelRadius, s);
        (gear_system(&p).unwrap(), schedule(&p, TimeGrid { mesh_periods: 5, steps_per_period: 100 }))
    }

    /// Runs one system through the batch kernel in the given form; the first and second power sums.
    fn batch_path(system: &LinearSystem, sched: &Schedule, form: Form) -> Vec<f64> {
        let plan = StepPlan::new(sched, 2);
        let stepper = Stepper::<8>::new(system, sched).unwrap();
        let zero = vec![0.0; sched.points() * 8];
        let mut sums = vec![0.0; sched.points() * 32];
        let out = accumulate_batch_with(std::slice::from_ref(&stepper), &[1.0], &plan, &zero, &mut sums, true, form);
        assert!(out.iter().all(Result::is_ok));
        sums
    }

    #[test]
    fn the_gear_has_the_split_form_and_a_dense_system_does_not() {
        let (system, sched) = gear(1.07);
        assert!(Stepper::<8>::new(&system, &sched).unwrap().split.is_some());
        // A coupling between the blocks that no single rank-one term explains: the dense form.
        let mut coupled = system.clone();
        for k in coupled.stiffness.iter_mut() {
            k[(0, 3)] += 1e5;
            k[(3, 0)] += 1e5;
            k[(1, 6)] += 2e4;
            k[(6, 1)] += 2e4;
        }
        assert!(Stepper::<8>::new(&coupled, &sched).unwrap().split.is_none());
    }

    #[test]
    fn dense_batch_stepper_matches_the_reference_integrator() {
        // The dense form applies the reference's own operators: agreement to round-off in the order of sums.
        let (system, sched) = gear(1.07);
        let path = crate::dynamics::integrate(&system, &sched).unwrap();
        let sums = batch_path(&system, &sched, Form::Dense);
        let scale = path.iter().map(|q| q.amax()).fold(0.0, f64::max);
        for (j, q) in path.iter().enumerate() {
            for i in 0..8 {
                let first_power = sums[j * 32 + i];
                assert!((first_power - q[i]).abs() <= 1e-12 * scale, "point {j} coord {i}");
                assert!((sums[j * 32 + 8 + i] - q[i] * q[i]).abs() <= 1e-12 * scale * scale);
            }
        }
    }

    #[test]
    fn split_batch_stepper_matches_textbook_newmark() {
        // The split form rounds differently from the reference's precomputed `P u` (and less: its increment
        // form never builds `a0 M u`), so it is held to the textbook effective-stiffness scheme of MODEL.md,
        // solved afresh every step, at the bound the dense form meets against the reference. Measured on this
        // case: split vs textbook 3.4e-13, reference vs textbook 1.7e-12 (1.3e-10 and 3.6e-10 over the
        // paper's 100 periods).
        let (system, sched) = gear(1.07);
        assert!(Stepper::<8>::new(&system, &sched).unwrap().split.is_some());
        let path = crate::dynamics::newmark::tests::textbook(&system, &sched);
        let sums = batch_path(&system, &sched, Form::Best);
        let scale = path.iter().map(|q| q.amax()).fold(0.0, f64::max);
        for (j, q) in path.iter().enumerate() {
            for i in 0..8 {
                let first_power = sums[j * 32 + i];
                assert!((first_power - q[i]).abs() <= 1e-12 * scale, "point {j} coord {i}");
                assert!((sums[j * 32 + 8 + i] - q[i] * q[i]).abs() <= 1e-12 * scale * scale);
            }
        }
    }

    #[test]
    fn vector_and_portable_paths_give_the_same_bits() {
        let systems: Vec<(LinearSystem, Schedule)> = (0..13).map(|k| gear(0.9 + 0.017 * k as f64)).collect();
        let sched = &systems[0].1;
        let plan = StepPlan::new(sched, 2);
        let steppers: Vec<Stepper<8>> = systems.iter().map(|(s, _)| Stepper::new(s, sched).unwrap()).collect();
        let weights: Vec<f64> = (0..13).map(|k| 1.0 + k as f64 / 7.0).collect();
        let reference: Vec<f64> = (0..sched.points() * 8).map(|e| 1e-7 * (e as f64).sin()).collect();
        let run = |simd: bool, form: Form| {
            let mut sums = vec![0.0; sched.points() * 32];
            let out = accumulate_batch_with(&steppers, &weights, &plan, &reference, &mut sums, simd, form);
            assert!(out.iter().all(Result::is_ok));
            sums.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        for form in [Form::Best, Form::Dense] {
            assert_eq!(run(true, form), run(false, form), "{form:?}");
        }
    }
}

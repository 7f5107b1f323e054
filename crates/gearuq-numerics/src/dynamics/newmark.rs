//! Newmark average acceleration for a system of any size.
//!
//! The effective-stiffness form `Khat_l = K_l + a0 M + a1 C` is factorised once per level. With the
//! equilibrium `M a_j = g_j - C v_j - K_j u_j` substituted into the effective load, one step reads
//! `u_{j+1} = Khat_{l'}^-1 (g_j + g_{j+1} + (a0 M + a1 C - K_l) u_j + a2 M v_j)` and
//! `v_{j+1} = (2/dt)(u_{j+1} - u_j) - v_j`: algebraically the textbook scheme, with the acceleration eliminated.
//! We precompute `P_{l,l'} = Khat_{l'}^-1 (a0 M + a1 C - K_l)`, `R_{l'} = a2 Khat_{l'}^-1 M` and the load
//! term, so a step costs two matrix-vector products and allocates nothing.
//!
//! The products are [`step_products`]: column by column, in fused multiply-adds, in the order of
//! `trajectory`'s fixed-size 8-DOF loop, so a run gives the same bits on every instruction set and the two
//! integrators agree bit for bit on the gear.

use multiversion::multiversion;
use nalgebra::{DMatrix, DVector};

use super::{DynamicsError, LinearSystem, NewmarkConstants, Schedule};

/// `next += P u + R v` for square column-major P and R: for each column k, `next_i = P_ik u_k + next_i`, then
/// `next_i = R_ik v_k + next_i`, each a fused multiply-add. Written out rather than nalgebra's `gemv` because
/// the fixed order of fused operations is what makes every instruction set give the same bits, and because the
/// baseline x86-64 build of `gemv` runs at SSE2 width without FMA: the coupled Galerkin system (72 unknowns at
/// pc-8) spends most of its run here. Compiled for AVX-512 and AVX2 as well; the portable build's `mul_add` is
/// the same operation, a call to `fma` where the target has no FMA instruction.
pub(crate) fn step_products(
    next: &mut DVector<f64>,
    p: &DMatrix<f64>,
    u: &DVector<f64>,
    r: &DMatrix<f64>,
    v: &DVector<f64>,
) {
    products(next.as_mut_slice(), p.as_slice(), u.as_slice(), r.as_slice(), v.as_slice());
}

///
/// Rows go in blocks held in registers across all the columns (nine vectors of eight for pc-8's 72 unknowns,
/// then four, two, one, then single rows): each entry still takes its columns in order, so the bits are those
/// of the column-by-column loop (`tests::blocked_products_give_the_column_loops_bits`), but the running sums no
/// longer go through memory at every column, a store and a load on each entry's chain of 144 fused
/// multiply-adds.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn products(next: &mut [f64], p: &[f64], u: &[f64], r: &[f64], v: &[f64]) {
    let n = next.len();
    let mut start = 0;
    while n - start >= 72 {
        rows_block::<9>(next, p, u, r, v, start);
        start += 72;
    }
    for vectors in [4, 2, 1] {
        while n - start >= 8 * vectors {
            match vectors {
                4 => rows_block::<4>(next, p, u, r, v, start),
                2 => rows_block::<2>(next, p, u, r, v, start),
                _ => rows_block::<1>(next, p, u, r, v, start),
            }
            start += 8 * vectors;
        }
    }
    for i in start..n {
        let mut x = next[i];
        for k in 0..n {
            x = p[k * n + i].mul_add(u[k], x);
            x = r[k * n + i].mul_add(v[k], x);
        }
        next[i] = x;
    }
}

/// Rows `start..start + 8 V` of [`products`], their running sums in `V` vectors of eight across all columns.
#[inline(always)]
fn rows_block<const V: usize>(next: &mut [f64], p: &[f64], u: &[f64], r: &[f64], v: &[f64], start: usize) {
    let n = next.len();
    let rows = start..start + 8 * V;
    let mut acc = [[0.0; 8]; V];
    for (b, x) in acc.iter_mut().enumerate() {
        x.copy_from_slice(&next[start + 8 * b..start + 8 * b + 8]);
    }
    for k in 0..n {
        let (uk, vk) = (u[k], v[k]);
        let (pk, rk) = (&p[k * n..][rows.clone()], &r[k * n..][rows.clone()]);
        for (b, x) in acc.iter_mut().enumerate() {
            for l in 0..8 {
                x[l] = pk[8 * b + l].mul_add(uk, x[l]);
                x[l] = rk[8 * b + l].mul_add(vk, x[l]);
            }
        }
    }
    for (b, x) in acc.iter().enumerate() {
        next[start + 8 * b..start + 8 * b + 8].copy_from_slice(x);
    }
}

/// Precomputed step operators for one system on one schedule.
pub struct Integrator {
    levels: usize,
    /// `transition[l * levels + l']`: P for a step from level l to level l'.
    transition: Vec<DMatrix<f64>>,
    /// `velocity_gain[l']`: R for a step into level l'.
    velocity_gain: Vec<DMatrix<f64>>,
    /// `forcing[l * levels + l']`: `Khat_{l'}^-1 (g_l + g_l')`.
    forcing: Vec<DVector<f64>>,
    initial_displacement: DVector<f64>,
    initial_velocity: DVector<f64>,
    half_a2: f64,
    bound: f64,
}

impl Integrator {
    /// Factorises the effective stiffness of every level and builds the step operators.
    pub fn new(system: &LinearSystem, schedule: &Schedule) -> Result<Self, DynamicsError> {
        system.check()?;
        let levels = schedule.check_levels(system)?;
        let c = NewmarkConstants::new(schedule.dt);
        let inertial = &system.mass * c.a0 + &system.damping * c.a1;
        let loads: Vec<DVector<f64>> = (0..levels).map(|l| system.dynamic_load(l)).collect();
        let mut transition = Vec::with_capacity(levels * levels);
        let mut forcing = Vec::with_capacity(levels * levels);
        let mut velocity_gain = Vec::with_capacity(levels);
        let mut lus = Vec::with_capacity(levels);
        for (l, k) in system.stiffness.iter().enumerate() {
            let lu = (&inertial + k).lu();
            if !lu.is_invertible() {
                return Err(DynamicsError::Singular { level: l });
            }
            velocity_gain.push(lu.solve(&(&system.mass * c.a2)).ok_or(DynamicsError::Singular { level: l })?);
            lus.push(lu);
        }
        for l in 0..levels {
            let back = &inertial - &system.stiffness[l];
            for (to, lu) in lus.iter().enumerate() {
                transition.push(lu.solve(&back).ok_or(DynamicsError::Singular { level: to })?);
                forcing.push(lu.solve(&(&loads[l] + &loads[to])).ok_or(DynamicsError::Singular { level: to })?);
            }
        }
        Ok(Integrator {
            levels,
            transition,
            velocity_gain,
            forcing,
            initial_displacement: system.initial_displacement.clone(),
            initial_velocity: system.initial_velocity.clone(),
            half_a2: 0.5 * c.a2,
            bound: schedule.divergence_bound(system),
        })
    }

    /// Runs the whole schedule; `observe(j, q_j)` sees the dynamic component at every grid point, `j = 0` first.
    /// `observe` returns false to stop early (cancellation).
    pub fn run(
        &self,
        schedule: &Schedule,
        mut observe: impl FnMut(usize, &DVector<f64>) -> bool,
    ) -> Result<(), DynamicsError> {
        let n = self.initial_displacement.len();
        let mut u = self.initial_displacement.clone();
        let mut v = self.initial_velocity.clone();
        let mut next = DVector::<f64>::zeros(n);
        if !observe(0, &u) {
            return Err(DynamicsError::Cancelled);
        }
        for j in 0..schedule.steps {
            let (from, to) = (schedule.level(j), schedule.level(j + 1));
            let pair = from * self.levels + to;
            next.copy_from(&self.forcing[pair]);
            step_products(&mut next, &self.transition[pair], &u, &self.velocity_gain[to], &v);
            // v_{j+1} = (2/dt)(u_{j+1} - u_j) - v_j, computed in place before u is overwritten.
            let mut magnitude = 0.0_f64;
            for i in 0..n {
                v[i] = self.half_a2 * (next[i] - u[i]) - v[i];
                magnitude = magnitude.max(next[i].abs());
            }
            std::mem::swap(&mut u, &mut next);
            if magnitude.is_nan() || magnitude > self.bound {
                return Err(DynamicsError::Diverged { step: j + 1, magnitude, bound: self.bound });
            }
            if !observe(j + 1, &u) {
                return Err(DynamicsError::Cancelled);
            }
        }
        Ok(())
    }
}

/// The precomputed operators, for the batch stepper.
pub(crate) struct Parts<'a> {
    pub transition: &'a [DMatrix<f64>],
    pub velocity_gain: &'a [DMatrix<f64>],
    pub forcing: &'a [DVector<f64>],
    pub initial_displacement: &'a DVector<f64>,
    pub initial_velocity: &'a DVector<f64>,
    pub half_a2: f64,
    pub bound: f64,
}

impl Integrator {
    pub(crate) fn parts(&self) -> Parts<'_> {
        Parts {
            transition: &self.transition,
            velocity_gain: &self.velocity_gain,
            forcing: &self.forcing,
            initial_displacement: &self.initial_displacement,
            initial_velocity: &self.initial_velocity,
            half_a2: self.half_a2,
            bound: self.bound,
        }
    }
}

/// Integrates `system` over `schedule` and returns the dynamic component at every grid point (`points x dof`).
pub fn integrate(system: &LinearSystem, schedule: &Schedule) -> Result<Vec<DVector<f64>>, DynamicsError> {
    let integrator = Integrator::new(system, schedule)?;
    let mut out = Vec::with_capacity(schedule.points());
    integrator.run(schedule, |_, q| {
        out.push(q.clone());
        true
    })?;
    Ok(out)
}

#[cfg(test)]
pub(crate) mod tests {

    /// The blocked products against the column-by-column loop they replaced, bit for bit, for sizes that use
    /// every block (72: nine vectors; 40: four and one; 19: two and three single rows; 3: single rows only).
    #[test]
    fn blocked_products_give_the_column_loops_bits() {
        for n in [72, 40, 19, 3, 150] {
            let value = |seed: usize| ((seed * 7919 + 13) % 1009) as f64 / 1009.0 - 0.5;
            let p: Vec<f64> = (0..n * n).map(|e| value(e) * 1e3).collect();
            let r: Vec<f64> = (0..n * n).map(|e| value(e + 5 * n * n) * 1e-4).collect();
            let u: Vec<f64> = (0..n).map(|k| value(k + 31)).collect();
            let v: Vec<f64> = (0..n).map(|k| value(k + 97) * 1e2).collect();
            let start: Vec<f64> = (0..n).map(|i| value(i + 311) * 1e-6).collect();
            let mut expected = start.clone();
            for k in 0..n {
                for i in 0..n {
                    expected[i] = p[k * n + i].mul_add(u[k], expected[i]);
                    expected[i] = r[k * n + i].mul_add(v[k], expected[i]);
                }
            }
            let mut next = start.clone();
            products(&mut next, &p, &u, &r, &v);
            let bits = |x: &[f64]| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&next), bits(&expected), "{n} unknowns");
            assert_ne!(next, start);
        }
    }
    use super::*;

    fn oscillator(omega: f64, zeta: f64) -> LinearSystem {
        let m = DMatrix::from_element(1, 1, 1.0);
        LinearSystem {
            damping: DMatrix::from_element(1, 1, 2.0 * zeta * omega),
            stiffness: vec![DMatrix::from_element(1, 1, omega * omega)],
            mass: m,
            load: DVector::zeros(1),
            reference: DVector::zeros(1),
            initial_displacement: DVector::from_element(1, 1.0),
            initial_velocity: DVector::zeros(1),
        }
    }

    /// The textbook effective-stiffness Newmark step, with the acceleration carried: the scheme docs/MODEL.md names.
    pub(crate) fn textbook(system: &LinearSystem, schedule: &Schedule) -> Vec<DVector<f64>> {
        let c = NewmarkConstants::new(schedule.dt);
        let dt = schedule.dt;
        let mut u = system.initial_displacement.clone();
        let mut v = system.initial_velocity.clone();
        let g0 = system.dynamic_load(schedule.level(0));
        let mut a = system
            .mass
            .clone()
            .lu()
            .solve(&(g0 - &system.damping * &v - &system.stiffness[schedule.level(0)] * &u))
            .unwrap();
        let mut out = vec![u.clone()];
        for j in 0..schedule.steps {
            let l = schedule.level(j + 1);
            let khat = &system.stiffness[l] + &system.mass * c.a0 + &system.damping * c.a1;
            let rhs = system.dynamic_load(l)
                + &system.mass * (&u * c.a0 + &v * c.a2 + &a)
                + &system.damping * (&u * c.a1 + &v);
            let un = khat.lu().solve(&rhs).unwrap();
            let an = (&un - &u) * c.a0 - &v * c.a2 - &a;
            let vn = &v + (&a + &an) * (0.5 * dt);
            u = un;
            v = vn;
            a = an;
            out.push(u.clone());
        }
        out
    }

    #[test]
    fn reduced_form_matches_textbook_newmark_with_switching_stiffness() {
        // Two coupled masses, two stiffness levels switching every 7 of 10 steps, non-zero static reference.
        let mass = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 1.0]);
        let k0 = DMatrix::from_row_slice(2, 2, &[300.0, -100.0, -100.0, 150.0]);
        let k1 = DMatrix::from_row_slice(2, 2, &[200.0, -50.0, -50.0, 120.0]);
        let system = LinearSystem {
            damping: &mass * 0.3 + &k0 * 1e-3,
            stiffness: vec![k0, k1],
            mass,
            load: DVector::from_column_slice(&[1.0, -0.5]),
            reference: DVector::from_column_slice(&[0.004, -0.002]),
            initial_displacement: DVector::zeros(2),
            initial_velocity: DVector::zeros(2),
        };
        let schedule = Schedule { dt: 0.01, steps: 500, pattern: vec![0, 0, 0, 0, 0, 0, 0, 1, 1, 1] };
        let fast = integrate(&system, &schedule).unwrap();
        let slow = textbook(&system, &schedule);
        let scale = slow.iter().map(|q| q.amax()).fold(0.0, f64::max);
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).amax() <= 1e-12 * scale, "{a} vs {b}");
        }
    }

    #[test]
    fn newmark_is_second_order_in_dt() {
        // Undamped oscillator x'' + w^2 x = 0, x(0) = 1: exact x = cos(w t).
        let omega = 2.0 * std::f64::consts::PI;
        let system = oscillator(omega, 0.0);
        // End at t = 1.9, where the phase error shows at first order (not at an extremum of cos).
        let error = |steps: usize| {
            let schedule = Schedule::constant(1.9 / steps as f64, steps);
            let q = integrate(&system, &schedule).unwrap();
            (q[steps][0] - (omega * 1.9).cos()).abs()
        };
        let (e1, e2, e3) = (error(200), error(400), error(800));
        let (r1, r2) = ((e1 / e2).log2(), (e2 / e3).log2());
        assert!((r1 - 2.0).abs() < 0.05 && (r2 - 2.0).abs() < 0.05, "rates {r1} {r2}");
    }

    #[test]
    fn newmark_conserves_energy_without_damping() {
        let omega = 3.0;
        let system = oscillator(omega, 0.0);
        let schedule = Schedule::constant(0.05, 20_000);
        let q = integrate(&system, &schedule).unwrap();
        // Average acceleration conserves the discrete energy exactly: v from the trapezoidal rule.
        let dt = schedule.dt;
        let mut v = 0.0;
        for j in 0..schedule.steps {
            v = 2.0 / dt * (q[j + 1][0] - q[j][0]) - v;
            let energy = 0.5 * v * v + 0.5 * omega * omega * q[j + 1][0] * q[j + 1][0];
            assert!((energy - 0.5 * omega * omega).abs() < 1e-9, "step {j}: {energy}");
        }
    }

    #[test]
    fn damped_oscillator_decays_as_closed_form() {
        let (omega, zeta) = (10.0, 0.05);
        let system = oscillator(omega, zeta);
        let steps = 20_000;
        let schedule = Schedule::constant(1e-4, steps);
        let q = integrate(&system, &schedule).unwrap();
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        for j in (0..=steps).step_by(1000) {
            let t = j as f64 * schedule.dt;
            let exact = (-zeta * omega * t).exp() * ((wd * t).cos() + zeta * omega / wd * (wd * t).sin());
            assert!((q[j][0] - exact).abs() < 1e-6, "t={t}: {} vs {exact}", q[j][0]);
        }
    }

    #[test]
    fn growth_past_the_bound_is_reported_as_divergence() {
        // Negative stiffness: exponential growth.
        let mut system = oscillator(1.0, 0.0);
        system.stiffness[0][(0, 0)] = -4.0;
        let schedule = Schedule::constant(0.01, 10_000);
        match integrate(&system, &schedule) {
            Err(DynamicsError::Diverged { step, .. }) => assert!(step < 10_000),
            other => panic!("expected divergence, got {other:?}"),
        }
    }
}

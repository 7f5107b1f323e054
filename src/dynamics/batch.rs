//! The Newmark step of [`super::newmark`] for many small systems, one after another, accumulating the
//! power sums of their trajectories as it goes (Monte Carlo and collocation never store a path).
//!
//! For a system of N degrees of freedom the step operators live in fixed-size arrays, so for the gear (N = 8)
//! a column of a matrix is one 512-bit vector and `P u + R v` is sixteen fused multiply-adds. The hot loop is
//! compiled for AVX-512 and AVX2 and the best one is chosen at run time (multiversion), so the binary runs on
//! any x86-64.

use multiversion::multiversion;

use super::{DynamicsError, Integrator, LinearSystem, Schedule};

/// Step operators of one N-DOF system, column-major fixed-size arrays.
#[derive(Clone)]
pub struct Stepper<const N: usize> {
    /// `transition[pair][k]`: column k of P for the level pair.
    transition: Vec<[[f64; N]; N]>,
    /// `velocity_gain[level][k]`: column k of R for the destination level.
    velocity_gain: Vec<[[f64; N]; N]>,
    /// `forcing[pair]`.
    forcing: Vec<[f64; N]>,
    initial_displacement: [f64; N],
    initial_velocity: [f64; N],
    half_a2: f64,
    bound: f64,
}

/// Which operators each step uses, precomputed once per schedule.
#[derive(Debug, Clone)]
pub struct StepPlan {
    /// `pair[j]`: the level pair of the step from point j to j + 1 (`from * levels + to`).
    pub pair: Vec<u16>,
    /// `to[j]`: the level at point j + 1.
    pub to: Vec<u16>,
}

impl StepPlan {
    /// The plan of `schedule` for systems with `levels` stiffness levels.
    pub fn new(schedule: &Schedule, levels: usize) -> Self {
        let pair = (0..schedule.steps).map(|j| (schedule.level(j) * levels + schedule.level(j + 1)) as u16).collect();
        let to = (0..schedule.steps).map(|j| schedule.level(j + 1) as u16).collect();
        StepPlan { pair, to }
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
        Ok(Stepper {
            transition: parts.transition.iter().map(columns).collect(),
            velocity_gain: parts.velocity_gain.iter().map(columns).collect(),
            forcing: parts.forcing.iter().map(vector).collect(),
            initial_displacement: vector(parts.initial_displacement),
            initial_velocity: vector(parts.initial_velocity),
            half_a2: parts.half_a2,
            bound: parts.bound,
        })
    }

    /// Integrates the whole schedule, adding `w (q - reference)^k`, k = 1..4, into `sums` (the layout of
    /// [`crate::uq::statistics::PowerSums`]: `sums[(j * 4 + k) * N + i]`). `reference` is `points * N`.
    ///
    /// On divergence the sums hold a partial, meaningless contribution: the caller fails the whole run.
    pub fn accumulate(
        &self,
        plan: &StepPlan,
        reference: &[f64],
        weight: f64,
        sums: &mut [f64],
    ) -> Result<(), DynamicsError> {
        let points = plan.pair.len() + 1;
        assert!(reference.len() == points * N && sums.len() == points * 4 * N, "buffers do not fit the schedule");
        // The gear's size gets the hot loop compiled per instruction set; other sizes the portable build.
        let peak = match (self as &dyn std::any::Any).downcast_ref::<Stepper<8>>() {
            Some(eight) => run_eight(eight, plan, reference, weight, sums),
            None => run(self, plan, reference, weight, sums),
        };
        if peak.is_finite() && peak <= self.bound {
            Ok(())
        } else {
            Err(DynamicsError::Diverged { step: points - 1, magnitude: peak, bound: self.bound })
        }
    }
}

#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn run_eight(s: &Stepper<8>, plan: &StepPlan, reference: &[f64], weight: f64, sums: &mut [f64]) -> f64 {
    run(s, plan, reference, weight, sums)
}

/// The step loop; returns the largest |q| seen (NaN or infinity if the run blew up).
#[inline(always)]
fn run<const N: usize>(s: &Stepper<N>, plan: &StepPlan, reference: &[f64], w: f64, sums: &mut [f64]) -> f64 {
    let mut u = s.initial_displacement;
    let mut v = s.initial_velocity;
    let mut peak = [0.0_f64; N];
    add_point::<N>(&mut sums[..4 * N], &u, &reference[..N], w);
    for (j, (&pair, &to)) in plan.pair.iter().zip(&plan.to).enumerate() {
        let p = &s.transition[pair as usize];
        let r = &s.velocity_gain[to as usize];
        let mut next = s.forcing[pair as usize];
        for k in 0..N {
            let (uk, vk) = (u[k], v[k]);
            for i in 0..N {
                next[i] = p[k][i].mul_add(uk, next[i]);
                next[i] = r[k][i].mul_add(vk, next[i]);
            }
        }
        for i in 0..N {
            v[i] = s.half_a2 * (next[i] - u[i]) - v[i];
            peak[i] = peak[i].max(next[i].abs());
        }
        u = next;
        let at = j + 1;
        add_point::<N>(&mut sums[at * 4 * N..(at + 1) * 4 * N], &u, &reference[at * N..(at + 1) * N], w);
    }
    // f64::max ignores NaN, so a NaN that appeared along the way is caught through the final state.
    let mut worst = peak.iter().fold(0.0_f64, |m, &x| m.max(x));
    if u.iter().chain(&v).any(|x| !x.is_finite()) {
        worst = f64::NAN;
    }
    worst
}

#[inline(always)]
fn add_point<const N: usize>(block: &mut [f64], x: &[f64; N], reference: &[f64], w: f64) {
    let (s1, rest) = block.split_at_mut(N);
    let (s2, rest) = rest.split_at_mut(N);
    let (s3, s4) = rest.split_at_mut(N);
    for i in 0..N {
        let d = x[i] - reference[i];
        let wd = w * d;
        let wd2 = wd * d;
        s1[i] += wd;
        s2[i] += wd2;
        s3[i] = wd2.mul_add(d, s3[i]);
        s4[i] = (wd2 * d).mul_add(d, s4[i]);
    }
}

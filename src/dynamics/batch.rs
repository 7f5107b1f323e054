//! The Newmark step of [`super::newmark`] for many small systems, one after another, accumulating the
//! power sums of their trajectories as it goes (Monte Carlo and collocation never store a path).
//!
//! For a system of N degrees of freedom the step operators live in fixed-size arrays, so for the gear (N = 8)
//! a column of a matrix is one 512-bit vector and `P u + R v` is sixteen fused multiply-adds. The hot loop is
//! compiled for AVX-512 when the processor has it (checked at run time), so the binary runs on any x86-64.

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

/// Up to [`LANES`] systems in structure-of-arrays form: `P u` for all of them is N^2 vertical fused
/// multiply-adds with no shuffles, which is what makes the batch fast.
struct Group<const N: usize> {
    transition: Vec<Aligned<[[Lanes; N]; N]>>,
    velocity_gain: Vec<Aligned<[[Lanes; N]; N]>>,
    forcing: Vec<Aligned<[Lanes; N]>>,
    weight: Aligned<Lanes>,
    u: Aligned<[Lanes; N]>,
    v: Aligned<[Lanes; N]>,
    peak: Aligned<[Lanes; N]>,
    /// How many lanes hold real systems (the rest repeat lane 0 with weight 0).
    used: usize,
}

impl<const N: usize> Group<N> {
    fn new(steppers: &[Stepper<N>], weights: &[f64]) -> Self {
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
        let vectors = |pick: &dyn Fn(&Stepper<N>) -> [f64; N]| -> Aligned<[Lanes; N]> {
            let mut out = [[0.0; LANES]; N];
            for (i, x) in out.iter_mut().enumerate() {
                for (l, y) in x.iter_mut().enumerate() {
                    *y = pick(&steppers[lane(l)])[i];
                }
            }
            Aligned(out)
        };
        let mut weight = [0.0; LANES];
        weight[..weights.len()].copy_from_slice(weights);
        Group {
            transition: matrices(&|s| &s.transition),
            velocity_gain: matrices(&|s| &s.velocity_gain),
            forcing: (0..steppers[0].forcing.len()).map(|m| vectors(&|s| s.forcing[m])).collect(),
            weight: Aligned(weight),
            u: vectors(&|s| s.initial_displacement),
            v: vectors(&|s| s.initial_velocity),
            peak: Aligned([[0.0; LANES]; N]),
            used: steppers.len(),
        }
    }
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
    accumulate_batch_with(steppers, weights, plan, reference, sums, true)
}

/// [`accumulate_batch`], with the vector path allowed or not (tests compare the two bit for bit).
fn accumulate_batch_with<const N: usize>(
    steppers: &[Stepper<N>],
    weights: &[f64],
    plan: &StepPlan,
    reference: &[f64],
    sums: &mut [f64],
    simd: bool,
) -> Vec<Result<(), DynamicsError>> {
    let steps = plan.steps();
    let points = steps + 1;
    assert!(reference.len() == points * N && sums.len() == points * 4 * N, "buffers do not fit the schedule");
    assert_eq!(steppers.len(), weights.len());
    if steppers.is_empty() {
        return Vec::new();
    }
    let half_a2 = steppers[0].half_a2;
    let (reference, _) = reference.as_chunks::<N>();
    let (rows, _) = sums.as_chunks_mut::<N>();
    let mut groups: Vec<Group<N>> =
        steppers.chunks(LANES).zip(weights.chunks(LANES)).map(|(s, w)| Group::new(s, w)).collect();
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
        for l in 0..group.used {
            let bound = steppers[g * LANES + l].bound;
            let mut worst = (0..N).map(|i| group.peak[i][l]).fold(0.0_f64, f64::max);
            // The running peak skips NaN, so a NaN that appeared along the way is caught through the final state.
            if (0..N).any(|i| !group.u[i][l].is_finite() || !group.v[i][l].is_finite()) {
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
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { avx512::tile(g, segments, start, end, reference, half_a2, lane_sums) };
            return;
        }
    }
    tile(g, segments, start, end, reference, half_a2, lane_sums)
}

/// The N = 8 tile in AVX-512, one system per lane: the portable `tile`'s exact sequence of operations
/// (fused multiply-adds where it has `mul_add`, plain ones elsewhere), so both give the same bits.
///
/// Written with intrinsics because LLVM leaves the portable loop scalar (it does not see through the
/// lane-of-array layout), and no stable portable-SIMD API exists yet.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Aligned, Group, Lanes, Segment};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tile(
        g: &mut Group<8>,
        segments: &[Segment],
        start: usize,
        end: usize,
        reference: &[[f64; 8]],
        half_a2: f64,
        lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    ) {
        // Macros, not closures: a closure is a separate function without this one's target features, and the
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
        let mut u = [_mm512_setzero_pd(); 8];
        let mut v = [_mm512_setzero_pd(); 8];
        for i in 0..8 {
            u[i] = load!(&g.u[i]);
            v[i] = load!(&g.v[i]);
        }
        let w = load!(&g.weight);
        let h2 = _mm512_set1_pd(half_a2);
        for seg in segments {
            if seg.start >= end {
                break;
            }
            let (a, b) = (seg.start.max(start), seg.end.min(end));
            let p = &g.transition[seg.pair as usize];
            let r = &g.velocity_gain[seg.to as usize];
            let h = &g.forcing[seg.pair as usize];
            for j in a..b {
                let rf = &reference[j + 1];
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
                let [s1, s2, s3, s4] = &mut lane_sums[j - start].0;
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
        }
        for i in 0..8 {
            store!(&mut g.u[i], u[i]);
            store!(&mut g.v[i], v[i]);
            // |u| at the tile's end: max_pd keeps the old peak where |u| is NaN, like the portable path.
            let peak = _mm512_max_pd(_mm512_abs_pd(u[i]), load!(&g.peak[i]));
            store!(&mut g.peak[i], peak);
        }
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
    let (mut u, mut v, mut peak) = (g.u.0, g.v.0, g.peak.0);
    let w = g.weight.0;
    for seg in segments {
        if seg.start >= end {
            break;
        }
        let (a, b) = (seg.start.max(start), seg.end.min(end));
        let p = &g.transition[seg.pair as usize];
        let r = &g.velocity_gain[seg.to as usize];
        let h = &g.forcing[seg.pair as usize];
        let refs = &reference[a + 1..b + 1];
        let acc = &mut lane_sums[a - start..b - start];
        for (rf, block) in refs.iter().zip(acc.iter_mut()) {
            let mut next = h.0;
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
            u = next;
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
    }
    // Divergence is judged on |u| at tile ends: exponential growth cannot pass the bound and fall back within
    // a tile, and checking every step would cost a register file the step loop needs.
    for i in 0..N {
        for l in 0..LANES {
            let a = u[i][l].abs();
            peak[i][l] = if a > peak[i][l] { a } else { peak[i][l] };
        }
    }
    (g.u.0, g.v.0, g.peak.0) = (u, v, peak);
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

    #[test]
    fn batch_stepper_matches_the_reference_integrator() {
        let (system, sched) = gear(1.07);
        let path = crate::dynamics::integrate(&system, &sched).unwrap();
        let plan = StepPlan::new(&sched, 2);
        let stepper = Stepper::<8>::new(&system, &sched).unwrap();
        let zero = vec![0.0; sched.points() * 8];
        let mut sums = vec![0.0; sched.points() * 32];
        stepper.accumulate(&plan, &zero, 1.0, &mut sums).unwrap();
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
        let run = |simd: bool| {
            let mut sums = vec![0.0; sched.points() * 32];
            let out = accumulate_batch_with(&steppers, &weights, &plan, &reference, &mut sums, simd);
            assert!(out.iter().all(Result::is_ok));
            sums.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(run(true), run(false));
    }
}

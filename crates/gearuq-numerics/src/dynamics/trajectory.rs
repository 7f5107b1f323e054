//! One deterministic system integrated with its whole path recorded: the step loop of the batch stepper for a
//! single system, unrolled into fixed-size arrays for the sizes that have one (8, 1 and 2 degrees of freedom)
//! and the reference integrator otherwise. The stability scan runs it for its long direct integrations, and
//! adaptive collocation at every node where the batch kernel has no size for the system (or asked to, to
//! compare the two paths).

use multiversion::multiversion;

use super::batch::StepPlan;
use super::{DynamicsError, Integrator, LinearSystem, Schedule};

/// Runs one deterministic system and writes the chosen outputs at every grid point into `out`
/// (`points * outputs`, point-major). Uses the same step operators as the batch stepper.
pub(crate) fn trajectory(
    system: &LinearSystem,
    schedule: &Schedule,
    plan: &StepPlan,
    outputs: &[usize],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    let integrator = Integrator::new(system, schedule)?;
    let peak = match system.dof() {
        8 => run_eight(&integrator, plan, outputs, out),
        1 => run_fixed::<1>(&integrator, plan, outputs, out),
        2 => run_fixed::<2>(&integrator, plan, outputs, out),
        _ => {
            let o = outputs.len();
            integrator.run(schedule, |j, q| {
                for (k, &i) in outputs.iter().enumerate() {
                    out[j * o + k] = q[i];
                }
                true
            })?;
            return Ok(());
        }
    };
    let bound = integrator.parts().bound;
    if peak.is_finite() && peak <= bound {
        Ok(())
    } else {
        Err(DynamicsError::Diverged { step: schedule.steps, magnitude: peak, bound })
    }
}

/// The 8-DOF step loop, compiled for AVX-512 and AVX2 as well as the portable baseline.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn run_eight(integrator: &Integrator, plan: &StepPlan, outputs: &[usize], out: &mut [f64]) -> f64 {
    run_fixed::<8>(integrator, plan, outputs, out)
}

/// The step loop in fixed-size arrays; returns the largest |q| (NaN if the run blew up).
#[inline(always)]
fn run_fixed<const N: usize>(integrator: &Integrator, plan: &StepPlan, outputs: &[usize], out: &mut [f64]) -> f64 {
    let parts = integrator.parts();
    let columns = |m: &nalgebra::DMatrix<f64>| {
        let mut c = [[0.0; N]; N];
        for (k, col) in c.iter_mut().enumerate() {
            for (i, x) in col.iter_mut().enumerate() {
                *x = m[(i, k)];
            }
        }
        c
    };
    let vector = |v: &nalgebra::DVector<f64>| {
        let mut c = [0.0; N];
        c.copy_from_slice(v.as_slice());
        c
    };
    let transition: Vec<[[f64; N]; N]> = parts.transition.iter().map(columns).collect();
    let gain: Vec<[[f64; N]; N]> = parts.velocity_gain.iter().map(columns).collect();
    let forcing: Vec<[f64; N]> = parts.forcing.iter().map(vector).collect();
    let mut u = vector(parts.initial_displacement);
    let mut v = vector(parts.initial_velocity);
    let o = outputs.len();
    for (k, &i) in outputs.iter().enumerate() {
        out[k] = u[i];
    }
    let mut peak = 0.0_f64;
    for (j, (&pair, &to)) in plan.pair.iter().zip(&plan.to).enumerate() {
        let p = &transition[pair as usize];
        let r = &gain[to as usize];
        let mut next = forcing[pair as usize];
        for k in 0..N {
            let (uk, vk) = (u[k], v[k]);
            for i in 0..N {
                next[i] = p[k][i].mul_add(uk, next[i]);
                next[i] = r[k][i].mul_add(vk, next[i]);
            }
        }
        for i in 0..N {
            v[i] = parts.half_a2 * (next[i] - u[i]) - v[i];
            peak = peak.max(next[i].abs());
        }
        u = next;
        let row = &mut out[(j + 1) * o..(j + 2) * o];
        for (k, &i) in outputs.iter().enumerate() {
            row[k] = u[i];
        }
    }
    if u.iter().chain(&v).any(|x| !x.is_finite()) {
        peak = f64::NAN;
    }
    peak
}

/// [`trajectory`] for a system with a backlash mesh: the reference backlash integrator, recorded.
pub(crate) fn backlash_trajectory(
    system: &super::BacklashSystem,
    schedule: &Schedule,
    outputs: &[usize],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    let o = outputs.len();
    super::BacklashIntegrator::new(system, schedule)?.run(schedule, |j, q, _| {
        for (k, &i) in outputs.iter().enumerate() {
            out[j * o + k] = q[i];
        }
        true
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::integrate;
    use crate::model::{gear_system, schedule, ParameterSet, TimeGrid};

    #[test]
    fn the_recorded_eight_dof_loop_and_the_reference_integrator_give_the_same_bits() {
        // Both make the step's products column by column in the same fused multiply-adds
        // (`newmark::step_products`), so the adaptive nodes and the nominal trajectory agree exactly.
        let p = ParameterSet::guerine2015();
        let system = gear_system(&p).unwrap();
        let grid = schedule(&p, TimeGrid { mesh_periods: 20, steps_per_period: 100 });
        let reference = integrate(&system, &grid).unwrap();
        let plan = StepPlan::new(&grid, system.stiffness.len());
        let outputs: Vec<usize> = (0..8).collect();
        let mut out = vec![0.0; grid.points() * 8];
        trajectory(&system, &grid, &plan, &outputs, &mut out).unwrap();
        for (j, q) in reference.iter().enumerate() {
            for i in 0..8 {
                assert_eq!(q[i].to_bits(), out[j * 8 + i].to_bits(), "step {j}, coordinate {i}");
            }
        }
        assert!(reference.last().unwrap().iter().any(|x| *x != 0.0));
    }
}

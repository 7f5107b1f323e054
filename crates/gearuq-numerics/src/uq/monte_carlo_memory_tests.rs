//! A Monte Carlo chunk in the memory other chunks left ([`super::ChunkMemory`]): the bits of a chunk run in
//! fresh memory, and the merge into kept moments that of `Moments::merge`.

use super::*;
use crate::uq::qoi::{Output, Quantity, Statistic, Wanted, Window};
use crate::uq::test_gear::{paper_gear, ALL_COORDINATES, RADIUS_AT_10_PERCENT};
use crate::uq::Unattended;

#[test]
fn a_chunk_run_in_memory_left_by_other_chunks_gives_the_bits_of_one_run_in_fresh_memory() {
    let (model, sched) = paper_gear(10);
    let problem =
        Problem { system: &model, inputs: &RADIUS_AT_10_PERCENT, schedule: &sched, outputs: &ALL_COORDINATES };
    let window = Window::default_for(10, 100);
    let rms = Quantity::Statistic { output: Output::Dte, statistic: Statistic::Rms };
    let request = Request {
        outputs: vec![Output::Dte, Output::MeshForce],
        quantities: vec![Wanted { qoi: Qoi { quantity: rms, window }, thresholds: Vec::new() }],
        contact_window: Some(window),
        ..Request::default()
    };
    let sampler = Sampler::new(&problem, &request, 11).unwrap();
    let bits = |c: &Chunk| {
        let m = &c.moments;
        let entries = m.mean.iter().chain(&m.m2).chain(&m.m3).chain(&m.m4);
        let values = c.values.iter().flatten();
        (m.weight, m.count, entries.chain(values).map(|x| x.to_bits()).collect::<Vec<_>>())
    };
    let fresh = run_chunk(&sampler, 0, 40, &Unattended).unwrap();
    assert_eq!(sampler.memory.held(), (2, 0), "the coordinates' and the derived outputs' sums came back");
    sampler.memory.give_moments(fresh.moments.clone());
    // Another chunk's sums and moments left in the buffers, then the first chunk again on top of them.
    let other = run_chunk(&sampler, 40, 80, &Unattended).unwrap();
    sampler.memory.give_moments(other.moments.clone());
    assert_ne!(bits(&other).2, bits(&fresh).2);
    let again = run_chunk(&sampler, 0, 40, &Unattended).unwrap();
    assert_eq!(sampler.memory.held(), (2, 0), "every buffer the second run took was a kept one");
    assert_eq!(bits(&again), bits(&fresh));
    assert_eq!(fresh.moments.mean.len(), sampler.entries());
    assert!(fresh.moments.m2.iter().any(|&m| m > 0.0));
}

#[test]
fn merging_into_kept_memory_is_the_moments_merge_bit_for_bit() {
    let memory = ChunkMemory::default();
    let sums = |shift: f64, runs: u32| {
        let mut p = PowerSums::new(3, 2);
        for r in 0..runs {
            for j in 0..3 {
                let x = [shift + f64::from(r) * 0.37 + j as f64, (f64::from(r) - shift).powi(2)];
                p.add_point(j, &x, &[0.5, -0.25], 1.0);
            }
            p.finish_trajectory(1.0);
        }
        Moments::from_power_sums(&p, &[0.5, -0.25, 0.5, -0.25, 0.5, -0.25])
    };
    let chunks = [sums(0.0, 0), sums(1.0, 5), sums(-2.0, 0), sums(3.5, 7), sums(0.25, 3)];
    let mut merged = Moments::empty(6);
    let mut kept = memory.moments(6);
    for c in &chunks {
        merged.merge(c);
        memory.merge_into(&mut kept, c.clone());
    }
    assert_eq!(kept, merged);
    assert_eq!(kept.count, 15);
    let reused = memory.moments(6);
    assert_eq!(reused, Moments::empty(6), "kept memory comes back empty");
}

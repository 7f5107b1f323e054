//! The memory a Monte Carlo chunk hands on to the next one: its power sums' buffers and its moments.
//!
//! A chunk of the paper case sums 10,001 points x 8 coordinates x 4 powers (2.6 MB) and turns them into moments of
//! the same size. Allocated afresh per chunk, every one of those pages was mapped and zeroed by the kernel on
//! first touch, and handed back by the allocator's trimming after the chunk: a fifth of a run's time went to
//! page faults (docs/PERFORMANCE.md). Kept here, a run maps them once per chunk in flight (a wave of
//! `2 x threads` chunks), so memory stays bounded by the threads, not by the sample count. Reuse never changes
//! a bit: each buffer is zeroed (by writing) before it is summed into.

use super::statistics::{Moments, PowerSums};
use std::sync::Mutex;

/// Buffers returned by finished chunks, for the chunks that start next (any thread).
#[derive(Default)]
pub(super) struct ChunkMemory {
    sums: Mutex<Vec<Vec<f64>>>,
    moments: Mutex<Vec<Moments>>,
}

impl ChunkMemory {
    /// Empty power sums of `points x coords`, in a returned buffer if there is one.
    pub(super) fn sums(&self, points: usize, coords: usize) -> PowerSums {
        match self.sums.lock().expect("no chunk panics holding the lock").pop() {
            Some(buffer) => PowerSums::reusing(buffer, points, coords),
            None => PowerSums::new(points, coords),
        }
    }

    /// Hands a chunk's power sums back.
    pub(super) fn give_sums(&self, sums: PowerSums) {
        self.sums.lock().expect("no chunk panics holding the lock").push(sums.sums);
    }

    /// Moments of `entries` entries, all zero, without weight: [`Moments::empty`], in returned memory if any.
    pub(super) fn moments(&self, entries: usize) -> Moments {
        match self.moments.lock().expect("no chunk panics holding the lock").pop() {
            Some(mut m) => {
                for v in [&mut m.mean, &mut m.m2, &mut m.m3, &mut m.m4] {
                    v.clear();
                    v.resize(entries, 0.0);
                }
                (m.weight, m.count) = (0.0, 0);
                m
            }
            None => Moments::empty(entries),
        }
    }

    /// Hands moments that are no longer needed back.
    pub(super) fn give_moments(&self, moments: Moments) {
        self.moments.lock().expect("no chunk panics holding the lock").push(moments);
    }

    /// Merges `next` into `total` as [`Moments::merge`] does, bit for bit, and keeps the memory left over: the
    /// first moments with weight become the total itself instead of being cloned into it.
    pub(super) fn merge_into(&self, total: &mut Moments, next: Moments) {
        if total.weight == 0.0 && next.weight != 0.0 {
            self.give_moments(std::mem::replace(total, next));
        } else {
            total.merge(&next);
            self.give_moments(next);
        }
    }
}

#[cfg(test)]
impl ChunkMemory {
    /// How many power-sum buffers and moments are held.
    pub(super) fn held(&self) -> (usize, usize) {
        (self.sums.lock().unwrap().len(), self.moments.lock().unwrap().len())
    }
}

//! Vectors of one solve kept for reuse: a split leaf's f32 moments and differences go to its children, a
//! pass's assessment buffers to the next pass's. Each is a point-sized vector (hundreds of kilobytes), which
//! fresh from the allocator costs a page fault and a page clearing per page, and when accumulated into first,
//! a second fault (the zero page read, then copied on write).

use std::sync::{Mutex, PoisonError};

/// Vectors handed back, taken again by whichever thread needs one next. What they hold is never read: every
/// vector taken is cleared and then written entry by entry ([`Spare::zeros`], [`Spare::filled`]), or taken by
/// a caller that overwrites every entry first ([`Spare::to_overwrite`]).
pub(super) struct Spare<T> {
    vectors: Mutex<Vec<Vec<T>>>,
}

impl<T: Copy + Default> Spare<T> {
    pub(super) fn new() -> Self {
        Spare { vectors: Mutex::new(Vec::new()) }
    }

    /// A vector handed back, or a new empty one.
    fn take(&self) -> Vec<T> {
        let mut v = self.vectors.lock().unwrap_or_else(PoisonError::into_inner).pop().unwrap_or_default();
        v.clear();
        v
    }

    /// `len` zeros (`T::default()`), written in place: even a fresh vector's pages are written, not read
    /// first (`vec![0.0; len]` would map the zero page and fault again on the first add).
    pub(super) fn zeros(&self, len: usize) -> Vec<T> {
        let mut v = self.take();
        v.resize(len, T::default());
        v
    }

    /// `len` entries for a caller that writes every one before reading any: a vector handed back of that length
    /// as it was left (no pass of zeros over it), else `len` zeros.
    pub(super) fn to_overwrite(&self, len: usize) -> Vec<T> {
        let mut v = self.vectors.lock().unwrap_or_else(PoisonError::into_inner).pop().unwrap_or_default();
        if v.len() != len {
            v.clear();
            v.resize(len, T::default());
        }
        v
    }

    /// The values of `values`, in order.
    pub(super) fn filled(&self, values: impl Iterator<Item = T>) -> Vec<T> {
        let mut v = self.take();
        v.extend(values);
        v
    }

    /// Keeps `v` for a later [`Spare::zeros`] or [`Spare::filled`]. The caller hands back no more than the
    /// solve takes again (a split leaf's four vectors serve its two children's eight), so the store stays
    /// bounded by one pass's vectors.
    pub(super) fn give(&self, v: Vec<T>) {
        if v.capacity() > 0 {
            self.vectors.lock().unwrap_or_else(PoisonError::into_inner).push(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vector_handed_back_is_reused_and_cleared() {
        let spare = Spare::<f32>::new();
        let v = spare.filled([1.0, 2.0, 3.0].into_iter());
        assert_eq!(v, [1.0, 2.0, 3.0]);
        let at = v.as_ptr();
        spare.give(v);
        let zeros = spare.zeros(3);
        assert_eq!(zeros.as_ptr(), at, "the vector handed back is taken again");
        assert_eq!(zeros, [0.0; 3]);
        // The store is empty again: the next vector is a new one.
        let fresh = spare.filled([4.0_f32].into_iter());
        assert_ne!(fresh.as_ptr(), at);
        assert_eq!(fresh, [4.0]);
        // A vector to overwrite: one of the length asked as it was left, another length zeroed to it.
        let at = fresh.as_ptr();
        spare.give(fresh);
        let same = spare.to_overwrite(1);
        assert_eq!((same.as_ptr(), &same[..]), (at, &[4.0][..]));
        spare.give(same);
        assert_eq!(spare.to_overwrite(3), [0.0; 3]);
        assert_eq!(spare.to_overwrite(2), [0.0; 2], "a new vector when none is left");
    }
}

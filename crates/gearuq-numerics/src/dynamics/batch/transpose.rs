//! A lane group's state turned into one row per lane: the kernels hold a group coordinate by coordinate (each
//! coordinate a vector over the lanes), while a caller that adds the lanes into sums one after another in lane
//! order (adaptive collocation) wants each lane's coordinates together. Pure moves: every build gives the
//! same values.

use super::LANES;

/// Writes the gear-sized state `lanes` (`lanes[i][l]`: coordinate i of lane l) as `rows` (`rows[l][i]`), the
/// first `rows.len()` lanes (at most [`LANES`]; a part-filled group's rows only): with AVX-512 shuffles where
/// the active instruction set is AVX-512, the plain loop otherwise.
pub fn lanes_to_rows(lanes: &[[f64; LANES]; 8], rows: &mut [[f64; 8]]) {
    #[cfg(target_arch = "x86_64")]
    if super::isa::active_isa() == super::isa::Isa::Avx512 && super::isa::avx512_detected() {
        // SAFETY: `avx512::transpose` needs nothing but AVX-512F, which has just been found on this CPU.
        unsafe { super::avx512::transpose(lanes, rows) };
        return;
    }
    portable(lanes, rows);
}

/// The plain transposition (every target; the reference the vector one is tested against).
pub(super) fn portable(lanes: &[[f64; LANES]; 8], rows: &mut [[f64; 8]]) {
    for (l, row) in rows.iter_mut().take(LANES).enumerate() {
        for (i, x) in row.iter_mut().enumerate() {
            *x = lanes[i][l];
        }
    }
}

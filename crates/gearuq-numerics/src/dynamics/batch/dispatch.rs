//! The dispatch of one group's time tile to its kernel: the vector kernel of the batch's instruction set where
//! the CPU has it (checked here, at run time, which is what makes the `unsafe` calls sound), the portable
//! loops otherwise; with or without the power sums (`SUMS`: a batch whose caller ignores them skips them).

use super::driver::Tile;
use super::isa::Kernel;
use super::lanes::{Aligned, Coords, Group, Lanes};
use super::portable;

/// One tile of one group in `kernel`: the gear's size gets the hot loop compiled per instruction set, other
/// sizes the portable build. With a non-empty `trace` each step's state also goes there. Without `SUMS` a linear
/// group adds no power sums (`lane_sums` may be empty); a backlash group's kernels add them unless `lane_sums` is
/// empty.
#[inline(always)]
pub(super) fn group_tile<const N: usize, const SUMS: bool>(
    group: &mut Group<N>,
    tile: Tile<'_, N>,
    lane_sums: &mut Vec<Aligned<[[Lanes; N]; 4]>>,
    trace: &mut Vec<Coords<N>>,
    kernel: Kernel,
) {
    match (group as &mut dyn std::any::Any).downcast_mut::<Group<8>>() {
        Some(eight) => {
            let (ref8, _) = tile.reference.as_flattened().as_chunks::<8>();
            let lanes8 =
                (lane_sums as &mut dyn std::any::Any).downcast_mut::<Vec<Aligned<[[Lanes; 8]; 4]>>>().expect("same N");
            let trace8 = (trace as &mut dyn std::any::Any).downcast_mut::<Vec<Coords<8>>>().expect("same N");
            let Tile { segments, start, end, half_a2, .. } = tile;
            let tile8 = Tile { segments, start, end, reference: ref8, half_a2 };
            tile_eight::<SUMS>(eight, tile8, lanes8, trace8, kernel)
        }
        None => portable_tile::<N, SUMS>(group, tile, lane_sums, trace, kernel),
    }
}

/// [`portable::tile`] for N = 8, in the vector kernel of `kernel` if this CPU has it.
fn tile_eight<const SUMS: bool>(
    g: &mut Group<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
    kernel: Kernel,
) {
    #[cfg(target_arch = "x86_64")]
    {
        use super::{avx2, avx2_contact, avx512, avx512_contact, lanes::Ops};
        // A backlash group: its own kernels, on the CPU checked here as for the linear ones below.
        if let (Kernel::Avx512 | Kernel::Avx2, Group { ops: Ops::Contact(s, c), state, .. }) = (kernel, &mut *g) {
            if kernel.supported() {
                match kernel {
                    // SAFETY: `avx512_contact::tile` needs nothing but AVX-512F, which `supported` has just found.
                    Kernel::Avx512 => unsafe { avx512_contact::tile(s, c, state, tile, lane_sums, trace) },
                    // SAFETY: `avx2_contact::tile` needs nothing but AVX2 and FMA, which `supported` has just found.
                    _ => unsafe { avx2_contact::tile(s, c, state, tile, lane_sums, trace) },
                }
                return;
            }
        }
        // Checked here, not only when the kernel was chosen: it is what makes the calls below sound.
        let vector = !matches!(g.ops, Ops::Contact(..));
        if vector && matches!(kernel, Kernel::Avx512 | Kernel::Avx2) && kernel.supported() {
            let Group { ops, state, .. } = g;
            match (kernel, ops) {
                // SAFETY: `avx512::dense` needs nothing but AVX-512F, which `supported` has found on this CPU.
                (Kernel::Avx512, Ops::Dense(d)) => unsafe { avx512::dense::<SUMS>(d, state, tile, lane_sums, trace) },
                // SAFETY: `avx512::split` needs nothing but AVX-512F, found on this CPU just above.
                (Kernel::Avx512, Ops::Split(s)) => unsafe { avx512::split::<SUMS>(s, state, tile, lane_sums, trace) },
                // SAFETY: `avx2::dense` needs nothing but AVX2 and FMA, which `supported` has found on this CPU.
                (Kernel::Avx2, Ops::Dense(d)) => unsafe { avx2::dense::<SUMS>(d, state, tile, lane_sums, trace) },
                // SAFETY: `avx2::split` needs nothing but AVX2 and FMA, found on this CPU just above.
                (Kernel::Avx2, Ops::Split(s)) => unsafe { avx2::split::<SUMS>(s, state, tile, lane_sums, trace) },
                (Kernel::Neon | Kernel::PortableFma | Kernel::Portable, _) | (_, Ops::Contact(..)) => {
                    unreachable!("an x86-64 vector kernel")
                }
            }
            return;
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        use super::{lanes::Ops, neon, neon_contact};
        if kernel == Kernel::Neon && kernel.supported() {
            let Group { ops, state, .. } = &mut *g;
            match ops {
                // SAFETY: `neon::dense` needs nothing but NEON, which every aarch64 target has (`supported`).
                Ops::Dense(d) => return unsafe { neon::dense::<SUMS>(d, state, tile, lane_sums, trace) },
                // SAFETY: `neon::split` needs nothing but NEON, which every aarch64 target has.
                Ops::Split(s) => return unsafe { neon::split::<SUMS>(s, state, tile, lane_sums, trace) },
                // SAFETY: `neon_contact::tile` needs nothing but NEON, which every aarch64 target has.
                Ops::Contact(s, c) => return unsafe { neon_contact::tile(s, c, state, tile, lane_sums, trace) },
            }
        }
    }
    portable_tile::<8, SUMS>(g, tile, lane_sums, trace, kernel)
}

/// [`portable::tile`], in its FMA build when `kernel` asks for it (or a vector kernel was asked for: they all
/// need FMA) and this CPU has FMA.
fn portable_tile<const N: usize, const SUMS: bool>(
    g: &mut Group<N>,
    tile: Tile<'_, N>,
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
    trace: &mut [Coords<N>],
    kernel: Kernel,
) {
    #[cfg(target_arch = "x86_64")]
    if kernel != Kernel::Portable && Kernel::PortableFma.supported() {
        // SAFETY: `portable::tile_fma` needs nothing but FMA, which `supported` has just found on this CPU.
        unsafe { portable::tile_fma::<N, SUMS>(g, tile, lane_sums, trace) };
        return;
    }
    let _ = kernel; // (only x86-64 has two builds)
    portable::tile::<N, SUMS>(g, tile, lane_sums, trace)
}

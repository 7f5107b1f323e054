//! The power sums of a bunch of groups at once (linear or backlash), from their traced tiles: for each point and
//! coordinate the tile's four per-lane sums are loaded once, every group's contribution is added in registers,
//! group after group, and the sums are stored once.
//!
//! Why: the kernels' own sums read and write the four sums of every coordinate every step, 32 vector loads and
//! 32 stores per group-step, which docs/PERFORMANCE.md found store-bound. A group run with a trace
//! instead stores its state once per coordinate and step, and this pass shares the sums' loads and stores among
//! the bunch's groups.
//!
//! Same bits: each lane's sum receives the same contributions (`add_powers`'s operations, fused where it fuses)
//! in the same order (group by group, as when each group crossed the tile before the next), so nothing changes
//! but where the running sum waits between two additions, a register or memory. The first bunch of a tile
//! starts its registers at +0.0, the value the driver's zeroing would have given the sums, and still adds its
//! first contribution to it (`0.0 + -0.0` is `+0.0`): the zeroing and the first loads are skipped, not the add.
//!
//! Plain loops over the lanes, vectorised by the compiler (the lane loop has no dependence between lanes),
//! compiled once per instruction set with the target feature of the batch's kernel, as `portable::tile_fma`
//! is: the kernel chosen for the batch is the one whose instructions run, whatever the CPU has besides.

use super::isa::Kernel;
use super::lanes::{Aligned, Coords, Group, Lanes, LANES};

/// Adds the weighted powers `w (u - reference)^k`, k = 1..4, of each group's traced tile into the tile's lane
/// sums, groups in order: `traces[g][k]` is group g's state at the tile's point k (reference `reference[k]`,
/// sums `lane_sums[k]`). With `FRESH`, the sums are not read: they start at +0.0 (the first bunch of a tile).
pub(super) fn add_traced_powers<const N: usize, const FRESH: bool>(
    groups: &[Group<N>],
    traces: &[Vec<Coords<N>>],
    reference: &[[f64; N]],
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
    kernel: Kernel,
) {
    assert!(groups.len() == traces.len() && reference.len() == lane_sums.len());
    assert!(traces.iter().all(|t| t.len() >= lane_sums.len()), "every trace holds the tile's points");
    #[cfg(target_arch = "x86_64")]
    {
        if kernel == Kernel::Avx512 && kernel.supported() {
            // SAFETY: `powers_avx512` needs nothing but AVX-512F, which `supported` has just found on this CPU.
            return unsafe { powers_avx512::<N, FRESH>(groups, traces, reference, lane_sums) };
        }
        if kernel == Kernel::Avx2 && kernel.supported() {
            // SAFETY: `powers_avx2` needs nothing but AVX2 and FMA, which `supported` has just found.
            return unsafe { powers_avx2::<N, FRESH>(groups, traces, reference, lane_sums) };
        }
        // As `portable_tile` in `dispatch.rs`: the FMA build unless the baseline build was asked for.
        if kernel != Kernel::Portable && Kernel::PortableFma.supported() {
            // SAFETY: `powers_fma` needs nothing but FMA, which `supported` has just found on this CPU.
            return unsafe { powers_fma::<N, FRESH>(groups, traces, reference, lane_sums) };
        }
    }
    let _ = kernel; // (only x86-64 has several builds)
    powers::<N, FRESH>(groups, traces, reference, lane_sums)
}

/// The pass itself: `portable::add_powers`'s operations, one coordinate's four sums in registers while every
/// group adds to them.
#[inline(always)]
fn powers<const N: usize, const FRESH: bool>(
    groups: &[Group<N>],
    traces: &[Vec<Coords<N>>],
    reference: &[[f64; N]],
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
) {
    for (k, (block, rf)) in lane_sums.iter_mut().zip(reference).enumerate() {
        for i in 0..N {
            let [mut s1, mut s2, mut s3, mut s4] =
                if FRESH { [[0.0; LANES]; 4] } else { [block[0][i], block[1][i], block[2][i], block[3][i]] };
            for (group, trace) in groups.iter().zip(traces) {
                let (w, u) = (&group.state.weight.0, &trace[k][i]);
                for l in 0..LANES {
                    let d = u[l] - rf[i];
                    let wd = w[l] * d;
                    let wd2 = wd * d;
                    s1[l] += wd;
                    s2[l] += wd2;
                    s3[l] = wd2.mul_add(d, s3[l]);
                    s4[l] = (wd2 * d).mul_add(d, s4[l]);
                }
            }
            [block[0][i], block[1][i], block[2][i], block[3][i]] = [s1, s2, s3, s4];
        }
    }
}

/// [`powers`] compiled with `$features` (a batch kernel's target features), as a safe `#[target_feature]`
/// function: one line per build instead of three copies of the same wrapper.
macro_rules! build {
    ($(#[$doc:meta] $name:ident: $features:literal;)*) => {$(
        #[$doc]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        fn $name<const N: usize, const FRESH: bool>(
            groups: &[Group<N>],
            traces: &[Vec<Coords<N>>],
            reference: &[[f64; N]],
            lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
        ) {
            powers::<N, FRESH>(groups, traces, reference, lane_sums)
        }
    )*};
}

build! {
    /// [`powers`] in AVX-512 (the batch's AVX-512 kernel).
    powers_avx512: "avx512f";
    /// [`powers`] in AVX2 with FMA (the batch's AVX2 kernel).
    powers_avx2: "avx2,fma";
    /// [`powers`] with the FMA instruction (the portable kernel's FMA build): `mul_add` inline, not a library call.
    powers_fma: "fma";
}

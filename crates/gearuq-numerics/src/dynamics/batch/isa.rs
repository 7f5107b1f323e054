//! The instruction set of the batch kernel: which ones this CPU can run, the process-wide choice
//! ([`set_isa`], [`active_isa`]), and the kernel a batch runs for a choice ([`Kernel`]).
//!
//! Every kernel gives the same bits (the same fused multiply-adds in the same order), so the choice only
//! changes the speed; forcing one is for tests and benchmarks. The numerics read no environment: the binary
//! parses `GEARUQ_SIMD` with [`Isa::from_env_value`] and calls [`set_isa`] at start.

use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction set for the batch kernel (the values of `GEARUQ_SIMD`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// The best this CPU can run: AVX-512, else AVX2 with FMA (x86-64); NEON (aarch64); else the portable kernel.
    Auto,
    /// AVX-512F, eight systems per 512-bit vector (x86-64).
    Avx512,
    /// AVX2 with FMA, four systems per 256-bit vector, a group of eight as two halves (x86-64).
    Avx2,
    /// NEON, two systems per 128-bit vector, a group of eight as four quarters (aarch64, where it is baseline).
    Neon,
    /// The portable loops, compiled with the FMA instruction where the CPU has it.
    Portable,
}

/// Why an instruction-set choice was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IsaError {
    /// The name is none of [`Isa::CHOICES`].
    #[error("unknown instruction set {0:?} (choices: {choices})", choices = Isa::CHOICES)]
    Unknown(String),
    /// This CPU cannot run the instruction set asked for.
    #[error("this CPU cannot run the {name} kernel ({needs}; choices: {choices})", name = .0.name(), needs = .0.needs(), choices = Isa::CHOICES)]
    Unsupported(Isa),
}

impl Isa {
    /// The accepted names, for messages.
    pub const CHOICES: &'static str = "auto, avx512, avx2, neon, portable";

    /// Every choice, best first after `Auto`.
    pub const ALL: [Isa; 5] = [Isa::Auto, Isa::Avx512, Isa::Avx2, Isa::Neon, Isa::Portable];

    /// Parses a value of `GEARUQ_SIMD` (case and surrounding space ignored; empty means `auto`).
    pub fn from_env_value(value: &str) -> Result<Isa, IsaError> {
        let v = value.trim().to_ascii_lowercase();
        Isa::ALL
            .into_iter()
            .find(|isa| isa.name() == v)
            .or((v.is_empty()).then_some(Isa::Auto))
            .ok_or_else(|| IsaError::Unknown(value.to_string()))
    }

    /// The name `GEARUQ_SIMD` uses for it.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Auto => "auto",
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Neon => "neon",
            Isa::Portable => "portable",
        }
    }

    /// What the CPU needs for it, for messages.
    fn needs(self) -> &'static str {
        match self {
            Isa::Avx512 => "needs AVX-512F",
            Isa::Avx2 => "needs AVX2 and FMA",
            Isa::Neon => "needs an aarch64 CPU",
            Isa::Auto | Isa::Portable => "needs nothing",
        }
    }

    /// Whether this CPU can run it (`Auto` and `Portable` always).
    pub fn supported(self) -> bool {
        match self {
            Isa::Avx512 => avx512_detected(),
            Isa::Avx2 => avx2_detected(),
            Isa::Neon => neon_detected(),
            Isa::Auto | Isa::Portable => true,
        }
    }

    /// The best instruction set this CPU can run (never `Auto`).
    pub fn best() -> Isa {
        [Isa::Avx512, Isa::Avx2, Isa::Neon].into_iter().find(|isa| isa.supported()).unwrap_or(Isa::Portable)
    }

    /// The instruction set that runs for this choice: `Auto` becomes [`Isa::best`]; an instruction set this
    /// CPU cannot run is an error.
    pub fn resolve(self) -> Result<Isa, IsaError> {
        match self {
            Isa::Auto => Ok(Isa::best()),
            isa if isa.supported() => Ok(isa),
            isa => Err(IsaError::Unsupported(isa)),
        }
    }

    /// A description of the kernel it runs on this CPU, for benchmark output: the name, and for the portable
    /// kernel whether its multiply-adds are the FMA instruction or calls to the library's `fma`.
    pub fn describe(self) -> String {
        let isa = self.resolve().unwrap_or(Isa::Portable);
        match Kernel::for_isa(isa) {
            Some(Kernel::PortableFma) => "portable (FMA instructions)".to_string(),
            // aarch64 has FMA in its baseline, so the plain build has the instruction inline.
            Some(Kernel::Portable) if cfg!(any(target_arch = "aarch64", target_feature = "fma")) => {
                "portable (FMA instructions)".to_string()
            }
            Some(Kernel::Portable) => "portable (FMA by library calls: this CPU has no FMA)".to_string(),
            _ => isa.name().to_string(),
        }
    }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The process-wide choice: 0 until [`set_isa`] sets it (then [`Isa::best`] runs), else 1 + the index of
/// the resolved instruction set in [`Isa::ALL`].
static ACTIVE: AtomicU8 = AtomicU8::new(0);

/// Chooses the instruction set of every later batch in this process (a batch reads the choice once, when it
/// starts), and returns the one that will run. An instruction set this CPU cannot run is refused and leaves
/// the choice as it was.
pub fn set_isa(isa: Isa) -> Result<Isa, IsaError> {
    let resolved = isa.resolve()?;
    ACTIVE.store(code(resolved), Ordering::Relaxed);
    Ok(resolved)
}

/// The instruction set batches run now (never `Auto`): the one [`set_isa`] chose, else [`Isa::best`].
pub fn active_isa() -> Isa {
    match ACTIVE.load(Ordering::Relaxed) {
        0 => Isa::best(),
        c => Isa::ALL[usize::from(c) - 1],
    }
}

/// The code of `isa` in [`ACTIVE`].
fn code(isa: Isa) -> u8 {
    1 + Isa::ALL.iter().position(|&i| i == isa).expect("every Isa is in ALL") as u8
}

/// Whether the AVX-512 kernels can run on this CPU (checked at run time: the binary runs on any x86-64).
pub(super) fn avx512_detected() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the AVX2 kernels can run on this CPU: they need AVX2 and FMA.
pub(super) fn avx2_detected() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the NEON kernels can run: on every aarch64 CPU (NEON is in its baseline), on nothing else.
pub(super) fn neon_detected() -> bool {
    cfg!(target_arch = "aarch64")
}

/// Whether the portable kernel can be run in its FMA build (x86-64 CPUs with FMA; on targets whose baseline
/// has FMA, such as aarch64, the plain build already has the instruction inline).
pub(super) fn fma_detected() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The kernel a batch runs: an instruction set, with the portable one split by build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kernel {
    /// `avx512`.
    Avx512,
    /// `avx2`.
    Avx2,
    /// `neon`.
    Neon,
    /// `portable`, compiled with the FMA target feature (x86-64).
    PortableFma,
    /// `portable` as compiled for the target's baseline.
    Portable,
}

impl Kernel {
    /// The kernel for `isa` on this CPU (`Auto` as [`Isa::best`]); `None` if this CPU cannot run it.
    pub(super) fn for_isa(isa: Isa) -> Option<Kernel> {
        match isa.resolve().ok()? {
            Isa::Avx512 => Some(Kernel::Avx512),
            Isa::Avx2 => Some(Kernel::Avx2),
            Isa::Neon => Some(Kernel::Neon),
            _ if fma_detected() => Some(Kernel::PortableFma),
            _ => Some(Kernel::Portable),
        }
    }

    /// Whether this CPU can run it.
    // Only the vector dispatch (and the tests) ask.
    #[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
    pub(super) fn supported(self) -> bool {
        match self {
            Kernel::Avx512 => avx512_detected(),
            Kernel::Avx2 => avx2_detected(),
            Kernel::Neon => neon_detected(),
            Kernel::PortableFma => fma_detected(),
            Kernel::Portable => true,
        }
    }
}

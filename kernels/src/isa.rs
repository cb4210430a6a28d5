//! The one SIMD dispatch: which vector instruction set a kernel runs on, chosen once and passed
//! down as a value (as faer passes its parallelism), so that a test or a user can force any of
//! them and compare.
//!
//! A kernel is a [`pulp::WithSimd`] whose `with_simd` is `#[inline(always)]` down to its loops:
//! [`Isa::run`] compiles it inside a function with the instruction set's target features on.
//! Every kernel keeps each value's operations and their order independent of the vector width
//! (explicit fused multiply-adds, reductions over a fixed number of logical lanes), so every
//! instruction set gives the same bits; only the speed changes.

use pulp::{Simd, WithSimd};

/// A vector instruction set this CPU has. Holding one proves it is available.
#[derive(Debug, Clone, Copy)]
pub enum Isa {
    /// No explicit vectors: the build's baseline (SSE2 on x86-64), fused multiply-adds in
    /// software where the baseline has none.
    Scalar,
    /// x86-64-v3: AVX2 and FMA, 8 f32 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2(pulp::x86::V3),
    /// x86-64-v4: AVX-512 F/BW/CD/DQ/VL, 16 f32 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512(pulp::x86::V4),
    /// AArch64 Advanced SIMD, 4 f32 lanes (every AArch64 core has it).
    #[cfg(target_arch = "aarch64")]
    Neon(pulp::aarch64::Neon),
}

impl Isa {
    /// The widest instruction set this CPU runs (CPUID without std on x86-64).
    pub fn detect() -> Isa {
        Isa::available()
            .into_iter()
            .flatten()
            .last()
            .unwrap_or(Isa::Scalar)
    }

    /// Every instruction set of this build, narrowest first, `None` where the CPU lacks it.
    pub fn available() -> [Option<Isa>; 3] {
        #[cfg(target_arch = "x86_64")]
        let wide = [
            pulp::x86::V3::try_new().map(Isa::Avx2),
            pulp::x86::V4::try_new().map(Isa::Avx512),
        ];
        #[cfg(target_arch = "aarch64")]
        let wide = [pulp::aarch64::Neon::try_new().map(Isa::Neon), None];
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        let wide = [None, None];
        [Some(Isa::Scalar), wide[0], wide[1]]
    }

    /// Its name: `scalar`, `avx2`, `avx512`, `neon`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2(_) => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(_) => "avx512",
            #[cfg(target_arch = "aarch64")]
            Isa::Neon(_) => "neon",
        }
    }

    /// Runs `op` compiled for this instruction set.
    #[inline(always)]
    pub fn run<Op: WithSimd>(self, op: Op) -> Op::Output {
        match self {
            Isa::Scalar => Simd::vectorize(pulp::Scalar::new(), op),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2(simd) => Simd::vectorize(simd, op),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(simd) => Simd::vectorize(simd, op),
            #[cfg(target_arch = "aarch64")]
            Isa::Neon(simd) => Simd::vectorize(simd, op),
        }
    }
}

impl PartialEq for Isa {
    fn eq(&self, other: &Isa) -> bool {
        self.name() == other.name()
    }
}

impl Eq for Isa {}

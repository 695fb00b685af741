//! Which kernels run the IQN forward pass: the build's own ([`Kernels::Baseline`]), or, on
//! x86-64, AVX2 or AVX-512 kernels selected at run time from what the CPU has.
//!
//! A default `cargo build --release` targets x86-64 with SSE2 only, and eddy-core forbids
//! `unsafe`, so it cannot call `#[target_feature]` code itself. The crate `pulp` holds that
//! `unsafe`: its tokens (`pulp::x86::V3`, `V4`) exist only once the CPU has been checked
//! ([`Kernels::is_available`]), and `vectorize` runs a closure compiled with those
//! features. The kernels themselves (`avx.rs`, and the forward pass in `iqn/avx.rs`) are
//! safe code over the token's intrinsics.
//!
//! Every kernel gives the same bits as the baseline: no FMA (a multiply, then an add,
//! each rounded), each output summed in input order from zero, bias last; skipped inputs
//! are exact zeros, which add nothing (`tests/kernels.rs` compares the bits on the golden
//! inputs and on random observations, on every path the CPU has).
//!
//! The choice is process-wide: the fastest available unless [`select`] says otherwise; a
//! forward pass can also be given its own ([`crate::IqnScratch::with_kernels`]).

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx;

/// A set of forward-pass kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernels {
    /// What the build compiles for its target: on a default x86-64 build the SSE2 tiles
    /// (through `wide`; AVX or AVX-512 tiles in a `-C target-cpu=native` build), on the
    /// Cortex-M4 the portable tile or the `m4-asm` one. Always available.
    Baseline,
    /// AVX2 (pulp's `V3`: x86-64-v3, i.e. AVX, AVX2, FMA, BMI1/2, LZCNT; FMA is never used).
    Avx2,
    /// AVX-512 (pulp's `V4`: x86-64-v4, i.e. V3 plus AVX-512 F, BW, CD, DQ, VL).
    Avx512,
}

/// A [`Kernels`] this CPU (or this build) cannot run; nothing was changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelsUnavailable(pub Kernels);

impl core::fmt::Display for KernelsUnavailable {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "the {} kernels are not available: ", self.0.name())?;
        if cfg!(all(target_arch = "x86_64", feature = "fma")) {
            f.write_str("with the `fma` feature only the build's own (fused) tiles give its bits")
        } else if cfg!(all(target_arch = "x86_64", feature = "std")) {
            f.write_str("this CPU (or its OS) lacks the instruction set")
        } else if cfg!(target_arch = "x86_64") {
            f.write_str(
                "eddy-core was built without its `std` feature, so only the target's compile-time features count",
            )
        } else {
            f.write_str("they exist on x86-64 only")
        }
    }
}

impl Kernels {
    /// Every kernel set, slowest first.
    pub const ALL: [Kernels; 3] = [Kernels::Baseline, Kernels::Avx2, Kernels::Avx512];

    /// `"baseline"`, `"avx2"` or `"avx512"`.
    pub const fn name(self) -> &'static str {
        match self {
            Kernels::Baseline => "baseline",
            Kernels::Avx2 => "avx2",
            Kernels::Avx512 => "avx512",
        }
    }

    /// The kernels called `name` (as [`Kernels::name`] spells it), if any.
    pub fn from_name(name: &str) -> Option<Kernels> {
        Kernels::ALL.into_iter().find(|k| k.name() == name)
    }

    /// True if this CPU can run them. On x86-64 with the `std` feature (the default) the
    /// answer comes from std's run-time detection, which also checks that the OS saves the
    /// AVX registers; without `std`, from the target's compile-time features only. With the
    /// `fma` feature only the baseline is available (the others never fuse).
    pub fn is_available(self) -> bool {
        match self {
            Kernels::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Kernels::Avx2 => avx::v3().is_some(),
            #[cfg(target_arch = "x86_64")]
            Kernels::Avx512 => avx::v4().is_some(),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest available.
    pub fn best() -> Kernels {
        if Kernels::Avx512.is_available() {
            Kernels::Avx512
        } else if Kernels::Avx2.is_available() {
            Kernels::Avx2
        } else {
            Kernels::Baseline
        }
    }

    /// `Ok(self)` if available, else the refusal.
    pub fn checked(self) -> Result<Kernels, KernelsUnavailable> {
        if self.is_available() { Ok(self) } else { Err(KernelsUnavailable(self)) }
    }
}

#[cfg(target_arch = "x86_64")]
mod choice {
    use super::Kernels;
    use core::sync::atomic::{AtomicU8, Ordering};

    /// 0: the fastest available (not chosen); else 1 + the index in `Kernels::ALL`.
    static SELECTED: AtomicU8 = AtomicU8::new(0);

    pub(super) fn store(k: Option<Kernels>) {
        let code = k.map_or(0, |k| 1 + Kernels::ALL.iter().position(|&a| a == k).unwrap_or(0) as u8);
        SELECTED.store(code, Ordering::Relaxed);
    }

    pub(super) fn load() -> Option<Kernels> {
        let code = SELECTED.load(Ordering::Relaxed);
        Kernels::ALL.get(usize::from(code).checked_sub(1)?).copied()
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod choice {
    use super::Kernels;

    // Only the baseline exists here: nothing to remember.
    pub(super) fn store(_: Option<Kernels>) {}

    pub(super) fn load() -> Option<Kernels> {
        None
    }
}

/// Makes `kernels` the process-wide choice for every forward pass that is not given its own
/// (benchmarks and tests; e.g. `EDDY_KERNELS=avx2` in `eddy-sim`). Refused, and nothing
/// changed, when the CPU cannot run them: a path the CPU lacks is never run.
pub fn select(kernels: Kernels) -> Result<(), KernelsUnavailable> {
    choice::store(Some(kernels.checked()?));
    Ok(())
}

/// Back to the default: the fastest available ([`Kernels::best`]).
pub fn select_best() {
    choice::store(None);
}

/// The kernels a forward pass uses when it is not given its own: the one [`select`]ed, else
/// [`Kernels::best`].
pub fn active() -> Kernels {
    choice::load().unwrap_or_else(Kernels::best)
}

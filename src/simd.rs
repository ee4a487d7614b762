//! Which vector instructions this CPU has, detected once at run time.
//!
//! The default build targets the baseline of its architecture (for x86-64: SSE2), so one
//! binary runs on every machine of a cluster. The hot loops that gain from wider vectors
//! ([`crate::model::kernel`], the rollouts of [`crate::eval`], the FMA probe of
//! [`crate::bench`](mod@crate::bench)) have versions compiled for the instruction sets below
//! (`#[target_feature(enable = …)]`) and pick one per call from [`Simd::detected`]. Every
//! version does the same correctly rounded operations per entry, so the choice never changes a
//! bit of a result, only the speed.
//!
//! [`SIMD_ENV`] caps the level (`CESLAM_SIMD=avx2+fma` runs the AVX2 versions, and the FMA
//! probe at AVX2's width, on a CPU with AVX-512), so that one binary on one machine can be
//! measured at each width it has.

use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction-set level the kernels have versions for, in increasing order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Simd {
    /// The architecture's baseline: no vector instruction beyond what every CPU of the target
    /// has; `mul_add` is a libm call where the baseline has no FMA.
    Portable,
    /// x86-64 with AVX2 and FMA (Haswell, Zen and later): 256-bit vectors, hardware FMA.
    Avx2Fma,
    /// x86-64 with AVX-512F besides AVX2 and FMA (Skylake-SP, Ice Lake, Sapphire Rapids, Zen 4
    /// and later): 512-bit vectors.
    Avx512,
}

/// The environment variable that caps the level [`Simd::detected`] returns: one of the names
/// of [`Simd::name`] (`portable`, `avx2+fma`, `avx512f`). A level above the CPU's leaves the
/// CPU's; a value that is not a level's name is refused by [`Simd::check_env`] (which the CPU
/// evaluator calls) and otherwise ignored.
pub const SIMD_ENV: &str = "CESLAM_SIMD";

/// `u8::MAX` until the first [`Simd::detected`], then the detected level's index.
static DETECTED: AtomicU8 = AtomicU8::new(u8::MAX);

impl Simd {
    /// All levels, in increasing order.
    pub const ALL: [Simd; 3] = [Simd::Portable, Simd::Avx2Fma, Simd::Avx512];

    /// The best level this CPU supports, capped by [`SIMD_ENV`] (detected on the first call,
    /// then cached).
    #[inline]
    pub fn detected() -> Simd {
        match DETECTED.load(Ordering::Relaxed) {
            0 => Simd::Portable,
            1 => Simd::Avx2Fma,
            2 => Simd::Avx512,
            _ => {
                let level = Self::detect();
                DETECTED.store(level as u8, Ordering::Relaxed);
                level
            }
        }
    }

    /// The levels this CPU supports up to [`Simd::detected`] (so under the cap of
    /// [`SIMD_ENV`]), in increasing order (always starts with [`Simd::Portable`]).
    pub fn supported() -> Vec<Simd> {
        let best = Self::detected();
        Self::ALL.into_iter().filter(|&s| s <= best).collect()
    }

    /// The level [`SIMD_ENV`] asks for: `None` when it is unset, an error naming the value and
    /// the levels allowed when it names none.
    pub fn check_env() -> crate::error::Result<Option<Simd>> {
        let Ok(value) = std::env::var(SIMD_ENV) else {
            return Ok(None);
        };
        Self::ALL
            .into_iter()
            .find(|l| l.name() == value.trim())
            .map(Some)
            .ok_or_else(|| crate::error::Error::InvalidConfig {
                field: format!("{SIMD_ENV} (environment variable)"),
                value,
                allowed: format!(
                    "one of {} (the highest level the kernels may use)",
                    Self::ALL.map(Simd::name).join(", ")
                ),
            })
    }

    /// The level's name as printed by `ceslam bench` and the docs.
    pub fn name(self) -> &'static str {
        match self {
            Simd::Portable => "portable",
            Simd::Avx2Fma => "avx2+fma",
            Simd::Avx512 => "avx512f",
        }
    }

    fn detect() -> Simd {
        let cpu = Self::hardware();
        match Self::check_env() {
            Ok(Some(cap)) => cpu.min(cap),
            _ => cpu,
        }
    }

    #[cfg(target_arch = "x86_64")]
    fn hardware() -> Simd {
        let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        if avx2 && is_x86_feature_detected!("avx512f") {
            Simd::Avx512
        } else if avx2 {
            Simd::Avx2Fma
        } else {
            Simd::Portable
        }
    }

    #[cfg(not(target_arch = "x86_64"))]
    fn hardware() -> Simd {
        Simd::Portable
    }
}

/// Defines `fn $name`, which runs `$body` compiled for this CPU's level: for AVX-512 (with
/// AVX2 and FMA), for AVX2 + FMA, or for the baseline, chosen per call from
/// [`Simd::detected`]. `$body` must be `#[inline(always)]` (as the helpers it calls per
/// element) so that each version is its own compilation of the whole loop; in a build for the
/// baseline the `mul_add`s are then FMA instructions instead of `libm` calls and the loops may
/// use wider vectors. `mul_add` is correctly rounded either way and Rust contracts no other
/// operation, so every version gives the same bits (`tests/portable.rs` runs all three).
macro_rules! multiversioned {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident<$t:ident: $bound:path>($($arg:ident: $ty:ty),* $(,)?)
            $(-> $ret:ty)? => $body:ident
    ) => {
        $(#[$meta])*
        $vis fn $name<$t: $bound>($($arg: $ty),*) $(-> $ret)? {
            /// The AVX-512 version.
            ///
            /// # Safety
            /// The CPU must have AVX-512F, AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx2,fma")]
            unsafe fn avx512<$t: $bound>($($arg: $ty),*) $(-> $ret)? {
                $body($($arg),*)
            }
            /// The AVX2 + FMA version.
            ///
            /// # Safety
            /// The CPU must have AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn fma<$t: $bound>($($arg: $ty),*) $(-> $ret)? {
                $body($($arg),*)
            }
            match $crate::simd::Simd::detected() {
                // SAFETY: the CPU has the level's instructions (detected).
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Simd::Avx512 => unsafe { avx512($($arg),*) },
                // SAFETY: as above.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Simd::Avx2Fma => unsafe { fma($($arg),*) },
                _ => $body($($arg),*),
            }
        }
    };
}
pub(crate) use multiversioned;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detection_is_cached_and_supported_levels_are_a_prefix() {
        let first = Simd::detected();
        assert_eq!(Simd::detected(), first);
        let all = Simd::supported();
        assert_eq!(all[0], Simd::Portable);
        assert_eq!(*all.last().unwrap(), first);
        assert!(all.windows(2).all(|w| w[0] < w[1]));
        #[cfg(target_arch = "x86_64")]
        assert_eq!(
            first >= Simd::Avx2Fma,
            is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
        );
    }
}

//! Elementary functions with the same bits on every machine.
//!
//! `f64::sin` and its kin call the C library's `libm`. glibc's picks one of several builds of
//! each function when the program starts, from the CPU's features (with and without FMA, say),
//! and those builds round differently in the last bit on some inputs. So one `ceslam` binary,
//! one seed, gave different run folders on two CPUs: a TUO mission
//! run natively (AVX-512) and with glibc told to use its non-FMA builds
//! (`GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA`); `trajectory.csv` parted at the first
//! optimisation step, while the vector kernels of [`crate::simd`] were the same in both.
//!
//! The functions here come from the `libm` crate (a Rust port of musl's, built without
//! architecture-specific code), compiled into the binary: the same operations on every CPU,
//! so a seed gives the same bits on a laptop, a cluster's login node and its compute nodes.
//! `clippy.toml` forbids the standard library's versions everywhere else. Square roots,
//! `mul_add` and the arithmetic operators need no such care: IEEE 754 fixes their results.

/// The types [`sin`], [`cos`] and the rest are defined for: `f64` and `f32`.
pub trait Elementary: Copy {
    /// `sin(self)`.
    fn libm_sin(self) -> Self;
    /// `cos(self)`.
    fn libm_cos(self) -> Self;
    /// `(sin(self), cos(self))`.
    fn libm_sin_cos(self) -> (Self, Self);
    /// `tan(self)`.
    fn libm_tan(self) -> Self;
    /// `atan2(self, x)`: the angle of the point `(x, self)`.
    fn libm_atan2(self, x: Self) -> Self;
    /// The natural logarithm.
    fn libm_ln(self) -> Self;
    /// The decimal logarithm.
    fn libm_log10(self) -> Self;
    /// `e^self`.
    fn libm_exp(self) -> Self;
    /// `self^y`.
    fn libm_powf(self, y: Self) -> Self;
}

impl Elementary for f64 {
    fn libm_sin(self) -> Self {
        libm::sin(self)
    }
    fn libm_cos(self) -> Self {
        libm::cos(self)
    }
    fn libm_sin_cos(self) -> (Self, Self) {
        libm::sincos(self)
    }
    fn libm_tan(self) -> Self {
        libm::tan(self)
    }
    fn libm_atan2(self, x: Self) -> Self {
        libm::atan2(self, x)
    }
    fn libm_ln(self) -> Self {
        libm::log(self)
    }
    fn libm_log10(self) -> Self {
        libm::log10(self)
    }
    fn libm_exp(self) -> Self {
        libm::exp(self)
    }
    fn libm_powf(self, y: Self) -> Self {
        libm::pow(self, y)
    }
}

impl Elementary for f32 {
    fn libm_sin(self) -> Self {
        libm::sinf(self)
    }
    fn libm_cos(self) -> Self {
        libm::cosf(self)
    }
    fn libm_sin_cos(self) -> (Self, Self) {
        libm::sincosf(self)
    }
    fn libm_tan(self) -> Self {
        libm::tanf(self)
    }
    fn libm_atan2(self, x: Self) -> Self {
        libm::atan2f(self, x)
    }
    fn libm_ln(self) -> Self {
        libm::logf(self)
    }
    fn libm_log10(self) -> Self {
        libm::log10f(self)
    }
    fn libm_exp(self) -> Self {
        libm::expf(self)
    }
    fn libm_powf(self, y: Self) -> Self {
        libm::powf(self, y)
    }
}

/// `sin(x)`.
#[inline]
pub fn sin<T: Elementary>(x: T) -> T {
    x.libm_sin()
}

/// `cos(x)`.
#[inline]
pub fn cos<T: Elementary>(x: T) -> T {
    x.libm_cos()
}

/// `(sin(x), cos(x))`.
#[inline]
pub fn sin_cos<T: Elementary>(x: T) -> (T, T) {
    x.libm_sin_cos()
}

/// `tan(x)`.
#[inline]
pub fn tan<T: Elementary>(x: T) -> T {
    x.libm_tan()
}

/// `atan2(y, x)`: the angle of the point `(x, y)`, in `[−π, π]`.
#[inline]
pub fn atan2<T: Elementary>(y: T, x: T) -> T {
    y.libm_atan2(x)
}

/// The natural logarithm.
#[inline]
pub fn ln<T: Elementary>(x: T) -> T {
    x.libm_ln()
}

/// The decimal logarithm.
#[inline]
pub fn log10<T: Elementary>(x: T) -> T {
    x.libm_log10()
}

/// `eˣ`.
#[inline]
pub fn exp<T: Elementary>(x: T) -> T {
    x.libm_exp()
}

/// `xʸ`.
#[inline]
pub fn powf<T: Elementary>(x: T, y: T) -> T {
    x.libm_powf(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The functions are the functions: exact values where the answer is exactly representable,
    /// and within a few ulps of the identities elsewhere (an independent check of the wiring,
    /// not of musl's accuracy, which its own tests cover).
    #[test]
    fn values_and_identities() {
        assert_eq!(sin(0.0f64), 0.0);
        assert_eq!(cos(0.0f64), 1.0);
        assert_eq!(ln(1.0f64), 0.0);
        assert_eq!(exp(0.0f64), 1.0);
        assert_eq!(powf(2.0f64, 10.0), 1024.0);
        assert_eq!(log10(1000.0f64), 3.0);
        assert_eq!(atan2(1.0f64, 1.0), std::f64::consts::FRAC_PI_4);
        assert_eq!(atan2(0.0f32, -1.0), std::f32::consts::PI);
        for i in -50..=50 {
            let x = 0.37 * f64::from(i);
            let (s, c) = sin_cos(x);
            assert_eq!((s, c), (sin(x), cos(x)), "sin_cos({x})");
            assert!((s * s + c * c - 1.0).abs() < 4.0 * f64::EPSILON, "{x}");
            if c.abs() > 0.1 {
                assert!((tan(x) - s / c).abs() <= 8.0 * f64::EPSILON * (s / c).abs().max(1.0));
            }
            assert!((ln(exp(x / 10.0)) - x / 10.0).abs() < 4.0 * f64::EPSILON);
            let xf = x as f32;
            let (sf, cf) = sin_cos(xf);
            assert_eq!((sf, cf), (sin(xf), cos(xf)), "sin_cos({xf})");
            assert!((f64::from(sf) - sin(f64::from(xf))).abs() < 2.0 * f64::from(f32::EPSILON));
            // f32: about 6e-8 relative at values below 4 (ln of at most 19.5), so 1e-6 is ~4 ulps.
            assert!((f64::from(ln(xf.abs() + 1.0)) - ln(f64::from(xf.abs() + 1.0))).abs() < 1e-6);
        }
    }
}

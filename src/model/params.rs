//! The model's constants, in either precision (`Params::from_config`, in `config`, derives them
//! from a configuration).

use num_traits::Float;

use super::kernel::Kernels;

use crate::math::Elementary;

/// The floating-point types the model runs in: `f64` (reference) and `f32` (GPU mirror).
pub trait Real:
    Float + Elementary + Kernels + Send + Sync + std::fmt::Debug + std::iter::Sum + 'static
{
    /// Rounds an `f64` to this type.
    fn of(x: f64) -> Self;
    /// Widens to `f64`.
    fn f64(self) -> f64;
}

impl Real for f64 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        self
    }
}

impl Real for f32 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        f64::from(self)
    }
}

/// The constants of orbit, sensor and filter (MODEL.md §1-6), in precision `T`.
#[derive(Clone, Debug, PartialEq)]
pub struct Params<T> {
    /// Mean motion `n`.
    pub n: T,
    /// `α = d_max / 2`.
    pub alpha: T,
    /// `β = sqrt(d_min² − α²)`.
    pub beta: T,
    /// Filter step `δt = T / (s·m·k)`.
    pub dt: T,
    /// Orbit frame axis `i_H` in {G} (the major axis).
    pub i_h: [T; 3],
    /// Orbit frame axis `j_H` in {G}.
    pub j_h: [T; 3],
    /// Orbit plane normal `k_H = n̂` in {G}.
    pub k_h: [T; 3],
    /// Sensor range.
    pub range: T,
    /// Half field of view in azimuth, radians.
    pub half_az: T,
    /// Half field of view in elevation, radians.
    pub half_el: T,
    /// Boresight offset `ψ0`, radians.
    pub psi0: T,
    /// Largest `|θ|`, radians.
    pub theta_max: T,
    /// Largest `|η|`, the sensor's angular acceleration bound `a_max`, rad/s².
    pub a_max: T,
    /// Filter process noise variances `Q` on `[x, y, z, φ, θ]`.
    pub q: [T; 5],
    /// Filter process noise σ (for sampled rollouts).
    pub q_sigma: [T; 5],
    /// Filter measurement noise variances on `[r, a, e]`.
    pub r: [T; 3],
    /// Filter measurement noise σ (for sampled rollouts).
    pub r_sigma: [T; 3],
}

impl Params<f64> {
    /// The same constants rounded to precision `T`.
    pub fn cast<T: Real>(&self) -> Params<T> {
        let v3 = |a: [f64; 3]| a.map(T::of);
        Params {
            n: T::of(self.n),
            alpha: T::of(self.alpha),
            beta: T::of(self.beta),
            dt: T::of(self.dt),
            i_h: v3(self.i_h),
            j_h: v3(self.j_h),
            k_h: v3(self.k_h),
            range: T::of(self.range),
            half_az: T::of(self.half_az),
            half_el: T::of(self.half_el),
            psi0: T::of(self.psi0),
            theta_max: T::of(self.theta_max),
            a_max: T::of(self.a_max),
            q: self.q.map(T::of),
            q_sigma: self.q_sigma.map(T::of),
            r: v3(self.r),
            r_sigma: v3(self.r_sigma),
        }
    }

    /// Orbit period `T = 2π/n`.
    pub fn period(&self) -> f64 {
        std::f64::consts::TAU / self.n
    }
}

/// `a × b`.
pub fn cross<T: Real>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a · b`, summed left to right.
pub fn dot<T: Real>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap<T: Real>(x: T) -> T {
    let pi = T::of(std::f64::consts::PI);
    let tau = pi + pi;
    x - tau * ((x - pi) / tau).ceil()
}

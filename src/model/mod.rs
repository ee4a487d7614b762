//! The physical model: orbit and frames, sensor, filter (MODEL.md §1-6).
//!
//! Every function here is generic over [`Real`] so that one text serves the `f64` reference
//! path and the `f32` mirror of the GPU shaders, with the same operation order.

pub mod blocked;
pub mod chi2;
pub mod ekf;
pub mod filter;
pub mod finite;
pub mod inflate;
pub mod iterated;
pub mod kernel;
pub mod orbit;
pub mod pairs;
pub mod params;
pub mod sensor;
pub mod stacked;
pub mod sweep;

pub use params::{Params, Real};

//! Planning: the generic cross-entropy minimiser ([`ce`]) and its binding to a sector's
//! rollouts ([`sector`]).

pub mod ce;
pub mod sector;

//! Operation counts of a rollout, for GFLOP/s figures (derived in `docs/PERFORMANCE.md`).
//!
//! A multiply-add counts as two flops. For a state of dimension `n`:
//! - one landmark update (three scalar components, fused): `b_c = P h_cᵀ` over the 8 columns
//!   that `H` touches (`3·16n`), the recurrence over the 3 earlier pairs (`3·(2n + 16)`),
//!   `s_c` (`3·17`), `1/s_c` (3), the gains `b_ci / s_c` (`3n`), and the fused rank-3 pass over
//!   the packed triangle (`3·n(n+1)` for `n(n+1)/2` entries);
//! - one predict: the 3×3 position block (6 entries × 6), the position columns of the other
//!   rows (`(n − 3)·3·2`) and `Q` (5).

/// Flops of one landmark update (`model::filter::joint_update`) at state dimension `n`.
pub fn joint_update(n: u64) -> u64 {
    48 * n + 3 * (2 * n + 16) + 51 + 3 + 3 * n + 3 * n * (n + 1)
}

/// Flops of one covariance predict at state dimension `n`.
pub fn predict(n: u64) -> u64 {
    36 + 6 * (n - 3) + 5
}

/// Flops of an expected TCM rollout of `steps` steps with `observed` landmark-steps in view.
pub fn expected_tcm(n: u64, steps: u64, observed: u64) -> u64 {
    steps * predict(n) + observed * joint_update(n)
}

/// Bytes of covariance one landmark update reads and writes at precision `bytes_per_real`:
/// the packed triangle read and written once, the 8 columns `H` touches read for `P hᵀ`.
pub fn joint_update_bytes(n: u64, bytes_per_real: u64) -> u64 {
    bytes_per_real * (n * (n + 1) + 8 * n)
}

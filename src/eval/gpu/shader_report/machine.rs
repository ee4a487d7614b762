//! The H100 model of the shader report: how many rollouts one SM holds and what limits them,
//! the bytes an update moves, and the fraction of the f32 FMA peak each limit allows (method
//! and numbers in `docs/PERFORMANCE.md`, "shader report").

use serde::Serialize;

/// NVIDIA H100 SXM5, the numbers the model uses.
pub mod h100 {
    /// Streaming multiprocessors.
    pub const SMS: u32 = 132;
    /// 32-bit registers per SM.
    pub const REGISTERS: u32 = 65_536;
    /// Resident warps per SM.
    pub const WARPS: u32 = 64;
    /// Resident workgroups (thread blocks) per SM.
    pub const BLOCKS: u32 = 32;
    /// Threads one workgroup may have.
    pub const WORKGROUP_THREADS: u32 = 1024;
    /// Shared memory per SM, bytes (228 KB).
    pub const SHARED: u64 = 228 * 1024;
    /// Shared memory the driver reserves per workgroup, bytes.
    pub const SHARED_RESERVED: u64 = 1024;
    /// Registers are allocated per warp in units of this many (8 per thread).
    pub const REGISTER_UNIT: u32 = 256;
    /// Registers one thread may hold.
    pub const MAX_THREAD_REGISTERS: u32 = 255;
    /// Warp schedulers per SM, one warp instruction each per clock.
    pub const SCHEDULERS: u32 = 4;
    /// Resident warps each scheduler needs to issue every clock (latency hiding; see the docs).
    pub const WARPS_PER_SCHEDULER: u32 = 6;
    /// f32 FMA lanes per SM.
    pub const FMA_LANES: u32 = 128;
    /// Boost clock, Hz.
    pub const CLOCK_HZ: f64 = 1.98e9;
    /// HBM3 bandwidth, bytes/s.
    pub const HBM_BYTES_PER_S: f64 = 3.35e12;
    /// L2 bandwidth, bytes/s (a measured figure, not a specification).
    pub const L2_BYTES_PER_S: f64 = 5.5e12;
    /// L2 capacity, bytes.
    pub const L2_BYTES: u64 = 50 * 1000 * 1000;

    /// f32 FMAs per second over the whole chip.
    pub fn fma_per_s() -> f64 {
        f64::from(SMS) * f64::from(FMA_LANES) * CLOCK_HZ
    }
}

/// What limits the rollouts resident on one SM.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Limit {
    /// 65,536 registers.
    Registers,
    /// 64 warps.
    Warps,
    /// 228 KB of shared memory.
    SharedMemory,
    /// 32 workgroups.
    Workgroups,
    /// A workgroup of more than 1,024 threads does not launch.
    WorkgroupSize,
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Limit::Registers => "registers",
            Limit::Warps => "warps",
            Limit::SharedMemory => "shared",
            Limit::Workgroups => "workgroups",
            Limit::WorkgroupSize => "workgroup size",
        })
    }
}

/// Residency of one kernel shape on one H100 SM.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Occupancy {
    /// Registers per thread the compiler may use: 255, or less where a whole workgroup would
    /// not fit the SM's registers (`65,536 / threads`, rounded down to 8).
    pub cap: u32,
    /// Registers allocated per thread: the estimate (at most the cap) rounded up to 8.
    pub allocated: u32,
    /// The estimate exceeds the cap: the compiler spills (to local memory, through L1).
    pub spills: bool,
    /// Rollouts (workgroups) resident per SM.
    pub rollouts: u32,
    /// The limit that sets them.
    pub limit: Limit,
    /// Resident warps per SM.
    pub warps: u32,
}

/// Residency of a workgroup of `threads` threads, `live` registers each (the estimate) and
/// `shared` bytes of workgroup memory: the least of the register, warp, shared-memory and
/// workgroup limits (ties name the first of that order); none over 1,024 threads.
pub fn occupancy(threads: u32, live: u32, shared: u64) -> Occupancy {
    use h100::*;
    let warps = threads.div_ceil(32).max(1);
    let by_fit = REGISTERS / (warps * 32) / 8 * 8;
    let cap = MAX_THREAD_REGISTERS.min(by_fit);
    let spills = live > cap;
    let allocated = (live.min(cap).max(1)).div_ceil(8) * 8;
    let per_warp = (allocated * 32).div_ceil(REGISTER_UNIT) * REGISTER_UNIT;
    let size = if threads > WORKGROUP_THREADS {
        0
    } else {
        u32::MAX
    };
    let limits = [
        (size, Limit::WorkgroupSize),
        (REGISTERS / (warps * per_warp), Limit::Registers),
        (WARPS / warps, Limit::Warps),
        (
            u32::try_from(SHARED / (shared + SHARED_RESERVED)).unwrap_or(u32::MAX),
            Limit::SharedMemory,
        ),
        (BLOCKS, Limit::Workgroups),
    ];
    let (rollouts, limit) = limits
        .iter()
        .copied()
        .fold((u32::MAX, Limit::Registers), |best, l| {
            if l.0 < best.0 {
                l
            } else {
                best
            }
        });
    Occupancy {
        cap,
        allocated,
        spills,
        rollouts,
        limit,
        warps: rollouts * warps,
    }
}

/// The share of the issue rate `resident` warps keep: all of it from
/// `SCHEDULERS × WARPS_PER_SCHEDULER` (24) warps up, in proportion below.
pub fn issue_share(resident: u32) -> f64 {
    let need = h100::SCHEDULERS * h100::WARPS_PER_SCHEDULER;
    (f64::from(resident) / f64::from(need)).min(1.0)
}

/// The fraction of the FMA peak the memory traffic allows: `fmas` per update against
/// `bytes` per update at `bytes_per_s` (infinite when nothing moves).
pub fn bandwidth_bound(fmas: f64, bytes: f64, bytes_per_s: f64) -> f64 {
    if bytes <= 0.0 {
        return f64::INFINITY;
    }
    (fmas / h100::fma_per_s()) / (bytes / bytes_per_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 160 threads (5 warps) at 119 registers: 120 allocated, 19,200 per rollout, 3 rollouts
    /// (65,536 / 19,200 = 3.4), registers bind; at 96 registers, 4 (15,360 each).
    #[test]
    fn registers_bind_the_tiles_kernel() {
        let o = occupancy(160, 119, 5_000);
        assert_eq!((o.cap, o.allocated, o.spills), (255, 120, false));
        assert_eq!((o.rollouts, o.limit, o.warps), (3, Limit::Registers, 15));
        assert_eq!(occupancy(160, 102, 5_000).rollouts, 3);
        assert_eq!(occupancy(160, 96, 5_000).rollouts, 4);
    }

    /// 512 threads: the cap is 128 (65,536 / 512), so 131 live registers spill and one
    /// workgroup fits; 128 threads at 40 registers: 12 workgroups by registers
    /// (65,536 / (4 · 32 · 40) = 12.8), below the 16 of warps (64 / 4).
    #[test]
    fn the_cap_and_the_other_limits() {
        let o = occupancy(512, 131, 8_000);
        assert_eq!((o.cap, o.allocated, o.spills), (128, 128, true));
        assert_eq!((o.rollouts, o.limit), (1, Limit::Registers));
        let o = occupancy(128, 40, 2_000);
        assert_eq!((o.rollouts, o.limit), (12, Limit::Registers));
        // 32 registers: 16 by registers and by warps; registers named first.
        let o = occupancy(128, 32, 2_000);
        assert_eq!((o.rollouts, o.limit), (16, Limit::Registers));
        let o = occupancy(128, 24, 2_000);
        assert_eq!((o.rollouts, o.limit), (16, Limit::Warps));
        // 20 KB of workgroup memory: 233,472 / 21,504 = 10.
        let o = occupancy(128, 24, 20_480);
        assert_eq!((o.rollouts, o.limit), (10, Limit::SharedMemory));
        // One warp of few registers: 32 workgroups.
        let o = occupancy(32, 16, 100);
        assert_eq!((o.rollouts, o.limit), (32, Limit::Workgroups));
        // Over 1,024 threads: nothing launches.
        let o = occupancy(1344, 121, 100);
        assert_eq!((o.rollouts, o.limit, o.cap), (0, Limit::WorkgroupSize, 48));
        // Over 255 registers at a small workgroup: the cap is 255, allocated 256.
        let o = occupancy(64, 300, 100);
        assert_eq!((o.cap, o.allocated, o.spills), (255, 256, true));
    }

    #[test]
    fn issue_share_and_bandwidth() {
        assert_eq!(issue_share(12), 0.5);
        assert_eq!(issue_share(24), 1.0);
        assert_eq!(issue_share(64), 1.0);
        // 132 · 128 · 1.98e9 FMA/s; one FMA per 4 bytes at 3.35 TB/s.
        let peak = 132.0 * 128.0 * 1.98e9;
        let f = bandwidth_bound(1.0, 4.0, 3.35e12);
        assert!((f - 3.35e12 / 4.0 / peak).abs() < 1e-15);
        assert_eq!(bandwidth_bound(1.0, 0.0, 1.0), f64::INFINITY);
    }
}

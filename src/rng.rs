//! Counter-based random numbers: Philox4x32-10 and the maps from its words to floats.
//!
//! MODEL.md §9: every random number of a rollout is a pure function of
//! (seed, sector, CE iteration, candidate, sample, step), so the CPU and GPU paths draw the
//! very same numbers and a run repeats exactly for any thread count. The generator is
//! Philox4x32-10 (Salmon, Moraes, Dror, Shaw, "Parallel random numbers: as easy as 1, 2, 3",
//! SC 2011), checked against the known-answer vectors of Random123 (`kat_vectors`).
//!
//! # Counter layout
//! The key is the 64-bit run seed, `[seed as u32, (seed >> 32) as u32]`. The four counter words
//! are
//!
//! | word | content |
//! |------|---------|
//! | `c0` | candidate index (or the global step for mission noise) |
//! | `c1` | `sector << 16 \| ce_iteration` |
//! | `c2` | `sample << 16 \| step` |
//! | `c3` | `stream << 24 \| block` |
//!
//! One block (one Philox call) gives four 32-bit words and so four normals (two Box-Muller
//! pairs) or four uniforms. The `j`-th normal of a `(…, step)` tuple is lane `j % 4` of block
//! `j / 4`. The streams keep different uses of the same tuple apart ([`Stream`]).
//!
//! # Words to floats (identical on CPU and GPU, computed in `f32`)
//! - uniform in `[0, 1)`: `(w >> 8) · 2⁻²⁴` (exact in `f32`);
//! - uniform in `(0, 1]`: `((w >> 8) + 1) · 2⁻²⁴`;
//! - normals by Box-Muller on the words `(w0, w1)` and `(w2, w3)`:
//!   `ρ = sqrt(−2 ln u1)`, `u1 ∈ (0, 1]` from `w0`, `u2 ∈ [0, 1)` from `w1`,
//!   `n0 = ρ cos(2π u2)`, `n1 = ρ sin(2π u2)`; likewise `n2, n3` from `(w2, w3)`.

use crate::math;

/// Philox4x32 multipliers and Weyl key increments (Random123).
const M0: u32 = 0xD251_1F53;
const M1: u32 = 0xCD9E_8D57;
const W0: u32 = 0x9E37_79B9;
const W1: u32 = 0xBB67_AE85;

/// Philox4x32 multiplier 0 (shared with the GPU kernels' generated header).
pub const PHILOX_M0: u32 = M0;
/// Philox4x32 multiplier 1.
pub const PHILOX_M1: u32 = M1;
/// Philox4x32 Weyl key increment 0.
pub const PHILOX_W0: u32 = W0;
/// Philox4x32 Weyl key increment 1.
pub const PHILOX_W1: u32 = W1;

/// Rounds of the Philox block function.
pub const PHILOX_ROUNDS: u32 = 10;

/// Philox4x32 with 10 rounds: the block function `counter, key -> 4 words`.
pub fn philox4x32_10(ctr: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut c = ctr;
    let mut k = key;
    for round in 0..PHILOX_ROUNDS {
        if round > 0 {
            k[0] = k[0].wrapping_add(W0);
            k[1] = k[1].wrapping_add(W1);
        }
        let p0 = u64::from(M0) * u64::from(c[0]);
        let p1 = u64::from(M1) * u64::from(c[2]);
        c = [
            ((p1 >> 32) as u32) ^ c[1] ^ k[0],
            p1 as u32,
            ((p0 >> 32) as u32) ^ c[3] ^ k[1],
            p0 as u32,
        ];
    }
    c
}

/// Counters [`philox_many`] runs side by side.
pub const LANES: usize = 16;

/// [`philox4x32_10`] of `L` counters side by side (`c[w][l]`: word `w` of lane `l`), as plain
/// loops over the lanes: compiled into a caller built for AVX2 or AVX-512 (it is
/// `#[inline(always)]`), the lanes become vector registers.
#[inline(always)]
fn philox_lanes<const L: usize>(ctr: [[u32; L]; 4], key: [u32; 2]) -> [[u32; L]; 4] {
    let mut c = ctr;
    let mut k = key;
    for round in 0..PHILOX_ROUNDS {
        if round > 0 {
            k[0] = k[0].wrapping_add(W0);
            k[1] = k[1].wrapping_add(W1);
        }
        let mut next = [[0u32; L]; 4];
        for l in 0..L {
            let p0 = u64::from(M0) * u64::from(c[0][l]);
            let p1 = u64::from(M1) * u64::from(c[2][l]);
            next[0][l] = ((p1 >> 32) as u32) ^ c[1][l] ^ k[0];
            next[1][l] = p1 as u32;
            next[2][l] = ((p0 >> 32) as u32) ^ c[3][l] ^ k[1];
            next[3][l] = p0 as u32;
        }
        c = next;
    }
    c
}

/// The four words of every counter of `ctr` under `key` into `out` (as long as `ctr`),
/// [`LANES`] counters at a time in plain lane loops; bit for bit [`philox4x32_10`] of each.
/// `#[inline(always)]`, so that inside an AVX-512 or AVX2 version of its caller
/// (`simd::multiversioned!`, the sampled TUO rollout) the lanes run in that version's vector
/// registers without a call.
#[inline(always)]
pub fn philox_many(key: [u32; 2], ctr: &[[u32; 4]], out: &mut [[u32; 4]]) {
    assert_eq!(ctr.len(), out.len(), "one output block per counter");
    for (cs, os) in ctr.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let mut soa = [[0u32; LANES]; 4];
        for (l, c) in cs.iter().enumerate() {
            for w in 0..4 {
                soa[w][l] = c[w];
            }
        }
        let r = philox_lanes(soa, key);
        for (l, o) in os.iter_mut().enumerate() {
            *o = [r[0][l], r[1][l], r[2][l], r[3][l]];
        }
    }
}

/// What a block of random numbers is for; the stream id sits in the top byte of `c3`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Stream {
    /// Process and measurement noise of one step of a sampled rollout.
    RolloutStep = 0,
    /// The truth drawn from the belief `N(x̂, P)` at the start of a sampled rollout.
    RolloutInit = 1,
    /// CE candidate sampling (uniform in iteration 0, normal later).
    CeSample = 2,
    /// Truth process and measurement noise of the simulated mission.
    MissionNoise = 3,
    /// The true landmark positions.
    Landmarks = 4,
}

/// The largest sector, iteration, sample or step index that fits its 16-bit counter field.
pub const MAX_FIELD: u32 = 0xFFFF;
/// The largest block index that fits the 24-bit block field.
pub const MAX_BLOCK: u32 = 0x00FF_FFFF;
/// Where the upper 16-bit field of a counter word starts (`sector`, `sample`).
pub const FIELD_SHIFT: u32 = 16;
/// Where the stream starts in counter word `c3` (above the 24-bit block).
pub const STREAM_SHIFT: u32 = 24;
/// The bits dropped from a word to keep the top 24 of a uniform (exact in `f32`).
pub const UNIFORM_SHIFT: u32 = 8;

/// Splits a 64-bit seed into the Philox key.
#[inline]
pub fn key_of(seed: u64) -> [u32; 2] {
    [seed as u32, (seed >> 32) as u32]
}

/// One tuple `(seed, sector, iteration, candidate, sample, step)` of the counter layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tuple {
    /// Philox key, from the run seed.
    pub key: [u32; 2],
    /// Word `c0`: candidate (or global step for mission noise).
    pub c0: u32,
    /// Word `c1`: `sector << 16 | iteration`.
    pub c1: u32,
    /// Word `c2`: `sample << 16 | step`.
    pub c2: u32,
}

impl Tuple {
    /// The tuple of one rollout step. Fields above 16 bits are a caller error (validated in
    /// the configuration); they are masked here so a bug cannot alias silently into `c0`.
    #[inline]
    pub fn new(
        seed: u64,
        sector: u32,
        iteration: u32,
        candidate: u32,
        sample: u32,
        step: u32,
    ) -> Self {
        debug_assert!(sector <= MAX_FIELD && iteration <= MAX_FIELD);
        debug_assert!(sample <= MAX_FIELD && step <= MAX_FIELD);
        Tuple {
            key: key_of(seed),
            c0: candidate,
            c1: (sector & MAX_FIELD) << FIELD_SHIFT | (iteration & MAX_FIELD),
            c2: (sample & MAX_FIELD) << FIELD_SHIFT | (step & MAX_FIELD),
        }
    }

    /// The Philox counter of `block` in `stream` (what [`Tuple::block`] runs).
    #[inline]
    pub fn counter(&self, stream: Stream, block: u32) -> [u32; 4] {
        debug_assert!(block <= MAX_BLOCK);
        [
            self.c0,
            self.c1,
            self.c2,
            (stream as u32) << STREAM_SHIFT | (block & MAX_BLOCK),
        ]
    }

    /// The four raw words of `block` in `stream`.
    pub fn block(&self, stream: Stream, block: u32) -> [u32; 4] {
        philox4x32_10(self.counter(stream, block), self.key)
    }

    /// The four normals of `block` in `stream`.
    pub fn normals(&self, stream: Stream, block: u32) -> [f32; 4] {
        box_muller(self.block(stream, block))
    }

    /// The four uniforms in `[0, 1)` of `block` in `stream`.
    pub fn uniforms(&self, stream: Stream, block: u32) -> [f32; 4] {
        self.block(stream, block).map(uniform_co)
    }
}

/// `2⁻²⁴`.
pub const TWO_M24: f32 = 1.0 / 16_777_216.0;

/// Uniform in `[0, 1)` from the top 24 bits of a word (exact in `f32`).
#[inline]
pub fn uniform_co(w: u32) -> f32 {
    (w >> UNIFORM_SHIFT) as f32 * TWO_M24
}

/// Uniform in `(0, 1]` from the top 24 bits of a word (exact in `f32`; never 0, so `ln` is finite).
#[inline]
pub fn uniform_oc(w: u32) -> f32 {
    ((w >> UNIFORM_SHIFT) + 1) as f32 * TWO_M24
}

/// Box-Muller in `f32`: four standard normals from four words (see the module docs).
pub fn box_muller(w: [u32; 4]) -> [f32; 4] {
    let pair = |a: u32, b: u32| {
        let rho = (-2.0f32 * math::ln(uniform_oc(a))).sqrt();
        let ang = std::f32::consts::TAU * uniform_co(b);
        (rho * math::cos(ang), rho * math::sin(ang))
    };
    let (n0, n1) = pair(w[0], w[1]);
    let (n2, n3) = pair(w[2], w[3]);
    [n0, n1, n2, n3]
}

/// The first normal of [`box_muller`] alone (`n0`, from the words `w0, w1`), with the same
/// operations: for a block of which only lane 0 is used.
pub fn box_muller_first(w0: u32, w1: u32) -> f32 {
    let rho = (-2.0f32 * math::ln(uniform_oc(w0))).sqrt();
    let ang = std::f32::consts::TAU * uniform_co(w1);
    rho * math::cos(ang)
}

/// A lazily filled run of normals of one tuple and stream: normal `j` is lane `j % 4` of block
/// `j / 4`. Blocks are computed once each, in any access order.
pub struct NormalRun {
    tuple: Tuple,
    stream: Stream,
    cached_block: u32,
    cached: [f32; 4],
}

impl NormalRun {
    /// A run over `stream` of `tuple`.
    pub fn new(tuple: Tuple, stream: Stream) -> Self {
        NormalRun {
            tuple,
            stream,
            cached_block: u32::MAX,
            cached: [0.0; 4],
        }
    }

    /// Normal number `j` of the run.
    pub fn get(&mut self, j: u32) -> f32 {
        let b = j / 4;
        if b != self.cached_block {
            self.cached = self.tuple.normals(self.stream, b);
            self.cached_block = b;
        }
        self.cached[(j % 4) as usize]
    }
}

/// A Philox4x32-10 stream as a [`rand_core`] generator, so that the project's random numbers
/// can feed `rand`'s and `rand_distr`'s distributions (`rng.sample(rand_distr::Gamma::new(..)?)`).
///
/// Block `k` of the stream is `philox4x32_10(counter + k, key)`, its four words handed out in
/// order (`next_u64` joins two: the first is the low half). The counter is a 128-bit integer
/// with word `c3` the least significant, so from [`PhiloxRng::from_tuple`] block `k < 2²⁴` is
/// exactly [`Tuple::block`]`(stream, k)`: the stream of a tuple, as the rollouts read it.
/// [`rand_core::SeedableRng::seed_from_u64`] keys the stream by a run seed ([`key_of`]) at
/// counter zero; `from_seed` takes the key (8 bytes) and the counter (16 bytes, `c0` first),
/// each word little-endian.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PhiloxRng {
    key: [u32; 2],
    /// The counter of the next block.
    ctr: [u32; 4],
    /// The current block's words and how many of them were handed out (4: none left).
    words: [u32; 4],
    used: usize,
}

impl PhiloxRng {
    /// The stream under `key` from counter `ctr` on.
    pub fn new(key: [u32; 2], ctr: [u32; 4]) -> Self {
        PhiloxRng {
            key,
            ctr,
            words: [0; 4],
            used: 4,
        }
    }

    /// The stream of `tuple` in `stream` from block 0 on (see the type's docs).
    pub fn from_tuple(tuple: &Tuple, stream: Stream) -> Self {
        Self::new(tuple.key, tuple.counter(stream, 0))
    }

    /// The counter of the next block (for resuming the stream with [`PhiloxRng::new`]; words
    /// of the current block not yet handed out are dropped then).
    pub fn counter(&self) -> [u32; 4] {
        self.ctr
    }

    fn refill(&mut self) {
        self.words = philox4x32_10(self.ctr, self.key);
        self.used = 0;
        // 128-bit increment, `c3` least significant (wraps after 2¹²⁸ blocks).
        for w in (0..4).rev() {
            let (v, carry) = self.ctr[w].overflowing_add(1);
            self.ctr[w] = v;
            if !carry {
                break;
            }
        }
    }
}

impl rand_core::RngCore for PhiloxRng {
    fn next_u32(&mut self) -> u32 {
        if self.used == 4 {
            self.refill();
        }
        self.used += 1;
        self.words[self.used - 1]
    }

    fn next_u64(&mut self) -> u64 {
        let lo = self.next_u32();
        let hi = self.next_u32();
        u64::from(hi) << 32 | u64::from(lo)
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        for chunk in dst.chunks_mut(4) {
            let w = self.next_u32().to_le_bytes();
            chunk.copy_from_slice(&w[..chunk.len()]);
        }
    }
}

impl rand_core::SeedableRng for PhiloxRng {
    /// The key (8 bytes), then the counter (16 bytes, `c0` first), little-endian words.
    type Seed = [u8; 24];

    fn from_seed(seed: [u8; 24]) -> Self {
        let word = |i: usize| u32::from_le_bytes(seed[4 * i..4 * i + 4].try_into().expect("4"));
        Self::new([word(0), word(1)], [word(2), word(3), word(4), word(5)])
    }

    /// The stream of run seed `state` ([`key_of`]) from counter zero.
    fn seed_from_u64(state: u64) -> Self {
        Self::new(key_of(state), [0; 4])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three `philox4x32 10` lines of Random123's `kat_vectors`.
    #[test]
    fn philox_known_answers() {
        assert_eq!(
            philox4x32_10([0, 0, 0, 0], [0, 0]),
            [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]
        );
        assert_eq!(
            philox4x32_10([u32::MAX; 4], [u32::MAX; 2]),
            [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]
        );
        assert_eq!(
            philox4x32_10(
                [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
                [0xa4093822, 0x299f31d0]
            ),
            [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
        );
    }

    #[test]
    fn uniform_map_ends() {
        assert_eq!(uniform_co(0), 0.0);
        assert_eq!(uniform_co(u32::MAX), 1.0 - TWO_M24);
        assert_eq!(uniform_oc(0), TWO_M24);
        assert_eq!(uniform_oc(u32::MAX), 1.0);
        // Box-Muller at u1 = 1 gives exactly zero radius, at the smallest u1 a finite tail.
        assert_eq!(box_muller([u32::MAX, 0, u32::MAX, 0]), [0.0; 4]);
        let tail = box_muller([0, 0, 0, 0]);
        assert!(
            tail[0].is_finite() && tail[0] > 5.7 && tail[0] < 5.8,
            "{tail:?}"
        );
    }

    /// Moments of 400,000 normals: mean within 5 standard errors of 0, variance of 1, and the
    /// fraction beyond 1.96 within 5 standard errors of 5%.
    #[test]
    fn normals_have_standard_moments() {
        let t = Tuple::new(42, 3, 1, 7, 0, 0);
        let (mut s1, mut s2, mut tail) = (0.0f64, 0.0f64, 0usize);
        let count = 100_000u32;
        for b in 0..count {
            for x in t.normals(Stream::RolloutStep, b) {
                let x = f64::from(x);
                s1 += x;
                s2 += x * x;
                tail += usize::from(x.abs() > 1.959_964);
            }
        }
        let n = f64::from(4 * count);
        let mean = s1 / n;
        let var = s2 / n - mean * mean;
        assert!(mean.abs() < 5.0 / n.sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / n).sqrt(), "variance {var}");
        let p = tail as f64 / n;
        assert!(
            (p - 0.05).abs() < 5.0 * (0.05 * 0.95 / n).sqrt(),
            "tail fraction {p}"
        );
    }

    /// The lane-parallel generator and the first-normal shortcut give the scalar bits, for
    /// counter runs that are not a multiple of the lane count.
    #[test]
    fn batched_philox_equals_scalar() {
        let t = Tuple::new(0x1234_5678_9abc, 7, 3, 911, 5, 42);
        for count in [1usize, 7, 8, 9, 15, 16, 17, 24, 31, 32, 33, 101] {
            let ctr: Vec<[u32; 4]> = (0..count as u32)
                .map(|b| t.counter(Stream::RolloutInit, b * 3 + 1))
                .collect();
            let mut out = vec![[0u32; 4]; count];
            philox_many(t.key, &ctr, &mut out);
            for (c, o) in ctr.iter().zip(&out) {
                assert_eq!(*o, philox4x32_10(*c, t.key));
                assert_eq!(
                    box_muller_first(o[0], o[1]).to_bits(),
                    box_muller(*o)[0].to_bits()
                );
            }
        }
    }

    #[test]
    fn tuples_are_distinct_streams() {
        let a = Tuple::new(1, 0, 0, 0, 0, 1);
        let b = Tuple::new(1, 0, 0, 0, 1, 0);
        assert_ne!(
            a.block(Stream::RolloutStep, 0),
            b.block(Stream::RolloutStep, 0)
        );
        assert_ne!(
            a.block(Stream::RolloutStep, 0),
            a.block(Stream::RolloutInit, 0)
        );
        let mut run = NormalRun::new(a, Stream::RolloutStep);
        let direct = a.normals(Stream::RolloutStep, 2);
        assert_eq!(run.get(9), direct[1]);
        assert_eq!(run.get(0), a.normals(Stream::RolloutStep, 0)[0]);
    }
    /// The generator hands out Philox blocks word by word, counts with `c3` lowest (carries
    /// included), follows a tuple's stream block by block, and its seeds mean what they say.
    #[test]
    fn rng_core_stream_is_the_philox_stream() {
        use rand::Rng;
        use rand_core::{RngCore, SeedableRng};
        let key = [0xa409_3822, 0x299f_31d0];
        let mut g = PhiloxRng::new(key, [1, 2, 3, u32::MAX]);
        let b0 = philox4x32_10([1, 2, 3, u32::MAX], key);
        let b1 = philox4x32_10([1, 2, 4, 0], key);
        let words: Vec<u32> = (0..8).map(|_| g.next_u32()).collect();
        assert_eq!(words, [b0, b1].concat());
        assert_eq!(g.counter(), [1, 2, 4, 1]);
        let mut g = PhiloxRng::new([0; 2], [u32::MAX; 4]);
        g.next_u32();
        assert_eq!(g.counter(), [0; 4], "wraps after 2^128 blocks");

        let t = Tuple::new(42, 3, 7, 11, 2, 19);
        let mut g = PhiloxRng::from_tuple(&t, Stream::RolloutStep);
        for k in 0..3 {
            let b = t.block(Stream::RolloutStep, k);
            let lo = g.next_u64();
            let hi = g.next_u64();
            assert_eq!(lo, u64::from(b[1]) << 32 | u64::from(b[0]));
            assert_eq!(hi, u64::from(b[3]) << 32 | u64::from(b[2]));
        }

        let mut g = PhiloxRng::seed_from_u64(0x0123_4567_89ab_cdef);
        assert_eq!(
            g.next_u32(),
            philox4x32_10([0; 4], key_of(0x0123_4567_89ab_cdef))[0]
        );
        let mut seed = [0u8; 24];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = i as u8;
        }
        let mut g = PhiloxRng::from_seed(seed);
        assert_eq!(g.key, [0x0302_0100, 0x0706_0504]);
        assert_eq!(
            g.counter(),
            [0x0b0a_0908, 0x0f0e_0d0c, 0x1312_1110, 0x1716_1514]
        );
        let mut bytes = [0u8; 7];
        let mut h = g.clone();
        g.fill_bytes(&mut bytes);
        let (w0, w1) = (h.next_u32().to_le_bytes(), h.next_u32().to_le_bytes());
        assert_eq!(bytes[..4], w0);
        assert_eq!(bytes[4..], w1[..3]);

        // Through `rand`'s distributions: uniforms in [0, 1) with mean 1/2 and variance 1/12.
        let mut g = PhiloxRng::seed_from_u64(9);
        let n = 100_000;
        let xs: Vec<f64> = (0..n).map(|_| g.random::<f64>()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!(xs.iter().all(|x| (0.0..1.0).contains(x)));
        assert!(
            (mean - 0.5).abs() < 5.0 * (1.0 / 12.0 / n as f64).sqrt(),
            "{mean}"
        );
        assert!((var - 1.0 / 12.0).abs() < 1e-3, "{var}");
    }
}

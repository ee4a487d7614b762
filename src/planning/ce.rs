//! The cross-entropy method (paper Section II, V.iii; MODEL.md §8), generic over the cost.
//!
//! Iteration 0 samples each entry uniformly within the bounds; later iterations sample
//! `N(μ, diag(σ²))` clamped to the bounds. The candidates are sorted by cost (ties by index);
//! the elite set is the best `⌈ρN⌉` of them that are feasible (finite cost), and μ, σ are
//! refitted as their mean and (population) standard deviation. It stops after `iterations`
//! iterations, or once no entry of μ and σ moved by `tolerance` or more between two refits.
//! An iteration without a feasible candidate keeps μ and σ.
//!
//! A warm start ([`WarmStart`], the iCEM recipe of Pinneri et al., 2020) replaces iteration 0's
//! uniform draws by `N(μ₀, diag(σ₀²))` and puts the kept elites of a previous plan into the
//! first rows of iteration 0's batch. With `noise_beta > 0` the Gaussian draws are coloured
//! along the box axis ([`coloured_factor`]); `noise_beta = 0` draws today's white noise, bit
//! for bit.
//!
//! Costs are reached only through [`BatchCost`], one call per iteration, so a parallel or GPU
//! evaluator serves the planner unchanged. Observers see every iteration.

use crate::error::{Error, Result};
use crate::math;
use crate::rng::{Stream, Tuple};

/// A cost over batches of candidates: what the CE method minimises.
pub trait BatchCost {
    /// Writes the cost of each row of `candidates` (`costs.len()` rows of the problem's
    /// dimension) into `costs`; infeasible rows get `+∞`.
    fn cost_batch(&mut self, iteration: u32, candidates: &[f64], costs: &mut [f64]) -> Result<()>;
}

/// Settings of one minimisation.
#[derive(Clone, Debug, PartialEq)]
pub struct CeSettings {
    /// Candidates per iteration `N`.
    pub candidates: usize,
    /// Largest number of iterations.
    pub iterations: u32,
    /// Elite fraction `ρ ∈ (0, 1]`.
    pub elite_fraction: f64,
    /// Convergence tolerance on μ and σ (absolute).
    pub tolerance: f64,
    /// Lower bounds, one per dimension.
    pub lower: Vec<f64>,
    /// Upper bounds, one per dimension.
    pub upper: Vec<f64>,
    /// Seed of the candidate draws.
    pub seed: u64,
    /// Sector index in the random-number key (any tag for other problems).
    pub sector: u32,
    /// Added to the iteration index in the random-number key and in the calls of
    /// [`BatchCost::cost_batch`] (0 for a sector's first plan; replans key their iterations
    /// apart).
    pub key_offset: u32,
    /// Power-spectrum exponent β of the Gaussian draws along the dimension axis (0: white).
    pub noise_beta: f64,
    /// Where iteration 0 starts (`None`: uniform within the bounds).
    pub warm: Option<WarmStart>,
}

/// A warm start: iteration 0 samples `N(μ, diag(σ²))` clamped to the bounds, its first
/// `elites.len()` rows replaced by `elites` (clamped to the bounds).
#[derive(Clone, Debug, PartialEq)]
pub struct WarmStart {
    /// Starting mean, one per dimension.
    pub mu: Vec<f64>,
    /// Starting standard deviation, one per dimension.
    pub sigma: Vec<f64>,
    /// Candidates put first into iteration 0's batch, best first (at most `candidates`).
    pub elites: Vec<Vec<f64>>,
}

/// The record of one iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct CeIteration {
    /// Iteration index, from 0.
    pub iteration: u32,
    /// All costs of the iteration, ascending (`+∞` last).
    pub sorted_costs: Vec<f64>,
    /// Candidates with a finite cost.
    pub feasible: usize,
    /// Size of the elite set actually used.
    pub elites: usize,
    /// Elite threshold: the largest elite cost (`NaN` when no elite).
    pub threshold: f64,
    /// μ after this iteration's refit.
    pub mu: Vec<f64>,
    /// σ after this iteration's refit.
    pub sigma: Vec<f64>,
    /// Best cost seen so far, this iteration included.
    pub best_cost: f64,
}

/// The result of a minimisation.
#[derive(Clone, Debug, PartialEq)]
pub struct CeOutcome {
    /// Best candidate seen in any iteration (`None` if none was feasible).
    pub best: Option<Vec<f64>>,
    /// Its cost (`+∞` if none).
    pub best_cost: f64,
    /// One record per iteration run.
    pub history: Vec<CeIteration>,
    /// Whether the tolerance stopped it before the iteration limit.
    pub converged: bool,
    /// The best candidate first, then the last iteration's elites (best first, the best
    /// itself left out): what a warm start keeps.
    pub elites: Vec<Vec<f64>>,
}

/// Sees the minimiser's progress; every hook defaults to nothing.
pub trait CeObserver {
    /// After each iteration's refit.
    fn observe_iter(&mut self, _record: &CeIteration) {}
}

impl CeObserver for () {}

impl CeSettings {
    /// Checks the settings; the message names what is wrong.
    pub fn validate(&self) -> Result<()> {
        if self.candidates < 2 {
            return Err(Error::invalid("candidates", self.candidates, "at least 2"));
        }
        if self.iterations == 0 || self.iterations > crate::rng::MAX_FIELD - 1 {
            return Err(Error::invalid("iterations", self.iterations, "1 to 65534"));
        }
        if !(self.elite_fraction > 0.0 && self.elite_fraction <= 1.0) {
            return Err(Error::invalid(
                "elite_fraction",
                self.elite_fraction,
                "0 < elite_fraction <= 1",
            ));
        }
        if self.lower.is_empty() || self.lower.len() != self.upper.len() || self.lower.len() > 64 {
            return Err(Error::invalid(
                "bounds",
                self.lower.len(),
                "lower and upper of equal length, 1 to 64",
            ));
        }
        if self
            .lower
            .iter()
            .zip(&self.upper)
            .any(|(l, u)| !(l.is_finite() && u.is_finite() && l < u))
        {
            return Err(Error::invalid(
                "bounds",
                format!("{:?}..{:?}", self.lower, self.upper),
                "finite, lower < upper",
            ));
        }
        if self.key_offset > crate::rng::MAX_FIELD - self.iterations {
            return Err(Error::invalid(
                "key_offset",
                self.key_offset,
                "key_offset + iterations <= 65535",
            ));
        }
        if !(self.noise_beta.is_finite() && self.noise_beta >= 0.0) {
            return Err(Error::invalid(
                "noise_beta",
                self.noise_beta,
                "finite, >= 0",
            ));
        }
        if let Some(w) = &self.warm {
            let m = self.lower.len();
            if w.mu.len() != m
                || w.sigma.len() != m
                || w.elites.len() > self.candidates
                || w.elites.iter().any(|e| e.len() != m)
                || w.mu.iter().chain(&w.sigma).any(|v| !v.is_finite())
            {
                return Err(Error::invalid(
                    "warm start",
                    format!("{} μ, {} σ, {} elites", w.mu.len(), w.sigma.len(), w.elites.len()),
                    "finite μ and σ of the problem's dimension, at most `candidates` elites of that dimension",
                ));
            }
        }
        Ok(())
    }

    /// Elite count `⌈ρN⌉` ([`elite_count`]).
    pub fn elite_count(&self) -> usize {
        elite_count(self.elite_fraction, self.candidates)
    }

    /// Draws iteration `iteration`'s candidates, row-major, from `(μ, σ)` (uniform when
    /// `iteration == 0` and there is no warm start). Entry `d` of candidate `c` is lane `d % 4`
    /// of block `d / 4` of the tuple `(seed, sector, key_offset + iteration, c, 0, 0)` in
    /// [`Stream::CeSample`]. With `noise_beta > 0` the normals `w` of a row are coloured
    /// first, `z = L w` with `L` = [`coloured_factor`].
    pub fn sample(&self, iteration: u32, mu: &[f64], sigma: &[f64], out: &mut [f64]) {
        let m = self.lower.len();
        let uniform = iteration == 0 && self.warm.is_none();
        let colour =
            (!uniform && self.noise_beta > 0.0).then(|| coloured_factor(m, self.noise_beta));
        let mut white = vec![0.0f64; m];
        for (c, row) in out.chunks_exact_mut(m).enumerate() {
            let t = Tuple::new(
                self.seed,
                self.sector,
                self.key_offset + iteration,
                c as u32,
                0,
                0,
            );
            for (b, chunk) in row.chunks_mut(4).enumerate() {
                let words = t.block(Stream::CeSample, b as u32);
                if uniform {
                    let u = words.map(crate::rng::uniform_co);
                    for (l, v) in chunk.iter_mut().enumerate() {
                        let d = 4 * b + l;
                        *v = self.lower[d] + (self.upper[d] - self.lower[d]) * f64::from(u[l]);
                    }
                } else {
                    let z = crate::rng::box_muller(words);
                    for (l, v) in chunk.iter_mut().enumerate() {
                        let d = 4 * b + l;
                        white[d] = f64::from(z[l]);
                        if colour.is_none() {
                            *v = (mu[d] + sigma[d] * f64::from(z[l]))
                                .clamp(self.lower[d], self.upper[d]);
                        }
                    }
                }
            }
            if let Some(l) = &colour {
                for (d, v) in row.iter_mut().enumerate() {
                    let z: f64 = (0..=d).map(|j| l[d * m + j] * white[j]).sum();
                    *v = (mu[d] + sigma[d] * z).clamp(self.lower[d], self.upper[d]);
                }
            }
        }
    }
}

/// The lower Cholesky factor `L` (row-major `m × m`) of the correlation matrix of `1/f^β`
/// noise over `m` equally spaced points: the Toeplitz matrix `R_ij = r(|i−j|) / r(0)` with
/// `r(τ) = Σ_{k=0}^{2m−1} S_k cos(π k τ / m)`, the spectrum `S_k = f_k^{−β}` sampled at the
/// frequencies `f_k = min(k, 2m−k) / (2m)` of a grid twice as long as the horizon (so that
/// the two ends are not tied together as on a circle), `S_0 = S_1` (the DC term takes the lowest
/// frequency's power, as in Timmer and König's method). `R` is a covariance (a non-negative
/// sum of cosines) with unit diagonal, so `z = L w`, `w ~ N(0, I)`, has exactly unit variance in
/// every dimension and, for `β > 0`, positive correlation between neighbours. At `β = 0` the
/// spectrum is flat and `R = I` (up to rounding; [`CeSettings::sample`] never calls this
/// at `β = 0`, so white noise is today's bits).
pub fn coloured_factor(m: usize, beta: f64) -> Vec<f64> {
    let len = 2 * m;
    let power = |k: usize| {
        let f = (k.min(len - k).max(1)) as f64 / len as f64;
        math::powf(f, -beta)
    };
    let r: Vec<f64> = (0..m)
        .map(|tau| {
            (0..len)
                .map(|k| power(k) * math::cos(std::f64::consts::PI * (k * tau) as f64 / m as f64))
                .sum::<f64>()
        })
        .collect();
    let corr = nalgebra::DMatrix::from_fn(m, m, |i, j| r[i.abs_diff(j)] / r[0]);
    // Semi-definite at large β and m (the spectrum dominated by a few low frequencies): the
    // same jitter ladder as the belief's factor, then the rows renormalised to unit variance.
    let mut factor = None;
    for jitter in [0.0, 1e-12, 1e-9, 1e-6] {
        let a = &corr + nalgebra::DMatrix::identity(m, m) * jitter;
        if let Some(c) = a.cholesky() {
            factor = Some(c.l());
            break;
        }
    }
    let l = factor.unwrap_or_else(|| nalgebra::DMatrix::identity(m, m));
    let mut out = vec![0.0; m * m];
    for i in 0..m {
        let norm = (0..=i).map(|j| l[(i, j)] * l[(i, j)]).sum::<f64>().sqrt();
        for j in 0..=i {
            out[i * m + j] = l[(i, j)] / norm;
        }
    }
    out
}

/// Elite count `⌈ρN⌉` of `candidates` candidates at elite fraction `fraction` (at least 1, at
/// most `candidates`).
pub fn elite_count(fraction: f64, candidates: usize) -> usize {
    ((fraction * candidates as f64).ceil() as usize).clamp(1, candidates.max(1))
}

/// The elite set of one CE iteration: the indices of the `count` lowest costs, best first, ties
/// broken by the lower index (a total order, so the set never depends on the sort), infeasible
/// costs (`inf`, `NaN`) left out.
pub fn elites(costs: &[f64], count: usize) -> Vec<usize> {
    elites_into(costs, count, &mut Vec::with_capacity(costs.len()))
}

/// [`elites`] with `order` as scratch (all indices, ranked).
fn elites_into(costs: &[f64], count: usize, order: &mut Vec<usize>) -> Vec<usize> {
    order.clear();
    order.extend(0..costs.len());
    order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]).then(a.cmp(&b)));
    order
        .iter()
        .copied()
        .take(count)
        .filter(|&i| costs[i].is_finite())
        .collect()
}

/// Minimises `cost` with the CE method. A stop request ([`crate::interrupt`]) ends it with
/// [`crate::Error::Interrupted`] before the next iteration.
pub fn minimise(
    settings: &CeSettings,
    cost: &mut dyn BatchCost,
    observer: &mut dyn CeObserver,
) -> Result<CeOutcome> {
    settings.validate()?;
    let m = settings.lower.len();
    let n = settings.candidates;
    let ne = settings.elite_count();
    // The uniform's moments, so that the first refit is compared with something meaningful.
    let (mut mu, mut sigma) = match &settings.warm {
        Some(w) => (w.mu.clone(), w.sigma.clone()),
        None => cold_moments(&settings.lower, &settings.upper),
    };
    let mut candidates = vec![0.0; n * m];
    let mut costs = vec![0.0; n];
    let mut order: Vec<usize> = Vec::with_capacity(n);
    let mut best: Option<Vec<f64>> = None;
    let mut best_cost = f64::INFINITY;
    let mut history = Vec::new();
    let mut converged = false;
    let mut last_elites: Vec<Vec<f64>> = Vec::new();
    for iteration in 0..settings.iterations {
        // A safe point: nothing of this plan has been handed out yet.
        crate::interrupt::check()?;
        settings.sample(iteration, &mu, &sigma, &mut candidates);
        if iteration == 0 {
            if let Some(w) = &settings.warm {
                for (row, elite) in candidates.chunks_exact_mut(m).zip(&w.elites) {
                    for (d, (v, e)) in row.iter_mut().zip(elite).enumerate() {
                        *v = e.clamp(settings.lower[d], settings.upper[d]);
                    }
                }
            }
        }
        cost.cost_batch(settings.key_offset + iteration, &candidates, &mut costs)?;
        for c in costs.iter_mut() {
            if c.is_nan() {
                *c = f64::INFINITY;
            }
        }
        let feasible = costs.iter().filter(|c| c.is_finite()).count();
        let elite = elites_into(&costs, ne, &mut order);
        if let Some(&first) = elite.first() {
            if costs[first] < best_cost {
                best_cost = costs[first];
                best = Some(candidates[first * m..(first + 1) * m].to_vec());
            }
        }
        last_elites.clear();
        last_elites.extend(
            elite
                .iter()
                .map(|&i| candidates[i * m..(i + 1) * m].to_vec()),
        );
        let (old_mu, old_sigma) = (mu.clone(), sigma.clone());
        if !elite.is_empty() {
            let k = elite.len() as f64;
            for d in 0..m {
                let mean = elite.iter().map(|&i| candidates[i * m + d]).sum::<f64>() / k;
                let var = elite
                    .iter()
                    .map(|&i| (candidates[i * m + d] - mean).powi(2))
                    .sum::<f64>()
                    / k;
                mu[d] = mean;
                sigma[d] = var.sqrt();
            }
        }
        let record = CeIteration {
            iteration,
            sorted_costs: order.iter().map(|&i| costs[i]).collect(),
            feasible,
            elites: elite.len(),
            threshold: elite.last().map_or(f64::NAN, |&i| costs[i]),
            mu: mu.clone(),
            sigma: sigma.clone(),
            best_cost,
        };
        observer.observe_iter(&record);
        history.push(record);
        let moved = old_mu
            .iter()
            .zip(&mu)
            .chain(old_sigma.iter().zip(&sigma))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if iteration > 0 && moved < settings.tolerance {
            converged = true;
            break;
        }
    }
    let mut elites: Vec<Vec<f64>> = best.iter().cloned().collect();
    elites.extend(last_elites.into_iter().filter(|e| Some(e) != best.as_ref()));
    Ok(CeOutcome {
        best,
        best_cost,
        history,
        converged,
        elites,
    })
}

/// The uniform distribution's moments within the bounds: the cold start's μ and σ (what the
/// first refit is compared with, and the σ a warm start gives entries it knows nothing of).
pub fn cold_moments(lower: &[f64], upper: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mu = lower
        .iter()
        .zip(upper)
        .map(|(l, u)| 0.5 * (l + u))
        .collect();
    let sigma = lower
        .iter()
        .zip(upper)
        .map(|(l, u)| (u - l) / 12f64.sqrt())
        .collect();
    (mu, sigma)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A shifted 5-D quadratic-plus-cosine function with its minimum 0 at `OPT`, and an
    /// infeasible half-space `x₀ > 0.9`.
    struct Bowl {
        evaluated_infeasible: bool,
    }
    const OPT: [f64; 5] = [0.5, -0.3, 0.2, -0.7, 0.05];

    fn bowl(x: &[f64]) -> f64 {
        x.iter()
            .zip(OPT)
            .map(|(v, o)| (v - o).powi(2) + 0.1 * (1.0 - math::cos(5.0 * (v - o))))
            .sum()
    }

    impl BatchCost for Bowl {
        fn cost_batch(&mut self, _it: u32, candidates: &[f64], costs: &mut [f64]) -> Result<()> {
            for (row, c) in candidates.chunks(5).zip(costs.iter_mut()) {
                *c = if row[0] > 0.9 {
                    self.evaluated_infeasible = true;
                    f64::INFINITY
                } else {
                    bowl(row)
                };
            }
            Ok(())
        }
    }

    struct Checker {
        lower: f64,
        upper: f64,
    }
    impl CeObserver for Checker {
        fn observe_iter(&mut self, r: &CeIteration) {
            assert!(
                r.threshold.is_nan() || r.threshold.is_finite(),
                "an infinite cost entered the elite set"
            );
            assert!(r.mu.iter().all(|&m| m >= self.lower && m <= self.upper));
            assert!(r.sorted_costs.windows(2).all(|w| w[0] <= w[1]));
        }
    }

    fn settings() -> CeSettings {
        CeSettings {
            candidates: 400,
            iterations: 60,
            elite_fraction: 0.1,
            tolerance: 1e-6,
            lower: vec![-1.0; 5],
            upper: vec![1.0; 5],
            seed: 11,
            sector: 0,
            key_offset: 0,
            noise_beta: 0.0,
            warm: None,
        }
    }

    #[test]
    fn reaches_the_known_optimum_of_a_bounded_5d_function() {
        let s = settings();
        let mut f = Bowl {
            evaluated_infeasible: false,
        };
        let out = minimise(
            &s,
            &mut f,
            &mut Checker {
                lower: -1.0,
                upper: 1.0,
            },
        )
        .unwrap();
        let best = out.best.unwrap();
        for (b, o) in best.iter().zip(OPT) {
            assert!((b - o).abs() < 1e-2, "{best:?}");
        }
        assert!(out.best_cost < 1e-3, "{}", out.best_cost);
        assert!(
            f.evaluated_infeasible,
            "the test must exercise infeasible candidates"
        );
    }

    /// With the optimum outside the bounds, the best candidate sits on the bound and no
    /// candidate ever leaves the box.
    #[test]
    fn respects_the_bounds_and_finds_the_constrained_optimum() {
        struct Outside;
        impl BatchCost for Outside {
            fn cost_batch(
                &mut self,
                _it: u32,
                candidates: &[f64],
                costs: &mut [f64],
            ) -> Result<()> {
                for (row, c) in candidates.chunks(5).zip(costs.iter_mut()) {
                    assert!(
                        row.iter().all(|v| (-1.0..=1.0).contains(v)),
                        "{row:?} out of bounds"
                    );
                    *c = row.iter().map(|v| (v - 3.0).powi(2)).sum();
                }
                Ok(())
            }
        }
        let out = minimise(&settings(), &mut Outside, &mut ()).unwrap();
        assert!(out.best.unwrap().iter().all(|&v| v > 0.999));
    }

    /// Only 3 of 400 candidates feasible at first: the elites are those 3, never an infinite one.
    #[test]
    fn never_lets_an_infeasible_candidate_into_the_elite_set() {
        struct Sparse;
        impl BatchCost for Sparse {
            fn cost_batch(
                &mut self,
                _it: u32,
                candidates: &[f64],
                costs: &mut [f64],
            ) -> Result<()> {
                for (row, c) in candidates.chunks(5).zip(costs.iter_mut()) {
                    *c = if row.iter().all(|v| *v > 0.3) {
                        -row.iter().sum::<f64>()
                    } else {
                        f64::INFINITY
                    };
                }
                Ok(())
            }
        }
        let out = minimise(
            &settings(),
            &mut Sparse,
            &mut Checker {
                lower: -1.0,
                upper: 1.0,
            },
        )
        .unwrap();
        let first = &out.history[0];
        assert!(
            first.elites <= first.feasible && first.elites < 40,
            "{} elites of {} feasible",
            first.elites,
            first.feasible
        );
        assert!(out
            .history
            .iter()
            .all(|r| r.threshold.is_nan() || r.threshold.is_finite()));
        assert!(out.best.unwrap().iter().all(|&v| v > 0.3));
    }

    #[test]
    fn sampling_is_deterministic_and_bad_settings_are_named() {
        let s = settings();
        let (mut a, mut b) = (vec![0.0; 2000], vec![0.0; 2000]);
        s.sample(3, &[0.0; 5], &[0.5; 5], &mut a);
        s.sample(3, &[0.0; 5], &[0.5; 5], &mut b);
        assert_eq!(a, b);
        let mut bad = settings();
        bad.elite_fraction = 0.0;
        assert!(minimise(
            &bad,
            &mut Bowl {
                evaluated_infeasible: false
            },
            &mut ()
        )
        .unwrap_err()
        .to_string()
        .contains("elite_fraction"));
    }

    /// `noise_beta = 0` draws exactly the white normals of the counter layout (today's bits),
    /// warm or not.
    #[test]
    fn white_noise_is_the_counter_layouts_normals_bit_for_bit() {
        let mut s = settings();
        s.candidates = 50;
        let (mu, sigma) = ([0.1, -0.2, 0.3, 0.0, 0.5], [0.2, 0.3, 0.4, 0.5, 0.6]);
        for warm in [false, true] {
            s.warm = warm.then(|| WarmStart {
                mu: mu.to_vec(),
                sigma: sigma.to_vec(),
                elites: Vec::new(),
            });
            for iteration in [0, 2] {
                if iteration == 0 && !warm {
                    continue;
                }
                let mut out = vec![0.0; 250];
                s.sample(iteration, &mu, &sigma, &mut out);
                for (c, row) in out.chunks(5).enumerate() {
                    let t = Tuple::new(11, 0, iteration, c as u32, 0, 0);
                    for (d, v) in row.iter().enumerate() {
                        let z = crate::rng::box_muller(t.block(Stream::CeSample, d as u32 / 4));
                        let want = (mu[d] + sigma[d] * f64::from(z[d % 4])).clamp(-1.0, 1.0);
                        assert_eq!(v.to_bits(), want.to_bits());
                    }
                }
            }
        }
    }

    /// Lag-`k` sample correlation and per-dimension variance of coloured draws (μ = 0, σ = 1,
    /// bounds far away).
    fn coloured_moments(m: usize, beta: f64, n: usize) -> (Vec<f64>, f64) {
        let s = CeSettings {
            candidates: n,
            lower: vec![-1e3; m],
            upper: vec![1e3; m],
            noise_beta: beta,
            seed: 42,
            ..settings()
        };
        let mut out = vec![0.0; n * m];
        s.sample(1, &vec![0.0; m], &vec![1.0; m], &mut out);
        let var: Vec<f64> = (0..m)
            .map(|d| out.chunks(m).map(|r| r[d] * r[d]).sum::<f64>() / n as f64)
            .collect();
        let lag1 = out
            .chunks(m)
            .map(|r| r.windows(2).map(|w| w[0] * w[1]).sum::<f64>())
            .sum::<f64>()
            / (n * (m - 1)) as f64;
        (var, lag1)
    }

    /// Coloured noise has unit variance in every dimension and positive lag-1 correlation.
    /// With n = 20000 draws the variance estimate of a unit normal has standard error
    /// √(2/n) = 0.01 and the mean lag-1 product at most √((1 + ρ²)/n) ≤ 0.014 (pairs of one
    /// row counted as dependent): the bounds of 0.05 are 5 and 3.5 standard errors (a fixed
    /// seed, so the test is deterministic; the bounds say its passing is not luck). The factor's correlation `(L Lᵀ)₀₁` is the expected lag-1 value.
    #[test]
    fn coloured_noise_has_unit_variance_and_positive_lag_one_correlation() {
        let n = 20_000;
        for (m, beta) in [(5, 1.0), (5, 2.0), (16, 1.0), (16, 3.0)] {
            let l = coloured_factor(m, beta);
            let rho: f64 = (0..=0).map(|j| l[j] * l[m + j]).sum();
            for i in 0..m {
                let diag: f64 = (0..=i).map(|j| l[i * m + j].powi(2)).sum();
                assert!((diag - 1.0).abs() < 1e-12, "row {i}: {diag}");
            }
            let (var, lag1) = coloured_moments(m, beta, n);
            for (d, v) in var.iter().enumerate() {
                assert!(
                    (v - 1.0).abs() < 0.05,
                    "m {m} β {beta} dim {d}: variance {v}"
                );
            }
            assert!(rho > 0.1, "m {m} β {beta}: ρ₁ {rho}");
            assert!(lag1 > 0.0, "m {m} β {beta}: lag-1 {lag1}");
            // The mean over all neighbouring pairs is near the factor's mean lag-1 correlation.
            let want: f64 = (0..m - 1)
                .map(|i| {
                    (0..=i)
                        .map(|j| l[i * m + j] * l[(i + 1) * m + j])
                        .sum::<f64>()
                })
                .sum::<f64>()
                / (m - 1) as f64;
            assert!(
                (lag1 - want).abs() < 0.05,
                "m {m} β {beta}: {lag1} vs {want}"
            );
        }
        // White noise: no correlation to speak of.
        let (_, lag1) = coloured_moments(5, 0.0, n);
        assert!(lag1.abs() < 0.05, "white lag-1 {lag1}");
        // A larger β correlates neighbours more.
        let r = |beta| coloured_factor(8, beta)[8];
        assert!(
            r(0.5) < r(1.0) && r(1.0) < r(2.0),
            "{} {} {}",
            r(0.5),
            r(1.0),
            r(2.0)
        );
    }

    /// The kept elites enter iteration 0 first, so the best is never worse than theirs.
    #[test]
    fn a_warm_start_never_returns_worse_than_its_first_elite() {
        let mut s = settings();
        s.iterations = 2;
        s.candidates = 20;
        let elite = OPT.to_vec();
        s.warm = Some(WarmStart {
            mu: vec![0.0; 5],
            sigma: vec![1.0; 5],
            elites: vec![elite.clone()],
        });
        let out = minimise(
            &s,
            &mut Bowl {
                evaluated_infeasible: false,
            },
            &mut (),
        )
        .unwrap();
        assert_eq!(out.best.unwrap(), elite);
        assert_eq!(out.best_cost, 0.0);
        assert_eq!(out.elites[0], elite);
    }
}

//! The cross-entropy method (paper Section II, V.iii; MODEL.md §8), generic over the cost.
//!
//! Iteration 0 samples each entry uniformly within the bounds; later iterations sample
//! `N(μ, diag(σ²))` clamped to the bounds. The candidates are sorted by cost (ties by index);
//! the elite set is the best `⌈ρN⌉` of them that are feasible (finite cost), and μ, σ are
//! refitted as their mean and (population) standard deviation. It stops after `iterations`
//! iterations, or once no entry of μ and σ moved by `tolerance` or more between two refits.
//! An iteration without a feasible candidate keeps μ and σ.
//!
//! Costs are reached only through [`BatchCost`], one call per iteration, so a parallel or GPU
//! evaluator serves the planner unchanged. Observers see every iteration.

use crate::error::{Error, Result};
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
        Ok(())
    }

    /// Elite count `⌈ρN⌉`.
    pub fn elite_count(&self) -> usize {
        ((self.elite_fraction * self.candidates as f64).ceil() as usize).clamp(1, self.candidates)
    }

    /// Draws iteration `iteration`'s candidates, row-major, from `(μ, σ)` (uniform when
    /// `iteration == 0`). Entry `d` of candidate `c` is lane `d % 4` of block `d / 4` of the
    /// tuple `(seed, sector, iteration, c, 0, 0)` in [`Stream::CeSample`].
    pub fn sample(&self, iteration: u32, mu: &[f64], sigma: &[f64], out: &mut [f64]) {
        let m = self.lower.len();
        for (c, row) in out.chunks_exact_mut(m).enumerate() {
            let t = Tuple::new(self.seed, self.sector, iteration, c as u32, 0, 0);
            for (b, chunk) in row.chunks_mut(4).enumerate() {
                let words = t.block(Stream::CeSample, b as u32);
                if iteration == 0 {
                    let u = words.map(crate::rng::uniform_co);
                    for (l, v) in chunk.iter_mut().enumerate() {
                        let d = 4 * b + l;
                        *v = self.lower[d] + (self.upper[d] - self.lower[d]) * f64::from(u[l]);
                    }
                } else {
                    let z = crate::rng::box_muller(words);
                    for (l, v) in chunk.iter_mut().enumerate() {
                        let d = 4 * b + l;
                        *v = (mu[d] + sigma[d] * f64::from(z[l]))
                            .clamp(self.lower[d], self.upper[d]);
                    }
                }
            }
        }
    }
}

/// Minimises `cost` with the CE method.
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
    let mut mu: Vec<f64> = settings
        .lower
        .iter()
        .zip(&settings.upper)
        .map(|(l, u)| 0.5 * (l + u))
        .collect();
    let mut sigma: Vec<f64> = settings
        .lower
        .iter()
        .zip(&settings.upper)
        .map(|(l, u)| (u - l) / 12f64.sqrt())
        .collect();
    let mut candidates = vec![0.0; n * m];
    let mut costs = vec![0.0; n];
    let mut order: Vec<usize> = (0..n).collect();
    let mut best: Option<Vec<f64>> = None;
    let mut best_cost = f64::INFINITY;
    let mut history = Vec::new();
    let mut converged = false;
    for iteration in 0..settings.iterations {
        settings.sample(iteration, &mu, &sigma, &mut candidates);
        cost.cost_batch(iteration, &candidates, &mut costs)?;
        for c in costs.iter_mut() {
            if c.is_nan() {
                *c = f64::INFINITY;
            }
        }
        order.iter_mut().enumerate().for_each(|(i, o)| *o = i);
        order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]).then(a.cmp(&b)));
        let feasible = costs.iter().filter(|c| c.is_finite()).count();
        let elite: Vec<usize> = order
            .iter()
            .copied()
            .take(ne)
            .filter(|&i| costs[i].is_finite())
            .collect();
        if let Some(&first) = elite.first() {
            if costs[first] < best_cost {
                best_cost = costs[first];
                best = Some(candidates[first * m..(first + 1) * m].to_vec());
            }
        }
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
    Ok(CeOutcome {
        best,
        best_cost,
        history,
        converged,
    })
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
            .map(|(v, o)| (v - o).powi(2) + 0.1 * (1.0 - (5.0 * (v - o)).cos()))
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
}

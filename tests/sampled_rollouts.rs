//! Sampled (Monte Carlo) rollouts against the expected rollout (MODEL.md §9).
//!
//! The mean TCM cost over K samples approaches the expected rollout's cost as K grows. Two
//! effects separate them: the Monte Carlo standard error, which falls as 1/√K, and the bias of
//! deciding visibility on sampled truths (a landmark near the edge of the field of view is seen
//! by some samples and not on the nominal path), which does not. Measured here (seed 5, the
//! first optimisation sector, K = 512):
//! - with a field of view so wide that every landmark is always seen, the gap is 0.06%
//!   (the linearisation's own bias), so the test asserts < 0.2%;
//! - with the paper's field of view the gap is 1.1% (null profile), 4.8% (a profile that turns
//!   the sensor away, leaving most landmarks at the edge) and 0.03% (a profile that keeps the
//!   target centred), so the test asserts < 7%, and that the standard error shrinks.

#![expect(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use ceslam::config::{Config, CostKind, Feasibility, RolloutMode};
use ceslam::eval::problem::{SectorData, SectorProblem};
use ceslam::eval::risk::Risk;
use ceslam::eval::rollout::{
    expected, sample_terminal, sample_terminal_reference, sampled, sampled_with, Scratch,
};
use ceslam::eval::sampled::Draws;
use ceslam::mission::{Run, Scenario};
use ceslam::model::params::Real;
use rand::{Rng, SeedableRng};

/// The belief after one recognition orbit, as a sector problem in sampled TCM mode.
fn problem(wide: bool) -> SectorProblem {
    problem_for(wide, CostKind::Tcm)
}

/// The belief after one recognition orbit, as a sector problem in sampled mode.
fn problem_for(wide: bool, cost: CostKind) -> SectorProblem {
    let mut config = Config::default();
    config.seed = 5;
    config.planner.cost = cost;
    config.planner.rollout = RolloutMode::Sampled;
    config.planner.actuation_weight = 0.0;
    let scenario = Scenario::new(&config).unwrap();
    let mut run = Run::new(&config, &scenario);
    run.coast(&config, &scenario, 300);
    if wide {
        config.sensor.half_fov_azimuth_deg = 89.0;
        config.sensor.half_fov_elevation_deg = 89.0;
        config.sensor.range = 1000.0;
    }
    let params = ceslam::model::Params::from_config(&config).unwrap();
    SectorProblem::new(&config, &params, 6, run.belief()).unwrap()
}

/// Relative gap to the expected cost and relative standard error of the mean of the first `k`
/// samples.
fn gap_and_error(costs: &[f64], k: usize, expected: f64) -> (f64, f64) {
    let m = costs[..k].iter().sum::<f64>() / k as f64;
    let var = costs[..k].iter().map(|c| (c - m).powi(2)).sum::<f64>() / (k - 1) as f64;
    (
        (m - expected).abs() / expected,
        (var / k as f64).sqrt() / expected,
    )
}

fn check(wide: bool, profiles: &[[f64; 5]], max_gap: f64) {
    let p = problem(wide);
    let d = &p.f64;
    let mut s = Scratch::new(d.n);
    let key = (p.seed, p.sector, 0, 0);
    for eta in profiles {
        let exp = expected(d, CostKind::Tcm, eta, &mut s).cost;
        let costs: Vec<f64> = (0..512)
            .map(|k| sample_terminal(d, CostKind::Tcm, key, k, eta, &mut s).cost)
            .collect();
        // `sampled` with K samples is the mean of the first K samples.
        let mean16 = costs[..16].iter().sum::<f64>() / 16.0;
        assert!(
            (sampled(d, CostKind::Tcm, key, 16, eta, &mut s).cost - mean16).abs() < 1e-12 * mean16
        );
        let rows: Vec<(usize, (f64, f64))> = [4, 16, 64, 256, 512]
            .map(|k| (k, gap_and_error(&costs, k, exp)))
            .to_vec();
        println!("wide {wide}, eta {eta:?}: expected {exp:.6}; (K, (relative gap, relative standard error)): {rows:.4?}");
        let (gap, se) = rows[4].1;
        assert!(gap < max_gap, "relative gap {gap} at K = 512");
        assert!(
            se < 0.5 * rows[1].1 .1,
            "standard error did not shrink: {rows:?}"
        );
    }
}

#[test]
fn without_visibility_decisions_the_sampled_mean_converges_to_the_expected_cost() {
    check(true, &[[0.0; 5]], 0.002);
}

#[test]
fn with_the_papers_field_of_view_the_gap_is_the_visibility_bias() {
    check(
        false,
        &[
            [0.0; 5],
            [0.3, -0.2, -0.1, 0.0, 0.0],
            [-0.4, 0.2, 0.1, 0.1, 0.0],
        ],
        0.07,
    );
}

/// Random profiles of `boxes` accelerations in ±`scale`, from a fixed seed.
fn profiles(seed: u64, count: usize, boxes: usize, scale: f64) -> Vec<Vec<f64>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            (0..boxes)
                .map(|_| rng.random_range(-scale..scale))
                .collect()
        })
        .collect()
}

/// The fast TUO path (batched Philox, column-major `L z`, the certified visibility screen)
/// against the scalar reference, sample by sample, bit for bit, in `T`.
fn fast_tuo_matches<T: Real>(p: &SectorProblem, d: &SectorData<T>, tag: &str) -> u32 {
    let mut s = Scratch::<T>::new(d.n);
    let mut rng = rand::rngs::StdRng::seed_from_u64(99);
    let mut seen_total = 0u32;
    for (c, eta) in profiles(17, 24, p.boxes, 0.6).iter().enumerate() {
        let eta: Vec<T> = eta.iter().map(|&e| T::of(e)).collect();
        let key = (p.seed, p.sector, rng.random_range(0..10), c as u32);
        for sample in 0..8 {
            let fast = sample_terminal(d, CostKind::Tuo, key, sample, &eta, &mut s);
            let slow = sample_terminal_reference(
                d,
                CostKind::Tuo,
                key,
                sample,
                &eta,
                &mut s,
                Draws::Philox,
            );
            assert_eq!(
                (fast.cost.f64().to_bits(), fast.observed.f64().to_bits()),
                (slow.cost.f64().to_bits(), slow.observed.f64().to_bits()),
                "{tag}: candidate {c} sample {sample}: fast {fast:?} vs reference {slow:?}"
            );
            seen_total += slow.observed.f64() as u32;
        }
    }
    seen_total
}

#[test]
fn fast_sampled_tuo_equals_the_reference_bit_for_bit() {
    for wide in [false, true] {
        let p = problem_for(wide, CostKind::Tuo);
        let a = fast_tuo_matches(&p, &p.f64, &format!("f64 wide {wide}"));
        let b = fast_tuo_matches(&p, &p.f32, &format!("f32 wide {wide}"));
        println!("wide {wide}: landmark-steps seen f64 {a}, f32 {b}");
        // Not a vacuous comparison: landmarks are seen, and (narrow field) not all of them.
        assert!(a > 1000 && b > 1000, "{a} {b}");
    }
}

/// With every normal zero (the test hook `Draws::Zero`), the truth starts at the mean and
/// moves without noise, so a sampled rollout is the expected rollout: both costs, every
/// candidate, bit for bit in `f64`.
///
/// In `f32` it does not hold, and the test prints by how much without asserting it: the
/// expected rollout reads the nominal path, bearings and `H` rows from the sector's tables,
/// which are computed in `f64` and rounded to `f32` (`SectorData::cast`), while the sampled
/// `f32` rollout computes its pose and sight in `f32` (measured: 2 of 16 TUO candidates one
/// landmark-step apart, 14 of 16 TCM traces apart by about 1e-6 relative). A second, latent
/// difference holds in both precisions: the expected θ is `fma(ω, δt, θ)` (as the actuation
/// screen), the truth's θ is `θ + ω·δt` (`step_pose`), which can round differently and flip a
/// landmark at the azimuth edge; it did not occur on these candidates.
fn zero_draws_match<T: Real>(p: &SectorProblem, d: &SectorData<T>, cost: CostKind) -> usize {
    let mut s = Scratch::<T>::new(d.n);
    let mut mismatches = 0;
    for (c, eta) in profiles(23, 16, p.boxes, 0.6).iter().enumerate() {
        let eta: Vec<T> = eta.iter().map(|&e| T::of(e)).collect();
        let key = (p.seed, p.sector, 0, c as u32);
        let exp = expected(d, cost, &eta, &mut s);
        let zero = sampled_with(
            d,
            cost,
            &Risk::MEAN,
            Feasibility::Mean,
            key,
            2,
            &eta,
            &mut s,
            Draws::Zero,
        );
        if exp.cost.f64().to_bits() != zero.cost.f64().to_bits() || exp.observed != zero.observed {
            println!("{cost} candidate {c}: expected {exp:?}, zero draws {zero:?}");
            mismatches += 1;
        }
    }
    mismatches
}

#[test]
fn zero_draws_give_the_expected_rollout() {
    let mut report = Vec::new();
    for cost in [CostKind::Tuo, CostKind::Tcm] {
        let p = problem_for(false, cost);
        report.push((cost, "f64", zero_draws_match(&p, &p.f64, cost)));
        report.push((cost, "f32", zero_draws_match(&p, &p.f32, cost)));
    }
    println!("mismatching candidates of 16: {report:?}");
    assert!(
        report.iter().filter(|r| r.1 == "f64").all(|r| r.2 == 0),
        "{report:?}"
    );
}

/// The risk forms on real rollouts (R = 0, so the cost is the fold alone), against a direct
/// computation from the samples' terminal costs: CVaR at α = 1 is the mean bit for bit, with
/// K = 1 every form is the single sample, the chance form is minus a fraction of K.
#[test]
fn risk_forms_fold_the_samples() {
    use ceslam::config::RiskForm;
    for cost in [CostKind::Tuo, CostKind::Tcm] {
        let p = problem_for(false, cost);
        let d = &p.f64;
        let mut s = Scratch::<f64>::new(d.n);
        let k = 12u32;
        for (c, eta) in profiles(31, 6, p.boxes, 0.4).iter().enumerate() {
            let key = (p.seed, p.sector, 2, c as u32);
            let one: Vec<(f64, u32)> = (0..k)
                .map(|i| {
                    let r = sample_terminal(d, cost, key, i, eta, &mut s);
                    (r.cost, r.observed as u32)
                })
                .collect();
            let fold = |form, worst, threshold, samples, s: &mut Scratch<f64>| {
                let risk = Risk {
                    form,
                    worst,
                    threshold,
                    per_hit: (d.steps * d.landmarks + 1) as u32,
                };
                sampled_with(
                    d,
                    cost,
                    &risk,
                    Feasibility::Mean,
                    key,
                    samples,
                    eta,
                    s,
                    Draws::Philox,
                )
                .cost
            };
            let mean = fold(RiskForm::Mean, 1, 0, k, &mut s);
            assert_eq!(
                mean.to_bits(),
                sampled(d, cost, key, k, eta, &mut s).cost.to_bits()
            );
            assert_eq!(
                mean.to_bits(),
                fold(RiskForm::Cvar, k, 0, k, &mut s).to_bits()
            );
            // CVaR of the worst 3: the three largest terminal costs, directly.
            let mut sorted: Vec<f64> = one.iter().map(|o| o.0).collect();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let direct = sorted[..3].iter().sum::<f64>() / 3.0;
            let cvar = fold(RiskForm::Cvar, 3, 0, k, &mut s);
            assert!(
                (cvar - direct).abs() <= 1e-12 * direct.abs(),
                "{cvar} {direct}"
            );
            assert!(cvar >= mean);
            // K = 1: every form is the single sample.
            let (t0, n0) = one[0];
            assert_eq!(fold(RiskForm::Mean, 1, 0, 1, &mut s), t0);
            assert_eq!(fold(RiskForm::Cvar, 1, 0, 1, &mut s), t0);
            if cost == CostKind::Tuo {
                let median = {
                    let mut n: Vec<u32> = one.iter().map(|o| o.1).collect();
                    n.sort();
                    n[n.len() / 2]
                };
                // The lexicographic chance form: w per sample at τ, then the mean count.
                let w = (d.steps * d.landmarks + 1) as f64;
                let chance = fold(RiskForm::Chance, 1, median, k, &mut s);
                let hits = one.iter().filter(|o| o.1 >= median).count();
                let sum: f64 = one.iter().map(|o| f64::from(o.1)).sum();
                assert_eq!(chance, -(w * hits as f64 + sum / f64::from(k)));
                let n0 = f64::from(n0);
                assert_eq!(fold(RiskForm::Chance, 1, n0 as u32, 1, &mut s), -(w + n0));
                assert_eq!(fold(RiskForm::Chance, 1, n0 as u32 + 1, 1, &mut s), -n0);
            }
        }
    }
}

/// The share of steps the exact pose is advanced through (the fast path's fallback), on the
/// sampled TUO problem after a recognition orbit (seed 5): the fast path is only fast if it is
/// small. Counts, not time.
#[test]
fn the_exact_pose_is_rarely_needed() {
    use ceslam::eval::sampled::{tuo_sample, Screen, TruthScratch};
    let p = problem_for(false, CostKind::Tuo);
    let d = &p.f64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let mut s = TruthScratch::default();
    let screen = Screen::new(&d.params);
    for c in 0..64u32 {
        let eta: Vec<f64> = (0..p.boxes).map(|_| rng.random_range(-0.6..0.6)).collect();
        for sample in 0..4 {
            tuo_sample(
                d,
                &screen,
                (5, 6, 1, c),
                sample,
                &eta,
                &mut s,
                Draws::Philox,
            );
        }
    }
    let share = s.exact_pose_share();
    println!("steps on the exact pose: f64 {share:.4}");
    assert!(share < 0.02, "{share}");
}

/// Common random numbers on the CPU path: under `Paths::Common(w)` every candidate draws the
/// paths of word `w`, so a candidate's cost does not depend on where it stands in the batch and
/// equals the cost of the same profile scored as candidate `w` of a batch with its own paths;
/// with `Paths::Own` two copies of one profile at different places draw different paths. The
/// same bits on one thread and on two.
#[test]
fn common_paths_key_every_candidate_alike() {
    use ceslam::eval::cpu::{CpuEvaluator, Precision};
    use ceslam::eval::{Evaluator, Paths, Request};
    for cost in [CostKind::Tuo, CostKind::Tcm] {
        let mut p = problem_for(false, cost);
        p.samples = 3;
        let m = p.boxes;
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let profile: Vec<f64> = (0..m).map(|_| rng.random_range(-0.02..0.02)).collect();
        // Five copies of one profile.
        let batch: Vec<f64> = (0..5).flat_map(|_| profile.clone()).collect();
        let run = |ev: &mut CpuEvaluator, paths: Paths, cands: &[f64]| {
            let mut costs = vec![0.0; cands.len() / m];
            ev.evaluate_many(&mut [Request {
                problem: &p,
                iteration: 2,
                paths,
                candidates: cands,
                costs: &mut costs,
            }])
            .unwrap();
            costs
        };
        for threads in [1, 2] {
            let mut ev = CpuEvaluator::new(Precision::F64, threads).unwrap();
            let common = run(&mut ev, Paths::Common(3), &batch);
            assert!(common[0].is_finite(), "{cost}: {common:?}");
            assert!(
                common.iter().all(|c| c.to_bits() == common[0].to_bits()),
                "{cost}: {common:?}"
            );
            let own = run(&mut ev, Paths::Own, &batch);
            assert_eq!(
                own[3].to_bits(),
                common[0].to_bits(),
                "{cost}: word 3 is candidate 3's"
            );
            assert!(
                own[1] != own[2] || own[2] != own[4],
                "{cost}: own paths differ: {own:?}"
            );
            let other = run(&mut ev, Paths::Common(4), &batch);
            assert_eq!(other[0].to_bits(), own[4].to_bits(), "{cost}");
        }
    }
}

/// `planner.feasibility = "samples"`: the θ path it judges is the reference's (the final θ of
/// [`sample_theta`] equals, bit for bit, the truth the reference TCM sample ended with, for both
/// precisions), and a candidate is infeasible exactly when one of its samples leaves ±θ_max,
/// which with θ_max set between the samples' extremes happens for some K and not for fewer.
#[test]
fn sample_feasibility_judges_the_references_theta() {
    use ceslam::eval::rollout::{sample_leaves_bound, sample_theta};
    let p = problem_for(false, CostKind::Tcm);
    let m = p.boxes;
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    for c in 0..6u32 {
        let eta: Vec<f64> = (0..m).map(|_| rng.random_range(-0.05..0.05)).collect();
        let key = (p.seed, p.sector, 4, c);
        let d = &p.f64;
        let mut s = Scratch::new(d.n);
        for sample in 0..3 {
            sample_terminal_reference(d, CostKind::Tcm, key, sample, &eta, &mut s, Draws::Philox);
            let (theta, largest) = sample_theta(d, key, sample, &eta, Draws::Philox);
            assert_eq!(
                theta.to_bits(),
                s.truth()[4].to_bits(),
                "candidate {c} sample {sample}"
            );
            assert!(largest >= theta.abs());
        }
        let d32 = &p.f32;
        let eta32: Vec<f32> = eta.iter().map(|&e| e as f32).collect();
        let mut s32 = Scratch::new(d32.n);
        sample_terminal_reference(d32, CostKind::Tcm, key, 1, &eta32, &mut s32, Draws::Philox);
        let (theta32, _) = sample_theta(d32, key, 1, &eta32, Draws::Philox);
        assert_eq!(
            theta32.to_bits(),
            s32.truth()[4].to_bits(),
            "f32, candidate {c}"
        );
    }
    // A bound between the samples' largest |θ|: infeasible under "samples" once a sample above
    // it is among the K, feasible under "mean" (the nominal path stays inside).
    let mut d = p.f64.clone();
    let eta = vec![0.0; m];
    let key = (p.seed, p.sector, 0, 0);
    let largest: Vec<f64> = (0..8)
        .map(|sample| sample_theta(&d, key, sample, &eta, Draws::Philox).1)
        .collect();
    let first_above = |bound: f64| largest.iter().position(|&l| l > bound);
    let mut sorted = largest.clone();
    sorted.sort_by(f64::total_cmp);
    let bound = 0.5 * (sorted[3] + sorted[4]);
    d.params.theta_max = bound;
    let k_needed = first_above(bound).unwrap() as u32 + 1;
    let mut s = Scratch::new(d.n);
    for k in 1..=8u32 {
        let leaves = (0..k).any(|sample| sample_leaves_bound(&d, key, sample, &eta, Draws::Philox));
        assert_eq!(leaves, k >= k_needed, "K = {k}");
        let samples = sampled_with(
            &d,
            CostKind::Tcm,
            &Risk::MEAN,
            Feasibility::Samples,
            key,
            k,
            &eta,
            &mut s,
            Draws::Philox,
        );
        assert_eq!(samples.cost.is_infinite(), k >= k_needed, "K = {k}");
        let mean = sampled_with(
            &d,
            CostKind::Tcm,
            &Risk::MEAN,
            Feasibility::Mean,
            key,
            k,
            &eta,
            &mut s,
            Draws::Philox,
        );
        assert!(
            mean.cost.is_finite(),
            "K = {k}: the nominal path stays inside"
        );
    }
}

/// `planner.feasibility = "samples"` applies the stopping screen to each sample's true end
/// state (its final θ with the sector's final rate): with an outward rate at the end and θ_max
/// set above every sample's largest |θ| and the nominal stopping point, but below the stopping
/// point of the sample that ends furthest out, the candidate is feasible under "mean" and
/// infeasible under "samples", because of that sample's stop alone.
#[test]
fn sample_feasibility_includes_each_samples_stop() {
    use ceslam::eval::rollout::{sample_leaves_bound, sample_theta};
    let p = problem_for(false, CostKind::Tcm);
    let mut d = p.f64.clone();
    // Accelerate outwards in the first box, coast after: an outward rate at the sector's end.
    let mut eta = vec![0.0f64; p.boxes];
    eta[0] = 0.4;
    let key = (p.seed, p.sector, 0, 0);
    let k = 8u32;
    let (mut nominal, mut omega) = (d.x0[4], d.omega0);
    for step in 0..d.steps {
        omega = eta[step / d.steps_per_box].mul_add(d.params.dt, omega);
        nominal = omega.mul_add(d.params.dt, nominal);
    }
    assert!(omega > 0.0 && d.braking.stop_point(0.0, omega) > 0.0);
    let paths: Vec<(f64, f64)> = (0..k)
        .map(|sample| sample_theta(&d, key, sample, &eta, Draws::Philox))
        .collect();
    let largest = paths.iter().map(|p| p.1).fold(0.0, f64::max);
    let stops: Vec<f64> = paths
        .iter()
        .map(|p| d.braking.stop_point(p.0, omega))
        .collect();
    let furthest = stops.iter().copied().fold(f64::MIN, f64::max);
    let floor = largest
        .max(d.braking.stop_point(nominal, omega))
        .max(nominal.abs())
        .max(d.x0[4].abs());
    assert!(
        floor < furthest,
        "a bound between the paths' {largest} and the nominal stop and the furthest stop {furthest}"
    );
    d.params.theta_max = 0.5 * (floor + furthest);
    let mut s = Scratch::new(d.n);
    let judge = |feasibility, s: &mut Scratch<f64>| {
        sampled_with(
            &d,
            CostKind::Tcm,
            &Risk::MEAN,
            feasibility,
            key,
            k,
            &eta,
            s,
            Draws::Philox,
        )
        .cost
    };
    assert!(judge(Feasibility::Mean, &mut s).is_finite());
    assert!(judge(Feasibility::Samples, &mut s).is_infinite());
    for (sample, &stop) in stops.iter().enumerate() {
        assert_eq!(
            sample_leaves_bound(&d, key, sample as u32, &eta, Draws::Philox),
            stop > d.params.theta_max,
            "sample {sample}: stops at {stop}, bound {}",
            d.params.theta_max
        );
    }
}

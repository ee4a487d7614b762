//! EKF consistency over the recognition orbit (MODEL.md §6-7): over 50 seeds, the average
//! NEES of the pose and of the mapped landmarks at the end of the orbit lies in the two-sided
//! 95% χ² interval, and the landmark RMSE falls from first mapping to the end of the orbit.

#![expect(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use ceslam::config::Config;
use ceslam::mission::{nees, Run, Scenario};
use ceslam::model::filter::slot_base;

/// Two-sided 95% interval of `χ²(k)` by the Wilson-Hilferty cube approximation
/// (relative error below 1e-3 for k ≥ 100, far inside the interval's width).
fn chi2_interval(k: f64) -> (f64, f64) {
    let q = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
    (q(-1.959_964), q(1.959_964))
}

#[test]
fn recognition_orbit_is_consistent_and_landmark_rmse_falls() {
    let seeds = 50u64;
    let (mut pose_sum, mut lm_sum, mut lm_dof) = (0.0, 0.0, 0.0);
    let (mut first_sq, mut last_sq, mut count) = (0.0, 0.0, 0usize);
    for seed in 1..=seeds {
        let mut config = Config::default();
        config.seed = seed;
        config.mission.optimisation_orbits = 0;
        let scenario = Scenario::new(&config).unwrap();
        let mut run = Run::new(&config, &scenario);
        let steps = config.timing.sectors * config.timing.boxes * config.timing.steps_per_box;
        let mut initial: Vec<Option<[f64; 3]>> = vec![None; scenario.landmarks.len()];
        for step in 1..=steps {
            run.advance(&config, &scenario, step, 0.0);
            for (id, init) in initial.iter_mut().enumerate() {
                if let (None, Some(slot)) = (*init, run.ekf.slot_of[id]) {
                    *init = Some(run.ekf.landmark(slot));
                }
            }
        }
        let (pose, lm) = nees(&run.ekf, &run.truth, &scenario);
        pose_sum += pose;
        lm_sum += lm;
        lm_dof += (run.ekf.dim() - 5) as f64;
        for (slot, &id) in run.ekf.ids.iter().enumerate() {
            let truth = scenario.landmarks[id];
            let b = slot_base(slot);
            let init = initial[id].unwrap();
            first_sq += (0..3).map(|k| (init[k] - truth[k]).powi(2)).sum::<f64>();
            last_sq += (0..3)
                .map(|k| (run.ekf.x[b + k] - truth[k]).powi(2))
                .sum::<f64>();
            count += 1;
        }
    }
    let (lo, hi) = chi2_interval(5.0 * seeds as f64);
    println!(
        "pose NEES sum {pose_sum:.1} over {} dof, 95% interval [{lo:.1}, {hi:.1}]",
        5 * seeds
    );
    assert!(
        pose_sum > lo && pose_sum < hi,
        "pose NEES {pose_sum} outside [{lo}, {hi}]"
    );
    let (lo, hi) = chi2_interval(lm_dof);
    println!("landmark NEES sum {lm_sum:.1} over {lm_dof} dof, 95% interval [{lo:.1}, {hi:.1}]");
    assert!(
        lm_sum > lo && lm_sum < hi,
        "landmark NEES {lm_sum} outside [{lo}, {hi}]"
    );
    let (first, last) = (
        (first_sq / count as f64).sqrt(),
        (last_sq / count as f64).sqrt(),
    );
    println!("landmark RMSE at first mapping {first:.4}, at the end of the orbit {last:.4}");
    assert!(
        last < 0.8 * first,
        "landmark RMSE did not fall: {first} -> {last}"
    );
}

//! The chance form on the default mission (sampled TUO, K = 16): at the default threshold
//! τ = 150, which every plan reaches, it must plan as the mean form does, realising at least
//! 95 % of the mean form's landmark-steps under observation on seeds 1-3 (the flat
//! `−hits/K` it replaced realised 1,647-3,645 against 7,840-8,519, `docs/MODEL-DECISIONS.md`).
//! And the null profile, which moves nothing, must not win every sector.

#![expect(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use ceslam::config::{Config, RiskForm, RolloutMode};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::mission::run_mission;

#[test]
fn chance_form_realises_what_the_mean_form_does_on_the_default_mission() {
    for seed in 1..=3 {
        let observed = |risk: RiskForm| {
            let mut config = Config::default();
            config.seed = seed;
            config.planner.rollout = RolloutMode::Sampled;
            config.planner.samples = 16;
            config.planner.risk = risk;
            let mut evaluator = CpuEvaluator::new(Precision::F64, 0).unwrap();
            let report = run_mission(&config, &mut evaluator, &mut ()).unwrap();
            let applied = report.sectors.iter().filter(|s| s.applied).count();
            (
                report
                    .controlled
                    .observed(report.first_optimisation_step, u32::MAX),
                applied,
            )
        };
        let (mean, _) = observed(RiskForm::Mean);
        let (chance, applied) = observed(RiskForm::Chance);
        println!("seed {seed}: mean form {mean}, chance form {chance} landmark-steps, {applied} of 6 sectors applied");
        assert!(
            chance as f64 >= 0.95 * mean as f64,
            "seed {seed}: chance {chance} < 95 % of mean {mean}"
        );
        assert!(
            applied > 0,
            "seed {seed}: the null profile won every sector"
        );
    }
}

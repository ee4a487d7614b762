//! The choices a rollout is scored under: the cost, the noise, the fold of sampled costs and
//! θ's feasibility rule. The configuration names them (`planner.cost`, `planner.rollout`,
//! `planner.risk`, `planner.feasibility`); they live here, with the code that uses them.

use serde::{Deserialize, Serialize};

/// Which cost a rollout is scored by (MODEL.md §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CostKind {
    /// Trace of the final covariance plus actuation (Eq. 24).
    Tcm,
    /// Minus the landmarks under observation, summed over steps, plus actuation (Eqs. 25-26).
    Tuo,
}

/// How a rollout treats noise (MODEL.md §9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RolloutMode {
    /// No noise: zero innovations, visibility on the predicted state.
    Expected,
    /// Monte Carlo: `samples` truths drawn from the belief, with process and measurement noise.
    Sampled,
}

/// How a candidate's sampled terminal costs are folded into its cost (MODEL-DECISIONS.md,
/// "Risk-aware costs"). The actuation term is added after the fold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RiskForm {
    /// The mean over the K samples.
    Mean,
    /// The mean of the worst `⌈αK⌉` samples (`α = planner.cvar_alpha`).
    Cvar,
    /// TUO only: minus the fraction of the K samples that see at least
    /// `planner.chance_threshold` landmark-steps in the sector.
    Chance,
}

/// How a sampled rollout judges θ's bound ±θ_max (`planner.feasibility`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Feasibility {
    /// On the nominal θ path (the belief's θ integrated with the candidate's rates), in both
    /// modes: the paper's screen.
    Mean,
    /// Sampled mode: also on every sample's true θ path (process noise included); a candidate
    /// is feasible only when no sample leaves ±θ_max.
    Samples,
}

crate::named::named!(Feasibility, "unknown feasibility rule", Feasibility::Mean => "mean", Feasibility::Samples => "samples");
crate::named::named!(RiskForm, "unknown risk form", RiskForm::Mean => "mean", RiskForm::Cvar => "cvar", RiskForm::Chance => "chance");
crate::named::named!(CostKind, "unknown cost", CostKind::Tcm => "tcm", CostKind::Tuo => "tuo");
crate::named::named!(RolloutMode, "unknown rollout mode", RolloutMode::Expected => "expected", RolloutMode::Sampled => "sampled");

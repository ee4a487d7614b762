//! The run's configuration: one TOML file whose defaults are the paper's Table 1 and MODEL.md.
//!
//! `ceslam config` prints [`default_toml`], the default file with a comment per key. Every
//! field is checked by [`Config::validate`]; unknown keys are refused by the parser.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rng::MAX_FIELD;

/// Which cost a rollout is scored by (MODEL.md §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CostKind {
    /// Trace of the final covariance plus actuation (Eq. 24).
    Tcm,
    /// Minus the landmarks under observation, summed over steps, plus actuation (Eqs. 25-26).
    Tuo,
}

/// How a rollout treats noise (MODEL.md §9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RolloutMode {
    /// No noise: zero innovations, visibility on the predicted state.
    Expected,
    /// Monte Carlo: `samples` truths drawn from the belief, with process and measurement noise.
    Sampled,
}

/// How a candidate's sampled terminal costs are folded into its cost (MODEL-DECISIONS.md,
/// "Risk-aware costs"). The actuation term is added after the fold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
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

/// When the mission replans (MODEL-DECISIONS.md, "Closed-loop replanning").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ReplanMode {
    /// One plan per sector, executed open loop (the paper).
    Sector,
    /// After each executed box, the rest of the sector is replanned from the updated belief.
    Box,
}

impl std::fmt::Display for ReplanMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ReplanMode::Sector => "sector",
            ReplanMode::Box => "box",
        })
    }
}

impl std::fmt::Display for RiskForm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RiskForm::Mean => "mean",
            RiskForm::Cvar => "cvar",
            RiskForm::Chance => "chance",
        })
    }
}

impl std::fmt::Display for CostKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CostKind::Tcm => "tcm",
            CostKind::Tuo => "tuo",
        })
    }
}

impl std::fmt::Display for RolloutMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RolloutMode::Expected => "expected",
            RolloutMode::Sampled => "sampled",
        })
    }
}

/// The whole configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Seed of every random number of the run (MODEL.md §9).
    pub seed: u64,
    /// The relative orbit (MODEL.md §1).
    pub orbit: OrbitConfig,
    /// Sectors, boxes and steps (MODEL.md §2).
    pub timing: TimingConfig,
    /// The sensor (MODEL.md §4).
    pub sensor: SensorConfig,
    /// The target's landmarks (MODEL.md §5).
    pub landmarks: LandmarkConfig,
    /// The noise the simulated truth is driven by.
    pub truth: TruthConfig,
    /// The filter's noise model and initial belief (MODEL.md §6).
    pub filter: FilterConfig,
    /// The cross-entropy planner and its rollouts (MODEL.md §8-9).
    pub planner: PlannerConfig,
    /// The sequence of orbits (MODEL.md §7).
    pub mission: MissionConfig,
}

/// The relative orbit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrbitConfig {
    /// Mean motion `n`.
    pub mean_motion: f64,
    /// Semi-major axis of the relative ellipse.
    pub d_max: f64,
    /// Semi-minor axis of the relative ellipse.
    pub d_min: f64,
}

/// Time discretisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingConfig {
    /// Sectors per orbit `s`.
    pub sectors: u32,
    /// Boxes per sector `m` (the dimension of a CE candidate).
    pub boxes: u32,
    /// Filter steps per box `k`.
    pub steps_per_box: u32,
}

/// The sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Maximum range.
    pub range: f64,
    /// Half field of view in azimuth, degrees.
    pub half_fov_azimuth_deg: f64,
    /// Half field of view in elevation, degrees.
    pub half_fov_elevation_deg: f64,
    /// Largest sensor rotation `|θ|`, degrees.
    pub theta_max_deg: f64,
    /// Largest rotational acceleration `|η|`.
    pub a_max: f64,
    /// Boresight offset `ψ0`, degrees.
    pub psi0_deg: f64,
}

/// The landmarks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LandmarkConfig {
    /// Number of landmarks `N`.
    pub count: u32,
    /// Side of the cube they are drawn in, as a fraction of `d_min`.
    pub cube_fraction: f64,
}

/// The truth's noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruthConfig {
    /// Process noise σ per step on `[x, y, z, φ, θ]`.
    #[serde(deserialize_with = "exact")]
    pub process_sigma: [f64; 5],
    /// Measurement noise σ on `[r, a, e]`.
    #[serde(deserialize_with = "exact")]
    pub measurement_sigma: [f64; 3],
}

/// The filter's noise model and initial belief.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Process noise σ per step on `[x, y, z, φ, θ]` (`Q = diag(σ²)`).
    #[serde(deserialize_with = "exact")]
    pub process_sigma: [f64; 5],
    /// Measurement noise σ on `[r, a, e]`.
    #[serde(deserialize_with = "exact")]
    pub measurement_sigma: [f64; 3],
    /// Initial pose σ on `[x, y, z, φ, θ]`.
    #[serde(deserialize_with = "exact")]
    pub initial_sigma: [f64; 5],
    /// Innovation gate of the mission's filter: a measurement whose `νᵀ S⁻¹ ν` exceeds the
    /// `gate_probability` quantile of χ²(3) is not used; 1 turns the gate off.
    pub gate_probability: f64,
}

/// The planner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Cost function.
    pub cost: CostKind,
    /// Rollout mode.
    pub rollout: RolloutMode,
    /// Monte Carlo samples per candidate (sampled mode).
    pub samples: u32,
    /// How the samples' terminal costs make a candidate's cost (sampled mode). This key and the
    /// next two are left out of the written configuration at their defaults, so that a run's
    /// `config.toml` (and a study's hash) is what it was before they existed.
    #[serde(skip_serializing_if = "is_default_risk")]
    pub risk: RiskForm,
    /// CVaR level α: the worst `⌈αK⌉` of the K samples are averaged.
    #[serde(skip_serializing_if = "is_default_cvar_alpha")]
    pub cvar_alpha: f64,
    /// Chance form: landmark-steps a sample must see in the sector to count as a success.
    #[serde(skip_serializing_if = "is_default_chance_threshold")]
    pub chance_threshold: u32,
    /// Candidates per CE iteration `N_traj`.
    pub candidates: u32,
    /// Largest number of CE iterations `N_CE`.
    pub iterations: u32,
    /// Elite fraction `ρ`.
    pub elite_fraction: f64,
    /// Stop when μ and σ move less than this (absolute, in acceleration units).
    pub tolerance: f64,
    /// Actuation weight `R`.
    pub actuation_weight: f64,
    /// When to replan. This key and the five after it are left out of the written
    /// configuration at their defaults (as the risk keys), so that a run's `config.toml` is
    /// what it was before they existed.
    #[serde(skip_serializing_if = "is_default_replan")]
    pub replan: ReplanMode,
    /// Rollouts per sector, null profiles included, split over the sector's plans (0: no
    /// budget, every plan runs up to `iterations` iterations).
    #[serde(skip_serializing_if = "is_zero_u64")]
    pub rollout_budget: u64,
    /// Warm-start each sector's first plan from the plan of the same sector one orbit earlier.
    #[serde(skip_serializing_if = "is_false")]
    pub warm_start: bool,
    /// Floor of the warm start's σ (acceleration units).
    #[serde(skip_serializing_if = "is_default_sigma_floor")]
    pub sigma_floor: f64,
    /// Previous elites (shifted) kept in a warm-started plan's first batch.
    #[serde(skip_serializing_if = "is_default_keep_elites")]
    pub keep_elites: u32,
    /// Power-spectrum exponent β of the CE's Gaussian candidate noise along the box axis
    /// (0: white, today's draws bit for bit).
    #[serde(skip_serializing_if = "is_zero_f64")]
    pub noise_beta: f64,
}

/// Default of `planner.sigma_floor`.
const DEFAULT_SIGMA_FLOOR: f64 = 0.1;
/// Default of `planner.keep_elites`.
const DEFAULT_KEEP_ELITES: u32 = 10;
/// Largest `planner.noise_beta`.
pub const MAX_NOISE_BETA: f64 = 4.0;

fn is_default_replan(r: &ReplanMode) -> bool {
    *r == ReplanMode::Sector
}

fn is_zero_u64(v: &u64) -> bool {
    *v == 0
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn is_default_sigma_floor(v: &f64) -> bool {
    v.to_bits() == DEFAULT_SIGMA_FLOOR.to_bits()
}

fn is_default_keep_elites(v: &u32) -> bool {
    *v == DEFAULT_KEEP_ELITES
}

fn is_zero_f64(v: &f64) -> bool {
    v.to_bits() == 0f64.to_bits()
}

/// Default of `planner.risk`.
const DEFAULT_RISK: RiskForm = RiskForm::Mean;
/// Default of `planner.cvar_alpha`.
const DEFAULT_CVAR_ALPHA: f64 = 0.2;
/// Default of `planner.chance_threshold`.
const DEFAULT_CHANCE_THRESHOLD: u32 = 150;

fn is_default_risk(r: &RiskForm) -> bool {
    *r == DEFAULT_RISK
}

fn is_default_cvar_alpha(a: &f64) -> bool {
    a.to_bits() == DEFAULT_CVAR_ALPHA.to_bits()
}

fn is_default_chance_threshold(t: &u32) -> bool {
    *t == DEFAULT_CHANCE_THRESHOLD
}

/// The mission.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionConfig {
    /// Orbits with `ω_θ = 0` that build the map.
    pub recognition_orbits: u32,
    /// Orbits planned sector by sector with CE.
    pub optimisation_orbits: u32,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            seed: 1,
            orbit: OrbitConfig::default(),
            timing: TimingConfig::default(),
            sensor: SensorConfig::default(),
            landmarks: LandmarkConfig::default(),
            truth: TruthConfig::default(),
            filter: FilterConfig::default(),
            planner: PlannerConfig::default(),
            mission: MissionConfig::default(),
        }
    }
}

impl Default for OrbitConfig {
    fn default() -> Self {
        OrbitConfig {
            mean_motion: 0.38,
            d_max: 29.2,
            d_min: 15.7,
        }
    }
}

impl Default for TimingConfig {
    fn default() -> Self {
        TimingConfig {
            sectors: 6,
            boxes: 5,
            steps_per_box: 10,
        }
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            range: 31.4,
            half_fov_azimuth_deg: 10.0,
            half_fov_elevation_deg: 10.0,
            theta_max_deg: 60.0,
            a_max: 0.8,
            psi0_deg: 180.0,
        }
    }
}

impl Default for LandmarkConfig {
    fn default() -> Self {
        LandmarkConfig {
            count: 30,
            cube_fraction: 0.2,
        }
    }
}

impl Default for TruthConfig {
    fn default() -> Self {
        TruthConfig {
            process_sigma: [0.005; 5],
            measurement_sigma: [0.005; 3],
        }
    }
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            process_sigma: [0.005; 5],
            measurement_sigma: [0.005; 3],
            initial_sigma: [0.01, 0.01, 0.01, 0.001, 0.001],
            gate_probability: DEFAULT_GATE_PROBABILITY,
        }
    }
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            cost: CostKind::Tuo,
            rollout: RolloutMode::Expected,
            samples: 16,
            risk: DEFAULT_RISK,
            cvar_alpha: DEFAULT_CVAR_ALPHA,
            chance_threshold: DEFAULT_CHANCE_THRESHOLD,
            candidates: 1000,
            iterations: 10,
            elite_fraction: 0.1,
            tolerance: 1e-3,
            actuation_weight: 1e-3,
            replan: ReplanMode::Sector,
            rollout_budget: 0,
            warm_start: false,
            sigma_floor: DEFAULT_SIGMA_FLOOR,
            keep_elites: DEFAULT_KEEP_ELITES,
            noise_beta: 0.0,
        }
    }
}

impl Default for MissionConfig {
    fn default() -> Self {
        MissionConfig {
            recognition_orbits: 1,
            optimisation_orbits: 1,
        }
    }
}

/// One documented key of the default file.
struct Key {
    section: &'static str,
    key: &'static str,
    value: String,
    comment: &'static str,
}

fn toml_value<T: Serialize>(v: &T) -> String {
    // `toml` serialises scalars and arrays of scalars inline through a one-key table.
    #[derive(Serialize)]
    struct One<'a, T: Serialize> {
        v: &'a T,
    }
    let s = toml::to_string(&One { v }).expect("scalar serialises");
    s.trim().trim_start_matches("v = ").to_string()
}

fn keys(c: &Config) -> Vec<Key> {
    let k = |section, key, value: String, comment| Key {
        section,
        key,
        value,
        comment,
    };
    let (o, t, s, l, tr, f, p, m) = (
        &c.orbit,
        &c.timing,
        &c.sensor,
        &c.landmarks,
        &c.truth,
        &c.filter,
        &c.planner,
        &c.mission,
    );
    vec![
        k(
            "",
            "seed",
            toml_value(&c.seed),
            "Seed of every random number of the run, 0 to 9223372036854775807 (2^63 − 1).",
        ),
        k(
            "orbit",
            "mean_motion",
            toml_value(&o.mean_motion),
            "Mean motion n (> 0). Period T = 2π/n.",
        ),
        k(
            "orbit",
            "d_max",
            toml_value(&o.d_max),
            "Semi-major axis of the relative ellipse (> 0); α = d_max/2.",
        ),
        k(
            "orbit",
            "d_min",
            toml_value(&o.d_min),
            "Semi-minor axis, d_max/2 < d_min <= d_max; β = sqrt(d_min² − α²).",
        ),
        k(
            "timing",
            "sectors",
            toml_value(&t.sectors),
            "Sectors per orbit s (>= 1).",
        ),
        k(
            "timing",
            "boxes",
            toml_value(&t.boxes),
            "Boxes per sector m (>= 1): the dimension of a CE candidate.",
        ),
        k(
            "timing",
            "steps_per_box",
            toml_value(&t.steps_per_box),
            "Filter steps per box k (>= 1). δt = T/(s·m·k).",
        ),
        k(
            "sensor",
            "range",
            toml_value(&s.range),
            "Maximum range (> 0).",
        ),
        k(
            "sensor",
            "half_fov_azimuth_deg",
            toml_value(&s.half_fov_azimuth_deg),
            "Half field of view in azimuth, degrees, in (0, 90).",
        ),
        k(
            "sensor",
            "half_fov_elevation_deg",
            toml_value(&s.half_fov_elevation_deg),
            "Half field of view in elevation, degrees, in (0, 90).",
        ),
        k(
            "sensor",
            "theta_max_deg",
            toml_value(&s.theta_max_deg),
            "Largest sensor rotation |θ|, degrees, in (0, 180].",
        ),
        k(
            "sensor",
            "a_max",
            toml_value(&s.a_max),
            "Largest rotational acceleration |η| (> 0): the CE bounds.",
        ),
        k(
            "sensor",
            "psi0_deg",
            toml_value(&s.psi0_deg),
            "Boresight offset ψ0, degrees, in [-360, 360]; 180 points at the target at t = 0.",
        ),
        k(
            "landmarks",
            "count",
            toml_value(&l.count),
            "Number of landmarks N, 1 to 1000.",
        ),
        k(
            "landmarks",
            "cube_fraction",
            toml_value(&l.cube_fraction),
            "Side of the landmark cube as a fraction of d_min, in (0, 1].",
        ),
        k(
            "truth",
            "process_sigma",
            toml_value(&tr.process_sigma),
            "Truth process noise σ per step on [x, y, z, φ, θ]: 0, or lengths 1e-6·d_max to d_max, angles 1e-6 to 1 rad (all 0 for a noise-free run).",
        ),
        k(
            "truth",
            "measurement_sigma",
            toml_value(&tr.measurement_sigma),
            "Truth measurement noise σ on [r, a, e]: 0, or r 1e-6·d_max to d_max, a and e 1e-6 to 1 rad.",
        ),
        k(
            "filter",
            "process_sigma",
            toml_value(&f.process_sigma),
            "Filter process noise σ per step on [x, y, z, φ, θ], lengths 1e-6·d_max to d_max, angles 1e-6 to 1 rad: Q = diag(σ²).",
        ),
        k(
            "filter",
            "measurement_sigma",
            toml_value(&f.measurement_sigma),
            "Filter measurement noise σ on [r, a, e], r 1e-6·d_max to d_max, a and e 1e-6 to 1 rad: R_v = diag(σ²).",
        ),
        k(
            "filter",
            "initial_sigma",
            toml_value(&f.initial_sigma),
            "Initial pose σ on [x, y, z, φ, θ]: 0, or lengths 1e-6·d_max to d_max, angles 1e-6 to 1 rad.",
        ),
        k(
            "filter",
            "gate_probability",
            toml_value(&f.gate_probability),
            "Innovation gate of the mission's filter, 0.9 to 1: a measurement whose NIS exceeds this quantile of χ²(3) is rejected (1: no gate). The rollouts never gate.",
        ),
        k(
            "planner",
            "cost",
            toml_value(&p.cost),
            "Cost function: \"tuo\" (time under observation) or \"tcm\" (trace of the covariance).",
        ),
        k(
            "planner",
            "rollout",
            toml_value(&p.rollout),
            "Rollout mode: \"expected\" (no noise) or \"sampled\" (Monte Carlo).",
        ),
        k(
            "planner",
            "samples",
            toml_value(&p.samples),
            "Monte Carlo samples K per candidate in sampled mode, 1 to 65535.",
        ),
        k(
            "planner",
            "risk",
            toml_value(&p.risk),
            "Sampled mode: \"mean\" of the K terminal costs, \"cvar\" (mean of the worst ⌈αK⌉) or \"chance\" (TUO: minus the fraction of samples seeing >= chance_threshold landmark-steps).",
        ),
        k(
            "planner",
            "cvar_alpha",
            toml_value(&p.cvar_alpha),
            "CVaR level α in (0, 1]: the worst ⌈αK⌉ samples are averaged (1 = the mean).",
        ),
        k(
            "planner",
            "chance_threshold",
            toml_value(&p.chance_threshold),
            "Chance form: landmark-steps per sector a sample must see, 0 to boxes × steps_per_box × landmarks.count (checked when risk = \"chance\").",
        ),
        k(
            "planner",
            "candidates",
            toml_value(&p.candidates),
            "Candidates per CE iteration N_traj, 2 to 16777216.",
        ),
        k(
            "planner",
            "iterations",
            toml_value(&p.iterations),
            "Largest number of CE iterations N_CE, 1 to 65534.",
        ),
        k(
            "planner",
            "elite_fraction",
            toml_value(&p.elite_fraction),
            "Elite fraction ρ in (0, 1]: the best ⌈ρN⌉ candidates refit μ and σ.",
        ),
        k(
            "planner",
            "tolerance",
            toml_value(&p.tolerance),
            "Stop once μ and σ move less than this (>= 0; 0 runs all iterations).",
        ),
        k(
            "planner",
            "actuation_weight",
            toml_value(&p.actuation_weight),
            "Actuation weight R (>= 0) of Σ_k ½ R η_k².",
        ),
        k(
            "planner",
            "replan",
            toml_value(&p.replan),
            "\"sector\": one plan per sector, open loop; \"box\": after each executed box the rest of the sector is replanned from the updated belief, warm-started from the previous plan; needs timing.boxes × (iterations + 1) <= 65535 (the 16-bit iteration key).",
        ),
        k(
            "planner",
            "rollout_budget",
            toml_value(&p.rollout_budget),
            "Rollouts per sector, null profiles included (0 = no budget): what is left is split evenly over the sector's remaining plans, each running min(iterations, ⌊(share − K)/(N·K)⌋) CE iterations; at least plans × K × (N + 1).",
        ),
        k(
            "planner",
            "warm_start",
            toml_value(&p.warm_start),
            "Warm-start each sector's first plan from the same sector's plan one orbit earlier (μ, σ floored, kept elites); box replans are always warm-started.",
        ),
        k(
            "planner",
            "sigma_floor",
            toml_value(&p.sigma_floor),
            "Floor of a warm start's σ, 0 < sigma_floor <= sensor.a_max (checked when replan = \"box\" or warm_start = true).",
        ),
        k(
            "planner",
            "keep_elites",
            toml_value(&p.keep_elites),
            "Previous elites (shifted, the executed plan first) put in a warm-started plan's first batch, 0 to 16777216 (at most candidates are used).",
        ),
        k(
            "planner",
            "noise_beta",
            toml_value(&p.noise_beta),
            "Coloured CE candidate noise: power-spectrum exponent β along the box axis, 0 to 4 (0 = white).",
        ),
        k(
            "mission",
            "recognition_orbits",
            toml_value(&m.recognition_orbits),
            "Uncontrolled orbits that build the map (>= 1).",
        ),
        k(
            "mission",
            "optimisation_orbits",
            toml_value(&m.optimisation_orbits),
            "Orbits planned sector by sector with CE (>= 0).",
        ),
    ]
}

/// The default configuration file, one comment per key.
pub fn default_toml() -> String {
    let mut out = String::from(
        "# ceslam configuration. Defaults: the paper's Table 1 and MODEL.md.\n\
         # All quantities are non-dimensional. Every key may be left out.\n",
    );
    let mut section = "";
    for key in keys(&Config::default()) {
        if key.section != section {
            section = key.section;
            let _ = write!(out, "\n[{section}]\n");
        }
        let _ = write!(out, "# {}\n{} = {}\n", key.comment, key.key, key.value);
    }
    out
}

/// Largest seed: TOML integers are signed 64-bit, and a run's `config.toml` must hold its seed.
pub const MAX_SEED: u64 = i64::MAX as u64;

/// Largest configuration file read, in bytes (`--config /dev/zero` stops here).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Largest number of filter steps of a run (each twin keeps every step's record in memory).
pub const MAX_STEPS: u64 = 1_000_000;

/// Largest filter steps × landmarks of a run (bounds the measurement records kept in memory).
pub const MAX_LANDMARK_STEPS: u64 = 50_000_000;

/// An array of exactly `N` numbers: more or fewer elements, or elements of another type, are
/// refused (serde's fixed-size arrays would silently drop extra elements).
fn exact<'de, D, const N: usize>(d: D) -> std::result::Result<[f64; N], D::Error>
where
    D: serde::Deserializer<'de>,
{
    let v = Vec::<f64>::deserialize(d)?;
    let n = v.len();
    v.try_into().map_err(|_| {
        serde::de::Error::invalid_length(n, &format!("an array of exactly {N} numbers").as_str())
    })
}

/// The dotted key (`section.key`) on the line of byte `offset` of a TOML text, found from the
/// line's `key =` and the last `[section]` header above it.
pub fn key_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next().unwrap_or("").trim();
    let header = |l: &str| {
        let l = l.trim();
        l.starts_with('[').then(|| {
            l.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string()
        })
    };
    if let Some(h) = header(line) {
        return Some(h);
    }
    let key = line.split('=').next()?.trim().trim_matches('"');
    if key.is_empty() {
        return None;
    }
    let section = text[..start].lines().rev().find_map(header);
    Some(match section {
        Some(sec) if !sec.is_empty() => format!("{sec}.{key}"),
        _ => key.to_string(),
    })
}

/// A TOML error's message, led by the dotted key it is about where the span shows it.
pub fn toml_message(text: &str, e: &toml::de::Error) -> String {
    let message = e.to_string().trim().to_string();
    match e.span().and_then(|s| key_at(text, s.start)) {
        Some(key) => format!("key `{key}`: {message}"),
        None => message,
    }
}

impl Config {
    /// Reads and validates a configuration file (at most [`MAX_CONFIG_BYTES`]).
    pub fn from_file(path: &Path) -> Result<Config> {
        let text = crate::fsio::read_text_limited(path, "configuration file", MAX_CONFIG_BYTES)?;
        Config::from_toml(&text, path)
    }

    /// Parses and validates configuration text; `path` only names it in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Config> {
        let config: Config = toml::from_str(text).map_err(|e| Error::ConfigParse {
            path: path.to_path_buf(),
            message: toml_message(text, &e),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every field; the error names the field, the value and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let (o, t, s, l, p, m) = (
            &self.orbit,
            &self.timing,
            &self.sensor,
            &self.landmarks,
            &self.planner,
            &self.mission,
        );
        if self.seed > MAX_SEED {
            return Err(Error::invalid(
                "seed",
                self.seed,
                &format!("an integer from 0 to {MAX_SEED} (2^63 − 1, the largest TOML integer)"),
            ));
        }
        positive("orbit.mean_motion", o.mean_motion)?;
        positive("orbit.d_max", o.d_max)?;
        positive("orbit.d_min", o.d_min)?;
        if o.d_min > o.d_max {
            return Err(Error::invalid(
                "orbit.d_min",
                o.d_min,
                &format!("d_min <= d_max (d_max = {})", o.d_max),
            ));
        }
        if o.d_min <= o.d_max / 2.0 {
            return Err(Error::invalid(
                "orbit.d_min",
                o.d_min,
                &format!(
                    "d_min > d_max/2 = {} (a closed CW ellipse through the target)",
                    o.d_max / 2.0
                ),
            ));
        }
        int_range("timing.sectors", t.sectors, 1, MAX_FIELD)?;
        int_range("timing.boxes", t.boxes, 1, 64)?;
        int_range("timing.steps_per_box", t.steps_per_box, 1, MAX_FIELD)?;
        let per_sector = u64::from(t.boxes) * u64::from(t.steps_per_box);
        if per_sector > u64::from(MAX_FIELD) {
            return Err(Error::invalid(
                "timing.steps_per_box",
                t.steps_per_box,
                &format!("boxes × steps_per_box <= {MAX_FIELD} (the step counter is 16 bits)"),
            ));
        }
        positive("sensor.range", s.range)?;
        open_range(
            "sensor.half_fov_azimuth_deg",
            s.half_fov_azimuth_deg,
            0.0,
            90.0,
        )?;
        open_range(
            "sensor.half_fov_elevation_deg",
            s.half_fov_elevation_deg,
            0.0,
            90.0,
        )?;
        finite("sensor.theta_max_deg", s.theta_max_deg)?;
        if !(s.theta_max_deg > 0.0 && s.theta_max_deg <= 180.0) {
            return Err(Error::invalid(
                "sensor.theta_max_deg",
                s.theta_max_deg,
                "0 < theta_max_deg <= 180",
            ));
        }
        positive("sensor.a_max", s.a_max)?;
        finite("sensor.psi0_deg", s.psi0_deg)?;
        if s.psi0_deg.abs() > 360.0 {
            return Err(Error::invalid(
                "sensor.psi0_deg",
                s.psi0_deg,
                "-360 <= psi0_deg <= 360",
            ));
        }
        int_range("landmarks.count", l.count, 1, 1000)?;
        finite("landmarks.cube_fraction", l.cube_fraction)?;
        if !(l.cube_fraction > 0.0 && l.cube_fraction <= 1.0) {
            return Err(Error::invalid(
                "landmarks.cube_fraction",
                l.cube_fraction,
                "0 < cube_fraction <= 1",
            ));
        }
        self.validate_noise()?;
        int_range("planner.samples", p.samples, 1, MAX_FIELD)?;
        finite("planner.cvar_alpha", p.cvar_alpha)?;
        if !(p.cvar_alpha > 0.0 && p.cvar_alpha <= 1.0) {
            return Err(Error::invalid(
                "planner.cvar_alpha",
                p.cvar_alpha,
                "0 < cvar_alpha <= 1",
            ));
        }
        let most_seen = u64::from(t.boxes) * u64::from(t.steps_per_box) * u64::from(l.count);
        if p.risk == RiskForm::Chance && u64::from(p.chance_threshold) > most_seen {
            return Err(Error::invalid(
                "planner.chance_threshold",
                p.chance_threshold,
                &format!(
                    "an integer from 0 to boxes × steps_per_box × landmarks.count = {most_seen}"
                ),
            ));
        }
        if p.risk != RiskForm::Mean && p.rollout != RolloutMode::Sampled {
            return Err(Error::invalid(
                "planner.risk",
                p.risk,
                "\"mean\" unless planner.rollout = \"sampled\" (the risk forms fold samples)",
            ));
        }
        if p.risk == RiskForm::Chance && p.cost != CostKind::Tuo {
            return Err(Error::invalid(
                "planner.risk",
                p.risk,
                "\"mean\" or \"cvar\" when planner.cost = \"tcm\" (the chance form counts landmark-steps)",
            ));
        }
        int_range("planner.candidates", p.candidates, 2, 1 << 24)?;
        int_range("planner.iterations", p.iterations, 1, MAX_FIELD - 1)?;
        finite("planner.elite_fraction", p.elite_fraction)?;
        if !(p.elite_fraction > 0.0 && p.elite_fraction <= 1.0) {
            return Err(Error::invalid(
                "planner.elite_fraction",
                p.elite_fraction,
                "0 < elite_fraction <= 1",
            ));
        }
        non_negative("planner.tolerance", p.tolerance)?;
        non_negative("planner.actuation_weight", p.actuation_weight)?;
        self.validate_replanning()?;
        int_range("mission.recognition_orbits", m.recognition_orbits, 1, 1000)?;
        int_range(
            "mission.optimisation_orbits",
            m.optimisation_orbits,
            0,
            1000,
        )?;
        let (r, o, s) = (m.recognition_orbits, m.optimisation_orbits, t.sectors);
        let total_sectors = u64::from(r + o) * u64::from(s);
        if total_sectors > u64::from(MAX_FIELD) {
            return Err(Error::invalid(
                "timing.sectors × (mission.recognition_orbits + mission.optimisation_orbits)",
                format!("{s} × ({r} + {o}) = {total_sectors}"),
                &format!(
                    "at most {MAX_FIELD} sectors in a mission (the sector counter is 16 bits)"
                ),
            ));
        }
        let steps = total_sectors * per_sector;
        let product = "(mission.recognition_orbits + mission.optimisation_orbits) × timing.sectors × timing.boxes × timing.steps_per_box";
        let shown = format!(
            "({r} + {o}) × {s} × {} × {} = {steps}",
            t.boxes, t.steps_per_box
        );
        if steps > MAX_STEPS {
            return Err(Error::invalid(
                &format!("filter steps {product}"),
                shown,
                &format!("at most {MAX_STEPS} steps in a run (every step is kept in memory)"),
            ));
        }
        if steps * u64::from(l.count) > MAX_LANDMARK_STEPS {
            return Err(Error::invalid(
                &format!("filter steps × landmarks.count, {product} × landmarks.count"),
                format!("{shown} × {} = {}", l.count, steps * u64::from(l.count)),
                &format!("at most {MAX_LANDMARK_STEPS} (the measurements are kept in memory)"),
            ));
        }
        Ok(())
    }

    /// The keys of closed-loop replanning, warm starts, the rollout budget and coloured noise.
    fn validate_replanning(&self) -> Result<()> {
        let (t, p) = (&self.timing, &self.planner);
        if p.replan == ReplanMode::Box {
            let keys = u64::from(t.boxes) * (u64::from(p.iterations) + 1);
            if keys > u64::from(MAX_FIELD) {
                return Err(Error::invalid(
                    "planner.replan",
                    p.replan,
                    &format!(
                        "\"sector\", or \"box\" with timing.boxes × (planner.iterations + 1) <= {MAX_FIELD} (here {} × {} = {keys}; each replan keys its iterations and null profile apart in the 16-bit iteration field)",
                        t.boxes,
                        u64::from(p.iterations) + 1
                    ),
                ));
            }
        }
        // Checked only where warm starts are used, so that a small `sensor.a_max` with the
        // defaults is not refused.
        let warm = p.warm_start || p.replan == ReplanMode::Box;
        finite("planner.sigma_floor", p.sigma_floor)?;
        if warm && !(p.sigma_floor > 0.0 && p.sigma_floor <= self.sensor.a_max) {
            return Err(Error::invalid(
                "planner.sigma_floor",
                p.sigma_floor,
                &format!("0 < sigma_floor <= sensor.a_max = {}", self.sensor.a_max),
            ));
        }
        // At most `candidates` are used (a batch holds no more), so a small batch with the
        // default is not refused.
        int_range("planner.keep_elites", p.keep_elites, 0, 1 << 24)?;
        finite("planner.noise_beta", p.noise_beta)?;
        if !(0.0..=MAX_NOISE_BETA).contains(&p.noise_beta) {
            return Err(Error::invalid(
                "planner.noise_beta",
                p.noise_beta,
                &format!("0 <= noise_beta <= {MAX_NOISE_BETA} (0 = white noise)"),
            ));
        }
        if p.rollout_budget > 0 {
            let per_candidate = match p.rollout {
                RolloutMode::Expected => 1,
                RolloutMode::Sampled => u64::from(p.samples),
            };
            let plans = match p.replan {
                ReplanMode::Sector => 1,
                ReplanMode::Box => u64::from(t.boxes),
            };
            let least = plans * per_candidate * (u64::from(p.candidates) + 1);
            if p.rollout_budget < least || p.rollout_budget > i64::MAX as u64 {
                return Err(Error::invalid(
                    "planner.rollout_budget",
                    p.rollout_budget,
                    &format!(
                        "0 (no budget) or from plans × rollouts per candidate × (candidates + 1) = {plans} × {per_candidate} × {} = {least} (one CE iteration and the null profile per plan) to {}",
                        u64::from(p.candidates) + 1,
                        i64::MAX
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The whole configuration as TOML (written into every run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("configuration serialises")
    }
}

fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "a finite number"))
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "a finite number > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "a finite number >= 0"))
    }
}

fn open_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v > lo && v < hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, &format!("{lo} < value < {hi}")))
    }
}

fn int_range(field: &str, v: u32, lo: u32, hi: u32) -> Result<()> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            v,
            &format!("an integer from {lo} to {hi}"),
        ))
    }
}

/// `v` in exponent form when plain decimals would run long (`1e-300`, not 300 zeros).
fn readable(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Default `filter.gate_probability` (MODEL-DECISIONS.md, "Innovation gate").
pub const DEFAULT_GATE_PROBABILITY: f64 = 0.999_999;
/// Smallest `filter.gate_probability`: below, more than one good measurement in ten is lost.
pub const GATE_PROBABILITY_MIN: f64 = 0.9;

impl FilterConfig {
    /// The gate's NIS threshold: the `gate_probability` quantile of χ²(3), `+∞` for 1.
    pub fn gate_threshold(&self) -> f64 {
        if self.gate_probability >= 1.0 {
            f64::INFINITY
        } else {
            crate::model::chi2::quantile(self.gate_probability, 3.0)
        }
    }
}

/// Smallest non-zero noise σ of a length, as a fraction of `orbit.d_max`.
pub const SIGMA_LENGTH_MIN: f64 = 1e-6;
/// Smallest non-zero noise σ of an angle, radians.
pub const SIGMA_ANGLE_MIN: f64 = 1e-6;
/// Largest noise σ of an angle, radians.
pub const SIGMA_ANGLE_MAX: f64 = 1.0;

/// What a σ entry measures: a length (its range scales with `orbit.d_max`) or an angle.
#[derive(Clone, Copy)]
enum Unit {
    Length,
    Angle,
}

use Unit::{Angle, Length};

/// Units of `[x, y, z, φ, θ]` and of `[r, a, e]`.
const POSE_UNITS: [Unit; 5] = [Length, Length, Length, Angle, Angle];
const MEASUREMENT_UNITS: [Unit; 3] = [Length, Angle, Angle];

impl Config {
    /// The noise keys of `[truth]` and `[filter]` and the gate's probability (MODEL-DECISIONS.md, "Noise ranges"): a
    /// non-zero σ of a length lies in `[1e-6·d_max, d_max]`, of an angle in `[1e-6, 1]` rad;
    /// 0 is allowed for the truth's noise and the initial σ, not for the filter's `Q` and
    /// `R_v` (they keep the covariance positive definite).
    fn validate_noise(&self) -> Result<()> {
        let d = self.orbit.d_max;
        let (tr, f) = (&self.truth, &self.filter);
        sigmas(
            "truth.process_sigma",
            &tr.process_sigma,
            &POSE_UNITS,
            true,
            d,
        )?;
        sigmas(
            "truth.measurement_sigma",
            &tr.measurement_sigma,
            &MEASUREMENT_UNITS,
            true,
            d,
        )?;
        sigmas(
            "filter.process_sigma",
            &f.process_sigma,
            &POSE_UNITS,
            false,
            d,
        )?;
        sigmas(
            "filter.measurement_sigma",
            &f.measurement_sigma,
            &MEASUREMENT_UNITS,
            false,
            d,
        )?;
        sigmas(
            "filter.initial_sigma",
            &f.initial_sigma,
            &POSE_UNITS,
            true,
            d,
        )?;
        let g = f.gate_probability;
        if !(g.is_finite() && (GATE_PROBABILITY_MIN..=1.0).contains(&g)) {
            return Err(Error::invalid(
                "filter.gate_probability",
                readable(g),
                &format!("{GATE_PROBABILITY_MIN} <= gate_probability <= 1 (1: no gate)"),
            ));
        }
        Ok(())
    }
}

fn sigmas(field: &str, v: &[f64], units: &[Unit], zero_ok: bool, d_max: f64) -> Result<()> {
    for (i, (&s, &unit)) in v.iter().zip(units).enumerate() {
        let (lo, hi, what) = match unit {
            Length => (
                SIGMA_LENGTH_MIN * d_max,
                d_max,
                "a length: 1e-6·d_max to d_max",
            ),
            Angle => (SIGMA_ANGLE_MIN, SIGMA_ANGLE_MAX, "an angle: 1e-6 to 1 rad"),
        };
        let ok = s.is_finite() && ((lo..=hi).contains(&s) || (zero_ok && s == 0.0));
        if !ok {
            // Six significant digits: `1e-6 · 29.2` reads 0.0000292, not 0.000029199999999999998.
            let round = |x: f64| format!("{x:.5e}").parse::<f64>().unwrap_or(x);
            let (lo, hi) = (round(lo), round(hi));
            let rule = if zero_ok {
                format!("value >= 0: 0 (no noise) or from {lo} to {hi} ({what})")
            } else {
                format!("value > 0, from {lo} to {hi} ({what})")
            };
            return Err(Error::invalid(&format!("{field}[{i}]"), readable(s), &rule));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_file_parses_to_the_defaults() {
        let text = default_toml();
        let parsed = Config::from_toml(&text, Path::new("default")).unwrap();
        assert_eq!(parsed, Config::default());
        // one comment line per key
        assert_eq!(
            text.lines()
                .filter(|l| l.starts_with("# ")
                    && !l.starts_with("# ceslam")
                    && !l.starts_with("# All"))
                .count(),
            keys(&Config::default()).len()
        );
    }

    #[test]
    fn round_trip_through_to_toml() {
        let c = Config::default();
        assert_eq!(Config::from_toml(&c.to_toml(), Path::new("x")).unwrap(), c);
        // The risk keys are written only away from their defaults, and then round-trip.
        assert!(!c.to_toml().contains("risk") && !c.to_toml().contains("cvar_alpha"));
        let mut r = Config::default();
        r.planner.rollout = RolloutMode::Sampled;
        r.planner.risk = RiskForm::Cvar;
        r.planner.cvar_alpha = 0.1;
        r.planner.chance_threshold = 3;
        let text = r.to_toml();
        assert!(text.contains("risk = \"cvar\"") && text.contains("cvar_alpha = 0.1"));
        assert_eq!(Config::from_toml(&text, Path::new("x")).unwrap(), r);
    }

    #[test]
    fn risk_keys_are_validated() {
        let check = |f: &dyn Fn(&mut Config), key: &str, value: &str, rule: &str| {
            let mut c = Config::default();
            c.planner.rollout = RolloutMode::Sampled;
            f(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(
                e.contains(key) && e.contains(value) && e.contains(rule),
                "{e}"
            );
        };
        check(
            &|c| c.planner.cvar_alpha = 0.0,
            "planner.cvar_alpha",
            "0",
            "0 < cvar_alpha <= 1",
        );
        check(
            &|c| c.planner.cvar_alpha = 1.5,
            "planner.cvar_alpha",
            "1.5",
            "<= 1",
        );
        check(
            &|c| c.planner.cvar_alpha = f64::NAN,
            "planner.cvar_alpha",
            "NaN",
            "finite",
        );
        check(
            &|c| {
                c.planner.risk = RiskForm::Chance;
                c.planner.chance_threshold = 1501;
            },
            "planner.chance_threshold",
            "1501",
            "0 to boxes × steps_per_box × landmarks.count = 1500",
        );
        check(
            &|c| {
                c.planner.rollout = RolloutMode::Expected;
                c.planner.risk = RiskForm::Cvar;
            },
            "planner.risk",
            "cvar",
            "sampled",
        );
        check(
            &|c| {
                c.planner.cost = CostKind::Tcm;
                c.planner.risk = RiskForm::Chance;
            },
            "planner.risk",
            "chance",
            "tcm",
        );
        // Unused, the threshold is not held against a small sector.
        let mut c = Config::default();
        c.landmarks.count = 1;
        c.validate().unwrap();
        let e = Config::from_toml("[planner]\nrisk = \"worst\"\n", Path::new("f.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("worst"), "{e}");
    }

    #[test]
    fn rules_name_field_and_range() {
        let mut c = Config::default();
        c.planner.elite_fraction = 1.5;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("planner.elite_fraction") && e.contains("1.5") && e.contains("<= 1"),
            "{e}"
        );
        let mut c = Config::default();
        c.orbit.d_min = 40.0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("d_min <= d_max"));
        let mut c = Config::default();
        c.filter.measurement_sigma[1] = f64::NAN;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("filter.measurement_sigma[1]"));
        let e = Config::from_toml("[planner]\ncandidatez = 3\n", Path::new("f.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("candidatez"), "{e}");
    }

    #[test]
    fn replanning_keys_are_validated_and_round_trip() {
        let check = |f: &dyn Fn(&mut Config), key: &str, value: &str, rule: &str| {
            let mut c = Config::default();
            f(&mut c);
            let e = c.validate().expect_err(key).to_string();
            assert!(
                e.contains(key) && e.contains(value) && e.contains(rule),
                "{e}"
            );
        };
        check(
            &|c| {
                c.planner.replan = ReplanMode::Box;
                c.planner.iterations = 13107;
            },
            "planner.replan",
            "box",
            "timing.boxes × (planner.iterations + 1) <= 65535 (here 5 × 13108 = 65540",
        );
        check(
            &|c| {
                c.planner.warm_start = true;
                c.planner.sigma_floor = 0.0;
            },
            "planner.sigma_floor",
            "0",
            "0 < sigma_floor <= sensor.a_max = 0.8",
        );
        check(
            &|c| {
                c.planner.replan = ReplanMode::Box;
                c.planner.sigma_floor = 0.9;
            },
            "planner.sigma_floor",
            "0.9",
            "sensor.a_max",
        );
        check(
            &|c| c.planner.sigma_floor = f64::NAN,
            "planner.sigma_floor",
            "NaN",
            "finite",
        );
        check(
            &|c| c.planner.keep_elites = (1 << 24) + 1,
            "planner.keep_elites",
            "16777217",
            "an integer from 0 to 16777216",
        );
        check(
            &|c| c.planner.noise_beta = -0.5,
            "planner.noise_beta",
            "-0.5",
            "0 <= noise_beta <= 4",
        );
        check(
            &|c| c.planner.noise_beta = f64::INFINITY,
            "planner.noise_beta",
            "inf",
            "finite",
        );
        check(
            &|c| c.planner.rollout_budget = 1000,
            "planner.rollout_budget",
            "1000",
            "1 × 1 × 1001 = 1001",
        );
        check(
            &|c| {
                c.planner.replan = ReplanMode::Box;
                c.planner.rollout = RolloutMode::Sampled;
                c.planner.samples = 4;
                c.planner.rollout_budget = 20_000;
            },
            "planner.rollout_budget",
            "20000",
            "5 × 4 × 1001 = 20020",
        );
        // Today's valid configurations stay valid with the new keys at their defaults.
        let mut c = Config::default();
        c.sensor.a_max = 0.05;
        c.planner.candidates = 2;
        c.validate().unwrap();
        let mut c = Config::default();
        c.planner.replan = ReplanMode::Box;
        c.planner.rollout_budget = 5005;
        c.planner.keep_elites = 1000;
        c.planner.noise_beta = 4.0;
        c.planner.warm_start = true;
        c.planner.sigma_floor = 0.8;
        c.validate().unwrap();
        let text = c.to_toml();
        assert!(
            text.contains("replan = \"box\"") && text.contains("noise_beta = 4.0"),
            "{text}"
        );
        assert_eq!(Config::from_toml(&text, Path::new("x")).unwrap(), c);
        // At their defaults the new keys are not written (today's config.toml), but the
        // template documents them.
        let d = Config::default().to_toml();
        for key in [
            "replan",
            "rollout_budget",
            "warm_start",
            "sigma_floor",
            "keep_elites",
            "noise_beta",
        ] {
            assert!(!d.contains(key), "{key} written at its default");
            assert!(
                default_toml().contains(&format!("\n{key} = ")),
                "{key} not in the template"
            );
        }
        let e = Config::from_toml("[planner]\nreplan = \"step\"\n", Path::new("f.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("step"), "{e}");
    }
}

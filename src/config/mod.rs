//! The run's configuration: one TOML file whose defaults are the paper's Table 1 and MODEL.md.
//!
//! `ceslam config` prints [`default_toml`], the default file with a comment per key. Every
//! field is checked by [`Config::validate`]; unknown keys are refused by the parser.
//!
//! The types and parsing live here, the range rules in `validate.rs`, the commented default
//! file in `template.rs`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

pub mod keys;
mod template;
mod to_model;
mod validate;

pub use template::{commented_toml, default_toml};
pub use validate::{CANDIDATES, ITERATIONS, OPTIMISATION_ORBITS, SAMPLES};
// The evaluators' choices, kept with the evaluators and named here too, where the keys are.
pub use crate::eval::kinds::{CostKind, Feasibility, RiskForm, RolloutMode};
// The mission filter's linearisation, kept with the filter.
pub use crate::model::ekf::Variant as FilterVariant;

/// When the mission replans (MODEL-DECISIONS.md, "Closed-loop replanning").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReplanMode {
    /// One plan per sector, executed open loop (the paper).
    Sector,
    /// After each executed box, the rest of the sector is replanned from the updated belief.
    Box,
}

crate::named::named!(ReplanMode, "unknown replan mode", ReplanMode::Sector => "sector", ReplanMode::Box => "box");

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
    /// How the mission's filter linearises its measurement update (MODEL-DECISIONS.md,
    /// "Filter variants"); the rollouts run the paper's EKF whatever it says. Left out of the
    /// written configuration at its default, so that a run's `config.toml` (and a study's
    /// hash) is what it was before the key existed.
    #[serde(skip_serializing_if = "is_default_variant")]
    pub variant: FilterVariant,
}

fn is_default_variant(v: &FilterVariant) -> bool {
    *v == FilterVariant::default()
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
    /// Sampled mode: every candidate of a CE iteration draws the same K noise paths (common
    /// random numbers), so that candidates are ranked by their profiles, not their luck. Left
    /// out of the written configuration at its default, as the risk keys.
    #[serde(skip_serializing_if = "is_default_common_noise")]
    pub common_noise: bool,
    /// Sampled mode: where θ's bound is judged. Left out at its default.
    #[serde(skip_serializing_if = "is_default_feasibility")]
    pub feasibility: Feasibility,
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

/// Default of `planner.common_noise`.
pub const DEFAULT_COMMON_NOISE: bool = true;

fn is_default_common_noise(v: &bool) -> bool {
    *v == DEFAULT_COMMON_NOISE
}

fn is_default_feasibility(f: &Feasibility) -> bool {
    *f == Feasibility::Mean
}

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
            variant: FilterVariant::default(),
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
            common_noise: DEFAULT_COMMON_NOISE,
            feasibility: Feasibility::Mean,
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

/// The dotted key a TOML parser error points at in `text`, where one can be told.
pub fn toml_key(text: &str, e: &toml::de::Error) -> Option<String> {
    e.span().and_then(|s| key_at(text, s.start))
}

impl Config {
    /// Reads and validates a configuration file (at most [`MAX_CONFIG_BYTES`]).
    pub fn from_file(path: &Path) -> Result<Config> {
        let text = crate::fsio::read_text_limited(path, "configuration file", MAX_CONFIG_BYTES)?;
        Config::from_toml(&text, path)
    }

    /// Parses and validates configuration text; `path` only names it in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Config> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let key = toml_key(text, &e);
            // An unknown key: the closest keys instead of serde's list of the section's fields.
            let unknown = e.message().strip_prefix("unknown field `").and_then(|m| {
                let field = m.split('`').next()?;
                let key = key.as_deref()?;
                let hint = keys::unknown_key_hint(key, &Config::default().to_value(), &[]);
                Some(format!(
                    "unknown field `{field}`{}",
                    hint.strip_prefix(';')
                        .map_or(hint.clone(), |h| format!(";{h}"))
                ))
            });
            Error::ConfigParse {
                path: path.to_path_buf(),
                key,
                source: match unknown {
                    Some(message) => message.into(),
                    None => Box::new(e),
                },
            }
        })?;
        config.validate()?;
        Ok(config)
    }
    /// The whole configuration as TOML (written into every run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("configuration serialises")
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
            template::keys(&Config::default()).len()
        );
    }

    /// The template's dotted keys, sorted.
    fn template_keys(text: &str) -> Vec<String> {
        let v: toml::Value = toml::from_str(text).expect("template parses");
        let mut k = keys::leaf_keys(&v);
        k.sort();
        k
    }

    #[test]
    fn template_has_every_configuration_key() {
        // serde's defaults fill a key the template leaves out, so parsing it cannot tell: the
        // key sets are compared.
        let mut want = keys::leaf_keys(&Config::default().to_value());
        want.sort();
        let text = default_toml();
        assert_eq!(template_keys(&text), want);
        assert!(want.len() >= 34, "{want:?}");
        // The comparison sees a missing line.
        let without: String = text
            .lines()
            .filter(|l| !l.starts_with("tolerance ="))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(template_keys(&without), want);
    }

    #[test]
    fn commented_form_of_a_changed_configuration_round_trips() {
        let mut c = Config::default();
        c.planner.candidates = 77;
        c.filter.measurement_sigma[2] = 0.02;
        let text = commented_toml(&c);
        assert!(text.contains("candidates = 77") && text.contains("some keys changed"));
        assert_eq!(Config::from_toml(&text, Path::new("x")).unwrap(), c);
    }

    #[test]
    fn names_round_trip_and_match_serde() {
        for n in CostKind::NAMES {
            let k: CostKind = n.parse().unwrap();
            assert_eq!(k.to_string(), *n);
            assert_eq!(toml::Value::try_from(k).unwrap().as_str(), Some(*n));
        }
        for n in RolloutMode::NAMES {
            let k: RolloutMode = n.parse().unwrap();
            assert_eq!(toml::Value::try_from(k).unwrap().as_str(), Some(*n));
        }
        for n in RiskForm::NAMES {
            let k: RiskForm = n.parse().unwrap();
            assert_eq!(toml::Value::try_from(k).unwrap().as_str(), Some(*n));
        }
        let e = "tcx".parse::<CostKind>().unwrap_err();
        assert!(e.contains("tcx") && e.contains("tcm, tuo"), "{e}");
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
        check(
            &|c| {
                c.planner.rollout = RolloutMode::Expected;
                c.planner.feasibility = Feasibility::Samples;
            },
            "planner.feasibility",
            "samples",
            "sampled",
        );
        let e = Config::from_toml("[planner]\nfeasibility = \"every\"\n", Path::new("f.toml"))
            .unwrap_err()
            .report();
        assert!(e.contains("every") && e.contains("samples"), "{e}");
        // Unused, the threshold is not held against a small sector.
        let mut c = Config::default();
        c.landmarks.count = 1;
        c.validate().unwrap();
        let e = Config::from_toml("[planner]\nrisk = \"worst\"\n", Path::new("f.toml"))
            .unwrap_err()
            .report();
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
            .report();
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
            .report();
        assert!(e.contains("step"), "{e}");
    }
}

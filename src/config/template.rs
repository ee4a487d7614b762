//! The default configuration file, `ceslam config`: every key with its default and a comment
//! saying what it means and what is allowed.

use std::fmt::Write as _;

use serde::Serialize;

use super::Config;

/// One documented key of the default file.
pub(super) struct Key {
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

pub(super) fn keys(c: &Config) -> Vec<Key> {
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
            "Semi-minor axis, d_max/2 <= d_min <= d_max; β = sqrt(d_min² − α²).",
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
            "filter",
            "variant",
            toml_value(&f.variant),
            "The mission filter's measurement update: \"ekf\" (the paper's), \"iekf\" (iterated: re-linearised at the updated estimate), \"fej\" (first-estimate Jacobians), \"iekf-inflate\" (iekf after inflating the pose's covariance when a measurement's NIS exceeds χ²(3)'s 1 − 1e-6 quantile), \"iekf-stacked\" (every measurement of a step in one update, iterated when their joint NIS says the prior is off, the gate judged at its final estimate), \"iekf-nonlinear\" (iekf-stacked, also iterated when the one step's linearisation error exceeds the measurement noise) or \"iekf-schmidt\" (iekf-nonlinear whose iterated steps update the pose alone, the map's mean and covariance kept, and which widens the pose's covariance and reruns a step whose gate rejects half its measurements or more: the one for long sectors). The rollouts run the paper's EKF.",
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
            "common_noise",
            toml_value(&p.common_noise),
            "Sampled mode: every candidate of a CE iteration draws the same K noise paths (common random numbers); false: each candidate its own. The applied plan is chosen on fresh paths either way.",
        ),
        k(
            "planner",
            "feasibility",
            toml_value(&p.feasibility),
            "Sampled mode: \"mean\" judges |θ| <= theta_max on the nominal θ path; \"samples\" also on every sample's true θ path (a candidate is feasible only if no sample leaves the bound; the CPU path scores such sectors).",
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
    commented_toml(&Config::default())
}

/// `c` in the default file's form: every key, one comment per key (`ceslam config`).
pub fn commented_toml(c: &Config) -> String {
    let mut out = String::from(if *c == Config::default() {
        "# ceslam configuration. Defaults: the paper's Table 1 and MODEL.md.\n"
    } else {
        "# ceslam configuration (defaults: the paper's Table 1 and MODEL.md; some keys changed).\n"
    });
    out.push_str("# All quantities are non-dimensional. Every key may be left out.\n");
    let mut section = "";
    for key in keys(c) {
        if key.section != section {
            section = key.section;
            let _ = write!(out, "\n[{section}]\n");
        }
        let _ = write!(out, "# {}\n{} = {}\n", key.comment, key.key, key.value);
    }
    out
}

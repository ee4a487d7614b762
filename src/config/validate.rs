//! [`Config::validate`]: every key's allowed range, checked before any work.

use super::{
    Config, CostKind, Feasibility, ReplanMode, RiskForm, RolloutMode, GATE_PROBABILITY_MIN,
    MAX_LANDMARK_STEPS, MAX_NOISE_BETA, MAX_SEED, MAX_STEPS, SIGMA_ANGLE_MAX, SIGMA_ANGLE_MIN,
    SIGMA_LENGTH_MIN,
};
use crate::error::{Error, Result};
use crate::rng::MAX_FIELD;

impl Config {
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
                readable(o.d_min),
                &format!("d_min <= d_max (d_max = {})", bound(o.d_max)),
            ));
        }
        if o.d_min < o.d_max / 2.0 {
            return Err(Error::invalid(
                "orbit.d_min",
                readable(o.d_min),
                &format!(
                    "d_min >= d_max/2 = {} (a closed CW ellipse through the target)",
                    bound(o.d_max / 2.0)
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
        left_open("sensor.theta_max_deg", s.theta_max_deg, 0.0, 180.0)?;
        positive("sensor.a_max", s.a_max)?;
        closed("sensor.psi0_deg", s.psi0_deg, -360.0, 360.0)?;
        int_range("landmarks.count", l.count, 1, 1000)?;
        fraction("landmarks.cube_fraction", l.cube_fraction)?;
        self.validate_noise()?;
        int_range("planner.samples", p.samples, SAMPLES.0, SAMPLES.1)?;
        fraction("planner.cvar_alpha", p.cvar_alpha)?;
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
        if p.feasibility == Feasibility::Samples && p.rollout != RolloutMode::Sampled {
            return Err(Error::invalid(
                "planner.feasibility",
                p.feasibility,
                "\"mean\" unless planner.rollout = \"sampled\" (\"samples\" judges the samples' θ paths)",
            ));
        }
        if p.risk == RiskForm::Chance && p.cost != CostKind::Tuo {
            return Err(Error::invalid(
                "planner.risk",
                p.risk,
                "\"mean\" or \"cvar\" when planner.cost = \"tcm\" (the chance form counts landmark-steps)",
            ));
        }
        int_range(
            "planner.candidates",
            p.candidates,
            CANDIDATES.0,
            CANDIDATES.1,
        )?;
        int_range(
            "planner.iterations",
            p.iterations,
            ITERATIONS.0,
            ITERATIONS.1,
        )?;
        fraction("planner.elite_fraction", p.elite_fraction)?;
        non_negative("planner.tolerance", p.tolerance)?;
        non_negative("planner.actuation_weight", p.actuation_weight)?;
        self.validate_replanning()?;
        int_range("mission.recognition_orbits", m.recognition_orbits, 1, 1000)?;
        int_range(
            "mission.optimisation_orbits",
            m.optimisation_orbits,
            OPTIMISATION_ORBITS.0,
            OPTIMISATION_ORBITS.1,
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
        self.validate_times(steps)
    }

    /// The times derived from `orbit.mean_motion` and the step counts, computed as the model
    /// computes them: the period `2π/n`, the step `δt = period / (sectors × boxes ×
    /// steps_per_box)` and the mission's length `steps × δt` must be finite and `δt` positive.
    /// A mean motion that passes as a positive number (5e-324) can still have an infinite
    /// period, which would make every pose after the first step inf or NaN.
    fn validate_times(&self, steps: u64) -> Result<()> {
        let n = self.orbit.mean_motion;
        let t = &self.timing;
        let per_orbit = t.sectors * t.boxes * t.steps_per_box;
        let period = std::f64::consts::TAU / n;
        let dt = period / f64::from(per_orbit);
        let length = steps as f64 * dt;
        if period.is_finite() && dt.is_finite() && dt > 0.0 && length.is_finite() {
            return Ok(());
        }
        let orbits = steps as f64 / f64::from(per_orbit);
        // The least mean motion whose mission length stays below the largest float.
        let least = std::f64::consts::TAU * orbits.max(1.0) / f64::MAX * 1.01;
        Err(Error::invalid(
            "orbit.mean_motion",
            readable(n),
            &format!(
                "a mean motion whose derived times are finite, n > about {least:.2e} rad/s here; it gives the period 2π/n = {} s, the step δt = period / {per_orbit} steps per orbit = {} s and the mission's {steps} steps = {} s",
                readable(period),
                readable(dt),
                readable(length)
            ),
        ))
    }
}

// One helper per kind of rule; each error names the key, the value and the rule.

/// The key's own name, `theta_max_deg` of `sensor.theta_max_deg`, for rules written as
/// inequalities.
fn short(field: &str) -> &str {
    field.rsplit('.').next().unwrap_or(field)
}

/// A finite number in `(lo, hi]`: "lo < name <= hi".
fn left_open(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    finite(field, v)?;
    if v > lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            readable(v),
            &format!("{} < {} <= {}", bound(lo), short(field), bound(hi)),
        ))
    }
}

/// A finite number in `[lo, hi]`: "lo <= name <= hi".
fn closed(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            readable(v),
            &format!("{} <= {} <= {}", bound(lo), short(field), bound(hi)),
        ))
    }
}

/// A fraction or probability in `(0, 1]`.
fn fraction(field: &str, v: f64) -> Result<()> {
    left_open(field, v, 0.0, 1.0)
}

fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(field, readable(v), "a finite number"))
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, readable(v), "a finite number > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, readable(v), "a finite number >= 0"))
    }
}

fn open_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v > lo && v < hi {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            readable(v),
            &format!("{} < value < {}", bound(lo), bound(hi)),
        ))
    }
}

/// The allowed range of `planner.candidates` (a batch's CE candidates).
pub const CANDIDATES: (u32, u32) = (2, 1 << 24);
/// The allowed range of `planner.iterations` (the iteration field of the random-number key).
pub const ITERATIONS: (u32, u32) = (1, MAX_FIELD - 1);
/// The allowed range of `planner.samples`.
pub const SAMPLES: (u32, u32) = (1, MAX_FIELD);
/// The allowed range of `mission.optimisation_orbits`.
pub const OPTIMISATION_ORBITS: (u32, u32) = (0, 1000);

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

/// A bound in a rule: Rust's shortest round-trip digits, as a plain decimal while that stays
/// short (`0.0000292`, `29.2`), else in exponent form (`1e300`, not 301 digits; `1e-300`).
fn bound(v: f64) -> String {
    let plain = format!("{v}");
    if plain.len() <= 16 {
        plain
    } else {
        format!("{v:e}")
    }
}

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
                readable(p.sigma_floor),
                &format!(
                    "0 < sigma_floor <= sensor.a_max = {}",
                    bound(self.sensor.a_max)
                ),
            ));
        }
        // At most `candidates` are used (a batch holds no more), so a small batch with the
        // default is not refused.
        int_range("planner.keep_elites", p.keep_elites, 0, 1 << 24)?;
        finite("planner.noise_beta", p.noise_beta)?;
        if !(0.0..=MAX_NOISE_BETA).contains(&p.noise_beta) {
            return Err(Error::invalid(
                "planner.noise_beta",
                readable(p.noise_beta),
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
            let (lo, hi) = (bound(round(lo)), bound(round(hi)));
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

    fn message(f: impl Fn(&mut Config)) -> Option<String> {
        let mut c = Config::default();
        f(&mut c);
        c.validate().err().map(|e| e.to_string())
    }

    #[test]
    fn each_kind_of_rule_names_key_value_and_range() {
        type Change = dyn Fn(&mut Config);
        let cases: [(&Change, &str); 9] = [
            (
                &|c| c.sensor.theta_max_deg = 0.0,
                "`sensor.theta_max_deg` = 0; allowed: 0 < theta_max_deg <= 180",
            ),
            (
                &|c| c.sensor.theta_max_deg = f64::NAN,
                "`sensor.theta_max_deg` = NaN; allowed: a finite number",
            ),
            (
                &|c| c.sensor.psi0_deg = -360.5,
                "`sensor.psi0_deg` = -360.5; allowed: -360 <= psi0_deg <= 360",
            ),
            (
                &|c| c.landmarks.cube_fraction = 1.0000001,
                "`landmarks.cube_fraction` = 1.0000001; allowed: 0 < cube_fraction <= 1",
            ),
            (
                &|c| c.planner.elite_fraction = 0.0,
                "`planner.elite_fraction` = 0; allowed: 0 < elite_fraction <= 1",
            ),
            (
                &|c| c.orbit.mean_motion = -1.0,
                "`orbit.mean_motion` = -1; allowed: a finite number > 0",
            ),
            (
                &|c| c.planner.tolerance = f64::INFINITY,
                "`planner.tolerance` = inf; allowed: a finite number >= 0",
            ),
            (
                &|c| c.sensor.half_fov_azimuth_deg = 90.0,
                "`sensor.half_fov_azimuth_deg` = 90; allowed: 0 < value < 90",
            ),
            (
                &|c| c.timing.boxes = 65,
                "`timing.boxes` = 65; allowed: an integer from 1 to 64",
            ),
        ];
        for (f, want) in cases {
            let got = message(f).expect("refused");
            assert!(got.ends_with(want), "{got}\nwanted {want}");
        }
        // Huge values and bounds in exponent form, not hundreds of digits; short ones plain.
        let got = message(|c| (c.orbit.d_max, c.orbit.d_min) = (1e300, 1e300)).unwrap();
        assert!(
            got.ends_with("from 1e294 to 1e300 (a length: 1e-6·d_max to d_max)"),
            "{got}"
        );
        let got = message(|c| c.orbit.d_max = 1e300).unwrap();
        assert!(got.contains("d_max/2 = 5e299 ("), "{got}");
        let got = message(|c| c.sensor.psi0_deg = -1e300).unwrap();
        assert!(got.contains("= -1e300; allowed: -360 <="), "{got}");
        assert_eq!(
            (bound(0.0000292), bound(29.2), bound(1e16)),
            ("0.0000292".into(), "29.2".into(), "1e16".into())
        );
        // The bounds themselves are allowed where the rule says so.
        for f in [
            &(|c: &mut Config| c.sensor.theta_max_deg = 180.0) as &dyn Fn(&mut Config),
            &|c| c.sensor.psi0_deg = -360.0,
            &|c| c.landmarks.cube_fraction = 1.0,
            &|c| c.planner.tolerance = 0.0,
            &|c| c.timing.boxes = 64,
        ] {
            assert_eq!(message(f), None);
        }
    }

    /// A positive mean motion whose period, step or mission length overflows is refused, with
    /// the derived value that overflows; one just inside the range is allowed.
    #[test]
    fn a_mean_motion_whose_times_overflow_is_refused() {
        let got = message(|c| c.orbit.mean_motion = 5e-324).expect("refused");
        assert!(
            got.contains("`orbit.mean_motion` = 5e-324; allowed: a mean motion whose derived times are finite")
                && got.contains("period 2π/n = inf s"),
            "{got}"
        );
        // The defaults fly 2 orbits: a period of 1.3e308 s is finite, the mission's 2.5e308 s not.
        let got = message(|c| c.orbit.mean_motion = 5e-308).expect("refused");
        assert!(got.contains("steps = inf s"), "{got}");
        assert_eq!(message(|c| c.orbit.mean_motion = 1e-307), None);
        assert_eq!(message(|c| c.orbit.mean_motion = 1e300), None);
    }
}

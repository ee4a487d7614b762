//! Degenerate numbers, the sensor's recovery and the filter's consistency, through the binary:
//! every noise key refuses values outside its documented range with the
//! key, the value and the range (exit 2, nothing written), the extremes it allows give no NaN.

mod common;
use std::path::Path;
use std::process::Output;

fn temp_dir(name: &str) -> common::Scratch {
    common::Scratch::new("robust", name)
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `toml` with a small planner; returns the output and the parsed `summary.json`.
fn run_toml(dir: &Path, name: &str, toml: &str, extra: &[&str]) -> (Output, serde_json::Value) {
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(&cfg, toml).unwrap();
    let out_dir = dir.join(name);
    let mut args = vec![
        "run",
        "-q",
        "-c",
        cfg.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = common::ceslam_in(dir, &args);
    assert!(out.status.success(), "{name}: {}", text(&out));
    let summary = std::fs::read_to_string(out_dir.join("summary.json")).unwrap();
    (out, serde_json::from_str(&summary).unwrap())
}

/// Every number in a JSON value (`null` stands for a NaN or an infinity).
fn nulls(v: &serde_json::Value, path: &str, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Null => out.push(path.to_string()),
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                nulls(x, &format!("{path}.{k}"), out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                nulls(x, &format!("{path}[{i}]"), out);
            }
        }
        _ => {}
    }
}

/// (TOML, what the error must name): the cases and each end of each range.
const REFUSED: &[(&str, &[&str])] = &[
    (
        "[filter]\nmeasurement_sigma = [0.005, 1e-300, 0.005]\n",
        &["filter.measurement_sigma[1]", "1e-300", "1e-6 to 1 rad"],
    ),
    (
        "[filter]\nmeasurement_sigma = [1e300, 0.005, 0.005]\n",
        &["filter.measurement_sigma[0]", "1e300", "to 29.2"],
    ),
    (
        "[filter]\nprocess_sigma = [0.005, 0.005, 0.005, 0.005, 1e300]\n",
        &["filter.process_sigma[4]", "1e300", "1 rad"],
    ),
    (
        "[filter]\nprocess_sigma = [0.0, 0.005, 0.005, 0.005, 0.005]\n",
        &["filter.process_sigma[0]", "0", "value > 0"],
    ),
    (
        "[filter]\ninitial_sigma = [0.01, 0.01, 30.0, 0.001, 0.001]\n",
        &["filter.initial_sigma[2]", "30", "0.0000292 to 29.2"],
    ),
    (
        "[filter]\ninitial_sigma = [0.01, 0.01, 0.01, 1e-7, 0.001]\n",
        &["filter.initial_sigma[3]", "1e-7", "0 (no noise)"],
    ),
    (
        "[truth]\nmeasurement_sigma = [0.005, 0.005, 1.5]\n",
        &["truth.measurement_sigma[2]", "1.5", "1 rad"],
    ),
    (
        "[truth]\nprocess_sigma = [1e300, 0.005, 0.005, 0.005, 0.005]\n",
        &["truth.process_sigma[0]", "1e300", "d_max"],
    ),
    (
        "[truth]\nprocess_sigma = [1e-9, 0.005, 0.005, 0.005, 0.005]\n",
        &["truth.process_sigma[0]", "1e-9", "0.0000292"],
    ),
    (
        "[orbit]\nd_max = 10.0\nd_min = 8.0\n[filter]\nmeasurement_sigma = [11.0, 0.005, 0.005]\n",
        &["filter.measurement_sigma[0]", "11", "to 10"],
    ),
];

#[test]
fn noise_keys_outside_their_range_are_refused() {
    let dir = temp_dir("refused");
    for (i, (toml, needles)) in REFUSED.iter().enumerate() {
        let cfg = dir.join(format!("c{i}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        let out_dir = dir.join(format!("out{i}"));
        let out = common::ceslam_in(
            &dir,
            &[
                "run",
                "-q",
                "-c",
                cfg.to_str().unwrap(),
                "--out",
                out_dir.to_str().unwrap(),
            ],
        );
        let err = text(&out);
        assert_eq!(out.status.code(), Some(2), "{toml}: {err}");
        for n in *needles {
            assert!(err.contains(n), "{toml}: {err} lacks {n}");
        }
        assert!(!out_dir.exists(), "{toml} left a folder");
    }
}

/// The extremes the ranges allow run to the end with every summary number finite.
#[test]
fn allowed_extremes_give_no_nan() {
    let dir = temp_dir("extremes");
    let lo = 29.2e-6;
    let cases = [
        (
            "filter_min",
            format!(
                "[filter]\nprocess_sigma = [{lo}, {lo}, {lo}, 1e-6, 1e-6]\n\
                 measurement_sigma = [{lo}, 1e-6, 1e-6]\ninitial_sigma = [0.0, 0.0, 0.0, 0.0, 0.0]\n"
            ),
        ),
        (
            "filter_max",
            "[filter]\nprocess_sigma = [29.2, 29.2, 29.2, 1.0, 1.0]\n\
             measurement_sigma = [29.2, 1.0, 1.0]\ninitial_sigma = [29.2, 29.2, 29.2, 1.0, 1.0]\n"
                .to_string(),
        ),
        (
            "truth_zero",
            "[truth]\nprocess_sigma = [0.0, 0.0, 0.0, 0.0, 0.0]\nmeasurement_sigma = [0.0, 0.0, 0.0]\n"
                .to_string(),
        ),
        (
            "truth_large",
            "[truth]\nprocess_sigma = [0.02, 0.02, 0.02, 0.02, 0.02]\nmeasurement_sigma = [0.5, 0.05, 0.05]\n\
             [filter]\nprocess_sigma = [0.02, 0.02, 0.02, 0.02, 0.02]\nmeasurement_sigma = [0.5, 0.05, 0.05]\n"
                .to_string(),
        ),
    ];
    for (name, toml) in cases {
        for precision in ["f64", "f32"] {
            let tag = format!("{name}-{precision}");
            let (_, summary) = run_toml(
                &dir,
                &tag,
                &toml,
                &[
                    "--candidates",
                    "20",
                    "--ce-iterations",
                    "2",
                    "--precision",
                    precision,
                ],
            );
            let mut found = Vec::new();
            nulls(&summary, "", &mut found);
            assert!(found.is_empty(), "{tag}: NaN or ∞ at {found:?}\n{summary}");
        }
    }
}

/// θ outside ±θ_max at each step of the controlled run's optimisation orbits, truth and
/// estimate, from `trajectory.csv`.
fn theta_outside(dir: &Path, theta_max: f64) -> Vec<(u32, bool, bool)> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (run, step, phase, truth, est) = (
        col("run"),
        col("step"),
        col("phase"),
        col("true_theta"),
        col("est_theta"),
    );
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[run] == "controlled" && f[phase] == "optimisation")
        .map(|f| {
            let v = |i: usize| f[i].parse::<f64>().unwrap().abs() > theta_max;
            (f[step].parse().unwrap(), v(truth), v(est))
        })
        .collect()
}

/// The scenario (8 candidates × 3 iterations, 10 orbits, seed 1), in which θ left
/// ±θ_max for good (|θ| 129 rad at the end): sectors with nothing feasible get the recovery
/// profile, are counted in `summary.json` and in the table, and θ comes back inside within a
/// sector each time and ends inside.
#[test]
fn the_sensor_comes_back_inside_its_bound() {
    let dir = temp_dir("recovery");
    let out_dir = dir.join("run");
    let out = common::ceslam_in(
        &dir,
        &[
            "run",
            "--backend",
            "cpu",
            "--candidates",
            "8",
            "--ce-iterations",
            "3",
            "--orbits",
            "10",
            "--out",
            out_dir.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let table = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let recovered = summary["sectors_recovery"].as_u64().unwrap();
    assert!(recovered >= 1, "{summary}");
    assert_eq!(
        table.matches(" recover ").count() as u64,
        recovered,
        "{table}"
    );
    assert!(
        table.contains(&format!("recovery: {recovered} of 60 sectors")),
        "{table}"
    );
    let theta_max = 60f64.to_radians();
    let steps = theta_outside(&out_dir, theta_max);
    assert_eq!(steps.len(), 3000);
    // Every excursion (truth or estimate) ends within one sector (50 steps).
    for pick in [|s: &(u32, bool, bool)| s.1, |s: &(u32, bool, bool)| s.2] {
        let mut run = 0;
        for s in &steps {
            run = if pick(s) { run + 1 } else { 0 };
            assert!(run <= 50, "θ outside for {run} steps at step {}", s.0);
        }
        assert!(!pick(steps.last().unwrap()), "θ ends outside");
    }
    let outside = steps.iter().filter(|s| s.1).count();
    println!("{recovered} recovery sectors, {outside} of 3000 steps with |θ| > θ_max");
}

#[test]
fn gate_probability_outside_its_range_is_refused() {
    let dir = temp_dir("gate-refused");
    for (value, shown) in [
        ("0.5", "0.5"),
        ("1.5", "1.5"),
        ("nan", "NaN"),
        ("-inf", "-inf"),
    ] {
        let cfg = dir.join("g.toml");
        std::fs::write(&cfg, format!("[filter]\ngate_probability = {value}\n")).unwrap();
        let out = common::ceslam_in(&dir, &["run", "-q", "-c", cfg.to_str().unwrap()]);
        let err = text(&out);
        assert_eq!(out.status.code(), Some(2), "{value}: {err}");
        for n in [
            "filter.gate_probability",
            shown,
            "0.9 <= gate_probability <= 1",
        ] {
            assert!(err.contains(n), "{value}: {err} lacks {n}");
        }
    }
    assert!(!dir.join("runs").exists());
}

/// The default run's gate (probability 1 − 1e-6) rejects nothing: every output file but
/// `config.toml` (which names the key) and `timing.json` is byte-identical to the run without
/// a gate, and no warning is printed.
#[test]
fn the_default_run_is_unchanged_by_the_gate() {
    let dir = temp_dir("gate-default");
    let (on, s_on) = run_toml(&dir, "on", "", &["--backend", "cpu"]);
    let (off, _) = run_toml(
        &dir,
        "off",
        "[filter]\ngate_probability = 1.0\n",
        &["--backend", "cpu"],
    );
    for tw in ["controlled", "uncontrolled"] {
        assert_eq!(s_on[tw]["gate_rejected"], 0, "{s_on}");
        assert_eq!(s_on[tw]["consistency"]["pose_inside"], true, "{s_on}");
        assert_eq!(s_on[tw]["consistency"]["landmark_inside"], true, "{s_on}");
    }
    for file in [
        "summary.json",
        "sectors.csv",
        "ce_history.csv",
        "ce_costs.csv",
        "trajectory.csv",
        "landmarks.csv",
        "measurements.csv",
    ] {
        let a = std::fs::read(dir.join("on").join(file)).unwrap();
        let b = std::fs::read(dir.join("off").join(file)).unwrap();
        assert!(a == b, "{file} differs with the gate on");
    }
    for out in [on, off] {
        assert!(!text(&out).contains("warning"), "{}", text(&out));
    }
}

fn twin_warnings(err: &str, twin: &str) -> Vec<String> {
    err.lines()
        .filter(|l| l.starts_with(&format!("warning: the {twin} filter")))
        .map(String::from)
        .collect()
}

/// The long-sector scenario (`steps_per_box = 100`: 500-step sectors, σ_θ after the
/// recognition orbit 0.24 rad, wider than the ±10° field of view), cut to one optimisation
/// orbit and a small planner to fit CI, seed 1. Without the gate the controlled filter takes a
/// 0.7 rad θ step on one update at the field of view's edge and ends with pose NEES ~1e5; the
/// summary and stderr say so. With the default gate the jump and the landmark NEES shrink by
/// orders of magnitude (the pose NEES less), the rejections are counted and reported, and every
/// flag agrees with its NEES and its χ² interval.
#[test]
fn long_sector_mission_reports_its_consistency() {
    let dir = temp_dir("long");
    let base = "[timing]\nsteps_per_box = 100\n";
    let small = [
        "--backend",
        "cpu",
        "--candidates",
        "20",
        "--ce-iterations",
        "2",
    ];
    let (off, s_off) = run_toml(
        &dir,
        "off",
        &format!("{base}[filter]\ngate_probability = 1.0\n"),
        &small,
    );
    let (on, s_on) = run_toml(&dir, "on", base, &small);
    for (out, s) in [(&off, &s_off), (&on, &s_on)] {
        let err = text(out);
        for tw in ["controlled", "uncontrolled"] {
            let t = &s[tw];
            let c = &t["consistency"];
            let [plo, phi] = [0, 1].map(|i| c["pose_nees_interval"][i].as_f64().unwrap());
            assert!(
                (plo - 0.8312).abs() < 1e-3 && (phi - 12.8325).abs() < 1e-3,
                "{c}"
            );
            let [llo, lhi] = [0, 1].map(|i| c["landmark_nees_interval"][i].as_f64().unwrap());
            let pose = t["pose_nees"].as_f64().unwrap();
            let lm = t["landmark_nees"].as_f64().unwrap();
            assert_eq!(c["pose_inside"], pose >= plo && pose <= phi, "{t}");
            assert_eq!(c["landmark_inside"], lm >= llo && lm <= lhi, "{t}");
            let lines = twin_warnings(&err, tw);
            let inconsistent: Vec<&String> = lines
                .iter()
                .filter(|l| l.contains("not consistent"))
                .collect();
            // The warning's 99.9% interval is wider than summary.json's 95% one: a NEES it
            // names is outside both, one inside the 95% interval is never named, and each
            // interval it states holds the NEES it names outside.
            assert!(inconsistent.len() <= 1, "{tw}: {err}");
            if let Some(l) = inconsistent.first() {
                assert!(l.contains("99.9% interval"), "{l}");
                for (what, nees, inside, lo95, hi95) in [
                    ("pose NEES", pose, &c["pose_inside"], plo, phi),
                    ("landmark NEES", lm, &c["landmark_inside"], llo, lhi),
                ] {
                    let Some(rest) = l.split(&format!("{what} ")).nth(1) else {
                        continue;
                    };
                    assert_eq!(inside, false, "{l}");
                    let bounds = rest.split_once('[').unwrap().1.split_once(']').unwrap().0;
                    let (lo, hi) = bounds.split_once(", ").unwrap();
                    let (lo, hi): (f64, f64) = (lo.parse().unwrap(), hi.parse().unwrap());
                    assert!(
                        lo < lo95 && hi > hi95,
                        "{l}: [{lo}, {hi}] vs [{lo95}, {hi95}]"
                    );
                    assert!(nees < lo || nees > hi, "{l}");
                }
            }
            let rejected = t["gate_rejected"].as_u64().unwrap();
            let gate_line = lines.iter().any(|l| l.contains("innovation gate rejected"));
            assert_eq!(gate_line, rejected > 0, "{tw}: {err}");
        }
        // An overconfident paper's EKF points to the variants that keep long sectors
        // consistent more often (once per run).
        let over = err
            .lines()
            .any(|l| l.contains("the filter is overconfident"));
        let hints = err
            .lines()
            .filter(|l| l.contains("filter.variant = \"iekf-schmidt\""))
            .count();
        assert_eq!(hints, usize::from(over), "{err}");
    }
    let nees = |s: &serde_json::Value| s["controlled"]["pose_nees"].as_f64().unwrap();
    let lm_nees = |s: &serde_json::Value| s["controlled"]["landmark_nees"].as_f64().unwrap();
    println!(
        "controlled pose NEES without gate {:.1}, with {:.1}; landmark NEES {:.1}, {:.1}; rejected {}",
        nees(&s_off),
        nees(&s_on),
        lm_nees(&s_off),
        lm_nees(&s_on),
        s_on["controlled"]["gate_rejected"]
    );
    // Measured (seed 1, with the stopping screen): pose NEES 3,495 without the gate and 1,973
    // with it; landmark NEES 315,538 and 115 (90 dof). Before the screen the plans differed
    // and the pose NEES fell from 1.3e5 to 74: the gate bounds the map's damage, not always
    // the pose's (MODEL-DECISIONS, "Why the long-sector filter diverges").
    assert!(nees(&s_off) > 1e3, "{s_off}");
    assert!(nees(&s_on) < nees(&s_off), "{s_on}");
    assert!(lm_nees(&s_on) < lm_nees(&s_off) / 100.0, "{s_on}");
    assert!(s_on["controlled"]["gate_rejected"].as_u64().unwrap() > 0);
    assert_eq!(s_off["controlled"]["gate_rejected"], 0);
    let jump = |name: &str| {
        let text = std::fs::read_to_string(dir.join(name).join("trajectory.csv")).unwrap();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
        let (run, est, omega) = (col("run"), col("est_theta"), col("omega"));
        let rows: Vec<Vec<&str>> = lines
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[run] == "controlled")
            .collect();
        let dt = 2.0 * std::f64::consts::PI / 0.38 / 3000.0;
        rows.windows(2)
            .map(|w| {
                let v = |f: &[&str], i: usize| f[i].parse::<f64>().unwrap();
                (v(&w[1], est) - v(&w[0], est) - v(&w[1], omega) * dt).abs()
            })
            .fold(0.0, f64::max)
    };
    let (j_off, j_on) = (jump("off"), jump("on"));
    println!("largest one-step θ correction: without gate {j_off:.3} rad, with {j_on:.3} rad");
    // Measured with the stopping screen: 1.92 rad without the gate, 0.65 with it (before the
    // screen, on other plans: 0.7 and under 0.4). The gate passes updates up to its χ²(3)
    // threshold, so a wide prior still allows a sizeable correction; it cuts the largest.
    assert!(j_off > 0.5 && j_on < j_off / 2.0, "{j_off} {j_on}");
}

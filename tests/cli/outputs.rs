//! What a run folder holds: the conventions of its CSV files and `summary.json`.

use super::*;

#[test]
fn summary_json_tells_nan_from_infinity() {
    let dir = temp_dir("nan");
    // No optimisation orbit: the observation ratio is 0/0.
    let out = ceslam(&dir, &run_args(&["--orbits", "0", "--out", "X"]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("X/summary.json")).unwrap())
            .unwrap();
    assert!(s["observation_ratio"].is_null(), "undefined is null: {s}");
    assert!(s["controlled"]["landmark_rmse"].is_number());
}

#[test]
fn trajectory_starts_at_step_0_with_the_h_frame_and_csv_conventions_hold() {
    let dir = temp_dir("conventions");
    // Noise-free truth, one orbit, 40 landmarks of which some are never seen.
    let out = ceslam(
        &dir,
        &run_args(&[
            "--orbits",
            "0",
            "--set",
            "truth.process_sigma=[0,0,0,0,0]",
            "--set",
            "landmarks.count=40",
            "--set",
            "landmarks.cube_fraction=1",
            "--out",
            "X",
        ]),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let traj = std::fs::read_to_string(dir.join("X/trajectory.csv")).unwrap();
    let num = |run: &str, name: &str| -> Vec<f64> {
        column(&traj, run, name)
            .iter()
            .map(|v| v.parse().unwrap())
            .collect()
    };
    for run in ["controlled", "uncontrolled"] {
        let step = column(&traj, run, "step");
        assert_eq!(step[0], "0", "{run}: first row is step 0");
        assert_eq!(step[1], "1");
        assert_eq!(step.len(), 301, "{run}: step 0 and one orbit of 300 steps");
        assert_eq!(column(&traj, run, "visible")[0], "0");
        let sigma = num(run, "sigma_phi");
        assert_eq!(sigma[0], 0.001, "the initial σ");
        let (x, y, z) = (num(run, "true_x"), num(run, "true_y"), num(run, "true_z"));
        let (hx, hy, hz) = (num(run, "h_x"), num(run, "h_y"), num(run, "h_z"));
        let (phi, theta, psi) = (
            num(run, "true_phi"),
            num(run, "true_theta"),
            num(run, "psi"),
        );
        // At t = 0 the chaser is on {H}'s x axis at d_max (MODEL.md §1), looking at the target.
        assert!((hx[0] - 29.2).abs() < 1e-9 && hy[0].abs() < 1e-9 && hz[0].abs() < 1e-9);
        assert!((psi[0] - std::f64::consts::PI).abs() < 1e-12, "{}", psi[0]);
        let (a, b) = (29.2, 15.7);
        // {H} from its definition (MODEL.md §1): i_H = x(0)/|x(0)|, k_H = x(0) × ẋ(0) normalised,
        // j_H = k_H × i_H, with ẋ(0) = (α n, 0, β n) of the CW solution.
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ]
        };
        let unit = |u: [f64; 3]| {
            let l = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            u.map(|c| c / l)
        };
        let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let (alpha, n) = (14.6, 0.38);
        let beta = (15.7f64.powi(2) - alpha * alpha).sqrt();
        let x0 = [x[0], y[0], z[0]];
        let i_h = unit(x0);
        let k_h = unit(cross(x0, [alpha * n, 0.0, beta * n]));
        let j_h = cross(k_h, i_h);
        assert!(hy[1] > 0.0, "counter-clockwise in {{H}}");
        for i in 0..x.len() {
            let c = [x[i], y[i], z[i]];
            for (axis, h) in [(i_h, hx[i]), (j_h, hy[i]), (k_h, hz[i])] {
                assert!(
                    (dot(c, axis) - h).abs() < 1e-9,
                    "step {i}: {h} against {}",
                    dot(c, axis)
                );
            }
            // A rotation keeps lengths; the orbit lies in {H}'s xy-plane on the ellipse with
            // semi-axes d_max and √(α² + β²) = d_min.
            let (g, h) = (
                (x[i] * x[i] + y[i] * y[i] + z[i] * z[i]).sqrt(),
                (hx[i] * hx[i] + hy[i] * hy[i] + hz[i] * hz[i]).sqrt(),
            );
            assert!(
                (g - h).abs() < 1e-9 * g,
                "step {i}: |x| {g} in {{G}}, {h} in {{H}}"
            );
            assert!(hz[i].abs() < 1e-6 * g, "step {i}: h_z {}", hz[i]);
            let e = (hx[i] / a).powi(2) + (hy[i] / b).powi(2);
            // (The discrete motion model leaves the closed ellipse by up to 2% mid-orbit.)
            assert!((e - 1.0).abs() < 0.03, "step {i}: off the ellipse by {e}");
            let want = phi[i] + theta[i] + std::f64::consts::PI;
            assert!(
                (psi[i] - want).abs() < 1e-12,
                "step {i}: ψ {} against {want}",
                psi[i]
            );
        }
    }
    // landmarks.csv: NaN for an estimate never made, -1 for a step never reached.
    let lm = std::fs::read_to_string(dir.join("X/landmarks.csv")).unwrap();
    let first = column(&lm, "uncontrolled", "first_seen_step");
    let est = column(&lm, "uncontrolled", "est_x");
    assert!(
        first.iter().all(|f| f.parse::<i64>().is_ok()),
        "integers: {first:?}"
    );
    let unseen: Vec<usize> = (0..first.len()).filter(|&i| first[i] == "-1").collect();
    assert!(!unseen.is_empty(), "some landmark is never seen: {first:?}");
    assert!(unseen.iter().all(|&i| est[i] == "NaN"), "{est:?}");
    assert!(
        !lm.contains(",,") && !lm.lines().any(|l| l.ends_with(',')),
        "no empty field"
    );
}

/// `summary.json`'s `theta_bound` counts each twin's steps with the true `|θ|` above θ_max and
/// the largest excursion, as `trajectory.csv` has them, and the run says so on stderr (also
/// with `-q`), naming the twin: with θ_max = 0.01° the process noise keeps θ outside nearly all
/// the time, nothing planned is feasible and every sector runs the recovery profile, which is
/// said too. A default run keeps θ inside and says nothing of it (its 10 candidates may still
/// find nothing feasible in a sector, which is said).
#[test]
fn theta_outside_its_bound_is_counted_and_warned() {
    let dir = temp_dir("theta-bound");
    let out = ceslam(
        &dir,
        &run_args(&["--set", "sensor.theta_max_deg=0.01", "--out", "X"]),
    );
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("X/summary.json")).unwrap())
            .unwrap();
    let b = &s["theta_bound"];
    let theta_max = 0.01f64.to_radians();
    assert!(
        (b["theta_max_rad"].as_f64().unwrap() - theta_max).abs() < 1e-15,
        "{b}"
    );
    assert_eq!(b["steps"].as_u64(), Some(600), "{b}");
    let traj = std::fs::read_to_string(dir.join("X/trajectory.csv")).unwrap();
    for twin in ["controlled", "uncontrolled"] {
        let excess: Vec<f64> = column(&traj, twin, "true_theta")[1..]
            .iter()
            .map(|v| v.parse::<f64>().unwrap().abs() - theta_max)
            .filter(|&e| e > 0.0)
            .collect();
        let steps = b[twin]["steps_outside"].as_u64().unwrap();
        let largest = b[twin]["max_excursion_rad"].as_f64().unwrap();
        assert_eq!(steps, excess.len() as u64, "{twin}: {b}");
        assert!(steps > 500, "{twin}: {b}");
        // serde_json's default parser (without `float_roundtrip`) may read a number one ulp
        // off what was written; the CSV's `{x}` numbers parse exactly.
        let from_csv = excess.iter().copied().fold(0.0, f64::max);
        assert!(
            (largest - from_csv).abs() <= 2.0 * f64::EPSILON * from_csv,
            "{twin}: {largest} against {from_csv}"
        );
        let said = format!("warning: the {twin} run's true θ was outside ±θ_max = ±0.000175 rad in {steps} of 600 steps, by up to {largest:.6} rad");
        assert!(err.contains(&said), "{twin}: `{said}` not in\n{err}");
    }
    assert!(
        err.contains("θ_max is within 3σ of the truth's θ process noise per step (σ = 0.005 rad)"),
        "{err}"
    );
    let recovered = s["sectors_recovery"].as_u64().unwrap();
    assert!(recovered >= 1, "{s}");
    let said = format!("warning: {recovered} of 6 planned sectors found no feasible profile");
    assert!(err.contains(&said), "`{said}` not in\n{err}");

    let out = ceslam(&dir, &run_args(&["--out", "D"]));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("D/summary.json")).unwrap())
            .unwrap();
    for twin in ["controlled", "uncontrolled"] {
        assert_eq!(
            s["theta_bound"][twin]["steps_outside"].as_u64(),
            Some(0),
            "{s}"
        );
        assert_eq!(
            s["theta_bound"][twin]["max_excursion_rad"].as_f64(),
            Some(0.0)
        );
    }
    assert!(!err.contains("true θ was outside"), "{err}");
}

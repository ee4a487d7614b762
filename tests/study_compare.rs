//! `ceslam study compare` through the binary: its table written as `compare.csv` checked against
//! an independent computation from `runs.csv` (paired differences, t interval from the
//! tabulated quantile, the median, wins/ties/losses, the exact Wilcoxon p-value by enumerating
//! all sign vectors, Holm by hand), stores of two specs compared by name, the forest plot, and
//! the refusals (no such arm, unpaired seeds, unknown metrics, metrics without a direction).

use std::path::Path;
use std::process::Output;

mod common;
use common::{ceslam, stdout_of_success as ok};

fn refused(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "expected a refusal, got {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

/// A CSV file as a header and rows (no quoted fields in these files).
fn table(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect());
    (lines.next().unwrap(), lines.collect())
}

fn col(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap()
}

/// Short TUO missions: `seeds` seeds at `first_seed`, swept over the elite fraction.
fn study(dir: &Path, name: &str, seeds: u32, first_seed: u32, sweep: bool) -> String {
    let mut spec = format!(
        "kind = \"mission\"\nseeds = {seeds}\nfirst_seed = {first_seed}\nbackend = \"cpu\"\n\
         [config]\nplanner.candidates = 30\nplanner.iterations = 2\n"
    );
    if sweep {
        spec.push_str("[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2, 0.3]\n");
    } else {
        spec.push_str(&format!(
            "planner.actuation_weight = {}\n",
            seeds as f64 * 1e-4
        ));
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, spec).unwrap();
    let store = dir.join(name);
    ok(&ceslam(&[
        "study",
        path.to_str().unwrap(),
        "--out",
        store.to_str().unwrap(),
        "-q",
    ]));
    store.to_str().unwrap().to_string()
}

/// The exact two-sided signed-rank p-value by enumerating every sign vector: zeros dropped,
/// midranks for ties, `p = min(1, 2 min(P(W ≤ w), P(W ≥ w)))`.
fn wilcoxon_brute(d: &[f64]) -> f64 {
    let d: Vec<f64> = d.iter().copied().filter(|x| *x != 0.0).collect();
    let n = d.len();
    if n == 0 {
        return 1.0;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()));
    let mut rank = vec![0.0; n];
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && d[order[j + 1]].abs() == d[order[i]].abs() {
            j += 1;
        }
        for k in i..=j {
            rank[order[k]] = (i + j) as f64 / 2.0 + 1.0;
        }
        i = j + 1;
    }
    let w: f64 = (0..n).filter(|&k| d[k] > 0.0).map(|k| rank[k]).sum();
    let (mut le, mut ge) = (0u64, 0u64);
    for signs in 0..1u64 << n {
        let s: f64 = (0..n)
            .filter(|&k| signs >> k & 1 == 1)
            .map(|k| rank[k])
            .sum();
        le += u64::from(s <= w + 1e-9);
        ge += u64::from(s >= w - 1e-9);
    }
    let total = (1u64 << n) as f64;
    (2.0 * (le.min(ge) as f64) / total).min(1.0)
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: compare.csv {a}, recomputed {b}"
    );
}

#[test]
fn compare_matches_an_independent_computation() {
    let dir = common::Scratch::new("compare", "independent");
    let store = study(&dir, "s", 6, 1, true);
    let out = ok(&ceslam(&[
        "study",
        "compare",
        &store,
        "--reference",
        "planner.elite_fraction=0.1",
        "--metric",
        "observed_controlled",
        "--metric",
        "trace_controlled",
    ]));
    assert!(
        out.contains("paired by seed against planner.elite_fraction=0.1 (6 seeds)"),
        "{out}"
    );
    assert!(out.contains("Holm"), "{out}");
    let (rh, runs) = table(&Path::new(&store).join("runs.csv"));
    let (ch, rows) = table(&Path::new(&store).join("compare.csv"));
    for c in [
        "arm",
        "metric",
        "n",
        "mean_diff",
        "ci_lo",
        "ci_hi",
        "median_diff",
        "median_lo",
        "median_hi",
        "wilcoxon_p",
        "holm_p",
        "wins",
        "ties",
        "losses",
        "rel_diff",
    ] {
        assert!(ch.iter().any(|h| h == c), "compare.csv lacks `{c}`: {ch:?}");
    }
    assert_eq!(rows.len(), 4, "2 arms × 2 metrics");
    // t(0.975, 5) from any table of Student's t (e.g. NIST/SEMATECH 1.3.6.7.2).
    let t975_5 = 2.570_581_836_614_74;
    for (metric, lower_better) in [("observed_controlled", false), ("trace_controlled", true)] {
        let values = |fraction: &str| -> Vec<f64> {
            let mut v: Vec<(u64, f64)> = runs
                .iter()
                .filter(|r| r[col(&rh, "planner.elite_fraction")] == fraction)
                .map(|r| {
                    (
                        r[col(&rh, "seed")].parse().unwrap(),
                        r[col(&rh, metric)].parse().unwrap(),
                    )
                })
                .collect();
            v.sort_by_key(|p| p.0);
            v.into_iter().map(|p| p.1).collect()
        };
        let reference = values("0.1");
        let mut ps = Vec::new();
        for arm in ["0.2", "0.3"] {
            let a = values(arm);
            let d: Vec<f64> = a.iter().zip(&reference).map(|(x, y)| x - y).collect();
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let half = t975_5 * sd / n.sqrt();
            let mut sorted = d.clone();
            sorted.sort_by(f64::total_cmp);
            let median = 0.5 * (sorted[2] + sorted[3]);
            let better = |x: f64, y: f64| if lower_better { x < y } else { x > y };
            let wins = a
                .iter()
                .zip(&reference)
                .filter(|(x, y)| better(**x, **y))
                .count();
            let ties = a.iter().zip(&reference).filter(|(x, y)| x == y).count();
            let row = rows
                .iter()
                .find(|r| {
                    r[col(&ch, "arm")] == format!("planner.elite_fraction={arm}")
                        && r[col(&ch, "metric")] == metric
                })
                .unwrap_or_else(|| panic!("no row for {arm} {metric}"));
            let num = |c: &str| row[col(&ch, c)].parse::<f64>().unwrap();
            let what = format!("{arm} {metric}");
            assert_eq!(num("n"), 6.0, "{what}");
            close(num("mean_diff"), mean, &format!("{what} mean"));
            // The interval's centre is the mean; its half-width t·s/√n agrees with the table's
            // t to statrs's inverse-CDF accuracy (a numerical root, about 1e-8 relative).
            close(
                0.5 * (num("ci_lo") + num("ci_hi")),
                mean,
                &format!("{what} ci centre"),
            );
            let got = 0.5 * (num("ci_hi") - num("ci_lo"));
            assert!(
                (got - half).abs() <= 1e-7 * half,
                "{what}: half-width {got}, recomputed {half}"
            );
            close(num("median_diff"), median, &format!("{what} median"));
            // n = 6 at 95 %: P(Bin(6, ½) ≤ 0) = 1/64 ≤ 0.025 < 7/64, so k = 1: [min, max].
            close(num("median_lo"), sorted[0], &format!("{what} median_lo"));
            close(num("median_hi"), sorted[5], &format!("{what} median_hi"));
            let p = wilcoxon_brute(&d);
            close(num("wilcoxon_p"), p, &format!("{what} wilcoxon"));
            assert_eq!(num("wins") as usize, wins, "{what}");
            assert_eq!(num("ties") as usize, ties, "{what}");
            assert_eq!(num("losses") as usize, 6 - wins - ties, "{what}");
            let ref_mean = reference.iter().sum::<f64>() / n;
            close(
                num("rel_diff"),
                mean / ref_mean.abs(),
                &format!("{what} rel"),
            );
            ps.push((p, num("holm_p")));
        }
        // Holm over two arms: the smaller p doubled, the larger at least that, capped at 1.
        let (lo, hi) = if ps[0].0 <= ps[1].0 {
            (ps[0], ps[1])
        } else {
            (ps[1], ps[0])
        };
        let first = (2.0 * lo.0).min(1.0);
        close(lo.1, first, &format!("{metric} Holm of the smaller"));
        close(
            hi.1,
            hi.0.max(first).min(1.0),
            &format!("{metric} Holm of the larger"),
        );
    }
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&store).join("compare.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(json["reference"], "planner.elite_fraction=0.1");
    assert_eq!(json["rows"].as_array().unwrap().len(), 4);
    // aggregate.csv's tails: type-7 percentiles (numpy's default) and the worst tenth, here the
    // single lowest of six seeds of a higher-is-better count.
    let (ah, agg) = table(&Path::new(&store).join("aggregate.csv"));
    let row = agg
        .iter()
        .find(|r| {
            r[col(&ah, "planner.elite_fraction")] == "0.1"
                && r[col(&ah, "metric")] == "observed_controlled"
        })
        .unwrap();
    let mut xs: Vec<f64> = runs
        .iter()
        .filter(|r| r[col(&rh, "planner.elite_fraction")] == "0.1")
        .map(|r| r[col(&rh, "observed_controlled")].parse().unwrap())
        .collect();
    xs.sort_by(f64::total_cmp);
    let type7 = |q: f64| {
        let h = q * 5.0;
        let lo = h.floor() as usize;
        xs[lo] + (h - lo as f64) * (xs[(lo + 1).min(5)] - xs[lo])
    };
    for (c, want) in [
        ("p10", type7(0.1)),
        ("p50", type7(0.5)),
        ("p90", type7(0.9)),
        ("worst10_mean", xs[0]),
    ] {
        close(row[col(&ah, c)].parse().unwrap(), want, c);
    }
    // The forest plot is drawn beside the store's other figures.
    ok(&ceslam(&["plot", &store]));
    assert!(Path::new(&store).join("figures/forest.svg").exists());
}

#[test]
fn compare_names_stores_and_refuses_what_cannot_be_paired() {
    let dir = common::Scratch::new("compare", "refusals");
    let a = study(&dir, "a", 4, 1, false);
    let b = study(&dir, "b", 4, 1, false);
    let short = study(&dir, "short", 3, 1, false);
    let swept = study(&dir, "swept", 4, 1, true);
    // Two stores without axes: arms named by store.
    let out = ok(&ceslam(&[
        "study",
        "compare",
        &a,
        &b,
        "--reference",
        "store=a",
        "--out",
        dir.join("ab").to_str().unwrap(),
    ]));
    assert!(out.contains("store=b"), "{out}");
    assert!(dir.join("ab/compare.csv").exists());
    refused(
        &ceslam(&["study", "compare", &a, &b, "--reference", "store=c"]),
        &["matches no arm", "store=a", "store=b"],
    );
    refused(
        &ceslam(&[
            "study",
            "compare",
            &swept,
            "--reference",
            "planner.candidates=30",
        ]),
        &["matches no arm"],
    );
    refused(
        &ceslam(&["study", "compare", &a, &short, "--reference", "store=a"]),
        &["not paired", "store=short", "lacks seeds [4]"],
    );
    refused(
        &ceslam(&[
            "study",
            "compare",
            &a,
            &b,
            "--reference",
            "store=a",
            "--metric",
            "no_such",
        ]),
        &["no_such", "allowed"],
    );
    refused(
        &ceslam(&[
            "study",
            "compare",
            &a,
            &b,
            "--reference",
            "store=a",
            "--metric",
            "pose_nees_controlled",
        ]),
        &["pose_nees_controlled:lower"],
    );
    ok(&ceslam(&[
        "study",
        "compare",
        &a,
        &b,
        "--reference",
        "store=a",
        "--metric",
        "pose_nees_controlled:lower",
        "--out",
        dir.join("ab").to_str().unwrap(),
    ]));
    refused(
        &ceslam(&["study", "compare", &a, "--reference", "arm"]),
        &["KEY=VALUE"],
    );
}

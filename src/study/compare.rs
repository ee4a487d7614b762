//! `ceslam study compare`: every arm of one or more stores against a reference arm, paired by
//! seed, metric by metric ([`super::paired`] for the statistics).
//!
//! An *arm* is one grid point of a store: its axis values (the named arms of a spec are the
//! `arm` axis, `docs/STUDIES.md`), or, for a store without axes, the store itself. Arms of
//! several stores are labelled by their `KEY=VALUE` pairs; where two stores give the same label
//! (two specs with the same axes, or none) the store's folder name comes first, as `store=NAME`.
//! The reference is the one arm whose pairs include every `KEY=VALUE` of the selector
//! (`--reference arm=expected`, `--reference planner.replan=box,planner.rollout_budget=200`,
//! `--reference store=cold`).
//!
//! For each other arm and each metric the differences are arm − reference at every seed both
//! hold; an arm whose seeds are not the reference's is refused, naming the seeds. The p-values of
//! the arms of one metric are adjusted together by Holm's step-down method (the family is the
//! arms compared on that metric; the metrics are separate questions and are not adjusted
//! against each other).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::paired::{holm, paired, Better, Paired};
use super::runs::parse_metric;
use super::store::StoreData;
use crate::error::{Error, Result};

/// Which way a metric of `runs.csv` is better, for the metrics that have one (`None`: the
/// NEES, counts of sectors or iterations and the like, which are diagnostics rather than
/// goals; they can still be compared by naming a direction, see [`Comparison::new`]).
pub fn metric_better(name: &str) -> Option<Better> {
    match name {
        "tuo_controlled"
        | "tuo_uncontrolled"
        | "observation_ratio"
        | "observed_controlled"
        | "observed_uncontrolled"
        | "mapped_controlled"
        | "mapped_uncontrolled"
        | "improvement" => Some(Better::Higher),
        "trace_controlled" | "trace_uncontrolled" | "rmse_controlled" | "rmse_uncontrolled"
        | "predicted_cost" | "realised_cost" | "null_cost" | "ce_best" | "rollouts" => {
            Some(Better::Lower)
        }
        _ => None,
    }
}

/// The metrics compared when none is named: those of a mission or sector store that have a
/// direction and are goals rather than bookkeeping.
pub const DEFAULT_METRICS: [&str; 7] = [
    "tuo_controlled",
    "trace_controlled",
    "rmse_controlled",
    "realised_cost",
    "ce_best",
    "improvement",
    "null_cost",
];

/// One arm: a grid point of a store, with its runs' metrics by seed.
#[derive(Clone, Debug)]
pub struct Arm {
    /// `KEY=VALUE` pairs, in axis order (`store=NAME` first where needed).
    pub pairs: Vec<(String, String)>,
    /// The store it comes from.
    pub store: PathBuf,
    /// Metric values by seed (the store's metric columns, `true`/`false` as 1/0).
    pub by_seed: BTreeMap<u64, Vec<f64>>,
    /// The store's metric names (the columns of `by_seed`'s rows).
    pub metrics: Vec<String>,
}

impl Arm {
    /// The label: `key=value` pairs joined by `,`.
    pub fn label(&self) -> String {
        self.pairs
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// Whether every pair of `selector` is one of the arm's.
    pub fn matches(&self, selector: &[(String, String)]) -> bool {
        selector.iter().all(|s| self.pairs.contains(s))
    }

    fn values(&self, metric: &str, seeds: &[u64]) -> Option<Vec<f64>> {
        let m = self.metrics.iter().position(|x| x == metric)?;
        Some(seeds.iter().map(|s| self.by_seed[s][m]).collect())
    }
}

/// One row of `compare.csv`: one arm against the reference on one metric.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// The arm's label.
    pub arm: String,
    /// The metric.
    pub metric: String,
    /// `lower` or `higher`: which way is better.
    pub better: &'static str,
    /// The arm's mean over the pairs (`ref_mean + mean_diff`).
    pub arm_mean: f64,
    /// The statistics of the paired differences.
    #[serde(flatten)]
    pub stats: Paired,
    /// Holm-adjusted Wilcoxon p-value over the arms compared on this metric.
    pub holm_p: f64,
}

/// The columns of `compare.csv`, in order.
pub const COMPARE_COLUMNS: [&str; 23] = [
    "arm",
    "metric",
    "better",
    "n",
    "dropped",
    "ref_mean",
    "arm_mean",
    "mean_diff",
    "ci_lo",
    "ci_hi",
    "median_diff",
    "median_lo",
    "median_hi",
    "hl_diff",
    "hl_lo",
    "hl_hi",
    "wilcoxon_p",
    "wilcoxon_exact",
    "holm_p",
    "wins",
    "ties",
    "losses",
    "rel_diff",
];

/// A whole comparison, as written to `compare.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    /// The reference arm's label.
    pub reference: String,
    /// Seeds paired (those of the reference).
    pub seeds: usize,
    /// Confidence level of the intervals (the reference store's).
    pub confidence: f64,
    /// The stores compared.
    pub stores: Vec<String>,
    /// One row per arm and metric, metric-major in the order asked, arms in store and grid
    /// order.
    pub rows: Vec<Row>,
}

/// The arms of `stores` ([`Arm`]; labels made unique as the module docs say).
pub fn arms_of(stores: &[StoreData]) -> Result<Vec<Arm>> {
    let mut arms: Vec<Arm> = Vec::new();
    for data in stores {
        let axes = data.info.axes.len();
        let first_metric = 3 + axes;
        let mut by_grid: BTreeMap<u64, Arm> = BTreeMap::new();
        for r in &data.runs {
            let grid: u64 = r[1].parse().map_err(|_| bad_row(&data.dir, &r[1]))?;
            let seed: u64 = r[2].parse().map_err(|_| bad_row(&data.dir, &r[2]))?;
            let arm = by_grid.entry(grid).or_insert_with(|| Arm {
                pairs: data
                    .info
                    .axes
                    .iter()
                    .zip(&r[3..first_metric])
                    .map(|(a, v)| (a.key.clone(), v.clone()))
                    .collect(),
                store: data.dir.clone(),
                by_seed: BTreeMap::new(),
                metrics: data.info.metrics.clone(),
            });
            let values = r[first_metric..first_metric + data.info.metrics.len()]
                .iter()
                .map(|v| parse_metric(v))
                .collect();
            arm.by_seed.insert(seed, values);
        }
        arms.extend(by_grid.into_values());
    }
    // Unique labels: the store's name first where two stores give one label.
    let labels: Vec<String> = arms.iter().map(Arm::label).collect();
    let stores_of = |label: &str| {
        let mut dirs: Vec<&Path> = arms
            .iter()
            .zip(&labels)
            .filter(|(_, l)| *l == label)
            .map(|(a, _)| a.store.as_path())
            .collect();
        dirs.dedup();
        dirs.len()
    };
    let clash: Vec<bool> = labels.iter().map(|l| stores_of(l) > 1).collect();
    for (arm, clash) in arms.iter_mut().zip(clash) {
        if clash || arm.pairs.is_empty() {
            let name = arm.store.file_name().map_or_else(
                || arm.store.display().to_string(),
                |n| n.to_string_lossy().into(),
            );
            arm.pairs.insert(0, ("store".into(), name));
        }
    }
    let labels: Vec<String> = arms.iter().map(Arm::label).collect();
    for (i, l) in labels.iter().enumerate() {
        if labels[..i].contains(l) {
            return Err(Error::Compare(format!(
                "two arms are both labelled `{l}` (stores with the same folder name?); compare stores in folders of different names"
            )));
        }
    }
    Ok(arms)
}

fn bad_row(dir: &Path, field: &str) -> Error {
    Error::Store {
        path: dir.to_path_buf(),
        message: format!("runs.csv: `{field}` is not an integer"),
        source: None,
    }
}

/// Parses `KEY=VALUE[,KEY=VALUE...]`.
pub fn parse_selector(text: &str) -> Result<Vec<(String, String)>> {
    let bad = || {
        Error::Compare(format!(
            "--reference `{text}`; allowed: KEY=VALUE[,KEY=VALUE...] naming one arm, e.g. arm=expected or planner.replan=box"
        ))
    };
    let mut out = Vec::new();
    for part in text.split(',') {
        let (k, v) = part.split_once('=').ok_or_else(bad)?;
        let (k, v) = (k.trim(), v.trim());
        if k.is_empty() || v.is_empty() {
            return Err(bad());
        }
        out.push((k.to_string(), v.to_string()));
    }
    Ok(out)
}

impl Comparison {
    /// Compares every arm of `stores` with the one `reference` selects, on `metrics` (empty:
    /// [`DEFAULT_METRICS`] that the stores hold). A metric without a direction
    /// ([`metric_better`]) is taken as lower-is-better when written `NAME:lower` and
    /// higher-is-better as `NAME:higher`; a suffix also overrides a known direction.
    pub fn new(
        stores: &[StoreData],
        reference: &[(String, String)],
        metrics: &[String],
    ) -> Result<Comparison> {
        let arms = arms_of(stores)?;
        let listed = || arms.iter().map(Arm::label).collect::<Vec<_>>().join("; ");
        let chosen: Vec<usize> = (0..arms.len())
            .filter(|&i| arms[i].matches(reference))
            .collect();
        let selector = reference
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(",");
        let r = match chosen.as_slice() {
            [r] => *r,
            [] => {
                return Err(Error::Compare(format!(
                    "--reference {selector} matches no arm; the arms are: {}",
                    listed()
                )))
            }
            many => {
                return Err(Error::Compare(format!(
                    "--reference {selector} matches {} arms ({}); add KEY=VALUE pairs until it names one",
                    many.len(),
                    many.iter()
                        .map(|&i| arms[i].label())
                        .collect::<Vec<_>>()
                        .join("; ")
                )))
            }
        };
        if arms.len() < 2 {
            return Err(Error::Compare(format!(
                "only one arm ({}) in the stores; compare needs a reference and at least one other arm",
                arms[r].label()
            )));
        }
        let seeds: Vec<u64> = arms[r].by_seed.keys().copied().collect();
        for (i, a) in arms.iter().enumerate() {
            if i == r {
                continue;
            }
            let theirs: Vec<u64> = a.by_seed.keys().copied().collect();
            if theirs != seeds {
                let missing: Vec<String> = seeds
                    .iter()
                    .filter(|s| !a.by_seed.contains_key(s))
                    .map(u64::to_string)
                    .collect();
                let extra: Vec<String> = theirs
                    .iter()
                    .filter(|s| !arms[r].by_seed.contains_key(s))
                    .map(u64::to_string)
                    .collect();
                return Err(Error::Compare(format!(
                    "arm {} is not paired with the reference {}: it lacks seeds [{}] and has seeds the reference lacks [{}]; compare stores run on the same seeds (finish or resume the incomplete one)",
                    a.label(),
                    arms[r].label(),
                    shorten(&missing),
                    shorten(&extra)
                )));
            }
        }
        let wanted: Vec<String> = if metrics.is_empty() {
            DEFAULT_METRICS
                .iter()
                .filter(|m| arms.iter().all(|a| a.metrics.iter().any(|x| x == *m)))
                .map(|m| m.to_string())
                .collect()
        } else {
            metrics.to_vec()
        };
        let confidence = stores
            .iter()
            .find(|s| s.dir == arms[r].store)
            .map_or(super::stats::DEFAULT_CONFIDENCE, |s| s.info.confidence);
        let mut rows = Vec::new();
        for spec in &wanted {
            let (name, better) = metric_direction(spec, &arms)?;
            let reference_values = arms[r].values(&name, &seeds).expect("checked");
            let mut block: Vec<Row> = Vec::new();
            for (i, a) in arms.iter().enumerate() {
                if i == r {
                    continue;
                }
                let values = a.values(&name, &seeds).expect("checked");
                let p = paired(&values, &reference_values, confidence, better);
                block.push(Row {
                    arm: a.label(),
                    metric: name.clone(),
                    better: match better {
                        Better::Lower => "lower",
                        Better::Higher => "higher",
                    },
                    arm_mean: p.ref_mean + p.mean_diff,
                    stats: p,
                    holm_p: f64::NAN,
                });
            }
            let ps: Vec<f64> = block.iter().map(|b| b.stats.wilcoxon_p).collect();
            for (b, h) in block.iter_mut().zip(holm(&ps)) {
                b.holm_p = h;
            }
            rows.extend(block);
        }
        Ok(Comparison {
            reference: arms[r].label(),
            seeds: seeds.len(),
            confidence,
            stores: stores.iter().map(|s| s.dir.display().to_string()).collect(),
            rows,
        })
    }

    /// `compare.csv`.
    pub fn csv(&self) -> String {
        let mut out = COMPARE_COLUMNS.join(",");
        out.push('\n');
        for r in &self.rows {
            let s = &r.stats;
            let fields = [
                r.arm.clone(),
                r.metric.clone(),
                r.better.to_string(),
                s.n.to_string(),
                s.dropped.to_string(),
                format!("{}", s.ref_mean),
                format!("{}", r.arm_mean),
                format!("{}", s.mean_diff),
                format!("{}", s.ci_lo),
                format!("{}", s.ci_hi),
                format!("{}", s.median_diff),
                format!("{}", s.median_lo),
                format!("{}", s.median_hi),
                format!("{}", s.hl_diff),
                format!("{}", s.hl_lo),
                format!("{}", s.hl_hi),
                format!("{}", s.wilcoxon_p),
                s.wilcoxon_exact.to_string(),
                format!("{}", r.holm_p),
                s.wins.to_string(),
                s.ties.to_string(),
                s.losses.to_string(),
                format!("{}", s.rel_diff),
            ];
            out.push_str(&String::from_utf8_lossy(&super::store::csv_line(&fields)));
        }
        out
    }

    /// `compare.json`: the reference, the level, the stores and the rows (`NaN` as `null`).
    pub fn json(&self) -> String {
        let mut v = serde_json::to_value(self).expect("comparison serialises");
        // serde_json writes NaN as null already; infinities cannot occur (finite pairs only).
        if let Some(o) = v.as_object_mut() {
            o.insert(
                "ceslam_version".into(),
                crate::output::VERSION.to_string().into(),
            );
        }
        serde_json::to_string_pretty(&v).expect("comparison serialises") + "\n"
    }

    /// The printed table: per metric, one line per arm.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let level = super::stats::percent(self.confidence);
        let mut t = String::new();
        let _ = writeln!(
            t,
            "paired by seed against {} ({} seeds); differences are arm − reference; {level}% intervals; Holm over the arms of each metric",
            self.reference, self.seeds
        );
        let mut metric = "";
        for r in &self.rows {
            if r.metric != metric {
                metric = &r.metric;
                let _ = writeln!(t);
                let _ = writeln!(
                    t,
                    "{} ({} is better)  reference mean {}",
                    r.metric,
                    r.better,
                    sig(r.stats.ref_mean)
                );
                let _ = writeln!(
                    t,
                    "  {:<34} {:>4} {:>11} {:>25} {:>11} {:>25} {:>8} {:>9} {:>9} {:>9}",
                    "arm",
                    "n",
                    "mean diff",
                    format!("t {level}% CI"),
                    "median",
                    format!("sign-test {level}% CI"),
                    "rel",
                    "Wilcoxon",
                    "Holm p",
                    "W/T/L"
                );
            }
            let s = &r.stats;
            let _ = writeln!(
                t,
                "  {:<34} {:>4} {:>11} {:>25} {:>11} {:>25} {:>8} {:>9} {:>9} {:>9}",
                r.arm,
                s.n,
                sig(s.mean_diff),
                format!("[{}, {}]", sig(s.ci_lo), sig(s.ci_hi)),
                sig(s.median_diff),
                format!("[{}, {}]", sig(s.median_lo), sig(s.median_hi)),
                if s.rel_diff.is_finite() {
                    format!("{:+.2}%", 100.0 * s.rel_diff)
                } else {
                    "-".into()
                },
                pval(s.wilcoxon_p),
                pval(r.holm_p),
                format!("{}/{}/{}", s.wins, s.ties, s.losses)
            );
        }
        t
    }
}

/// A metric named on the command line, with its direction.
fn metric_direction(spec: &str, arms: &[Arm]) -> Result<(String, Better)> {
    let (name, suffix) = match spec.rsplit_once(':') {
        Some((n, s)) => (n, Some(s)),
        None => (spec, None),
    };
    let better = match suffix {
        Some("lower") => Better::Lower,
        Some("higher") => Better::Higher,
        Some(other) => {
            return Err(Error::Compare(format!(
                "--metric {spec}: direction `{other}`; allowed: NAME, NAME:lower or NAME:higher"
            )))
        }
        None => metric_better(name).ok_or_else(|| {
            Error::Compare(format!(
                "--metric {name} has no better direction of its own; allowed: write {name}:lower or {name}:higher"
            ))
        })?,
    };
    if let Some(a) = arms.iter().find(|a| !a.metrics.iter().any(|m| m == name)) {
        return Err(Error::Compare(format!(
            "--metric {name}: not a metric of the store of arm {}; allowed: {}",
            a.label(),
            a.metrics.join(", ")
        )));
    }
    Ok((name.to_string(), better))
}

fn shorten(items: &[String]) -> String {
    if items.len() <= 10 {
        items.join(", ")
    } else {
        format!("{}, … ({} in all)", items[..10].join(", "), items.len())
    }
}

/// Four significant digits, `-` for NaN.
fn sig(x: f64) -> String {
    if !x.is_finite() {
        return if x.is_nan() {
            "-".into()
        } else {
            format!("{x}")
        };
    }
    if x == 0.0 {
        return "0".into();
    }
    let digits = (3 - crate::math::log10(x.abs()).floor() as i32).clamp(0, 12) as usize;
    if x.abs() >= 1e6 || x.abs() < 1e-4 {
        format!("{x:.3e}")
    } else {
        format!("{x:.digits$}")
    }
}

fn pval(p: f64) -> String {
    if p.is_nan() {
        "-".into()
    } else if p < 1e-4 {
        format!("{p:.1e}")
    } else {
        format!("{p:.4}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selectors_parse_and_refuse() {
        assert_eq!(
            parse_selector("arm=expected").unwrap(),
            [("arm".to_string(), "expected".to_string())]
        );
        assert_eq!(
            parse_selector("planner.replan=box, planner.rollout_budget=200")
                .unwrap()
                .len(),
            2
        );
        for bad in ["arm", "=x", "arm=", "a=b,,c=d"] {
            let e = parse_selector(bad).unwrap_err().to_string();
            assert!(e.contains("KEY=VALUE"), "{bad}: {e}");
        }
    }

    #[test]
    fn directions_are_known_for_goals_only() {
        assert_eq!(metric_better("trace_controlled"), Some(Better::Lower));
        assert_eq!(metric_better("tuo_controlled"), Some(Better::Higher));
        assert_eq!(metric_better("pose_nees_controlled"), None);
        for m in DEFAULT_METRICS {
            assert!(metric_better(m).is_some(), "{m}");
        }
    }

    #[test]
    fn numbers_print_with_four_significant_digits() {
        assert_eq!(sig(-2.63456), "-2.635");
        assert_eq!(sig(1234.5678), "1235");
        assert_eq!(sig(0.012345), "0.01235");
        assert_eq!(sig(f64::NAN), "-");
        assert_eq!(pval(0.01834), "0.0183");
    }
}

//! `aggregate.csv`: per grid point and metric, n, mean, std and the t interval of the mean at
//! the store's confidence level (`ci95_lo`, `ci95_hi` at 0.95; `ci90_lo`, … at 0.90), then the
//! tails across seeds: `p10`, `p50`, `p90` and `worst10_mean`, the mean of the worst tenth of
//! the seeds for a metric with a direction ([`crate::study::compare::metric_better`]).

use std::collections::BTreeMap;

use super::super::compare::metric_better;
use super::super::paired::Better;
use super::super::runs::parse_metric;
use super::super::stats::{percent, Stats, Tails};
use super::info::StoreInfo;
use super::rows::csv_line;

/// The header of `aggregate.csv`.
pub fn aggregate_header(info: &StoreInfo) -> Vec<String> {
    let mut h = vec!["grid".to_string()];
    h.extend(info.axes.iter().map(|a| a.key.clone()));
    h.extend(["metric", "n", "mean", "std"].map(String::from));
    let level = percent(info.confidence);
    h.extend([format!("ci{level}_lo"), format!("ci{level}_hi")]);
    h.extend(["p10", "p50", "p90", "worst10_mean"].map(String::from));
    h
}

/// `aggregate.csv` of `runs` (rows of `runs.csv`).
pub fn aggregate_csv(info: &StoreInfo, runs: &[Vec<String>]) -> Vec<u8> {
    let axes = info.axes.len();
    let mut groups: BTreeMap<u64, Vec<&Vec<String>>> = BTreeMap::new();
    for r in runs {
        groups
            .entry(r[1].parse().expect("grid index"))
            .or_default()
            .push(r);
    }
    let mut out = csv_line(&aggregate_header(info));
    for (g, rows) in groups {
        for (m, name) in info.metrics.iter().enumerate() {
            let values: Vec<f64> = rows
                .iter()
                .map(|r| parse_metric(&r[3 + axes + m]))
                .collect();
            let s = Stats::at(&values, info.confidence);
            let direction = metric_better(name).map(|b| b == Better::Lower);
            let t = Tails::of(&values, direction);
            let mut fields = vec![g.to_string()];
            fields.extend(rows[0][3..3 + axes].iter().cloned());
            fields.push(name.clone());
            fields.push(s.n.to_string());
            fields.extend(
                [
                    s.mean,
                    s.std,
                    s.lo,
                    s.hi,
                    t.p10,
                    t.p50,
                    t.p90,
                    t.worst10_mean,
                ]
                .map(|v| format!("{v}")),
            );
            out.extend(csv_line(&fields));
        }
    }
    out
}

//! `aggregate.csv`: per grid point and metric, n, mean, std and the t interval of the mean at
//! the store's confidence level (`ci95_lo`, `ci95_hi` at 0.95; `ci90_lo`, … at 0.90).

use std::collections::BTreeMap;

use super::super::runs::parse_metric;
use super::super::stats::{percent, Stats};
use super::info::StoreInfo;
use super::rows::csv_line;

/// The header of `aggregate.csv`.
pub fn aggregate_header(info: &StoreInfo) -> Vec<String> {
    let mut h = vec!["grid".to_string()];
    h.extend(info.axes.iter().map(|a| a.key.clone()));
    h.extend(["metric", "n", "mean", "std"].map(String::from));
    let level = percent(info.confidence);
    h.extend([format!("ci{level}_lo"), format!("ci{level}_hi")]);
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
            let mut fields = vec![g.to_string()];
            fields.extend(rows[0][3..3 + axes].iter().cloned());
            fields.push(name.clone());
            fields.push(s.n.to_string());
            fields.extend([s.mean, s.std, s.lo, s.hi].map(|v| format!("{v}")));
            out.extend(csv_line(&fields));
        }
    }
    out
}

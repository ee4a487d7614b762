//! The figures of a study store: for each swept key, one sheet with a panel per metric, the
//! metric's mean against the key's values with its t interval at the store's confidence level
//! (`confidence` in the spec, 95% by default; a band for numeric keys, error bars for others).
//!
//! - A metric's `_controlled` and `_uncontrolled` columns share one panel (solid and dashed).
//! - Metrics that are constant across the runs are left out (a pair only when both are);
//!   [`PlotOptions::metrics`](super::PlotOptions::metrics) chooses them instead.
//! - The cost metrics of a sector study (`null_cost`, `ce_best`, `improvement`) get a panel per
//!   cost function when `planner.cost` is swept: TUO and TCM costs are not on one scale.
//! - Bands of metrics that cannot be negative are clipped at zero (yes-or-no metrics also at
//!   one).
//! - The other axes' combinations are separate series (colours) when there are at most 8 of
//!   them; beyond that the runs are pooled over them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{self, Entry, Frame, Mark, TICK};
use super::{figure_dir, panels, save, span, ticks, DrawResult, Figure, FONT, PALETTE};
use crate::error::{Error, Result};
use crate::study::runs::{parse_metric, BOOLEAN_METRICS};
use crate::study::stats::Stats;
use crate::study::StoreData;

/// Which twin a line of a panel is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// A metric without twins.
    Single,
    /// The controlled twin (solid).
    Controlled,
    /// The uncontrolled twin (dashed).
    Uncontrolled,
}

/// One series of a panel: its label and, per value of the key, the statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// The other axes' values, `key = value, …` (empty when pooled or alone).
    pub label: String,
    /// Index of the other axes' combination (its colour).
    pub group: usize,
    /// Which twin.
    pub role: Role,
    /// Per value index of the key: the statistics of the metric.
    pub points: Vec<(usize, Stats)>,
}

/// One panel of a sheet.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Its title: the metric (a pair's stem), and the cost function when split by it.
    pub title: String,
    /// The `runs.csv` columns drawn.
    pub metrics: Vec<String>,
    /// Whether the metric cannot be negative (bands clipped at zero).
    pub nonnegative: bool,
    /// Its series.
    pub series: Vec<Series>,
    /// Values left out of the means for being infinite (an infeasible null profile's cost).
    pub infinite: usize,
}

/// The figure of one swept key.
pub struct KeyFigure<'a> {
    data: &'a StoreData,
    axis: usize,
    /// The panels, in `runs.csv` column order.
    pub panels: Vec<Panel>,
}

/// Every metric column of a store (its metrics and `wall_s`).
pub fn metric_columns(data: &StoreData) -> Vec<String> {
    let mut m = data.info.metrics.clone();
    m.push("wall_s".into());
    m
}

/// The stems that name a `_controlled`/`_uncontrolled` pair.
fn pair_stems(columns: &[String]) -> Vec<String> {
    columns
        .iter()
        .filter_map(|c| c.strip_suffix("_controlled"))
        .filter(|s| columns.contains(&format!("{s}_uncontrolled")))
        .map(String::from)
        .collect()
}

/// The names `--metrics` accepts for `data`: its metric columns and the pairs' stems.
pub fn allowed_metrics(data: &StoreData) -> Vec<String> {
    let cols = metric_columns(data);
    let mut v = cols.clone();
    v.extend(pair_stems(&cols));
    v
}

/// Whether column `name` has one value (or none) across the runs.
pub fn is_constant(data: &StoreData, name: &str) -> bool {
    let Some(c) = data.column(name) else {
        return true;
    };
    let mut first: Option<f64> = None;
    for r in &data.runs {
        let v = parse_metric(&r[c]);
        if !v.is_finite() {
            continue;
        }
        match first {
            None => first = Some(v),
            Some(f) if f != v => return false,
            Some(_) => {}
        }
    }
    true
}

/// The metric columns to draw: `chosen` (column names or pair stems, checked), else every
/// column that is not constant across the runs, a pair kept whole when either half varies.
pub fn select_metrics(data: &StoreData, chosen: Option<&[String]>) -> Result<Vec<String>> {
    let cols = metric_columns(data);
    let stems = pair_stems(&cols);
    match chosen {
        Some(names) => {
            let mut want: Vec<String> = Vec::new();
            for n in names {
                if cols.contains(n) {
                    want.push(n.clone());
                } else if stems.contains(n) {
                    want.push(format!("{n}_controlled"));
                    want.push(format!("{n}_uncontrolled"));
                } else {
                    return Err(Error::Plot(format!(
                        "--metrics: `{n}` is not a metric of this {} study; allowed: {}",
                        data.info.kind,
                        allowed_metrics(data).join(", ")
                    )));
                }
            }
            if want.is_empty() {
                return Err(Error::Plot(format!(
                    "--metrics names no metric; allowed: {}",
                    allowed_metrics(data).join(", ")
                )));
            }
            Ok(cols.into_iter().filter(|c| want.contains(c)).collect())
        }
        None => {
            let partner = |c: &str| {
                c.strip_suffix("_controlled")
                    .map(|s| format!("{s}_uncontrolled"))
                    .or_else(|| {
                        c.strip_suffix("_uncontrolled")
                            .map(|s| format!("{s}_controlled"))
                    })
                    .filter(|p| cols.contains(p))
            };
            Ok(cols
                .iter()
                .filter(|c| {
                    !is_constant(data, c) || partner(c).is_some_and(|p| !is_constant(data, &p))
                })
                .cloned()
                .collect())
        }
    }
}

/// Whether a metric cannot be negative (costs can: TUO's are minus landmark-steps, and a
/// realised cost can fall below its prediction).
pub fn nonnegative(metric: &str) -> bool {
    !matches!(
        metric,
        "null_cost"
            | "ce_best"
            | "improvement"
            | "predicted_cost"
            | "realised_cost"
            | "realised_minus_predicted"
    )
}

/// The range a metric's values lie in, `(lower, upper)`: 0 below for metrics that cannot be
/// negative, 1 above for the yes-or-no metrics, the most sectors planned above for
/// `sectors_applied` and `sectors_planned`, and `landmarks.count` above for the mapped
/// landmarks (the largest swept value when it is swept).
pub fn metric_bounds(data: &StoreData, metric: &str) -> (Option<f64>, Option<f64>) {
    let lower = nonnegative(metric).then_some(0.0);
    let most = |col: &str| {
        data.column(col).map(|c| {
            data.runs
                .iter()
                .map(|r| parse_metric(&r[c]))
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max)
        })
    };
    let upper = if BOOLEAN_METRICS.contains(&metric) {
        Some(1.0)
    } else if metric == "sectors_applied" || metric == "sectors_planned" {
        most("sectors_planned")
    } else if metric.starts_with("mapped") {
        landmark_count(data)
    } else {
        None
    };
    (lower, upper)
}

/// The largest `landmarks.count` of a store: the largest swept value, else the base's, else
/// the default 30 when the base leaves it out.
fn landmark_count(data: &StoreData) -> Option<f64> {
    if let Some(a) = data.info.axes.iter().find(|a| a.key == "landmarks.count") {
        return a
            .values
            .iter()
            .filter_map(|v| v.parse().ok())
            .reduce(f64::max);
    }
    let base: toml::Table = data.info.identity["base"].as_str()?.parse().ok()?;
    let count = base
        .get("landmarks")
        .and_then(|l| l.get("count"))
        .and_then(|c| c.as_integer())
        .map_or(
            f64::from(crate::config::Config::default().landmarks.count),
            |c| c as f64,
        );
    Some(count)
}

/// `v` clipped to `bounds` (an interval's end beyond what the metric can be).
pub fn clip_to(v: f64, bounds: (Option<f64>, Option<f64>)) -> f64 {
    let v = bounds.0.map_or(v, |lo| v.max(lo));
    bounds.1.map_or(v, |hi| v.min(hi))
}

/// The cost metrics of a sector study, split by cost function when `planner.cost` is swept.
const COST_METRICS: [&str; 3] = ["null_cost", "ce_best", "improvement"];

impl<'a> KeyFigure<'a> {
    /// Every non-constant metric against axis `axis`.
    pub fn new(data: &'a StoreData, axis: usize) -> Self {
        let metrics = select_metrics(data, None).unwrap_or_default();
        Self::with_metrics(data, axis, &metrics)
    }

    /// The columns `metrics` (from [`select_metrics`]) against axis `axis`.
    pub fn with_metrics(data: &'a StoreData, axis: usize, metrics: &[String]) -> Self {
        let info = &data.info;
        let k = info.axes.len();
        let others: Vec<usize> = (0..k).filter(|&a| a != axis).collect();
        let combos: usize = others.iter().map(|&a| info.axes[a].values.len()).product();
        let split = combos <= 8;
        let value_index = |a: usize, label: &str| {
            info.axes[a]
                .values
                .iter()
                .position(|v| v == label)
                .unwrap_or(0)
        };
        let cost_axis = info.axes.iter().position(|a| a.key == "planner.cost");
        // Panels: (title, [(column, role)], cost filter).
        type Layout = (String, Vec<(String, Role)>, Option<String>);
        let mut layout: Vec<Layout> = Vec::new();
        for m in metrics {
            if let Some(stem) = m.strip_suffix("_uncontrolled") {
                if metrics.contains(&format!("{stem}_controlled")) {
                    continue; // drawn with its partner
                }
            }
            let lines = match m.strip_suffix("_controlled") {
                Some(stem) if metrics.contains(&format!("{stem}_uncontrolled")) => (
                    stem.to_string(),
                    vec![
                        (m.clone(), Role::Controlled),
                        (format!("{stem}_uncontrolled"), Role::Uncontrolled),
                    ],
                ),
                _ => (m.clone(), vec![(m.clone(), Role::Single)]),
            };
            match cost_axis {
                Some(a) if COST_METRICS.contains(&m.as_str()) => {
                    for v in &info.axes[a].values {
                        layout.push((
                            format!("{} ({})", lines.0, v.to_uppercase()),
                            lines.1.clone(),
                            Some(v.clone()),
                        ));
                    }
                }
                _ => layout.push((lines.0, lines.1, None)),
            }
        }
        let panels = layout
            .into_iter()
            .map(|(title, lines, cost)| {
                let mut series = Vec::new();
                let mut infinite = 0;
                for (name, role) in &lines {
                    let Some(col) = data.column(name) else {
                        continue;
                    };
                    // Keyed by the other axes' value indices, so series come in grid order.
                    type Group = (String, BTreeMap<usize, Vec<f64>>);
                    let mut groups: BTreeMap<Vec<usize>, Group> = BTreeMap::new();
                    for r in &data.runs {
                        if let (Some(a), Some(c)) = (cost_axis, &cost) {
                            if &r[3 + a] != c {
                                continue;
                            }
                        }
                        let (order, label) = if split {
                            (
                                others.iter().map(|&a| value_index(a, &r[3 + a])).collect(),
                                others
                                    .iter()
                                    .map(|&a| format!("{} = {}", info.axes[a].key, r[3 + a]))
                                    .collect::<Vec<_>>()
                                    .join(", "),
                            )
                        } else {
                            (Vec::new(), String::new())
                        };
                        groups
                            .entry(order)
                            .or_insert_with(|| (label, BTreeMap::new()))
                            .1
                            .entry(value_index(axis, &r[3 + axis]))
                            .or_default()
                            .push(parse_metric(&r[col]));
                        infinite += usize::from(parse_metric(&r[col]).is_infinite());
                    }
                    // Colours by the combination's position in the grid, the same in every
                    // panel.
                    for (order, (label, by)) in groups {
                        let group = order
                            .iter()
                            .zip(&others)
                            .fold(0, |acc, (&i, &a)| acc * info.axes[a].values.len() + i);
                        series.push(Series {
                            label,
                            group,
                            role: *role,
                            points: by
                                .into_iter()
                                .map(|(i, v)| (i, Stats::at(&v, info.confidence)))
                                .collect(),
                        });
                    }
                }
                Panel {
                    title,
                    nonnegative: lines.iter().all(|(m, _)| nonnegative(m)),
                    metrics: lines.into_iter().map(|l| l.0).collect(),
                    series,
                    infinite,
                }
            })
            .collect();
        KeyFigure { data, axis, panels }
    }

    fn numeric(&self) -> Option<Vec<f64>> {
        self.data.info.axes[self.axis]
            .values
            .iter()
            .map(|v| v.parse().ok())
            .collect()
    }

    /// The series of every panel, `(group, role)`, in order: series `k` is drawn in
    /// `PALETTE[k]`, the same in every panel.
    pub fn series_keys(&self) -> Vec<(usize, Role)> {
        let rank = |r: Role| match r {
            Role::Single => 0,
            Role::Controlled => 1,
            Role::Uncontrolled => 2,
        };
        let mut keys: Vec<(usize, Role)> = self
            .panels
            .iter()
            .flat_map(|p| p.series.iter().map(|s| (s.group, s.role)))
            .collect();
        keys.sort_by_key(|&(g, r)| (g, rank(r)));
        keys.dedup();
        keys
    }

    /// The colour of a series.
    pub fn colour(&self, s: &Series) -> RGBColor {
        let k = self
            .series_keys()
            .iter()
            .position(|&key| key == (s.group, s.role))
            .unwrap_or(0);
        PALETTE[k % PALETTE.len()]
    }

    /// The figure-wide legend: every series with its colour, line style and band (its mean
    /// and its interval).
    pub fn legend(&self) -> Vec<Entry> {
        let mut labels: BTreeMap<usize, String> = BTreeMap::new();
        for p in &self.panels {
            for s in &p.series {
                labels.entry(s.group).or_insert_with(|| s.label.clone());
            }
        }
        let level = crate::study::stats::percent(self.data.info.confidence);
        self.series_keys()
            .into_iter()
            .enumerate()
            .map(|(k, (g, role))| {
                let twin = match role {
                    Role::Single => "",
                    Role::Controlled => "controlled",
                    Role::Uncontrolled => "uncontrolled (ω_{θ} = 0)",
                };
                let label = labels.get(&g).map_or("", String::as_str);
                let name = [label, twin]
                    .into_iter()
                    .filter(|x| !x.is_empty())
                    .collect::<Vec<_>>()
                    .join(", ");
                let name = if name.is_empty() { "mean".into() } else { name };
                Entry::new(
                    format!("{name} (band: {level}% t interval)"),
                    Mark::LineBand(PALETTE[k % PALETTE.len()], role == Role::Uncontrolled),
                )
            })
            .collect()
    }
}

fn unit(metric: &str) -> &'static str {
    if metric.starts_with("tuo") {
        "time under observation, landmarks × time"
    } else if metric.starts_with("trace") {
        "length units²"
    } else if metric.starts_with("rmse") {
        "length units"
    } else if metric == "wall_s" {
        "s"
    } else if metric.starts_with("observed") {
        "landmark-steps"
    } else if metric.contains("cost") || metric == "ce_best" || metric == "improvement" {
        "cost (TUO: landmark-steps; TCM: length units²)"
    } else if BOOLEAN_METRICS.contains(&metric) {
        "fraction of runs"
    } else if metric.contains("nees") || metric.contains("ratio") {
        "ratio"
    } else {
        "count"
    }
}

impl Figure for KeyFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.panels.len() as u32;
        let cols = n.clamp(1, 4);
        (cols.max(3) * 440, 120 + 380 * n.div_ceil(cols).max(1))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let info = &self.data.info;
        let axis = &info.axes[self.axis];
        let entries = self.legend();
        let (_, h) = root.dim_in_pixel();
        let lh = frame::legend_height(root, &entries);
        frame::legend(root, &entries, h as i32 - 4)?;
        let top = root.margin(0, lh + 8, 0, 0);
        let areas = panels(
            &top,
            &format!(
                "{} study: metrics against {} (mean and {}% t interval over {} seeds)",
                info.kind,
                axis.key,
                crate::study::stats::percent(info.confidence),
                info.seeds
            ),
            self.panels.len(),
            4,
        )?;
        let numeric = self.numeric();
        let xs: Vec<f64> = match &numeric {
            Some(v) => v.clone(),
            None => (0..axis.values.len()).map(|i| i as f64).collect(),
        };
        let (x0, x1) = if numeric.is_some() {
            span(xs.iter().copied())
        } else {
            (-0.5, xs.len() as f64 - 0.5)
        };
        let categorical = numeric.is_none();
        // Ticks at the swept values when there are few (integers stay integers), else at
        // nice steps (whole numbers on an integer key).
        let xt: Vec<f64> = if categorical || xs.len() <= 8 {
            xs.clone()
        } else if ticks::all_integers(xs.iter().copied()) {
            ticks::integer(x0, x1, 8)
        } else {
            ticks::linear(x0, x1, 8)
        };
        let x_labels: Vec<String> = if categorical {
            axis.values.clone()
        } else {
            xt.iter().map(|&v| ticks::label(v, &xt)).collect()
        };
        for (panel, area) in self.panels.iter().zip(&areas) {
            let clip = |v: f64, m: &str| clip_to(v, metric_bounds(self.data, m));
            let metric0 = panel.metrics[0].as_str();
            let (mut y0, y1) = span(
                panel
                    .series
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .flat_map(|(_, st)| [st.mean, clip(st.lo, metric0), clip(st.hi, metric0)]),
            );
            if panel.nonnegative {
                y0 = y0.max(0.0);
            }
            let integral = matches!(unit(metric0), "count" | "landmark-steps") && y1 - y0 >= 3.0;
            let yt = if integral {
                ticks::integer(y0, y1, 6)
            } else {
                ticks::linear(y0, y1, 6)
            };
            let frame = Frame {
                caption: if panel.infinite > 0 {
                    format!(
                        "{} ({} runs ∞, infeasible: left out)",
                        panel.title, panel.infinite
                    )
                } else {
                    panel.title.clone()
                },
                x_desc: axis.key.clone(),
                y_desc: unit(metric0).into(),
                y_labels: yt.iter().map(|&v| ticks::label(v, &yt)).collect(),
                x_labels: x_labels.clone(),
                legend: Vec::new(),
                right: 0,
            };
            let laid = frame.lay(area)?;
            let mut chart = ChartBuilder::on(&laid.area)
                .margin_top(8)
                .margin_left(6)
                .margin_right(laid.right)
                .x_label_area_size(laid.x_label_area)
                .y_label_area_size(laid.y_label_area)
                .build_cartesian_2d(
                    ticks::Ticked::linear(x0..x1, xt.clone()),
                    ticks::Ticked::linear(y0..y1, yt.clone()),
                )?;
            let labels = axis.values.clone();
            let xt_ = xt.clone();
            let fmt = move |x: &f64| {
                if categorical {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                        labels[i as usize].clone()
                    } else {
                        String::new()
                    }
                } else {
                    ticks::label(*x, &xt_)
                }
            };
            chart
                .configure_mesh()
                .light_line_style(TRANSPARENT)
                .bold_line_style(BLACK.mix(0.08))
                .x_label_formatter(&fmt)
                .y_label_formatter(&|y| ticks::label(*y, &yt))
                .label_style((FONT, TICK))
                .draw()?;
            let count = panel.series.len().max(1) as f64;
            for (k, s) in panel.series.iter().enumerate() {
                let c = self.colour(s);
                let shift = if categorical {
                    0.3 * (k as f64 - (count - 1.0) / 2.0) / count
                } else {
                    0.0
                };
                let m = panel
                    .metrics
                    .get(usize::from(s.role == Role::Uncontrolled))
                    .map_or(metric0, String::as_str);
                let pts: Vec<(f64, Stats)> = s
                    .points
                    .iter()
                    .filter(|(_, st)| st.mean.is_finite())
                    .map(|&(i, st)| (xs[i] + shift, st))
                    .collect();
                let band: Vec<(f64, f64, f64)> = pts
                    .iter()
                    .filter(|(_, st)| st.lo.is_finite())
                    .map(|&(x, st)| (x, clip(st.lo, m), clip(st.hi, m)))
                    .collect();
                let dashed = s.role == Role::Uncontrolled;
                let alpha = if dashed { 0.12 } else { 0.22 };
                if categorical {
                    chart.draw_series(band.iter().map(|&(x, lo, hi)| {
                        ErrorBar::new_vertical(x, lo, 0.5 * (lo + hi), hi, c.stroke_width(2), 8)
                    }))?;
                } else if band.len() >= 2 {
                    let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.1)).collect();
                    poly.extend(band.iter().rev().map(|b| (b.0, b.2)));
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, c.mix(alpha).filled())))?;
                }
                let line: Vec<(f64, f64)> = pts.iter().map(|&(x, st)| (x, st.mean)).collect();
                if !categorical {
                    if dashed {
                        chart.draw_series(DashedLineSeries::new(
                            line.clone(),
                            8,
                            5,
                            c.stroke_width(2),
                        ))?;
                    } else {
                        chart.draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))?;
                    }
                }
                if dashed {
                    chart
                        .draw_series(line.iter().map(|&p| Circle::new(p, 4, c.stroke_width(2))))?;
                } else {
                    chart.draw_series(line.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
                }
            }
        }
        Ok(())
    }
}

/// Draws one figure per swept key of the store `dir` into `out` (default `<dir>/figures`),
/// named `vs_<key>` with every character but letters and digits replaced by `_`.
pub fn study_figures(dir: &Path, out: Option<&Path>) -> Result<Vec<PathBuf>> {
    study_figures_with(dir, out, None)
}

/// [`study_figures`] with the metrics chosen (see [`select_metrics`]).
pub fn study_figures_with(
    dir: &Path,
    out: Option<&Path>,
    metrics: Option<&[String]>,
) -> Result<Vec<PathBuf>> {
    let data = StoreData::read(dir)?;
    if data.info.axes.is_empty() {
        return Err(Error::Plot(format!(
            "{}: the study has no sweep axes, so there is nothing to draw against",
            dir.display()
        )));
    }
    if data.runs.is_empty() {
        return Err(Error::Plot(format!("{}: no runs yet", dir.display())));
    }
    let chosen = select_metrics(&data, metrics)?;
    if chosen.is_empty() {
        return Err(Error::Plot(format!(
            "{}: every metric is constant across the runs; name some with --metrics (allowed: {})",
            dir.display(),
            allowed_metrics(&data).join(", ")
        )));
    }
    let out = figure_dir(dir, out)?;
    let mut files = Vec::new();
    for (a, axis) in data.info.axes.iter().enumerate() {
        let name: String = axis
            .key
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        files.extend(save(
            &KeyFigure::with_metrics(&data, a, &chosen),
            &out.join(format!("vs_{name}")),
        )?);
    }
    Ok(files)
}

//! The figures of a study store: for each swept key, one figure with a panel per metric, the
//! metric's mean against the key's values with its t interval at the store's confidence level
//! (`confidence` in the spec, 95% by default; a band for numeric keys, error bars for others).
//! The other axes' combinations are separate series when there are at most 8 of them; beyond
//! that the runs are pooled over them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{figure_dir, panels, save, span, DrawResult, Figure, FONT, PALETTE};
use crate::error::{Error, Result};
use crate::study::stats::Stats;
use crate::study::StoreData;

/// One series of a panel: its label and, per value of the key, the statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// The other axes' values, `key = value, …` (empty when pooled or alone).
    pub label: String,
    /// Per value index of the key: the statistics of the metric.
    pub points: Vec<(usize, Stats)>,
}

/// The figure of one swept key.
pub struct KeyFigure<'a> {
    data: &'a StoreData,
    axis: usize,
    /// Per metric: its series.
    pub panels: Vec<(String, Vec<Series>)>,
}

impl<'a> KeyFigure<'a> {
    /// The statistics of every metric against axis `axis`.
    pub fn new(data: &'a StoreData, axis: usize) -> Self {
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
        let mut metrics: Vec<String> = info.metrics.clone();
        metrics.push("wall_s".into());
        let panels = metrics
            .iter()
            .enumerate()
            .map(|(m, name)| {
                let col = 3 + k + m;
                // Keyed by the other axes' value indices, so series come in grid order.
                type Group = (String, BTreeMap<usize, Vec<f64>>);
                let mut groups: BTreeMap<Vec<usize>, Group> = BTreeMap::new();
                for r in &data.runs {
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
                        .push(crate::study::runs::parse_metric(&r[col]));
                }
                let series = groups
                    .into_values()
                    .map(|(label, by)| Series {
                        label,
                        points: by
                            .into_iter()
                            .map(|(i, v)| (i, Stats::at(&v, info.confidence)))
                            .collect(),
                    })
                    .collect();
                (name.clone(), series)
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
}

fn unit(metric: &str) -> &'static str {
    if metric.starts_with("tuo_") {
        "landmarks × time"
    } else if metric.starts_with("trace") {
        "length units²"
    } else if metric.starts_with("rmse") {
        "length units"
    } else if metric == "wall_s" {
        "s"
    } else if metric.contains("cost") || metric == "ce_best" || metric == "improvement" {
        "cost"
    } else {
        "count / ratio"
    }
}

impl Figure for KeyFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.panels.len() as u32;
        (4 * 430, 60 + 340 * n.div_ceil(4))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let info = &self.data.info;
        let axis = &info.axes[self.axis];
        let areas = panels(
            root,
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
        for ((metric, series), area) in self.panels.iter().zip(&areas) {
            let (y0, y1) = span(
                series
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .flat_map(|(_, st)| [st.mean, st.lo, st.hi]),
            );
            let mut chart = ChartBuilder::on(area)
                .caption(metric, (FONT, 17))
                .margin(8)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, y0..y1)?;
            let labels = axis.values.clone();
            let categorical = numeric.is_none();
            let fmt = move |x: &f64| {
                if categorical {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                        labels[i as usize].clone()
                    } else {
                        String::new()
                    }
                } else {
                    format!("{x}")
                }
            };
            let mut mesh = chart.configure_mesh();
            mesh.light_line_style(WHITE.mix(0.0));
            mesh.x_desc(axis.key.as_str())
                .y_desc(unit(metric))
                .label_style((FONT, 12))
                .x_label_formatter(&fmt);
            if categorical {
                mesh.x_labels(axis.values.len() * 2 + 1);
            }
            mesh.draw()?;
            let count = series.len().max(1) as f64;
            for (k, s) in series.iter().enumerate() {
                let c = PALETTE[k % PALETTE.len()];
                let shift = if categorical {
                    0.25 * (k as f64 - (count - 1.0) / 2.0) / count
                } else {
                    0.0
                };
                let pts: Vec<(f64, Stats)> = s
                    .points
                    .iter()
                    .filter(|(_, st)| st.mean.is_finite())
                    .map(|&(i, st)| (xs[i] + shift, st))
                    .collect();
                let band: Vec<(f64, f64, f64)> = pts
                    .iter()
                    .filter(|(_, st)| st.lo.is_finite())
                    .map(|&(x, st)| (x, st.lo, st.hi))
                    .collect();
                if categorical {
                    chart.draw_series(band.iter().map(|&(x, lo, hi)| {
                        ErrorBar::new_vertical(x, lo, 0.5 * (lo + hi), hi, c.stroke_width(2), 8)
                    }))?;
                } else if band.len() >= 2 {
                    let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.1)).collect();
                    poly.extend(band.iter().rev().map(|b| (b.0, b.2)));
                    chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))?;
                }
                let line: Vec<(f64, f64)> = pts.iter().map(|&(x, st)| (x, st.mean)).collect();
                if !categorical {
                    chart.draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))?;
                }
                let drawn =
                    chart.draw_series(line.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
                if !s.label.is_empty() {
                    drawn.label(s.label.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                    });
                }
            }
            if series.iter().any(|s| !s.label.is_empty()) {
                chart
                    .configure_series_labels()
                    .label_font((FONT, 11))
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()?;
            }
        }
        Ok(())
    }
}

/// Draws one figure per swept key of the store `dir` into `out` (default `<dir>/figures`),
/// named `vs_<key>` with every character but letters and digits replaced by `_`.
pub fn study_figures(dir: &Path, out: Option<&Path>) -> Result<Vec<PathBuf>> {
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
    let out = figure_dir(dir, out)?;
    let mut files = Vec::new();
    for (a, axis) in data.info.axes.iter().enumerate() {
        let name: String = axis
            .key
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        files.extend(save(
            &KeyFigure::new(&data, a),
            &out.join(format!("vs_{name}")),
        )?);
    }
    Ok(files)
}

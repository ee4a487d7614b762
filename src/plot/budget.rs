//! The figure of a mission study's realised cost against the rollouts it spent: one point per
//! arm (a combination of the swept values), x the mean rollouts per mission (log axis), y the
//! mean realised metric with its t interval over the seeds at the store's confidence level. Arms that differ only in
//! `planner.rollout_budget` are one series, joined by a line. The metric is the one the arm's
//! cost optimises: TUO the landmark-steps under observation (`observed_controlled`), TCM the
//! final landmark trace (`trace_controlled`); a store holding both costs gets a panel each.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{Entry, Frame, Mark, TICK};
use super::{figure_dir, labels, panels, save, span, ticks, DrawResult, Figure, FONT, PALETTE};
use crate::error::{Error, Result};
use crate::study::runs::parse_metric;
use crate::study::stats::Stats;
use crate::study::{StoreData, StudyKind};

/// The swept key whose values are joined by a line.
pub const BUDGET_KEY: &str = "planner.rollout_budget";

/// The file stem of the figure in the figure folder.
pub const BUDGET_STEM: &str = "cost_vs_rollouts";

/// The realised metric of a cost (`"tuo"` or `"tcm"`) and its axis label.
pub fn realised_metric(cost: &str) -> (&'static str, &'static str) {
    if cost == "tcm" {
        (
            "trace_controlled",
            "final landmark trace (length units²; lower is better)",
        )
    } else {
        (
            "observed_controlled",
            "landmark-steps under observation (higher is better)",
        )
    }
}

/// One point of a series: an arm at one budget.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmPoint {
    /// The budget's label (`""` when the budget is not swept).
    pub budget: String,
    /// Mean rollouts per mission over the arm's runs.
    pub rollouts: f64,
    /// The realised metric's statistics over the arm's runs.
    pub metric: Stats,
}

/// One series: the arms that differ only in their budget.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmSeries {
    /// The other swept keys' values, `key = value, …` with the keys' last parts.
    pub label: String,
    /// Its points, in the budget axis's order.
    pub points: Vec<ArmPoint>,
}

/// The figure: per cost in the store, its metric and its series.
pub struct BudgetFigure {
    /// Per cost (`"tuo"`, `"tcm"`): the metric column and its series.
    pub panels: Vec<(String, &'static str, Vec<ArmSeries>)>,
    seeds: u32,
    /// The store's confidence level of the intervals.
    confidence: f64,
}

/// Why a store has no such figure (`None`: it has one).
pub fn no_budget_figure(data: &StoreData) -> Option<String> {
    if data.info.kind != StudyKind::Mission {
        return Some(format!(
            "a {} study records no realised cost (mission studies do)",
            data.info.kind
        ));
    }
    if data.column("rollouts").is_none() {
        return Some("its runs.csv has no `rollouts` column".into());
    }
    if data.runs.is_empty() {
        return Some("no runs yet".into());
    }
    None
}

/// The cost of the base configuration (`planner.cost` of `study.json`'s base), `"tuo"` if unset.
fn base_cost(data: &StoreData) -> String {
    data.info.identity["base"]
        .as_str()
        .and_then(|b| b.parse::<toml::Table>().ok())
        .and_then(|t| {
            t.get("planner")?
                .get("cost")?
                .as_str()
                .map(ToString::to_string)
        })
        .unwrap_or_else(|| "tuo".into())
}

impl BudgetFigure {
    /// The arms of `data`; an error says why the store has no such figure.
    pub fn new(data: &StoreData) -> Result<BudgetFigure> {
        if let Some(why) = no_budget_figure(data) {
            return Err(Error::Plot(format!(
                "{}: no figure of cost against rollouts: {why}",
                data.dir.display()
            )));
        }
        let info = &data.info;
        let col = |name: &str| {
            data.column(name).ok_or_else(|| {
                Error::Plot(format!(
                    "{}: runs.csv has no `{name}` column",
                    data.dir.display()
                ))
            })
        };
        let rollouts = col("rollouts")?;
        let axis_of = |key: &str| info.axes.iter().position(|a| a.key == key);
        let budget = axis_of(BUDGET_KEY);
        let cost_axis = axis_of("planner.cost");
        let base = base_cost(data);
        let others: Vec<usize> = (0..info.axes.len())
            .filter(|&a| Some(a) != budget && Some(a) != cost_axis)
            .collect();
        let index = |a: usize, label: &str| {
            info.axes[a]
                .values
                .iter()
                .position(|v| v == label)
                .unwrap_or(0)
        };
        // cost → (other axes' value indices → (label, budget index → (rollouts, metric))).
        type Arm = (String, BTreeMap<usize, (Vec<f64>, Vec<f64>)>);
        let mut by_cost: BTreeMap<String, BTreeMap<Vec<usize>, Arm>> = BTreeMap::new();
        for r in &data.runs {
            let cost = cost_axis.map_or_else(|| base.clone(), |a| r[3 + a].clone());
            let metric = col(realised_metric(&cost).0)?;
            let key: Vec<usize> = others.iter().map(|&a| index(a, &r[3 + a])).collect();
            let label = others
                .iter()
                .map(|&a| {
                    let k = &info.axes[a].key;
                    format!("{} = {}", k.rsplit('.').next().unwrap_or(k), r[3 + a])
                })
                .collect::<Vec<_>>()
                .join(", ");
            let b = budget.map_or(0, |a| index(a, &r[3 + a]));
            let entry = by_cost
                .entry(cost)
                .or_default()
                .entry(key)
                .or_insert_with(|| (label, BTreeMap::new()))
                .1
                .entry(b)
                .or_default();
            entry.0.push(parse_metric(&r[rollouts]));
            entry.1.push(parse_metric(&r[metric]));
        }
        let panels = by_cost
            .into_iter()
            .map(|(cost, arms)| {
                let metric = realised_metric(&cost).0;
                let series = arms
                    .into_values()
                    .map(|(label, points)| ArmSeries {
                        label,
                        points: points
                            .into_iter()
                            .map(|(b, (r, m))| ArmPoint {
                                budget: budget
                                    .map_or_else(String::new, |a| info.axes[a].values[b].clone()),
                                rollouts: Stats::of(&r).mean,
                                metric: Stats::at(&m, info.confidence),
                            })
                            .collect(),
                    })
                    .collect();
                (cost, metric, series)
            })
            .collect();
        Ok(BudgetFigure {
            panels,
            seeds: info.seeds,
            confidence: info.confidence,
        })
    }
}

impl Figure for BudgetFigure {
    fn size(&self) -> (u32, u32) {
        (900 * self.panels.len().max(1) as u32, 620)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let areas = panels(
            root,
            &format!(
                "realised cost against rollouts spent (mean and {}% t interval over {} seeds)",
                crate::study::stats::percent(self.confidence),
                self.seeds
            ),
            self.panels.len(),
            self.panels.len(),
        )?;
        for ((cost, metric, series), area) in self.panels.iter().zip(&areas) {
            let pts = || series.iter().flat_map(|s| s.points.iter());
            let positive = |x: f64| x.is_finite() && x > 0.0;
            let (mut x0, mut x1) = (f64::INFINITY, 0.0_f64);
            for p in pts().filter(|p| positive(p.rollouts)) {
                x0 = x0.min(p.rollouts);
                x1 = x1.max(p.rollouts);
            }
            if !x0.is_finite() {
                (x0, x1) = (1.0, 10.0);
            }
            // A little room either side on the log axis, so the ticks (1-2-5 or 1…9 times
            // the powers of ten) fall near the data.
            let (x0, x1) = (x0 / 1.25, x1 * 1.25);
            let xt = ticks::log(x0, x1);
            let (y0, y1) = span(pts().flat_map(|p| [p.metric.mean, p.metric.lo, p.metric.hi]));
            let yt = ticks::linear(y0, y1, 6);
            let (what, unit) = realised_metric(cost);
            let legend: Vec<Entry> = series
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    let name = if s.label.is_empty() {
                        metric.to_string()
                    } else {
                        s.label.clone()
                    };
                    Entry::new(name, Mark::LineDot(PALETTE[k % PALETTE.len()]))
                })
                .collect();
            let frame = Frame {
                caption: format!("{} cost: {what}", cost.to_uppercase()),
                x_desc: "rollouts per mission (mean; log scale)".into(),
                y_desc: unit.into(),
                y_labels: labels(&yt),
                x_labels: labels(&xt),
                legend,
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
                    ticks::Ticked::log(x0..x1, xt.clone()),
                    ticks::Ticked::linear(y0..y1, yt.clone()),
                )?;
            chart
                .configure_mesh()
                .light_line_style(TRANSPARENT)
                .bold_line_style(BLACK.mix(0.08))
                .x_label_formatter(&|x| ticks::label(*x, &xt))
                .y_label_formatter(&|y| ticks::label(*y, &yt))
                .label_style((FONT, TICK))
                .draw()?;
            for (k, s) in series.iter().enumerate() {
                let c = PALETTE[k % PALETTE.len()];
                let drawn: Vec<&ArmPoint> = s
                    .points
                    .iter()
                    .filter(|p| positive(p.rollouts) && p.metric.mean.is_finite())
                    .collect();
                chart.draw_series(drawn.iter().filter(|p| p.metric.lo.is_finite()).map(|p| {
                    ErrorBar::new_vertical(
                        p.rollouts,
                        p.metric.lo,
                        p.metric.mean,
                        p.metric.hi,
                        c.stroke_width(2),
                        10,
                    )
                }))?;
                let line: Vec<(f64, f64)> =
                    drawn.iter().map(|p| (p.rollouts, p.metric.mean)).collect();
                if line.len() >= 2 {
                    chart.draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))?;
                }
                chart.draw_series(line.iter().map(|&p| Circle::new(p, 5, c.filled())))?;
            }
        }
        Ok(())
    }
}

/// Draws `<out>/cost_vs_rollouts` (default `out`: `<dir>/figures`) for the store `dir`; an
/// error says why a store has no such figure (not a mission study, no `rollouts` column, no
/// runs).
pub fn budget_figures(dir: &Path, out: Option<&Path>) -> Result<Vec<PathBuf>> {
    let data = StoreData::read(dir)?;
    budget_figures_of(&data, out)
}

/// [`budget_figures`] of a store already read.
pub fn budget_figures_of(data: &StoreData, out: Option<&Path>) -> Result<Vec<PathBuf>> {
    let figure = BudgetFigure::new(data)?;
    let out = figure_dir(&data.dir, out)?;
    save(&figure, &out.join(BUDGET_STEM))
}

//! The figures of a run folder:
//!
//! - `orbit`: the paper's Figs. 4 and 5. The optimisation orbit in the orbit plane (frame {H}),
//!   the landmarks projected onto it (seen by that twin in the optimisation orbits, and never
//!   seen) and the sensor's field of view at chosen times; uncontrolled left, controlled right
//!   with the uncontrolled field of view as a dashed ghost.
//! - `ce_sorted_costs`: Fig. 6 as a heat map. Per sector, the sorted cost vector of every CE
//!   iteration (from `ce_costs.csv`): CE iteration across, rank in the sorted vector up, the
//!   cost as colour with a colour bar on which the null cost is marked; infeasible candidates
//!   grey.
//! - `ce_min_max`: Fig. 7. Per sector, the best and the worst feasible cost of each CE
//!   iteration (from iteration 0 on), with the null cost.
//! - `visible`: landmarks measured per step, controlled against uncontrolled.
//! - `landmark_trace`: the trace of the landmark covariance after every step, controlled
//!   against uncontrolled (the filter replayed on `measurements.csv`, see
//!   [`RunData::landmark_trace`]).
//!
//! Figs. 6 and 7 draw the cost as minimised (TUO negative, lower is better) unless asked for
//! the paper's sign ([`Sign::Paper`]): TUO as `−J`, the time under observation less the
//! actuation term, higher is better, as the paper draws it.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

pub use super::ce::{viridis, MinMax, SectorMinMax, SortedCosts};
use super::data::RunData;
use super::frame::{Entry, Frame, Mark, TICK};
pub use super::orbit::OrbitFigure;
use super::{figure_dir, labels, save, span, ticks, DrawResult, Figure, FONT, PALETTE};
use crate::config::CostKind;
use crate::error::Result;

/// Draws every figure of the run folder `dir` into `out` (default `<dir>/figures`), costs in
/// the sign they are minimised in.
pub fn run_figures(dir: &Path, out: Option<&Path>) -> Result<Vec<PathBuf>> {
    run_figures_with(dir, out, false)
}

/// [`run_figures`], with Figs. 6 and 7 in the paper's sign when `paper_sign` (see [`Sign`]).
pub fn run_figures_with(dir: &Path, out: Option<&Path>, paper_sign: bool) -> Result<Vec<PathBuf>> {
    let data = RunData::read(dir)?;
    let out = figure_dir(dir, out)?;
    let sign = if paper_sign {
        Sign::Paper
    } else {
        Sign::Minimised
    };
    let mut files = Vec::new();
    files.extend(save(&OrbitFigure::new(&data), &out.join("orbit"))?);
    if !data.ce.is_empty() {
        files.extend(save(
            &SortedCosts(&data, sign),
            &out.join("ce_sorted_costs"),
        )?);
        files.extend(save(&MinMax(&data, sign), &out.join("ce_min_max"))?);
    }
    files.extend(save(&Visible(&data), &out.join("visible"))?);
    files.extend(save(&Trace::new(&data), &out.join("landmark_trace"))?);
    Ok(files)
}

/// The sign costs are drawn in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sign {
    /// As minimised: TUO is minus the time under observation plus actuation (lower is better).
    Minimised,
    /// As the paper draws Figs. 6 and 7: TUO as `−J` (higher is better); TCM unchanged.
    Paper,
}

impl Sign {
    /// The factor a cost of `kind` is drawn with.
    pub fn factor(self, kind: CostKind) -> f64 {
        match (self, kind) {
            (Sign::Paper, CostKind::Tuo) => -1.0,
            _ => 1.0,
        }
    }

    /// The y description of a cost of `kind`.
    pub fn describe(self, kind: CostKind) -> &'static str {
        match (self, kind) {
            (Sign::Paper, CostKind::Tuo) => {
                "−J_{TUO}, landmark-steps: under observation less actuation (higher is better)"
            }
            (_, CostKind::Tuo) => "cost J_{TUO}, landmark-steps (lower is better)",
            (_, CostKind::Tcm) => "cost J_{TCM}, length units² (lower is better)",
        }
    }
}

const CONTROLLED: RGBColor = PALETTE[0];
const UNCONTROLLED: RGBColor = PALETTE[1];

/// Draws a time series figure of both twins, with the recognition orbits shaded.
fn twin_series<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    data: &RunData,
    title: &str,
    y_desc: &str,
    series: [Vec<(f64, f64)>; 2],
    axis: YAxis,
) -> DrawResult<DB> {
    let t_end = data.controlled.steps.last().map_or(1.0, |s| s.t);
    let t_opt = data
        .controlled
        .steps
        .iter()
        .find(|s| s.step >= data.first_optimisation_step)
        .map_or(t_end, |s| s.t);
    let body = root.titled(title, (FONT, 24))?;
    let top = span(series.iter().flatten().map(|p| p.1)).1;
    let (y0, y1, yt) = match axis {
        YAxis::Log => {
            let pos = series.iter().flatten().map(|p| p.1).filter(|&v| v > 0.0);
            let mut y0 = pos.clone().fold(f64::INFINITY, f64::min) / 1.15;
            let mut y1 = pos.fold(0.0, f64::max) * 1.15;
            if !(y0.is_finite() && y1 > y0) {
                (y0, y1) = (1e-3, 1.0);
            }
            (y0, y1, ticks::log(y0, y1))
        }
        YAxis::Count => {
            let y1 = (top * 1.05).max(1.0);
            (0.0, y1, ticks::integer(0.0, y1, 8))
        }
    };
    let xt = ticks::linear(0.0, t_end, 10);
    let frame = Frame {
        caption: String::new(),
        x_desc: "time t, time units".into(),
        y_desc: y_desc.into(),
        y_labels: labels(&yt),
        x_labels: labels(&xt),
        legend: vec![
            Entry::new(
                "recognition orbits (both uncontrolled)",
                Mark::Band(BLACK.mix(0.15)),
            ),
            Entry::new("controlled", Mark::Line(CONTROLLED)),
            Entry::new("uncontrolled (ω_{θ} = 0)", Mark::Line(UNCONTROLLED)),
        ],
        right: 0,
    };
    let laid = frame.lay(&body)?;
    let colours = [CONTROLLED, UNCONTROLLED];
    macro_rules! body {
        ($chart:ident) => {{
            mesh!($chart, &xt, &yt);
            $chart.draw_series(std::iter::once(Rectangle::new(
                [(0.0, y0), (t_opt, y1)],
                BLACK.mix(0.06).filled(),
            )))?;
            for (k, s) in series.iter().enumerate().rev() {
                $chart.draw_series(LineSeries::new(s.clone(), colours[k].stroke_width(2)))?;
            }
        }};
    }
    match axis {
        YAxis::Log => {
            let mut chart = chart_on!(
                laid,
                ticks::Ticked::linear(0.0..t_end, xt.clone()),
                ticks::Ticked::log(y0..y1, yt.clone())
            );
            body!(chart);
        }
        YAxis::Count => {
            let mut chart = chart_on!(
                laid,
                ticks::Ticked::linear(0.0..t_end, xt.clone()),
                ticks::Ticked::linear(y0..y1, yt.clone())
            );
            body!(chart);
        }
    }
    Ok(())
}

/// The y axis of a time series.
#[derive(Clone, Copy)]
enum YAxis {
    /// Logarithmic.
    Log,
    /// A count from 0, integer ticks.
    Count,
}

/// Landmarks measured per step.
pub struct Visible<'a>(pub &'a RunData);

impl Visible<'_> {
    /// `(t, visible)` of the controlled and the uncontrolled twin.
    pub fn series(&self) -> [Vec<(f64, f64)>; 2] {
        [&self.0.controlled, &self.0.uncontrolled].map(|tw| {
            tw.steps
                .iter()
                .map(|s| (s.t, f64::from(s.visible)))
                .collect()
        })
    }
}

impl Figure for Visible<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 560)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        twin_series(
            root,
            self.0,
            "Landmarks in view per filter step",
            "landmarks measured",
            self.series(),
            YAxis::Count,
        )
    }
}

/// Trace of the landmark covariance over time.
pub struct Trace<'a> {
    data: &'a RunData,
    /// `(t, trace)` per step of the controlled and the uncontrolled twin.
    pub series: [Vec<(f64, f64)>; 2],
}

impl<'a> Trace<'a> {
    /// Replays both twins' filters.
    pub fn new(data: &'a RunData) -> Self {
        let series = [&data.controlled, &data.uncontrolled].map(|tw| {
            tw.steps
                .iter()
                .zip(data.landmark_trace(tw))
                .map(|(s, tr)| (s.t, tr))
                .collect()
        });
        Trace { data, series }
    }

    /// The y ticks of the figure (log axis): at least two, labelled, however narrow the range.
    pub fn y_ticks(&self) -> Vec<f64> {
        let pos = self
            .series
            .iter()
            .flatten()
            .map(|p| p.1)
            .filter(|&v| v > 0.0);
        let lo = pos.clone().fold(f64::INFINITY, f64::min) / 1.15;
        let hi = pos.fold(0.0, f64::max) * 1.15;
        ticks::log(lo, hi)
    }
}

impl Figure for Trace<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 560)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let positive = self
            .series
            .clone()
            .map(|s| s.into_iter().filter(|p| p.1 > 0.0).collect());
        twin_series(
            root,
            self.data,
            "Trace of the landmark covariance (mapped landmarks)",
            "trace of P_{landmarks}, length units² (log scale)",
            positive,
            YAxis::Log,
        )
    }
}

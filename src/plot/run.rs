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

use crate::math;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::{RunData, TwinData};
use super::frame::{Entry, Frame, Mark, TICK};
use super::{figure_dir, panels, save, span, ticks, DrawResult, Figure, FONT, PALETTE};
use crate::config::CostKind;
use crate::error::Result;
use crate::model::params::dot;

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
                "−J_{TUO}: time under observation less actuation (higher is better)"
            }
            (_, CostKind::Tuo) => "cost J_{TUO} (lower is better)",
            (_, CostKind::Tcm) => "cost J_{TCM} (lower is better)",
        }
    }
}

const GREEN: RGBColor = RGBColor(0, 150, 70);
const GREY: RGBColor = RGBColor(150, 150, 150);
const CONTROLLED: RGBColor = PALETTE[0];
const UNCONTROLLED: RGBColor = PALETTE[1];

/// Configures the mesh of `$chart` with tick labels from `ticks::label` over `$xt`, `$yt`.
macro_rules! mesh {
    ($chart:ident, $xt:expr, $yt:expr) => {{
        let (xt, yt): (&[f64], &[f64]) = ($xt, $yt);
        $chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(BLACK.mix(0.08))
            .x_label_formatter(&|x| ticks::label(*x, xt))
            .y_label_formatter(&|y| ticks::label(*y, yt))
            .label_style((FONT, TICK))
            .draw()?;
    }};
}

/// Builds a chart on a laid-out frame with the given ranges (any ranged coordinates).
macro_rules! chart_on {
    ($laid:expr, $x:expr, $y:expr) => {
        ChartBuilder::on(&$laid.area)
            .margin_top(8)
            .margin_left(6)
            .margin_right($laid.right)
            .x_label_area_size($laid.x_label_area)
            .y_label_area_size($laid.y_label_area)
            .build_cartesian_2d($x, $y)?
    };
}

fn labels(t: &[f64]) -> Vec<String> {
    t.iter().map(|&v| ticks::label(v, t)).collect()
}

/// Figs. 4 and 5: the orbit, the landmarks and fields of view.
pub struct OrbitFigure<'a> {
    data: &'a RunData,
    /// Indices into the steps of the chosen times.
    pub times: Vec<usize>,
}

impl<'a> OrbitFigure<'a> {
    /// The figure at the default times: the middle step of each sector of the last
    /// optimisation orbit (of the recognition orbit when none was planned).
    pub fn new(data: &'a RunData) -> Self {
        let t = &data.config.timing;
        let per_sector = (t.boxes * t.steps_per_box) as usize;
        let per_orbit = per_sector * t.sectors as usize;
        let n = data.controlled.steps.len();
        let start = n.saturating_sub(per_orbit);
        let times = (0..t.sectors as usize)
            .map(|s| start + s * per_sector + per_sector / 2)
            .filter(|&i| i < n)
            .collect();
        OrbitFigure { data, times }
    }

    fn h(&self, p: [f64; 3]) -> (f64, f64) {
        let q = &self.data.params;
        (dot(p, q.i_h), dot(p, q.j_h))
    }

    /// The field of view at step index `i` of `twin`: apex and the two far corners in {H}.
    pub fn fov(&self, twin: &TwinData, i: usize) -> [(f64, f64); 3] {
        let s = &twin.steps[i];
        let apex = self.h([s.truth[0], s.truth[1], s.truth[2]]);
        let c = &self.data.config.sensor;
        let psi = s.truth[3] + s.truth[4] + c.psi0_deg.to_radians();
        let half = c.half_fov_azimuth_deg.to_radians();
        let corner = |a: f64| {
            (
                apex.0 + c.range * math::cos(a),
                apex.1 + c.range * math::sin(a),
            )
        };
        [apex, corner(psi - half), corner(psi + half)]
    }

    fn panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        twin: &TwinData,
        ghost: Option<&TwinData>,
        title: &str,
    ) -> DrawResult<DB> {
        let d = self.data;
        let from = d
            .first_optimisation_step
            .min(twin.steps.last().map_or(0, |s| s.step));
        let path: Vec<(f64, f64)> = twin
            .steps
            .iter()
            .filter(|s| s.step >= from)
            .map(|s| self.h([s.truth[0], s.truth[1], s.truth[2]]))
            .collect();
        let seen = RunData::seen(twin, from);
        let is_seen = |id: usize| seen.get(id).copied().unwrap_or(false);
        let (yes, no): (Vec<_>, Vec<_>) = (0..d.landmarks.len()).partition(|&id| is_seen(id));
        let (x0, x1) = (-36.0, 36.0);
        let xt = ticks::linear(x0, x1, 8);
        let mut legend = vec![
            Entry::new("chaser orbit (optimisation)", Mark::Line(BLACK)),
            Entry::new("field of view", Mark::Band(GREEN.mix(0.4))),
        ];
        if ghost.is_some() {
            legend.push(Entry::new("uncontrolled field of view", Mark::Dashed(GREY)));
        }
        legend.push(Entry::new(
            format!("landmark seen ({})", yes.len()),
            Mark::Dot(GREEN),
        ));
        legend.push(Entry::new(
            format!("landmark never seen ({})", no.len()),
            Mark::Ring(GREY),
        ));
        let mut frame = Frame {
            caption: title.into(),
            x_desc: "i_{H} (major axis), length units".into(),
            y_desc: "j_{H}, length units".into(),
            y_labels: vec!["-30".into()],
            x_labels: labels(&xt),
            legend,
            right: 0,
        };
        // Equal scales: the y range follows the plot area's shape (the frame takes about
        // 60 px across and 190 px down: caption, y description, ticks, x description, legend).
        let (w, h) = area.dim_in_pixel();
        let plot_w = f64::from(w) - 60.0 - 24.0;
        let plot_h = f64::from(h) - 190.0;
        let half_h = (36.0 * plot_h / plot_w).max(10.0);
        let yt = ticks::linear(-half_h, half_h, 6);
        frame.y_labels = labels(&yt);
        let laid = frame.lay(area)?;
        let mut chart = chart_on!(
            laid,
            ticks::Ticked::linear(x0..x1, xt.clone()),
            ticks::Ticked::linear(-half_h..half_h, yt.clone())
        );
        mesh!(chart, &xt, &yt);
        chart.draw_series(LineSeries::new(path, BLACK.stroke_width(2)))?;
        for &i in &self.times {
            let tri = self.fov(twin, i);
            chart.draw_series(std::iter::once(Polygon::new(
                tri.to_vec(),
                GREEN.mix(0.18).filled(),
            )))?;
            let mut outline = tri.to_vec();
            outline.push(tri[0]);
            chart.draw_series(LineSeries::new(outline, GREEN.stroke_width(1)))?;
            if let Some(g) = ghost {
                let gt = self.fov(g, i);
                let line = vec![gt[1], gt[0], gt[2]];
                chart.draw_series(DashedLineSeries::new(line, 6, 4, GREY.stroke_width(2)))?;
            }
            chart.draw_series(std::iter::once(Circle::new(tri[0], 5, BLACK.filled())))?;
            let t = twin.steps[i].t;
            chart.draw_series(std::iter::once(Text::new(
                format!("t={t:.1}"),
                (tri[0].0 + 0.8, tri[0].1 + 0.8),
                (FONT, 13),
            )))?;
        }
        chart.draw_series(
            no.iter()
                .map(|&id| Circle::new(self.h(d.landmarks[id]), 4, GREY.stroke_width(1))),
        )?;
        chart.draw_series(
            yes.iter()
                .map(|&id| Circle::new(self.h(d.landmarks[id]), 4, GREEN.filled())),
        )?;
        chart.draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            6,
            BLACK.stroke_width(2),
        )))?;
        Ok(())
    }
}

impl Figure for OrbitFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1600, 700)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let d = self.data;
        let areas = panels(
            root,
            "Orbit plane: landmarks and sensor field of view (paper Figs. 4, 5)",
            2,
            2,
        )?;
        self.panel(&areas[0], &d.uncontrolled, None, "uncontrolled (ω_{θ} = 0)")?;
        self.panel(
            &areas[1],
            &d.controlled,
            Some(&d.uncontrolled),
            &format!("controlled (CE, {} cost)", d.config.planner.cost),
        )
    }
}

fn sector_cols(n: usize) -> usize {
    if n <= 3 {
        n
    } else {
        n.div_ceil(2).min(4)
    }
}

/// A colour of the viridis map at `f ∈ [0, 1]` (dark blue, low, to yellow, high), linear
/// between five of its stops.
pub fn viridis(f: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let f = if f.is_finite() {
        f.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = f * 4.0;
    let k = (x.floor() as usize).min(3);
    let u = x - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * u).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

const INFEASIBLE: RGBColor = RGBColor(215, 215, 215);

/// Fig. 6 as a heat map: per sector, the sorted cost vector of each CE iteration.
pub struct SortedCosts<'a>(pub &'a RunData, pub Sign);

/// Rows of the heat map at most (ranks are pooled into this many bins beyond it).
const HEAT_ROWS: usize = 100;

impl Figure for SortedCosts<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.0.sectors().len();
        let cols = sector_cols(n) as u32;
        (560 * cols, 60 + 460 * (n as u32).div_ceil(cols.max(1)))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let kind = self.0.config.planner.cost;
        let f = self.1.factor(kind);
        let sectors = self.0.sectors();
        let areas = panels(
            root,
            &format!(
                "Sorted CE cost vectors per iteration ({} cost; paper Fig. 6)",
                self.0.config.planner.cost
            ),
            sectors.len(),
            sector_cols(sectors.len()),
        )?;
        for ((sector, rows), area) in sectors.iter().zip(&areas) {
            let null = f * rows[0].null_cost;
            let (c0, c1) = {
                let (lo, hi) = rows
                    .iter()
                    .flat_map(|r| r.sorted.iter().map(|c| f * c))
                    .chain([null])
                    .filter(|c| c.is_finite())
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| {
                        (a.min(c), b.max(c))
                    });
                if lo.is_finite() && hi > lo {
                    (lo, hi)
                } else if lo.is_finite() {
                    (lo - 0.5, lo + 0.5)
                } else {
                    (0.0, 1.0)
                }
            };
            let its: Vec<f64> = rows.iter().map(|r| f64::from(r.iteration)).collect();
            let (i0, i1) = (
                its.first().copied().unwrap_or(0.0) - 0.5,
                its.last().copied().unwrap_or(0.0) + 0.5,
            );
            let xt = ticks::integer(i0, i1, 10);
            let yt = ticks::linear(0.0, 100.0, 5);
            let ct = ticks::linear(c0, c1, 6);
            let bar_labels = labels(&ct);
            let bar_w = 18
                + 8
                + bar_labels
                    .iter()
                    .map(|l| super::text::measure(area, l, TICK).0)
                    .max()
                    .unwrap_or(0)
                + 10;
            let frame = Frame {
                caption: format!("sector {sector}"),
                x_desc: "CE iteration".into(),
                y_desc: "rank in the sorted cost vector, % (0 = best)".into(),
                y_labels: labels(&yt),
                x_labels: labels(&xt),
                legend: vec![
                    Entry::new(
                        format!("colour: {}", plain_cost(self.1, kind)),
                        Mark::Band(viridis(0.6).to_rgba()),
                    ),
                    Entry::new("infeasible", Mark::Band(INFEASIBLE.to_rgba())),
                    Entry::new("null cost (on the colour bar)", Mark::Line(RED)),
                ],
                right: bar_w,
            };
            let laid = frame.lay(area)?;
            let mut chart = chart_on!(
                laid,
                ticks::Ticked::linear(i0..i1, xt.clone()),
                ticks::Ticked::linear(0.0..100.0, yt.clone())
            );
            mesh!(chart, &xt, &yt);
            let norm = |c: f64| (c - c0) / (c1 - c0);
            for r in rows {
                let n = r.sorted.len();
                if n == 0 {
                    continue;
                }
                let bins = n.min(HEAT_ROWS);
                let x = f64::from(r.iteration);
                chart.draw_series((0..bins).map(|b| {
                    let k = b * n / bins;
                    let c = f * r.sorted[k];
                    let colour = if c.is_finite() {
                        viridis(norm(c))
                    } else {
                        INFEASIBLE
                    };
                    let (y0, y1) = (
                        100.0 * b as f64 / bins as f64,
                        100.0 * (b + 1) as f64 / bins as f64,
                    );
                    Rectangle::new([(x - 0.5, y0), (x + 0.5, y1)], colour.filled())
                }))?;
            }
            // The colour bar, right of the plot area, with the null cost marked.
            let (px, py) = chart.plotting_area().get_pixel_range();
            let base = area.get_base_pixel();
            let bx = px.end - base.0 + 12;
            let (by0, by1) = (py.start - base.1, py.end - base.1);
            let hgt = (by1 - by0).max(1);
            for yy in by0..by1 {
                let v = c1 - (c1 - c0) * f64::from(yy - by0) / f64::from(hgt);
                area.draw(&Rectangle::new(
                    [(bx, yy), (bx + 18, yy + 1)],
                    viridis(norm(v)).filled(),
                ))?;
            }
            area.draw(&Rectangle::new(
                [(bx, by0), (bx + 18, by1)],
                BLACK.stroke_width(1),
            ))?;
            let at = |v: f64| by0 + ((c1 - v) / (c1 - c0) * f64::from(hgt)).round() as i32;
            for (v, l) in ct.iter().zip(&bar_labels) {
                let y = at(*v);
                area.draw(&PathElement::new(vec![(bx + 18, y), (bx + 23, y)], BLACK))?;
                super::text::draw(area, l, (bx + 26, y), TICK, super::text::Align::Left)?;
            }
            if null.is_finite() {
                let y = at(null);
                area.draw(&PathElement::new(
                    vec![(bx - 4, y), (bx + 22, y)],
                    RED.stroke_width(3),
                ))?;
            }
        }
        Ok(())
    }
}

/// The cost's name in plain text (a legend).
fn plain_cost(sign: Sign, kind: CostKind) -> String {
    let k = match kind {
        CostKind::Tuo => "TUO",
        CostKind::Tcm => "TCM",
    };
    if sign.factor(kind) < 0.0 {
        format!("−J_{{{k}}} (higher is better)")
    } else {
        format!("cost J_{{{k}}} (lower is better)")
    }
}

/// Fig. 7's points of one sector: the sector, `(iteration, best, worst feasible)` per
/// iteration, the null cost; costs as minimised.
pub type SectorMinMax = (u32, Vec<(u32, f64, f64)>, f64);

/// Fig. 7: the best and the worst feasible cost per CE iteration.
pub struct MinMax<'a>(pub &'a RunData, pub Sign);

impl MinMax<'_> {
    /// The points drawn, as minimised: per sector, `(iteration, best, worst feasible)` and the
    /// null cost. The worst feasible cost is the largest finite entry of the iteration's sorted
    /// cost vector (`ce_costs.csv`), so an iteration with infeasible candidates still has one;
    /// `ce_history.csv`'s `max` when the vector is not stored.
    pub fn points(&self) -> Vec<SectorMinMax> {
        self.0
            .sectors()
            .into_iter()
            .map(|(s, rows)| {
                (
                    s,
                    rows.iter()
                        .map(|r| {
                            let worst = r
                                .sorted
                                .iter()
                                .copied()
                                .filter(|c| c.is_finite())
                                .fold(f64::NAN, f64::max);
                            let worst = if worst.is_nan() && r.sorted.is_empty() {
                                r.ranks[6]
                            } else {
                                worst
                            };
                            (r.iteration, r.ranks[0], worst)
                        })
                        .collect(),
                    rows[0].null_cost,
                )
            })
            .collect()
    }
}

impl Figure for MinMax<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.0.sectors().len();
        let cols = sector_cols(n) as u32;
        (520 * cols, 60 + 440 * (n as u32).div_ceil(cols.max(1)))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let kind = self.0.config.planner.cost;
        let f = self.1.factor(kind);
        let points = self.points();
        let areas = panels(
            root,
            &format!(
                "Best and worst feasible cost per CE iteration ({} cost; paper Fig. 7)",
                self.0.config.planner.cost
            ),
            points.len(),
            sector_cols(points.len()),
        )?;
        // Lower value blue, higher red, as the paper draws them.
        let (low_name, high_name) = if f < 0.0 {
            ("worst feasible candidate", "best candidate")
        } else {
            ("best candidate", "worst feasible candidate")
        };
        for ((sector, pts, null), area) in points.iter().zip(&areas) {
            let null = f * null;
            let lo: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| (f64::from(p.0), (f * p.1).min(f * p.2)))
                .filter(|p| p.1.is_finite())
                .collect();
            let hi: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| (f64::from(p.0), (f * p.1).max(f * p.2)))
                .filter(|p| p.1.is_finite())
                .collect();
            let (y0, y1) = span(lo.iter().chain(&hi).map(|p| p.1).chain([null]));
            let n = pts.len().max(2) as f64 - 1.0;
            let (x0, x1) = (-0.3, n + 0.3);
            let xt = ticks::integer(x0, x1, 10);
            let yt = ticks::linear(y0, y1, 6);
            let frame = Frame {
                caption: format!("sector {sector}"),
                x_desc: "CE iteration".into(),
                y_desc: self.1.describe(kind).into(),
                y_labels: labels(&yt),
                x_labels: labels(&xt),
                legend: vec![
                    Entry::new(low_name, Mark::LineDot(PALETTE[0])),
                    Entry::new(high_name, Mark::LineDot(RED)),
                    Entry::new("null cost", Mark::Line(BLACK)),
                ],
                right: 0,
            };
            let laid = frame.lay(area)?;
            let mut chart = chart_on!(
                laid,
                ticks::Ticked::linear(x0..x1, xt.clone()),
                ticks::Ticked::linear(y0..y1, yt.clone())
            );
            mesh!(chart, &xt, &yt);
            if null.is_finite() {
                chart.draw_series(LineSeries::new(
                    [(x0, null), (x1, null)],
                    BLACK.stroke_width(2),
                ))?;
            }
            for (series, colour) in [(lo, PALETTE[0]), (hi, RED)] {
                chart.draw_series(LineSeries::new(series.clone(), colour.stroke_width(2)))?;
                chart.draw_series(series.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
            }
        }
        Ok(())
    }
}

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

//! The figures of a run folder:
//!
//! - `orbit`: the paper's Figs. 4 and 5. The optimisation orbit in the orbit plane (frame {H}),
//!   the landmarks projected onto it (seen by that twin in the optimisation orbits, and never
//!   seen) and the sensor's field of view at chosen times; uncontrolled left, controlled right
//!   with the uncontrolled field of view as a dashed ghost.
//! - `ce_sorted_costs`: Fig. 6. Per sector, the whole sorted cost vector of every CE iteration
//!   (from `ce_costs.csv`; infeasible candidates left out), one line per iteration, with the
//!   null cost.
//! - `ce_min_max`: Fig. 7. Per sector, the minimum and maximum cost of each CE iteration, with
//!   the null cost.
//! - `visible`: landmarks measured per step, controlled against uncontrolled.
//! - `landmark_trace`: the trace of the landmark covariance after every step, controlled
//!   against uncontrolled (the filter replayed on `measurements.csv`, see
//!   [`RunData::landmark_trace`]).

use crate::math;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::{RunData, TwinData};
use super::{figure_dir, panels, save, span, DrawResult, Figure, FONT, PALETTE};
use crate::error::Result;
use crate::model::params::dot;

/// Draws every figure of the run folder `dir` into `out` (default `<dir>/figures`).
pub fn run_figures(dir: &Path, out: Option<&Path>) -> Result<Vec<PathBuf>> {
    let data = RunData::read(dir)?;
    let out = figure_dir(dir, out)?;
    let mut files = Vec::new();
    files.extend(save(&OrbitFigure::new(&data), &out.join("orbit"))?);
    if !data.ce.is_empty() {
        files.extend(save(&SortedCosts(&data), &out.join("ce_sorted_costs"))?);
        files.extend(save(&MinMax(&data), &out.join("ce_min_max"))?);
    }
    files.extend(save(&Visible(&data), &out.join("visible"))?);
    files.extend(save(&Trace::new(&data), &out.join("landmark_trace"))?);
    Ok(files)
}

const GREEN: RGBColor = RGBColor(0, 150, 70);
const GREY: RGBColor = RGBColor(150, 150, 150);
const CONTROLLED: RGBColor = PALETTE[0];
const UNCONTROLLED: RGBColor = PALETTE[1];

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
        let (w, h) = area.dim_in_pixel();
        let (x0, x1) = (-36.0, 36.0);
        let half_h = 36.0 * (f64::from(h) - 100.0) / (f64::from(w) - 80.0);
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FONT, 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, -half_h..half_h)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_desc("i_H (major axis), length units")
            .y_desc("j_H, length units")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style((FONT, 14))
            .draw()?;
        chart
            .draw_series(LineSeries::new(path, BLACK.stroke_width(2)))?
            .label("chaser orbit (optimisation)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        for (k, &i) in self.times.iter().enumerate() {
            let tri = self.fov(twin, i);
            let fill = chart.draw_series(std::iter::once(Polygon::new(
                tri.to_vec(),
                GREEN.mix(0.18).filled(),
            )))?;
            if k == 0 {
                fill.label("field of view").legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], GREEN.mix(0.4).filled())
                });
            }
            let mut outline = tri.to_vec();
            outline.push(tri[0]);
            chart.draw_series(LineSeries::new(outline, GREEN.stroke_width(1)))?;
            if let Some(g) = ghost {
                let gt = self.fov(g, i);
                let line = vec![gt[1], gt[0], gt[2]];
                let dashed =
                    chart.draw_series(DashedLineSeries::new(line, 6, 4, GREY.stroke_width(2)))?;
                if k == 0 {
                    dashed.label("uncontrolled field of view").legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], GREY.stroke_width(2))
                    });
                }
            }
            chart.draw_series(std::iter::once(Circle::new(tri[0], 5, BLACK.filled())))?;
            let t = twin.steps[i].t;
            chart.draw_series(std::iter::once(Text::new(
                format!("t={t:.1}"),
                (tri[0].0 + 0.8, tri[0].1 + 0.8),
                (FONT, 13),
            )))?;
        }
        let seen = RunData::seen(twin, from);
        let is_seen = |id: usize| seen.get(id).copied().unwrap_or(false);
        let (yes, no): (Vec<_>, Vec<_>) = (0..d.landmarks.len()).partition(|&id| is_seen(id));
        chart
            .draw_series(
                no.iter()
                    .map(|&id| Circle::new(self.h(d.landmarks[id]), 4, GREY.stroke_width(1))),
            )?
            .label(format!("landmark never seen ({})", no.len()))
            .legend(|(x, y)| Circle::new((x + 10, y), 4, GREY.stroke_width(1)));
        chart
            .draw_series(
                yes.iter()
                    .map(|&id| Circle::new(self.h(d.landmarks[id]), 4, GREEN.filled())),
            )?
            .label(format!("landmark seen ({})", yes.len()))
            .legend(|(x, y)| Circle::new((x + 10, y), 4, GREEN.filled()));
        chart.draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            6,
            BLACK.stroke_width(2),
        )))?;
        chart
            .configure_series_labels()
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
        Ok(())
    }
}

impl Figure for OrbitFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1600, 640)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let d = self.data;
        let areas = panels(
            root,
            "Orbit plane: landmarks and sensor field of view (paper Figs. 4, 5)",
            2,
            2,
        )?;
        self.panel(&areas[0], &d.uncontrolled, None, "uncontrolled (ω_θ = 0)")?;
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

/// Fig. 6: sorted cost vectors per CE iteration.
pub struct SortedCosts<'a>(pub &'a RunData);

impl Figure for SortedCosts<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.0.sectors().len();
        let cols = sector_cols(n) as u32;
        (520 * cols, 60 + 420 * (n as u32).div_ceil(cols.max(1)))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let sectors = self.0.sectors();
        let areas = panels(
            root,
            &format!(
                "Sorted CE cost vectors per iteration ({} cost; lower is better; paper Fig. 6)",
                self.0.config.planner.cost
            ),
            sectors.len(),
            sector_cols(sectors.len()),
        )?;
        for ((sector, rows), area) in sectors.iter().zip(&areas) {
            let null = rows[0].null_cost;
            let (y0, y1) = span(
                rows.iter()
                    .flat_map(|r| r.sorted.iter().copied())
                    .chain([null]),
            );
            let y1 = y1 + 0.3 * (y1 - y0); // room for the legend
            let mut chart = ChartBuilder::on(area)
                .caption(format!("sector {sector}"), (FONT, 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..100.0, y0..y1)?;
            chart
                .configure_mesh()
                .light_line_style(WHITE.mix(0.0))
                .x_desc("rank in the sorted cost vector, % of candidates")
                .y_desc("cost")
                .label_style((FONT, 13))
                .draw()?;
            let last = rows.len().saturating_sub(1).max(1) as f64;
            for (k, r) in rows.iter().enumerate() {
                let f = k as f64 / last;
                let colour = RGBColor(
                    (200.0 - 200.0 * f) as u8,
                    (215.0 - 150.0 * f) as u8,
                    (255.0 - 95.0 * f) as u8,
                );
                let n = r.sorted.len().saturating_sub(1).max(1) as f64;
                let pts: Vec<(f64, f64)> = r
                    .sorted
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| c.is_finite())
                    .map(|(i, &c)| (100.0 * i as f64 / n, c))
                    .collect();
                let s = chart.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?;
                if k == 0 || k + 1 == rows.len() {
                    s.label(format!("iteration {}", r.iteration))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                        });
                }
            }
            if null.is_finite() {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, null), (100.0, null)],
                        RED.stroke_width(2),
                    ))?
                    .label("null cost")
                    .legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .label_font((FONT, 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperLeft)
                .draw()?;
        }
        Ok(())
    }
}

/// Fig. 7's points of one sector: the sector, `(iteration, min, max)` per iteration, the null
/// cost.
pub type SectorMinMax = (u32, Vec<(u32, f64, f64)>, f64);

/// Fig. 7: minimum and maximum cost per CE iteration.
pub struct MinMax<'a>(pub &'a RunData);

impl MinMax<'_> {
    /// The points drawn: per sector, `(iteration, min, max)` and the null cost.
    pub fn points(&self) -> Vec<SectorMinMax> {
        self.0
            .sectors()
            .into_iter()
            .map(|(s, rows)| {
                (
                    s,
                    rows.iter()
                        .map(|r| (r.iteration, r.ranks[0], r.ranks[6]))
                        .collect(),
                    rows[0].null_cost,
                )
            })
            .collect()
    }
}

impl Figure for MinMax<'_> {
    fn size(&self) -> (u32, u32) {
        SortedCosts(self.0).size()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let points = self.points();
        let areas = panels(
            root,
            &format!(
                "Minimum and maximum cost per CE iteration ({} cost; paper Fig. 7)",
                self.0.config.planner.cost
            ),
            points.len(),
            sector_cols(points.len()),
        )?;
        for ((sector, pts, null), area) in points.iter().zip(&areas) {
            let (y0, y1) = span(pts.iter().flat_map(|p| [p.1, p.2]).chain([*null]));
            let y1 = y1 + 0.3 * (y1 - y0); // room for the legend
            let n = pts.len().max(2) as f64 - 1.0;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("sector {sector}"), (FONT, 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(-0.3..n + 0.3, y0..y1)?;
            chart
                .configure_mesh()
                .light_line_style(WHITE.mix(0.0))
                .x_desc("CE iteration")
                .y_desc("cost")
                .x_labels(pts.len().max(2))
                .x_label_formatter(&|x| {
                    if (x - x.round()).abs() < 1e-6 {
                        format!("{x:.0}")
                    } else {
                        String::new()
                    }
                })
                .label_style((FONT, 13))
                .draw()?;
            let min: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| p.1.is_finite())
                .map(|p| (f64::from(p.0), p.1))
                .collect();
            let max: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| p.2.is_finite())
                .map(|p| (f64::from(p.0), p.2))
                .collect();
            for (series, colour, name) in [
                (min, PALETTE[0], "minimum"),
                (max, RED, "maximum (once all candidates are feasible)"),
            ] {
                chart
                    .draw_series(LineSeries::new(series.clone(), colour.stroke_width(2)))?
                    .label(name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                chart.draw_series(series.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
            }
            if null.is_finite() {
                chart
                    .draw_series(LineSeries::new(
                        [(-0.3, *null), (n + 0.3, *null)],
                        BLACK.stroke_width(2),
                    ))?
                    .label("null cost")
                    .legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .label_font((FONT, 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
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
    log: bool,
) -> DrawResult<DB> {
    let t_end = data.controlled.steps.last().map_or(1.0, |s| s.t);
    let t_opt = data
        .controlled
        .steps
        .iter()
        .find(|s| s.step >= data.first_optimisation_step)
        .map_or(t_end, |s| s.t);
    let body = root.titled(title, (FONT, 24))?;
    let (mut y0, mut y1) = span(series.iter().flatten().map(|p| p.1));
    if log {
        let pos = series.iter().flatten().map(|p| p.1).filter(|&v| v > 0.0);
        y0 = pos.clone().fold(f64::INFINITY, f64::min) / 1.3;
        y1 = pos.fold(0.0, f64::max) * 1.3;
        if !(y0.is_finite() && y1 > y0) {
            (y0, y1) = (1e-3, 1.0);
        }
    } else {
        y0 = y0.min(0.0);
    }
    let names = ["controlled", "uncontrolled (ω_θ = 0)"];
    let colours = [CONTROLLED, UNCONTROLLED];
    macro_rules! body {
        ($chart:ident) => {{
            $chart
                .configure_mesh()
                .light_line_style(WHITE.mix(0.0))
                .x_desc("time t, time units")
                .y_desc(y_desc)
                .y_label_formatter(&|y| format!("{}", tidy(*y)))
                .label_style((FONT, 15))
                .draw()?;
            let (lo, hi) = ($chart.y_range().start, $chart.y_range().end);
            $chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, lo), (t_opt, hi)],
                    BLACK.mix(0.06).filled(),
                )))?
                .label("recognition orbits (both uncontrolled)")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLACK.mix(0.15).filled())
                });
            for (k, s) in series.iter().enumerate().rev() {
                let c = colours[k];
                $chart
                    .draw_series(LineSeries::new(s.clone(), c.stroke_width(2)))?
                    .label(names[k])
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            $chart
                .configure_series_labels()
                .label_font((FONT, 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }};
    }
    let builder = |area| {
        let mut b = ChartBuilder::on(area);
        b.margin(14).x_label_area_size(45).y_label_area_size(80);
        b
    };
    if log {
        let mut chart = builder(&body).build_cartesian_2d(0.0..t_end, (y0..y1).log_scale())?;
        body!(chart);
    } else {
        let mut chart = builder(&body).build_cartesian_2d(0.0..t_end, y0..y1 * 1.15)?;
        body!(chart);
    }
    Ok(())
}

/// `y` to 3 significant digits, for tick labels.
fn tidy(y: f64) -> f64 {
    format!("{y:.2e}").parse().unwrap_or(y)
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
            false,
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
            "trace P_landmarks, length units² (log)",
            positive,
            true,
        )
    }
}

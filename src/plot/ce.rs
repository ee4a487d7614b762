//! The CE figures of a run folder: Fig. 6 as a heat map of the sorted cost vectors
//! (`ce_sorted_costs`) and Fig. 7, the best and the worst feasible cost per iteration
//! (`ce_min_max`).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::RunData;
use super::frame::{self, Entry, Frame, Mark, DESC, TICK};
use super::run::Sign;
use super::text::{self, Align};
use super::{labels, panels, span, ticks, DrawResult, Figure, FONT, PALETTE};
use crate::config::CostKind;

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

/// The colour scale's range shared by every panel: the finite values of `costs` (all
/// sectors' sorted costs and null costs, in the sign drawn); a flat set is widened by ½ either
/// side, an empty one (no finite cost) is `[0, 1]`.
pub fn shared_range(costs: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = costs
        .into_iter()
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
}

/// A panel's caption: the sector and its null cost, `∞` said as the null profile's being
/// infeasible.
pub fn sector_caption(sector: u32, null: f64) -> String {
    if null.is_finite() {
        format!(
            "sector {sector}: null cost {}",
            super::ticks::label(null, &[])
        )
    } else {
        format!("sector {sector}: null cost ∞ (null profile infeasible)")
    }
}

/// Width of the colour bar's column at the right of the figure.
const BAR_COLUMN: u32 = 150;

impl SortedCosts<'_> {
    /// The colour range of the figure: [`shared_range`] over every sector.
    pub fn range(&self) -> (f64, f64) {
        let f = self.1.factor(self.0.config.planner.cost);
        shared_range(
            self.0
                .ce
                .iter()
                .flat_map(|r| r.sorted.iter().chain([&r.null_cost]).map(move |c| f * c)),
        )
    }
}

impl Figure for SortedCosts<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.0.sectors().len();
        let cols = sector_cols(n) as u32;
        (
            520 * cols + BAR_COLUMN,
            100 + 420 * (n as u32).div_ceil(cols.max(1)),
        )
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let kind = self.0.config.planner.cost;
        let f = self.1.factor(kind);
        let sectors = self.0.sectors();
        let (c0, c1) = self.range();
        let entries = vec![
            Entry::new(
                format!(
                    "colour: {} (one scale for all sectors)",
                    plain_cost(self.1, kind)
                ),
                Mark::Band(viridis(0.6).to_rgba()),
            ),
            Entry::new(
                "infeasible candidate (cost ∞)",
                Mark::Band(INFEASIBLE.to_rgba()),
            ),
        ];
        let (w, h) = root.dim_in_pixel();
        let lh = frame::legend_height(root, &entries);
        frame::legend(root, &entries, h as i32 - 4)?;
        let body = root.margin(0, lh + 8, 0, 0);
        let (left, bar) = body.split_horizontally(w - BAR_COLUMN);
        let areas = panels(
            &left,
            &format!(
                "Sorted CE cost vectors per iteration ({} cost; paper Fig. 6)",
                self.0.config.planner.cost
            ),
            sectors.len(),
            sector_cols(sectors.len()),
        )?;
        let norm = |c: f64| (c - c0) / (c1 - c0);
        for ((sector, rows), area) in sectors.iter().zip(&areas) {
            let its: Vec<f64> = rows.iter().map(|r| f64::from(r.iteration)).collect();
            let (i0, i1) = (
                its.first().copied().unwrap_or(0.0) - 0.5,
                its.last().copied().unwrap_or(0.0) + 0.5,
            );
            let xt = ticks::integer(i0, i1, 10);
            let yt = ticks::linear(0.0, 100.0, 5);
            let frame = Frame {
                caption: sector_caption(*sector, f * rows[0].null_cost),
                x_desc: "CE iteration".into(),
                y_desc: "rank in the sorted cost vector, % (0 = best)".into(),
                y_labels: labels(&yt),
                x_labels: labels(&xt),
                legend: Vec::new(),
                right: 0,
            };
            let laid = frame.lay(area)?;
            let mut chart = chart_on!(
                laid,
                ticks::Ticked::linear(i0..i1, xt.clone()),
                ticks::Ticked::linear(0.0..100.0, yt.clone())
            );
            mesh!(chart, &xt, &yt);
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
        }
        // The one colour bar, labelled with the cost, its ticks at the right.
        let (_, bh) = bar.dim_in_pixel();
        let (bx, by0, by1) = (16, 90, bh as i32 - 60);
        text::draw(&bar, &short_cost(self.1, kind), (8, 50), DESC, Align::Left)?;
        let unit = match kind {
            CostKind::Tuo => "landmark-steps",
            CostKind::Tcm => "length units²",
        };
        text::draw(&bar, unit, (8, 70), TICK, Align::Left)?;
        let hgt = (by1 - by0).max(1);
        for yy in by0..by1 {
            let v = c1 - (c1 - c0) * f64::from(yy - by0) / f64::from(hgt);
            bar.draw(&Rectangle::new(
                [(bx, yy), (bx + 20, yy + 1)],
                viridis(norm(v)).filled(),
            ))?;
        }
        bar.draw(&Rectangle::new(
            [(bx, by0), (bx + 20, by1)],
            BLACK.stroke_width(1),
        ))?;
        let ct = ticks::linear(c0, c1, 8);
        let at = |v: f64| by0 + ((c1 - v) / (c1 - c0) * f64::from(hgt)).round() as i32;
        for (v, l) in ct.iter().zip(labels(&ct)) {
            let y = at(*v);
            bar.draw(&PathElement::new(vec![(bx + 20, y), (bx + 25, y)], BLACK))?;
            text::draw(&bar, &l, (bx + 28, y), TICK, Align::Left)?;
        }
        Ok(())
    }
}

/// The cost's short name, for the colour bar's label.
fn short_cost(sign: Sign, kind: CostKind) -> String {
    let k = match kind {
        CostKind::Tuo => "TUO",
        CostKind::Tcm => "TCM",
    };
    if sign.factor(kind) < 0.0 {
        format!("−J_{{{k}}}")
    } else {
        format!("J_{{{k}}}")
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
                    if null.is_finite() {
                        Entry::new("null cost", Mark::Line(BLACK))
                    } else {
                        Entry::new("null cost ∞ (null profile infeasible): no line", Mark::Note)
                    },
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

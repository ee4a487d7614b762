//! The forest plot of `ceslam study compare`: one panel per metric, one row per arm, the paired
//! difference arm − reference with its mean and t interval (dot and bar) and its median with the
//! sign-test interval (ring and thin bar, just below), a line at zero, the Holm-adjusted p-value
//! and the wins/ties/losses at the right. Drawn from `compare.csv` by `ceslam plot STORE`.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{self, Entry, Frame, Mark, TICK};
use super::{panels, save, span, ticks, DrawResult, Figure, FONT, PALETTE};
use crate::error::{Error, Result};
use crate::study::compare::COMPARE_COLUMNS;

/// One arm's row of one metric.
#[derive(Clone, Debug, PartialEq)]
pub struct ForestRow {
    /// The arm's label.
    pub arm: String,
    /// Mean difference and its t interval.
    pub mean: (f64, f64, f64),
    /// Median difference and its sign-test interval.
    pub median: (f64, f64, f64),
    /// Holm-adjusted p-value.
    pub holm_p: f64,
    /// Wins, ties, losses.
    pub wtl: (usize, usize, usize),
}

/// One metric's panel.
#[derive(Clone, Debug, PartialEq)]
pub struct ForestPanel {
    /// The metric.
    pub metric: String,
    /// `lower` or `higher`.
    pub better: String,
    /// Its arms, in file order.
    pub rows: Vec<ForestRow>,
}

/// The forest plot of a `compare.csv`.
pub struct Forest {
    /// The panels, in file order.
    pub panels: Vec<ForestPanel>,
}

impl Forest {
    /// Reads `compare.csv`; its header must be [`COMPARE_COLUMNS`].
    pub fn read(path: &Path) -> Result<Forest> {
        let bad = |m: String| Error::Plot(format!("{}: {m}", path.display()));
        let mut reader = csv::Reader::from_path(path).map_err(|source| Error::PlotCsv {
            context: format!("cannot read {}", path.display()),
            source,
        })?;
        let header: Vec<String> = reader
            .headers()
            .map_err(|source| Error::PlotCsv {
                context: format!("cannot read {}", path.display()),
                source,
            })?
            .iter()
            .map(String::from)
            .collect();
        if header != COMPARE_COLUMNS {
            return Err(bad(format!(
                "columns {} but compare.csv has {}; write it anew with `ceslam study compare`",
                header.join(","),
                COMPARE_COLUMNS.join(",")
            )));
        }
        let col = |name: &str| {
            COMPARE_COLUMNS
                .iter()
                .position(|c| *c == name)
                .expect("a column")
        };
        let mut panels: Vec<ForestPanel> = Vec::new();
        for (line, r) in reader.records().enumerate() {
            let r = r.map_err(|source| Error::PlotCsv {
                context: format!("cannot read {}", path.display()),
                source,
            })?;
            let num = |name: &str| -> Result<f64> {
                let s = &r[col(name)];
                s.parse().map_err(|_| {
                    bad(format!(
                        "row {}: `{name}` = `{s}` is not a number",
                        line + 2
                    ))
                })
            };
            let count = |name: &str| -> Result<usize> {
                let s = &r[col(name)];
                s.parse()
                    .map_err(|_| bad(format!("row {}: `{name}` = `{s}` is not a count", line + 2)))
            };
            let row = ForestRow {
                arm: r[col("arm")].to_string(),
                mean: (num("mean_diff")?, num("ci_lo")?, num("ci_hi")?),
                median: (num("median_diff")?, num("median_lo")?, num("median_hi")?),
                holm_p: num("holm_p")?,
                wtl: (count("wins")?, count("ties")?, count("losses")?),
            };
            let metric = &r[col("metric")];
            match panels.last_mut() {
                Some(p) if p.metric == metric => p.rows.push(row),
                _ => panels.push(ForestPanel {
                    metric: metric.to_string(),
                    better: r[col("better")].to_string(),
                    rows: vec![row],
                }),
            }
        }
        if panels.is_empty() {
            return Err(bad("no rows".into()));
        }
        Ok(Forest { panels })
    }
}

const MEAN: RGBColor = PALETTE[0];
const MEDIAN: RGBColor = PALETTE[1];

impl Figure for Forest {
    fn size(&self) -> (u32, u32) {
        let n = self.panels.len() as u32;
        let cols = n.clamp(1, 2);
        let arms = self.panels.iter().map(|p| p.rows.len()).max().unwrap_or(1) as u32;
        (cols * 620, 110 + n.div_ceil(cols) * (110 + 46 * arms))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let entries = vec![
            Entry::new("mean difference, t interval", Mark::Dot(MEAN)),
            Entry::new("median difference, sign-test interval", Mark::Ring(MEDIAN)),
        ];
        let (_, h) = root.dim_in_pixel();
        let lh = frame::legend_height(root, &entries);
        frame::legend(root, &entries, h as i32 - 4)?;
        let top = root.margin(0, lh + 8, 0, 0);
        let areas = panels(
            &top,
            "Paired differences, arm − reference (right: Holm p, wins/ties/losses)",
            self.panels.len(),
            2,
        )?;
        for (panel, area) in self.panels.iter().zip(&areas) {
            let n = panel.rows.len();
            let (x0, x1) = span(
                panel
                    .rows
                    .iter()
                    .flat_map(|r| {
                        [
                            r.mean.0, r.mean.1, r.mean.2, r.median.0, r.median.1, r.median.2,
                        ]
                    })
                    .chain([0.0]),
            );
            let xt = ticks::linear(x0, x1, 6);
            let arms: Vec<String> = panel.rows.iter().map(|r| r.arm.clone()).collect();
            let notes: Vec<String> = panel
                .rows
                .iter()
                .map(|r| {
                    format!(
                        "p {}  {}/{}/{}",
                        if r.holm_p.is_nan() {
                            "-".to_string()
                        } else if r.holm_p < 0.001 {
                            "< 0.001".to_string()
                        } else {
                            format!("{:.3}", r.holm_p)
                        },
                        r.wtl.0,
                        r.wtl.1,
                        r.wtl.2
                    )
                })
                .collect();
            let note_w = notes
                .iter()
                .map(|s| super::text::measure(area, s, TICK).0)
                .max()
                .unwrap_or(0)
                + 16;
            let frame = Frame {
                caption: format!("{} ({} is better)", panel.metric, panel.better),
                x_desc: format!("{} difference", panel.metric),
                y_desc: String::new(),
                y_labels: arms.clone(),
                x_labels: xt.iter().map(|&v| ticks::label(v, &xt)).collect(),
                legend: Vec::new(),
                right: note_w,
            };
            let laid = frame.lay(area)?;
            let y_top = n as f64 - 0.5;
            let mut chart = ChartBuilder::on(&laid.area)
                .margin_top(8)
                .margin_left(6)
                .margin_right(laid.right)
                .x_label_area_size(laid.x_label_area)
                .y_label_area_size(laid.y_label_area)
                .build_cartesian_2d(ticks::Ticked::linear(x0..x1, xt.clone()), -0.5..y_top)?;
            let arms_ = arms.clone();
            chart
                .configure_mesh()
                .light_line_style(TRANSPARENT)
                .bold_line_style(BLACK.mix(0.08))
                .y_labels(n)
                .y_label_formatter(&|y: &f64| {
                    let i = y.round();
                    if (y - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < arms_.len() {
                        // Top to bottom in file order.
                        arms_[arms_.len() - 1 - i as usize].clone()
                    } else {
                        String::new()
                    }
                })
                .x_label_formatter(&|x| ticks::label(*x, &xt))
                .label_style((FONT, TICK))
                .draw()?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(0.0, -0.5), (0.0, y_top)],
                BLACK.mix(0.6).stroke_width(1),
            )))?;
            for (i, r) in panel.rows.iter().enumerate() {
                let y = (n - 1 - i) as f64;
                let (ym, yd) = (y + 0.12, y - 0.12);
                if r.mean.1.is_finite() && r.mean.2.is_finite() {
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(r.mean.1, ym), (r.mean.2, ym)],
                        MEAN.stroke_width(3),
                    )))?;
                }
                if r.mean.0.is_finite() {
                    chart.draw_series(std::iter::once(Circle::new(
                        (r.mean.0, ym),
                        5,
                        MEAN.filled(),
                    )))?;
                }
                if r.median.1.is_finite() && r.median.2.is_finite() {
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(r.median.1, yd), (r.median.2, yd)],
                        MEDIAN.stroke_width(1),
                    )))?;
                }
                if r.median.0.is_finite() {
                    chart.draw_series(std::iter::once(Circle::new(
                        (r.median.0, yd),
                        5,
                        MEDIAN.stroke_width(2),
                    )))?;
                }
                let (px, py) = chart.backend_coord(&(x1, y));
                area.draw(&Text::new(
                    notes[i].clone(),
                    (
                        px - area.get_base_pixel().0 + 10,
                        py - area.get_base_pixel().1 - 7,
                    ),
                    (FONT, TICK),
                ))?;
            }
        }
        Ok(())
    }
}

/// Draws `forest.svg` and `forest.png` of `<dir>/compare.csv` into `out`.
pub fn forest_figure(dir: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let forest = Forest::read(&dir.join("compare.csv"))?;
    save(&forest, &out.join("forest"))
}

//! The frame around one chart: its caption, the axis descriptions (the y one above the axis,
//! where a subscript reads upright), and the legend in rows below the x axis, outside the plot
//! area so it never covers data. Label areas and margins are sized from the tick labels
//! themselves, so none is clipped.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::text::{self, Align};
use super::DrawResult;

/// How a legend entry is drawn.
#[derive(Clone, Copy, Debug)]
pub enum Mark {
    /// A solid line.
    Line(RGBColor),
    /// A dashed line.
    Dashed(RGBColor),
    /// A filled box (a band, a shaded span).
    Band(RGBAColor),
    /// A filled dot.
    Dot(RGBColor),
    /// A hollow ring.
    Ring(RGBColor),
    /// A line with a dot on it (a series with markers).
    LineDot(RGBColor),
    /// A line over a band of its colour (a mean and its interval).
    LineBand(RGBColor, bool),
    /// No mark: the entry is a note (something not drawn, and why).
    Note,
}

/// One legend entry.
#[derive(Clone, Debug)]
pub struct Entry {
    /// The label (`_` subscripts allowed, see [`text`]).
    pub label: String,
    /// Its mark.
    pub mark: Mark,
}

impl Entry {
    /// An entry.
    pub fn new(label: impl Into<String>, mark: Mark) -> Entry {
        Entry {
            label: label.into(),
            mark,
        }
    }
}

/// What surrounds a chart.
#[derive(Clone, Debug, Default)]
pub struct Frame {
    /// Caption above the chart (may be empty).
    pub caption: String,
    /// Description of the x axis.
    pub x_desc: String,
    /// Description of the y axis, drawn above the axis.
    pub y_desc: String,
    /// The y tick labels (to size the label area).
    pub y_labels: Vec<String>,
    /// The x tick labels (to size the right margin for the last one).
    pub x_labels: Vec<String>,
    /// Legend entries, in order.
    pub legend: Vec<Entry>,
    /// Pixels kept free at the right of the chart (a colour bar).
    pub right: u32,
}

/// Tick-label font size.
pub const TICK: f64 = 14.0;
/// Axis-description and legend font size.
pub const DESC: f64 = 15.0;
/// Caption font size.
pub const CAPTION: f64 = 18.0;

/// Where the chart goes once the frame is drawn.
pub struct Laid<DB: DrawingBackend> {
    /// The area for `ChartBuilder::on`.
    pub area: DrawingArea<DB, Shift>,
    /// The y label area size.
    pub y_label_area: u32,
    /// The x label area size.
    pub x_label_area: u32,
    /// The right margin (room for the last x label, plus [`Frame::right`]).
    pub right: u32,
}

impl Frame {
    /// Draws the caption, the axis descriptions and the legend on `area`; returns the rest.
    pub fn lay<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<Laid<DB>, DrawingAreaErrorKind<DB::ErrorType>> {
        let (w, h) = area.dim_in_pixel();
        let (w, h) = (w as i32, h as i32);
        let pad = 10;
        let cap_h = if self.caption.is_empty() {
            4
        } else {
            (1.7 * CAPTION) as i32
        };
        if !self.caption.is_empty() {
            text::draw(
                area,
                &self.caption,
                (w / 2, cap_h / 2 + 2),
                CAPTION,
                Align::Centre,
            )?;
        }
        let ydesc_h = (1.6 * DESC) as i32;
        text::draw(
            area,
            &self.y_desc,
            (pad, cap_h + ydesc_h / 2),
            DESC,
            Align::Left,
        )?;
        let legend_h = legend(area, &self.legend, h)?;
        let xdesc_h = (1.7 * DESC) as i32;
        text::draw(
            area,
            &self.x_desc,
            (w / 2, h - legend_h - xdesc_h / 2),
            DESC,
            Align::Centre,
        )?;
        let chart = area.margin(cap_h + ydesc_h, legend_h + xdesc_h, 0, 0);
        let y_label_area = self
            .y_labels
            .iter()
            .map(|l| text::measure(area, l, TICK).0)
            .max()
            .unwrap_or(0)
            + 16;
        let last_x = self
            .x_labels
            .last()
            .map_or(0, |l| text::measure(area, l, TICK).0);
        Ok(Laid {
            area: chart,
            y_label_area: y_label_area.max(30),
            x_label_area: (1.9 * TICK) as u32,
            right: (last_x / 2 + 8).max(16) + self.right,
        })
    }
}

/// Rows of legend entries that fit across `area`: entry indices per row, and each entry's width.
fn legend_rows<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
) -> (Vec<Vec<usize>>, Vec<i32>) {
    let w = area.dim_in_pixel().0 as i32;
    let widths: Vec<i32> = entries
        .iter()
        .map(|e| 34 + text::measure(area, &e.label, DESC).0 as i32 + 18)
        .collect();
    let mut rows: Vec<Vec<usize>> = Vec::new();
    let mut used = i32::MAX;
    for (i, &ew) in widths.iter().enumerate() {
        if used.saturating_add(ew) > w - 20 {
            rows.push(Vec::new());
            used = 0;
        }
        if let Some(r) = rows.last_mut() {
            r.push(i);
        }
        used += ew;
    }
    (rows, widths)
}

const ROW: i32 = (1.6 * DESC) as i32;

/// The height the legend of `entries` takes across `area` (0 without entries).
pub fn legend_height<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, entries: &[Entry]) -> i32 {
    let rows = legend_rows(area, entries).0.len() as i32;
    if rows == 0 {
        0
    } else {
        rows * ROW + 6
    }
}

/// Draws the legend of `entries` in centred rows ending at `bottom` of `area`; returns its
/// height.
pub fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    bottom: i32,
) -> std::result::Result<i32, DrawingAreaErrorKind<DB::ErrorType>> {
    let w = area.dim_in_pixel().0 as i32;
    let (rows, widths) = legend_rows(area, entries);
    let height = legend_height(area, entries);
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|&i| widths[i]).sum();
        let mut x = (w - total) / 2;
        let y = bottom - height + r as i32 * ROW + ROW / 2 + 2;
        for &i in row {
            let e = &entries[i];
            mark(area, e.mark, (x, y))?;
            text::draw(area, &e.label, (x + 34, y), DESC, Align::Left)?;
            x += widths[i];
        }
    }
    Ok(height)
}

/// Draws a legend mark 28 pixels wide starting at `(x, y)`.
fn mark<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    m: Mark,
    (x, y): (i32, i32),
) -> DrawResult<DB> {
    match m {
        Mark::Line(c) => area.draw(&PathElement::new(
            vec![(x, y), (x + 28, y)],
            c.stroke_width(3),
        )),
        Mark::LineDot(c) => {
            area.draw(&PathElement::new(
                vec![(x, y), (x + 28, y)],
                c.stroke_width(2),
            ))?;
            area.draw(&Circle::new((x + 14, y), 4, c.filled()))
        }
        Mark::Dashed(c) => {
            for k in 0..3 {
                let x0 = x + 11 * k;
                area.draw(&PathElement::new(
                    vec![(x0, y), (x0 + 6, y)],
                    c.stroke_width(3),
                ))?;
            }
            Ok(())
        }
        Mark::Band(c) => area.draw(&Rectangle::new([(x, y - 6), (x + 28, y + 6)], c.filled())),
        Mark::Dot(c) => area.draw(&Circle::new((x + 14, y), 5, c.filled())),
        Mark::Ring(c) => area.draw(&Circle::new((x + 14, y), 5, c.stroke_width(1))),
        Mark::LineBand(c, dashed) => {
            area.draw(&Rectangle::new(
                [(x, y - 7), (x + 28, y + 7)],
                c.mix(0.25).filled(),
            ))?;
            if dashed {
                mark(area, Mark::Dashed(c), (x, y))
            } else {
                mark(area, Mark::LineDot(c), (x, y))
            }
        }
        Mark::Note => Ok(()),
    }
}

//! The paper's Figs. 4 and 5: the optimisation orbit in the orbit plane (frame {H}), the
//! landmarks projected onto it (seen by that twin in the optimisation orbits, and never seen)
//! and the sensor's field of view at chosen times; uncontrolled left, controlled right with
//! the uncontrolled field of view as a dashed ghost.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::{RunData, TwinData};
use super::frame::{self, Entry, Frame, Mark, DESC, TICK};
use super::text::{self, Align};
use super::{labels, panels, ticks, DrawResult, Figure, FONT};
use crate::math;
use crate::model::params::dot;

const GREEN: RGBColor = RGBColor(0, 150, 70);
const GREY: RGBColor = RGBColor(150, 150, 150);
/// A field of view in {H}: apex and the two far corners.
type Triangle = [(f64, f64); 3];

/// Never-seen landmarks: darker than the ghost so a hollow ring reads on the green.
const NEVER: RGBColor = RGBColor(90, 90, 90);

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

    /// Half the side of the inset around the target: the landmarks' extent in {H} with a
    /// margin, at least 1.
    pub fn inset_half(&self) -> f64 {
        let r = self
            .data
            .landmarks
            .iter()
            .map(|&p| {
                let (x, y) = self.h(p);
                x.abs().max(y.abs())
            })
            .fold(0.0, f64::max);
        (1.25 * r).max(1.0)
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
            Mark::Ring(NEVER),
        ));
        // The orbit left, the target enlarged right (the landmarks are a cluster a few
        // length units wide at the centre of an orbit some 60 across).
        let (w, h) = area.dim_in_pixel();
        let (main, side) = area.split_horizontally(w * 68 / 100);
        let legend_h = frame::legend_height(&main, &legend);
        let (x0, x1) = (-36.0, 36.0);
        let xt = ticks::linear(x0, x1, 6);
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
        // 60 px across and 120 px down besides the legend: caption, y description, ticks,
        // x description).
        let plot_w = f64::from(main.dim_in_pixel().0) - 60.0 - 24.0;
        let plot_h = f64::from(h) - 120.0 - f64::from(legend_h);
        let half_h = (36.0 * plot_h / plot_w).max(10.0);
        let yt = ticks::linear(-half_h, half_h, 6);
        frame.y_labels = labels(&yt);
        let laid = frame.lay(&main)?;
        let mut chart = chart_on!(
            laid,
            ticks::Ticked::linear(x0..x1, xt.clone()),
            ticks::Ticked::linear(-half_h..half_h, yt.clone())
        );
        mesh!(chart, &xt, &yt);
        chart.draw_series(LineSeries::new(path, BLACK.stroke_width(2)))?;
        let r = self.inset_half();
        let fovs: Vec<(Triangle, Option<Triangle>)> = self
            .times
            .iter()
            .map(|&i| (self.fov(twin, i), ghost.map(|g| self.fov(g, i))))
            .collect();
        for (tri, gt) in &fovs {
            chart.draw_series(std::iter::once(Polygon::new(
                tri.to_vec(),
                GREEN.mix(0.18).filled(),
            )))?;
            let mut outline = tri.to_vec();
            outline.push(tri[0]);
            chart.draw_series(LineSeries::new(outline, GREEN.stroke_width(1)))?;
            if let Some(gt) = gt {
                let line = vec![gt[1], gt[0], gt[2]];
                chart.draw_series(DashedLineSeries::new(line, 6, 4, GREY.stroke_width(2)))?;
            }
            chart.draw_series(std::iter::once(Circle::new(tri[0], 5, BLACK.filled())))?;
        }
        // Time labels outside the orbit, away from the line: along the direction from the
        // target to the chaser, aligned away from it.
        for (&i, (tri, _)) in self.times.iter().zip(&fovs) {
            let (ax, ay) = tri[0];
            let n = (ax * ax + ay * ay).sqrt().max(1e-9);
            let at = chart.backend_coord(&(ax + 2.2 * ax / n, ay + 2.2 * ay / n));
            let base = main.get_base_pixel();
            let align = if ax >= 0.0 { Align::Left } else { Align::Right };
            text::draw(
                &main,
                &format!("t = {:.1}", twin.steps[i].t),
                (at.0 - base.0, at.1 - base.1),
                TICK,
                align,
            )?;
        }
        chart.draw_series(std::iter::once(Rectangle::new(
            [(-r, -r), (r, r)],
            BLACK.stroke_width(1),
        )))?;
        chart.draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            6,
            BLACK.stroke_width(2),
        )))?;
        // The inset: the square drawn at the target, enlarged, with equal scales (a square
        // plot area, centred in the height the orbit's chart takes).
        let sw = side.dim_in_pixel().0.saturating_sub(12);
        let plot = f64::from(sw) - 60.0 - 24.0;
        let room = f64::from(h) - f64::from(legend_h) - 120.0;
        let pad = ((room - plot) / 2.0).max(0.0) as i32;
        let side = side.margin(pad, legend_h + pad, 12, 0);
        let it = ticks::linear(-r, r, 4);
        let inset = Frame {
            caption: "the square at × enlarged".into(),
            x_desc: "i_{H}".into(),
            y_desc: "j_{H}".into(),
            y_labels: labels(&it),
            x_labels: labels(&it),
            legend: Vec::new(),
            right: 0,
        };
        let (ih, iyt) = (r, it.clone());
        let laid = inset.lay(&side)?;
        let mut chart = chart_on!(
            laid,
            ticks::Ticked::linear(-r..r, it.clone()),
            ticks::Ticked::linear(-ih..ih, iyt.clone())
        );
        mesh!(chart, &it, &iyt);
        for (tri, _) in &fovs {
            chart.draw_series(std::iter::once(Polygon::new(
                tri.to_vec(),
                GREEN.mix(0.10).filled(),
            )))?;
        }
        chart.draw_series(
            no.iter()
                .map(|&id| Circle::new(self.h(d.landmarks[id]), 6, NEVER.stroke_width(2))),
        )?;
        chart.draw_series(
            yes.iter()
                .map(|&id| Circle::new(self.h(d.landmarks[id]), 6, GREEN.filled())),
        )?;
        chart.draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            7,
            BLACK.stroke_width(2),
        )))?;
        Ok(())
    }

    /// The note under the figure: why the true orbit does not close.
    pub fn note(&self) -> String {
        let sigma = self.data.config.truth.process_sigma[3];
        format!(
            "The true orbit does not close: the heading φ carries process noise (σ = {sigma} rad per step, truth.process_sigma), which accumulates over the orbit."
        )
    }
}

impl Figure for OrbitFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1800, 660)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let d = self.data;
        let (w, h) = root.dim_in_pixel();
        text::draw(
            root,
            &self.note(),
            (w as i32 / 2, h as i32 - 16),
            DESC,
            Align::Centre,
        )?;
        let top = root.margin(0, 34, 0, 0);
        let areas = panels(
            &top,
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

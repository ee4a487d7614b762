//! Figures with plotters, each as SVG and PNG: a run folder's (the paper's Figs. 4-7, visible
//! landmarks and the landmark covariance trace) and a study store's (each metric against each
//! swept key with its 95% band, and a mission study's realised cost against the rollouts it
//! spent). `docs/STUDIES.md` says what each figure shows.
//!
//! Text is drawn with a TrueType font loaded at run time: `$CESLAM_FONT` if set, else DejaVu
//! Sans from the usual system paths (Debian: `fonts-dejavu-core`). No font lookup by name.

pub mod budget;
pub mod data;
pub mod run;
pub mod study;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

pub use run::run_figures;
pub use study::study_figures;

/// Where the font is looked for when `$CESLAM_FONT` is not set.
pub const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
];

/// The font family every figure uses.
pub const FONT: &str = "sans-serif";

/// Loads and registers the font once.
pub fn ensure_font() -> Result<()> {
    static LOADED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    LOADED
        .get_or_init(|| {
            let candidates: Vec<PathBuf> = match std::env::var_os("CESLAM_FONT") {
                Some(p) => vec![PathBuf::from(p)],
                None => FONT_PATHS.iter().map(PathBuf::from).collect(),
            };
            let Some((path, bytes)) = candidates
                .iter()
                .find_map(|p| std::fs::read(p).ok().map(|b| (p, b)))
            else {
                return Err(format!(
                    "no font found at {}; install DejaVu Sans (Debian: apt-get install fonts-dejavu-core) or set CESLAM_FONT to a .ttf file",
                    candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
                ));
            };
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font(FONT, FontStyle::Normal, bytes)
                .map_err(|_| format!("{} is not a usable TrueType font", path.display()))
        })
        .clone()
        .map_err(Error::Plot)
}

/// The error type of drawing on backend `DB`.
pub type DrawResult<DB> =
    std::result::Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// A figure that can be drawn on any plotters backend.
pub trait Figure {
    /// Size in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the whole figure on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

/// Writes `figure` as `<stem>.svg` and `<stem>.png`; returns both paths.
pub fn save<F: Figure>(figure: &F, stem: &Path) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let fail = |p: &Path, e: String| Error::Plot(format!("drawing {}: {e}", p.display()));
    {
        let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&svg, e.to_string()))?;
        figure.draw(&root).map_err(|e| fail(&svg, e.to_string()))?;
        root.present().map_err(|e| fail(&svg, e.to_string()))?;
    }
    {
        let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&png, e.to_string()))?;
        figure.draw(&root).map_err(|e| fail(&png, e.to_string()))?;
        root.present().map_err(|e| fail(&png, e.to_string()))?;
    }
    Ok(vec![svg, png])
}

/// Panels of a figure: `n` areas in a grid of `cols` columns below a title.
pub fn panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    n: usize,
    cols: usize,
) -> std::result::Result<Vec<DrawingArea<DB, Shift>>, DrawingAreaErrorKind<DB::ErrorType>> {
    let body = root.titled(title, (FONT, 26))?;
    let cols = cols.clamp(1, n.max(1));
    let rows = n.div_ceil(cols).max(1);
    Ok(body
        .split_evenly((rows, cols))
        .into_iter()
        .take(n)
        .collect())
}

/// `[lo, hi]` of the finite values, widened by 5% (and to a unit interval when flat).
pub fn span(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// Colours of series, in order (colour-blind safe, Okabe-Ito).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

/// A folder for figures: `out`, or `<dir>/figures`; created if needed.
pub fn figure_dir(dir: &Path, out: Option<&Path>) -> Result<PathBuf> {
    let d = out.map_or_else(|| dir.join("figures"), Path::to_path_buf);
    std::fs::create_dir_all(&d)
        .map_err(|e| Error::io(format!("cannot create {}", d.display()), e))?;
    Ok(d)
}

/// Draws the figures of `dir`, a run folder (`summary.json`) or a study store (`study.json`),
/// into `out` (default `<dir>/figures`). A study store also gets [`budget::BUDGET_STEM`], its
/// realised cost against the rollouts spent, where [`budget::no_budget_figure`] allows (else a
/// note on standard error says why not). Returns the files written.
pub fn plot_dir(dir: &Path, out: Option<&Path>) -> Result<Vec<PathBuf>> {
    if dir.join("study.json").exists() {
        let mut files = study_figures(dir, out)?;
        let data = crate::study::StoreData::read(dir)?;
        match budget::no_budget_figure(&data) {
            None => files.extend(budget::budget_figures_of(&data, out)?),
            Some(why) => eprintln!(
                "note: {}: no figure of cost against rollouts: {why}",
                dir.display()
            ),
        }
        Ok(files)
    } else if dir.join("summary.json").exists() {
        run_figures(dir, out)
    } else {
        Err(Error::Plot(format!(
            "{} is neither a run folder (summary.json) nor a study store (study.json)",
            dir.display()
        )))
    }
}

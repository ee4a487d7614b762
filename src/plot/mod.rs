//! Figures with plotters, each as SVG and PNG: a run folder's (the paper's Figs. 4-7, visible
//! landmarks and the landmark covariance trace) and a study store's (the metrics against each
//! swept key with their t bands at the store's confidence level, and a mission study's
//! realised cost against the rollouts it spent). `docs/STUDIES.md` says what each figure shows.
//!
//! Text is drawn with a TrueType font loaded at run time: `$CESLAM_FONT` if set, else DejaVu
//! Sans from the usual Linux and macOS paths ([`font_paths`]). No font lookup by name. Without
//! the font the SVG files are still written (their text is set by the viewer's font) and a
//! warning says which font is missing and how to install it; the PNG files are left out.

// Chart helpers shared by the figure modules (textual scope: defined before them).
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

pub mod budget;
pub mod ce;
pub mod check;
pub mod data;
pub mod forest;
pub mod frame;
pub mod orbit;
pub mod run;
pub mod study;
pub mod svg;
pub mod text;
pub mod ticks;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

pub use run::run_figures;
pub use study::study_figures;

/// Where DejaVu Sans is looked for on Linux (Debian/Ubuntu, Arch, Fedora, others).
pub const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
];

/// Where DejaVu Sans is looked for on macOS, besides `~/Library/Fonts` (where
/// `brew install --cask font-dejavu` puts it).
pub const MACOS_FONT_PATHS: [&str; 3] = [
    "/Library/Fonts/DejaVuSans.ttf",
    "/System/Library/Fonts/DejaVuSans.ttf",
    "/System/Library/Fonts/Supplemental/DejaVuSans.ttf",
];

/// The variable that names the font file to use instead of the search.
pub const FONT_VAR: &str = "CESLAM_FONT";

/// The font family every figure uses.
pub const FONT: &str = "sans-serif";

/// The files looked at for the font, in order: only `$CESLAM_FONT` when it is set, else
/// [`FONT_PATHS`], [`MACOS_FONT_PATHS`], `~/Library/Fonts/DejaVuSans.ttf` and
/// `~/.local/share/fonts/DejaVuSans.ttf`.
pub fn font_paths() -> Vec<PathBuf> {
    if let Some(p) = std::env::var_os(FONT_VAR) {
        return vec![PathBuf::from(p)];
    }
    let mut v: Vec<PathBuf> = FONT_PATHS
        .iter()
        .chain(&MACOS_FONT_PATHS)
        .map(PathBuf::from)
        .collect();
    if let Some(home) = std::env::var_os("HOME") {
        let home = PathBuf::from(home);
        v.push(home.join("Library/Fonts/DejaVuSans.ttf"));
        v.push(home.join(".local/share/fonts/DejaVuSans.ttf"));
    }
    v
}

/// Loads and registers the font once; the error says where it was looked for and how to
/// install it.
pub fn ensure_font() -> Result<()> {
    static LOADED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    LOADED
        .get_or_init(|| {
            let candidates = font_paths();
            let Some((path, bytes)) = candidates
                .iter()
                .find_map(|p| std::fs::read(p).ok().map(|b| (p, b)))
            else {
                let looked = candidates
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(if std::env::var_os(FONT_VAR).is_some() {
                    format!("the font file {looked} (from ${FONT_VAR}) cannot be read")
                } else {
                    format!(
                        "the font DejaVu Sans (DejaVuSans.ttf) was not found (looked at {looked}); \
                         install it (Debian/Ubuntu: apt-get install fonts-dejavu-core; Fedora: \
                         dnf install dejavu-sans-fonts; macOS: brew install --cask font-dejavu) \
                         or set {FONT_VAR} to a .ttf file"
                    )
                });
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

/// Writes `figure` as `<stem>.svg` and `<stem>.png`; returns the paths written. Without the
/// font (see [`ensure_font`]) only the SVG is written, its text measured by estimate, and a
/// warning is printed to stderr (once per process).
pub fn save<F: Figure>(figure: &F, stem: &Path) -> Result<Vec<PathBuf>> {
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let fail = |p: &Path, e: String| Error::Plot(format!("drawing {}: {e}", p.display()));
    fn draw_on<DB: DrawingBackend, F: Figure>(
        figure: &F,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        figure.draw(&root).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    }
    if let Err(e) = ensure_font() {
        static WARNED: OnceLock<()> = OnceLock::new();
        WARNED.get_or_init(|| {
            eprintln!("warning: PNG figures left out, SVG figures written: {e}");
        });
        let backend = svg::MeasuredSvg::new(SVGBackend::new(&svg, figure.size()));
        draw_on(figure, backend.into_drawing_area()).map_err(|e| fail(&svg, e))?;
        return Ok(vec![svg]);
    }
    draw_on(
        figure,
        SVGBackend::new(&svg, figure.size()).into_drawing_area(),
    )
    .map_err(|e| fail(&svg, e))?;
    draw_on(
        figure,
        BitMapBackend::new(&png, figure.size()).into_drawing_area(),
    )
    .map_err(|e| fail(&png, e))?;
    Ok(vec![svg, png])
}

/// What `ceslam plot` may be asked besides the folder.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PlotOptions {
    /// Study sheets: the metrics to draw (names of `runs.csv` columns, or a pair's stem such as
    /// `tuo` for `tuo_controlled` and `tuo_uncontrolled`); `None` draws every metric that is not
    /// constant across the runs.
    pub metrics: Option<Vec<String>>,
    /// Figs. 6 and 7 in the paper's sign: TUO drawn as `−J`, the time under observation less
    /// the actuation term, higher is better (TCM costs are the paper's already).
    pub paper_sign: bool,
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

/// Tick labels of `t`, each with the decimals the spacing needs.
pub fn labels(t: &[f64]) -> Vec<String> {
    t.iter().map(|&v| ticks::label(v, t)).collect()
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
    plot_dir_with(dir, out, &PlotOptions::default())
}

/// [`plot_dir`] with options; an option that does not apply to the kind of folder is an error.
pub fn plot_dir_with(dir: &Path, out: Option<&Path>, opts: &PlotOptions) -> Result<Vec<PathBuf>> {
    if dir.join("study.json").exists() {
        if opts.paper_sign {
            return Err(Error::Plot(format!(
                "--paper-sign applies to a run folder's Figs. 6 and 7; {} is a study store",
                dir.display()
            )));
        }
        let data = crate::study::StoreData::read(dir)?;
        check::store(&data)?;
        let compared = dir.join("compare.csv").exists();
        let mut files = if data.info.axes.is_empty() && compared {
            // A store without axes has nothing to draw against but its comparison.
            Vec::new()
        } else {
            study::study_figures_with(dir, out, opts.metrics.as_deref())?
        };
        if compared {
            files.extend(forest::forest_figure(dir, &figure_dir(dir, out)?)?);
        }
        match budget::no_budget_figure(&data) {
            None => files.extend(budget::budget_figures_of(&data, out)?),
            Some(why) => eprintln!(
                "note: {}: no figure of cost against rollouts: {why}",
                dir.display()
            ),
        }
        Ok(files)
    } else if dir.join("summary.json").exists() {
        if opts.metrics.is_some() {
            return Err(Error::Plot(format!(
                "--metrics applies to a study store; {} is a run folder",
                dir.display()
            )));
        }
        run::run_figures_with(dir, out, opts.paper_sign)
    } else {
        Err(Error::Plot(format!(
            "{} is neither a run folder (summary.json) nor a study store (study.json)",
            dir.display()
        )))
    }
}

//! `ceslam plot` and `ceslam run --plots`: every figure is written as well-formed, non-empty SVG
//! and PNG, and the figure data is the run's CSV data; subscripts, log-axis tick labels, the
//! study sheets' choice of metrics and the SVG written without a font.

mod common;
use common::ceslam_succeeds as ceslam;
use std::path::{Path, PathBuf};
use std::process::Command;

use ceslam::plot::data::{RunData, Table};
use ceslam::plot::run::{MinMax, Sign, Trace, Visible};
use ceslam::plot::study::{is_constant, metric_columns, select_metrics};
use ceslam::study::StoreData;

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// The figures `run --plots` and `ceslam plot` draw from a run folder (file stems).
const RUN_FIGURES: [&str; 5] = [
    "orbit",
    "ce_sorted_costs",
    "ce_min_max",
    "visible",
    "landmark_trace",
];

fn scratch(name: &str) -> common::Scratch {
    common::Scratch::new("plot", name)
}

/// Runs ceslam with `envs`; returns (success, stderr).
fn ceslam_env(args: &[&str], envs: &[(&str, &str)]) -> (bool, String) {
    let out = Command::new(BIN)
        .args(args)
        .envs(envs.iter().copied())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The contents of every `<text>` element of an SVG file.
/// Writes `spec` into `dir`, runs it into `dir/store` and draws the store's figures.
fn plotted_study(dir: &Path, spec: &str) -> PathBuf {
    let path = dir.join("spec.toml");
    std::fs::write(&path, spec).unwrap();
    let store = dir.join("store");
    ceslam(&[
        "study",
        path.to_str().unwrap(),
        "--out",
        store.to_str().unwrap(),
        "-q",
    ]);
    ceslam(&["plot", store.to_str().unwrap(), "-q"]);
    store
}

fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).unwrap();
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

/// The font size of the `<text>` element whose content is `content`.
fn font_size_of(path: &Path, content: &str) -> Option<f64> {
    let svg = std::fs::read_to_string(path).unwrap();
    svg.split("<text").skip(1).find_map(|t| {
        let end = t.find('>')?;
        let body = &t[end + 1..];
        if body[..body.find("</text>")?].trim() != content {
            return None;
        }
        let attrs = &t[..end];
        let at = attrs.find("font-size=\"")? + "font-size=\"".len();
        attrs[at..].split('"').next()?.parse().ok()
    })
}

/// A well-formed SVG (XML with an svg root and drawn elements) and a decodable PNG of the
/// expected size with more than one colour.
fn check_figure(stem: &Path) {
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
        "{}",
        stem.display()
    );
    assert!(
        svg.contains("<text")
            && (svg.contains("<polyline") || svg.contains("<path") || svg.contains("<circle"))
    );
    assert_eq!(svg.matches("<svg").count(), svg.matches("</svg>").count());
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{}", stem.display());
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert!(
        width >= 800 && height >= 400,
        "{}: {width}x{height}",
        stem.display()
    );
    assert!(
        png.len() > 20_000,
        "{}: {} bytes is an empty picture",
        stem.display(),
        png.len()
    );
}

#[test]
fn run_figures_are_written_and_match_the_run_files() {
    let dir = scratch("run");
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    ceslam(&[
        "run",
        "-q",
        "--backend",
        "cpu",
        "--candidates",
        "60",
        "--ce-iterations",
        "4",
        "--out",
        r,
        "--plots",
    ]);
    let figs = run.join("figures");
    for name in RUN_FIGURES {
        check_figure(&figs.join(name));
    }
    // `ceslam plot` draws the same files elsewhere.
    let other = dir.join("again");
    ceslam(&["plot", r, "--out", other.to_str().unwrap(), "-q"]);
    for name in RUN_FIGURES {
        assert_eq!(
            std::fs::read(figs.join(format!("{name}.svg"))).unwrap(),
            std::fs::read(other.join(format!("{name}.svg"))).unwrap()
        );
    }

    let data = RunData::read(&run).unwrap();
    // Fig. 7's points are ce_history.csv's sector, iteration, min, max and null_cost.
    let h = Table::read(&run.join("ce_history.csv")).unwrap();
    let (sector, iteration, min, max, null) = (
        h.numbers("sector").unwrap(),
        h.numbers("iteration").unwrap(),
        h.numbers("min").unwrap(),
        h.numbers("max").unwrap(),
        h.numbers("null_cost").unwrap(),
    );
    let mut k = 0;
    // The worst feasible cost is the largest finite cost of ce_costs.csv for that iteration
    // (ce_history.csv's `max` when every candidate is feasible), so iteration 0 has one.
    let costs = Table::read(&run.join("ce_costs.csv")).unwrap();
    let (cs, ci, cc) = (
        costs.numbers("sector").unwrap(),
        costs.numbers("iteration").unwrap(),
        costs.numbers("cost").unwrap(),
    );
    let mut infeasible_seen = false;
    for (s, pts, n) in MinMax(&data, Sign::Minimised).points() {
        for (it, lo, hi) in pts {
            assert_eq!((f64::from(s), f64::from(it)), (sector[k], iteration[k]));
            assert_eq!(lo.to_bits(), min[k].to_bits());
            assert_eq!(n.to_bits(), null[k].to_bits());
            let finite: Vec<f64> = (0..cc.len())
                .filter(|&j| cs[j] == sector[k] && ci[j] == iteration[k] && cc[j].is_finite())
                .map(|j| cc[j])
                .collect();
            let worst = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(
                !finite.is_empty(),
                "sector {s} iteration {it} has a feasible candidate"
            );
            assert_eq!(hi.to_bits(), worst.to_bits(), "sector {s} iteration {it}");
            if max[k].is_finite() {
                assert_eq!(hi.to_bits(), max[k].to_bits());
            } else {
                infeasible_seen = true;
            }
            k += 1;
        }
    }
    assert_eq!(k, h.rows.len());
    assert_eq!(k, 6 * 4, "6 sectors × 4 iterations");
    let _ = infeasible_seen;
    // The visible-landmarks figure is trajectory.csv's `visible` column.
    let t = Table::read(&run.join("trajectory.csv")).unwrap();
    // (Its step 0 row is the initial state, before the first step: not drawn.)
    let steps = t.numbers("step").unwrap();
    let visible: Vec<f64> = t
        .numbers("visible")
        .unwrap()
        .into_iter()
        .zip(&steps)
        .filter(|(_, &s)| s != 0.0)
        .map(|(v, _)| v)
        .collect();
    assert_eq!(
        steps.iter().filter(|&&s| s == 0.0).count(),
        2,
        "a step 0 row per twin"
    );
    let [c, u] = Visible(&data).series();
    let drawn: Vec<f64> = c.iter().chain(&u).map(|p| p.1).collect();
    assert_eq!(drawn, visible);
    // The replayed landmark trace ends at summary.json's, to the bit, for both twins.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let trace = Trace::new(&data);
    for (k, twin) in ["controlled", "uncontrolled"].iter().enumerate() {
        let last = trace.series[k].last().unwrap().1;
        assert_eq!(
            last,
            summary[twin]["landmark_trace"].as_f64().unwrap(),
            "{twin}"
        );
    }
    // Subscripts are real subscripts: a separate, smaller piece of text after its base.
    let minmax = figs.join("ce_min_max.svg");
    let texts = svg_texts(&minmax);
    assert!(texts.iter().any(|t| t.ends_with("cost J")), "{texts:?}");
    let (base, sub) = (
        font_size_of(&minmax, "cost J").unwrap(),
        font_size_of(&minmax, "TUO").unwrap(),
    );
    assert!(sub < 0.8 * base, "subscript {sub} against base {base}");
    let orbit = svg_texts(&figs.join("orbit.svg"));
    assert!(orbit.iter().any(|t| t == "θ"), "ω_θ: {orbit:?}");
    assert!(orbit.iter().any(|t| t == "H"), "i_H: {orbit:?}");
    // The log axis of the landmark trace is labelled, also below 0.1.
    let yt = trace.y_ticks();
    assert!(yt.len() >= 2, "{yt:?}");
    let top = trace
        .series
        .iter()
        .flatten()
        .map(|p| p.1)
        .fold(0.0, f64::max);
    if top < 0.1 {
        assert!(yt.iter().all(|&v| v < 0.1), "{yt:?}");
    }
    let texts = svg_texts(&figs.join("landmark_trace.svg"));
    for v in &yt {
        let l = ceslam::plot::ticks::label(*v, &yt);
        assert!(texts.contains(&l), "tick label {l} missing from {texts:?}");
    }
    // Fig. 7 in the paper's sign: the TUO cost is drawn as −J.
    let paper = dir.join("paper");
    ceslam(&[
        "plot",
        r,
        "--out",
        paper.to_str().unwrap(),
        "--paper-sign",
        "-q",
    ]);
    let texts = svg_texts(&paper.join("ce_min_max.svg"));
    assert!(texts.iter().any(|t| t.starts_with("−J")), "{texts:?}");
    // Options that do not apply to a run folder are refused.
    let (ok, err) = ceslam_env(&["plot", r, "--metrics", "tuo", "-q"], &[]);
    assert!(
        !ok && err.contains("--metrics applies to a study store"),
        "{err}"
    );
    // Without the font the SVG files are written, the PNG files are not, and a warning names
    // the font and how to install it.
    let bare = dir.join("nofont");
    let (ok, err) = ceslam_env(
        &["plot", r, "--out", bare.to_str().unwrap(), "-q"],
        &[("CESLAM_FONT", "/nonexistent/DejaVuSans.ttf")],
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("warning") && err.contains("/nonexistent/DejaVuSans.ttf"),
        "{err}"
    );
    for name in RUN_FIGURES {
        let svg = std::fs::read_to_string(bare.join(format!("{name}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("<text"), "{name}");
        assert!(!bare.join(format!("{name}.png")).exists(), "{name}");
    }
}

#[test]
fn study_figures_are_written_per_swept_key() {
    let dir = scratch("study");
    let store = plotted_study(
        &dir,
        "kind = \"sector\"\nseeds = 3\nbackend = \"cpu\"\n[config]\nplanner.candidates = 40\nplanner.iterations = 3\n\
         [[sweep]]\nkey = \"planner.cost\"\nvalues = [\"tuo\", \"tcm\"]\n\
         [[sweep]]\nkey = \"planner.candidates\"\nvalues = [30, 60]\n",
    );
    check_figure(&store.join("figures/vs_planner_cost"));
    check_figure(&store.join("figures/vs_planner_candidates"));
    // Constant metrics are left out, the others drawn.
    let data = StoreData::read(&store).unwrap();
    let chosen = select_metrics(&data, None).unwrap();
    let constant: Vec<String> = metric_columns(&data)
        .into_iter()
        .filter(|m| is_constant(&data, m))
        .collect();
    assert!(
        !constant.is_empty(),
        "a metric constant across the runs, e.g. ce_iterations"
    );
    let texts = svg_texts(&store.join("figures/vs_planner_candidates.svg"));
    for m in metric_columns(&data) {
        assert_eq!(chosen.contains(&m), !constant.contains(&m), "{m}");
        // A panel's caption is the metric, with the cost function when split by it.
        let drawn = texts
            .iter()
            .any(|t| t == &m || t.starts_with(&format!("{m} (")));
        assert_eq!(drawn, chosen.contains(&m), "{m} in {texts:?}");
    }
    // TUO and TCM costs on separate axes.
    assert!(texts.iter().any(|t| t == "ce_best (TUO)"), "{texts:?}");
    assert!(texts.iter().any(|t| t == "ce_best (TCM)"), "{texts:?}");
    // --metrics chooses; an unknown name is an error listing the allowed ones.
    let chosen_dir = dir.join("chosen");
    let s = store.to_str().unwrap();
    ceslam(&[
        "plot",
        s,
        "--metrics",
        "ce_best,rollouts",
        "--out",
        chosen_dir.to_str().unwrap(),
        "-q",
    ]);
    let texts = svg_texts(&chosen_dir.join("vs_planner_candidates.svg"));
    assert!(texts.iter().any(|t| t == "rollouts"), "{texts:?}");
    assert!(!texts.iter().any(|t| t == "null_cost (TUO)"), "{texts:?}");
    let (ok, err) = ceslam_env(&["plot", s, "--metrics", "ce_best,nope"], &[]);
    assert!(!ok, "unknown metric accepted");
    assert!(
        err.contains("`nope`") && err.contains("allowed:") && err.contains("null_cost"),
        "{err}"
    );
    let (ok, err) = ceslam_env(&["plot", s, "--paper-sign"], &[]);
    assert!(
        !ok && err.contains("--paper-sign applies to a run folder"),
        "{err}"
    );
}

/// The figure of realised cost against rollouts: one point per arm at its mean rollouts and
/// mean metric (the runs.csv columns), the budgets of an arm one series, a panel per cost;
/// a store whose runs.csv lacks `rollouts` gets the other figures and a note, not this one.
#[test]
fn budget_figure_draws_the_arms_at_their_rollouts() {
    use ceslam::plot::budget::{budget_figures, BudgetFigure, BUDGET_STEM};
    use ceslam::study::StoreData;
    let dir = scratch("budget");
    let store = plotted_study(
        &dir,
        "kind = \"mission\"\nseeds = 2\nbackend = \"cpu\"\n[config]\nlandmarks.count = 8\n\
         planner.candidates = 12\nplanner.iterations = 3\n\
         [[sweep]]\nkey = \"planner.cost\"\nvalues = [\"tuo\", \"tcm\"]\n\
         [[sweep]]\nkey = \"planner.replan\"\nvalues = [\"sector\", \"box\"]\n\
         [[sweep]]\nkey = \"planner.rollout_budget\"\nvalues = [70, 200]\n",
    );
    check_figure(&store.join("figures").join(BUDGET_STEM));

    // The figure's points are runs.csv's means, arm by arm.
    let data = StoreData::read(&store).unwrap();
    let figure = BudgetFigure::new(&data).unwrap();
    let costs: Vec<&str> = figure.panels.iter().map(|p| p.0.as_str()).collect();
    assert_eq!(costs, ["tcm", "tuo"]);
    let runs = Table::read(&store.join("runs.csv")).unwrap();
    let (cost, replan, budget, rollouts) = (
        runs.texts("planner.cost").unwrap(),
        runs.texts("planner.replan").unwrap(),
        runs.texts("planner.rollout_budget").unwrap(),
        runs.numbers("rollouts").unwrap(),
    );
    for (c, metric, series) in &figure.panels {
        assert_eq!(
            *metric,
            if c == "tcm" {
                "trace_controlled"
            } else {
                "observed_controlled"
            }
        );
        let values = runs.numbers(metric).unwrap();
        assert_eq!(series.len(), 2, "one series per replan value");
        for s in series {
            let r = s.label.strip_prefix("replan = ").unwrap();
            let budgets: Vec<&str> = s.points.iter().map(|p| p.budget.as_str()).collect();
            assert_eq!(budgets, ["70", "200"]);
            for p in &s.points {
                let of = |col: &[f64]| -> Vec<f64> {
                    (0..runs.rows.len())
                        .filter(|&i| cost[i] == *c && replan[i] == r && budget[i] == p.budget)
                        .map(|i| col[i])
                        .collect()
                };
                let (x, y) = (of(&rollouts), of(&values));
                assert_eq!(x.len(), 2, "two seeds");
                assert_eq!(p.rollouts, (x[0] + x[1]) / 2.0);
                assert_eq!(p.metric.mean, (y[0] + y[1]) / 2.0);
                assert_eq!(p.metric.n, 2);
            }
        }
    }

    // Without the `rollouts` column (study.json's metrics and runs.csv's column both, and no
    // digests, as a store written before them): a mission store's metrics are fixed by its
    // kind, so the store is refused as inconsistent, naming the key and what it should hold,
    // by the figures' reader and by `ceslam plot` alike, and nothing is drawn.
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(store.join("study.json")).unwrap()).unwrap();
    let metrics = info["metrics"].as_array_mut().unwrap();
    metrics.retain(|m| m != "rollouts");
    info.as_object_mut().unwrap().remove("digests");
    std::fs::write(bare.join("study.json"), info.to_string()).unwrap();
    let col = runs.col("rollouts").unwrap();
    let digest = runs.col("digest").unwrap();
    let strip = |row: &[String]| {
        row.iter()
            .enumerate()
            .filter(|&(i, _)| i != col && i != digest)
            .map(|(_, f)| f.as_str())
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut csv = strip(&runs.header) + "\n";
    for row in &runs.rows {
        csv += &(strip(row) + "\n");
    }
    std::fs::write(bare.join("runs.csv"), csv).unwrap();
    let err = budget_figures(&bare, None).unwrap_err().to_string();
    assert!(
        err.contains("`metrics`") && err.contains("a mission store has"),
        "{err}"
    );
    let out = Command::new(BIN)
        .args(["plot", bare.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("`metrics`"), "{stderr}");
    assert!(!bare.join("figures").exists());
}

/// Runs `ceslam plot DIR` and asserts it is refused: non-zero exit, a message naming `file`
/// and containing `says`, and no figure drawn.
fn refused(dir: &Path, file: &str, says: &str) {
    let out = Command::new(BIN)
        .args(["plot", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{file}: plotted anyway");
    assert!(err.contains(file) && err.contains(says), "{file}: {err}");
    assert!(!dir.join("figures").exists(), "{file}: figures drawn");
    assert!(out.stdout.is_empty(), "{file}: files listed");
}

/// A copy of `from` as `to` (flat folders only).
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// Rewrites `path` with its first `keep` bytes.
fn cut(path: &Path, keep: usize) {
    let b = std::fs::read(path).unwrap();
    std::fs::write(path, &b[..keep]).unwrap();
}

/// `path`'s first `lines` lines, each with its line end.
fn cut_lines(path: &Path, lines: usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let keep: usize = text.split_inclusive('\n').take(lines).map(str::len).sum();
    cut(path, keep);
}

fn line_count(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count()
}

#[test]
fn truncated_run_files_are_refused_naming_the_file() {
    let dir = scratch("truncated");
    let run = dir.join("run");
    ceslam(&[
        "run",
        "-q",
        "--backend",
        "cpu",
        "--candidates",
        "30",
        "--ce-iterations",
        "3",
        "--out",
        run.to_str().unwrap(),
    ]);
    let fresh = |name: &str| {
        let d = dir.join(name);
        copy_dir(&run, &d);
        d
    };
    // sectors.csv without its last sector (a cut at a line end).
    let d = fresh("sectors");
    let f = d.join("sectors.csv");
    cut_lines(&f, line_count(&f) - 1);
    refused(&d, "sectors.csv", "summary.json (sectors_planned) says 6");
    // ce_costs.csv cut mid-line, and cut at a line end.
    let d = fresh("costs-mid");
    let f = d.join("ce_costs.csv");
    cut(&f, std::fs::metadata(&f).unwrap().len() as usize - 5);
    refused(&d, "ce_costs.csv", "ends mid-line");
    let d = fresh("costs-lines");
    let f = d.join("ce_costs.csv");
    cut_lines(&f, line_count(&f) - 40);
    refused(&d, "ce_costs.csv", "ce_history.csv's `candidates` says");
    // summary.json cut mid-way (and then at a line end, no longer whole JSON).
    let d = fresh("summary");
    let f = d.join("summary.json");
    cut(&f, std::fs::metadata(&f).unwrap().len() as usize / 2);
    refused(&d, "summary.json", "ends mid-line");
    let d = fresh("summary-lines");
    let f = d.join("summary.json");
    cut_lines(&f, line_count(&f) / 2);
    refused(&d, "summary.json", "not a whole JSON object");
    // config.toml cut at a line end before its [mission] section: it still parses, with the
    // lost keys at their defaults, so the missing keys are what gives it away.
    let d = fresh("config");
    let f = d.join("config.toml");
    let text = std::fs::read_to_string(&f).unwrap();
    cut(&f, text.find("[mission]").unwrap());
    refused(&d, "config.toml", "mission.optimisation_orbits");
    // A config.toml of another run (another seed) disagrees with the summary.
    let d = fresh("config-seed");
    let f = d.join("config.toml");
    let text = std::fs::read_to_string(&f).unwrap();
    std::fs::write(&f, text.replacen("seed = 1\n", "seed = 2\n", 1)).unwrap();
    refused(&d, "config.toml", "summary.json says 1");
    // measurements.csv short of its last rows disagrees with trajectory.csv's `visible`.
    let d = fresh("measurements");
    let f = d.join("measurements.csv");
    cut_lines(&f, line_count(&f) - 3);
    refused(&d, "measurements.csv", "trajectory.csv's `visible`");
    // The untouched folder still plots.
    ceslam(&["plot", run.to_str().unwrap(), "-q"]);
}

#[test]
fn a_store_short_of_runs_or_comparisons_is_refused() {
    let dir = scratch("short-store");
    let published = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/studies/robust-tcm-arms");
    let d = dir.join("runs");
    copy_dir(&published, &d);
    let f = d.join("runs.csv");
    cut_lines(&f, line_count(&f) - 2);
    refused(
        &d,
        "runs.csv",
        "study.json lists 420 (7 grid points × 60 seeds)",
    );
    let d = dir.join("torn");
    copy_dir(&published, &d);
    let f = d.join("runs.csv");
    cut(&f, std::fs::metadata(&f).unwrap().len() as usize - 10);
    refused(&d, "runs.csv", "ends mid-line");
    let d = dir.join("compare");
    copy_dir(&published, &d);
    let f = d.join("compare.csv");
    cut_lines(&f, line_count(&f) - 1);
    refused(&d, "compare.csv", "compare.json holds 24");
}

//! `ceslam.run` (a mission and its uncontrolled twin, the run folder's tables in memory and,
//! with `out`, the run folder itself) and `ceslam.minimise` (the CE planner on one sector).

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use ceslam::eval::cpu::Precision;
use ceslam::mission::{run_mission, MissionObserver, SectorRecord};
use ceslam::planning::ce::{CeIteration, CeObserver};
use ceslam::planning::sector::plan_sector;

use crate::config::Config;
use crate::evaluate::{Evaluator, SectorProblem};
use crate::tables::csv_columns;
use crate::worker::interruptible;

/// Progress events sent to an optional Python callback `callback(event, info)` from the worker
/// thread. A callback that raises stops the work at its next safe point, and its exception is
/// raised in place of the result.
pub(crate) struct Progress {
    callback: Option<Py<PyAny>>,
    error: Mutex<Option<PyErr>>,
}

impl Progress {
    pub(crate) fn new(callback: Option<Py<PyAny>>) -> Self {
        Progress {
            callback,
            error: Mutex::new(None),
        }
    }

    /// Calls the callback with `event` and the `(key, value)` pairs of `info` as a dict.
    pub(crate) fn send<F>(&self, event: &str, info: F)
    where
        F: for<'py> FnOnce(&Bound<'py, PyDict>) -> PyResult<()>,
    {
        let Some(cb) = &self.callback else { return };
        let mut error = self.error.lock().unwrap_or_else(|e| e.into_inner());
        if error.is_some() {
            return;
        }
        let outcome = Python::attach(|py| {
            let d = PyDict::new(py);
            info(&d)?;
            cb.call1(py, (event, d)).map(|_| ())
        });
        if let Err(e) = outcome {
            *error = Some(e);
            ceslam::interrupt::request(ceslam::interrupt::SIGINT);
        }
    }

    /// The callback's exception, if it raised one (the stop it asked for is cleared).
    pub(crate) fn take_error(&self) -> Option<PyErr> {
        let e = self.error.lock().unwrap_or_else(|e| e.into_inner()).take();
        if e.is_some() {
            ceslam::interrupt::clear();
        }
        e
    }

    fn iteration(&self, r: &CeIteration) {
        self.send("ce_iteration", |d| {
            d.set_item("iteration", r.iteration)?;
            d.set_item("best_cost", r.best_cost)?;
            d.set_item("feasible", r.feasible)?;
            d.set_item("threshold", r.threshold)
        });
    }
}

/// The mission's progress as events: `sector_started` (index, total), `ce_iteration`
/// (iteration, best_cost, feasible, threshold) and `sector_done` (sector, applied, ce_best,
/// null_cost).
struct MissionProgress<'a>(&'a Progress);

impl MissionObserver for MissionProgress<'_> {
    fn sector_started(&mut self, index: usize, total: usize) {
        self.0.send("sector_started", |d| {
            d.set_item("index", index)?;
            d.set_item("total", total)
        });
    }
    fn ce_iteration(&mut self, record: &CeIteration) {
        self.0.iteration(record);
    }
    fn sector_done(&mut self, r: &SectorRecord) {
        self.0.send("sector_done", |d| {
            d.set_item("sector", r.sector)?;
            d.set_item("applied", r.applied)?;
            d.set_item("ce_best", r.ce_best)?;
            d.set_item("null_cost", r.null_cost)
        });
    }
}

impl CeObserver for &Progress {
    fn observe_iter(&mut self, record: &CeIteration) {
        self.iteration(record);
    }
}

/// What a mission leaves: the run folder's files in memory, and the folder if one was written.
struct Finished {
    files: Vec<(&'static str, String)>,
    folder: Option<PathBuf>,
    evaluator: String,
    fallback: Option<String>,
}

/// Runs a mission as `ceslam run` does and returns a dict: `files` (name → text of every file
/// of the run folder), `tables` (the CSV files as dicts of columns), `folder` (the run folder
/// written under `out`, or None), `evaluator` and `note` (why `auto` used the CPU, or None).
#[pyfunction]
#[pyo3(signature = (config, backend = "auto", threads = 0, precision = "f64", out = None, progress = None))]
pub(crate) fn run_native<'py>(
    py: Python<'py>,
    config: &Config,
    backend: &str,
    threads: usize,
    precision: &str,
    out: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config = config.inner.clone();
    let evaluator = Evaluator::build_boxed(py, backend, precision, threads)?;
    let progress = Progress::new(progress);
    let progress_ref = &progress;
    let result = interruptible(py, move || {
        let (mut evaluator, fallback) = evaluator;
        // Claimed before the work, as the CLI does: a target that cannot be written fails now.
        let folder = match &out {
            Some(dir) => Some(ceslam::output::claim_folder(
                Some(dir),
                &ceslam::output::default_run_name(&config),
            )?),
            None => None,
        };
        let start = Instant::now();
        let report = run_mission(
            &config,
            evaluator.as_mut(),
            &mut MissionProgress(progress_ref),
        )?;
        let wall_s = start.elapsed().as_secs_f64();
        let timing = ceslam::output::Timing::of(&report, wall_s);
        // A stop asked for while the mission ran: the folder is not written (its claim is
        // released and `<out>.partial` removed when `folder` drops).
        ceslam::interrupt::check()?;
        let files = ceslam::output::run_files(&report, &timing);
        let folder = match folder {
            Some(f) => Some(ceslam::output::write_run(f, &report, &timing)?),
            None => None,
        };
        Ok(Finished {
            files,
            folder,
            evaluator: report.evaluator.clone(),
            fallback,
        })
    });
    if let Some(e) = progress.take_error() {
        return Err(e);
    }
    let done = result?;
    let d = PyDict::new(py);
    let files = PyDict::new(py);
    let tables = PyDict::new(py);
    for (name, text) in &done.files {
        files.set_item(name, text)?;
        if let Some(stem) = name.strip_suffix(".csv") {
            tables.set_item(stem, csv_columns(py, text, name)?)?;
        }
    }
    d.set_item("files", files)?;
    d.set_item("tables", tables)?;
    d.set_item("folder", done.folder.map(|p| p.display().to_string()))?;
    d.set_item("evaluator", done.evaluator)?;
    d.set_item("note", done.fallback)?;
    Ok(d)
}

/// The CE planner on one sector as a mission plans it (`planner.*` keys of the problem's
/// configuration, the null profile as the fallback), on `evaluator` (default: the CPU
/// evaluator, f64, one thread per core). Returns a dict: `plan` (the profile to execute),
/// `used_ce`, `best` and `best_cost` (the CE best, None and inf if nothing was feasible),
/// `null_cost`, `predicted`, `converged`, `rollouts`, `fresh` (sampled mode: the CE best's and
/// the null profile's costs on fresh paths) and `history`: arrays `iteration`, `best_cost`,
/// `threshold`, `feasible`, `elites` (one entry per iteration), `mu`, `sigma` (iterations ×
/// boxes) and `sorted_costs` (iterations × candidates, ascending).
#[pyfunction]
#[pyo3(signature = (problem, evaluator = None, progress = None))]
pub(crate) fn minimise_native<'py>(
    py: Python<'py>,
    problem: &SectorProblem,
    evaluator: Option<&Evaluator>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let own;
    let evaluator = match evaluator {
        Some(e) => e,
        None => {
            own = Evaluator::build(py, "cpu", Precision::F64.name(), 0)?;
            &own
        }
    };
    let progress = Progress::new(progress);
    let progress_ref = &progress;
    let result = interruptible(py, move || {
        evaluator.with(|e| {
            let mut observer = progress_ref;
            plan_sector(&problem.config, &problem.problem, e, &mut observer)
        })
    });
    if let Some(e) = progress.take_error() {
        return Err(e);
    }
    let plan = result?;
    let m = problem.problem.boxes;
    let h = &plan.ce.history;
    let d = PyDict::new(py);
    d.set_item("plan", plan.applied.clone().into_pyarray(py))?;
    d.set_item("used_ce", plan.used_ce)?;
    d.set_item("best", plan.ce.best.clone().map(|b| b.into_pyarray(py)))?;
    d.set_item("best_cost", plan.ce.best_cost)?;
    d.set_item("null_cost", plan.null_cost)?;
    d.set_item("predicted", plan.predicted)?;
    d.set_item("converged", plan.ce.converged)?;
    d.set_item("rollouts", plan.rollouts)?;
    match plan.fresh {
        Some(f) => d.set_item("fresh", PyTuple::new(py, [f.best, f.null])?)?,
        None => d.set_item("fresh", py.None())?,
    }
    let history = PyDict::new(py);
    let col = |f: &dyn Fn(&CeIteration) -> f64| h.iter().map(f).collect::<Vec<f64>>();
    let count = |f: &dyn Fn(&CeIteration) -> i64| h.iter().map(f).collect::<Vec<i64>>();
    history.set_item(
        "iteration",
        count(&|r| i64::from(r.iteration)).into_pyarray(py),
    )?;
    history.set_item("best_cost", col(&|r| r.best_cost).into_pyarray(py))?;
    history.set_item("threshold", col(&|r| r.threshold).into_pyarray(py))?;
    history.set_item("feasible", count(&|r| r.feasible as i64).into_pyarray(py))?;
    history.set_item("elites", count(&|r| r.elites as i64).into_pyarray(py))?;
    let rows = |f: &dyn Fn(&CeIteration) -> &Vec<f64>, width: usize| -> PyResult<_> {
        let flat: Vec<f64> = h.iter().flat_map(|r| f(r).iter().copied()).collect();
        flat.into_pyarray(py).reshape([h.len(), width])
    };
    history.set_item("mu", rows(&|r| &r.mu, m)?)?;
    history.set_item("sigma", rows(&|r| &r.sigma, m)?)?;
    let n = h.first().map_or(0, |r| r.sorted_costs.len());
    history.set_item("sorted_costs", rows(&|r| &r.sorted_costs, n)?)?;
    d.set_item("history", history)?;
    Ok(d)
}

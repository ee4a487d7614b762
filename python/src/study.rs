//! `ceslam.study` (run a study spec into a store, or resume one) and `ceslam.read_store` (a
//! store's tables as dicts of columns).

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use ceslam::study::runs::RunResult;
use ceslam::study::store::Detail;
use ceslam::study::{run_study, StoreData, StudyObserver, StudyOptions, StudySpec};

use crate::errors::{invalid, to_py};
use crate::mission::Progress;
use crate::tables::{csv_columns, row_columns};
use crate::worker::interruptible;

/// The study's progress as events: `started` (pending, done, part), `run_done` (ran: runs
/// finished by this call so far) and `note` (message).
struct StudyProgress<'a> {
    progress: &'a Progress,
    ran: usize,
}

impl StudyObserver for StudyProgress<'_> {
    fn started(&mut self, pending: usize, done: usize, part: usize) {
        self.progress.send("started", |d| {
            d.set_item("pending", pending)?;
            d.set_item("done", done)?;
            d.set_item("part", part)
        });
    }
    fn run_done(&mut self, _result: &RunResult) {
        self.ran += 1;
        let ran = self.ran;
        self.progress.send("run_done", |d| d.set_item("ran", ran));
    }
    fn note(&mut self, message: &str) {
        self.progress
            .send("note", |d| d.set_item("message", message));
    }
}

/// Runs the study `spec` into the store `out` as `ceslam study SPEC --out OUT` does (`resume`:
/// continue a store there; `jobs` runs at a time and `threads` per run, 0: the CLI's
/// defaults; `sets`: `key=value` overrides of the spec's base configuration, as `--set`).
/// Returns a dict `ran`, `done`, `part`, `complete`. An interrupted study keeps the runs it
/// finished, and resumes with `resume=True`.
#[pyfunction]
#[pyo3(signature = (spec, out, resume = false, jobs = 0, threads = 0, sets = Vec::new(), progress = None))]
#[expect(
    clippy::too_many_arguments,
    reason = "the keyword arguments of ceslam.study"
)]
pub(crate) fn study_native<'py>(
    py: Python<'py>,
    spec: PathBuf,
    out: PathBuf,
    resume: bool,
    jobs: usize,
    threads: usize,
    sets: Vec<String>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    if (jobs.max(1) as u64) * (threads.max(1) as u64) > 1024 {
        return Err(invalid(
            "jobs × threads",
            jobs * threads,
            "at most 1024 threads in all",
        ));
    }
    let progress = Progress::new(progress);
    let progress_ref = &progress;
    let result = interruptible(py, move || {
        let spec = StudySpec::from_file_with_sets(&spec, &sets)?;
        let options = StudyOptions {
            shard: None,
            resume,
            jobs,
            threads,
        };
        let mut observer = StudyProgress {
            progress: progress_ref,
            ran: 0,
        };
        run_study(&spec, &out, &options, &mut observer)
    });
    if let Some(e) = progress.take_error() {
        return Err(e);
    }
    let outcome = result?;
    let d = PyDict::new(py);
    d.set_item("ran", outcome.ran)?;
    d.set_item("done", outcome.done)?;
    d.set_item("part", outcome.part)?;
    d.set_item("complete", outcome.complete)?;
    Ok(d)
}

/// A store's contents, read without changing it (a torn last line is left out): a dict of
/// `study` (the text of `study.json`), `tables` (`runs`, and where the store has them
/// `history`, `costs`, `distribution`, `aggregate` and `compare`, the last written by
/// `ceslam study compare`, each a dict of columns).
#[pyfunction]
pub(crate) fn read_store_native<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<Bound<'py, PyDict>> {
    let (data, study, aggregate, compare) = py
        .detach(|| -> ceslam::Result<_> {
            let data = StoreData::read(&path)?;
            let read = |name: &str| {
                let file = path.join(name);
                std::fs::read_to_string(&file)
                    .map_err(|e| ceslam::Error::io(format!("read {}", file.display()), e))
            };
            let study = read("study.json")?;
            let optional = |name: &str| match path.join(name).exists() {
                true => read(name).map(Some),
                false => Ok(None),
            };
            let aggregate = optional("aggregate.csv")?;
            let compare = optional("compare.csv")?;
            Ok((data, study, aggregate, compare))
        })
        .map_err(to_py)?;
    let tables = PyDict::new(py);
    tables.set_item(
        "runs",
        row_columns(py, &data.info.runs_header(), &data.runs)?,
    )?;
    for &detail in Detail::of(&data.info) {
        let name = detail.file().trim_end_matches(".csv");
        tables.set_item(name, row_columns(py, &detail.header(), data.rows(detail))?)?;
    }
    if let Some(text) = aggregate {
        tables.set_item("aggregate", csv_columns(py, &text, "aggregate.csv")?)?;
    }
    if let Some(text) = compare {
        tables.set_item("compare", csv_columns(py, &text, "compare.csv")?)?;
    }
    let d = PyDict::new(py);
    d.set_item("study", study)?;
    d.set_item("tables", tables)?;
    Ok(d)
}

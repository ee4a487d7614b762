//! `ceslam.SectorProblem` (one sector after the recognition orbits, as `ceslam bench` builds
//! it) and `ceslam.Evaluator` (the CPU or GPU batch evaluator), whose `evaluate` reads an
//! `(n, boxes)` float64 array in place and returns the costs as an array.

use std::sync::Mutex;
use std::time::Instant;

use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use ceslam::bench::Workload;
use ceslam::eval::backend::{make_evaluator, Backend};
use ceslam::eval::cpu::Precision;
use ceslam::eval::{Paths, Request, MAX_COMMON_WORD};
use ceslam::mission::SectorStart;
use ceslam::planning::ce::cold_moments;
use ceslam::planning::sector::settings;
use ceslam::rng::MAX_FIELD;

use crate::config::Config;
use crate::errors::{invalid, to_py};

/// One sector's planning problem: the mission flown uncontrolled up to sector `sector` (one of
/// the first optimisation orbit's), and the sector's rollout tables from the filter's belief
/// there.
#[pyclass(module = "ceslam._ceslam", frozen)]
pub(crate) struct SectorProblem {
    pub(crate) config: ceslam::Config,
    pub(crate) problem: ceslam::eval::SectorProblem,
}

#[pymethods]
impl SectorProblem {
    /// Mission sector `sector` under `config` (default: `Config()`), with `seed` in place of the
    /// configuration's if given. Sectors are numbered from the mission's start, the recognition
    /// sectors counted, as in `sectors.csv`; `sector` must be one of the first optimisation
    /// orbit's (6 to 11 by default), and defaults to the first planned one.
    #[new]
    #[pyo3(signature = (config = None, seed = None, sector = None))]
    fn new(
        py: Python<'_>,
        config: Option<&Config>,
        seed: Option<u64>,
        sector: Option<u32>,
    ) -> PyResult<Self> {
        let mut config = config.map_or_else(ceslam::Config::default, |c| c.inner.clone());
        if let Some(seed) = seed {
            config = config.with_sets(&[format!("seed={seed}")]).map_err(to_py)?;
        }
        let sector = sector.unwrap_or_else(|| SectorStart::first_planned(&config));
        let problem = py
            .detach(|| SectorStart::new(&config, sector)?.problem(&config))
            .map_err(to_py)?;
        Ok(SectorProblem { config, problem })
    }

    /// Boxes per sector: the length of one profile.
    #[getter]
    fn boxes(&self) -> usize {
        self.problem.boxes
    }

    /// The cost function, `"tuo"` or `"tcm"`.
    #[getter]
    fn cost(&self) -> &'static str {
        self.problem.cost.name()
    }

    /// The rollout mode, `"expected"` or `"sampled"`.
    #[getter]
    fn rollout(&self) -> &'static str {
        self.problem.mode.name()
    }

    /// Monte Carlo samples per candidate (sampled mode).
    #[getter]
    fn samples(&self) -> u32 {
        self.problem.samples
    }

    /// The run seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.problem.seed
    }

    /// The global sector index (recognition sectors included).
    #[getter]
    fn sector(&self) -> u32 {
        self.problem.sector
    }

    /// Landmarks mapped in the belief at the sector's start.
    #[getter]
    fn landmarks(&self) -> usize {
        self.problem.f64.landmarks
    }

    /// The bound of every box's acceleration, `sensor.a_max` (profiles lie in `[-a_max, a_max]`).
    #[getter]
    fn a_max(&self) -> f64 {
        self.config.sensor.a_max
    }

    /// The configuration the problem was built from.
    #[getter]
    fn config(&self) -> Config {
        Config {
            inner: self.config.clone(),
        }
    }

    /// The CE planner's draws of iteration `iteration` (`planner.candidates` rows, or
    /// `candidates`): uniform within the bounds at iteration 0 (`mu` and `sigma` unused),
    /// `N(mu, diag(sigma²))` clamped to the bounds later, keyed as the planner keys them.
    #[pyo3(signature = (iteration = 0, mu = None, sigma = None, candidates = None))]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        iteration: u32,
        mu: Option<Vec<f64>>,
        sigma: Option<Vec<f64>>,
        candidates: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.problem.boxes;
        let mut ce = settings(&self.config, self.problem.sector);
        if let Some(n) = candidates {
            ce.candidates = n;
        }
        ce.validate().map_err(to_py)?;
        if iteration > MAX_FIELD {
            return Err(invalid(
                "iteration",
                iteration,
                &format!("0 to {MAX_FIELD}"),
            ));
        }
        let (cold_mu, cold_sigma) = cold_moments(&ce.lower, &ce.upper);
        let mu = mu.unwrap_or(cold_mu);
        let sigma = sigma.unwrap_or(cold_sigma);
        for (name, v) in [("mu", &mu), ("sigma", &sigma)] {
            if v.len() != m {
                return Err(invalid(
                    name,
                    format!("{} entries", v.len()),
                    &format!("{m} entries (one per box)"),
                ));
            }
        }
        let mut out = vec![0.0; ce.candidates * m];
        ce.sample(iteration, &mu, &sigma, &mut out);
        out.into_pyarray(py).reshape([ce.candidates, m])
    }

    /// The candidate batch of `ceslam bench` for this problem's configuration: a TUO plan of
    /// the first optimisation sector, perturbed (σ = 0.01) into `batch` profiles that keep the
    /// target in view. Returns an `(batch, boxes)` array.
    #[pyo3(signature = (batch = 1024))]
    fn bench_batch<'py>(
        &self,
        py: Python<'py>,
        batch: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = &self.config;
        if batch == 0 {
            return Err(invalid("batch", batch, "at least 1"));
        }
        let w = py
            .detach(|| {
                Workload::with_config(
                    c,
                    c.planner.cost,
                    c.planner.rollout,
                    c.landmarks.count,
                    c.planner.samples,
                    batch,
                )
            })
            .map_err(to_py)?;
        let m = w.problem.boxes;
        w.candidates.into_pyarray(py).reshape([batch, m])
    }

    fn __repr__(&self) -> String {
        let p = &self.problem;
        format!(
            "SectorProblem(cost={}, rollout={}, seed={}, sector={}, boxes={}, landmarks={})",
            p.cost, p.mode, p.seed, p.sector, p.boxes, p.f64.landmarks
        )
    }
}

/// `profiles` as a borrowed float64 `(n, boxes)` array, in place: C-contiguous arrays (also
/// read-only ones) are read without a copy; any other dtype, dimension or layout is refused
/// with the conversion to make.
fn profiles_of<'py>(
    profiles: &Bound<'py, PyAny>,
    boxes: usize,
) -> PyResult<numpy::PyReadonlyArray2<'py, f64>> {
    let fix = "np.ascontiguousarray(profiles, dtype=np.float64)";
    let Ok(untyped) = profiles.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "profiles: a NumPy array of shape (n, {boxes}) and dtype float64; got {} (convert with {fix})",
            profiles.get_type().name()?
        )));
    };
    let Ok(array) = profiles.cast::<PyArray2<f64>>() else {
        return Err(PyTypeError::new_err(format!(
            "profiles: dtype float64 and 2 dimensions (n, {boxes}); got dtype {} with {} dimension(s) (convert with {fix})",
            untyped.dtype(),
            untyped.ndim()
        )));
    };
    let shape = untyped.shape();
    if shape[1] != boxes {
        return Err(PyValueError::new_err(format!(
            "profiles: shape (n, {boxes}), one row of {boxes} box accelerations per candidate; got {shape:?}"
        )));
    }
    if !untyped.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "profiles: a C-contiguous array (read in place, without a copy); this one is a strided view (copy it with {fix})"
        )));
    }
    Ok(array.readonly())
}

/// The paths of a request: each candidate its own (`None`) or all the same word (`common`).
fn paths_of(common: Option<u32>) -> PyResult<Paths> {
    match common {
        None => Ok(Paths::Own),
        Some(w) if w <= MAX_COMMON_WORD => Ok(Paths::Common(w)),
        Some(w) => Err(invalid(
            "common",
            w,
            &format!("0 to {MAX_COMMON_WORD}, or None"),
        )),
    }
}

/// A batch evaluator: `"cpu"` (precision `"f64"` or `"f32"`, `threads` workers, 0: one per
/// core) or `"gpu"` (the GPU path on any adapter, software ones included; f32), or `"auto"`
/// (a hardware GPU if there is one, else the CPU path).
#[pyclass(module = "ceslam._ceslam", frozen)]
pub(crate) struct Evaluator {
    inner: Mutex<Box<dyn ceslam::eval::Evaluator + Send>>,
    description: String,
}

impl Evaluator {
    /// Builds the evaluator (the GIL released: opening a GPU takes a moment).
    pub(crate) fn build(
        py: Python<'_>,
        kind: &str,
        precision: &str,
        threads: usize,
    ) -> PyResult<Self> {
        let (evaluator, _fallback) = Evaluator::build_boxed(py, kind, precision, threads)?;
        let description = evaluator.describe();
        Ok(Evaluator {
            inner: Mutex::new(evaluator),
            description,
        })
    }

    /// The library's evaluator for `kind`, `precision` and `threads`, and why `auto` chose the
    /// CPU path (None otherwise).
    pub(crate) fn build_boxed(
        py: Python<'_>,
        kind: &str,
        precision: &str,
        threads: usize,
    ) -> PyResult<(Box<dyn ceslam::eval::Evaluator + Send>, Option<String>)> {
        let backend: Backend = kind
            .parse()
            .map_err(|e: String| invalid("kind", kind, &e))?;
        let precision: Precision = precision
            .parse()
            .map_err(|e: String| invalid("precision", precision, &e))?;
        if threads > 1024 {
            return Err(invalid("threads", threads, "0 (one per core) to 1024"));
        }
        py.detach(|| make_evaluator(backend, precision, threads))
            .map_err(to_py)
    }

    /// Runs `f` on the evaluator (the lock is never poisoned: the library does not panic
    /// while holding it, and a poisoned one is still usable for the next batch).
    pub(crate) fn with<T>(&self, f: impl FnOnce(&mut dyn ceslam::eval::Evaluator) -> T) -> T {
        let mut guard = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        f(guard.as_mut())
    }
}

#[pymethods]
impl Evaluator {
    #[new]
    #[pyo3(signature = (kind = "cpu", precision = "f64", threads = 0))]
    fn new(py: Python<'_>, kind: &str, precision: &str, threads: usize) -> PyResult<Self> {
        Evaluator::build(py, kind, precision, threads)
    }

    /// The backend, device and precision in one line.
    #[getter]
    fn description(&self) -> String {
        self.description.clone()
    }

    /// The costs of `profiles`, a C-contiguous float64 array of shape `(n, problem.boxes)` read
    /// in place, as a float64 array of `n` costs (`inf` for a profile that leaves θ's bound).
    /// `iteration` keys the random numbers (sampled mode) as the CE iteration does; `common`:
    /// every candidate draws the same paths under this word (the planner's common random
    /// numbers use 0), `None`: candidate `c` draws its own under word `c`.
    #[pyo3(signature = (problem, profiles, iteration = 0, common = None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        problem: &SectorProblem,
        profiles: &Bound<'py, PyAny>,
        iteration: u32,
        common: Option<u32>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let problem = &problem.problem;
        let profiles = profiles_of(profiles, problem.boxes)?;
        let candidates = profiles.as_slice()?;
        if iteration > MAX_FIELD {
            return Err(invalid(
                "iteration",
                iteration,
                &format!("0 to {MAX_FIELD}"),
            ));
        }
        let paths = paths_of(common)?;
        let mut costs = vec![0.0; candidates.len() / problem.boxes];
        if !costs.is_empty() {
            py.detach(|| {
                self.with(|e| {
                    e.evaluate_many(&mut [Request {
                        problem,
                        iteration,
                        paths,
                        candidates,
                        costs: &mut costs,
                    }])
                })
            })
            .map_err(to_py)?;
        }
        Ok(costs.into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Evaluator({})", self.description)
    }
}

/// The seconds of each of `repeats` calls of the Rust evaluator on `profiles` (the same call
/// `evaluate` makes, timed inside Rust with no Python in the loop): the reference of the
/// binding's overhead measurement.
#[pyfunction]
#[pyo3(signature = (evaluator, problem, profiles, repeats = 10, iteration = 0, common = None))]
pub(crate) fn rust_evaluate_seconds(
    py: Python<'_>,
    evaluator: &Evaluator,
    problem: &SectorProblem,
    profiles: &Bound<'_, PyAny>,
    repeats: usize,
    iteration: u32,
    common: Option<u32>,
) -> PyResult<Vec<f64>> {
    let problem = &problem.problem;
    let profiles = profiles_of(profiles, problem.boxes)?;
    let candidates = profiles.as_slice()?;
    let paths = paths_of(common)?;
    let mut costs = vec![0.0; candidates.len() / problem.boxes];
    py.detach(|| {
        evaluator.with(|e| {
            (0..repeats)
                .map(|_| {
                    let start = Instant::now();
                    e.evaluate_many(&mut [Request {
                        problem,
                        iteration,
                        paths,
                        candidates,
                        costs: &mut costs,
                    }])?;
                    Ok(start.elapsed().as_secs_f64())
                })
                .collect::<ceslam::Result<Vec<f64>>>()
        })
    })
    .map_err(to_py)
}

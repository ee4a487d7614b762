//! `ceslam.Config`: the library's configuration, read from TOML files and set by dotted keys
//! with the checks and messages of `ceslam run --set`.

use std::path::PathBuf;

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::errors::to_py;

/// A validated ceslam configuration (the paper's scenario by default).
#[pyclass(module = "ceslam._ceslam", eq)]
#[derive(Clone, PartialEq)]
pub(crate) struct Config {
    pub(crate) inner: ceslam::Config,
}

/// The `--set` text of a Python value: `true`/`false`, an integer, a float as Python's `repr`
/// writes it (round-trips exactly), a string as given, a list or tuple as a TOML array.
fn value_text(value: &Bound<'_, PyAny>) -> PyResult<String> {
    if value.is_instance_of::<PyBool>() {
        return Ok(if value.extract::<bool>()? {
            "true"
        } else {
            "false"
        }
        .to_string());
    }
    if value.is_instance_of::<PyInt>() || value.is_instance_of::<PyFloat>() {
        return Ok(value.repr()?.to_string());
    }
    if value.is_instance_of::<PyString>() {
        return value.extract::<String>();
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<String>> = value.try_iter()?.map(|v| value_text(&v?)).collect();
        return Ok(format!("[{}]", items?.join(", ")));
    }
    Err(PyTypeError::new_err(format!(
        "a configuration value is a bool, int, float, str or a list of numbers; got {}",
        value.get_type().name()?
    )))
}

/// A TOML value as a Python object (tables as dicts, arrays as lists).
pub(crate) fn toml_to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    use toml::Value as V;
    Ok(match v {
        V::String(s) => s.into_pyobject(py)?.into_any(),
        V::Integer(i) => i.into_pyobject(py)?.into_any(),
        V::Float(x) => x.into_pyobject(py)?.into_any(),
        V::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any(),
        V::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        V::Array(a) => {
            let items: PyResult<Vec<Bound<'py, PyAny>>> =
                a.iter().map(|x| toml_to_py(py, x)).collect();
            PyList::new(py, items?)?.into_any()
        }
        V::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, toml_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

#[pymethods]
impl Config {
    /// The default configuration (the paper's scenario).
    #[new]
    fn new() -> Self {
        Config {
            inner: ceslam::Config::default(),
        }
    }

    /// Reads and validates a TOML configuration file (as `ceslam run -c FILE`).
    #[staticmethod]
    fn from_toml(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py
            .detach(|| ceslam::Config::from_file(&path))
            .map_err(to_py)?;
        Ok(Config { inner })
    }

    /// Parses and validates TOML text; `name` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, name = "<string>"))]
    fn from_toml_str(text: &str, name: &str) -> PyResult<Self> {
        let inner = ceslam::Config::from_toml(text, std::path::Path::new(name)).map_err(to_py)?;
        Ok(Config { inner })
    }

    /// Sets one dotted key (`"planner.candidates"`, or an array element `"key[i]"`) with the
    /// checks of `ceslam run --set key=value`; a refused value raises `ConfigError` and leaves
    /// the configuration as it was. Returns the configuration, so that calls chain.
    fn set<'py>(
        mut slf: PyRefMut<'py, Self>,
        key: &str,
        value: &Bound<'py, PyAny>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        let text = value_text(value)?;
        let next = slf
            .inner
            .with_sets(&[format!("{key}={text}")])
            .map_err(to_py)?;
        slf.inner = next;
        Ok(slf)
    }

    /// The value of one dotted key.
    fn get<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let v = self.inner.to_value();
        match ceslam::config::keys::get_path(&v, key) {
            Some(x) => toml_to_py(py, x),
            None => Err(crate::errors::invalid(
                key,
                "?",
                &format!(
                    "a configuration key (`{key}` is not one){}",
                    ceslam::config::keys::unknown_key_hint(key, &v, &[])
                ),
            )),
        }
    }

    /// The configuration as TOML, as a run folder's `config.toml` holds it.
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// Every key as nested dicts (sections as dicts).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        toml_to_py(py, &self.inner.to_value())
    }

    /// A copy.
    fn copy(&self) -> Self {
        self.clone()
    }

    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "Config(seed={}, cost={}, rollout={}, candidates={}, landmarks={})",
            c.seed, c.planner.cost, c.planner.rollout, c.planner.candidates, c.landmarks.count
        )
    }
}

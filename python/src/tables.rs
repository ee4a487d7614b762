//! CSV text (a run folder's or a store's table) as columns: `dict[str, np.ndarray]`, float64
//! where every field is a number (`inf` and `NaN` included), bool where every field is
//! `true`/`false`, else a list of str (turned into an array by the Python side).

use numpy::IntoPyArray;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// One column of a table.
enum Column {
    Numbers(Vec<f64>),
    Flags(Vec<bool>),
    Text(Vec<String>),
}

fn column(fields: Vec<String>) -> Column {
    if let Ok(v) = fields.iter().map(|s| s.parse::<f64>()).collect() {
        return Column::Numbers(v);
    }
    let flag = |s: &String| match s.as_str() {
        "true" => Some(true),
        "false" => Some(false),
        _ => None,
    };
    if let Some(v) = fields.iter().map(flag).collect() {
        return Column::Flags(v);
    }
    Column::Text(fields)
}

/// The columns of CSV `text` (its first line names them) as an insertion-ordered dict; `name`
/// names the table in errors.
pub(crate) fn csv_columns<'py>(
    py: Python<'py>,
    text: &str,
    name: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let bad = |e: csv::Error| PyValueError::new_err(format!("{name}: {e}"));
    let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .map_err(bad)?
        .iter()
        .map(String::from)
        .collect();
    let mut rows = Vec::new();
    for record in reader.records() {
        rows.push(record.map_err(bad)?.iter().map(String::from).collect());
    }
    row_columns(py, &header, &rows)
}

/// Rows of fields under `header` as an insertion-ordered dict of columns.
pub(crate) fn row_columns<'py>(
    py: Python<'py>,
    header: &[String],
    rows: &[Vec<String>],
) -> PyResult<Bound<'py, PyDict>> {
    let mut fields: Vec<Vec<String>> = vec![Vec::with_capacity(rows.len()); header.len()];
    for row in rows {
        for (col, field) in fields.iter_mut().zip(row) {
            col.push(field.clone());
        }
    }
    let out = PyDict::new(py);
    for (key, col) in header.iter().zip(fields) {
        match column(col) {
            Column::Numbers(v) => out.set_item(key, v.into_pyarray(py))?,
            Column::Flags(v) => out.set_item(key, v.into_pyarray(py))?,
            Column::Text(v) => out.set_item(key, v)?,
        }
    }
    Ok(out)
}

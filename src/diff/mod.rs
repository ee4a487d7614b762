//! `ceslam diff`: two run folders compared file by file and column by column, the check that a
//! run on one evaluator (a GPU) gives the run of another (the CPU path in `f32`).
//!
//! Each file of [`RUN_FILES`] present in either folder is compared: a CSV file column by column
//! (matched by name) and row by row (in order), `summary.json` leaf by leaf (its dotted keys are
//! the columns, of one row each), `config.toml` key by key (every key of the configuration,
//! those left out at their defaults included, so that a key written at its default equals a key
//! left out). `timing.json` is not compared (it holds wall times), nor `summary.json`'s build
//! keys [`BUILD_KEYS`] (a different build is a note, not a difference).
//!
//! A column is *numeric* when every value of it in both files is a number and at least one is
//! not written as an integer (`0.5`, `1e-3`, `inf`, `NaN`); two numbers are equal within a
//! [`Tolerance`]. Every other column is *discrete* (integers, booleans, strings: `visible`,
//! `applied`, `phase`, `first_seen_step`, ids; every key of `config.toml`) and its values must be
//! the same text. A file, column or key in one folder only, and CSV files with different numbers
//! of rows, are differences of *shape* ([`Shape`]); of such files the common rows are compared.

use std::path::PathBuf;

mod read;
mod report;
pub use read::diff_runs;

/// The files of a run folder that are compared, in this order; a file in neither folder
/// (`replans.csv` without box replanning) is skipped.
pub const RUN_FILES: [&str; 9] = [
    "summary.json",
    "config.toml",
    "sectors.csv",
    "replans.csv",
    "ce_history.csv",
    "ce_costs.csv",
    "trajectory.csv",
    "landmarks.csv",
    "measurements.csv",
];

/// Keys of `summary.json` that name the build, not the result: not compared (a note says when
/// they differ).
pub const BUILD_KEYS: [&str; 2] = ["ceslam_version", "git_commit"];

/// Most text files read whole (`summary.json`, `config.toml`), bytes.
const MAX_TEXT_BYTES: u64 = 16 << 20;

/// Differing rows of a discrete column shown in the report.
const SAMPLES: usize = 3;

/// How close two numbers must be to be equal: `|a − b| <= atol + rtol·max(|a|, |b|)`; `NaN`
/// equals `NaN` and an infinity the same infinity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Relative tolerance (default 1e-6).
    pub rtol: f64,
    /// Absolute tolerance (default 0).
    pub atol: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            rtol: 1e-6,
            atol: 0.0,
        }
    }
}

impl Tolerance {
    /// Whether `a` and `b` are equal within this tolerance.
    pub fn equal(&self, a: f64, b: f64) -> bool {
        if a.is_nan() || b.is_nan() {
            return a.is_nan() && b.is_nan();
        }
        if a == b {
            return true;
        }
        if a.is_infinite() || b.is_infinite() {
            return false;
        }
        (a - b).abs() <= self.atol + self.rtol * a.abs().max(b.abs())
    }
}

/// The absolute and relative difference of two numbers (`|a − b|` and `|a − b| / max(|a|, |b|)`):
/// zero for equal numbers, both NaNs or the same infinity, infinite where one is `NaN` or
/// infinite and the other is not the same.
pub fn difference(a: f64, b: f64) -> (f64, f64) {
    if (a.is_nan() && b.is_nan()) || a == b {
        return (0.0, 0.0);
    }
    if a.is_nan() || b.is_nan() || a.is_infinite() || b.is_infinite() {
        return (f64::INFINITY, f64::INFINITY);
    }
    let abs = (a - b).abs();
    (abs, abs / a.abs().max(b.abs()))
}

/// One row where two values differ: its line in the file (the header is line 1; none for a key
/// of `summary.json` or `config.toml`) and the two values as written.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Line of the file, 1 the header.
    pub line: Option<u64>,
    /// The first folder's value.
    pub a: String,
    /// The second folder's value.
    pub b: String,
}

/// What a numeric column's values differ by.
#[derive(Clone, Debug, PartialEq)]
pub struct Numeric {
    /// Rows outside the tolerance.
    pub outside: u64,
    /// Largest `|a − b|` (infinite for `NaN` against a number, or unlike infinities).
    pub max_abs: f64,
    /// The row of the largest `|a − b|`.
    pub max_abs_at: Option<Sample>,
    /// Largest `|a − b| / max(|a|, |b|)`.
    pub max_rel: f64,
    /// The row of the largest relative difference.
    pub max_rel_at: Option<Sample>,
}

/// How a column's values are compared, and what they differ by.
#[derive(Clone, Debug, PartialEq)]
pub enum Kind {
    /// Numbers, equal within the tolerance.
    Numeric(Numeric),
    /// Integers, booleans or strings, equal when written the same.
    Discrete,
}

/// One compared column: a CSV column, or a dotted key of `summary.json` or `config.toml`.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    /// The file, e.g. `trajectory.csv`.
    pub file: String,
    /// The column's name or the dotted key.
    pub name: String,
    /// Rows compared (those both files have).
    pub rows: u64,
    /// Rows whose values are not written the same.
    pub text_differ: u64,
    /// The first rows whose values are not written the same (at most three).
    pub first: Vec<Sample>,
    /// Numeric or discrete.
    pub kind: Kind,
}

impl Column {
    /// Rows that count as different: outside the tolerance (numeric) or not the same (discrete).
    pub fn differing(&self) -> u64 {
        match &self.kind {
            Kind::Numeric(n) => n.outside,
            Kind::Discrete => self.text_differ,
        }
    }

    /// How different: the largest relative difference (numeric), the fraction of rows that
    /// differ (discrete); the report lists the most different first.
    pub fn score(&self) -> f64 {
        match &self.kind {
            Kind::Numeric(n) => n.max_rel,
            Kind::Discrete => self.text_differ as f64 / self.rows.max(1) as f64,
        }
    }
}

/// A difference of shape between the two folders.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A file in one folder only.
    File {
        /// The file.
        file: String,
        /// Whether it is in the first folder (else in the second).
        in_a: bool,
    },
    /// A column (or a key of `summary.json`, `config.toml`) in one file only.
    Column {
        /// The file.
        file: String,
        /// The column or dotted key.
        name: String,
        /// Whether it is in the first folder's file (else in the second's).
        in_a: bool,
    },
    /// A CSV file with another number of rows (the common rows are compared).
    Rows {
        /// The file.
        file: String,
        /// Data rows in the first folder's file.
        a: u64,
        /// Data rows in the second folder's file.
        b: u64,
    },
}

/// Two run folders compared: [`diff_runs`].
#[derive(Clone, Debug)]
pub struct Diff {
    /// The first folder.
    pub a: PathBuf,
    /// The second folder.
    pub b: PathBuf,
    /// The tolerance of the numeric columns.
    pub tolerance: Tolerance,
    /// Files compared (in both folders).
    pub files: usize,
    /// Every compared column, in file and column order.
    pub columns: Vec<Column>,
    /// Differences of shape.
    pub shapes: Vec<Shape>,
    /// What was not compared and differs (the build keys of `summary.json`).
    pub notes: Vec<String>,
}

impl Diff {
    /// Whether every value is written the same and nothing differs in shape.
    pub fn identical(&self) -> bool {
        self.shapes.is_empty() && self.columns.iter().all(|c| c.text_differ == 0)
    }

    /// Whether the runs are equal: nothing differs in shape, every numeric value is within the
    /// tolerance and every discrete value is the same (`ceslam diff`'s exit status 0).
    pub fn equal(&self) -> bool {
        self.shapes.is_empty() && self.columns.iter().all(|c| c.differing() == 0)
    }

    /// Values compared, over every column.
    pub fn values(&self) -> u64 {
        self.columns.iter().map(|c| c.rows).sum()
    }

    /// The columns that differ, most different first ([`Column::score`]; ties in file order).
    pub fn differing(&self) -> Vec<&Column> {
        let mut d: Vec<&Column> = self.columns.iter().filter(|c| c.differing() > 0).collect();
        d.sort_by(|x, y| y.score().total_cmp(&x.score()));
        d
    }
}

/// Whether a value is written as an integer (`-12`), which keeps a column discrete.
fn integer_literal(s: &str) -> bool {
    let digits = s.strip_prefix(['-', '+']).unwrap_or(s);
    !digits.is_empty() && digits.bytes().all(|c| c.is_ascii_digit())
}

/// A column's comparison as its rows come.
struct Accumulator {
    /// Compared as text only (the keys of `config.toml`).
    exact: bool,
    rows: u64,
    text_differ: u64,
    first: Vec<Sample>,
    /// Every value so far a number (or empty).
    numbers: bool,
    /// Some value written otherwise than as an integer.
    float: bool,
    numeric: Numeric,
}

impl Accumulator {
    fn new(exact: bool) -> Self {
        Accumulator {
            exact,
            rows: 0,
            text_differ: 0,
            first: Vec::new(),
            numbers: true,
            float: false,
            numeric: Numeric {
                outside: 0,
                max_abs: 0.0,
                max_abs_at: None,
                max_rel: 0.0,
                max_rel_at: None,
            },
        }
    }

    fn push(&mut self, line: Option<u64>, a: &str, b: &str, tol: &Tolerance) {
        self.rows += 1;
        let same = a == b;
        let sample = || Sample {
            line,
            a: a.to_string(),
            b: b.to_string(),
        };
        if !same {
            self.text_differ += 1;
            if self.first.len() < SAMPLES {
                self.first.push(sample());
            }
        }
        if !self.numbers || self.exact {
            return;
        }
        // An empty field equals only an empty field.
        let number = |s: &str| {
            if s.is_empty() {
                Some(None)
            } else {
                s.parse::<f64>().ok().map(Some)
            }
        };
        let (Some(x), Some(y)) = (number(a), number(b)) else {
            self.numbers = false;
            return;
        };
        self.float |=
            (!a.is_empty() && !integer_literal(a)) || (!b.is_empty() && !integer_literal(b));
        if same {
            return;
        }
        let (abs, rel, inside) = match (x, y) {
            (Some(x), Some(y)) => {
                let (abs, rel) = difference(x, y);
                (abs, rel, tol.equal(x, y))
            }
            _ => (f64::INFINITY, f64::INFINITY, false),
        };
        if !inside {
            self.numeric.outside += 1;
        }
        if abs > self.numeric.max_abs {
            self.numeric.max_abs = abs;
            self.numeric.max_abs_at = Some(sample());
        }
        if rel > self.numeric.max_rel {
            self.numeric.max_rel = rel;
            self.numeric.max_rel_at = Some(sample());
        }
    }

    fn finish(self, file: &str, name: &str) -> Column {
        let kind = if !self.exact && self.numbers && self.float {
            Kind::Numeric(self.numeric)
        } else {
            Kind::Discrete
        };
        Column {
            file: file.to_string(),
            name: name.to_string(),
            rows: self.rows,
            text_differ: self.text_differ,
            first: self.first,
            kind,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_follows_the_rule_with_nan_and_infinities() {
        let t = Tolerance::default();
        assert!(t.equal(1.0, 1.0 + 1e-7));
        assert!(!t.equal(1.0, 1.0 + 1e-5));
        assert!(t.equal(f64::NAN, f64::NAN));
        assert!(!t.equal(f64::NAN, 1.0));
        assert!(t.equal(f64::INFINITY, f64::INFINITY));
        assert!(!t.equal(f64::INFINITY, f64::NEG_INFINITY));
        assert!(!t.equal(f64::INFINITY, 1e300));
        assert!(!t.equal(0.0, 1e-300));
        let a = Tolerance {
            rtol: 0.0,
            atol: 0.5,
        };
        assert!(a.equal(0.0, 0.5) && !a.equal(0.0, 0.51));
        assert_eq!(difference(2.0, 1.0), (1.0, 0.5));
        assert_eq!(difference(f64::NAN, f64::NAN), (0.0, 0.0));
        assert_eq!(difference(f64::NAN, 0.0).0, f64::INFINITY);
    }

    #[test]
    fn columns_are_numeric_only_with_a_non_integer_value() {
        let t = Tolerance::default();
        let column = |rows: &[(&str, &str)]| {
            let mut acc = Accumulator::new(false);
            for (i, (a, b)) in rows.iter().enumerate() {
                acc.push(Some(i as u64 + 2), a, b, &t);
            }
            acc.finish("f.csv", "c")
        };
        let c = column(&[("1", "1"), ("2", "3")]);
        assert_eq!((c.kind.clone(), c.differing()), (Kind::Discrete, 1));
        let c = column(&[
            ("1", "1"),
            ("0.5", "0.5000001"),
            ("NaN", "NaN"),
            ("inf", "inf"),
        ]);
        assert!(matches!(c.kind, Kind::Numeric(_)));
        assert_eq!((c.differing(), c.text_differ), (0, 1));
        let c = column(&[("0.5", "0.6"), ("1.0", "NaN"), ("true", "true")]);
        assert_eq!((c.kind.clone(), c.differing()), (Kind::Discrete, 2));
        let c = column(&[("0.5", "0.6"), ("1.0", "2.0")]);
        let Kind::Numeric(n) = &c.kind else {
            panic!("{c:?}")
        };
        assert_eq!(n.outside, 2);
        assert_eq!(n.max_abs, 1.0);
        assert_eq!(n.max_abs_at.as_ref().unwrap().line, Some(3));
        assert_eq!(n.max_rel, 0.5);
        let c = column(&[("", ""), ("0.5", "")]);
        assert_eq!(c.differing(), 1);
    }
}

//! The text `ceslam diff` prints for a [`Diff`]: a line when the runs are equal, else the
//! differences of shape and a table of the columns that differ.

use super::{Column, Diff, Kind, Sample, Shape};

impl Diff {
    /// What `ceslam diff` prints: one line when the runs are equal (`identical: …`, or `equal
    /// within rtol …` with the largest difference), else `differ: …`, the differences of shape
    /// and a table of the columns that differ, most different first.
    pub fn report(&self) -> String {
        let (a, b) = (self.a.display(), self.b.display());
        let tol = format!(
            "rtol {}, atol {}",
            short(self.tolerance.rtol),
            short(self.tolerance.atol)
        );
        let counts = format!(
            "{} files, {} values; timing.json is not compared",
            self.files,
            self.values()
        );
        let mut out = String::new();
        if self.identical() {
            out.push_str(&format!("identical: {a} and {b} ({counts})\n"));
        } else if self.equal() {
            let largest = self
                .columns
                .iter()
                .filter_map(|c| match &c.kind {
                    Kind::Numeric(n) if n.max_rel > 0.0 => Some((c, n)),
                    _ => None,
                })
                .max_by(|x, y| x.1.max_rel.total_cmp(&y.1.max_rel));
            let most = largest.map_or(String::new(), |(c, n)| {
                format!(
                    "; the largest relative difference {:.3e} in {} `{}`{}",
                    n.max_rel,
                    c.file,
                    c.name,
                    at_line(n.max_rel_at.as_ref())
                )
            });
            out.push_str(&format!(
                "equal within {tol}: {a} and {b} ({counts}{most})\n"
            ));
        } else {
            let differing = self.differing();
            out.push_str(&format!(
                "differ: {a} and {b}: {} of {} columns{} ({tol}; timing.json is not compared)\n",
                differing.len(),
                self.columns.len(),
                match self.shapes.len() {
                    0 => String::new(),
                    1 => ", 1 difference of shape".to_string(),
                    n => format!(", {n} differences of shape"),
                }
            ));
            for s in &self.shapes {
                let side = |in_a: bool| if in_a { &a } else { &b };
                let line = match s {
                    Shape::File { file, in_a } => format!("{file}: only in {}", side(*in_a)),
                    Shape::Column { file, name, in_a } => {
                        format!("{file}: `{name}` only in {}", side(*in_a))
                    }
                    Shape::Rows { file, a: ra, b: rb } => format!(
                        "{file}: {ra} rows against {rb}; the first {} compared",
                        ra.min(rb)
                    ),
                };
                out.push_str(&format!("  {line}\n"));
            }
            if !differing.is_empty() {
                out.push('\n');
                out.push_str(&table(&differing));
            }
        }
        for n in &self.notes {
            out.push_str(&format!("note: {n}\n"));
        }
        out
    }
}

/// A tolerance as a person writes it: `0`, `0.5`, `1e-6`.
fn short(x: f64) -> String {
    if x != 0.0 && !(1e-3..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// ` line N` where there is a line.
fn at_line(s: Option<&Sample>) -> String {
    s.and_then(|s| s.line)
        .map_or(String::new(), |l| format!(" line {l}"))
}

/// A value for the table: at most 24 characters.
fn clip(s: &str) -> String {
    const MAX: usize = 24;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        let head: String = s.chars().take(MAX - 1).collect();
        format!("{head}…")
    }
}

/// The table of the columns that differ.
fn table(columns: &[&Column]) -> String {
    let line = |s: Option<&Sample>| {
        s.and_then(|s| s.line)
            .map_or("-".to_string(), |l| l.to_string())
    };
    let mut rows: Vec<[String; 10]> = vec![[
        "file",
        "column",
        "kind",
        "differ",
        "max |a-b|",
        "line",
        "max rel",
        "line",
        "a",
        "b",
    ]
    .map(String::from)];
    let mut tails = vec![String::new()];
    for c in columns {
        let differ = format!("{}/{}", c.differing(), c.rows);
        let (kind, abs, abs_line, rel, rel_line, shown) = match &c.kind {
            Kind::Numeric(n) => (
                "numeric",
                format!("{:.3e}", n.max_abs),
                line(n.max_abs_at.as_ref()),
                format!("{:.3e}", n.max_rel),
                line(n.max_rel_at.as_ref()),
                n.max_abs_at.clone(),
            ),
            Kind::Discrete => (
                "discrete",
                "-".to_string(),
                line(c.first.first()),
                "-".to_string(),
                "-".to_string(),
                c.first.first().cloned(),
            ),
        };
        let (va, vb) = shown.map_or((String::new(), String::new()), |s| (clip(&s.a), clip(&s.b)));
        rows.push([
            c.file.clone(),
            c.name.clone(),
            kind.to_string(),
            differ,
            abs,
            abs_line,
            rel,
            rel_line,
            va,
            vb,
        ]);
        let more: Vec<String> = c
            .first
            .iter()
            .skip(1)
            .filter_map(|s| s.line)
            .map(|l| l.to_string())
            .collect();
        tails.push(if matches!(c.kind, Kind::Discrete) && !more.is_empty() {
            let etc = if c.text_differ as usize > c.first.len() {
                ", …"
            } else {
                ""
            };
            format!("also lines {}{etc}", more.join(", "))
        } else {
            String::new()
        });
    }
    let mut width = [0usize; 10];
    for r in &rows {
        for (w, cell) in width.iter_mut().zip(r) {
            *w = (*w).max(cell.chars().count());
        }
    }
    // Numbers right-aligned, names and values left-aligned.
    let right = [
        false, false, false, true, true, true, true, true, false, false,
    ];
    let mut out = String::new();
    for (r, tail) in rows.iter().zip(&tails) {
        let mut line = String::new();
        for (i, cell) in r.iter().enumerate() {
            let pad = width[i] - cell.chars().count();
            if i > 0 {
                line.push_str("  ");
            }
            if right[i] {
                line.push_str(&" ".repeat(pad));
                line.push_str(cell);
            } else {
                line.push_str(cell);
                line.push_str(&" ".repeat(pad));
            }
        }
        if !tail.is_empty() {
            line.push_str("  ");
            line.push_str(tail);
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

//! Everything the command line prints to stdout goes through here: [`outln!`] for lines, [`emit`] for
//! tables as text, CSV or JSON. A closed pipe (`wvbi results | head -1`) ends the process quietly with
//! status 0 instead of a panic; any other write error is reported.

use std::io::Write;

/// Writes one line to stdout (a closed pipe is a quiet exit).
macro_rules! outln {
    () => { $crate::cli::output::line(format_args!("")) };
    ($($t:tt)*) => { $crate::cli::output::line(format_args!($($t)*)) };
}

/// The one place stdout is written. A write error that is a closed pipe exits quietly; others exit
/// with the error, as a failed command does.
pub fn line(args: std::fmt::Arguments<'_>) {
    let mut o = std::io::stdout().lock();
    if let Err(e) = o.write_fmt(args).and_then(|_| o.write_all(b"\n")) {
        write_failed(&e);
    }
}

/// Writes bytes to stdout and flushes them (a closed pipe is a quiet exit).
pub fn bytes(b: &[u8]) {
    let mut o = std::io::stdout().lock();
    if let Err(e) = o.write_all(b).and_then(|_| o.flush()) {
        write_failed(&e);
    }
}

fn write_failed(e: &std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("error: cannot write to stdout: {e}");
    std::process::exit(1);
}

/// Output formats of the query commands.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Format {
    /// Aligned columns for people.
    Table,
    Csv,
    Json,
}

impl Format {
    pub fn of(csv: bool, json: bool) -> Format {
        match (csv, json) {
            (true, _) => Format::Csv,
            (_, true) => Format::Json,
            _ => Format::Table,
        }
    }
}

/// A table cell.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Null,
    Int(i64),
    /// Unsigned 64-bit (seeds).
    UInt(u64),
    Float(f64),
    Text(String),
}

impl From<Option<f64>> for Cell {
    fn from(v: Option<f64>) -> Cell {
        v.map_or(Cell::Null, Cell::Float)
    }
}

impl Cell {
    fn json(&self) -> serde_json::Value {
        match self {
            Cell::Null => serde_json::Value::Null,
            Cell::Int(i) => serde_json::json!(i),
            Cell::UInt(u) => serde_json::json!(u),
            Cell::Float(f) => serde_json::json!(f),
            Cell::Text(s) => serde_json::json!(s),
        }
    }

    /// CSV: shortest round-trip floats, empty for null.
    fn csv(&self) -> String {
        match self {
            Cell::Null => String::new(),
            Cell::Text(s) => s.clone(),
            other => other.json().to_string(),
        }
    }

    /// Table: floats with four decimals.
    fn text(&self) -> String {
        match self {
            Cell::Float(f) => format!("{f:.4}"),
            other => other.csv(),
        }
    }
}

/// Prints rows under their column names in `format`.
pub fn emit(columns: &[&str], rows: &[Vec<Cell>], format: Format) {
    bytes(render(columns, rows, format).as_bytes());
}

/// Rows under their column names in `format`, as [`emit`] prints them.
pub fn render(columns: &[&str], rows: &[Vec<Cell>], format: Format) -> String {
    let mut out = String::new();
    match format {
        Format::Json => {
            let arr: Vec<serde_json::Value> = rows
                .iter()
                .map(|r| {
                    serde_json::Value::Object(
                        columns
                            .iter()
                            .map(|c| c.to_string())
                            .zip(r.iter().map(Cell::json))
                            .collect(),
                    )
                })
                .collect();
            out = serde_json::Value::Array(arr).to_string();
            out.push('\n');
        }
        Format::Csv => {
            out.push_str(&columns.join(","));
            out.push('\n');
            for r in rows {
                out.push_str(&r.iter().map(Cell::csv).collect::<Vec<_>>().join(","));
                out.push('\n');
            }
        }
        Format::Table => {
            let cells: Vec<Vec<String>> = rows
                .iter()
                .map(|r| r.iter().map(Cell::text).collect())
                .collect();
            let mut width: Vec<usize> = columns.iter().map(|c| c.chars().count()).collect();
            for r in &cells {
                for (i, c) in r.iter().enumerate() {
                    width[i] = width[i].max(c.chars().count());
                }
            }
            let line = |r: &[String]| -> String {
                r.iter()
                    .enumerate()
                    .map(|(i, c)| format!("{c:>w$}", w = width[i]))
                    .collect::<Vec<_>>()
                    .join("  ")
            };
            let head: Vec<String> = columns.iter().map(|c| c.to_string()).collect();
            out.push_str(&line(&head));
            out.push('\n');
            for r in &cells {
                out.push_str(&line(r));
                out.push('\n');
            }
            out.push_str(&format!("({} rows)\n", cells.len()));
        }
    }
    out
}

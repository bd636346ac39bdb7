//! How `wvbi-worker`, `wvbi serve` and `wvbi run` log to stderr (`--log-format text|json`,
//! docs/observability.md): the tracing subscriber, and the operator notes ([`note!`],
//! [`warning!`], [`error!`]) that are plain lines in the text format and events in JSON, so that
//! with `--log-format json` every line on stderr is one JSON object.
//!
//! [`note!`]: crate::note
//! [`warning!`]: crate::warning
//! [`error!`]: crate::error

use std::sync::atomic::{AtomicBool, Ordering};

/// The format of the log lines on stderr.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Lines for people (coloured on a terminal unless NO_COLOR is set).
    #[default]
    Text,
    /// One JSON object per line: timestamp, level, target, message and the event's fields.
    Json,
}

/// The target of the operator notes; always enabled, whatever `WVBI_LOG` says, as the plain lines
/// of the text format are.
pub const NOTE_TARGET: &str = "wvbi_note";

static JSON: AtomicBool = AtomicBool::new(false);

/// Whether the log is JSON (set by [`init`]).
pub fn json() -> bool {
    JSON.load(Ordering::Relaxed)
}

/// Installs the subscriber: the filter from `WVBI_LOG` (or `RUST_LOG`, else `default_filter`), lines to
/// stderr in `format`.
pub fn init(format: LogFormat, default_filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("WVBI_LOG")
        .or_else(|_| tracing_subscriber::EnvFilter::try_from_default_env())
        .unwrap_or_else(|_| default_filter.into());
    match format {
        LogFormat::Text => tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(
                std::io::IsTerminal::is_terminal(&std::io::stderr())
                    && std::env::var_os("NO_COLOR").is_none(),
            )
            .init(),
        LogFormat::Json => {
            JSON.store(true, Ordering::Relaxed);
            let filter = match format!("{NOTE_TARGET}=info").parse() {
                Ok(d) => filter.add_directive(d),
                Err(_) => filter,
            };
            tracing_subscriber::fmt()
                .json()
                .flatten_event(true)
                .with_span_list(false)
                .with_env_filter(filter)
                .with_writer(std::io::stderr)
                .init()
        }
    }
}

/// Writes an operator note: the line itself in the text format, an `INFO` event in JSON.
pub fn note(args: std::fmt::Arguments<'_>) {
    if json() {
        tracing::info!(target: NOTE_TARGET, "{args}");
    } else {
        eprintln!("{args}");
    }
}

/// Writes a warning: `warning: …` in the text format, a `WARN` event in JSON.
pub fn warning(args: std::fmt::Arguments<'_>) {
    if json() {
        tracing::warn!(target: NOTE_TARGET, "{args}");
    } else {
        eprintln!("warning: {args}");
    }
}

/// Writes an error: `error: …` in the text format, an `ERROR` event in JSON.
pub fn error(args: std::fmt::Arguments<'_>) {
    if json() {
        tracing::error!(target: NOTE_TARGET, "{args}");
    } else {
        eprintln!("error: {args}");
    }
}

/// An operator note on stderr ([`note`]), with `format!` arguments.
#[macro_export]
macro_rules! note {
    ($($t:tt)*) => { $crate::logging::note(format_args!($($t)*)) };
}

/// A warning on stderr ([`warning`]), with `format!` arguments.
#[macro_export]
macro_rules! warning {
    ($($t:tt)*) => { $crate::logging::warning(format_args!($($t)*)) };
}

/// An error on stderr ([`error`]), with `format!` arguments.
#[macro_export]
macro_rules! error {
    ($($t:tt)*) => { $crate::logging::error(format_args!($($t)*)) };
}

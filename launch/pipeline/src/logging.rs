//! Log output: `tracing` events on stderr, filtered by `RUST_LOG` or `-v` / `-q`.
//!
//! Commands log plain lines for a person (`INFO pipeline p12x0: 1 pairs ...`); stage
//! processes log one JSON object per line, tagged with the stage and replica (their span),
//! so the launcher's stderr stays machine-readable when many processes share it.
//!
//! While a progress bar is on screen ([`set_bar`]), every line is written with the bar
//! suspended, so log lines and the bar do not overwrite each other.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, OnceLock};

use indicatif::ProgressBar;
use tracing_subscriber::fmt::MakeWriter;
use tracing_subscriber::EnvFilter;

/// How log lines look.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogFormat {
    /// `LEVEL message`, coloured on a terminal.
    Human,
    /// One JSON object per event (`timestamp`, `level`, `message`, `target`, `span`).
    Json,
}

static BAR: Mutex<Option<ProgressBar>> = Mutex::new(None);
static DIRECTIVES: OnceLock<String> = OnceLock::new();
static QUIET: AtomicBool = AtomicBool::new(false);

/// `-q` was given: no progress bars either.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// The filter for `-v` / `-q` counts: our crates at that level, everything else at warn.
pub fn directives_for(verbose: u8, quiet: u8) -> String {
    let level = match (verbose, quiet) {
        (0, 0) => "info",
        (1, _) => "debug",
        (v, _) if v >= 2 => "trace",
        (_, 1) => "warn",
        _ => "error",
    };
    // `d3former` matches every crate of the workspace (`d3former_fpfh`, ...) by prefix.
    format!("warn,d3former={level}")
}

/// The filter this process logs with (`RUST_LOG` when set); stage processes started by the
/// launcher inherit it through their `RUST_LOG`.
pub fn directives() -> &'static str {
    DIRECTIVES
        .get()
        .map(String::as_str)
        .unwrap_or("warn,d3former=info")
}

/// Installs the global subscriber (once per process; later calls do nothing).
pub fn init(verbose: u8, quiet: u8, format: LogFormat) {
    let from_env = std::env::var("RUST_LOG")
        .ok()
        .filter(|s| !s.trim().is_empty());
    let directives = from_env.unwrap_or_else(|| directives_for(verbose, quiet));
    let filter = EnvFilter::try_new(&directives).unwrap_or_else(|e| {
        eprintln!("warning: RUST_LOG={directives:?} is not a valid filter ({e}); using info");
        EnvFilter::new(directives_for(0, 0))
    });
    let _ = DIRECTIVES.set(directives);
    QUIET.store(quiet > 0, Ordering::Relaxed);
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(BarAwareStderr);
    let _ = match format {
        LogFormat::Human => builder
            .with_ansi(std::io::stderr().is_terminal())
            .without_time()
            .with_target(false)
            .try_init(),
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
    };
}

/// Routes log lines around `bar` (or straight to stderr again with `None`).
pub fn set_bar(bar: Option<ProgressBar>) {
    *BAR.lock().unwrap_or_else(|e| e.into_inner()) = bar;
}

/// Writes `bytes` to stderr, with the progress bar (if any) suspended meanwhile.
pub fn write_stderr(bytes: &[u8]) -> std::io::Result<()> {
    let bar = BAR.lock().unwrap_or_else(|e| e.into_inner()).clone();
    match bar {
        Some(bar) => bar.suspend(|| std::io::stderr().write_all(bytes)),
        None => std::io::stderr().write_all(bytes),
    }
}

/// The subscriber's writer: stderr, around the progress bar.
struct BarAwareStderr;

impl<'a> MakeWriter<'a> for BarAwareStderr {
    type Writer = BarAwareStderr;

    fn make_writer(&'a self) -> Self::Writer {
        BarAwareStderr
    }
}

impl Write for BarAwareStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        write_stderr(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verbosity_flags_pick_levels() {
        assert_eq!(directives_for(0, 0), "warn,d3former=info");
        assert_eq!(directives_for(1, 0), "warn,d3former=debug");
        assert_eq!(directives_for(3, 0), "warn,d3former=trace");
        assert_eq!(directives_for(0, 1), "warn,d3former=warn");
        assert_eq!(directives_for(0, 2), "warn,d3former=error");
        for d in [
            directives_for(0, 0),
            directives_for(2, 0),
            directives_for(0, 2),
        ] {
            assert!(EnvFilter::try_new(&d).is_ok(), "{d}");
        }
    }
}

//! Output habits several commands share, written once so that they cannot drift apart:
//! `--json DEST` (a file, or `-` for stdout) and the progress bar's look.

use anyhow::Context;

/// `value` as pretty JSON into the file `dest` (with a final newline), or onto stdout when
/// `dest` is `-`.
pub fn write_json(dest: &str, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    if dest == "-" {
        use std::io::Write as _;
        match writeln!(std::io::stdout().lock(), "{text}") {
            // The reader went away (`| head`): nothing is lost that anyone reads.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
            other => other.context("writing the JSON to stdout")?,
        }
    } else {
        std::fs::write(dest, text + "\n").with_context(|| format!("writing {dest}"))?;
    }
    Ok(())
}

/// A progress bar over `total` items named `what` (`pairs`, `fragments`, ...): position,
/// elapsed time and ETA.
pub fn progress_bar(total: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    let template = format!("{{bar:40}} {{pos}}/{{len}} {what}  {{elapsed_precise}} eta {{eta}}");
    bar.set_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

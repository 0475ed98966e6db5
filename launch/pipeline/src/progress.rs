//! The `launch` progress bar: pairs done / total and the rate, on stderr, only when stderr
//! is a terminal (a log file or a pipe gets no bar, only the log lines).

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::logging;

/// A bar over the pairs of one run; does nothing when it is off.
pub struct PairsBar {
    bar: Option<ProgressBar>,
}

impl PairsBar {
    /// On when stderr is a terminal and `quiet` is not set.
    pub fn new(total: usize, quiet: bool) -> Self {
        Self::with_terminal(total, !quiet && std::io::stderr().is_terminal())
    }

    fn with_terminal(total: usize, on: bool) -> Self {
        if !on {
            return PairsBar { bar: None };
        }
        let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template(
            "{bar:40} {pos}/{len} pairs  {per_sec}  {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        logging::set_bar(Some(bar.clone()));
        PairsBar { bar: Some(bar) }
    }

    pub fn is_on(&self) -> bool {
        self.bar.is_some()
    }

    /// Sets how many pairs have a result line.
    pub fn set_done(&self, done: usize) {
        if let Some(bar) = &self.bar {
            bar.set_position(done as u64);
        }
    }
}

impl Drop for PairsBar {
    fn drop(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
            logging::set_bar(None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_bar_ignores_updates_and_on_bar_counts() {
        let off = PairsBar::with_terminal(5, false);
        assert!(!off.is_on());
        off.set_done(3);
        let on = PairsBar::with_terminal(5, true);
        on.set_done(2);
        assert_eq!(on.bar.as_ref().map(|b| b.position()), Some(2));
    }
}

//! The `d3former` command-line tool.
//!
//! Exit codes: 0 ok, 1 registration failed (with a reason), 2 bad input or usage.

use clap::Parser;
use d3former::cli::{Cli, Command};
use d3former_model::{error_json, exit_code, report};
use d3former_pipeline::{init_logging, LogFormat};

fn main() {
    d3former_common::alloc::tune_allocator();
    let cli = Cli::parse();
    // Stage processes write JSON log lines (one object per event, tagged with the stage);
    // every other command writes plain lines for a person.
    let stage = matches!(cli.command, Command::Stage(_));
    if stage {
        // Still single-threaded here, and no candle op has run.
        d3former_common::threads::tune_thread_pools();
    }
    let format = if stage {
        LogFormat::Json
    } else {
        LogFormat::Human
    };
    init_logging(cli.verbose, cli.quiet, format);
    let wants_json = cli.command.wants_json();
    if let Err(err) = cli.command.run() {
        if wants_json {
            println!("{}", error_json(&err));
        }
        // A stage process has logged its error as a JSON line already.
        if !stage {
            report(&err);
        }
        std::process::exit(exit_code(&err));
    }
}

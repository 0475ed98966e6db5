//! The `d3former` command line: the top-level parser, its global flags and the command list.
//!
//! Lives in the library (not `main.rs`) so that unit tests can walk the whole command tree
//! (every option has help text, internal commands stay hidden).

use clap::{Parser, Subcommand};

use crate::cmd;

#[derive(Parser, Debug)]
#[command(name = "d3former", version, about = "D3Former point-cloud registration", long_about = None)]
pub struct Cli {
    /// More log output (-v debug, -vv trace); `RUST_LOG` overrides both flags.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Less log output (-q warnings and errors only, -qq errors only).
    #[arg(short, long, action = clap::ArgAction::Count, global = true, conflicts_with = "verbose")]
    pub quiet: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Register SOURCE onto TARGET and print T_target_source.
    Register(cmd::register::RegisterArgs),
    /// Evaluate on a 3DMatch / 3DLoMatch / KITTI layout folder.
    Eval(cmd::eval::EvalArgs),
    /// Generate a synthetic dataset (indoor RGB-D fragments or outdoor LiDAR sweeps).
    Synth(cmd::synth::SynthArgs),
    /// Train a model on a synthetic or benchmark dataset.
    Train(cmd::train::TrainArgs),
    /// Inspect, convert and import model weights.
    Weights(cmd::weights::WeightsArgs),
    /// Run the multi-process pipeline (stages as processes over iceoryx2).
    Launch(cmd::launch::LaunchArgs),
    /// Run, on this host, the stages a launcher on another host places here (over Zenoh).
    Node(cmd::node::NodeArgs),
    /// Benchmarks: the pipeline against in-process, IPC transport latency.
    Bench(cmd::bench::BenchArgs),
    /// Make a synthetic scan pair, run the full multi-process pipeline, print pose error and timings.
    Demo(cmd::demo::DemoArgs),
    /// One pipeline stage as a process (started by `launch`, not by hand).
    #[command(hide = true)]
    Stage(cmd::stage::StageArgs),
    /// Test tools for a running pipeline (inject a malformed message).
    #[command(hide = true)]
    Debug(cmd::debug::DebugArgs),
}

impl Command {
    /// Whether the user asked for JSON on stdout, so that a failure is reported there too.
    pub fn wants_json(&self) -> bool {
        match self {
            Command::Register(a) => a.json,
            Command::Eval(a) => a.json.as_deref() == Some("-"),
            _ => false,
        }
    }

    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Register(args) => cmd::register::run(args),
            Command::Eval(args) => cmd::eval::run(args),
            Command::Synth(args) => cmd::synth::run(args),
            Command::Train(args) => cmd::train::run(args),
            Command::Weights(args) => cmd::weights::run(args),
            Command::Launch(args) => cmd::launch::run(args),
            Command::Stage(args) => cmd::stage::run(args),
            Command::Node(args) => cmd::node::run(args),
            Command::Bench(args) => cmd::bench::run(args),
            Command::Demo(args) => cmd::demo::run(args),
            Command::Debug(args) => cmd::debug::run(args),
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::Cli;

    /// `path` of every visible option and positional without help text, below `cmd`.
    fn missing_help(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
        for arg in cmd.get_arguments() {
            let id = arg.get_id().as_str();
            if arg.is_hide_set() || id == "help" || id == "version" {
                continue;
            }
            if arg.get_help().is_none() && arg.get_long_help().is_none() {
                out.push(format!("{path} {id}"));
            }
        }
        for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
            if sub.get_name() != "help" {
                missing_help(sub, &format!("{path} {}", sub.get_name()), out);
            }
        }
    }

    #[test]
    fn every_visible_option_has_help_text() {
        let mut cmd = Cli::command();
        cmd.build();
        let mut missing = Vec::new();
        missing_help(&cmd, "d3former", &mut missing);
        assert!(
            missing.is_empty(),
            "options without help text: {missing:#?}"
        );
    }

    #[test]
    fn internal_commands_are_hidden() {
        let cmd = Cli::command();
        let visible: Vec<&str> = cmd
            .get_subcommands()
            .filter(|s| !s.is_hide_set())
            .map(|s| s.get_name())
            .collect();
        assert_eq!(
            visible,
            ["register", "eval", "synth", "train", "weights", "launch", "node", "bench", "demo"]
        );
        Cli::command().debug_assert();
    }
}

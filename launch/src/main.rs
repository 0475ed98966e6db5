//! The `d3former` command-line tool.
//!
//! Exit codes: 0 ok, 1 registration failed (with a reason), 2 bad input or usage.

use clap::{Parser, Subcommand};
use d3former::cmd;
use d3former::exit::{exit_code, report};

#[derive(Parser)]
#[command(name = "d3former", version, about = "D3Former point-cloud registration", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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
    /// Run one pipeline stage as a process (used by `launch`).
    Stage(cmd::stage::StageArgs),
    /// Benchmarks: the pipeline against in-process, IPC transport latency.
    Bench(cmd::bench::BenchArgs),
    /// Make a synthetic scan pair, run the full multi-process pipeline, print pose error and timings.
    Demo(cmd::demo::DemoArgs),
    /// Test tools for a running pipeline (inject a malformed message).
    #[command(hide = true)]
    Debug(cmd::debug::DebugArgs),
}

fn main() {
    d3former_common::alloc::tune_allocator();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Register(args) => cmd::register::run(args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Synth(args) => cmd::synth::run(args),
        Command::Train(args) => cmd::train::run(args),
        Command::Weights(args) => cmd::weights::run(args),
        Command::Launch(args) => cmd::launch::run(args),
        Command::Stage(args) => cmd::stage::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Debug(args) => cmd::debug::run(args),
    };
    if let Err(err) = result {
        report(&err);
        std::process::exit(exit_code(&err));
    }
}

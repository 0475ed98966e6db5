//! `d3former bench`: transport latency (`ipc`) and pipeline vs in-process throughput (`pipeline`).

use std::path::PathBuf;

use clap::Subcommand;

use crate::pipeline::ipc_bench;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

#[derive(Subcommand, Debug)]
pub enum BenchWhat {
    /// Round-trip latency for 4 KB, 1 MB and 16 MB through iceoryx2 (event wake-ups) and a Unix socket.
    Ipc {
        /// Round trips per size (a tenth of it for 16 MB, at least 20).
        #[arg(long, default_value_t = 1000)]
        iters: usize,
    },
    /// The echo end of `bench ipc` (started by it).
    #[command(hide = true)]
    IpcEcho {
        #[arg(long)]
        pipeline: String,
        #[arg(long)]
        socket: PathBuf,
    },
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Ipc { iters } => {
            let exe = std::env::current_exe()?;
            let rows = ipc_bench::run_bench(&exe, iters.max(1))?;
            print!("{}", ipc_bench::format_table(&rows));
            Ok(())
        }
        BenchWhat::IpcEcho { pipeline, socket } => ipc_bench::run_echo(&pipeline, &socket),
    }
}

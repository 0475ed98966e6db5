//! One module per `d3former` subcommand; each owns its `Args` (clap) and `run`.

pub mod bench;
mod bench_rotation;
pub mod debug;
pub mod demo;
pub mod eval;
mod eval_pairs;
mod plot;
mod rotation_stats;
pub mod launch;
pub mod register;
pub mod stage;
pub mod synth;
pub mod train;
pub mod weights;

//! One module per `d3former` subcommand; each owns its `Args` (clap) and `run`
//! (`output`: the output helpers they share).

pub mod bench;
mod bench_model;
mod bench_rotation;
mod bench_scale;
pub mod debug;
pub mod demo;
pub mod eval;
mod eval_pairs;
pub mod launch;
pub mod node;
mod output;
mod plot;
pub mod register;
mod rotation_stats;
pub mod stage;
pub mod synth;
pub mod train;
pub mod weights;

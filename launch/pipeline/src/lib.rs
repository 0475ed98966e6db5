//! The multi-process pipeline: stage processes over iceoryx2 tensor messages (each one a
//! `Node` run by one loop, `nodes/`), the launcher and its supervisor, links to other hosts,
//! the inputs and the sink, profiling and benchmarks. See [`dag`] for the graph.
//!
//! The public surface is this file's re-exports plus four namespaces: [`dag`] (channel and
//! stage names), [`codec`] (the messages on each channel), [`mcap_io`] (MCAP in and out) and
//! [`bench`].

pub mod bench;
mod cleanup;
mod cloud_loader;
pub mod codec;
mod config;
pub mod dag;
mod fit_cache;
mod inputs;
mod launcher;
mod link;
mod logging;
pub mod mcap_io;
mod node;
mod nodes;
mod pair_join;
mod placement;
mod profile;
mod progress;
mod remote;
mod results;
mod spec;
mod stage_ctx;
mod stats;
mod supervisor;
mod trace;
mod trajectory;

pub use config::{PipelineConfig, EXAMPLE_TOML};
pub use launcher::{launch, LaunchReport, LaunchRequest};
pub use link::Endpoints;
pub use logging::{init as init_logging, quiet as logging_is_quiet, LogFormat};
pub use nodes::run as run_stage;
pub use remote::run_node;
pub use results::{parse_transform, result_fields};
pub use spec::{InputOptions, Mode, RunSpec};
pub use stage_ctx::{fatal_path, quiet_iceoryx, Fatal, StageCtx, FATAL_EXIT};
pub use supervisor::Outcome;

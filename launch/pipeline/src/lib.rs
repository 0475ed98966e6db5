//! The multi-process pipeline: stage processes over iceoryx2 tensor messages (each one a
//! [`node::Node`] run by one loop), the launcher and its supervisor, links to other hosts,
//! the inputs and the sink, profiling and benchmarks. See [`dag`] for the graph.

pub mod cleanup;
pub mod cloud_loader;
pub mod codec;
pub mod config;
pub mod dag;
pub mod describe;
pub mod fedl_stage;
pub mod fit_cache;
pub mod inputs;
pub mod ipc_bench;
pub mod launcher;
pub mod link;
pub mod link_bench;
pub mod logging;
pub mod match_stage;
pub mod mcap_io;
pub mod node;
pub mod overload;
pub mod pair_join;
pub mod pipeline_bench;
pub mod placement;
pub mod pose_stage;
pub mod profile;
pub mod progress;
pub mod remote;
pub mod results;
pub mod rkdl_stage;
pub mod sink;
pub mod soak;
pub mod source;
pub mod spec;
pub mod stage_ctx;
pub mod stats;
pub mod supervisor;
pub mod trace;
pub mod trajectory;

//! The multi-process pipeline: stage processes over iceoryx2 tensor messages, the launcher
//! and its supervisor, profiling and benchmarks.

pub mod ipc_bench;
pub mod stats;

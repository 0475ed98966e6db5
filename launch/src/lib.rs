//! The `d3former` binary's library half: command implementations, the in-process
//! registration pipeline, and the multi-process launcher.

pub mod cmd;
pub mod exit;
pub mod fitness;
pub mod keypoint_metrics;
pub mod learned;
pub mod model;
pub mod pipeline;
pub mod registration;
pub mod train;

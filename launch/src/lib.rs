//! The `d3former` binary's library half: command implementations, the in-process
//! registration pipeline, and the multi-process launcher.

pub mod choices;
pub mod cli;
pub mod cmd;
pub mod exit;
pub mod fitness;
pub mod hints;
pub mod keypoint_metrics;
pub mod learned;
pub mod logging;
pub mod model;
pub mod pipeline;
pub mod progress;
pub mod registration;
pub mod train;

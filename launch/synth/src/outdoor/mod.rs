//! Outdoor LiDAR sweeps (the KITTI odometry analogue).

pub mod dataset;
pub mod objects;
pub mod path;
pub mod street;
pub mod vehicle;

pub use dataset::{generate_outdoor, OutdoorConfig};
pub use vehicle::{generate_sweep_pair, SweepPair};

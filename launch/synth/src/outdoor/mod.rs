//! Outdoor LiDAR sweeps (the KITTI odometry analogue).

pub mod dataset;
pub mod objects;
pub mod path;
pub mod street;
pub mod vehicle;

pub use dataset::{generate_outdoor, OutdoorConfig, OutdoorSummary};
pub use street::{build_street, Street, StreetConfig};
pub use vehicle::{generate_sweep_pair, sweep, vehicle_pose, SweepPair};

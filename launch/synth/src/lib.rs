//! Synthetic scan generator.
//!
//! - [`indoor`]: procedural apartments seen by a Kinect-like depth camera, fused
//!   into 3DMatch-style fragments (2.5 cm voxels, each in the camera frame of its
//!   first depth frame), written in the 3DMatch / 3DLoMatch benchmark layout.
//! - [`outdoor`]: procedural streets swept by a 64-beam spinning LiDAR on a
//!   driving vehicle, written in the KITTI odometry layout.
//!
//! Deterministic: every scene, fragment, frame and sweep is seeded from
//! `(seed, index)` alone ([`seed`]), so the output is byte-identical on any
//! thread count.

mod error;
mod indoor;
mod outdoor;
mod overlap;
mod preview;
mod raycast;
mod seed;
mod sensor;
mod split;
mod write;

pub use error::{Result, SynthError};
pub use indoor::{generate_indoor, generate_pair, scene_name, IndoorConfig, SynthPair};
pub use outdoor::{generate_outdoor, generate_sweep_pair, OutdoorConfig, SweepPair};
pub use overlap::{info_matrix, overlap_ratio, overlapping_points, OVERLAP_RADIUS_M};
pub use preview::top_view_png;

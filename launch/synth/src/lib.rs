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

pub mod error;
pub mod indoor;
pub mod outdoor;
pub mod overlap;
pub mod preview;
pub mod raycast;
pub mod seed;
pub mod sensor;
pub mod split;
pub mod write;

pub use error::{Result, SynthError};
pub use indoor::{generate_indoor, generate_pair, IndoorConfig, SynthPair};
pub use outdoor::{generate_outdoor, generate_sweep_pair, OutdoorConfig, SweepPair};

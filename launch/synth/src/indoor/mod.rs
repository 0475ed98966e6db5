//! Indoor RGB-D fragments (the 3DMatch / 3DLoMatch analogue).

pub mod dataset;
pub mod fragment;
pub mod furniture;
pub mod layout;
pub mod pair;
pub mod scene;
pub mod trajectory;

pub use dataset::{generate_indoor, scene_name, IndoorConfig};
pub use pair::{generate_pair, SynthPair};

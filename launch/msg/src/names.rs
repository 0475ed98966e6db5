//! The closed vocabularies a message header speaks: tensor names, element types and stage ids.
//!
//! Every id is a small integer on the wire; an id a receiver does not know is a validation
//! error, never a guess.

/// Element type of a tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum DType {
    F32 = 1,
    F64 = 2,
    U32 = 3,
    U8 = 4,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::U32 => 4,
            DType::F64 => 8,
            DType::U8 => 1,
        }
    }

    pub fn from_id(id: u8) -> Option<DType> {
        Some(match id {
            1 => DType::F32,
            2 => DType::F64,
            3 => DType::U32,
            4 => DType::U8,
            _ => return None,
        })
    }

    pub fn is_float(self) -> bool {
        matches!(self, DType::F32 | DType::F64)
    }
}

macro_rules! tensor_names {
    ($($(#[$doc:meta])* $name:ident = $id:literal, finite: $finite:literal;)*) => {
        /// What a tensor holds. The receiver checks that every id in a table is one of these.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr(u16)]
        pub enum TensorName {
            $($(#[$doc])* $name = $id,)*
        }

        impl TensorName {
            pub fn from_id(id: u16) -> Option<TensorName> {
                match id {
                    $($id => Some(TensorName::$name),)*
                    _ => None,
                }
            }

            /// Float tensors with this name must hold only finite values.
            pub fn requires_finite(self) -> bool {
                match self {
                    $(TensorName::$name => $finite,)*
                }
            }
        }
    };
}

tensor_names! {
    /// `[n, 3]` f32: a point cloud (or the points of a pyramid level `index`).
    Points = 1, finite: true;
    /// `[k, 3]` f32: keypoints a descriptor belongs to.
    Keypoints = 2, finite: true;
    /// `[k, d]` f32: per-keypoint descriptors.
    Descriptors = 3, finite: true;
    /// `[n]` f32: per-point scores (saliency, confidence).
    Scores = 4, finite: true;
    /// `[n, c]` f32: dense features (level `index`).
    Features = 5, finite: true;
    /// `[m, 3]` f32: correspondence source points.
    SrcPoints = 6, finite: true;
    /// `[m, 3]` f32: correspondence target points.
    TgtPoints = 7, finite: true;
    /// `[m]` f32: correspondence weights.
    Weights = 8, finite: true;
    /// `[m]` u32: superpoint-match index of each correspondence.
    Patch = 9, finite: false;
    /// `[4, 4]` f64 row-major: `T_target_source`.
    Transform = 10, finite: true;
    /// `[k]` f64: scalar results (inliers, rmse, ...), meaning fixed by the producing stage.
    Stats = 11, finite: true;
    /// `[n]` u8: UTF-8 error text of an error record.
    ErrorText = 12, finite: false;
    /// `[n]` u8: opaque bytes (transport benchmarks).
    Bytes = 13, finite: false;
    /// `[n, k]` u32: neighbour indices (level `index`).
    Neighbors = 14, finite: false;
    /// `[s, 3]` f32: superpoints (coarsest level).
    SuperPoints = 15, finite: true;
    /// `[s, c]` f32: superpoint features.
    SuperFeatures = 16, finite: true;
    /// `[n]` u8: UTF-8 text (JSON metadata of a stage output).
    Meta = 17, finite: false;
}

/// The stage that sent a message or that a timing entry belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum StageId {
    Source = 1,
    Describe = 2,
    Match = 3,
    Pose = 4,
    Sink = 5,
    Backbone = 6,
    Fedl = 7,
    Rkdl = 8,
    Bench = 9,
    Supervisor = 10,
    /// A link between hosts (its timing entries: publish on one host to arrival on another;
    /// their `replica` field holds the channel's index in [`LINK_CHANNELS`]).
    Link = 11,
}

/// The channels a [`StageId::Link`] timing entry can name, by index.
pub const LINK_CHANNELS: [&str; 7] = [
    "clouds", "pairs", "features", "backbone", "fedl", "corr", "results",
];

impl StageId {
    pub const ALL: [StageId; 11] = [
        StageId::Source,
        StageId::Describe,
        StageId::Match,
        StageId::Pose,
        StageId::Sink,
        StageId::Backbone,
        StageId::Fedl,
        StageId::Rkdl,
        StageId::Bench,
        StageId::Supervisor,
        StageId::Link,
    ];

    pub fn from_id(id: u32) -> Option<StageId> {
        StageId::ALL.into_iter().find(|s| *s as u32 == id)
    }

    /// The name used on the command line (`d3former stage <name>`).
    pub fn name(self) -> &'static str {
        match self {
            StageId::Source => "source",
            StageId::Describe => "describe",
            StageId::Match => "match",
            StageId::Pose => "pose",
            StageId::Sink => "sink",
            StageId::Backbone => "backbone",
            StageId::Fedl => "fedl",
            StageId::Rkdl => "rkdl",
            StageId::Bench => "bench",
            StageId::Supervisor => "supervisor",
            StageId::Link => "link",
        }
    }

    pub fn from_name(name: &str) -> Option<StageId> {
        StageId::ALL.into_iter().find(|s| s.name() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_unknown_ids_are_rejected() {
        assert_eq!(
            TensorName::from_id(TensorName::Patch as u16),
            Some(TensorName::Patch)
        );
        assert_eq!(TensorName::from_id(0), None);
        assert_eq!(TensorName::from_id(999), None);
        assert_eq!(DType::from_id(3), Some(DType::U32));
        assert_eq!(DType::from_id(9), None);
        assert_eq!(StageId::from_name("pose"), Some(StageId::Pose));
        assert_eq!(StageId::from_id(StageId::Rkdl as u32), Some(StageId::Rkdl));
        assert!(TensorName::Points.requires_finite());
        assert!(!TensorName::Bytes.requires_finite());
    }
}

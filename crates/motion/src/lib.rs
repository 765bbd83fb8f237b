//! The Orchesis motion model: skeletons, per-frame channel or position data, forward kinematics,
//! the internal world frame and a canonical joint vocabulary. It does no I/O and knows no file format.
//!
//! # Frames and units
//! Motion data is kept exactly as the source wrote it (BVH channels in source units and degrees, marker
//! positions in the source's length unit and axes) so that a re-export is lossless. Every [`Motion`]
//! records its [`SourceFrame`]: the rotation from the source axes to the Orchesis world and the length of
//! one source unit in metres. The Orchesis world is right-handed, Z up, in metres; [`Motion::world_positions`]
//! and [`Motion::world_local_transforms`] return data in that frame.

mod canonical;
mod frame;
mod model;
mod skeleton;

pub use canonical::{
    CanonicalJoint, HUMANEVA_15, JointNaming, KINECT_V2_NAMES, canonical_joints, humaneva_indices,
};
pub use frame::{Axes, SourceFrame};
pub use model::{Motion, MotionData};
pub use skeleton::{Channel, Joint, Skeleton};

/// Errors from building or evaluating a motion.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MotionError {
    /// A joint names a parent that does not come before it.
    #[error("joint {joint} (`{name}`) has parent index {parent}, which does not precede it")]
    BadParent {
        /// Index of the offending joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The parent index it gave.
        parent: usize,
    },
    /// Two joints share a name.
    #[error("joint name `{0}` occurs twice")]
    DuplicateName(String),
    /// The frame data does not have the shape the skeleton requires.
    #[error("frame data has {got} values, expected a multiple of {per_frame}")]
    BadShape {
        /// Values present.
        got: usize,
        /// Values per frame.
        per_frame: usize,
    },
    /// The frame rate is not a positive finite number.
    #[error("frame rate {0} is not positive and finite")]
    BadRate(f64),
    /// A frame index beyond the data.
    #[error("frame {frame} out of range (motion has {frames})")]
    FrameOutOfRange {
        /// Requested frame.
        frame: usize,
        /// Frames present.
        frames: usize,
    },
}

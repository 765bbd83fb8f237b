//! Mocap readers and writers over `io::Read` / `io::Write`, all producing or consuming the
//! [`motion::Motion`] model: BVH, C3D, TRC, Kinect v2 CSV, OpenPose/COCO/HALPE keypoint JSON,
//! Pose2Sim calibration TOML, the Orchesis motion JSON and MCAP with Foxglove schemas.
//!
//! Readers never trust declared sizes: every count read from a file is checked against a limit and
//! against the bytes actually present before anything is allocated for it. Errors name the line (text
//! formats) or byte offset (binary formats) and what was expected there.

pub mod bvh;
pub mod c3d;
pub mod calibration;
mod detect;
mod error;
pub mod foxglove;
pub mod json;
pub mod keypoints;
pub mod kinect;
pub mod mcap_export;
mod num;
pub mod synth;
pub mod trc;

pub use detect::MocapFormat;
pub use error::{Error, Imported, Result};

//! The body Orchesis fits and renders, and the test bench around it: body proportions and the skeleton
//! they give ([`skeleton`]), the skinned T-pose mesh and its capsule proxy ([`body`]), procedural
//! dance phrases with natural timing ([`phrases`]) and the evaluation metrics of the field ([`eval`]).
//!
//! Pure compute: no I/O, no clock. Frames and units follow the Orchesis world: right-handed, Z up,
//! metres; the body faces −Y in its rest pose, so its left is +X.

pub mod body;
pub mod estimate;
pub mod eval;
pub mod phrases;
pub mod retarget;
pub mod scene;
pub mod skeleton;

pub use skeleton::{Proportions, body_skeleton};

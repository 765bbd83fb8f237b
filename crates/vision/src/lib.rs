//! Cameras and the rasteriser (being built).

use nalgebra::Point3;

/// A tapered capsule (a "round cone"): the set of points within a radius of the segment `a`–`b`,
/// the radius varying linearly from `radius_a` at `a` to `radius_b` at `b`; world metres. The body
/// model's proxy is a list of these, and the rasteriser draws them fast at low resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// One end of the axis.
    pub a: Point3<f64>,
    /// The other end of the axis.
    pub b: Point3<f64>,
    /// Radius at `a`.
    pub radius_a: f64,
    /// Radius at `b`.
    pub radius_b: f64,
}

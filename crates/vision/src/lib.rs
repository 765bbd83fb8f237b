//! Cameras and the rasteriser: the pinhole camera with Brown–Conrady distortion and its rigs
//! ([`camera`], [`rig`]), software rendering of meshes and capsule proxies into silhouette
//! masks, depth maps, contour edges and shaded images ([`raster`]), what one camera observes of a
//! frame — foreground, edges near it and their distance fields ([`observe`](mod@observe)) — and
//! the visual hull carved from several cameras' silhouettes ([`hull`]).
//!
//! The crate owns projection maths and pixels only. It does no I/O, reads no files, keeps no clock
//! and knows nothing of skeletons or skinning: callers hand it world-space vertices (metres),
//! cameras and frames, and get images, observations or voxels back. Its uses of threads are rayon
//! over cameras in [`raster::render_views`] and [`raster::render_views_into`], over rows in
//! [`observe::Background::median`] and over voxels in [`hull::carve`].

pub mod camera;
pub mod hull;
pub mod observe;
pub mod raster;
pub mod rig;

use nalgebra::Point3;

pub use camera::{BrownConrady, Camera, NEAR_M};
pub use hull::{HullOptions, VisualHull, carve};
pub use observe::{
    Background, EdgeOptions, ForegroundOptions, Observation, ObserveOptions, edges_near_silhouette,
    foreground, observe,
};
pub use raster::{
    DepthMap, Mask, RayTable, Render, RgbImage, capsule_silhouette_into, closed_silhouette_into,
    contour, depth, depth_into, render_views, render_views_into, shade, silhouette,
    silhouette_into,
};
pub use rig::ring;

/// What can go wrong building cameras or rendering: each variant names the camera or input at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    /// A width or height of zero.
    #[error("camera `{camera}`: image size must be positive, got {width}×{height}")]
    EmptyImage {
        /// Camera name.
        camera: String,
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// A NaN or infinite number.
    #[error("camera `{camera}`: {what} has a number that is not finite")]
    NonFinite {
        /// Camera name.
        camera: String,
        /// Which part: `K`, `distortion`, `rotation` or `translation`.
        what: &'static str,
    },
    /// A focal length that is zero or negative.
    #[error(
        "camera `{camera}`: focal lengths must be positive, got fx = {fx_px} px, fy = {fy_px} px"
    )]
    NonPositiveFocal {
        /// Camera name.
        camera: String,
        /// fx, pixels.
        fx_px: f64,
        /// fy, pixels.
        fy_px: f64,
    },
    /// K is not of the form `fx 0 cx; 0 fy cy; 0 0 1`.
    #[error(
        "camera `{camera}`: K must be `fx 0 cx; 0 fy cy; 0 0 1`, got skew {skew}, K[1][0] = {k10}, \
         bottom row {bottom_row:?}"
    )]
    BadIntrinsics {
        /// Camera name.
        camera: String,
        /// K[0][1].
        skew: f64,
        /// K[1][0].
        k10: f64,
        /// K's bottom row.
        bottom_row: [f64; 3],
    },
    /// A rotation that is not orthonormal with determinant +1.
    #[error("camera `{camera}`: the rotation is not orthonormal (deviation {deviation:e})")]
    NotOrthonormal {
        /// Camera name.
        camera: String,
        /// ‖RᵀR − I‖ (or |‖q‖ − 1| for a quaternion); a determinant below zero also lands here.
        deviation: f64,
    },
    /// A fisheye (Kannala–Brandt) calibration, which this camera model does not represent.
    #[error(
        "camera `{camera}`: fisheye lenses are not supported (only Brown–Conrady k1, k2, p1, p2, k3)"
    )]
    Fisheye {
        /// Camera name.
        camera: String,
    },
    /// More distortion coefficients than k1, k2, p1, p2, k3 (OpenCV's rational or thin-prism model).
    #[error(
        "camera `{camera}`: {count} distortion coefficients; only five (k1, k2, p1, p2, k3) are supported"
    )]
    TooManyCoefficients {
        /// Camera name.
        camera: String,
        /// How many were given.
        count: usize,
    },
    /// `look_at` with the eye on the target or `up` parallel to the viewing direction.
    #[error(
        "camera `{camera}`: look_at needs an eye away from the target and `up` not along the view"
    )]
    DegenerateLookAt {
        /// Camera name.
        camera: String,
    },
    /// A rig or render parameter out of its range.
    #[error("{what} must be {expected}, got {value}")]
    BadParameter {
        /// Which parameter.
        what: &'static str,
        /// Its allowed range in words.
        expected: &'static str,
        /// The value given.
        value: f64,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but there are {vertex_count} vertices")]
    FaceIndex {
        /// Face number.
        face: usize,
        /// The out-of-range index.
        index: usize,
        /// Number of vertices given.
        vertex_count: usize,
    },
    /// A [`raster::RayTable`] built for another image size or other intrinsics than the camera's.
    #[error(
        "camera `{camera}`: the ray table was built for other intrinsics or another image size"
    )]
    RayTableMismatch {
        /// Camera name.
        camera: String,
    },
    /// Per-camera outputs whose number differs from the number of cameras.
    #[error("{outputs} outputs for {cameras} cameras")]
    ViewCount {
        /// Number of cameras.
        cameras: usize,
        /// Number of outputs.
        outputs: usize,
    },
    /// Two images that must have one size do not (a frame and its background, the frames of a
    /// median, a frame and its silhouette).
    #[error("{what} is {width}×{height} but {other} is {other_width}×{other_height}")]
    SizeMismatch {
        /// The image at fault (`frame`, `frame 3`, `silhouette`).
        what: String,
        /// Its width, pixels.
        width: u32,
        /// Its height, pixels.
        height: u32,
        /// The image it must match (`background`, `frame 0`, `frame`).
        other: &'static str,
        /// That image's width, pixels.
        other_width: u32,
        /// That image's height, pixels.
        other_height: u32,
    },
    /// An observation's working resolution that is zero or larger than the input frame.
    #[error(
        "the working size {width}×{height} must be non-zero and at most the input {input_width}×{input_height}"
    )]
    WorkingSize {
        /// Working width, pixels.
        width: u32,
        /// Working height, pixels.
        height: u32,
        /// Input width, pixels.
        input_width: u32,
        /// Input height, pixels.
        input_height: u32,
    },
    /// A silhouette mask whose size is not its camera's image size.
    #[error(
        "camera `{camera}`: the mask is {mask_width}×{mask_height} but the camera's image is {width}×{height}"
    )]
    MaskSize {
        /// Camera name.
        camera: String,
        /// The camera's image width, pixels.
        width: u32,
        /// The camera's image height, pixels.
        height: u32,
        /// The mask's width, pixels.
        mask_width: u32,
        /// The mask's height, pixels.
        mask_height: u32,
    },
    /// The distance transform refused an image (only images too large for `u32` distances).
    #[error("distance transform: {0}")]
    DistanceTransform(#[from] geometry::GeometryError),
    /// A per-vertex array whose length differs from the vertex count.
    #[error("{what}: {len} entries for {vertex_count} vertices")]
    PerVertexLength {
        /// Which array.
        what: &'static str,
        /// Its length.
        len: usize,
        /// Number of vertices.
        vertex_count: usize,
    },
}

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

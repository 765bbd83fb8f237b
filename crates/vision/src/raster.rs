//! The software rasteriser: triangle meshes into silhouette masks, depth maps, occluding-contour
//! edges and Lambert-shaded images, and tapered capsules into low-resolution silhouettes. It owns
//! the images it writes and nothing else: meshes arrive already skinned, in world metres.
//!
//! Mesh rendering projects every vertex once, with the lens distortion, and then treats each
//! triangle as straight in pixel space. Edge functions are evaluated exactly in integers on
//! vertices snapped to 1/256 px, and a pixel is covered when its centre is inside the triangle or
//! on a top-left edge (an edge whose direction is "downwards" in the sense of [`owns_edge`]), so
//! two triangles sharing an edge never both cover, nor both miss, a pixel centre on it. Triangles
//! with any vertex closer than [`NEAR_M`] to the camera plane are skipped whole rather than
//! clipped: the callers render bodies well in front of the cameras, and clipping a distorted
//! projection has no straight-edged answer anyway.

use std::cell::RefCell;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::camera::{BrownConrady, NEAR_M};
use crate::{Camera, Capsule, VisionError};

/// Sub-pixel bits of the snapped vertex coordinates.
const SUB_BITS: u32 = 8;
const SUB: f64 = (1 << SUB_BITS) as f64;
/// Projected coordinates are clamped to ±2²⁰ px before snapping, so that edge functions (products
/// of two differences of snapped coordinates) stay far inside i64. Clamping is a function of the
/// vertex alone, so shared edges stay shared and no cracks appear.
const CLAMP_PX: f64 = (1u32 << 20) as f64;
/// Marks a vertex that did not project (behind the near plane or not finite).
const INVALID: i32 = i32::MIN;

/// A binary image, one byte per pixel (0 or 1), row-major from the top-left pixel.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Mask {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl Mask {
    /// An all-zero mask.
    pub fn new(width: u32, height: u32) -> Mask {
        Mask {
            width,
            height,
            data: vec![0; width as usize * height as usize],
        }
    }

    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixels, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The values, mutable (for callers that composite or post-process an image in place).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// The pixel at column `x`, row `y`; 0 outside the image.
    pub fn get(&self, x: u32, y: u32) -> u8 {
        if x >= self.width || y >= self.height {
            return 0;
        }
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Sets the pixel at column `x`, row `y` (ignored outside the image).
    pub fn set(&mut self, x: u32, y: u32, value: bool) {
        if x < self.width && y < self.height {
            self.data[y as usize * self.width as usize + x as usize] = u8::from(value);
        }
    }

    /// Number of pixels set: the area in pixels.
    pub fn count(&self) -> usize {
        self.data.iter().map(|&v| usize::from(v)).sum()
    }

    /// Resizes to `width × height` (reallocating only when it grows) and clears to 0.
    pub fn reset(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.data.clear();
        self.data.resize(width as usize * height as usize, 0);
    }

    /// Set pixels with at least one unset 4-neighbour inside the image: the silhouette boundary.
    /// The image border does not count as outside, so a body cut by the frame has no boundary there.
    pub fn boundary(&self) -> Mask {
        let mut out = Mask::new(self.width, self.height);
        let (w, h) = (self.width, self.height);
        for y in 0..h {
            for x in 0..w {
                if self.get(x, y) == 0 {
                    continue;
                }
                let off = |dx: i64, dy: i64| {
                    let (nx, ny) = (i64::from(x) + dx, i64::from(y) + dy);
                    nx >= 0
                        && ny >= 0
                        && nx < i64::from(w)
                        && ny < i64::from(h)
                        && self.get(nx as u32, ny as u32) == 0
                };
                if off(-1, 0) || off(1, 0) || off(0, -1) || off(0, 1) {
                    out.set(x, y, true);
                }
            }
        }
        out
    }
}

/// Camera z per pixel, metres; `f32::INFINITY` where nothing was drawn.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DepthMap {
    width: u32,
    height: u32,
    data: Vec<f32>,
}

impl DepthMap {
    /// An empty depth map (all infinite).
    pub fn new(width: u32, height: u32) -> DepthMap {
        DepthMap {
            width,
            height,
            data: vec![f32::INFINITY; width as usize * height as usize],
        }
    }

    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The depths, row-major, metres.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The values, mutable (for callers that composite or post-process an image in place).
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Depth at column `x`, row `y`, metres; infinite where empty and outside the image.
    pub fn get(&self, x: u32, y: u32) -> f32 {
        if x >= self.width || y >= self.height {
            return f32::INFINITY;
        }
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Number of pixels with a finite depth.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|d| d.is_finite()).count()
    }

    /// Resizes to `width × height` and clears to infinity.
    pub fn reset(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.data.clear();
        self.data
            .resize(width as usize * height as usize, f32::INFINITY);
    }

    /// The mask of pixels with a finite depth.
    pub fn mask(&self) -> Mask {
        Mask {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|d| u8::from(d.is_finite())).collect(),
        }
    }
}

/// An 8-bit RGB image, row-major, three bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RgbImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl RgbImage {
    /// A black image.
    pub fn new(width: u32, height: u32) -> RgbImage {
        RgbImage {
            width,
            height,
            data: vec![0; 3 * width as usize * height as usize],
        }
    }

    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The bytes, `r g b` per pixel, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The values, mutable (for callers that composite or post-process an image in place).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// The colour at column `x`, row `y`; black outside the image.
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        if x >= self.width || y >= self.height {
            return [0; 3];
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A shaded rendering: colour (black background), depth and coverage of the same view.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Render {
    /// Lambert-shaded colour; black where the mask is 0.
    pub colour: RgbImage,
    /// Camera z, metres.
    pub depth: DepthMap,
    /// 1 where the mesh was drawn.
    pub mask: Mask,
}

/// A projected vertex: snapped pixel coordinates (1/256 px) for coverage, and the unsnapped pixel
/// coordinates and camera z (metres) for interpolation, which would otherwise inherit the snapping
/// error amplified by the depth slope at grazing angles.
#[derive(Debug, Clone, Copy)]
struct Vert {
    x: i32,
    y: i32,
    z: f32,
    u: f64,
    v: f64,
}

impl Vert {
    fn valid(&self) -> bool {
        self.x != INVALID
    }

    fn px(&self) -> (f64, f64) {
        (f64::from(self.x) / SUB, f64::from(self.y) / SUB)
    }
}

/// The camera unpacked into plain numbers for the per-vertex loop (a rotation matrix rather than
/// nalgebra's quaternion, which costs twice the multiplications). The visual hull projects its
/// voxels through it too.
pub(crate) struct Projector {
    r: [[f64; 3]; 3],
    t: [f64; 3],
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    lens: BrownConrady,
}

impl Projector {
    pub(crate) fn new(cam: &Camera) -> Projector {
        let m = cam.camera_from_world.rotation.to_rotation_matrix();
        let m = m.matrix();
        let t = cam.camera_from_world.translation.vector;
        Projector {
            r: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            t: [t.x, t.y, t.z],
            fx: cam.fx_px(),
            fy: cam.fy_px(),
            cx: cam.k[(0, 2)],
            cy: cam.k[(1, 2)],
            lens: cam.distortion,
        }
    }

    #[inline]
    pub(crate) fn camera(&self, p: &Point3<f64>) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * p.x + r[0][1] * p.y + r[0][2] * p.z + self.t[0],
            r[1][0] * p.x + r[1][1] * p.y + r[1][2] * p.z + self.t[1],
            r[2][0] * p.x + r[2][1] * p.y + r[2][2] * p.z + self.t[2],
        ]
    }

    /// A world direction in the camera frame.
    #[inline]
    pub(crate) fn rotate(&self, d: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2],
            r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2],
            r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2],
        ]
    }

    /// Distorted pixel coordinates of a camera-frame point, as [`Camera::project_camera`].
    #[inline]
    pub(crate) fn pixel(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        if p[2].partial_cmp(&NEAR_M) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let (x, y) = self.lens.distort_normalized(p[0] / p[2], p[1] / p[2]);
        Some((self.fx * x + self.cx, self.fy * y + self.cy))
    }

    #[inline]
    fn vert(&self, p_world: &Point3<f64>) -> Vert {
        let [x, y, z] = self.camera(p_world);
        let invalid = Vert {
            x: INVALID,
            y: INVALID,
            z: f32::INFINITY,
            u: f64::NAN,
            v: f64::NAN,
        };
        // NaN z fails this comparison too, which is what we want.
        if z.partial_cmp(&NEAR_M) != Some(std::cmp::Ordering::Greater) {
            return invalid;
        }
        let (xd, yd) = self.lens.distort_normalized(x / z, y / z);
        let u = self.fx * xd + self.cx;
        let v = self.fy * yd + self.cy;
        if !(u.is_finite() && v.is_finite()) {
            return invalid;
        }
        Vert {
            x: snap(u),
            y: snap(v),
            z: z as f32,
            u,
            v,
        }
    }

    /// Only the snapped coordinates of [`Projector::vert`] (the same values, `INVALID` alike), for
    /// the silhouette, which needs nothing else.
    #[inline]
    fn snapped(&self, p_world: &Point3<f64>) -> [i32; 2] {
        let [x, y, z] = self.camera(p_world);
        if z.partial_cmp(&NEAR_M) != Some(std::cmp::Ordering::Greater) {
            return [INVALID; 2];
        }
        let (xd, yd) = self.lens.distort_normalized(x / z, y / z);
        let u = self.fx * xd + self.cx;
        let v = self.fy * yd + self.cy;
        if !(u.is_finite() && v.is_finite()) {
            return [INVALID; 2];
        }
        [snap(u), snap(v)]
    }

    /// [`Projector::snapped`] of `N` vertices at once, lane by lane with the same operations in the
    /// same order (so the same values), branch-free so that the lanes vectorise.
    #[inline(always)]
    fn snapped_lanes<const N: usize>(&self, p: &[Point3<f64>; N]) -> [[i32; 2]; N] {
        let c = p.map(|p| self.camera(&p));
        let mut out = [[INVALID; 2]; N];
        let mut u = [0.0; N];
        let mut v = [0.0; N];
        for i in 0..N {
            let z = c[i][2];
            let (xd, yd) = self.lens.distort_normalized(c[i][0] / z, c[i][1] / z);
            u[i] = self.fx * xd + self.cx;
            v[i] = self.fy * yd + self.cy;
        }
        for i in 0..N {
            // NaN z fails the comparison too, as in `snapped`.
            if c[i][2] > NEAR_M && u[i].is_finite() && v[i].is_finite() {
                out[i] = [snap(u[i]), snap(v[i])];
            }
        }
        out
    }
}

/// A finite pixel coordinate clamped and snapped to 1/256 px, rounding halves away from zero: the
/// same as `(p.clamp(..) * SUB).round() as i32`, without the libm call (x86-64's baseline has no
/// rounding instruction). `s - trunc(s)` is exact for `|s| ≤ 2²⁸`, so the comparisons are too.
#[inline(always)]
fn snap(p: f64) -> i32 {
    let s = p.clamp(-CLAMP_PX, CLAMP_PX) * SUB;
    let t = s as i32;
    let frac = s - f64::from(t);
    t + i32::from(frac >= 0.5) - i32::from(frac <= -0.5)
}

thread_local! {
    // Snapped vertices for the silhouettes, reused likewise.
    static SNAPPED: RefCell<Vec<[i32; 2]>> = const { RefCell::new(Vec::new()) };
    // Projected vertices, reused across calls on the same thread (rayon's workers included) so that
    // a render allocates nothing once warm.
    static SCRATCH: RefCell<Vec<Vert>> = const { RefCell::new(Vec::new()) };
}

fn with_projected<R>(cam: &Camera, vertices: &[Point3<f64>], f: impl FnOnce(&[Vert]) -> R) -> R {
    SCRATCH.with_borrow_mut(|verts| {
        let proj = Projector::new(cam);
        verts.clear();
        verts.extend(vertices.iter().map(|p| proj.vert(p)));
        f(verts)
    })
}

/// Whether a triangle edge with direction `(dx, dy)` (snapped units, interior on its left in the
/// `cross > 0` sense) owns the pixel centres exactly on it. This is the sign of the edge function
/// at a sample point nudged by `(−ε, −ε²)`: antisymmetric in the direction, so of two triangles
/// sharing an edge exactly one owns it, and consistent at shared vertices too.
#[inline]
fn owns_edge(dx: i64, dy: i64) -> bool {
    dy > 0 || (dy == 0 && dx < 0)
}

/// One covered pixel: its column, row and row-major index.
#[derive(Debug, Clone, Copy)]
struct Fragment {
    x: i64,
    y: i64,
    index: usize,
}

/// Calls `emit` for every pixel centre covered by the triangle `a b c` (snapped coordinates) under
/// the top-left rule, whichever its orientation. Returns the signed doubled area (`< 0` is front
/// facing for a counter-clockwise-outward mesh: pixel y points down), 0 when degenerate.
#[inline(always)]
fn raster_triangle(
    a: Vert,
    b: Vert,
    c: Vert,
    width: i64,
    height: i64,
    mut emit: impl FnMut(Fragment),
) -> i64 {
    let (ax, ay) = (i64::from(a.x), i64::from(a.y));
    let (mut bx, mut by) = (i64::from(b.x), i64::from(b.y));
    let (mut cx, mut cy) = (i64::from(c.x), i64::from(c.y));
    let signed = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if signed == 0 {
        return 0;
    }
    if signed < 0 {
        std::mem::swap(&mut bx, &mut cx);
        std::mem::swap(&mut by, &mut cy);
    }
    // Pixel centres are at multiples of SUB; the bounding box covers those inside the hull.
    let x0 = ((ax.min(bx).min(cx) + (1 << SUB_BITS) - 1) >> SUB_BITS).max(0);
    let x1 = (ax.max(bx).max(cx) >> SUB_BITS).min(width - 1);
    let y0 = ((ay.min(by).min(cy) + (1 << SUB_BITS) - 1) >> SUB_BITS).max(0);
    let y1 = (ay.max(by).max(cy) >> SUB_BITS).min(height - 1);
    if x0 > x1 || y0 > y1 {
        return signed;
    }
    let (px0, py0) = (x0 << SUB_BITS, y0 << SUB_BITS);
    // Edge k is opposite vertex k: (b→c), (c→a), (a→b).
    let edges = [(bx, by, cx, cy), (cx, cy, ax, ay), (ax, ay, bx, by)];
    let mut row = [0i64; 3];
    let mut step_x = [0i64; 3];
    let mut step_y = [0i64; 3];
    for (k, &(fx, fy, tx, ty)) in edges.iter().enumerate() {
        let (dx, dy) = (tx - fx, ty - fy);
        let bias = if owns_edge(dx, dy) { 0 } else { -1 };
        row[k] = dx * (py0 - fy) - dy * (px0 - fx) + bias;
        step_x[k] = -dy << SUB_BITS;
        step_y[k] = dx << SUB_BITS;
    }
    for y in y0..=y1 {
        let mut e = row;
        let base = (y * width) as usize;
        for x in x0..=x1 {
            if (e[0] | e[1] | e[2]) >= 0 {
                emit(Fragment {
                    x,
                    y,
                    index: base + x as usize,
                });
            }
            e[0] += step_x[0];
            e[1] += step_x[1];
            e[2] += step_x[2];
        }
        row[0] += step_y[0];
        row[1] += step_y[1];
        row[2] += step_y[2];
    }
    signed
}

/// Sets to 1 every pixel of `data` (row-major, `width` wide) whose centre [`raster_triangle`] would
/// emit, for the triangle `a b c` in snapped coordinates (all valid). The silhouette's hot loop:
/// stores are unconditional (`|=` of the coverage bit), because at body resolution most triangles
/// span a few pixels and a branch per pixel mispredicts half the time.
///
/// A triangle whose hull spans under 4 px across and 64 px down, inside the image, is drawn as rows
/// of 4 pixel centres from the first covered column, without clamping: centres outside the hull
/// fail an edge test anyway (exactly, in integers), and its edge functions fit in i32 (differences
/// under 2¹⁴ snapped units times under 2¹⁵).
#[inline(always)]
fn fill_triangle(
    a: [i32; 2],
    b: [i32; 2],
    c: [i32; 2],
    width: i64,
    height: i64,
    cull_counter_clockwise: bool,
    data: &mut [u8],
) {
    let (ax, ay) = (i64::from(a[0]), i64::from(a[1]));
    let (mut bx, mut by) = (i64::from(b[0]), i64::from(b[1]));
    let (mut cx, mut cy) = (i64::from(c[0]), i64::from(c[1]));
    let signed = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if signed == 0 || (cull_counter_clockwise && signed > 0) {
        return;
    }
    if signed < 0 {
        std::mem::swap(&mut bx, &mut cx);
        std::mem::swap(&mut by, &mut cy);
    }
    // Pixel centres are at multiples of SUB; the bounding box covers those inside the hull.
    let (min_x, max_x) = (ax.min(bx).min(cx), ax.max(bx).max(cx));
    let (min_y, max_y) = (ay.min(by).min(cy), ay.max(by).max(cy));
    let x0 = (min_x + (1 << SUB_BITS) - 1) >> SUB_BITS;
    let x1 = max_x >> SUB_BITS;
    let y0 = (min_y + (1 << SUB_BITS) - 1) >> SUB_BITS;
    let y1 = max_y >> SUB_BITS;
    if x0 > x1 || y0 > y1 {
        return;
    }
    if max_x - min_x < 4 << SUB_BITS
        && max_y - min_y < 64 << SUB_BITS
        && x0 >= 0
        && y0 >= 0
        && x0 + 4 <= width
        && y1 < height
    {
        fill_narrow(
            [ax, ay, bx, by, cx, cy].map(|v| v as i32),
            x0,
            y0,
            y1 - y0 + 1,
            width,
            data,
        );
        return;
    }
    let (x0, x1) = (x0.max(0), x1.min(width - 1));
    let (y0, y1) = (y0.max(0), y1.min(height - 1));
    if x0 > x1 || y0 > y1 {
        return;
    }
    let (px0, py0) = (x0 << SUB_BITS, y0 << SUB_BITS);
    // Edge k is opposite vertex k: (b→c), (c→a), (a→b).
    let edges = [(bx, by, cx, cy), (cx, cy, ax, ay), (ax, ay, bx, by)];
    let mut row = [0i64; 3];
    let mut step_x = [0i64; 3];
    let mut step_y = [0i64; 3];
    for (k, &(fx, fy, tx, ty)) in edges.iter().enumerate() {
        let (dx, dy) = (tx - fx, ty - fy);
        let bias = if owns_edge(dx, dy) { 0 } else { -1 };
        row[k] = dx * (py0 - fy) - dy * (px0 - fx) + bias;
        step_x[k] = -dy << SUB_BITS;
        step_y[k] = dx << SUB_BITS;
    }
    for y in y0..=y1 {
        let mut e = row;
        let base = (y * width) as usize;
        let row_px = &mut data[base + x0 as usize..=base + x1 as usize];
        for px in row_px {
            *px |= u8::from((e[0] | e[1] | e[2]) >= 0);
            e[0] += step_x[0];
            e[1] += step_x[1];
            e[2] += step_x[2];
        }
        row[0] += step_y[0];
        row[1] += step_y[1];
        row[2] += step_y[2];
    }
}

/// The narrow-triangle path of [`fill_triangle`]: `v` is the counter-clockwise triangle `[ax, ay,
/// bx, by, cx, cy]`, drawn as `rows` rows of 4 pixel centres from `(x0, y0)`, all inside the image.
#[inline(always)]
fn fill_narrow(v: [i32; 6], x0: i64, y0: i64, rows: i64, width: i64, data: &mut [u8]) {
    let [ax, ay, bx, by, cx, cy] = v;
    let (px0, py0) = ((x0 as i32) << SUB_BITS, (y0 as i32) << SUB_BITS);
    let edges = [(bx, by, cx, cy), (cx, cy, ax, ay), (ax, ay, bx, by)];
    // Edge k at the 4 centres of the current row, and its step to the next row.
    let mut e = [[0i32; 4]; 3];
    let mut step_y = [0i32; 3];
    for (k, &(fx, fy, tx, ty)) in edges.iter().enumerate() {
        let (dx, dy) = (tx - fx, ty - fy);
        let bias = if dy > 0 || (dy == 0 && dx < 0) { 0 } else { -1 };
        let start = dx * (py0 - fy) - dy * (px0 - fx) + bias;
        let step_x = -dy << SUB_BITS;
        e[k] = [
            start,
            start + step_x,
            start + 2 * step_x,
            start + 3 * step_x,
        ];
        step_y[k] = dx << SUB_BITS;
    }
    let mut at = (y0 * width + x0) as usize;
    for _ in 0..rows {
        let mut bits = [0u8; 4];
        for (i, b) in bits.iter_mut().enumerate() {
            *b = u8::from((e[0][i] | e[1][i] | e[2][i]) >= 0);
        }
        let px: &mut [u8; 4] = (&mut data[at..at + 4]).try_into().expect("4 bytes");
        *px = (u32::from_le_bytes(*px) | u32::from_le_bytes(bits)).to_le_bytes();
        for (ek, &sk) in e.iter_mut().zip(&step_y) {
            for v in ek {
                *v += sk;
            }
        }
        at += width as usize;
    }
}

fn face_index_error(face: usize, f: &[usize; 3], vertex_count: usize) -> VisionError {
    VisionError::FaceIndex {
        face,
        index: f.iter().copied().max().unwrap_or(0),
        vertex_count,
    }
}

/// Rasterises every face whose vertices all projected, checking indices on the way: `setup(face,
/// a, b, c)` once per triangle (`None` skips it), then `emit(face, &setup, fragment)` per covered
/// pixel.
fn raster_mesh<S>(
    verts: &[Vert],
    faces: &[[usize; 3]],
    width: u32,
    height: u32,
    mut setup: impl FnMut(usize, &Vert, &Vert, &Vert) -> Option<S>,
    mut emit: impl FnMut(usize, &S, Fragment),
) -> Result<(), VisionError> {
    let (w, h) = (i64::from(width), i64::from(height));
    for (fi, f) in faces.iter().enumerate() {
        let (Some(&a), Some(&b), Some(&c)) = (verts.get(f[0]), verts.get(f[1]), verts.get(f[2]))
        else {
            return Err(face_index_error(fi, f, verts.len()));
        };
        if !(a.valid() && b.valid() && c.valid()) {
            continue;
        }
        let Some(state) = setup(fi, &a, &b, &c) else {
            continue;
        };
        raster_triangle(a, b, c, w, h, |frag| emit(fi, &state, frag));
    }
    Ok(())
}

/// Draws the silhouette of a mesh (world metres; both faces count) into `out`, which is resized to
/// the camera's image and cleared first. Allocates nothing once warm.
pub fn silhouette_into(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
    out: &mut Mask,
) -> Result<(), VisionError> {
    fill_mesh(cam, vertices, faces, false, out)
}

/// [`silhouette_into`] for a closed, consistently oriented mesh (every edge shared by two faces
/// that traverse it in opposite directions), at about half the cost: it draws only the triangles
/// of one pixel-space orientation. On a closed surface every viewing ray crosses it as often
/// inwards as outwards, and the tie rule keeps that exact per pixel centre, so the result is the
/// same mask whichever way the mesh is oriented. On an open mesh it misses the parts seen only
/// from one side.
pub fn closed_silhouette_into(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
    out: &mut Mask,
) -> Result<(), VisionError> {
    fill_mesh(cam, vertices, faces, true, out)
}

fn fill_mesh(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
    cull: bool,
    out: &mut Mask,
) -> Result<(), VisionError> {
    out.reset(cam.width, cam.height);
    let data = &mut out.data;
    SNAPPED.with_borrow_mut(|verts| {
        let proj = Projector::new(cam);
        verts.clear();
        let chunks = vertices.chunks_exact(8);
        let rest = chunks.remainder();
        for chunk in chunks {
            let chunk: &[Point3<f64>; 8] = chunk.try_into().expect("8 vertices");
            verts.extend(proj.snapped_lanes(chunk));
        }
        verts.extend(rest.iter().map(|p| proj.snapped(p)));
        let (w, h) = (i64::from(cam.width), i64::from(cam.height));
        for (fi, f) in faces.iter().enumerate() {
            let (Some(&a), Some(&b), Some(&c)) =
                (verts.get(f[0]), verts.get(f[1]), verts.get(f[2]))
            else {
                return Err(face_index_error(fi, f, verts.len()));
            };
            if a[0] != INVALID && b[0] != INVALID && c[0] != INVALID {
                fill_triangle(a, b, c, w, h, cull, data);
            }
        }
        Ok(())
    })
}

/// The silhouette of a mesh as a new mask (see [`silhouette_into`]).
pub fn silhouette(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
) -> Result<Mask, VisionError> {
    let mut out = Mask::default();
    silhouette_into(cam, vertices, faces, &mut out)?;
    Ok(out)
}

/// How many front-facing and back-facing triangles (by pixel-space orientation) cover each pixel;
/// the no-cracks tests check these, and nothing else needs them.
#[doc(hidden)]
pub fn coverage_counts(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
) -> Result<(Vec<u16>, Vec<u16>), VisionError> {
    let n = cam.width as usize * cam.height as usize;
    let (mut front, mut back) = (vec![0u16; n], vec![0u16; n]);
    let (w, h) = (i64::from(cam.width), i64::from(cam.height));
    with_projected(cam, vertices, |verts| {
        for f in faces {
            let (Some(&a), Some(&b), Some(&c)) =
                (verts.get(f[0]), verts.get(f[1]), verts.get(f[2]))
            else {
                return Err(VisionError::FaceIndex {
                    face: 0,
                    index: f[0].max(f[1]).max(f[2]),
                    vertex_count: verts.len(),
                });
            };
            if !(a.valid() && b.valid() && c.valid()) {
                continue;
            }
            let signed = (i64::from(b.x) - i64::from(a.x)) * (i64::from(c.y) - i64::from(a.y))
                - (i64::from(b.y) - i64::from(a.y)) * (i64::from(c.x) - i64::from(a.x));
            let counts = if signed < 0 { &mut front } else { &mut back };
            raster_triangle(a, b, c, w, h, |frag| counts[frag.index] += 1);
        }
        Ok(())
    })?;
    Ok((front, back))
}

/// A triangle's perspective-correct vertex weights as affine functions of the pixel position: for
/// a pinhole, `λₖ/zₖ` (screen barycentric over depth) is affine in screen space, its sum is `1/z`,
/// and `λₖ/zₖ` normalised by the sum interpolates attributes correctly in 3D.
struct Planes {
    origin: (f64, f64),
    /// Per vertex: value at `origin`, slope in u, slope in v.
    l: [[f64; 3]; 3],
}

impl Planes {
    fn new(a: &Vert, b: &Vert, c: &Vert) -> Option<Planes> {
        let (mut p, mut q, mut r) = ((a.u, a.v), (b.u, b.v), (c.u, c.v));
        let det = |p: (f64, f64), q: (f64, f64), r: (f64, f64)| {
            (q.0 - p.0) * (r.1 - p.1) - (q.1 - p.1) * (r.0 - p.0)
        };
        let mut d = det(p, q, r);
        // The snapped triangle has area (else it would not be drawn); if the unsnapped one is too
        // thin to invert, interpolate over the snapped one instead.
        if d.abs() <= 1e-12 || !d.is_finite() {
            (p, q, r) = (a.px(), b.px(), c.px());
            d = det(p, q, r);
            if d == 0.0 {
                return None;
            }
        }
        let z = [a.z, b.z, c.z].map(|z| 1.0 / f64::from(z));
        let mut l = [[0.0; 3]; 3];
        for (k, plane) in l.iter_mut().enumerate() {
            let val = |i: usize| if i == k { z[k] } else { 0.0 };
            let (d1, d2) = (val(1) - val(0), val(2) - val(0));
            *plane = [
                val(0),
                (d1 * (r.1 - p.1) - d2 * (q.1 - p.1)) / d,
                (d2 * (q.0 - p.0) - d1 * (r.0 - p.0)) / d,
            ];
        }
        Some(Planes { origin: p, l })
    }

    /// `λₖ/zₖ` at the centre of pixel `(x, y)`, clamped at 0 for centres just outside the
    /// unsnapped triangle.
    #[inline]
    fn weights(&self, frag: &Fragment) -> [f64; 3] {
        let (du, dv) = (frag.x as f64 - self.origin.0, frag.y as f64 - self.origin.1);
        self.l.map(|[c, a, b]| (c + a * du + b * dv).max(0.0))
    }
}

/// Z-buffers a mesh into `out` (resized and cleared first): the camera z (metres) of the nearest
/// surface at each pixel centre, interpolated perspective-correctly.
pub fn depth_into(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
    out: &mut DepthMap,
) -> Result<(), VisionError> {
    out.reset(cam.width, cam.height);
    let data = &mut out.data;
    with_projected(cam, vertices, |verts| {
        raster_mesh(
            verts,
            faces,
            cam.width,
            cam.height,
            |_, a, b, c| Planes::new(a, b, c),
            |_, planes, frag| {
                let [l0, l1, l2] = planes.weights(&frag);
                let z = (1.0 / (l0 + l1 + l2)) as f32;
                let d = &mut data[frag.index];
                if z < *d {
                    *d = z;
                }
            },
        )
    })
}

/// The depth map of a mesh as a new image (see [`depth_into`]).
pub fn depth(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
) -> Result<DepthMap, VisionError> {
    let mut out = DepthMap::default();
    depth_into(cam, vertices, faces, &mut out)?;
    Ok(out)
}

/// Whether each face faces the camera centre (counter-clockwise faces, outward normals).
fn facing(cam: &Camera, vertices: &[Point3<f64>], faces: &[[usize; 3]]) -> Vec<bool> {
    let c = cam.centre_world();
    faces
        .iter()
        .map(|f| {
            let [a, b, d] = f.map(|i| vertices[i]);
            (b - a).cross(&(d - a)).dot(&(c - a)) > 0.0
        })
        .collect()
}

fn check_faces(vertex_count: usize, faces: &[[usize; 3]]) -> Result<(), VisionError> {
    for (face, f) in faces.iter().enumerate() {
        if let Some(&index) = f.iter().find(|&&i| i >= vertex_count) {
            return Err(VisionError::FaceIndex {
                face,
                index,
                vertex_count,
            });
        }
    }
    Ok(())
}

/// Occluding-contour edges and the silhouette boundary of a mesh, as a mask.
///
/// Contour edges are mesh edges shared by a front-facing and a back-facing triangle (with respect
/// to the camera centre), drawn as 1-pixel lines between their projected ends. A line pixel is kept
/// where the edge is not hidden: where its depth is at most the largest z-buffer depth in the 3×3
/// neighbourhood, plus 1 mm and 0.1 %. The neighbourhood matters because an occluding contour sits
/// where the depth jumps: the pixel centre itself often sees the nearer side of the very surface
/// the edge bounds, while a neighbour sees past it. The silhouette boundary (see
/// [`Mask::boundary`]) is added on top.
pub fn contour(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
) -> Result<Mask, VisionError> {
    check_faces(vertices.len(), faces)?;
    let depth = depth(cam, vertices, faces)?;
    let mut out = depth.mask().boundary();
    let front = facing(cam, vertices, faces);
    // Undirected edges with the face that uses them, sorted so that the two uses of an edge meet.
    let mut edges: Vec<(usize, usize, usize)> = faces
        .iter()
        .enumerate()
        .flat_map(|(fi, f)| {
            (0..3).map(move |k| (f[k].min(f[(k + 1) % 3]), f[k].max(f[(k + 1) % 3]), fi))
        })
        .collect();
    edges.sort_unstable();
    let proj = Projector::new(cam);
    let (w, h) = (i64::from(cam.width), i64::from(cam.height));
    for pair in edges.windows(2) {
        let ((a0, b0, f0), (a1, b1, f1)) = (pair[0], pair[1]);
        if (a0, b0) != (a1, b1) || front[f0] == front[f1] {
            continue;
        }
        let (va, vb) = (proj.vert(&vertices[a0]), proj.vert(&vertices[b0]));
        if !(va.valid() && vb.valid()) {
            continue;
        }
        let ((ua, wa), (ub, wb)) = (va.px(), vb.px());
        let steps = (ub - ua).abs().max((wb - wa).abs()).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (
                (ua + t * (ub - ua)).round() as i64,
                (wa + t * (wb - wa)).round() as i64,
            );
            if x < 0 || y < 0 || x >= w || y >= h {
                continue;
            }
            let z = 1.0 / ((1.0 - t) / f64::from(va.z) + t / f64::from(vb.z));
            let mut deepest = 0.0f64;
            for ny in (y - 1).max(0)..=(y + 1).min(h - 1) {
                for nx in (x - 1).max(0)..=(x + 1).min(w - 1) {
                    deepest = deepest.max(f64::from(depth.get(nx as u32, ny as u32)));
                }
            }
            if z <= deepest * 1.001 + 1e-3 {
                out.set(x as u32, y as u32, true);
            }
        }
    }
    Ok(out)
}

/// Area-weighted vertex normals (unit; zero for unused vertices).
fn vertex_normals(vertices: &[Point3<f64>], faces: &[[usize; 3]]) -> Vec<Vector3<f64>> {
    let mut n = vec![Vector3::zeros(); vertices.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| vertices[i]);
        let face_n = (b - a).cross(&(c - a));
        for &i in f {
            n[i] += face_n;
        }
    }
    for v in &mut n {
        *v = v.try_normalize(1e-300).unwrap_or_else(Vector3::zeros);
    }
    n
}

/// A Lambert-shaded, z-buffered rendering of a mesh with per-vertex colours (linear 0–1 RGB).
///
/// Normals are the area-weighted vertex normals of counter-clockwise faces, interpolated
/// perspective-correctly with the colours and renormalised per pixel; faces seen from behind are
/// lit on their visible side. `light_dir_world` points *towards* the light; the intensity is
/// `ambient + (1 − ambient)·max(0, n·l)`. The background is black with mask 0, for the caller to
/// composite.
pub fn shade(
    cam: &Camera,
    vertices: &[Point3<f64>],
    faces: &[[usize; 3]],
    vertex_rgb: &[[f32; 3]],
    light_dir_world: Vector3<f64>,
    ambient: f32,
) -> Result<Render, VisionError> {
    if vertex_rgb.len() != vertices.len() {
        return Err(VisionError::PerVertexLength {
            what: "vertex_rgb",
            len: vertex_rgb.len(),
            vertex_count: vertices.len(),
        });
    }
    check_faces(vertices.len(), faces)?;
    let light = light_dir_world
        .try_normalize(1e-300)
        .unwrap_or_else(Vector3::zeros);
    let normals = vertex_normals(vertices, faces);
    let front = facing(cam, vertices, faces);
    let (w, h) = (cam.width, cam.height);
    let mut render = Render {
        colour: RgbImage::new(w, h),
        depth: DepthMap::new(w, h),
        mask: Mask::new(w, h),
    };
    let ambient = f64::from(ambient.clamp(0.0, 1.0));
    with_projected(cam, vertices, |verts| {
        raster_mesh(
            verts,
            faces,
            w,
            h,
            |_, a, b, c| Planes::new(a, b, c),
            |fi, planes, frag| {
                let f = faces[fi];
                let lam = planes.weights(&frag);
                let sum: f64 = lam.iter().sum();
                let d = (1.0 / sum) as f32;
                if d >= render.depth.data[frag.index] {
                    return;
                }
                render.depth.data[frag.index] = d;
                render.mask.data[frag.index] = 1;
                let mut n = Vector3::zeros();
                let mut rgb = [0.0f64; 3];
                for k in 0..3 {
                    let l = lam[k] / sum;
                    n += normals[f[k]] * l;
                    for (ch, value) in rgb.iter_mut().enumerate() {
                        *value += l * f64::from(vertex_rgb[f[k]][ch]);
                    }
                }
                let n = n.try_normalize(1e-300).unwrap_or_else(Vector3::zeros);
                let n = if front[fi] { n } else { -n };
                let intensity = ambient + (1.0 - ambient) * n.dot(&light).max(0.0);
                let i3 = 3 * frag.index;
                for (byte, value) in render.colour.data[i3..i3 + 3].iter_mut().zip(rgb) {
                    *byte = (255.0 * (value * intensity).clamp(0.0, 1.0)).round() as u8;
                }
            },
        )
    })?;
    Ok(render)
}

/// The viewing ray of every pixel centre of one camera's image (through the lens distortion), in
/// the camera frame, built once per camera and reused by [`capsule_silhouette_into`].
///
/// Directions are unit vectors stored as separate f32 arrays, so the per-pixel capsule test runs
/// over contiguous memory. It also keeps, per column and per row, the range of ideal normalised
/// coordinates its pixels see, which turns a capsule's ideal bounding box into a pixel box that is
/// conservative under any lens whose undistortion keeps rows and columns in order.
#[derive(Debug, Clone, PartialEq)]
pub struct RayTable {
    width: u32,
    height: u32,
    k: nalgebra::Matrix3<f64>,
    lens: BrownConrady,
    dx: Vec<f32>,
    dy: Vec<f32>,
    dz: Vec<f32>,
    /// Per column, the largest ideal x' = X/Z of it and all columns left of it.
    col_hi: Vec<f64>,
    /// Per column, the smallest ideal x' of it and all columns right of it.
    col_lo: Vec<f64>,
    row_hi: Vec<f64>,
    row_lo: Vec<f64>,
}

impl RayTable {
    /// The table for `cam`'s intrinsics, distortion and image size (its pose does not matter).
    pub fn new(cam: &Camera) -> RayTable {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let n = w * h;
        let (mut dx, mut dy, mut dz) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut col_max = vec![f64::NEG_INFINITY; w];
        let mut col_min = vec![f64::INFINITY; w];
        let mut row_max = vec![f64::NEG_INFINITY; h];
        let mut row_min = vec![f64::INFINITY; h];
        for y in 0..h {
            for x in 0..w {
                let (xd, yd) = cam.normalized_from_pixel(nalgebra::Point2::new(x as f64, y as f64));
                let (xu, yu) = cam.distortion.undistort_normalized(xd, yd);
                let norm = (xu * xu + yu * yu + 1.0).sqrt();
                let i = y * w + x;
                dx[i] = (xu / norm) as f32;
                dy[i] = (yu / norm) as f32;
                dz[i] = (1.0 / norm) as f32;
                col_max[x] = col_max[x].max(xu);
                col_min[x] = col_min[x].min(xu);
                row_max[y] = row_max[y].max(yu);
                row_min[y] = row_min[y].min(yu);
            }
        }
        // Running envelopes make both sequences non-decreasing, so a binary search finds the first
        // column that can see x' ≥ X0 and the last that can see x' ≤ X1.
        let prefix_max = |v: Vec<f64>| {
            let mut m = f64::NEG_INFINITY;
            v.into_iter()
                .map(|x| {
                    m = m.max(x);
                    m
                })
                .collect::<Vec<_>>()
        };
        let suffix_min = |v: Vec<f64>| {
            let mut m = f64::INFINITY;
            let mut out: Vec<f64> = v
                .into_iter()
                .rev()
                .map(|x| {
                    m = m.min(x);
                    m
                })
                .collect();
            out.reverse();
            out
        };
        RayTable {
            width: cam.width,
            height: cam.height,
            k: cam.k,
            lens: cam.distortion,
            dx,
            dy,
            dz,
            col_hi: prefix_max(col_max),
            col_lo: suffix_min(col_min),
            row_hi: prefix_max(row_max),
            row_lo: suffix_min(row_min),
        }
    }

    /// Whether the table was built for this camera's image size, K and distortion.
    pub fn fits(&self, cam: &Camera) -> bool {
        self.width == cam.width
            && self.height == cam.height
            && self.k == cam.k
            && self.lens == cam.distortion
    }

    /// The pixel range `[first, last]` of columns (or rows) that can see ideal coordinates in
    /// `[lo, hi]`, or `None` when none can.
    fn span(lo_env: &[f64], hi_env: &[f64], lo: f64, hi: f64) -> Option<(usize, usize)> {
        let first = hi_env.partition_point(|&v| v < lo);
        let end = lo_env.partition_point(|&v| v <= hi);
        (first < end).then(|| (first, end - 1))
    }
}

/// The range of ideal normalised coordinate `s/z` covered by a sphere at `(s, z)` (in one axis and
/// depth) with radius `r`, for `z > r`: the two tangent planes through the camera centre.
fn sphere_extent(s: f64, z: f64, r: f64) -> (f64, f64) {
    let tan_phi = s / z;
    let tan_delta = r / (s * s + z * z - r * r).max(1e-300).sqrt();
    (
        (tan_phi - tan_delta) / (1.0 + tan_phi * tan_delta),
        (tan_phi + tan_delta) / (1.0 - tan_phi * tan_delta),
    )
}

/// Draws tapered capsules into `out` (resized to the camera's image and cleared first): a pixel is
/// set when its viewing ray, through the lens distortion, passes within the capsule's radius of its
/// axis at some point of the axis, an exact test for the round cone (the union of the spheres along
/// the axis, whose radius varies linearly).
///
/// Along the ray `t ↦ t·d` the condition "the line comes within `r(s)` of the axis point `c(s)`" is
/// a quadratic inequality in `s ∈ [0, 1]` whose coefficients need only two dot products per pixel.
/// Only pixels in the capsule's conservative bounding box are tested. Capsules with a negative or
/// non-finite radius, or that reach closer than [`NEAR_M`] to the camera plane, are skipped.
pub fn capsule_silhouette_into(
    cam: &Camera,
    rays: &RayTable,
    capsules: &[Capsule],
    out: &mut Mask,
) -> Result<(), VisionError> {
    capsule_silhouette_box_into(cam, rays, capsules, out).map(|_| ())
}

/// [`capsule_silhouette_into`], also returning the pixel box `[x0, y0, x1, y1]` (inclusive) that
/// holds every pixel it set, or `None` when it set none for sure (no capsule in view). A caller
/// that scans the mask afterwards (a cost comparing it with an observation) can scan the box only.
pub fn capsule_silhouette_box_into(
    cam: &Camera,
    rays: &RayTable,
    capsules: &[Capsule],
    out: &mut Mask,
) -> Result<Option<[usize; 4]>, VisionError> {
    let mut bounds: Option<[usize; 4]> = None;
    if !rays.fits(cam) {
        return Err(VisionError::RayTableMismatch {
            camera: cam.name.clone(),
        });
    }
    out.reset(cam.width, cam.height);
    let proj = Projector::new(cam);
    let w = cam.width as usize;
    for cap in capsules {
        let (ra, rb) = (cap.radius_a, cap.radius_b);
        if !(ra >= 0.0 && rb >= 0.0 && ra.is_finite() && rb.is_finite()) {
            continue;
        }
        let a = proj.camera(&cap.a);
        let b = proj.camera(&cap.b);
        if !(a[2] - ra > NEAR_M && b[2] - rb > NEAR_M) {
            continue;
        }
        let (ax_lo, ax_hi) = sphere_extent(a[0], a[2], ra);
        let (bx_lo, bx_hi) = sphere_extent(b[0], b[2], rb);
        let (ay_lo, ay_hi) = sphere_extent(a[1], a[2], ra);
        let (by_lo, by_hi) = sphere_extent(b[1], b[2], rb);
        // A little slack for the f32 rays: the box must never cut a pixel the test would accept.
        let slack = 1e-6;
        let Some((x0, x1)) = RayTable::span(
            &rays.col_lo,
            &rays.col_hi,
            ax_lo.min(bx_lo) - slack,
            ax_hi.max(bx_hi) + slack,
        ) else {
            continue;
        };
        let Some((y0, y1)) = RayTable::span(
            &rays.row_lo,
            &rays.row_hi,
            ay_lo.min(by_lo) - slack,
            ay_hi.max(by_hi) + slack,
        ) else {
            continue;
        };
        bounds = Some(match bounds {
            None => [x0, y0, x1, y1],
            Some(b) => [b[0].min(x0), b[1].min(y0), b[2].max(x1), b[3].max(y1)],
        });
        let wv = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let dr = rb - ra;
        let aa = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2] - ra * ra) as f32;
        let ww = (wv[0] * wv[0] + wv[1] * wv[1] + wv[2] * wv[2] - dr * dr) as f32;
        let aw = (a[0] * wv[0] + a[1] * wv[1] + a[2] * wv[2] - ra * dr) as f32;
        let a32 = a.map(|v| v as f32);
        let w32 = wv.map(|v| v as f32);
        for y in y0..=y1 {
            let row = y * w;
            let range = row + x0..row + x1 + 1;
            let dxs = &rays.dx[range.clone()];
            let dys = &rays.dy[range.clone()];
            let dzs = &rays.dz[range.clone()];
            let outs = &mut out.data[range];
            for (((o, &dx), &dy), &dz) in outs.iter_mut().zip(dxs).zip(dys).zip(dzs) {
                let alpha = a32[0] * dx + a32[1] * dy + a32[2] * dz;
                let beta = w32[0] * dx + w32[1] * dy + w32[2] * dz;
                // g(s) = g0 + 2·bh·s + qa·s², with g ≤ 0 where the ray meets sphere s.
                let g0 = aa - alpha * alpha;
                let qa = ww - beta * beta;
                let bh = aw - alpha * beta;
                let g1 = g0 + qa + 2.0 * bh;
                let interior = qa > 0.0 && bh < 0.0 && -bh < qa && g0 * qa <= bh * bh;
                let hit = g0 <= 0.0 || g1 <= 0.0 || interior;
                *o |= u8::from(hit);
            }
        }
    }
    Ok(bounds)
}

/// Runs `f` on every camera in parallel (rayon) and collects the results in camera order.
pub fn render_views<T: Send>(cams: &[Camera], f: impl Fn(&Camera) -> T + Sync) -> Vec<T> {
    // By reference: rayon's `map` wants a `Send` function, and `&F` is `Send` because `F` is `Sync`.
    let f = &f;
    cams.par_iter().map(f).collect()
}

/// Runs `f(camera, output)` on every camera and its own reusable output in parallel (rayon);
/// the first error wins. `outputs` must have one entry per camera.
pub fn render_views_into<T: Send>(
    cams: &[Camera],
    outputs: &mut [T],
    f: impl Fn(&Camera, &mut T) -> Result<(), VisionError> + Sync,
) -> Result<(), VisionError> {
    if cams.len() != outputs.len() {
        return Err(VisionError::ViewCount {
            cameras: cams.len(),
            outputs: outputs.len(),
        });
    }
    cams.par_iter()
        .zip(outputs.par_iter_mut())
        .try_for_each(|(cam, out)| f(cam, out))
}

#[cfg(test)]
#[path = "raster_tests.rs"]
mod tests;

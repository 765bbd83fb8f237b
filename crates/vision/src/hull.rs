//! The visual hull: the voxels of a world box whose centres project onto the foreground of every
//! camera that sees them, carved coarse to fine from silhouette masks. It owns the voxel grid and
//! the queries on it (volume, centroid, surface, a smooth inside/outside field); it does not make
//! the masks ([`crate::observe`](mod@crate::observe) does) and knows nothing of bodies.
//!
//! The result is exactly that of testing every finest voxel's centre: a voxel is occupied when its
//! centre's pixel (the pixel whose area holds the projection, [`crate::camera`]'s convention) is
//! foreground in every camera where that pixel lies in the image, and at least
//! [`HullOptions::min_views`] cameras see it. The coarse levels only skip work: a node is dropped
//! when some camera sees all its voxel centres on background (or too few cameras can see any), and
//! filled whole when every camera that may see them sees only foreground — both decided from the
//! pixel bounding box of the projected corners of the box of its centres, with a summed-area table
//! per mask so that each decision costs eight projections and four look-ups per camera. That box
//! holds every centre's projection for a pinhole (projection keeps convexity); with lens distortion
//! a half-pixel margin covers the bending of the box's edges, which is far smaller at voxel sizes.

use nalgebra::Point3;
use rayon::prelude::*;

use crate::raster::Projector;
use crate::{Camera, Mask, VisionError};

/// Largest number of finest voxels a hull may have (a 640 × 640 × 640 grid).
const MAX_VOXELS: f64 = (1u64 << 28) as f64;

/// What to carve: the world box, the finest voxel, the coarse-to-fine depth and the views needed.
#[derive(Debug, Clone, PartialEq)]
pub struct HullOptions {
    /// Lowest corner of the world box, metres (world Z up).
    pub lo: [f64; 3],
    /// Highest corner of the world box, metres. The grid starts at `lo` and has
    /// `⌈(hi − lo) / voxel_m⌉` voxels along each axis, so it may end a little past `hi`.
    pub hi: [f64; 3],
    /// Edge of the finest voxels, metres.
    pub voxel_m: f64,
    /// Coarse-to-fine levels, at least 1 (1: test every finest voxel). The coarsest voxel edge is
    /// `voxel_m · 2^(levels − 1)`.
    pub levels: u32,
    /// Voxels seen by fewer cameras than this are empty; at least 1, and values above the number of
    /// cameras mean all of them (the default, `usize::MAX`).
    pub min_views: usize,
}

impl Default for HullOptions {
    /// A 2 m × 2 m × 2.2 m box standing on the floor around the world origin, 2 cm voxels, three
    /// levels (8 cm at the coarsest), every camera must see a voxel.
    fn default() -> Self {
        HullOptions {
            lo: [-1.0, -1.0, 0.0],
            hi: [1.0, 1.0, 2.2],
            voxel_m: 0.02,
            levels: 3,
            min_views: usize::MAX,
        }
    }
}

/// An occupancy grid at the finest level: voxel `(i, j, k)` is the cube from
/// `origin + voxel_m·(i, j, k)` to `origin + voxel_m·(i + 1, j + 1, k + 1)`, world metres.
#[derive(Debug, Clone, PartialEq)]
pub struct VisualHull {
    origin: Point3<f64>,
    voxel_m: f64,
    dims: [usize; 3],
    occupied: Vec<bool>,
    /// Linear indices (`i + nx·(j + ny·k)`) of the occupied voxels, ascending.
    indices: Vec<u32>,
}

impl VisualHull {
    /// Edge of a voxel, metres.
    pub fn voxel_m(&self) -> f64 {
        self.voxel_m
    }

    /// Voxels along x, y and z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The corner of voxel `(0, 0, 0)`, world metres.
    pub fn origin(&self) -> Point3<f64> {
        self.origin
    }

    /// Whether voxel `(i, j, k)` is occupied; `false` outside the grid.
    pub fn is_occupied(&self, i: usize, j: usize, k: usize) -> bool {
        let [nx, ny, nz] = self.dims;
        i < nx && j < ny && k < nz && self.occupied[i + nx * (j + ny * k)]
    }

    /// Number of occupied voxels.
    pub fn occupied_count(&self) -> usize {
        self.indices.len()
    }

    /// Volume of the occupied voxels, cubic metres.
    pub fn volume_m3(&self) -> f64 {
        self.indices.len() as f64 * self.voxel_m.powi(3)
    }

    /// The centre of voxel `(i, j, k)`, world metres (also for indices outside the grid).
    pub fn voxel_centre(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
        let at = |o: f64, n: usize| o + (n as f64 + 0.5) * self.voxel_m;
        Point3::new(
            at(self.origin.x, i),
            at(self.origin.y, j),
            at(self.origin.z, k),
        )
    }

    /// `(i, j, k)` of a linear index.
    fn ijk(&self, index: u32) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        let n = index as usize;
        [n % nx, (n / nx) % ny, n / (nx * ny)]
    }

    /// Mean of the occupied voxels' centres, world metres; `None` for an empty hull.
    pub fn centroid(&self) -> Option<Point3<f64>> {
        if self.indices.is_empty() {
            return None;
        }
        let mut sum = [0.0f64; 3];
        for &n in &self.indices {
            let [i, j, k] = self.ijk(n);
            for (s, v) in sum.iter_mut().zip([i, j, k]) {
                *s += v as f64;
            }
        }
        let count = self.indices.len() as f64;
        let at = |o: f64, s: f64| o + (s / count + 0.5) * self.voxel_m;
        Some(Point3::new(
            at(self.origin.x, sum[0]),
            at(self.origin.y, sum[1]),
            at(self.origin.z, sum[2]),
        ))
    }

    /// Centres of the occupied voxels, world metres, in ascending index order (x fastest).
    pub fn occupied_points(&self) -> Vec<Point3<f64>> {
        self.indices
            .iter()
            .map(|&n| {
                let [i, j, k] = self.ijk(n);
                self.voxel_centre(i, j, k)
            })
            .collect()
    }

    /// Centres of the occupied voxels with at least one empty 6-neighbour or on the grid border,
    /// world metres, in ascending index order (x fastest).
    pub fn surface_points(&self) -> Vec<Point3<f64>> {
        let [nx, ny, nz] = self.dims;
        self.indices
            .iter()
            .filter_map(|&n| {
                let [i, j, k] = self.ijk(n);
                let border =
                    i == 0 || j == 0 || k == 0 || i + 1 == nx || j + 1 == ny || k + 1 == nz;
                let exposed = border
                    || !self.is_occupied(i - 1, j, k)
                    || !self.is_occupied(i + 1, j, k)
                    || !self.is_occupied(i, j - 1, k)
                    || !self.is_occupied(i, j + 1, k)
                    || !self.is_occupied(i, j, k - 1)
                    || !self.is_occupied(i, j, k + 1);
                exposed.then(|| self.voxel_centre(i, j, k))
            })
            .collect()
    }

    /// A continuous inside/outside field: the trilinear interpolation of the occupancy (1 at the
    /// centre of an occupied voxel, 0 at an empty one and beyond the grid) minus ½, so the hull's
    /// surface is the zero set, positive inside, −½ far outside and outside the grid (and for
    /// points that are not finite).
    pub fn field(&self, p: &Point3<f64>) -> f64 {
        let g = [
            (p.x - self.origin.x) / self.voxel_m - 0.5,
            (p.y - self.origin.y) / self.voxel_m - 0.5,
            (p.z - self.origin.z) / self.voxel_m - 0.5,
        ];
        if !g.iter().all(|v| v.is_finite()) {
            return -0.5;
        }
        let [nx, ny, nz] = self.dims;
        // Beyond a voxel outside the grid all eight samples are empty.
        if g[0] < -1.0
            || g[1] < -1.0
            || g[2] < -1.0
            || g[0] > nx as f64
            || g[1] > ny as f64
            || g[2] > nz as f64
        {
            return -0.5;
        }
        let base = g.map(|v| v.floor());
        let frac = [g[0] - base[0], g[1] - base[1], g[2] - base[2]];
        let base = base.map(|v| v as i64);
        let occupied = |d: [i64; 3]| {
            let (i, j, k) = (base[0] + d[0], base[1] + d[1], base[2] + d[2]);
            i >= 0 && j >= 0 && k >= 0 && self.is_occupied(i as usize, j as usize, k as usize)
        };
        let mut value = 0.0;
        for corner in 0..8 {
            let d = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            if !occupied(d) {
                continue;
            }
            let mut weight = 1.0;
            for axis in 0..3 {
                weight *= if d[axis] == 1 {
                    frac[axis]
                } else {
                    1.0 - frac[axis]
                };
            }
            value += weight;
        }
        value - 0.5
    }
}

/// One camera unpacked for the voxel loops: a rotation matrix rather than nalgebra's quaternion
/// (half the multiplications), its mask and the mask's summed-area table.
struct View<'a> {
    proj: Projector,
    /// Pixels added on each side of a projected box (see the module notes).
    margin_px: f64,
    width: i64,
    height: i64,
    mask: &'a [u8],
    /// `sat[(y + 1)·(w + 1) + x + 1]` = foreground pixels in columns `0..=x` of rows `0..=y`.
    sat: Vec<u32>,
}

impl<'a> View<'a> {
    fn new(cam: &Camera, mask: &'a Mask) -> View<'a> {
        let (w, h) = (mask.width() as usize, mask.height() as usize);
        let mut sat = vec![0u32; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row_sum = 0u32;
            for x in 0..w {
                row_sum += u32::from(mask.data()[y * w + x] != 0);
                sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row_sum;
            }
        }
        View {
            proj: Projector::new(cam),
            margin_px: if cam.distortion.is_zero() { 1e-6 } else { 0.5 },
            width: i64::from(mask.width()),
            height: i64::from(mask.height()),
            mask: mask.data(),
            sat,
        }
    }

    #[inline]
    fn camera(&self, p: [f64; 3]) -> [f64; 3] {
        self.proj.camera(&Point3::new(p[0], p[1], p[2]))
    }

    #[inline]
    fn rotate(&self, d: [f64; 3]) -> [f64; 3] {
        self.proj.rotate(d)
    }

    #[inline]
    fn pixel(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        self.proj.pixel(p)
    }

    /// Foreground pixels in columns `x0..=x1`, rows `y0..=y1` (inside the image).
    #[inline]
    fn foreground_in(&self, x0: i64, y0: i64, x1: i64, y1: i64) -> u32 {
        let stride = self.width as usize + 1;
        let at = |x: i64, y: i64| self.sat[y as usize * stride + x as usize];
        at(x1 + 1, y1 + 1) + at(x0, y0) - at(x0, y1 + 1) - at(x1 + 1, y0)
    }
}

/// What a coarse node's voxels can be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Node {
    /// None is occupied.
    Empty,
    /// All are.
    Full,
    /// Only the children can tell.
    Mixed,
}

/// The finest-level test of one voxel centre (world metres).
fn occupied(views: &[View], centre: [f64; 3], min_views: usize) -> bool {
    let mut seen = 0;
    for view in views {
        let Some((u, v)) = view.pixel(view.camera(centre)) else {
            continue;
        };
        let (x, y) = ((u + 0.5).floor(), (v + 0.5).floor());
        if x < 0.0 || y < 0.0 || x >= view.width as f64 || y >= view.height as f64 {
            continue;
        }
        if view.mask[y as usize * view.width as usize + x as usize] == 0 {
            return false;
        }
        seen += 1;
    }
    seen >= min_views
}

/// What the voxels whose centres fill the box `lo..=hi` (world metres) can be, from the pixel
/// boxes of its eight projected corners.
fn classify(views: &[View], lo: [f64; 3], hi: [f64; 3], min_views: usize) -> Node {
    // Cameras that may see some centre on foreground, and cameras that surely see every centre
    // on foreground.
    let (mut possible, mut sure) = (0, 0);
    // Whether some camera may see some centre on background.
    let mut may_reject = false;
    for view in views {
        let p0 = view.camera(lo);
        let ex = view.rotate([hi[0] - lo[0], 0.0, 0.0]);
        let ey = view.rotate([0.0, hi[1] - lo[1], 0.0]);
        let ez = view.rotate([0.0, 0.0, hi[2] - lo[2]]);
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut behind = false;
        for corner in 0..8u32 {
            let mut p = p0;
            for (axis, e) in [ex, ey, ez].iter().enumerate() {
                if corner >> axis & 1 == 1 {
                    p = [p[0] + e[0], p[1] + e[1], p[2] + e[2]];
                }
            }
            let Some((u, v)) = view.pixel(p) else {
                behind = true;
                break;
            };
            bounds = [
                bounds[0].min(u),
                bounds[1].min(v),
                bounds[2].max(u),
                bounds[3].max(v),
            ];
        }
        if behind {
            // Part of the box is at or behind the camera plane: no conclusion from this camera.
            possible += 1;
            may_reject = true;
            continue;
        }
        // The fine test reads the pixel ⌊u + ½⌋, which is monotone in u.
        let m = view.margin_px;
        let pixel = |c: f64| (c + 0.5).floor().clamp(-1e15, 1e15) as i64;
        let (x0, y0) = (pixel(bounds[0] - m), pixel(bounds[1] - m));
        let (x1, y1) = (pixel(bounds[2] + m), pixel(bounds[3] + m));
        let inside = x0 >= 0 && y0 >= 0 && x1 < view.width && y1 < view.height;
        let (cx0, cy0) = (x0.max(0), y0.max(0));
        let (cx1, cy1) = (x1.min(view.width - 1), y1.min(view.height - 1));
        if cx0 > cx1 || cy0 > cy1 {
            // This camera sees none of the centres.
            continue;
        }
        let fg = view.foreground_in(cx0, cy0, cx1, cy1);
        if fg == 0 {
            if inside {
                return Node::Empty;
            }
            // Centres in the image are rejected, the others not seen.
            may_reject = true;
            continue;
        }
        possible += 1;
        let area = ((cx1 - cx0 + 1) * (cy1 - cy0 + 1)) as u32;
        if fg < area {
            may_reject = true;
        } else if inside {
            sure += 1;
        }
    }
    if possible < min_views {
        Node::Empty
    } else if !may_reject && sure >= min_views {
        Node::Full
    } else {
        Node::Mixed
    }
}

/// The shared state of one carve.
struct Carver<'a> {
    views: Vec<View<'a>>,
    origin: [f64; 3],
    voxel_m: f64,
    dims: [usize; 3],
    min_views: usize,
}

impl Carver<'_> {
    fn centre(&self, i: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.origin[a] + (i[a] as f64 + 0.5) * self.voxel_m)
    }

    fn index(&self, i: [usize; 3]) -> u32 {
        (i[0] + self.dims[0] * (i[1] + self.dims[1] * i[2])) as u32
    }

    /// Pushes the occupied finest voxels of node `node` at `level` (0 = finest) onto `out`.
    fn visit(&self, level: u32, node: [usize; 3], out: &mut Vec<u32>) {
        let start = node.map(|n| n << level);
        if level == 0 {
            if occupied(&self.views, self.centre(start), self.min_views) {
                out.push(self.index(start));
            }
            return;
        }
        let end = [0, 1, 2].map(|a| (start[a] + (1 << level)).min(self.dims[a]));
        let lo = self.centre(start);
        let hi = self.centre(end.map(|e| e - 1));
        match classify(&self.views, lo, hi, self.min_views) {
            Node::Empty => {}
            Node::Full => {
                for k in start[2]..end[2] {
                    for j in start[1]..end[1] {
                        let row = self.index([start[0], j, k]);
                        out.extend(row..row + (end[0] - start[0]) as u32);
                    }
                }
            }
            Node::Mixed => {
                for child in 0..8 {
                    let c = [0, 1, 2].map(|a| 2 * node[a] + (child >> a & 1));
                    if (0..3).all(|a| c[a] << (level - 1) < self.dims[a]) {
                        self.visit(level - 1, c, out);
                    }
                }
            }
        }
    }
}

fn bad(what: &'static str, expected: &'static str, value: f64) -> VisionError {
    VisionError::BadParameter {
        what,
        expected,
        value,
    }
}

/// Carves the visual hull of `masks` (1 = foreground), one per camera: `masks[i]` must have the
/// image size of `cameras[i]` (pass cameras already [`Camera::scaled`] to the masks' size). Runs
/// in parallel (rayon) over the coarsest voxels. An error when the numbers of cameras and masks
/// differ, a mask's size is not its camera's (naming the camera), there is no camera, or an option
/// is out of range.
pub fn carve(
    cameras: &[Camera],
    masks: &[Mask],
    opts: &HullOptions,
) -> Result<VisualHull, VisionError> {
    if cameras.len() != masks.len() {
        return Err(VisionError::ViewCount {
            cameras: cameras.len(),
            outputs: masks.len(),
        });
    }
    if cameras.is_empty() {
        return Err(bad("cameras", "at least one", 0.0));
    }
    for (cam, mask) in cameras.iter().zip(masks) {
        if (mask.width(), mask.height()) != (cam.width, cam.height) {
            return Err(VisionError::MaskSize {
                camera: cam.name.clone(),
                width: cam.width,
                height: cam.height,
                mask_width: mask.width(),
                mask_height: mask.height(),
            });
        }
    }
    let v = opts.voxel_m;
    if !(v.is_finite() && v > 0.0) {
        return Err(bad("voxel_m", "positive and finite", v));
    }
    if !(1..=16).contains(&opts.levels) {
        return Err(bad("levels", "in 1..=16", f64::from(opts.levels)));
    }
    if opts.min_views == 0 {
        return Err(bad("min_views", "at least 1", 0.0));
    }
    let mut dims = [0usize; 3];
    let mut total = 1.0;
    for ((n_axis, &lo), &hi) in dims.iter_mut().zip(&opts.lo).zip(&opts.hi) {
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            return Err(bad("hi − lo", "positive and finite on every axis", hi - lo));
        }
        // A tolerance so that 2.2 m / 0.02 m is 110 voxels, not 111.
        let n = ((hi - lo) / v - 1e-9).ceil().max(1.0);
        total *= n;
        if total > MAX_VOXELS {
            return Err(bad("number of voxels", "at most 2^28", total));
        }
        *n_axis = n as usize;
    }
    let carver = Carver {
        views: cameras
            .iter()
            .zip(masks)
            .map(|(c, m)| View::new(c, m))
            .collect(),
        origin: opts.lo,
        voxel_m: v,
        dims,
        min_views: opts.min_views.min(cameras.len()),
    };
    let top = opts.levels - 1;
    let coarse = dims.map(|n| n.div_ceil(1 << top));
    let mut indices: Vec<u32> = (0..coarse[0] * coarse[1] * coarse[2])
        .into_par_iter()
        .with_min_len(64)
        .fold(Vec::new, |mut out, n| {
            let node = [
                n % coarse[0],
                (n / coarse[0]) % coarse[1],
                n / (coarse[0] * coarse[1]),
            ];
            carver.visit(top, node, &mut out);
            out
        })
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });
    indices.par_sort_unstable();
    let mut occupied = vec![false; dims[0] * dims[1] * dims[2]];
    for &n in &indices {
        occupied[n as usize] = true;
    }
    Ok(VisualHull {
        origin: Point3::from(opts.lo),
        voxel_m: v,
        dims,
        occupied,
        indices,
    })
}

#[cfg(test)]
#[path = "hull_tests.rs"]
mod tests;

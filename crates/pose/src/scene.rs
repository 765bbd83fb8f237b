//! Synthetic multi-view capture: the skinned body filmed by calibrated cameras in a studio, with the
//! things that make real footage hard — clothing with a pattern, a floor and a wall that are not
//! uniform, a cast shadow, a pillar that hides part of the body from one camera, slight lens blur
//! and sensor noise — and the 2D keypoints a detector would report, with pixel noise and dropouts.
//!
//! Everything is a pure function of the scene, the pose, the frame index and the seed, so a take
//! renders byte for byte the same every time. Writing files is the caller's business.

use geometry::rng::SplitMix64;
use nalgebra::{Isometry3, Point2, Point3, Vector3};
use vision::raster::{self, DepthMap, Mask, RgbImage};
use vision::{Camera, VisionError};

use crate::body::BodyModel;
use crate::skeleton::joint as J;

/// What the renderer adds beyond the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneOptions {
    /// Standard deviation of the sensor noise, in 8-bit levels (0 turns it off).
    pub noise_levels: f64,
    /// Soften every image with a 3×3 binomial kernel (a slightly soft lens).
    pub blur: bool,
    /// Cast the body's shadow on the floor.
    pub shadows: bool,
    /// Stand a pillar between the last camera and the performer.
    pub occluder: bool,
    /// Seed of every random choice (noise, keypoint errors).
    pub seed: u64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            noise_levels: 2.0,
            blur: true,
            shadows: true,
            occluder: true,
            seed: 1,
        }
    }
}

/// Direction the light travels (from a lamp above, in front and to the left).
fn light_dir() -> Vector3<f64> {
    Vector3::new(0.35, 0.45, -1.0).normalize()
}

/// A static mesh of the set (the pillar), with flat-shaded colours.
#[derive(Debug, Clone)]
struct Prop {
    vertices: Vec<Point3<f64>>,
    faces: Vec<[usize; 3]>,
    colours: Vec<[f32; 3]>,
}

/// Per camera, what does not change from frame to frame.
#[derive(Debug, Clone)]
struct View {
    /// The studio without the performer (floor, wall, pillar), before blur and noise.
    plate: RgbImage,
    /// Depth of the pillar (infinite where it is not).
    prop_depth: DepthMap,
    /// Pixels where the floor is seen (so a shadow can fall there).
    floor: Mask,
}

/// A studio with cameras and a performer's body.
#[derive(Debug, Clone)]
pub struct Scene {
    cameras: Vec<Camera>,
    body: BodyModel,
    clothing: Vec<[f32; 3]>,
    views: Vec<View>,
    options: SceneOptions,
}

impl Scene {
    /// Sets up the studio for `cameras` and `body`; the pillar (if any) stands between the last
    /// camera and the centre, off to one side, so it hides part of the body from that camera only.
    pub fn new(
        body: BodyModel,
        cameras: Vec<Camera>,
        options: SceneOptions,
    ) -> Result<Scene, VisionError> {
        let clothing = clothing_colours(&body);
        let prop = options
            .occluder
            .then(|| cameras.last().map(pillar))
            .flatten();
        let views = cameras
            .iter()
            .map(|c| view(c, prop.as_ref()))
            .collect::<Result<_, _>>()?;
        Ok(Scene {
            cameras,
            body,
            clothing,
            views,
            options,
        })
    }

    /// The cameras.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// The body.
    pub fn body(&self) -> &BodyModel {
        &self.body
    }

    /// The clean background plate of camera `c`, as a capture of the empty studio would give it
    /// (blurred and noisy like every frame, with its own noise).
    pub fn background(&self, c: usize) -> RgbImage {
        let mut img = self.views[c].plate.clone();
        self.finish(&mut img, c, u64::MAX);
        img
    }

    /// Frame `frame` of camera `c` with the body posed by `joint_world` (global joint transforms).
    pub fn render(
        &self,
        c: usize,
        joint_world: &[Isometry3<f64>],
        frame: u64,
    ) -> Result<RgbImage, VisionError> {
        let cam = &self.cameras[c];
        let view = &self.views[c];
        let verts = self.body.skin(joint_world);
        let faces = self.body.mesh().faces();
        let mut img = view.plate.clone();
        if self.options.shadows {
            let l = light_dir();
            // The shadow is the body flattened onto the floor along the light.
            let flat: Vec<Point3<f64>> = verts
                .iter()
                .map(|p| {
                    let t = p.z / -l.z;
                    Point3::new(p.x + l.x * t, p.y + l.y * t, 0.0005)
                })
                .collect();
            let shadow = raster::silhouette(cam, &flat, faces)?;
            for (i, px) in img.data_mut().chunks_exact_mut(3).enumerate() {
                if shadow.data()[i] != 0 && view.floor.data()[i] != 0 {
                    for v in px {
                        *v = (f32::from(*v) * 0.55) as u8;
                    }
                }
            }
        }
        let r = raster::shade(cam, &verts, faces, &self.clothing, light_dir(), 0.35)?;
        let (mask, depth, prop) = (r.mask.data(), r.depth.data(), view.prop_depth.data());
        for (i, px) in img.data_mut().chunks_exact_mut(3).enumerate() {
            if mask[i] != 0 && depth[i] < prop[i] {
                px.copy_from_slice(&r.colour.data()[3 * i..3 * i + 3]);
            }
        }
        self.finish(&mut img, c, frame);
        Ok(img)
    }

    /// Blur and noise, seeded by the scene's seed, the camera and the frame.
    fn finish(&self, img: &mut RgbImage, c: usize, frame: u64) {
        if self.options.blur {
            binomial_blur(img);
        }
        if self.options.noise_levels > 0.0 {
            let mut rng = SplitMix64::new(
                self.options.seed ^ (c as u64).wrapping_mul(0x9E37_79B9) ^ frame.rotate_left(32),
            );
            let sigma = self.options.noise_levels;
            for v in img.data_mut() {
                let n = rng.normalish() * sigma;
                *v = (f64::from(*v) + n).round().clamp(0.0, 255.0) as u8;
            }
        }
    }

    /// The BODY_25 keypoints camera `c` would report for this pose: pixel positions with Gaussian
    /// noise of `sigma_px`, each dropped (reported as 0, 0, 0) with probability `dropout`, and a
    /// lower confidence with three times the noise where the body hides the point from the camera.
    pub fn keypoints(
        &self,
        c: usize,
        joint_world: &[Isometry3<f64>],
        frame: u64,
        sigma_px: f64,
        dropout: f64,
    ) -> Result<Vec<[f64; 3]>, VisionError> {
        let cam = &self.cameras[c];
        let verts = self.body.skin(joint_world);
        let depth = raster::depth(cam, &verts, self.body.mesh().faces())?;
        let mut rng = SplitMix64::new(
            self.options.seed.rotate_left(17)
                ^ (c as u64).wrapping_mul(0xA24B_AED4_963E_E407)
                ^ frame,
        );
        Ok(body25_points(joint_world, &self.body)
            .iter()
            .map(|p| {
                // Draw every random number whatever happens, so one dropout does not shift the
                // noise of the points after it.
                let (nx, ny, u) = (rng.normalish(), rng.normalish(), rng.next_f64());
                let Some(px) = cam.project(p) else {
                    return [0.0, 0.0, 0.0];
                };
                let inside = px.x >= -0.5
                    && px.y >= -0.5
                    && px.x < f64::from(cam.width) - 0.5
                    && px.y < f64::from(cam.height) - 0.5;
                if !inside || u < dropout {
                    return [0.0, 0.0, 0.0];
                }
                let z = cam.p_camera(p).z;
                let hidden = sample_depth(&depth, px).is_some_and(|d| f64::from(d) < z - 0.08);
                let (sigma, conf) = if hidden {
                    (3.0 * sigma_px, 0.35)
                } else {
                    (sigma_px, 0.9)
                };
                [px.x + nx * sigma, px.y + ny * sigma, conf]
            })
            .collect())
    }
}

fn sample_depth(d: &DepthMap, px: Point2<f64>) -> Option<f32> {
    let (x, y) = (px.x.round(), px.y.round());
    if x < 0.0 || y < 0.0 || x >= f64::from(d.width()) || y >= f64::from(d.height()) {
        return None;
    }
    Some(d.get(x as u32, y as u32))
}

/// World positions of the 25 BODY_25 keypoints: joints of the skeleton, and the face and foot
/// landmarks placed in the head's and feet's frames.
pub fn body25_points(joint_world: &[Isometry3<f64>], body: &BodyModel) -> [Point3<f64>; 25] {
    let h = body.proportions().height_m / 1.70;
    let at = |j: usize| Point3::from(joint_world[j].translation.vector);
    let local = |j: usize, v: [f64; 3]| joint_world[j] * Point3::new(v[0] * h, v[1] * h, v[2] * h);
    let mid_hip = at(J::HIPS);
    [
        local(J::HEAD, [0.0, -0.105, 0.045]),      // Nose
        at(J::NECK),                               // Neck
        at(J::RIGHT_ARM),                          // RShoulder
        at(J::RIGHT_FORE_ARM),                     // RElbow
        at(J::RIGHT_HAND),                         // RWrist
        at(J::LEFT_ARM),                           // LShoulder
        at(J::LEFT_FORE_ARM),                      // LElbow
        at(J::LEFT_HAND),                          // LWrist
        mid_hip,                                   // MidHip
        at(J::RIGHT_UP_LEG),                       // RHip
        at(J::RIGHT_LEG),                          // RKnee
        at(J::RIGHT_FOOT),                         // RAnkle
        at(J::LEFT_UP_LEG),                        // LHip
        at(J::LEFT_LEG),                           // LKnee
        at(J::LEFT_FOOT),                          // LAnkle
        local(J::HEAD, [-0.032, -0.085, 0.075]),   // REye
        local(J::HEAD, [0.032, -0.085, 0.075]),    // LEye
        local(J::HEAD, [-0.075, -0.005, 0.06]),    // REar
        local(J::HEAD, [0.075, -0.005, 0.06]),     // LEar
        local(J::LEFT_TOE, [-0.015, -0.04, 0.0]),  // LBigToe
        local(J::LEFT_TOE, [0.035, -0.02, 0.0]),   // LSmallToe
        local(J::LEFT_FOOT, [0.0, 0.05, -0.055]),  // LHeel
        local(J::RIGHT_TOE, [0.015, -0.04, 0.0]),  // RBigToe
        local(J::RIGHT_TOE, [-0.035, -0.02, 0.0]), // RSmallToe
        local(J::RIGHT_FOOT, [0.0, 0.05, -0.055]), // RHeel
    ]
}

/// Clothing as vertex colours: a striped red top, dark blue trousers with a seam stripe, skin on
/// the hands, neck and face, dark hair, black shoes. Each vertex takes the garment of the bone
/// nearest to it in the rest pose.
fn clothing_colours(body: &BodyModel) -> Vec<[f32; 3]> {
    let sk = body.skeleton();
    let rest = sk.rest_positions();
    let joints = sk.joints();
    // Bones as (joint, its first child) segments.
    let bones: Vec<(usize, usize)> = (0..joints.len())
        .filter_map(|j| {
            joints
                .iter()
                .position(|c| c.parent == Some(j))
                .map(|c| (j, c))
        })
        .collect();
    let h = body.proportions().height_m;
    body.mesh()
        .vertices()
        .iter()
        .map(|v| {
            let p = v.coords;
            let (bone, _) = bones
                .iter()
                .map(|&(a, b)| (a, segment_distance(&p, &rest[a], &rest[b])))
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .unwrap_or((J::HIPS, 0.0));
            let skin = [0.87, 0.70, 0.58];
            let stripe = |period: f64, x: f64| (x / period).fract().abs() < 0.25;
            match bone {
                J::HEAD => {
                    // Hair above the eyes and at the back of the head.
                    let head = rest[J::HEAD];
                    if p.z > head.z + 0.07 * h / 1.7 || p.y > head.y + 0.02 {
                        [0.18, 0.12, 0.08]
                    } else {
                        skin
                    }
                }
                J::NECK | J::LEFT_HAND | J::RIGHT_HAND => skin,
                J::LEFT_FORE_ARM | J::RIGHT_FORE_ARM => {
                    if p.x.abs() > rest[J::LEFT_FORE_ARM].x.abs() + 0.12 {
                        skin
                    } else {
                        [0.75, 0.18, 0.16]
                    }
                }
                J::LEFT_FOOT | J::RIGHT_FOOT | J::LEFT_TOE | J::RIGHT_TOE => [0.08, 0.08, 0.09],
                J::LEFT_UP_LEG | J::RIGHT_UP_LEG | J::LEFT_LEG | J::RIGHT_LEG => {
                    if p.x.abs() > rest[J::LEFT_UP_LEG].x.abs() + 0.06 {
                        [0.85, 0.85, 0.80]
                    } else {
                        [0.12, 0.16, 0.38]
                    }
                }
                J::HIPS => [0.12, 0.16, 0.38],
                _ => {
                    if stripe(0.08, p.z) {
                        [0.95, 0.92, 0.85]
                    } else {
                        [0.75, 0.18, 0.16]
                    }
                }
            }
        })
        .collect()
}

fn segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// A grey pillar, 0.25 m square and 1.1 m tall, two thirds of the way from the centre to `cam`
/// and 0.1 m to its side, so it hides part of the body from that camera.
fn pillar(cam: &Camera) -> Prop {
    let c = cam.centre_world();
    let towards = Vector3::new(c.x, c.y, 0.0);
    let dist = towards.norm().max(1.0);
    let dir = towards / dist;
    let side = Vector3::new(-dir.y, dir.x, 0.0);
    let centre = dir * (dist * 0.55) + side * 0.1;
    let (hw, height) = (0.125, 1.1);
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    let mut colours = Vec::new();
    // Six faces, each with its own four vertices so shading is flat.
    let corner = |sx: f64, sy: f64, sz: f64| {
        Point3::new(
            centre.x + sx * hw,
            centre.y + sy * hw,
            if sz > 0.0 { height } else { 0.0 },
        )
    };
    let quads = [
        [
            (-1., -1., -1.),
            (1., -1., -1.),
            (1., 1., -1.),
            (-1., 1., -1.),
        ],
        [(-1., -1., 1.), (-1., 1., 1.), (1., 1., 1.), (1., -1., 1.)],
        [
            (-1., -1., -1.),
            (-1., -1., 1.),
            (1., -1., 1.),
            (1., -1., -1.),
        ],
        [(1., 1., -1.), (1., 1., 1.), (-1., 1., 1.), (-1., 1., -1.)],
        [
            (-1., 1., -1.),
            (-1., 1., 1.),
            (-1., -1., 1.),
            (-1., -1., -1.),
        ],
        [(1., -1., -1.), (1., -1., 1.), (1., 1., 1.), (1., 1., -1.)],
    ];
    for q in quads {
        let base = vertices.len();
        for (x, y, z) in q {
            vertices.push(corner(x, y, z));
            colours.push([0.55, 0.55, 0.58]);
        }
        faces.push([base, base + 1, base + 2]);
        faces.push([base, base + 2, base + 3]);
    }
    Prop {
        vertices,
        faces,
        colours,
    }
}

/// The empty studio seen by `cam`: a plank floor, a curtained wall on a 6 m circle, the pillar.
fn view(cam: &Camera, prop: Option<&Prop>) -> Result<View, VisionError> {
    let (w, h) = (cam.width, cam.height);
    let mut plate = RgbImage::new(w, h);
    let mut floor = Mask::new(w, h);
    let origin = cam.centre_world();
    for y in 0..h {
        for x in 0..w {
            let (_, d) = cam.pixel_ray_world(Point2::new(f64::from(x), f64::from(y)));
            let i = (y * w + x) as usize;
            let rgb = studio_colour(&origin, &d, &mut floor.data_mut()[i]);
            plate.data_mut()[3 * i..3 * i + 3].copy_from_slice(&rgb);
        }
    }
    let mut prop_depth = DepthMap::new(w, h);
    if let Some(p) = prop {
        let r = raster::shade(cam, &p.vertices, &p.faces, &p.colours, light_dir(), 0.45)?;
        for i in 0..(w * h) as usize {
            if r.mask.data()[i] != 0 {
                plate.data_mut()[3 * i..3 * i + 3]
                    .copy_from_slice(&r.colour.data()[3 * i..3 * i + 3]);
                prop_depth.data_mut()[i] = r.depth.data()[i];
                floor.data_mut()[i] = 0;
            }
        }
    }
    Ok(View {
        plate,
        prop_depth,
        floor,
    })
}

/// The colour the empty studio shows along a viewing ray; sets `on_floor` when the ray meets the
/// floor first.
fn studio_colour(origin: &Point3<f64>, d: &Vector3<f64>, on_floor: &mut u8) -> [u8; 3] {
    const WALL_RADIUS: f64 = 6.0;
    let o = origin.coords;
    let floor_hit = (d.z < -1e-9).then(|| o + d * (-o.z / d.z));
    let to_u8 = |c: [f64; 3]| c.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8);
    if let Some(p) = floor_hit
        && (p.x * p.x + p.y * p.y).sqrt() < WALL_RADIUS
    {
        *on_floor = 1;
        // Planks 0.18 m wide along X, each a slightly different tone, with a faint grain.
        let plank = (p.y / 0.18).floor();
        let tone = 0.85 + 0.15 * hash01(plank as i64);
        let grain = 0.04 * (p.x * 23.0 + 3.0 * (p.y * 7.0).sin()).sin();
        let seam = if (p.y / 0.18).fract().abs() < 0.03 {
            0.7
        } else {
            1.0
        };
        let k = (tone + grain) * seam;
        return to_u8([0.55 * k, 0.40 * k, 0.27 * k]);
    }
    // The wall: where the ray leaves the cylinder of radius 6 m.
    let a = d.x * d.x + d.y * d.y;
    let b = 2.0 * (o.x * d.x + o.y * d.y);
    let c = o.x * o.x + o.y * o.y - WALL_RADIUS * WALL_RADIUS;
    let t = (-b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / (2.0 * a).max(1e-12);
    let p = o + d * t;
    let angle = p.y.atan2(p.x);
    // Curtain folds, lighter towards the top, with broad soft patches.
    let folds = 0.06 * (angle * 70.0).sin() + 0.03 * (angle * 23.0).sin();
    let patches = 0.08 * (angle * 3.0 + p.z * 0.8).sin() * (p.z * 1.3).cos();
    let height = (p.z / 4.0).clamp(0.0, 1.0);
    let k = 0.55 + 0.25 * height + folds + patches;
    to_u8([0.42 * k, 0.48 * k, 0.55 * k])
}

fn hash01(i: i64) -> f64 {
    let mut r = SplitMix64::new(i as u64 ^ 0x5DEE_CE66_D1CE_4E5B);
    r.next_f64()
}

/// A 3×3 binomial blur ([1 2 1]/4 in each direction), edges clamped.
fn binomial_blur(img: &mut RgbImage) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let src = img.data().to_vec();
    let mut tmp = vec![0u16; src.len()];
    for y in 0..h {
        for x in 0..w {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            for ch in 0..3 {
                let at = |xx: usize| u16::from(src[3 * (y * w + xx) + ch]);
                tmp[3 * (y * w + x) + ch] = at(l) + 2 * at(x) + at(r);
            }
        }
    }
    for y in 0..h {
        let (u, d) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            for ch in 0..3 {
                let at = |yy: usize| u32::from(tmp[3 * (yy * w + x) + ch]);
                let v = at(u) + 2 * at(y) + at(d);
                img.data_mut()[3 * (y * w + x) + ch] = ((v + 8) / 16) as u8;
            }
        }
    }
}

//! The cost of a pose hypothesis against one frame's observations:
//! `D = a1·D_sil + a2·D_edge + a3·D_topo + a4·D_kp`, each term near 0 at the truth and growing as
//! the pose moves away from it.
//!
//! The model is drawn as the body's 18-capsule proxy (exact per-pixel ray tests, through the lens)
//! at the working resolution: a particle filter evaluates thousands of hypotheses per frame, and
//! the proxy draws in tens of microseconds where the skinned mesh takes milliseconds. Distance
//! transforms are of the observations only, computed once per frame, never of a particle's
//! projection.

use geometry::edt::DistanceField;
use nalgebra::{Isometry3, Point3, Vector3};
use vision::raster::{Mask, RayTable};
use vision::{Camera, Capsule};

use super::topo::{TopoFrame, TopoModel, TopoScratch};
use crate::body::BodyModel;
use crate::scene::body25_points;

/// Weights of the four terms.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CostWeights {
    /// Silhouette overlap, both directions.
    pub silhouette: f64,
    /// Chamfer distance between model contours and image edges, both directions.
    pub edge: f64,
    /// Heat-diffusion topological consistency with the visual hull.
    pub topology: f64,
    /// Robust reprojection error of 2D keypoints (when a take has them).
    pub keypoints: f64,
}

impl Default for CostWeights {
    /// Silhouette always, keypoints when a take has them. The edge and topology terms are off by
    /// default, each for what it measured on the synthetic tuning takes (see the README); turn
    /// either on with `--weights`.
    /// - Edges at weight 0.5 (the default until 2026-12-23): 55.4 mm MPJPE over port-de-bras,
    ///   arm-circles and kick × seeds 1–4, against 37.8 mm without them. The costume's stripes
    ///   are edges inside the silhouette, and the reverse direction pulls the model's contour onto
    ///   them; keeping only edges within 2.5 working pixels of the outline (tried) gave 37.0 mm on
    ///   those takes but 58.9 on the held-out ones, against 48.5 without edges.
    /// - Topology at weight 0.1 made MPJPE 2 mm worse and at 0.3 28 mm worse, while its per-frame
    ///   hull and eigenbasis doubled the time per frame.
    fn default() -> Self {
        CostWeights {
            silhouette: 1.0,
            edge: 0.0,
            topology: 0.0,
            keypoints: 1.0,
        }
    }
}

/// The value of each term for one hypothesis (before weighting).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Terms {
    /// `D_sil`, mean over cameras (0 = perfect overlap).
    pub silhouette: f64,
    /// `D_edge`, mean over cameras, in units of the truncation distance (0–1).
    pub edge: f64,
    /// `D_topo` (0 when heat distances agree).
    pub topology: f64,
    /// `D_kp`, Geman–McClure of reprojection error (0–1).
    pub keypoints: f64,
}

impl Terms {
    /// The weighted sum.
    pub fn total(&self, w: &CostWeights) -> f64 {
        w.silhouette * self.silhouette
            + w.edge * self.edge
            + w.topology * self.topology
            + w.keypoints * self.keypoints
    }
}

/// Pixels per distance-transform step of the silhouette penalty: a mismatched pixel `d` pixels from
/// the observed contour costs `1 + d / SIL_DT_SCALE`.
const SIL_DT_SCALE: f32 = 4.0;
/// Chamfer distances are truncated here (working pixels): one badly placed limb cannot dominate.
const EDGE_TRUNCATE_PX: f64 = 6.0;
/// Observed edge points used for the edge term's reverse direction, per camera.
const EDGE_SAMPLES: usize = 64;
/// Keypoint error (working pixels) at which the Geman–McClure penalty reaches one half.
const KEYPOINT_SCALE_PX: f64 = 3.0;
/// Points along each capsule's axis at which its occluding contour is sampled.
const CONTOUR_STEPS: usize = 5;

/// One camera's observation of one frame, as the cost reads it (working resolution).
#[derive(Debug, Clone)]
pub struct ViewObservation {
    /// Foreground, 1 per silhouette pixel, row-major.
    pub silhouette: Vec<u8>,
    /// Per pixel: cost of a model pixel here (0 on the silhouette, `1 + d/scale` off it, with `d`
    /// the distance to the silhouette).
    pub outside_cost: Vec<f32>,
    /// Indices of the silhouette pixels, and the cost of leaving each uncovered (`1 + d/scale`, `d`
    /// the distance to the nearest background pixel).
    pub inside: Vec<(u32, f32)>,
    /// Distance to the nearest image edge, working pixels.
    pub edge_dt: DistanceField,
    /// Up to [`EDGE_SAMPLES`] observed edge points, evenly spread over the edge list.
    pub edge_samples: Vec<[f64; 2]>,
    /// BODY_25 keypoints at working resolution `[x, y, confidence]` (confidence 0 = missing), or
    /// none for this camera and frame.
    pub keypoints: Option<Vec<[f64; 3]>>,
}

impl ViewObservation {
    /// Builds the cost's view of an observation from a silhouette and an edge map at working
    /// resolution (`width × height`, row-major, non-zero = set).
    pub fn new(
        width: usize,
        height: usize,
        silhouette: &[u8],
        edges: &[u8],
        keypoints: Option<Vec<[f64; 3]>>,
    ) -> Result<ViewObservation, geometry::GeometryError> {
        let sil: Vec<u8> = silhouette.iter().map(|&v| u8::from(v != 0)).collect();
        // Distance to the silhouette (0 on it) and to the background (0 off it).
        let to_sil = DistanceField::from_zero_pixels(
            &sil.iter().map(|&v| 1 - v).collect::<Vec<_>>(),
            width,
            height,
        )?;
        let to_bg = DistanceField::from_zero_pixels(&sil, width, height)?;
        let outside_cost = sil
            .iter()
            .zip(to_sil.distances())
            .map(|(&s, &d)| if s == 1 { 0.0 } else { 1.0 + d / SIL_DT_SCALE })
            .collect();
        let inside = sil
            .iter()
            .zip(to_bg.distances())
            .enumerate()
            .filter(|(_, (s, _))| **s == 1)
            .map(|(i, (_, &d))| (i as u32, 1.0 + (d - 1.0).max(0.0) / SIL_DT_SCALE))
            .collect();
        let edge_px: Vec<usize> = (0..edges.len()).filter(|&i| edges[i] != 0).collect();
        let edge_dt = if edge_px.is_empty() {
            // No edges at all: every point is as far as the truncation, so the term is flat.
            DistanceField::from_zero_pixels(&vec![1u8; width * height], width, height)?
        } else {
            DistanceField::from_zero_pixels(
                &edges.iter().map(|&e| u8::from(e == 0)).collect::<Vec<_>>(),
                width,
                height,
            )?
        };
        let step = (edge_px.len() / EDGE_SAMPLES).max(1);
        let edge_samples = edge_px
            .iter()
            .step_by(step)
            .take(EDGE_SAMPLES)
            .map(|&i| [(i % width) as f64, (i / width) as f64])
            .collect();
        Ok(ViewObservation {
            silhouette: sil,
            outside_cost,
            inside,
            edge_dt,
            edge_samples,
            keypoints,
        })
    }

    /// Foreground pixels.
    pub fn area(&self) -> usize {
        self.inside.len()
    }
}

/// A camera at working resolution with its ray table.
#[derive(Debug, Clone)]
pub struct View {
    /// The camera, scaled to the working resolution.
    pub camera: Camera,
    /// Its viewing rays, for the capsule rasteriser.
    pub rays: RayTable,
}

impl View {
    /// The view of `camera` (already at working resolution).
    pub fn new(camera: Camera) -> View {
        let rays = RayTable::new(&camera);
        View { camera, rays }
    }
}

/// Everything one evaluation writes, reused across evaluations by one thread.
#[derive(Debug, Default)]
pub struct Scratch {
    /// Channel frame.
    pub frame: Vec<f64>,
    /// Joint transforms.
    pub fk: Vec<Isometry3<f64>>,
    capsules: Vec<Capsule>,
    mask: Mask,
    contour: Vec<[f64; 2]>,
    grid: PointGrid,
    topo: TopoScratch,
}

/// Projected contour points bucketed in square cells as wide as the edge truncation, so that the
/// nearest point within the truncation is among the 3×3 cells around a query (a counting sort per
/// evaluation; the brute-force search it replaces was two thirds of the edge term's time).
#[derive(Debug, Default)]
struct PointGrid {
    origin: [f64; 2],
    cols: usize,
    rows: usize,
    start: Vec<u32>,
    points: Vec<[f64; 2]>,
}

impl PointGrid {
    fn cell(&self, p: &[f64; 2]) -> (i64, i64) {
        (
            ((p[0] - self.origin[0]) / EDGE_TRUNCATE_PX).floor() as i64,
            ((p[1] - self.origin[1]) / EDGE_TRUNCATE_PX).floor() as i64,
        )
    }

    fn build(&mut self, pts: &[[f64; 2]]) {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in pts {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        self.points.clear();
        if pts.is_empty() {
            self.cols = 0;
            self.rows = 0;
            return;
        }
        self.origin = lo;
        self.cols = ((hi[0] - lo[0]) / EDGE_TRUNCATE_PX) as usize + 1;
        self.rows = ((hi[1] - lo[1]) / EDGE_TRUNCATE_PX) as usize + 1;
        let cells = self.cols * self.rows;
        self.start.clear();
        self.start.resize(cells + 1, 0);
        for p in pts {
            let (cx, cy) = self.cell(p);
            self.start[cy as usize * self.cols + cx as usize + 1] += 1;
        }
        for i in 0..cells {
            self.start[i + 1] += self.start[i];
        }
        self.points.resize(pts.len(), [0.0; 2]);
        let mut fill: Vec<u32> = self.start[..cells].to_vec();
        for p in pts {
            let (cx, cy) = self.cell(p);
            let c = cy as usize * self.cols + cx as usize;
            self.points[fill[c] as usize] = *p;
            fill[c] += 1;
        }
    }

    /// Squared distance from `q` to the nearest point, or `cap` when none is nearer than √cap
    /// (which must not exceed the cell size squared).
    fn nearest_sq(&self, q: &[f64; 2], cap: f64) -> f64 {
        let (cx, cy) = self.cell(q);
        let mut best = cap;
        for y in cy - 1..=cy + 1 {
            if y < 0 || y >= self.rows as i64 {
                continue;
            }
            for x in cx - 1..=cx + 1 {
                if x < 0 || x >= self.cols as i64 {
                    continue;
                }
                let c = y as usize * self.cols + x as usize;
                for p in &self.points[self.start[c] as usize..self.start[c + 1] as usize] {
                    let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                    let d = dx * dx + dy * dy;
                    // A plain comparison, not `f64::min`: the points and the query are finite, so
                    // the NaN handling `min` compiles to is wasted in this, the edge term's
                    // innermost loop (same results).
                    if d < best {
                        best = d;
                    }
                }
            }
        }
        best
    }
}

/// One frame's cost: the body, the views, their observations and the term weights.
#[derive(Debug)]
pub struct FrameCost<'a> {
    /// The body being fitted.
    pub body: &'a BodyModel,
    /// Cameras at working resolution.
    pub views: &'a [View],
    /// This frame's observation per view (same order as `views`).
    pub observations: &'a [ViewObservation],
    /// Term weights; a term with weight 0 is not computed.
    pub weights: CostWeights,
    /// The topology term's per-body model and per-frame shape, when that term is on.
    pub topology: Option<(&'a TopoModel, &'a TopoFrame)>,
    /// Leave the worst view out of the silhouette term (with four or more views).
    pub trim_worst_view: bool,
}

impl FrameCost<'_> {
    /// The terms of channel frame `s.frame` (whose forward kinematics are computed here into `s.fk`).
    pub fn terms(&self, s: &mut Scratch) -> Terms {
        let sk = self.body.skeleton();
        sk.forward_kinematics_into(&s.frame, &mut s.fk);
        self.body.proxy_into(&s.fk, &mut s.capsules);
        let w = &self.weights;
        let mut t = Terms::default();
        let n = self.views.len().max(1) as f64;
        let (mut worst, mut sil_sum) = (0.0f64, 0.0);
        for (view, obs) in self.views.iter().zip(self.observations) {
            if w.silhouette > 0.0 {
                let v = silhouette_term(view, obs, &s.capsules, &mut s.mask);
                worst = worst.max(v);
                sil_sum += v;
            }
            if w.edge > 0.0 {
                contour_points(&view.camera, &s.capsules, &mut s.contour);
                t.edge += edge_term(obs, &s.contour, &mut s.grid) / n;
            }
        }
        // With four or more views, the worst view's silhouette is left out (a trimmed mean): a
        // prop between a camera and the performer hides part of the body from that camera alone,
        // and the clean plate cannot tell a hidden limb from an absent one.
        t.silhouette = if self.trim_worst_view && self.views.len() >= 4 {
            (sil_sum - worst) / (n - 1.0)
        } else {
            sil_sum / n
        };
        if w.keypoints > 0.0 {
            let pts = body25_points(&s.fk, self.body);
            let (mut sum, mut views) = (0.0, 0.0);
            for (view, obs) in self.views.iter().zip(self.observations) {
                if let Some(kp) = &obs.keypoints
                    && let Some(v) = keypoint_term(&view.camera, &pts, kp)
                {
                    sum += v;
                    views += 1.0;
                }
            }
            if views > 0.0 {
                t.keypoints = sum / views;
            }
        }
        if w.topology > 0.0
            && let Some((model, frame)) = self.topology
        {
            t.topology = model.term(self.body, &s.fk, frame, &mut s.topo);
        }
        t
    }

    /// Per capsule of the body's proxy (in [`BodyModel::proxy_spec`] order) posed by channel frame
    /// `s.frame`: the share of its pixels, drawn alone, that fall on the observed silhouette, the
    /// median over the views that see it (None where none does). Robust to one view in which a
    /// prop hides the limb; a limb drawn off the performer in most views scores low.
    pub fn capsule_support(&self, s: &mut Scratch) -> Vec<Option<f64>> {
        let sk = self.body.skeleton();
        sk.forward_kinematics_into(&s.frame, &mut s.fk);
        self.body.proxy_into(&s.fk, &mut s.capsules);
        let mut shares = Vec::with_capacity(self.views.len());
        (0..s.capsules.len())
            .map(|k| {
                shares.clear();
                for (view, obs) in self.views.iter().zip(self.observations) {
                    let one = std::slice::from_ref(&s.capsules[k]);
                    let Ok(Some([x0, y0, x1, y1])) = vision::raster::capsule_silhouette_box_into(
                        &view.camera,
                        &view.rays,
                        one,
                        &mut s.mask,
                    ) else {
                        continue;
                    };
                    let w = s.mask.width() as usize;
                    let (mut area, mut on) = (0u32, 0u32);
                    for y in y0..=y1 {
                        let row = y * w + x0..y * w + x1 + 1;
                        for (&m, &o) in s.mask.data()[row.clone()].iter().zip(&obs.silhouette[row])
                        {
                            area += u32::from(m);
                            on += u32::from(m & o);
                        }
                    }
                    if area > 0 {
                        shares.push(f64::from(on) / f64::from(area));
                    }
                }
                shares.sort_by(f64::total_cmp);
                match shares.len() {
                    0 => None,
                    n if n % 2 == 1 => Some(shares[n / 2]),
                    n => Some(0.5 * (shares[n / 2 - 1] + shares[n / 2])),
                }
            })
            .collect()
    }

    /// The weighted total of [`FrameCost::terms`].
    pub fn cost(&self, s: &mut Scratch) -> f64 {
        self.terms(s).total(&self.weights)
    }
}

/// `(1/2|S|) Σ_{S∖P} (1 + d_in/τ) + (1/2|P|) Σ_{P∖S} (1 + d_out/τ)`: the seed paper's symmetric
/// silhouette difference, each mismatched pixel weighted by how far it lies from the observed
/// contour (so a limb far outside the silhouette costs more than one a pixel off).
fn silhouette_term(
    view: &View,
    obs: &ViewObservation,
    capsules: &[Capsule],
    mask: &mut Mask,
) -> f64 {
    let Ok(bounds) =
        vision::raster::capsule_silhouette_box_into(&view.camera, &view.rays, capsules, mask)
    else {
        return 1.0;
    };
    let p = mask.data();
    let mut missed = 0.0f32;
    for &(i, c) in &obs.inside {
        // Branch-free: a covered pixel adds nothing.
        missed += c * f32::from(1 - p[i as usize]);
    }
    let (mut area, mut extra) = (0u32, 0.0f32);
    // Only the box the rasteriser drew in can hold model pixels.
    if let Some([x0, y0, x1, y1]) = bounds {
        let w = mask.width() as usize;
        for y in y0..=y1 {
            let row = y * w + x0..y * w + x1 + 1;
            for (&m, &c) in p[row.clone()].iter().zip(&obs.outside_cost[row]) {
                area += u32::from(m);
                extra += f32::from(m) * c;
            }
        }
    }
    let s_term = if obs.inside.is_empty() {
        0.0
    } else {
        f64::from(missed) / (2.0 * obs.inside.len() as f64)
    };
    let p_term = if area == 0 {
        // Nothing of the model in view while something is observed: as bad as missing it all.
        if obs.inside.is_empty() { 0.0 } else { 0.5 }
    } else {
        f64::from(extra) / (2.0 * f64::from(area))
    };
    s_term + p_term
}

/// Occluding-contour points of the capsules as seen by `cam`, projected: along each capsule's
/// axis, the two points where the surface normal is perpendicular to the viewing ray
/// (`n·(X − C) = 0`, the limit of the threshold test on a sampled surface), and the far end's tip.
/// Points hidden behind another capsule are kept: the truncation bounds what they cost, and
/// dropping every point inside the model's own outline (tried) loses the edges of a limb in front of
/// the body, which doubled the tracking error on perfect observations.
fn contour_points(cam: &Camera, capsules: &[Capsule], out: &mut Vec<[f64; 2]>) {
    out.clear();
    let c = cam.centre_world();
    for cap in capsules {
        let axis = cap.b - cap.a;
        let len = axis.norm();
        for k in 0..CONTOUR_STEPS {
            let s = k as f64 / (CONTOUR_STEPS - 1) as f64;
            let p = cap.a + axis * s;
            let r = cap.radius_a + (cap.radius_b - cap.radius_a) * s;
            let view = p - c;
            let side: Vector3<f64> = if len > 1e-9 {
                axis.cross(&view)
            } else {
                view.cross(&Vector3::z())
            };
            let norm = side.norm();
            if norm < 1e-12 {
                continue;
            }
            let u = side / norm;
            for q in [p + u * r, p - u * r] {
                if let Some(px) = cam.project(&q) {
                    out.push([px.x, px.y]);
                }
            }
        }
        if len > 1e-9 {
            let tip: Point3<f64> = cap.b + axis * (cap.radius_b / len);
            if let Some(px) = cam.project(&tip) {
                out.push([px.x, px.y]);
            }
        }
    }
}

/// Mean truncated chamfer distance from the model's contour points to the image edges, and from
/// the sampled image edge points to the model's contour, in units of the truncation.
fn edge_term(obs: &ViewObservation, contour: &[[f64; 2]], grid: &mut PointGrid) -> f64 {
    if contour.is_empty() {
        return 1.0;
    }
    let forward = obs.edge_dt.chamfer_score(contour, Some(EDGE_TRUNCATE_PX)) / EDGE_TRUNCATE_PX;
    if obs.edge_samples.is_empty() {
        return forward;
    }
    let t2 = EDGE_TRUNCATE_PX * EDGE_TRUNCATE_PX;
    grid.build(contour);
    let mut back = 0.0;
    for e in &obs.edge_samples {
        back += grid.nearest_sq(e, t2).sqrt();
    }
    let back = back / (obs.edge_samples.len() as f64 * EDGE_TRUNCATE_PX);
    0.5 * (forward + back)
}

/// Confidence-weighted Geman–McClure reprojection error of the BODY_25 points, or None when the
/// view has no confident keypoint.
fn keypoint_term(cam: &Camera, points: &[Point3<f64>; 25], kp: &[[f64; 3]]) -> Option<f64> {
    let (mut sum, mut weight) = (0.0, 0.0);
    for (p, k) in points.iter().zip(kp) {
        if k[2] <= 0.0 {
            continue;
        }
        let r2 = match cam.project(p) {
            Some(px) => ((px.x - k[0]).powi(2) + (px.y - k[1]).powi(2)) / KEYPOINT_SCALE_PX.powi(2),
            None => f64::INFINITY,
        };
        let rho = if r2.is_finite() { r2 / (1.0 + r2) } else { 1.0 };
        sum += k[2] * rho;
        weight += k[2];
    }
    (weight > 0.0).then(|| sum / weight)
}

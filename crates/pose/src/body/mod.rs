//! The parametric body: a watertight T-pose mesh grown from body proportions, its skinning weights
//! and linear blend skinning, anatomical joint limits, and the capsule proxy the particle filter
//! rasterises. Owns the model; the skeleton comes from [`crate::skeleton`], the capsule type from
//! `vision`.
//!
//! All positions are world metres (Z up, the T-pose facing −Y, the left arm along +X).

mod fit;
mod limits;
pub(crate) mod mesher;
mod proxy;
mod remesh;
mod shape;
mod skin;

use geometry::TriMesh;
use motion::{JointNaming, Skeleton, SourceFrame};
use nalgebra::{Isometry3, Point3, Vector3};

pub use limits::JointLimits;
pub use proxy::{ProxyCapsule, capsule_distance};
pub use skin::{MAX_INFLUENCES, SkinWeights};

use crate::skeleton::{Proportions, body_skeleton};
use shape::BodyShape;

/// What can go wrong building or fitting a body.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// The proportions are not those of a body.
    #[error("invalid body proportions: {0}")]
    Proportions(String),
    /// Meshing produced something that is not a closed manifold (a bug, reported rather than kept).
    #[error("the body mesh is not a closed manifold: {0}")]
    Mesh(String),
    /// No joint naming convention matches the skeleton's joint names.
    #[error("no known joint naming (CMU, Mixamo, LAFAN1, Kinect) matches the skeleton's joints")]
    UnknownNaming,
    /// Too few joints map to measure a body (neither a head or neck over the feet nor a leg).
    #[error("too few joints to measure a body under {naming:?} naming; mapped: {mapped:?}")]
    TooFewJoints {
        /// The naming the joints were read with.
        naming: JointNaming,
        /// The canonical joints that were found.
        mapped: Vec<&'static str>,
    },
}

/// Vertices the mesh aims at; the tests hold it within 5,000–20,000.
const TARGET_VERTICES: f64 = 10_000.0;
/// The clean-up mends every triangle with an angle under this, degrees. The promise is 5°; 8° is
/// reached on every body tried, while 15° makes the clean-up split caps into new caps for minutes.
const CLEAN_MIN_ANGLE_DEG: f64 = 8.0;

/// A body built from proportions: skeleton, rest pose, mesh, skinning weights, joint limits and
/// capsule proxy.
#[derive(Debug, Clone)]
pub struct BodyModel {
    proportions: Proportions,
    skeleton: Skeleton,
    rest_world: Vec<Isometry3<f64>>,
    rest_positions: Vec<Vector3<f64>>,
    mesh: TriMesh,
    weights: SkinWeights,
    limits: Vec<JointLimits>,
    proxy: Vec<ProxyCapsule>,
}

impl BodyModel {
    /// Builds the body of these proportions (checked with [`Proportions::validate`]).
    pub fn new(proportions: &Proportions) -> Result<BodyModel, BodyError> {
        proportions.validate().map_err(BodyError::Proportions)?;
        let skeleton = body_skeleton(proportions);
        let rest_frame = rest_frame(&skeleton);
        let rest_world = skeleton.forward_kinematics(&rest_frame);
        let rest_positions: Vec<Vector3<f64>> =
            rest_world.iter().map(|t| t.translation.vector).collect();
        let shape = BodyShape::new(proportions, &rest_positions);
        let mesh = build_mesh(&shape)?;
        let stature = proportions.height_m / 1.70;
        let weights = skin::compute_weights(&shape, &mesh, &skeleton, &rest_positions, stature);
        let proxy = proxy::proxy_spec(&shape, &rest_positions);
        Ok(BodyModel {
            proportions: *proportions,
            skeleton,
            rest_world,
            rest_positions,
            mesh,
            weights,
            limits: limits::body_limits(),
            proxy,
        })
    }

    /// Fits proportions to `skeleton` (in `source` units and axes): joints are mapped with
    /// [`JointNaming::guess`], rest-pose thigh, shank, upper arm, forearm, hip and shoulder widths,
    /// ankle height and standing height are measured where the joints exist, and the rest comes
    /// from [`Proportions::from_height`].
    pub fn fit(skeleton: &Skeleton, source: &SourceFrame) -> Result<Proportions, BodyError> {
        fit::fit(skeleton, source)
    }

    /// The proportions the body was built from.
    pub fn proportions(&self) -> &Proportions {
        &self.proportions
    }

    /// The skeleton ([`crate::body_skeleton`] of the proportions).
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// The global joint transforms of the rest (T-pose) frame: identity rotations.
    pub fn rest_world(&self) -> &[Isometry3<f64>] {
        &self.rest_world
    }

    /// The rest-pose mesh, world metres.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// The skinning weights, by mesh vertex.
    pub fn weights(&self) -> &SkinWeights {
        &self.weights
    }

    /// Joint limits, by joint index ([`JointLimits::FREE`] for the root and End Sites).
    pub fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    /// The capsule proxy in the rest pose.
    pub fn proxy_spec(&self) -> &[ProxyCapsule] {
        &self.proxy
    }

    /// A channel frame of the skeleton in its rest pose (the root at its rest offset, every angle 0).
    pub fn rest_frame(&self) -> Vec<f64> {
        rest_frame(&self.skeleton)
    }

    /// Whether every rotation channel of `frame` is within the joint limits (false for a frame of
    /// the wrong length or with NaN in it).
    pub fn within_limits(&self, frame: &[f64]) -> bool {
        limits::within(&self.skeleton, &self.limits, frame)
    }

    /// Clamps every rotation channel of `frame` into the joint limits.
    pub fn clamp_to_limits(&self, frame: &mut [f64]) {
        limits::clamp(&self.skeleton, &self.limits, frame)
    }

    /// The mesh posed by linear blend skinning, given every joint's global transform (as
    /// [`Skeleton::forward_kinematics`] gives them for a frame of this skeleton), into `out`.
    /// The rest pose reproduces the rest mesh bit for bit.
    ///
    /// # Panics
    /// If `joint_world` holds fewer transforms than the skeleton has joints (a caller bug).
    pub fn skin_into(&self, joint_world: &[Isometry3<f64>], out: &mut Vec<Point3<f64>>) {
        let blends = self.blends(joint_world);
        skin::skin(self.mesh.vertices(), &self.weights, &blends, out);
    }

    /// The mesh posed by linear blend skinning; see [`BodyModel::skin_into`].
    pub fn skin(&self, joint_world: &[Isometry3<f64>]) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        self.skin_into(joint_world, &mut out);
        out
    }

    /// The capsule proxy posed by the joints' global transforms, into `out`.
    ///
    /// # Panics
    /// If `joint_world` holds fewer transforms than the skeleton has joints (a caller bug).
    pub fn proxy_into(&self, joint_world: &[Isometry3<f64>], out: &mut Vec<vision::Capsule>) {
        let blends = self.blends(joint_world);
        out.clear();
        out.extend(self.proxy.iter().map(|c| vision::Capsule {
            a: skin::apply(&blends[c.joint_a], &c.rest_a),
            b: skin::apply(&blends[c.joint_b], &c.rest_b),
            radius_a: c.radius_a,
            radius_b: c.radius_b,
        }));
    }

    fn blends(&self, joint_world: &[Isometry3<f64>]) -> Vec<skin::BoneBlend> {
        assert!(
            joint_world.len() >= self.rest_positions.len(),
            "{} joint transforms for a skeleton of {} joints",
            joint_world.len(),
            self.rest_positions.len()
        );
        let mut blends = Vec::with_capacity(self.rest_positions.len());
        skin::bone_blends(joint_world, &self.rest_positions, &mut blends);
        blends
    }
}

/// The rest frame: position channels keep the joint's offset, rotations are zero.
fn rest_frame(skeleton: &Skeleton) -> Vec<f64> {
    let mut frame = vec![0.0; skeleton.channel_count()];
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let start = skeleton.channel_start(j);
        for (k, c) in joint.channels.iter().enumerate() {
            if !c.is_rotation() {
                frame[start + k] = joint.offset[c.axis()];
            }
        }
    }
    frame
}

/// Meshes the shape's zero set, then remeshes it to about [`TARGET_VERTICES`] well-shaped triangles.
fn build_mesh(shape: &BodyShape) -> Result<TriMesh, BodyError> {
    let (lo, hi) = shape.bounds();
    // A grid spacing of 0.6 × the thinnest part's radius puts at least three samples across it,
    // which is what keeps the mitten from breaking up.
    let h_m = 0.6 * shape.min_feature_radius_m();
    // The ellipsoid bound and the smooth union can change faster than 1 per metre; 2 is safe.
    let (vertices, faces) = mesher::marching_tetrahedra(|p| shape.distance(p), lo, hi, h_m, 2.0);
    let cap_m = size_cap(shape, &vertices, &faces);
    let mut remesher = remesh::Remesher::new(shape, vertices, faces, cap_m);
    remesher.coarsen();
    remesher.remesh(6);
    remesher.clean_angles(CLEAN_MIN_ANGLE_DEG, 40);
    let (vertices, faces) = remesher.finish();
    let mesh = TriMesh::new(vertices, faces).map_err(|e| BodyError::Mesh(e.to_string()))?;
    let report = mesh.report();
    if !report.is_closed_manifold() {
        return Err(BodyError::Mesh(format!("{report:?}")));
    }
    Ok(mesh)
}

/// The cap on edge length that makes an isotropic mesh of the local sizes have about
/// [`TARGET_VERTICES`] vertices: an equilateral mesh of edge `L` has `2 / (√3/4 · L²)` faces per
/// unit area and half as many vertices as faces.
fn size_cap(shape: &BodyShape, vertices: &[Point3<f64>], faces: &[[usize; 3]]) -> f64 {
    let samples: Vec<(f64, f64)> = faces
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i]);
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            let centroid = Point3::from((a.coords + b.coords + c.coords) / 3.0);
            (area, shape.local_size_m(&centroid))
        })
        .collect();
    let count = |cap: f64| {
        samples
            .iter()
            .map(|&(area, size)| {
                let l = size.min(cap);
                area / (3f64.sqrt() / 4.0 * l * l) / 2.0
            })
            .sum::<f64>()
    };
    let (mut lo, mut hi) = (1e-3, 0.2);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if count(mid) > TARGET_VERTICES {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests;

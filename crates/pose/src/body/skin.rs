//! Skinning: per-vertex joint weights of the rest mesh, and linear blend skinning of a pose. Owns the
//! weights and the per-pose bone transforms; the shape decides which part each vertex sits on.

use geometry::TriMesh;
use motion::Skeleton;
use nalgebra::{Isometry3, Point3, Vector3};

use super::shape::{BodyShape, TRUNK_JOINTS};
use crate::skeleton::joint;

/// Most joints that move one vertex.
pub const MAX_INFLUENCES: usize = 4;

/// Per-vertex joint weights: up to [`MAX_INFLUENCES`] joints, weights ≥ 0 summing to 1 (unused slots
/// have weight 0 and joint 0).
#[derive(Debug, Clone, PartialEq)]
pub struct SkinWeights {
    pub(crate) joints: Vec<[u16; MAX_INFLUENCES]>,
    pub(crate) weights: Vec<[f64; MAX_INFLUENCES]>,
}

impl SkinWeights {
    /// The joints and weights of vertex `v`.
    pub fn of(&self, v: usize) -> ([u16; MAX_INFLUENCES], [f64; MAX_INFLUENCES]) {
        (self.joints[v], self.weights[v])
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Whether there are no vertices.
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }
}

/// Width of the weight falloff away from a part's surface, as a share of stature (metres at 1.70 m).
const FALLOFF: f64 = 0.015;
/// Iterations of Laplacian smoothing of the weights over the mesh.
const SMOOTHING: usize = 4;

/// Computes the weights: each part gives its joint a Gaussian falloff of the vertex's distance to
/// the part's surface (so a vertex is dominated by the part it sits on), the trunk parts share
/// theirs among the spine joints by height, then the weights are smoothed over the mesh, and only
/// joints near the dominant one in the skeleton (and not on the other side of the body) keep any.
pub(crate) fn compute_weights(
    shape: &BodyShape,
    mesh: &TriMesh,
    skeleton: &Skeleton,
    rest: &[Vector3<f64>],
    stature: f64,
) -> SkinWeights {
    let n_joints = skeleton.len();
    let sigma = FALLOFF * stature;
    // Heights at which each trunk joint's share peaks: the middle of the segment it drives.
    let top = [joint::SPINE, joint::SPINE1, joint::SPINE2, joint::NECK];
    let trunk_z: Vec<f64> = TRUNK_JOINTS
        .iter()
        .zip(top)
        .map(|(&j, k)| 0.5 * (rest[j].z + rest[k].z))
        .collect();
    let trunk_parts = [shape.index.pelvis, shape.index.abdomen, shape.index.chest];

    let mut dense: Vec<Vec<f64>> = mesh
        .vertices()
        .iter()
        .map(|p| {
            let mut w = vec![0.0f64; n_joints];
            for (i, part) in shape.parts.iter().enumerate() {
                let d = part.solid.distance(p).max(0.0);
                let g = (-(d / sigma).powi(2)).exp();
                if trunk_parts.contains(&i) {
                    for (k, share) in trunk_shares(p.z, &trunk_z).into_iter().enumerate() {
                        let j = TRUNK_JOINTS[k];
                        w[j] = w[j].max(g * share);
                    }
                } else {
                    w[part.joint] = w[part.joint].max(g);
                }
            }
            w
        })
        .collect();

    let neighbours = vertex_neighbours(mesh);
    for _ in 0..SMOOTHING {
        dense = (0..dense.len())
            .map(|v| {
                let ring = &neighbours[v];
                (0..n_joints)
                    .map(|j| {
                        let mean = ring.iter().map(|&u| dense[u][j]).sum::<f64>()
                            / ring.len().max(1) as f64;
                        0.5 * dense[v][j] + 0.5 * mean
                    })
                    .collect()
            })
            .collect();
    }

    let hops = tree_distances(skeleton);
    let side = |j: usize| {
        let name = &skeleton.joints()[j].name;
        if name.starts_with("Left") {
            1
        } else if name.starts_with("Right") {
            -1
        } else {
            0
        }
    };
    let mut joints = Vec::with_capacity(dense.len());
    let mut weights = Vec::with_capacity(dense.len());
    for w in &dense {
        let dominant = (0..n_joints)
            .max_by(|&a, &b| w[a].total_cmp(&w[b]))
            .unwrap_or(joint::HIPS);
        let mut ranked: Vec<(usize, f64)> = (0..n_joints)
            .filter(|&j| hops[dominant][j] <= 2 && side(j) * side(dominant) >= 0 && w[j] > 0.0)
            .map(|j| (j, w[j]))
            .collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
        ranked.truncate(MAX_INFLUENCES);
        // Influences under 1 % of the dominant one only cost time in skinning.
        let lead = ranked.first().map_or(0.0, |r| r.1);
        ranked.retain(|r| r.1 >= 0.01 * lead);
        let total: f64 = ranked.iter().map(|r| r.1).sum();
        let mut js = [0u16; MAX_INFLUENCES];
        let mut ws = [0.0; MAX_INFLUENCES];
        if total > 0.0 {
            for (k, &(j, x)) in ranked.iter().enumerate() {
                js[k] = j as u16;
                ws[k] = x / total;
            }
        } else {
            // Unreachable for a vertex on the surface (its own part weighs 1); the root is safe.
            js[0] = joint::HIPS as u16;
            ws[0] = 1.0;
        }
        joints.push(js);
        weights.push(ws);
    }
    SkinWeights { joints, weights }
}

/// Shares of the trunk joints at height `z`: a piecewise-linear partition of unity peaking at each
/// joint's segment middle.
fn trunk_shares(z: f64, peaks: &[f64]) -> [f64; 4] {
    let mut s = [0.0; 4];
    if z <= peaks[0] {
        s[0] = 1.0;
    } else if z >= peaks[3] {
        s[3] = 1.0;
    } else {
        for k in 0..3 {
            if z >= peaks[k] && z <= peaks[k + 1] {
                let t = (z - peaks[k]) / (peaks[k + 1] - peaks[k]);
                s[k] = 1.0 - t;
                s[k + 1] = t;
                break;
            }
        }
    }
    s
}

fn vertex_neighbours(mesh: &TriMesh) -> Vec<Vec<usize>> {
    let mut n = vec![Vec::new(); mesh.vertex_count()];
    for t in mesh.faces() {
        for e in 0..3 {
            n[t[e]].push(t[(e + 1) % 3]);
            n[t[e]].push(t[(e + 2) % 3]);
        }
    }
    for ring in &mut n {
        ring.sort_unstable();
        ring.dedup();
    }
    n
}

/// Edges between every pair of joints in the skeleton's tree.
fn tree_distances(skeleton: &Skeleton) -> Vec<Vec<usize>> {
    let n = skeleton.len();
    let mut adj = vec![Vec::new(); n];
    for (j, jt) in skeleton.joints().iter().enumerate() {
        if let Some(p) = jt.parent {
            adj[j].push(p);
            adj[p].push(j);
        }
    }
    (0..n)
        .map(|s| {
            let mut d = vec![usize::MAX; n];
            d[s] = 0;
            let mut queue = std::collections::VecDeque::from([s]);
            while let Some(u) = queue.pop_front() {
                for &v in &adj[u] {
                    if d[v] == usize::MAX {
                        d[v] = d[u] + 1;
                        queue.push_back(v);
                    }
                }
            }
            d
        })
        .collect()
}

/// One joint's skinning transform as `R − I` (row-major) and `t − R·b`, so that a rest point `v`
/// moves to `v + (R − I)·v + (t − R·b)`: exactly `v` when `R = I` and `t = b`.
pub(crate) type BoneBlend = [f64; 12];

/// The skinning transforms of a pose, given each joint's global transform and rest position.
pub(crate) fn bone_blends(
    joint_world: &[Isometry3<f64>],
    rest: &[Vector3<f64>],
    out: &mut Vec<BoneBlend>,
) {
    out.clear();
    for (iso, b) in joint_world.iter().zip(rest) {
        let r = iso.rotation.to_rotation_matrix().into_inner();
        let c = iso.translation.vector - r * b;
        out.push([
            r[(0, 0)] - 1.0,
            r[(0, 1)],
            r[(0, 2)],
            r[(1, 0)],
            r[(1, 1)] - 1.0,
            r[(1, 2)],
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)] - 1.0,
            c.x,
            c.y,
            c.z,
        ]);
    }
}

/// Applies a blend to a point: `v + (R − I)·v + c`.
pub(crate) fn apply(m: &BoneBlend, v: &Point3<f64>) -> Point3<f64> {
    Point3::new(
        v.x + (m[0] * v.x + m[1] * v.y + m[2] * v.z + m[9]),
        v.y + (m[3] * v.x + m[4] * v.y + m[5] * v.z + m[10]),
        v.z + (m[6] * v.x + m[7] * v.y + m[8] * v.z + m[11]),
    )
}

/// Linear blend skinning of `rest_vertices` by `blends`.
pub(crate) fn skin(
    rest_vertices: &[Point3<f64>],
    weights: &SkinWeights,
    blends: &[BoneBlend],
    out: &mut Vec<Point3<f64>>,
) {
    out.clear();
    out.reserve(rest_vertices.len());
    for ((v, js), ws) in rest_vertices
        .iter()
        .zip(&weights.joints)
        .zip(&weights.weights)
    {
        // Blend the transforms first (12 multiply-adds per influence), then apply once.
        let mut m = [0.0; 12];
        for k in 0..MAX_INFLUENCES {
            let w = ws[k];
            if w == 0.0 {
                break;
            }
            let b = &blends[js[k] as usize];
            for i in 0..12 {
                m[i] += w * b[i];
            }
        }
        out.push(apply(&m, v));
    }
}

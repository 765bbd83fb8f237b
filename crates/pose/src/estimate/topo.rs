//! The topology term `D_topo`: heat-diffusion distances between farthest-point samples of the body
//! model and their closest points on the per-frame shape (the visual hull's surface), compared both
//! ways.
//!
//! Heat distances `d_t²(i,j) = Σ_k e^{−tλ_k}(φ_ik − φ_jk)²` are intrinsic: they do not change when a
//! limb bends (skinning is near-isometric), so the model's are computed once on the T-pose mesh and
//! reused for every pose. What changes is where the model's samples land on the observed shape: a
//! hypothesis that puts an arm where the hull has the torso maps two points far apart on the body
//! (hand, hip) onto points close together on the hull, and the distance matrices disagree. The
//! hull's own eigenbasis is computed once per frame on a small mesh; that solve is the term's cost
//! driver. Each matrix is divided by its mean, so the hull's extra girth and a different mesh
//! resolution do not matter, only the pattern of near and far.

use geometry::eigen::{EigenOptions, smallest_eigenpairs};
use geometry::heat::{default_time, heat_embedding};
use geometry::laplacian::cotan_laplacian;
use geometry::sampling::farthest_point_sampling;
use geometry::spatial::PointIndex;
use geometry::{GeometryError, TriMesh};
use nalgebra::{Isometry3, Point3};

use crate::body::BodyModel;

/// Model samples whose closest hull points are compared (the `P → P′` direction).
const MODEL_SAMPLES: usize = 48;
/// Denser model samples among which each hull sample finds its closest model point (`Q → Q′`).
const MODEL_DENSE: usize = 192;
/// Hull samples (`Q`).
const HULL_SAMPLES: usize = 48;
/// Eigenpairs of each Laplacian.
const EIGENPAIRS: usize = 24;

/// Heat distances among samples of one mesh, each matrix normalised by its mean.
fn heat_matrix(embedding: &geometry::Mat<f64>, rows: &[usize]) -> Vec<f64> {
    let n = rows.len();
    let dim = embedding.ncols();
    let mut d = vec![0.0; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let mut s = 0.0;
            for k in 0..dim {
                let t = embedding[(rows[i], k)] - embedding[(rows[j], k)];
                s += t * t;
            }
            d[i * n + j] = s.sqrt();
            d[j * n + i] = s.sqrt();
        }
    }
    normalise(&mut d, n);
    d
}

fn normalise(d: &mut [f64], n: usize) {
    let pairs = (n * n.saturating_sub(1)).max(1) as f64;
    let mean = d.iter().sum::<f64>() / pairs;
    if mean > 0.0 {
        d.iter_mut().for_each(|v| *v /= mean);
    }
}

/// The heat embedding (rows = vertices) of a mesh at time `TIME_IN_FIRST_MODE / λ₁`.
///
/// The time is set by the first non-zero eigenvalue, not by the truncation (`default_time`): at
/// the truncation's time, heat has not yet spread past a few centimetres, and every pair of points
/// farther apart than that is equally far — hand and hip as far as hand and foot — so the term
/// could not tell an arm on the torso from an arm in the air. At a time on the scale of the first
/// mode the distance grows along the body, part by part, which is what the term compares.
fn embedding(mesh: &TriMesh) -> Result<geometry::Mat<f64>, GeometryError> {
    let lap = cotan_laplacian(mesh)?;
    let k = EIGENPAIRS.min(mesh.vertex_count().saturating_sub(1)).max(2);
    let eig = smallest_eigenpairs(&lap, k, &EigenOptions::default())?;
    let first =
        eig.values
            .iter()
            .copied()
            .find(|&v| v > 1e-9)
            .ok_or(GeometryError::InvalidParameter {
                name: "spectrum",
                reason: "no positive eigenvalue".into(),
            })?;
    // The truncation must still be invisible at this time.
    let t = (TIME_IN_FIRST_MODE / first).max(default_time(&eig.values).unwrap_or(0.0));
    heat_embedding(&eig, t)
}

/// Diffusion time in units of `1/λ₁`.
const TIME_IN_FIRST_MODE: f64 = 0.5;

/// What the term needs of the body, computed once per body.
#[derive(Debug, Clone)]
pub struct TopoModel {
    /// Mesh vertex of each dense sample (the first [`MODEL_SAMPLES`] are the `P` samples: farthest-point
    /// order is prefix-stable).
    samples: Vec<usize>,
    /// Normalised heat distances among the dense samples, row-major.
    dist: Vec<f64>,
    /// Normalised heat distances among the `P` samples (a sub-block of `dist`, renormalised).
    dist_p: Vec<f64>,
}

/// One frame's observed shape: its surface points, their index, samples and heat distances.
pub struct TopoFrame {
    index: PointIndex,
    embedding: geometry::Mat<f64>,
    /// Surface points of the hull's samples `Q`.
    q_points: Vec<Point3<f64>>,
    /// Normalised heat distances among `Q`.
    dist_q: Vec<f64>,
    /// Normalisation of hull heat distances (their mean over `Q`), for the `P′` matrix.
    scale: f64,
}

/// Per-thread buffers of the term.
#[derive(Debug, Default)]
pub struct TopoScratch {
    blends: Vec<Isometry3<f64>>,
    points: Vec<Point3<f64>>,
    hits: Vec<usize>,
}

impl TopoModel {
    /// Samples the body's T-pose mesh and computes their heat distances.
    pub fn new(body: &BodyModel) -> Result<TopoModel, GeometryError> {
        let mesh = body.mesh();
        let emb = embedding(mesh)?;
        let dense = MODEL_DENSE.min(mesh.vertex_count());
        let samples = farthest_point_sampling(mesh.vertices(), dense, 0)?;
        let dist = heat_matrix(&emb, &samples);
        let p = MODEL_SAMPLES.min(samples.len());
        let dist_p = heat_matrix(&emb, &samples[..p]);
        Ok(TopoModel {
            samples,
            dist,
            dist_p,
        })
    }

    /// `D_topo` of the pose with joint transforms `fk` against `frame`: the mean absolute
    /// difference of normalised heat distances, averaged over both directions.
    pub fn term(
        &self,
        body: &BodyModel,
        fk: &[Isometry3<f64>],
        frame: &TopoFrame,
        s: &mut TopoScratch,
    ) -> f64 {
        // Skin only the samples.
        s.blends.clear();
        s.blends.extend(
            fk.iter()
                .zip(body.rest_world())
                .map(|(w, r)| w * r.inverse()),
        );
        s.points.clear();
        let verts = body.mesh().vertices();
        for &v in &self.samples {
            let (joints, weights) = body.weights().of(v);
            let mut p = nalgebra::Vector3::zeros();
            for (j, w) in joints.iter().zip(weights) {
                if w > 0.0 {
                    p += (s.blends[usize::from(*j)] * verts[v]).coords * w;
                }
            }
            s.points.push(Point3::from(p));
        }
        let np = MODEL_SAMPLES.min(self.samples.len());
        // P → P′: where the model's samples land on the hull.
        let Ok(near) = frame.index.nearest(&s.points[..np]) else {
            return 1.0;
        };
        let dim = frame.embedding.ncols();
        let mut forward = 0.0;
        for i in 0..np {
            for j in i + 1..np {
                let (a, b) = (near[i].index, near[j].index);
                let mut d2 = 0.0;
                for k in 0..dim {
                    let t = frame.embedding[(a, k)] - frame.embedding[(b, k)];
                    d2 += t * t;
                }
                forward += (d2.sqrt() / frame.scale - self.dist_p[i * np + j]).abs();
            }
        }
        forward /= (np * (np - 1) / 2).max(1) as f64;
        // Q → Q′: where the hull's samples land on the model.
        s.hits.clear();
        for q in &frame.q_points {
            let mut best = (f64::INFINITY, 0usize);
            for (m, p) in s.points.iter().enumerate() {
                let d = (p - q).norm_squared();
                if d < best.0 {
                    best = (d, m);
                }
            }
            s.hits.push(best.1);
        }
        let (nq, nd) = (frame.q_points.len(), self.samples.len());
        let mut backward = 0.0;
        for i in 0..nq {
            for j in i + 1..nq {
                let model = self.dist[s.hits[i] * nd + s.hits[j]];
                backward += (frame.dist_q[i * nq + j] - model).abs();
            }
        }
        backward /= (nq * nq.saturating_sub(1) / 2).max(1) as f64;
        0.5 * (forward + backward)
    }
}

impl std::fmt::Debug for TopoFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopoFrame")
            .field("vertices", &self.embedding.nrows())
            .field("modes", &self.embedding.ncols())
            .field("samples", &self.q_points.len())
            .field("scale", &self.scale)
            .finish()
    }
}

impl TopoFrame {
    /// The frame's shape from a closed surface mesh (the visual hull's, or in tests any mesh).
    pub fn from_mesh(mesh: &TriMesh) -> Result<TopoFrame, GeometryError> {
        let emb = embedding(mesh)?;
        let nq = HULL_SAMPLES.min(mesh.vertex_count());
        let q = farthest_point_sampling(mesh.vertices(), nq, 0)?;
        let mut raw = vec![0.0; nq * nq];
        let dim = emb.ncols();
        for i in 0..nq {
            for j in i + 1..nq {
                let mut s = 0.0;
                for k in 0..dim {
                    let t = emb[(q[i], k)] - emb[(q[j], k)];
                    s += t * t;
                }
                raw[i * nq + j] = s.sqrt();
                raw[j * nq + i] = s.sqrt();
            }
        }
        let pairs = (nq * nq.saturating_sub(1)).max(1) as f64;
        let scale = (raw.iter().sum::<f64>() / pairs).max(1e-12);
        let dist_q = raw.iter().map(|v| v / scale).collect();
        Ok(TopoFrame {
            index: PointIndex::new(mesh.vertices())?,
            q_points: q.iter().map(|&i| mesh.vertices()[i]).collect(),
            embedding: emb,
            dist_q,
            scale,
        })
    }

    /// The frame's shape from an inside/outside field (positive inside, zero on the surface), meshed
    /// by marching tetrahedra at spacing `h_m` inside `lo`–`hi`; `None` when the field has no surface.
    pub fn from_field(
        field: impl Fn(&Point3<f64>) -> f64,
        lo: Point3<f64>,
        hi: Point3<f64>,
        h_m: f64,
    ) -> Result<Option<TopoFrame>, GeometryError> {
        // The mesher wants negative inside.
        let (verts, faces) =
            crate::body::mesher::marching_tetrahedra(|p| -field(p), lo, hi, h_m, 2.0 / h_m);
        if faces.len() < 8 {
            return Ok(None);
        }
        let mesh = TriMesh::new(verts, faces)?;
        TopoFrame::from_mesh(&mesh).map(Some)
    }
}

//! Geometry kernels for Orchesis: triangle meshes, the cotangent Laplace–Beltrami operator, sparse generalized
//! eigenpairs, heat-kernel distances, farthest-point sampling, KD-tree queries and the exact Euclidean distance
//! transform.
//!
//! Everything here is pure compute over slices and matrices: no I/O, no clock, no database. Parallelism comes only
//! from rayon (directly, or through faer and kiddo), so callers control it with the rayon thread pool they run us in.

pub mod edt;
pub mod eigen;
mod error;
pub mod heat;
pub mod laplacian;
pub mod mesh;
pub mod rng;
pub mod sampling;
pub mod spatial;

pub use edt::DistanceField;
pub use eigen::{EigenMethod, EigenOptions, Eigenpairs, smallest_eigenpairs};
pub use error::GeometryError;
pub use laplacian::{CotanLaplacian, cotan_laplacian};
pub use mesh::{MeshReport, TriMesh};

/// Dense column-major matrix type used for eigenvectors and distance matrices (re-exported from faer).
pub use faer::Mat;
/// Sparse column-major matrix type used for the stiffness matrix (re-exported from faer).
pub use faer::sparse::SparseColMat;
/// Small fixed-size geometry types used in the public API (re-exported from nalgebra).
pub use nalgebra::{Point3, Vector3};

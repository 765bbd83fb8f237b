//! The crate's error type: every way an input can be rejected, with the offending data in the variant.

/// Errors returned by the geometry kernels. Each variant names what was wrong with the input.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GeometryError {
    /// A face refers to a vertex index that does not exist.
    #[error("face {face} refers to vertex {index}, but the mesh has {vertex_count} vertices")]
    IndexOutOfRange {
        face: usize,
        index: usize,
        vertex_count: usize,
    },
    /// A face repeats a vertex, so it has no interior at all.
    #[error("face {face} repeats a vertex: {indices:?}")]
    RepeatedVertex { face: usize, indices: [usize; 3] },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFiniteVertex { vertex: usize },
    /// The mesh has no faces (or no vertices) where some are needed.
    #[error("the mesh is empty")]
    EmptyMesh,
    /// Buffer length does not match the stated dimensions.
    #[error("expected {expected} values, got {actual}")]
    SizeMismatch { expected: usize, actual: usize },
    /// A parameter is outside its valid range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// A point index is outside the point set.
    #[error("point index {index} out of range for {count} points")]
    PointOutOfRange { index: usize, count: usize },
    /// The shifted stiffness matrix could not be factorized (it is not positive definite).
    #[error("sparse Cholesky factorization failed: {0}")]
    Factorization(String),
    /// The dense projected eigenproblem failed to converge.
    #[error("dense eigendecomposition failed: {0}")]
    DenseEigen(String),
    /// The iterative eigensolver stopped before all requested pairs converged.
    #[error("eigensolver converged {converged} of {requested} eigenpairs in {restarts} restarts")]
    NotConverged {
        converged: usize,
        requested: usize,
        restarts: usize,
    },
}

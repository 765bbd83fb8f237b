//! The cotangent Laplace–Beltrami operator: sparse stiffness matrix `L` and lumped mixed-Voronoi mass matrix `M`.
//!
//! Sign convention: `L` is positive semi-definite, `L_ij = -(cot α_ij + cot β_ij)/2` for neighbours and
//! `L_ii = -Σ_j L_ij`, so `L φ = λ M φ` has eigenvalues `0 = λ_0 ≤ λ_1 ≤ …` (the unit sphere gives `l(l+1)`).
//! Does not solve anything; eigenpairs live in `eigen`.
//!
//! Degenerate input is handled deliberately, never producing NaN:
//! - a face whose doubled area `|e1 × e2|` is at most `1e-14 ×` the sum of its squared edge lengths (or is not
//!   finite) is treated as having no interior: it adds nothing to `L` or `M`;
//! - a needle face whose largest `|cot|` exceeds [`COT_MAX`] has its whole element stiffness scaled by
//!   `COT_MAX / max|cot|`. Scaling the three cotangents together keeps the element matrix positive
//!   semi-definite (the cotangent identity `c0c1 + c1c2 + c2c0 = 1` becomes `s² > 0`), whereas clamping one
//!   cotangent alone would not; it bounds the conditioning at the price of under-weighting such faces.

use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use rayon::prelude::*;

use crate::{GeometryError, TriMesh};

/// Largest cotangent magnitude a face may contribute (an angle of about 5.7·10⁻⁵ degrees); see the module docs.
pub const COT_MAX: f64 = 1e6;

/// Relative doubled-area floor below which a face counts as degenerate; see the module docs.
const DEGENERATE_REL: f64 = 1e-14;

/// The stiffness and mass matrices of a mesh.
#[derive(Debug, Clone)]
pub struct CotanLaplacian {
    /// Symmetric `n × n` stiffness matrix with both triangles stored, sorted row indices, and every diagonal entry
    /// present (possibly zero). Column-major, which equals row-major for a symmetric matrix.
    pub stiffness: SparseColMat<usize, f64>,
    /// Diagonal of the lumped mass matrix: each vertex's mixed Voronoi area (Meyer et al. 2003).
    pub mass: Vec<f64>,
    /// Number of faces skipped as degenerate.
    pub degenerate_faces: usize,
    /// Number of needle faces whose stiffness was scaled down.
    pub clamped_faces: usize,
}

/// Per-face result: half-cotangent weight of the edge opposite each corner, and each corner's mass share.
#[derive(Clone, Copy, Default)]
struct FaceTerms {
    half_cot: [f64; 3],
    mass: [f64; 3],
    degenerate: bool,
    clamped: bool,
}

fn face_terms(mesh: &TriMesh, f: &[usize; 3]) -> FaceTerms {
    let v = mesh.vertices();
    let p = [v[f[0]].coords, v[f[1]].coords, v[f[2]].coords];
    // e[i] is the edge opposite corner i.
    let e = [p[2] - p[1], p[0] - p[2], p[1] - p[0]];
    let len2 = [
        e[0].norm_squared(),
        e[1].norm_squared(),
        e[2].norm_squared(),
    ];
    let double_area = e[1].cross(&e[2]).norm();
    let scale = len2[0] + len2[1] + len2[2];
    let proper = double_area.is_finite() && double_area > DEGENERATE_REL * scale;
    if !proper {
        return FaceTerms {
            degenerate: true,
            ..FaceTerms::default()
        };
    }
    // cot at corner i = (u·w)/|u×w| with u, w the edges leaving corner i; u·w = -(e_j·e_k).
    let cot: [f64; 3] = std::array::from_fn(|i| -e[(i + 1) % 3].dot(&e[(i + 2) % 3]) / double_area);
    let area = 0.5 * double_area;
    let mass = if let Some(obtuse) = (0..3).find(|&i| cot[i] < 0.0) {
        let mut m = [0.25 * area; 3];
        m[obtuse] = 0.5 * area;
        m
    } else {
        // Circumcentric Voronoi area: corner i gets (|e_k|² cot_k + |e_j|² cot_j) / 8 over its two edges.
        std::array::from_fn(|i| {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            (len2[k] * cot[k] + len2[j] * cot[j]) / 8.0
        })
    };
    let biggest = cot.iter().fold(0.0f64, |a, c| a.max(c.abs()));
    let (s, clamped) = if biggest > COT_MAX {
        (COT_MAX / biggest, true)
    } else {
        (1.0, false)
    };
    FaceTerms {
        half_cot: cot.map(|c| 0.5 * s * c),
        mass,
        degenerate: false,
        clamped,
    }
}

/// Builds the cotangent stiffness matrix and mixed-Voronoi mass of `mesh`.
///
/// Runs in `O(F)` time: per-face terms in parallel, then a counting sort of the six half-edge weights per face
/// into rows. Boundary edges simply have one face's weight (natural Neumann boundary).
pub fn cotan_laplacian(mesh: &TriMesh) -> Result<CotanLaplacian, GeometryError> {
    let n = mesh.vertex_count();
    let faces = mesh.faces();
    if n == 0 || faces.is_empty() {
        return Err(GeometryError::EmptyMesh);
    }
    let terms: Vec<FaceTerms> = faces
        .par_iter()
        .with_min_len(4096)
        .map(|f| face_terms(mesh, f))
        .collect();

    let mut mass = vec![0.0; n];
    let mut row_start = vec![0usize; n + 1];
    for f in faces {
        for &v in f {
            row_start[v + 1] += 2;
        }
    }
    for v in 0..n {
        row_start[v + 1] += row_start[v];
    }
    let mut fill = row_start.clone();
    let mut entries: Vec<(usize, f64)> = vec![(0, 0.0); row_start[n]];
    let (mut degenerate_faces, mut clamped_faces) = (0, 0);
    for (f, t) in faces.iter().zip(&terms) {
        degenerate_faces += usize::from(t.degenerate);
        clamped_faces += usize::from(t.clamped);
        for i in 0..3 {
            let (a, b, c) = (f[i], f[(i + 1) % 3], f[(i + 2) % 3]);
            mass[a] += t.mass[i];
            // Corner i's cotangent weights edge (b, c).
            entries[fill[b]] = (c, t.half_cot[i]);
            fill[b] += 1;
            entries[fill[c]] = (b, t.half_cot[i]);
            fill[c] += 1;
        }
    }

    // Sort each row by column and merge duplicate neighbours; then lay out CSC with the diagonal in place.
    let mut unique = vec![0usize; n];
    for v in 0..n {
        let row = &mut entries[row_start[v]..row_start[v + 1]];
        row.sort_unstable_by_key(|e| e.0);
        let mut w = 0;
        for r in 0..row.len() {
            if w > 0 && row[w - 1].0 == row[r].0 {
                row[w - 1].1 += row[r].1;
            } else {
                row[w] = row[r];
                w += 1;
            }
        }
        unique[v] = w;
    }
    let mut col_ptr = Vec::with_capacity(n + 1);
    col_ptr.push(0usize);
    for v in 0..n {
        col_ptr.push(col_ptr[v] + unique[v] + 1);
    }
    let nnz = col_ptr[n];
    let mut row_idx = Vec::with_capacity(nnz);
    let mut values = Vec::with_capacity(nnz);
    for v in 0..n {
        let row = &entries[row_start[v]..row_start[v] + unique[v]];
        let diag: f64 = row.iter().map(|e| e.1).sum();
        let split = row.partition_point(|e| e.0 < v);
        for &(c, w) in &row[..split] {
            row_idx.push(c);
            values.push(-w);
        }
        row_idx.push(v);
        values.push(diag);
        for &(c, w) in &row[split..] {
            row_idx.push(c);
            values.push(-w);
        }
    }
    let symbolic = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
    Ok(CotanLaplacian {
        stiffness: SparseColMat::new(symbolic, values),
        mass,
        degenerate_faces,
        clamped_faces,
    })
}

impl CotanLaplacian {
    /// Number of vertices.
    pub fn dim(&self) -> usize {
        self.mass.len()
    }

    /// `y = L x` for a vector `x` of length `n`.
    pub fn apply_stiffness(&self, x: &[f64]) -> Result<Vec<f64>, GeometryError> {
        let n = self.dim();
        if x.len() != n {
            return Err(GeometryError::SizeMismatch {
                expected: n,
                actual: x.len(),
            });
        }
        let l = self.stiffness.as_ref();
        let (cp, ri, val) = (l.col_ptr(), l.row_idx(), l.val());
        // Symmetric storage, so the column loop computes rows as well.
        Ok((0..n)
            .map(|j| (cp[j]..cp[j + 1]).map(|p| val[p] * x[ri[p]]).sum())
            .collect())
    }

    /// `L - σ M` with the same sparsity pattern (used by shift-invert).
    pub fn shifted(&self, sigma: f64) -> SparseColMat<usize, f64> {
        let mut shifted = self.stiffness.clone();
        let (cp, ri) = (self.stiffness.col_ptr(), self.stiffness.row_idx());
        let values = shifted.val_mut();
        for j in 0..self.dim() {
            if let Some(p) = (cp[j]..cp[j + 1]).find(|&p| ri[p] == j) {
                values[p] -= sigma * self.mass[j];
            }
        }
        shifted
    }
}

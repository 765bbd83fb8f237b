//! Heat kernel, heat-kernel signature and heat-diffusion distances from a truncated Laplace–Beltrami spectrum.
//!
//! With M-orthonormal eigenpairs `(λ_k, φ_k)`, `h_t(p, q) = Σ_k e^{−tλ_k} φ_k(p) φ_k(q)` and
//! `d_t²(p, q) = Σ_{k≥1} e^{−tλ_k} (φ_k(p) − φ_k(q))²`. The `k = 0` term is skipped in distances: on a connected
//! mesh `φ_0` is constant and contributes nothing. Distances are computed as `‖x_p‖² + ‖x_q‖² − 2 x_p·x_q` in
//! the heat embedding `x_p = (e^{−tλ_k/2} φ_k(p))_{k≥1}`, one GEMM per time, clamped at zero against rounding.
//!
//! Scale: under `x → s x` the spectrum becomes `λ/s²` and M-orthonormal `φ` become `φ/s`; with `t` scaled by `s²`
//! (as [`default_time`] is) `d_t²` scales by `1/s²`, so `area · d_t²` is scale invariant. Owns no eigensolver.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

// The GEMMs here are small (m × k by k × m with m ≈ 500, k ≈ 100); faer's parallel kernels synchronise with
// spinning barriers that cost more than they save at this size on a shared machine, so they run sequentially.

use crate::{Eigenpairs, GeometryError};

/// The default diffusion time `t = 4 ln 10 / λ_max`, where `λ_max` is the largest eigenvalue in the truncated
/// spectrum: the smallest time at which every dropped mode (all have `λ ≥ λ_max`) is damped by at least `10⁻⁴`
/// relative to the constant mode, so truncation error is invisible, while the low modes keep detail.
/// Returns `None` for an empty or non-positive spectrum.
pub fn default_time(values: &[f64]) -> Option<f64> {
    let lmax = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (lmax > 0.0 && lmax.is_finite()).then(|| 4.0 * std::f64::consts::LN_10 / lmax)
}

fn check_points(points: &[usize], n: usize) -> Result<(), GeometryError> {
    match points.iter().find(|&&p| p >= n) {
        Some(&index) => Err(GeometryError::PointOutOfRange { index, count: n }),
        None => Ok(()),
    }
}

fn check_times(times: &[f64]) -> Result<(), GeometryError> {
    if times.iter().any(|t| !(t.is_finite() && *t >= 0.0)) {
        return Err(GeometryError::InvalidParameter {
            name: "times",
            reason: "need finite t ≥ 0".into(),
        });
    }
    Ok(())
}

/// Rows `points` of the eigenvectors from mode `first` on, each mode weighted by `e^{−tλ/2}`.
fn embed(eig: &Eigenpairs, points: &[usize], first: usize, t: f64) -> Mat<f64> {
    let k = eig.values.len();
    let dims = k.saturating_sub(first);
    let mut x = Mat::<f64>::zeros(points.len(), dims);
    for c in 0..dims {
        let w = (-0.5 * t * eig.values[first + c]).exp();
        let col = eig.vectors.col(first + c);
        for (r, &p) in points.iter().enumerate() {
            x[(r, c)] = w * col[p];
        }
    }
    x
}

/// The heat embedding of every vertex at time `t`: an `n × (k−1)` matrix whose row `p` is `x_p` (modes from 1).
/// Euclidean distances between rows are heat-diffusion distances.
pub fn heat_embedding(eig: &Eigenpairs, t: f64) -> Result<Mat<f64>, GeometryError> {
    check_times(&[t])?;
    let all: Vec<usize> = (0..eig.vectors.nrows()).collect();
    Ok(embed(eig, &all, 1, t))
}

/// Heat kernel `h_t(p, q)` for every `p` in `rows`, `q` in `cols`, one `|rows| × |cols|` matrix per time.
pub fn heat_kernel(
    eig: &Eigenpairs,
    rows: &[usize],
    cols: &[usize],
    times: &[f64],
) -> Result<Vec<Mat<f64>>, GeometryError> {
    let n = eig.vectors.nrows();
    check_points(rows, n)?;
    check_points(cols, n)?;
    check_times(times)?;
    Ok(times
        .iter()
        .map(|&t| {
            let (x, y) = (embed(eig, rows, 0, t), embed(eig, cols, 0, t));
            let mut g = Mat::<f64>::zeros(rows.len(), cols.len());
            matmul(
                g.as_mut(),
                Accum::Replace,
                x.as_ref(),
                y.transpose(),
                1.0,
                Par::Seq,
            );
            g
        })
        .collect())
}

/// Heat-diffusion distance squared `d_t²(p, q)` for `p` in `rows`, `q` in `cols`, one matrix per time.
/// Entries are `≥ 0`, and exactly 0 where `rows[i] == cols[j]`.
pub fn heat_distance_sq(
    eig: &Eigenpairs,
    rows: &[usize],
    cols: &[usize],
    times: &[f64],
) -> Result<Vec<Mat<f64>>, GeometryError> {
    let n = eig.vectors.nrows();
    check_points(rows, n)?;
    check_points(cols, n)?;
    check_times(times)?;
    Ok(times
        .iter()
        .map(|&t| {
            let (x, y) = (embed(eig, rows, 1, t), embed(eig, cols, 1, t));
            distance_sq_from_embeddings(&x, &y, rows, cols)
        })
        .collect())
}

/// `‖x_i‖² + ‖y_j‖² − 2 x_i·y_j` clamped at 0, and exactly 0 for identical vertex ids.
fn distance_sq_from_embeddings(
    x: &Mat<f64>,
    y: &Mat<f64>,
    rows: &[usize],
    cols: &[usize],
) -> Mat<f64> {
    let sx: Vec<f64> = (0..x.nrows()).map(|i| x.row(i).squared_norm_l2()).collect();
    let sy: Vec<f64> = (0..y.nrows()).map(|j| y.row(j).squared_norm_l2()).collect();
    let mut d = Mat::<f64>::zeros(x.nrows(), y.nrows());
    matmul(
        d.as_mut(),
        Accum::Replace,
        x.as_ref(),
        y.transpose(),
        -2.0,
        Par::Seq,
    );
    for j in 0..y.nrows() {
        for i in 0..x.nrows() {
            let v = &mut d[(i, j)];
            *v = if rows[i] == cols[j] {
                0.0
            } else {
                (*v + sx[i] + sy[j]).max(0.0)
            };
        }
    }
    d
}

/// Heat-kernel signature `HKS(p, t) = h_t(p, p)` for every vertex: an `n × |times|` matrix.
pub fn heat_kernel_signature(eig: &Eigenpairs, times: &[f64]) -> Result<Mat<f64>, GeometryError> {
    check_times(times)?;
    let n = eig.vectors.nrows();
    let mut out = Mat::<f64>::zeros(n, times.len());
    for (c, &t) in times.iter().enumerate() {
        for (k, &lam) in eig.values.iter().enumerate() {
            let w = (-t * lam).exp();
            let phi = eig.vectors.col(k);
            for p in 0..n {
                out[(p, c)] += w * phi[p] * phi[p];
            }
        }
    }
    Ok(out)
}

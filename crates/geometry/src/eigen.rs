//! Sparse generalized eigenpairs `L φ = λ M φ`: the `k` smallest, by shift-invert block Krylov–Schur.
//!
//! Owns the iterative solver; the matrices come from `laplacian`. The mass matrix is diagonal (lumped), so we
//! solve the equivalent standard problem `Ã ψ = λ ψ` with `Ã = M^{-1/2} L M^{-1/2}` and `φ = M^{-1/2} ψ`: the
//! Euclidean orthonormality of `ψ` is exactly M-orthonormality of `φ`.
//!
//! Shift-invert: with `K = L − σM` (σ below the spectrum, so `K` is SPD) factorized once by faer's sparse
//! supernodal Cholesky, the operator `A = (Ã − σ)^{-1} = M^{1/2} K^{-1} M^{1/2}` has eigenvalues
//! `θ = 1/(λ − σ)` whose largest are the wanted smallest `λ`.
//!
//! Why not faer's `partial_self_adjoint_eigen`: reading its source (faer 0.24), it expands the Krylov space
//! one vector at a time and reorthogonalizes column by column with level-1 loops, so for `n = 40 962`,
//! `k = 100` its ~200-vector basis would be streamed from memory once per column per step, and every solve has
//! a single right-hand side. (We did not benchmark it.) The block variant here applies the factorization to
//! `b` vectors at once (supernodal solves become dense level-3 kernels) and orthogonalizes with GEMMs: one
//! cheap pass against the blocks the Krylov relation says are coupled, then full block classical
//! Gram–Schmidt, repeated only under the DGKS criterion. On ico6 the GEMMs dominate the profile (~50 %),
//! the sparse solves take ~10 %.
//!
//! The iteration keeps the block Krylov–Schur relation `A V = V H + Q F` (`V` orthonormal basis, `H` symmetric
//! projection, `Q` the pending orthonormal block, `F` its coupling). A restart diagonalizes `H`, keeps the
//! leading Ritz vectors (which preserves the relation with `H` diagonal), and continues expanding from `Q`.
//! The Ritz residual of pair `(θ, V s)` is `‖F s‖`, so convergence is checked without touching `n`-vectors.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::matmul::matmul;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::SparseColMat;
use faer::sparse::linalg::cholesky::{
    LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::{Accum, Conj, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;

use crate::rng::SplitMix64;
use crate::{CotanLaplacian, GeometryError};

/// Below this many vertices the problem is solved densely (faster and exact for small meshes).
const DENSE_LIMIT: usize = 800;

/// Which algorithm [`smallest_eigenpairs`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EigenMethod {
    /// Dense for small problems (`n ≤ 800`, or `k` close to `n`), shift-invert block Krylov–Schur otherwise.
    #[default]
    Auto,
    /// Dense symmetric eigendecomposition of the whole `n × n` problem.
    Dense,
    /// Shift-invert block Krylov–Schur (needs `k + 4·block_size < n`).
    Krylov,
}

/// Tuning parameters for [`smallest_eigenpairs`]. `Default` suits meshes of 10³–10⁵ vertices.
#[derive(Debug, Clone)]
pub struct EigenOptions {
    /// Shift σ; must lie below the smallest eigenvalue. Default: `−10⁻⁶ · tr(L)/tr(M)`, a small fraction of the
    /// mean eigenvalue scale, far enough below 0 that `L − σM` is safely positive definite.
    pub shift: Option<f64>,
    /// Relative Ritz residual tolerance: pair `i` is converged when `‖A y − θ y‖ ≤ tol · θ`.
    pub tolerance: f64,
    /// Krylov block size (right-hand sides per sparse solve).
    pub block_size: usize,
    /// Maximum basis size before a restart; default `min(3k, k + 200)` but at least `k + 4b`. (On ico6 with
    /// k = 100, 3k needed one restart and 392 solves; 2k needed five restarts and 440 solves, 1.5× the time.)
    pub max_dim: Option<usize>,
    /// Restarts before giving up with [`GeometryError::NotConverged`].
    pub max_restarts: usize,
    /// Seed for the random start block.
    pub seed: u64,
    /// Run faer's factorization, solves and GEMMs on the rayon pool. Off by default: faer synchronises its
    /// workers with spinning barriers, and on the shared 2-core machine we measure on (load ≈ 3 per core) the
    /// parallel run of `eigs_ico6_k100` was 2.5× slower than the sequential one. Turn on for a dedicated box.
    pub parallel: bool,
    /// Algorithm choice; `Auto` unless testing one path against the other.
    pub method: EigenMethod,
}

impl Default for EigenOptions {
    fn default() -> Self {
        Self {
            shift: None,
            tolerance: 1e-10,
            block_size: 8,
            max_dim: None,
            max_restarts: 200,
            seed: 0x5eed,
            parallel: false,
            method: EigenMethod::Auto,
        }
    }
}

/// The `k` smallest eigenpairs of `L φ = λ M φ`.
#[derive(Debug, Clone)]
pub struct Eigenpairs {
    /// Eigenvalues in ascending order.
    pub values: Vec<f64>,
    /// `n × k` eigenvectors, column `i` for `values[i]`, M-orthonormal (`Φᵀ M Φ = I`).
    pub vectors: Mat<f64>,
    /// `‖L φ_i − λ_i M φ_i‖₂` for each pair, computed afresh from the matrices.
    pub residuals: Vec<f64>,
    /// Krylov restarts used (0 for the dense path).
    pub restarts: usize,
    /// Number of vectors the shift-inverted operator was applied to.
    pub operator_applications: usize,
}

impl Eigenpairs {
    /// Largest residual over all pairs.
    pub fn max_residual(&self) -> f64 {
        self.residuals.iter().copied().fold(0.0, f64::max)
    }
}

/// Computes the `k` smallest eigenpairs of the generalized problem `L φ = λ M φ` of `lap`.
pub fn smallest_eigenpairs(
    lap: &CotanLaplacian,
    k: usize,
    opts: &EigenOptions,
) -> Result<Eigenpairs, GeometryError> {
    let n = lap.dim();
    if k == 0 || k > n {
        return Err(GeometryError::InvalidParameter {
            name: "k",
            reason: format!("need 1 ≤ k ≤ n = {n}, got {k}"),
        });
    }
    if let Some(v) = lap.mass.iter().position(|&m| !(m > 0.0 && m.is_finite())) {
        return Err(GeometryError::InvalidParameter {
            name: "mass",
            reason: format!(
                "vertex {v} has no positive mass (isolated, or only in degenerate faces)"
            ),
        });
    }
    let sqrt_mass: Vec<f64> = lap.mass.iter().map(|m| m.sqrt()).collect();
    let b = opts.block_size.clamp(1, n);
    let dense = match opts.method {
        EigenMethod::Auto => n <= DENSE_LIMIT || k + 2 * b >= n / 2,
        EigenMethod::Dense => true,
        EigenMethod::Krylov => {
            if k + 4 * b >= n {
                return Err(GeometryError::InvalidParameter {
                    name: "method",
                    reason: format!("Krylov needs k + 4·block < n (k = {k}, block = {b}, n = {n})"),
                });
            }
            false
        }
    };
    let (values, psi, restarts, applications) = if dense {
        let (v, p) = dense_smallest(lap, &sqrt_mass, k)?;
        (v, p, 0, 0)
    } else {
        krylov_smallest(lap, &sqrt_mass, k, b, opts)?
    };
    // φ = M^{-1/2} ψ.
    let mut vectors = psi;
    for j in 0..k {
        for (x, s) in vectors.col_mut(j).iter_mut().zip(&sqrt_mass) {
            *x /= s;
        }
    }
    let residuals = (0..k)
        .into_par_iter()
        .map(|j| {
            let phi: Vec<f64> = vectors.col(j).iter().copied().collect();
            // Length matches by construction, so apply_stiffness cannot fail here.
            let lphi = lap.apply_stiffness(&phi).unwrap_or_default();
            lphi.iter()
                .zip(&phi)
                .zip(&lap.mass)
                .map(|((l, p), m)| (l - values[j] * m * p).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    Ok(Eigenpairs {
        values,
        vectors,
        residuals,
        restarts,
        operator_applications: applications,
    })
}

/// Dense path: all eigenpairs of `Ã = M^{-1/2} L M^{-1/2}`, the first `k` kept.
fn dense_smallest(
    lap: &CotanLaplacian,
    sqrt_mass: &[f64],
    k: usize,
) -> Result<(Vec<f64>, Mat<f64>), GeometryError> {
    let n = lap.dim();
    let l = lap.stiffness.as_ref();
    let mut a = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for p in l.col_ptr()[j]..l.col_ptr()[j + 1] {
            let i = l.row_idx()[p];
            a[(i, j)] = l.val()[p] / (sqrt_mass[i] * sqrt_mass[j]);
        }
    }
    let evd = a
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| GeometryError::DenseEigen(format!("{e:?}")))?;
    let values = (0..k).map(|i| evd.S()[i]).collect();
    Ok((values, evd.U().subcols(0, k).to_owned()))
}

type KrylovResult = (Vec<f64>, Mat<f64>, usize, usize);

fn krylov_smallest(
    lap: &CotanLaplacian,
    sqrt_mass: &[f64],
    k: usize,
    b: usize,
    opts: &EigenOptions,
) -> Result<KrylovResult, GeometryError> {
    let n = lap.dim();
    let par = if opts.parallel {
        Par::rayon(0)
    } else {
        Par::Seq
    };
    let trace_l: f64 = (0..n).map(|j| diag_of(lap, j)).sum();
    let trace_m: f64 = lap.mass.iter().sum();
    let sigma = opts.shift.unwrap_or(-1e-6 * trace_l / trace_m);
    let factor = Factor::new(&lap.shifted(sigma), par)
        .map_err(|e| GeometryError::Factorization(format!("{e} (shift σ = {sigma})")))?;
    let mut solve_buf = MemBuffer::new(factor.symbolic.solve_in_place_scratch::<f64>(b, par));

    let m_max = opts
        .max_dim
        .unwrap_or((3 * k).min(k + 200).max(k + 4 * b))
        .min(n - b)
        .max(k + b);
    let mut v = Mat::<f64>::zeros(n, m_max + b);
    let mut h = Mat::<f64>::zeros(m_max, m_max);
    let mut f = Mat::<f64>::zeros(b, m_max);
    let mut rng = SplitMix64::new(opts.seed);
    let mut applications = 0;

    // Start block: random, orthonormalized.
    {
        let mut q = v.as_mut().subcols_mut(0, b);
        for j in 0..b {
            for x in q.rb_mut().col_mut(j).iter_mut() {
                *x = rng.normalish();
            }
        }
        let mut r = Mat::<f64>::zeros(b, b);
        let norms = vec![1.0; b];
        orthonormalize_block(q, v_empty(n), r.as_mut(), &norms, &mut rng, par);
    }
    let mut m = 0usize;
    let mut coupled = 0usize;
    let mut w = Mat::<f64>::zeros(n, b);
    let mut c = Mat::<f64>::zeros(m_max + b, b);
    let mut c2 = Mat::<f64>::zeros(m_max + b, b);
    for restart in 0..=opts.max_restarts {
        while m + b <= m_max {
            // W = A Q = M^{1/2} K^{-1} M^{1/2} Q.
            let q = v.as_ref().subcols(m, b);
            for j in 0..b {
                for ((wi, qi), s) in w.col_mut(j).iter_mut().zip(q.col(j).iter()).zip(sqrt_mass) {
                    *wi = qi * s;
                }
            }
            LltRef::new(&factor.symbolic, &factor.values).solve_in_place_with_conj(
                Conj::No,
                w.as_mut(),
                par,
                MemStack::new(&mut solve_buf),
            );
            for j in 0..b {
                for (wi, s) in w.col_mut(j).iter_mut().zip(sqrt_mass) {
                    *wi *= s;
                }
            }
            applications += b;
            let norms: Vec<f64> = (0..b).map(|j| w.col(j).norm_l2()).collect();
            // Orthogonalization. In exact arithmetic A Q couples only to Q and to the basis columns where F is
            // non-zero (from `coupled` on: the previous block, or all kept Ritz vectors right after a restart),
            // so a cheap first pass removes those known components; one full pass of block classical
            // Gram–Schmidt against [V Q] then reorthogonalizes, repeated (DGKS criterion) only when it removed
            // a large part of W. This halves the GEMM work against two unconditional full passes.
            let rows = m + b - coupled;
            c.fill(0.0);
            {
                let local = v.as_ref().subcols(coupled, rows);
                let mut cl = c.as_mut().subrows_mut(coupled, rows);
                matmul(
                    cl.rb_mut(),
                    Accum::Replace,
                    local.transpose(),
                    w.as_ref(),
                    1.0,
                    par,
                );
                matmul(w.as_mut(), Accum::Add, local, cl.rb(), -1.0, par);
            }
            let basis = v.as_ref().subcols(0, m + b);
            for _ in 0..2 {
                let before = w.norm_l2();
                let mut cc2 = c2.as_mut().subrows_mut(0, m + b);
                matmul(
                    cc2.rb_mut(),
                    Accum::Replace,
                    basis.transpose(),
                    w.as_ref(),
                    1.0,
                    par,
                );
                matmul(w.as_mut(), Accum::Add, basis, cc2.rb(), -1.0, par);
                for j in 0..b {
                    for i in 0..m + b {
                        c[(i, j)] += c2[(i, j)];
                    }
                }
                if w.norm_l2() > std::f64::consts::FRAC_1_SQRT_2 * before {
                    break;
                }
            }
            // Projection block of Q: symmetrized Q^T A Q. Coupling to the basis is F (exact by symmetry).
            for i in 0..b {
                for j in 0..b {
                    h[(m + i, m + j)] = 0.5 * (c[(m + i, j)] + c[(m + j, i)]);
                }
                for j in 0..m {
                    h[(m + i, j)] = f[(i, j)];
                    h[(j, m + i)] = f[(i, j)];
                }
            }
            let mut r = Mat::<f64>::zeros(b, b);
            orthonormalize_block(
                w.as_mut(),
                v.as_ref().subcols(0, m + b),
                r.as_mut(),
                &norms,
                &mut rng,
                par,
            );
            v.as_mut().subcols_mut(m + b, b).copy_from(w.as_ref());
            f.fill(0.0);
            f.as_mut().subcols_mut(m, b).copy_from(r.as_ref());
            coupled = m;
            m += b;
        }

        // Rayleigh–Ritz on H, largest θ first.
        let evd = h
            .as_ref()
            .submatrix(0, 0, m, m)
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| GeometryError::DenseEigen(format!("{e:?}")))?;
        let order: Vec<usize> = (0..m).rev().collect();
        let theta: Vec<f64> = order.iter().map(|&i| evd.S()[i]).collect();
        let mut s = Mat::<f64>::zeros(m, m);
        for (dst, &src) in order.iter().enumerate() {
            s.col_mut(dst).copy_from(evd.U().col(src));
        }
        let mut fs = Mat::<f64>::zeros(b, m);
        matmul(
            fs.as_mut(),
            Accum::Replace,
            f.as_ref().subcols(0, m),
            s.as_ref(),
            1.0,
            par,
        );
        let converged = (0..k)
            .take_while(|&i| fs.col(i).norm_l2() <= opts.tolerance * theta[i].abs())
            .count();
        if converged == k {
            let mut y = Mat::<f64>::zeros(n, k);
            matmul(
                y.as_mut(),
                Accum::Replace,
                v.as_ref().subcols(0, m),
                s.as_ref().subcols(0, k),
                1.0,
                par,
            );
            let values = theta[..k].iter().map(|t| sigma + 1.0 / t).collect();
            return Ok((values, y, restart, applications));
        }
        if restart == opts.max_restarts {
            return Err(GeometryError::NotConverged {
                converged,
                requested: k,
                restarts: restart,
            });
        }
        // Thick restart: keep p Ritz vectors (at least k, half-way to m), move Q behind them.
        let p = (k + (m - k) / 2).max(converged + b).min(m_max - b);
        let mut y = Mat::<f64>::zeros(n, p);
        matmul(
            y.as_mut(),
            Accum::Replace,
            v.as_ref().subcols(0, m),
            s.as_ref().subcols(0, p),
            1.0,
            par,
        );
        let q = v.as_ref().subcols(m, b).to_owned();
        v.as_mut().subcols_mut(0, p).copy_from(y.as_ref());
        v.as_mut().subcols_mut(p, b).copy_from(q.as_ref());
        h.fill(0.0);
        for i in 0..p {
            h[(i, i)] = theta[i];
        }
        f.fill(0.0);
        f.as_mut()
            .subcols_mut(0, p)
            .copy_from(fs.as_ref().subcols(0, p));
        m = p;
        coupled = 0;
    }
    Err(GeometryError::NotConverged {
        converged: 0,
        requested: k,
        restarts: opts.max_restarts,
    })
}

/// A sparse Cholesky factor `K = P L Lᵀ Pᵀ` (AMD ordering), built through faer's lower-level API so the
/// parallelism is ours to choose rather than faer's global setting.
struct Factor {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

impl Factor {
    fn new(k: &SparseColMat<usize, f64>, par: Par) -> Result<Self, String> {
        let symbolic = factorize_symbolic_cholesky(
            k.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| format!("{e:?}"))?;
        let mut values = vec![0.0; symbolic.len_val()];
        let mut buf =
            MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
        symbolic
            .factorize_numeric_llt(
                &mut values,
                k.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                par,
                MemStack::new(&mut buf),
                Default::default(),
            )
            .map_err(|e| format!("{e:?}"))?;
        Ok(Self { symbolic, values })
    }
}

fn diag_of(lap: &CotanLaplacian, j: usize) -> f64 {
    let l = lap.stiffness.as_ref();
    (l.col_ptr()[j]..l.col_ptr()[j + 1])
        .find(|&p| l.row_idx()[p] == j)
        .map_or(0.0, |p| l.val()[p])
}

fn v_empty(n: usize) -> MatRef<'static, f64> {
    MatRef::from_column_major_slice(&[], n, 0)
}

/// Orthonormalizes the columns of `w` among themselves (it is already orthogonal to `basis`), writing the
/// coefficients into upper-triangular `r` so that `w_in = w_out r`. A column that collapses below `1e-10` of its
/// norm before projection (`norms`) spans nothing new — an invariant subspace was found — and is replaced by a
/// random vector orthogonal to `basis` and the previous columns, with a zero diagonal coefficient.
fn orthonormalize_block(
    mut w: MatMut<'_, f64>,
    basis: MatRef<'_, f64>,
    mut r: MatMut<'_, f64>,
    norms: &[f64],
    rng: &mut SplitMix64,
    par: Par,
) {
    let b = w.ncols();
    r.fill(0.0);
    for j in 0..b {
        for _ in 0..2 {
            for i in 0..j {
                let cij = w.rb().col(i).transpose() * w.rb().col(j);
                let (wi, mut wj) = w.rb_mut().two_cols_mut(i, j);
                wj += faer::Scale(-cij) * wi;
                r[(i, j)] += cij;
            }
        }
        let nrm = w.rb().col(j).norm_l2();
        if nrm > 1e-10 * norms[j] && nrm > f64::MIN_POSITIVE {
            w.rb_mut().col_mut(j).iter_mut().for_each(|x| *x /= nrm);
            r[(j, j)] = nrm;
            continue;
        }
        // Replacement: random, projected twice against the basis and the previous columns.
        let mut x = Mat::<f64>::zeros(w.nrows(), 1);
        for e in x.col_mut(0).iter_mut() {
            *e = rng.normalish();
        }
        for _ in 0..2 {
            if basis.ncols() > 0 {
                let mut coef = Mat::<f64>::zeros(basis.ncols(), 1);
                matmul(
                    coef.as_mut(),
                    Accum::Replace,
                    basis.transpose(),
                    x.as_ref(),
                    1.0,
                    par,
                );
                matmul(x.as_mut(), Accum::Add, basis, coef.as_ref(), -1.0, par);
            }
            for i in 0..j {
                let ci = w.rb().col(i).transpose() * x.col(0);
                let mut xc = x.col_mut(0);
                xc += faer::Scale(-ci) * w.rb().col(i);
            }
        }
        let nx = x.col(0).norm_l2();
        let wj = w.rb_mut().col_mut(j);
        for (dst, src) in wj.iter_mut().zip(x.col(0).iter()) {
            *dst = src / nx;
        }
    }
}

//! Integration tests of the spectral pipeline: Laplacian algebra, eigenpair accuracy on the sphere, and the
//! invariances of heat-diffusion distances.

use std::sync::OnceLock;

use geometry::heat::{
    default_time, heat_distance_sq, heat_embedding, heat_kernel, heat_kernel_signature,
};
use geometry::rng::SplitMix64;
use geometry::sampling::{farthest_point_sampling, farthest_point_sampling_embedding};
use geometry::{
    CotanLaplacian, EigenMethod, EigenOptions, Eigenpairs, Mat, Point3, TriMesh, Vector3,
    cotan_laplacian, smallest_eigenpairs,
};
use nalgebra::{Rotation3, Unit};
use proptest::prelude::*;

fn eigs(mesh: &TriMesh, k: usize) -> (CotanLaplacian, Eigenpairs) {
    let lap = cotan_laplacian(mesh).unwrap();
    let e = smallest_eigenpairs(&lap, k, &EigenOptions::default()).unwrap();
    (lap, e)
}

/// Laplacian symmetry, zero row sums and positive semi-definiteness (`xᵀLx ≥ 0`) for one mesh.
fn check_laplacian_algebra(lap: &CotanLaplacian, rng: &mut SplitMix64) {
    let l = lap.stiffness.as_ref();
    let n = lap.dim();
    let scale = (0..n)
        .map(|j| {
            l.val()[l.col_ptr()[j]..l.col_ptr()[j + 1]]
                .iter()
                .fold(0.0f64, |a, v| a.max(v.abs()))
        })
        .fold(0.0, f64::max);
    let mut dense = vec![0.0; n * n];
    for j in 0..n {
        let mut col_sum = 0.0;
        for p in l.col_ptr()[j]..l.col_ptr()[j + 1] {
            let v = l.val()[p];
            assert!(v.is_finite());
            dense[l.row_idx()[p] * n + j] = v;
            col_sum += v;
        }
        // The diagonal is minus the sum of the others, so the sum cancels to rounding of `scale`.
        assert!(
            col_sum.abs() <= 1e-12 * scale * 16.0,
            "row {j} sums to {col_sum}"
        );
    }
    for i in 0..n {
        for j in 0..i {
            assert_eq!(
                dense[i * n + j],
                dense[j * n + i],
                "asymmetric at ({i}, {j})"
            );
        }
    }
    for _ in 0..20 {
        let x: Vec<f64> = (0..n).map(|_| rng.normalish()).collect();
        let lx = lap.apply_stiffness(&x).unwrap();
        let q: f64 = x.iter().zip(&lx).map(|(a, b)| a * b).sum();
        let norm2: f64 = x.iter().map(|a| a * a).sum();
        assert!(q >= -1e-12 * scale * norm2, "xᵀLx = {q}");
    }
}

#[test]
fn sphere_spectrum_converges_to_l_l_plus_1() {
    // l = 0..=5: 36 eigenvalues, exact values l(l+1) with multiplicity 2l + 1 on the unit sphere.
    let lmax = 5usize;
    let k = (lmax + 1) * (lmax + 1);
    let mut errors: Vec<Vec<f64>> = Vec::new();
    println!("level      n   max relative error of cluster l = 1..{lmax}    (spread / gap at l)");
    for level in 2..=5 {
        let mesh = TriMesh::icosphere(level);
        let (_, e) = eigs(&mesh, k);
        assert!(e.values[0].abs() < 1e-8, "λ0 = {}", e.values[0]);
        let mut row = Vec::new();
        let mut spreads = Vec::new();
        for l in 1..=lmax {
            let (lo, hi) = (l * l, (l + 1) * (l + 1));
            let exact = (l * (l + 1)) as f64;
            let cluster = &e.values[lo..hi];
            row.push(
                cluster
                    .iter()
                    .map(|v| (v - exact).abs() / exact)
                    .fold(0.0, f64::max),
            );
            let gap = 2.0 * (l + 1) as f64; // (l+1)(l+2) − l(l+1)
            spreads.push((cluster[cluster.len() - 1] - cluster[0]) / gap);
        }
        println!(
            "{level:5} {:6}   {}    ({})",
            mesh.vertex_count(),
            row.iter()
                .map(|x| format!("{x:.2e}"))
                .collect::<Vec<_>>()
                .join(" "),
            spreads
                .iter()
                .map(|x| format!("{x:.1e}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
        // Multiplicity 2l+1: each cluster is tighter than the gap to the next one (the coarsest icosphere
        // splits l = 5 by its icosahedral symmetry by ~11 % of the gap); on the finest mesh, by far.
        let bound = if level == 5 { 0.01 } else { 0.15 };
        assert!(
            spreads.iter().all(|&s| s < bound),
            "clusters not resolved at level {level}: {spreads:?}"
        );
        errors.push(row);
    }
    for w in errors.windows(2) {
        for (l, (coarse, fine)) in w[0].iter().zip(&w[1]).enumerate() {
            // Below 1e-7 the error is at the solver's tolerance and need not shrink further.
            assert!(
                *fine < 0.5 * coarse || *fine < 1e-7,
                "error for l = {} did not shrink enough: {coarse} → {fine}",
                l + 1,
            );
        }
    }
    // Second-order convergence in the edge length: ~0.1 % at level 5 for l ≤ 5.
    assert!(errors[3].iter().all(|&x| x < 5e-3), "{:?}", errors[3]);
}

#[test]
fn krylov_agrees_with_dense_and_is_m_orthonormal() {
    let mesh = TriMesh::icosphere(3)
        .map_vertices(|p| Point3::new(1.3 * p.x, p.y, 0.8 * p.z))
        .unwrap();
    let lap = cotan_laplacian(&mesh).unwrap();
    let k = 30;
    let dense = smallest_eigenpairs(
        &lap,
        k,
        &EigenOptions {
            method: EigenMethod::Dense,
            ..Default::default()
        },
    )
    .unwrap();
    let krylov = smallest_eigenpairs(
        &lap,
        k,
        &EigenOptions {
            method: EigenMethod::Krylov,
            ..Default::default()
        },
    )
    .unwrap();
    for (a, b) in dense.values.iter().zip(&krylov.values) {
        assert!((a - b).abs() <= 1e-8 * b.abs().max(1.0), "{a} vs {b}");
    }
    for e in [&dense, &krylov] {
        // Residuals relative to ‖Lφ‖ ~ λ‖Mφ‖: both paths are accurate to ~1e-10.
        for (r, v) in e.residuals.iter().zip(&e.values) {
            let m_norm = lap.mass.iter().fold(0.0f64, |a, m| a.max(*m)).sqrt();
            assert!(*r <= 1e-7 * v.max(1.0) * m_norm, "residual {r} for λ = {v}");
        }
        for i in 0..k {
            for j in 0..k {
                let g: f64 = (0..lap.dim())
                    .map(|p| e.vectors[(p, i)] * lap.mass[p] * e.vectors[(p, j)])
                    .sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((g - want).abs() < 1e-9, "ΦᵀMΦ[{i},{j}] = {g}");
            }
        }
    }
}

#[test]
fn laplacian_algebra_on_sphere_and_grid() {
    let mut rng = SplitMix64::new(9);
    let sphere = TriMesh::icosphere(2);
    let lap = cotan_laplacian(&sphere).unwrap();
    check_laplacian_algebra(&lap, &mut rng);
    // Mixed Voronoi areas partition the surface exactly.
    let total: f64 = lap.mass.iter().sum();
    assert!((total - sphere.area()).abs() < 1e-12 * total);
}

#[test]
fn linear_function_is_harmonic_on_flat_grid() {
    let grid = TriMesh::grid(12, 9, 3.0, 2.0).unwrap();
    let lap = cotan_laplacian(&grid).unwrap();
    let f: Vec<f64> = grid
        .vertices()
        .iter()
        .map(|p| 0.7 * p.x - 1.9 * p.y + 0.3)
        .collect();
    let lf = lap.apply_stiffness(&f).unwrap();
    for j in 1..9 {
        for i in 1..12 {
            let v = j * 13 + i;
            assert!(
                lf[v].abs() < 1e-12,
                "(L f) at interior vertex {v} = {}",
                lf[v]
            );
        }
    }
    // At the boundary the natural (Neumann) operator is not zero for a non-constant function.
    assert!(lf[0].abs() > 1e-3);
}

#[test]
fn degenerate_and_needle_faces_stay_finite() {
    // A flat fan with one zero-area face (collinear) and one extreme needle.
    let v = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Point3::new(2.0, 0.0, 0.0),
        Point3::new(1.0, 1e-9, 0.0),
    ];
    let mesh = TriMesh::new(v, vec![[0, 1, 2], [0, 3, 1], [1, 3, 4]]).unwrap();
    assert_eq!(mesh.report().degenerate_faces, vec![1]);
    let lap = cotan_laplacian(&mesh).unwrap();
    assert_eq!(lap.degenerate_faces, 1);
    assert_eq!(lap.clamped_faces, 1);
    assert!(lap.stiffness.val().iter().all(|v| v.is_finite()));
    assert!(lap.mass.iter().all(|m| m.is_finite() && *m >= 0.0));
    check_laplacian_algebra(&lap, &mut SplitMix64::new(1));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

    /// Algebraic facts hold for any non-degenerate perturbation and scale of a closed mesh.
    #[test]
    fn laplacian_facts_under_perturbation(seed in any::<u64>(), amplitude in 0.0f64..0.3, scale in 0.01f64..100.0) {
        let mut rng = SplitMix64::new(seed);
        let mesh = TriMesh::icosphere(2)
            .map_vertices(|p| Point3::from(scale * (p.coords + amplitude * Vector3::new(rng.normalish(), rng.normalish(), rng.normalish()) / 3.0)))
            .unwrap();
        let lap = cotan_laplacian(&mesh).unwrap();
        check_laplacian_algebra(&lap, &mut rng);
        let total: f64 = lap.mass.iter().sum();
        prop_assert!((total - mesh.area()).abs() <= 1e-10 * total);
        // Constants are in the kernel.
        let ones = vec![1.0; lap.dim()];
        let l1 = lap.apply_stiffness(&ones).unwrap();
        let lmax = lap.stiffness.val().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        prop_assert!(l1.iter().all(|v| v.abs() <= 1e-11 * lmax));
    }
}

/// Shared spectrum for the heat tests: ico4 with l ≤ 6 (49 modes, ending at a cluster boundary so the
/// truncated sums do not depend on the basis chosen inside a degenerate eigenspace).
fn sphere_spectrum() -> &'static (TriMesh, Eigenpairs) {
    static CELL: OnceLock<(TriMesh, Eigenpairs)> = OnceLock::new();
    CELL.get_or_init(|| {
        let mesh = TriMesh::icosphere(4);
        let (_, e) = eigs(&mesh, 49);
        (mesh, e)
    })
}

fn rel_diff(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (a - b).norm_l2() / b.norm_l2()
}

#[test]
fn heat_distance_symmetric_zero_diagonal_and_kernel_consistent() {
    let (mesh, e) = sphere_spectrum();
    let t = default_time(&e.values).unwrap();
    let p = farthest_point_sampling(mesh.vertices(), 60, 0).unwrap();
    let q: Vec<usize> = (0..25).map(|i| i * 97).collect();
    let d = &heat_distance_sq(e, &p, &p, &[t, 2.0 * t]).unwrap();
    for dt in d {
        for i in 0..p.len() {
            assert_eq!(dt[(i, i)], 0.0);
            for j in 0..p.len() {
                assert!((dt[(i, j)] - dt[(j, i)]).abs() <= 1e-14 * dt.norm_max());
                assert!(dt[(i, j)] >= 0.0);
            }
        }
    }
    // Longer diffusion smooths: distances shrink with t.
    assert!(d[1].norm_l2() < d[0].norm_l2());
    // d² = h(p,p) + h(q,q) − 2 h(p,q), and h is symmetric across the m×n blocks.
    let h_pq = &heat_kernel(e, &p, &q, &[t]).unwrap()[0];
    let h_qp = &heat_kernel(e, &q, &p, &[t]).unwrap()[0];
    let hks = heat_kernel_signature(e, &[t]).unwrap();
    let d_pq = &heat_distance_sq(e, &p, &q, &[t]).unwrap()[0];
    for i in 0..p.len() {
        for j in 0..q.len() {
            assert!((h_pq[(i, j)] - h_qp[(j, i)]).abs() < 1e-14);
            let via_kernel = hks[(p[i], 0)] + hks[(q[j], 0)] - 2.0 * h_pq[(i, j)];
            assert!(
                (via_kernel - d_pq[(i, j)]).abs() < 1e-10 * d_pq.norm_max(),
                "{via_kernel} vs {}",
                d_pq[(i, j)]
            );
        }
    }
    // FPS in heat-embedding space picks distinct vertices.
    let emb = heat_embedding(e, t).unwrap();
    let mut picks = farthest_point_sampling_embedding(emb.as_ref(), 20, 0).unwrap();
    picks.sort_unstable();
    picks.dedup();
    assert_eq!(picks.len(), 20);
}

#[test]
fn heat_distance_invariant_under_rigid_motion_and_scale() {
    let (mesh, e) = sphere_spectrum();
    let p = farthest_point_sampling(mesh.vertices(), 50, 0).unwrap();
    let t = default_time(&e.values).unwrap();
    let base = &heat_distance_sq(e, &p, &p, &[t]).unwrap()[0];
    let area = mesh.area();

    let rot = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)), 1.1);
    let moved = mesh
        .map_vertices(|x| rot * x + Vector3::new(3.0, -2.0, 7.5))
        .unwrap();
    let (_, em) = eigs(&moved, 49);
    let dm = &heat_distance_sq(&em, &p, &p, &[default_time(&em.values).unwrap()]).unwrap()[0];
    let rigid = rel_diff(dm, base);
    println!("rigid motion: relative change {rigid:.2e}");
    assert!(rigid < 1e-7);

    let s = 2.5;
    let scaled = mesh.map_vertices(|x| Point3::from(s * x.coords)).unwrap();
    let (_, es) = eigs(&scaled, 49);
    let ts = default_time(&es.values).unwrap();
    assert!(
        (ts / t - s * s).abs() < 1e-6 * s * s,
        "default t must scale like s²"
    );
    let ds = &heat_distance_sq(&es, &p, &p, &[ts]).unwrap()[0] * (scaled.area() / area);
    let scale_change = rel_diff(&ds, base);
    println!("uniform scale ×{s}: relative change after area normalization {scale_change:.2e}");
    assert!(scale_change < 1e-7);
}

#[test]
fn heat_distance_stable_under_vertex_noise() {
    let (mesh, e) = sphere_spectrum();
    let p = farthest_point_sampling(mesh.vertices(), 50, 0).unwrap();
    let t = default_time(&e.values).unwrap();
    let base = &heat_distance_sq(e, &p, &p, &[t]).unwrap()[0];
    // Mean edge length of ico4 ≈ 0.06; noise is given relative to it.
    let edge = 0.06;
    let mut changes = Vec::new();
    for &eps in &[1e-3, 1e-2] {
        let mut rng = SplitMix64::new(77);
        let noisy = mesh
            .map_vertices(|x| {
                x + eps * edge * Vector3::new(rng.normalish(), rng.normalish(), rng.normalish())
            })
            .unwrap();
        let (_, en) = eigs(&noisy, 49);
        let dn = &heat_distance_sq(&en, &p, &p, &[t]).unwrap()[0];
        let change = rel_diff(dn, base);
        println!(
            "vertex noise {eps:.0e} × edge: relative change of d_t² = {change:.2e} ({:.2} × noise)",
            change / eps
        );
        changes.push(change);
    }
    // Lipschitz-like behaviour: the change is at most a few times the relative noise, and scales with it.
    assert!(changes[0] < 2e-3, "{changes:?}");
    assert!(changes[1] < 2e-2, "{changes:?}");
    assert!(changes[1] > 2.0 * changes[0], "{changes:?}");
}

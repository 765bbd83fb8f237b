//! `orchesis bench geometry`: the geometry kernels on the inputs `../shared/bench/peers/geometry.py` uses, case
//! for case, so each ratio against libigl / SciPy / OpenCV / NumPy compares the same work.

use geometry::Point3;
use geometry::heat::{default_time, heat_distance_sq};
use geometry::rng::SplitMix64;
use geometry::sampling::farthest_point_sampling;
use geometry::spatial::PointIndex;
use geometry::{DistanceField, EigenOptions, TriMesh, cotan_laplacian, smallest_eigenpairs};

use super::{Record, time_runs};

const SUITE: &str = "geometry";

/// Runs every case; `quick` cuts the repetitions (sizes stay, so the figures stay comparable).
pub fn run(quick: bool) -> Vec<Record> {
    let runs = |full: usize| if quick { full.min(2) } else { full };
    let mut out = Vec::new();
    let ico6 = TriMesh::icosphere(6);
    let ico5 = TriMesh::icosphere(5);

    // Peer: igl.cotmatrix + igl.massmatrix(VORONOI).
    let t = time_runs(runs(7), || cotan_laplacian(&ico6));
    let nnz = cotan_laplacian(&ico6)
        .map(|l| l.stiffness.compute_nnz())
        .unwrap_or(0);
    out.push(
        Record::new(SUITE, "cotan_mass_ico6", t)
            .with("n", ico6.vertex_count())
            .with("nnz", nnz),
    );

    // Peer: cotan + mass, then eigsh(L, k, M, sigma=-1e-8) with SuperLU shift-invert; we time the same span.
    for (case, mesh, full_runs) in [("eigs_ico5_k100", &ico5, 5), ("eigs_ico6_k100", &ico6, 5)] {
        let solve = || {
            cotan_laplacian(mesh)
                .and_then(|l| smallest_eigenpairs(&l, 100, &EigenOptions::default()))
        };
        let t = time_runs(runs(full_runs), solve);
        let mut rec = Record::new(SUITE, case, t)
            .with("n", mesh.vertex_count())
            .with("k", 100);
        match solve() {
            Ok(e) => {
                rec = rec
                    .with("max_residual", e.max_residual())
                    .with("lambda_1", e.values[1])
                    .with("lambda_99", e.values[99])
                    .with("restarts", e.restarts)
                    .with("operator_applications", e.operator_applications);
            }
            Err(err) => rec = rec.with("error", err.to_string()),
        }
        out.push(rec);
    }

    // Peer: 101 eigenpairs of ico6, FPS 500, t = 4 ln 10 / λ_100, then the 500×500 d² from the embedding.
    let eig =
        cotan_laplacian(&ico6).and_then(|l| smallest_eigenpairs(&l, 101, &EigenOptions::default()));
    let samples = farthest_point_sampling(ico6.vertices(), 500, 0);
    if let (Ok(eig), Ok(idx)) = (&eig, &samples) {
        let t_heat = default_time(&eig.values).unwrap_or(1.0);
        let t = time_runs(runs(9), || heat_distance_sq(eig, idx, idx, &[t_heat]));
        out.push(
            Record::new(SUITE, "heat_dist_m500_k100", t)
                .with("n", 500)
                .with("k", 100)
                .with("t", t_heat),
        );
    }

    let t = time_runs(runs(5), || farthest_point_sampling(ico6.vertices(), 500, 0));
    out.push(
        Record::new(SUITE, "fps_n40962_m500", t)
            .with("n", ico6.vertex_count())
            .with("m", 500),
    );

    // Peer: cKDTree(a).query(b, k=1, workers=-1) on uniform points in the unit cube.
    let mut rng = SplitMix64::new(1);
    let mut cloud = |n: usize| -> Vec<Point3<f64>> {
        (0..n)
            .map(|_| Point3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()))
            .collect()
    };
    let (a, b) = (cloud(30_000), cloud(30_000));
    let t = time_runs(runs(7), || {
        PointIndex::new(&a).and_then(|tree| tree.nearest(&b))
    });
    out.push(
        Record::new(SUITE, "kdtree_build_query_30000", t)
            .with("n", 30_000)
            .with("k", 1),
    );

    // Peer: cv2.distanceTransform(DIST_L2, DIST_MASK_PRECISE, CV_32F) of the blob's complement.
    for (w, h) in [(1920, 1080), (640, 480)] {
        let src = blob_silhouette(w, h);
        let t = time_runs(runs(9), || DistanceField::from_zero_pixels(&src, w, h));
        out.push(Record::new(SUITE, format!("edt_{w}x{h}"), t).with("n", w * h));
    }
    out
}

/// Fourteen filled rotated ellipses with the peer script's parameter distributions (our own seeded generator,
/// so the pixels differ from OpenCV's drawing but the shape statistics match); 0 on the blob, 255 elsewhere.
fn blob_silhouette(w: usize, h: usize) -> Vec<u8> {
    let mut img = vec![255u8; w * h];
    let mut rng = SplitMix64::new(7);
    let (wf, hf) = (w as f64, h as f64);
    for _ in 0..14 {
        let (cx, cy) = (
            (rng.uniform(0.3, 0.7) * wf).floor(),
            (rng.uniform(0.15, 0.85) * hf).floor(),
        );
        let (ax, ay) = (
            (rng.uniform(0.02, 0.08) * wf).floor().max(1.0),
            (rng.uniform(0.05, 0.2) * hf).floor().max(1.0),
        );
        let angle = rng.uniform(0.0, 180.0).to_radians();
        let (s, c) = angle.sin_cos();
        let r = ax.max(ay);
        let (y0, y1) = ((cy - r).max(0.0) as usize, ((cy + r) as usize).min(h - 1));
        let (x0, x1) = ((cx - r).max(0.0) as usize, ((cx + r) as usize).min(w - 1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let (u, v) = ((dx * c + dy * s) / ax, (-dx * s + dy * c) / ay);
                if u * u + v * v <= 1.0 {
                    img[y * w + x] = 0;
                }
            }
        }
    }
    img
}

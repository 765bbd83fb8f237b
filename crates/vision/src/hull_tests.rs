//! The visual hull of spheres rendered by this crate's rasteriser into ring cameras, against the
//! geometry of cones tangent to a sphere.

use std::f64::consts::PI;

use geometry::mesh::TriMesh;
use nalgebra::{Point3, Vector3};

use super::*;
use crate::{BrownConrady, ring, silhouette};

type Mesh = (Vec<Point3<f64>>, Vec<[usize; 3]>);

/// An icosphere(5) of radius `r` (its vertices on the sphere; its flat faces sag inwards by under
/// 0.1 mm at these radii).
fn sphere(centre: Point3<f64>, r: f64) -> Mesh {
    let m = TriMesh::icosphere(5);
    let v = m.vertices().iter().map(|p| centre + p.coords * r).collect();
    (v, m.faces().to_vec())
}

fn masks(cams: &[Camera], meshes: &[Mesh]) -> Vec<Mask> {
    cams.iter()
        .map(|cam| {
            let mut out = Mask::new(cam.width, cam.height);
            for (v, f) in meshes {
                let m = silhouette(cam, v, f).unwrap();
                for (o, &p) in out.data_mut().iter_mut().zip(m.data()) {
                    *o |= p;
                }
            }
            out
        })
        .collect()
}

/// What a ring of `n` cameras (`n` even, all at the sphere centre's height, at distance `d_m`,
/// focal length `fx_px`) makes of a sphere of radius `r_m`, carved with voxels of `voxel_m`.
///
/// - A voxel is kept when its centre's pixel is foreground, and a pixel is foreground when its
///   centre sees the sphere, so a kept centre projects within half a pixel diagonal (0.71 px,
///   `ε = 0.71/fx` rad at most) of the sphere's image: it lies in the cone tangent to a sphere of
///   radius `r' = d·sin(asin(r/d) + ε) ≤ r + d·ε`.
/// - The cones of two opposite cameras meet inside the cylinder on their common axis of radius
///   `R = d·tan(asin(r'/d)) = r'/√(1 − r'²/d²)`; `n/2` such axes lie in one plane at equal angles,
///   and `m` cylinders of radius `R` so arranged intersect in `2m·tan(π/2m)·(4/3)·R³`, whose
///   farthest point is `R / cos(π/2m)` from the centre (a regular `2m`-gon circumscribing each
///   horizontal section).
/// - Each kept voxel's cube lies within its half diagonal `h = v·√3/2` of its centre, hence the
///   upper bound on the volume; the lower bound is the sphere shrunk by the inward rounding
///   (`(d + r)·ε`, the far side of the sphere being the worst) and by `h`.
struct Expected {
    /// Every voxel whose centre is this far inside the sphere must be occupied.
    contained_within_m: f64,
    volume_lo_m3: f64,
    volume_hi_m3: f64,
    /// Surface voxel centres lie between these distances from the centre.
    surface_lo_m: f64,
    surface_hi_m: f64,
}

fn expected(n: usize, d_m: f64, fx_px: f64, r_m: f64, voxel_m: f64) -> Expected {
    let eps = 0.5 * 2f64.sqrt() / fx_px;
    let r_out = d_m * ((r_m / d_m).asin() + eps).sin();
    let cyl = r_out / (1.0 - (r_out / d_m).powi(2)).sqrt();
    let m = (n / 2) as f64;
    let h = voxel_m * 3f64.sqrt() / 2.0;
    let r_in = r_m - (d_m + r_m) * eps;
    Expected {
        contained_within_m: r_m - r_in.min(r_m - voxel_m),
        volume_lo_m3: 4.0 / 3.0 * PI * (r_in - h).powi(3),
        volume_hi_m3: 2.0 * m * (PI / (2.0 * m)).tan() * 4.0 / 3.0 * (cyl + h).powi(3),
        surface_lo_m: r_in - voxel_m,
        surface_hi_m: cyl / (PI / (2.0 * m)).cos(),
    }
}

/// Checks a carved sphere against [`expected`]; returns the volume ratio to the sphere.
fn check_sphere(hull: &VisualHull, centre: Point3<f64>, r: f64, e: &Expected) -> f64 {
    let [nx, ny, nz] = hull.dims();
    let mut inside = 0;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let d = (hull.voxel_centre(i, j, k) - centre).norm();
                if d < r - e.contained_within_m {
                    inside += 1;
                    assert!(
                        hull.is_occupied(i, j, k),
                        "voxel ({i}, {j}, {k}) {d:.4} m from the centre"
                    );
                }
            }
        }
    }
    assert!(inside > 1000);
    let v = hull.volume_m3();
    let sphere_m3 = 4.0 / 3.0 * PI * r.powi(3);
    assert!(
        v >= e.volume_lo_m3 && v <= e.volume_hi_m3,
        "volume {v:.5} m³ outside [{:.5}, {:.5}] (sphere {sphere_m3:.5})",
        e.volume_lo_m3,
        e.volume_hi_m3
    );
    let c = hull.centroid().unwrap();
    assert!(
        (c - centre).norm() < hull.voxel_m(),
        "centroid {c} vs {centre}"
    );
    let points = hull.occupied_points();
    assert_eq!(points.len(), hull.occupied_count());
    let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / points.len() as f64;
    assert!((mean - c.coords).norm() < 1e-9);
    let surface = hull.surface_points();
    assert!(!surface.is_empty());
    for p in &surface {
        let d = (p - centre).norm();
        assert!(
            d >= e.surface_lo_m && d <= e.surface_hi_m,
            "surface point {p} at {d:.4} m, outside [{:.4}, {:.4}]",
            e.surface_lo_m,
            e.surface_hi_m
        );
    }
    v / sphere_m3
}

/// Checks every voxel against the cones themselves: with `α` the sphere's angular radius seen from
/// a camera and `ε = 0.71/fx` the largest angle between the rays of a point and of the nearest
/// pixel centre (half a pixel diagonal at the image centre, where pixels subtend most), a centre
/// whose ray is within `α − ε` of the camera's line to the sphere centre in every camera must be
/// occupied, and an occupied one must be within `α + ε` in every camera. Returns the volumes of
/// the two cone intersections so sampled, which bracket the hull's.
fn check_cones(hull: &VisualHull, cams: &[Camera], centre: Point3<f64>, r: f64) -> (f64, f64) {
    // The mesh is inscribed: its faces sag inwards by under 0.1 mm, under 5e-5 rad at 3 m.
    let slack = 5e-5;
    let [nx, ny, nz] = hull.dims();
    let (mut inner, mut outer) = (0usize, 0usize);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = hull.voxel_centre(i, j, k);
                let (mut all_inner, mut all_outer) = (true, true);
                for cam in cams {
                    let eye = cam.centre_world();
                    let (to_c, to_centre) = (c - eye, centre - eye);
                    let angle = to_c.angle(&to_centre);
                    let alpha = (r / to_centre.norm()).asin();
                    let eps = 0.5 * 2f64.sqrt() / cam.fx_px();
                    all_inner &= angle < alpha - eps - slack;
                    all_outer &= angle <= alpha + eps + slack;
                }
                inner += usize::from(all_inner);
                outer += usize::from(all_outer);
                let occupied = hull.is_occupied(i, j, k);
                assert!(
                    !all_inner || occupied,
                    "voxel ({i}, {j}, {k}) is inside every cone"
                );
                assert!(
                    all_outer || !occupied,
                    "voxel ({i}, {j}, {k}) is outside a cone"
                );
            }
        }
    }
    let v3 = hull.voxel_m().powi(3);
    (inner as f64 * v3, outer as f64 * v3)
}

#[test]
fn sphere_seen_by_eight_cameras_is_contained_and_over_estimated_within_the_cone_bound() {
    let centre = Point3::new(0.1, -0.05, 1.0);
    let (r, d) = (0.4, 3.0);
    let cams = ring(8, d, centre.z, centre, 320, 240, 60.0).unwrap();
    let m = masks(&cams, &[sphere(centre, r)]);
    let opts = HullOptions {
        lo: [centre.x - 0.7, centre.y - 0.7, centre.z - 0.7],
        hi: [centre.x + 0.7, centre.y + 0.7, centre.z + 0.7],
        voxel_m: 0.01,
        ..HullOptions::default()
    };
    let hull = carve(&cams, &m, &opts).unwrap();
    assert_eq!(hull.dims(), [140, 140, 140]);
    assert!((hull.origin() - Point3::from(opts.lo)).norm() < 1e-12);
    let e = expected(8, d, cams[0].fx_px(), r, opts.voxel_m);
    let ratio = check_sphere(&hull, centre, r, &e);
    let (lo, hi) = check_cones(&hull, &cams, centre, r);
    let sphere_m3 = 4.0 / 3.0 * PI * r.powi(3);
    println!(
        "8 cameras, 320×240, 1 cm voxels: hull / sphere volume = {ratio:.4}, cones {:.4}–{:.4}, \
         analytic bound {:.4}–{:.4}",
        lo / sphere_m3,
        hi / sphere_m3,
        e.volume_lo_m3 / sphere_m3,
        e.volume_hi_m3 / sphere_m3
    );
    // The field: positive inside, −½ far outside and beyond the grid, zero at the surface.
    assert!((hull.field(&centre) - 0.5).abs() < 1e-12);
    assert_eq!(hull.field(&(centre + Vector3::new(0.0, 0.0, 0.6))), -0.5);
    assert_eq!(hull.field(&Point3::new(10.0, 0.0, 0.0)), -0.5);
    assert_eq!(hull.field(&Point3::new(f64::NAN, 0.0, 0.0)), -0.5);
    for dir in [
        Vector3::x(),
        Vector3::y(),
        Vector3::z(),
        Vector3::new(1.0, 1.0, 1.0).normalize(),
    ] {
        // Walk outwards: the field crosses zero once, between the bounds of the surface.
        let steps: Vec<f64> = (0..=600).map(|s| f64::from(s) * 1e-3).collect();
        let values: Vec<f64> = steps
            .iter()
            .map(|&t| hull.field(&(centre + dir * t)))
            .collect();
        let crossing = values.iter().position(|&f| f < 0.0).unwrap();
        let t = steps[crossing];
        assert!(
            t >= e.surface_lo_m - 1e-3 && t <= e.surface_hi_m + hull.voxel_m(),
            "zero crossing at {t} along {dir}"
        );
        assert!(
            values[crossing..].iter().all(|&f| f < 0.0),
            "one crossing along {dir}"
        );
    }
}

#[test]
fn sphere_seen_by_four_cameras_at_working_resolution_with_the_default_grid() {
    let centre = Point3::new(0.1, -0.05, 1.0);
    let (r, d) = (0.4, 3.0);
    let cams = ring(4, d, centre.z, centre, 160, 120, 60.0).unwrap();
    let m = masks(&cams, &[sphere(centre, r)]);
    let opts = HullOptions::default();
    let hull = carve(&cams, &m, &opts).unwrap();
    assert_eq!(hull.dims(), [100, 100, 110]);
    let e = expected(4, d, cams[0].fx_px(), r, opts.voxel_m);
    let ratio = check_sphere(&hull, centre, r, &e);
    let (lo, hi) = check_cones(&hull, &cams, centre, r);
    let sphere_m3 = 4.0 / 3.0 * PI * r.powi(3);
    println!(
        "4 cameras, 160×120, 2 cm voxels: hull / sphere volume = {ratio:.4}, cones {:.4}–{:.4}, \
         analytic bound {:.4}–{:.4}",
        lo / sphere_m3,
        hi / sphere_m3,
        e.volume_lo_m3 / sphere_m3,
        e.volume_hi_m3 / sphere_m3
    );
}

/// Four lensed cameras looking down at two spheres, with a narrow field of view so that parts of
/// the box are out of some views.
fn lensed_scene() -> (Vec<Camera>, Vec<Mask>) {
    let mut cams = ring(4, 3.0, 1.8, Point3::new(0.0, 0.0, 1.0), 160, 120, 40.0).unwrap();
    for (i, cam) in cams.iter_mut().enumerate() {
        cam.distortion = BrownConrady {
            k1: -0.2 + 0.02 * i as f64,
            k2: 0.05,
            p1: 1e-3,
            p2: -5e-4,
            k3: 0.0,
        };
    }
    let meshes = [
        sphere(Point3::new(0.2, 0.1, 1.2), 0.35),
        sphere(Point3::new(-0.45, -0.3, 0.5), 0.2),
    ];
    let m = masks(&cams, &meshes);
    (cams, m)
}

#[test]
fn coarse_to_fine_carving_equals_testing_every_voxel() {
    let (cams, m) = lensed_scene();
    for min_views in [usize::MAX, 2] {
        let exhaustive = carve(
            &cams,
            &m,
            &HullOptions {
                levels: 1,
                min_views,
                ..HullOptions::default()
            },
        )
        .unwrap();
        assert!(
            exhaustive.occupied_count() > 5000,
            "{}",
            exhaustive.occupied_count()
        );
        for levels in [2, 3, 4, 6] {
            let hull = carve(
                &cams,
                &m,
                &HullOptions {
                    levels,
                    min_views,
                    ..HullOptions::default()
                },
            )
            .unwrap();
            assert_eq!(
                hull.occupied_count(),
                exhaustive.occupied_count(),
                "levels {levels}, min_views {min_views}"
            );
            assert!(hull == exhaustive, "levels {levels}, min_views {min_views}");
        }
    }
    // Two views suffice where the others cannot see: more voxels, not fewer.
    let all = carve(&cams, &m, &HullOptions::default()).unwrap();
    let two = carve(
        &cams,
        &m,
        &HullOptions {
            min_views: 2,
            ..HullOptions::default()
        },
    )
    .unwrap();
    assert!(two.occupied_count() > all.occupied_count());
    let [nx, ny, nz] = all.dims();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                assert!(!all.is_occupied(i, j, k) || two.is_occupied(i, j, k));
            }
        }
    }
}

#[test]
fn one_camera_seeing_nothing_empties_the_hull() {
    let centre = Point3::new(0.0, 0.0, 1.0);
    let cams = ring(4, 3.0, 1.0, centre, 160, 120, 60.0).unwrap();
    let mut m = masks(&cams, &[sphere(centre, 0.3)]);
    assert!(
        carve(&cams, &m, &HullOptions::default())
            .unwrap()
            .occupied_count()
            > 1000
    );
    m[2] = Mask::new(160, 120);
    let hull = carve(&cams, &m, &HullOptions::default()).unwrap();
    assert_eq!(hull.occupied_count(), 0);
    assert_eq!(hull.volume_m3(), 0.0);
    assert_eq!(hull.centroid(), None);
    assert!(hull.surface_points().is_empty());
    assert_eq!(hull.field(&centre), -0.5);
}

#[test]
fn carve_refuses_mismatched_masks_and_bad_options() {
    let centre = Point3::new(0.0, 0.0, 1.0);
    let cams = ring(4, 3.0, 1.0, centre, 160, 120, 60.0).unwrap();
    let mut m = masks(&cams, &[sphere(centre, 0.3)]);
    m[2] = Mask::new(640, 480);
    let e = carve(&cams, &m, &HullOptions::default()).unwrap_err();
    assert!(
        matches!(&e, VisionError::MaskSize { camera, .. } if camera == "cam_03"),
        "{e}"
    );
    let text = e.to_string();
    assert!(
        text.contains("cam_03") && text.contains("640×480") && text.contains("160×120"),
        "{text}"
    );
    let m = masks(&cams, &[sphere(centre, 0.3)]);
    assert!(matches!(
        carve(&cams, &m[..3], &HullOptions::default()),
        Err(VisionError::ViewCount {
            cameras: 4,
            outputs: 3
        })
    ));
    assert!(carve(&[], &[], &HullOptions::default()).is_err());
    for bad in [
        HullOptions {
            voxel_m: 0.0,
            ..HullOptions::default()
        },
        HullOptions {
            voxel_m: f64::NAN,
            ..HullOptions::default()
        },
        HullOptions {
            levels: 0,
            ..HullOptions::default()
        },
        HullOptions {
            min_views: 0,
            ..HullOptions::default()
        },
        HullOptions {
            lo: [0.0, 0.0, 3.0],
            ..HullOptions::default()
        },
        HullOptions {
            voxel_m: 1e-4,
            ..HullOptions::default()
        },
    ] {
        assert!(
            matches!(
                carve(&cams, &m, &bad),
                Err(VisionError::BadParameter { .. })
            ),
            "{bad:?}"
        );
    }
}

/// A standing body-sized ellipsoid (0.5 × 0.3 × 1.7 m) and four 160×120 cameras, as the pose
/// filter would carve it every frame.
fn body_scene() -> (Vec<Camera>, Vec<Mask>) {
    let cams = ring(4, 3.0, 1.2, Point3::new(0.0, 0.0, 0.9), 160, 120, 60.0).unwrap();
    let s = TriMesh::icosphere(5);
    let v: Vec<Point3<f64>> = s
        .vertices()
        .iter()
        .map(|p| Point3::new(0.25 * p.x, 0.15 * p.y, 0.9 + 0.85 * p.z))
        .collect();
    let m = masks(&cams, &[(v, s.faces().to_vec())]);
    (cams, m)
}

/// Times `carve` with the default grid (`cargo test -p vision --release -- --ignored --nocapture
/// carve_speed`).
#[test]
#[ignore]
fn carve_speed() {
    let (cams, m) = body_scene();
    let time = |opts: &HullOptions| {
        let mut times: Vec<f64> = (0..40)
            .map(|_| {
                let t = std::time::Instant::now();
                let hull = carve(&cams, &m, opts).unwrap();
                std::hint::black_box(hull.occupied_count());
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        (times[0], times[times.len() / 2])
    };
    let opts = HullOptions::default();
    let hull = carve(&cams, &m, &opts).unwrap();
    let (best, median) = time(&opts);
    let (best1, median1) = time(&HullOptions {
        levels: 1,
        ..opts.clone()
    });
    println!(
        "carve 4 × 160×120, 2 × 2 × 2.2 m at 2 cm ({} voxels, {} occupied): {best:.2} ms best, \
         {median:.2} ms median; every voxel tested (levels 1): {best1:.2} / {median1:.2} ms",
        hull.dims().iter().product::<usize>(),
        hull.occupied_count()
    );
}

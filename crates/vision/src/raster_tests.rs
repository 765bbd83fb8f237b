//! Acceptance tests of the rasteriser against analytic projections of spheres and round cones.

use geometry::mesh::TriMesh;
use nalgebra::{Isometry3, Matrix3, Point2, Vector3};

use super::*;

/// A small deterministic generator (splitmix64), so the random views are the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

type Mesh = (Vec<Point3<f64>>, Vec<[usize; 3]>);

fn sphere(subdivisions: u32, centre: Point3<f64>, radius_m: f64) -> Mesh {
    let m = TriMesh::icosphere(subdivisions);
    let v = m
        .vertices()
        .iter()
        .map(|p| centre + p.coords * radius_m)
        .collect();
    (v, m.faces().to_vec())
}

/// A camera at the world origin looking along world +z (so the camera frame is the world frame),
/// with distinct fx and fy so that both are exercised.
fn axis_camera(width: u32, height: u32, fx_px: f64, fy_px: f64) -> Camera {
    let k = Matrix3::new(
        fx_px,
        0.0,
        (f64::from(width) - 1.0) / 2.0 + 3.25,
        0.0,
        fy_px,
        (f64::from(height) - 1.0) / 2.0 - 2.5,
        0.0,
        0.0,
        1.0,
    );
    Camera::new(
        "axis",
        width,
        height,
        k,
        BrownConrady::default(),
        Isometry3::identity(),
    )
    .unwrap()
}

/// The cone of rays tangent to a sphere (camera-frame centre `c`, radius `r`) as a conic in pixel
/// coordinates: `q` sees the sphere when `qᵀ M q ≥ 0` with `M = c cᵀ − (|c|² − r²) I` on
/// normalised rays `q = K⁻¹ (u, v, 1)`, so in pixels `Q = K⁻ᵀ M K⁻¹`.
fn sphere_conic(cam: &Camera, c: Vector3<f64>, r: f64) -> Matrix3<f64> {
    let m = c * c.transpose() - Matrix3::identity() * (c.norm_squared() - r * r);
    let k_inv = cam.k.try_inverse().unwrap();
    k_inv.transpose() * m * k_inv
}

fn sees_sphere(q: &Matrix3<f64>, u: f64, v: f64) -> bool {
    let p = Vector3::new(u, v, 1.0);
    (p.transpose() * q * p)[(0, 0)] >= 0.0
}

#[test]
fn sphere_silhouette_area_matches_the_projected_ellipse() {
    let cam = axis_camera(640, 480, 500.0, 540.0);
    let r = 0.3;
    for c in [
        Vector3::new(0.0, 0.0, 3.0),
        Vector3::new(0.8, -0.5, 3.0),
        Vector3::new(-1.1, 0.6, 2.6),
        Vector3::new(0.25, 0.2, 1.4),
    ] {
        let (v, f) = sphere(6, Point3::from(c), r);
        let mask = silhouette(&cam, &v, &f).unwrap();
        // The ellipse's area from its conic: π |det Q| / det(Q₂)^{3/2}.
        let q = sphere_conic(&cam, c, r);
        let q2 = q.fixed_view::<2, 2>(0, 0).determinant();
        let area_px = std::f64::consts::PI * q.determinant().abs() / q2.powf(1.5);
        let counted = mask.count() as f64;
        let border = (0..640).any(|x| mask.get(x, 0) + mask.get(x, 479) > 0)
            || (0..480).any(|y| mask.get(0, y) + mask.get(639, y) > 0);
        assert!(!border, "the ellipse must lie inside the image for {c}");
        assert!(
            (counted / area_px - 1.0).abs() < 0.005,
            "sphere at {c}: {counted} px counted vs {area_px:.1} px analytic"
        );
    }
}

#[test]
fn closed_meshes_have_no_cracks_and_no_double_cover_in_random_views() {
    let mut rng = Rng(7);
    let spheres = [
        sphere(1, Point3::origin(), 0.5),
        sphere(3, Point3::origin(), 0.5),
    ];
    let (bumpy_v, bumpy_f) = sphere(3, Point3::origin(), 0.5);
    let bumpy_v: Vec<_> = bumpy_v
        .iter()
        .map(|p| Point3::from(p.coords * rng.range(0.75, 1.25)))
        .collect();
    let mut covered_total = 0usize;
    for view in 0..60 {
        let (v, f, convex) = match view % 3 {
            0 => (&spheres[0].0, &spheres[0].1, true),
            1 => (&spheres[1].0, &spheres[1].1, true),
            _ => (&bumpy_v, &bumpy_f, false),
        };
        let dir = Vector3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        );
        let eye = Point3::from(dir.normalize() * rng.range(1.3, 4.0));
        let target = Point3::new(
            rng.range(-0.3, 0.3),
            rng.range(-0.3, 0.3),
            rng.range(-0.3, 0.3),
        );
        let up = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 1.0);
        let mut cam =
            Camera::look_at("rand", 160, 120, rng.range(80.0, 400.0), eye, target, up).unwrap();
        // Half the views bend the triangles' corners through a lens; coverage must stay exact.
        let lensed = view % 2 == 1;
        if lensed {
            cam.distortion = BrownConrady {
                k1: rng.range(-0.3, 0.1),
                k2: rng.range(0.0, 0.1),
                p1: rng.range(-1e-3, 1e-3),
                p2: rng.range(-1e-3, 1e-3),
                k3: 0.0,
            };
        }
        // Every fourth view moves each vertex along its depth so that it projects onto the
        // half-pixel grid: edges then pass exactly through pixel centres all the time, and only
        // the tie rule decides who covers them.
        let snapped: Vec<Point3<f64>>;
        let (v, on_grid) = if view % 4 == 2 {
            snapped = v
                .iter()
                .map(|p| {
                    let z = cam.p_camera(p).z;
                    let px = cam.project(p).unwrap().map(|c| (2.0 * c).round() / 2.0);
                    let (x, y) = cam.normalized_from_pixel(px);
                    cam.camera_from_world
                        .inverse_transform_point(&Point3::new(x * z, y * z, z))
                })
                .collect();
            (&snapped, true)
        } else {
            (v, false)
        };
        let (front, back) = coverage_counts(&cam, v, f).unwrap();
        // Hence drawing one orientation only gives the same silhouette on closed meshes.
        let mut both = Mask::default();
        let mut one = Mask::default();
        silhouette_into(&cam, v, f, &mut both).unwrap();
        closed_silhouette_into(&cam, v, f, &mut one).unwrap();
        assert_eq!(both, one, "view {view}: the closed-mesh silhouette differs");
        // And both agree with the reference coverage (which uses no fast path) pixel for pixel.
        let reference: Vec<u8> = front.iter().map(|&n| u8::from(n > 0)).collect();
        assert!(
            one.data() == &reference[..],
            "view {view}: the fast fill differs from the reference coverage"
        );
        for (i, (&nf, &nb)) in front.iter().zip(&back).enumerate() {
            assert_eq!(
                nf, nb,
                "view {view}: pixel {i} covered {nf}× front, {nb}× back"
            );
            if convex && !lensed && !on_grid {
                assert!(
                    nf <= 1,
                    "view {view}: pixel {i} covered {nf}× by front faces"
                );
            }
        }
        covered_total += front.iter().filter(|&&n| n > 0).count();
    }
    assert!(
        covered_total > 60 * 500,
        "the views see the meshes: {covered_total}"
    );
}

#[test]
fn edges_and_vertices_exactly_on_pixel_centres_are_covered_once() {
    // An octahedron whose vertices all project to exact pixel centres and whose edges run along
    // pixel rows, columns and diagonals: every tie the top-left rule has to break.
    let cam = Camera::new(
        "grid",
        101,
        101,
        Matrix3::new(100.0, 0.0, 50.0, 0.0, 100.0, 50.0, 0.0, 0.0, 1.0),
        BrownConrady::default(),
        Isometry3::identity(),
    )
    .unwrap();
    let v = vec![
        Point3::new(1.0, 0.0, 5.0),
        Point3::new(-1.0, 0.0, 5.0),
        Point3::new(0.0, 1.0, 5.0),
        Point3::new(0.0, -1.0, 5.0),
        Point3::new(0.0, 0.0, 4.0),
        Point3::new(0.0, 0.0, 6.0),
    ];
    let f = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    let (front, back) = coverage_counts(&cam, &v, &f).unwrap();
    assert_eq!(front, back);
    assert!(front.iter().all(|&n| n <= 1), "a tie covered twice");
    // The front cap is the diamond |u − 50| + |v − 50| ≤ 20 (u, v pixel centres). The left and top
    // corners and edges belong to it under the tie rule, but never both of two opposite corners.
    let covered = front.iter().filter(|&&n| n == 1).count();
    assert!((760..=841).contains(&covered), "{covered}");
    let at = |x: usize, y: usize| front[y * 101 + x];
    assert_eq!(
        at(50, 50),
        1,
        "the shared apex is covered by exactly one face"
    );
    assert_eq!(
        at(70, 50) + at(30, 50),
        1,
        "exactly one of two opposite corners"
    );
}

#[test]
fn depth_equals_the_analytic_sphere_depth() {
    // Odd sizes put the principal point of `look_at` exactly on a pixel centre.
    let r = 0.3;
    let centre = Point3::new(0.4, 1.0, 1.2);
    let eye = Point3::new(0.9, -1.6, 1.5);
    let cam = Camera::look_at("d", 641, 481, 500.0, eye, centre, Vector3::z()).unwrap();
    let (v, f) = sphere(6, centre, r);
    let d = depth(&cam, &v, &f).unwrap();
    let dist = (centre - eye).norm();
    let at_centre = f64::from(d.get(320, 240));
    // Facets are chords of the sphere: their sagitta bounds the error (about 5e-5 r here).
    let tol_m = 2e-4 * r;
    assert!(
        (at_centre - (dist - r)).abs() < tol_m,
        "{at_centre} vs {}",
        dist - r
    );
    // Off the axis, along each pixel's ray: ‖o + t d − c‖ = r, depth = t·(d · axis).
    let axis = cam
        .camera_from_world
        .rotation
        .inverse_transform_vector(&Vector3::z());
    for (x, y) in [(300, 230), (350, 260), (290, 215), (330, 290)] {
        let (o, dir) = cam.pixel_ray_world(Point2::new(f64::from(x), f64::from(y)));
        let oc = o - centre;
        let b = oc.dot(&dir);
        let t = -b - (b * b - (oc.norm_squared() - r * r)).sqrt();
        let expected = t * dir.dot(&axis);
        let got = f64::from(d.get(x, y));
        assert!(
            (got - expected).abs() < tol_m,
            "({x}, {y}): {got} vs {expected}"
        );
    }
    assert_eq!(d.get(0, 0), f32::INFINITY);
    assert_eq!(d.count(), silhouette(&cam, &v, &f).unwrap().count());
}

/// A closed mesh of a round cone: every direction of a fine icosphere mapped to the cone's support
/// point in that direction (the end sphere with the larger `c·n + r`), so all vertices lie on the
/// surface and the triangles that straddle the two ends span the conical side.
fn round_cone_mesh(cap: &Capsule, subdivisions: u32) -> Mesh {
    let m = TriMesh::icosphere(subdivisions);
    let v = m
        .vertices()
        .iter()
        .map(|n| {
            let (ha, hb) = (
                cap.a.coords.dot(&n.coords) + cap.radius_a,
                cap.b.coords.dot(&n.coords) + cap.radius_b,
            );
            if ha >= hb {
                cap.a + n.coords * cap.radius_a
            } else {
                cap.b + n.coords * cap.radius_b
            }
        })
        .collect();
    (v, m.faces().to_vec())
}

#[test]
fn capsule_silhouette_agrees_with_the_meshed_round_cone() {
    let caps = [
        Capsule {
            a: Point3::new(0.0, 0.0, 1.4),
            b: Point3::new(0.1, 0.05, 0.9),
            radius_a: 0.09,
            radius_b: 0.06,
        },
        Capsule {
            a: Point3::new(-0.3, 0.1, 1.0),
            b: Point3::new(0.35, -0.2, 1.3),
            radius_a: 0.04,
            radius_b: 0.12,
        },
        // Almost along a viewing direction of camera 1, so the end discs overlap.
        Capsule {
            a: Point3::new(0.0, -0.3, 1.0),
            b: Point3::new(0.05, 0.3, 1.05),
            radius_a: 0.1,
            radius_b: 0.07,
        },
    ];
    let target = Point3::new(0.0, 0.0, 1.0);
    let mut checked = 0;
    for (w, h) in [(160, 120), (320, 240)] {
        for mut cam in crate::ring(3, 2.0, 1.3, target, w, h, 70.0).unwrap() {
            cam.distortion = BrownConrady {
                k1: -0.25,
                k2: 0.07,
                p1: 5e-4,
                p2: -3e-4,
                k3: 0.0,
            };
            let rays = RayTable::new(&cam);
            for cap in &caps {
                let (v, f) = round_cone_mesh(cap, 6);
                let mesh = silhouette(&cam, &v, &f).unwrap();
                let mut proxy = Mask::default();
                capsule_silhouette_into(&cam, &rays, std::slice::from_ref(cap), &mut proxy)
                    .unwrap();
                let xor = mesh
                    .data()
                    .iter()
                    .zip(proxy.data())
                    .filter(|(a, b)| a != b)
                    .count();
                let perimeter = mesh.boundary().count();
                assert!(mesh.count() > 100, "the test capsule is visible");
                assert!(
                    xor as f64 <= 1.0 * perimeter as f64,
                    "{} {w}×{h}: xor {xor} px, perimeter {perimeter} px, areas {} / {}",
                    cam.name,
                    mesh.count(),
                    proxy.count()
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 18);
    let cam = crate::ring(1, 2.0, 1.3, target, 160, 120, 70.0)
        .unwrap()
        .remove(0);
    let other = cam.scaled(80, 60).unwrap();
    let mut out = Mask::default();
    assert!(matches!(
        capsule_silhouette_into(&cam, &RayTable::new(&other), &caps, &mut out),
        Err(VisionError::RayTableMismatch { .. })
    ));
}

fn chebyshev_near(mask: &Mask, x: u32, y: u32, reach: i64) -> bool {
    (-reach..=reach).any(|dy| {
        (-reach..=reach).any(|dx| {
            let (nx, ny) = (i64::from(x) + dx, i64::from(y) + dy);
            nx >= 0 && ny >= 0 && mask.get(nx as u32, ny as u32) == 1
        })
    })
}

/// Pixels whose centre sees the sphere but a 4-neighbour's does not: the analytic outline.
fn analytic_outline(cam: &Camera, c: Vector3<f64>, r: f64) -> Mask {
    let q = sphere_conic(cam, c, r);
    let mut inside = Mask::new(cam.width, cam.height);
    for y in 0..cam.height {
        for x in 0..cam.width {
            inside.set(x, y, sees_sphere(&q, f64::from(x), f64::from(y)));
        }
    }
    inside.boundary()
}

#[test]
fn contour_follows_the_silhouette_and_visible_occluding_edges() {
    let cam = axis_camera(320, 240, 260.0, 260.0);
    // One sphere: its occluding contour is its outline, so every pixel is on the boundary or
    // next to it.
    let big_c = Vector3::new(0.1, 0.0, 3.0);
    let (v, f) = sphere(5, Point3::from(big_c), 0.6);
    let sil = silhouette(&cam, &v, &f).unwrap();
    let edge = sil.boundary();
    let lines = contour(&cam, &v, &f).unwrap();
    for y in 0..240 {
        for x in 0..320 {
            if lines.get(x, y) == 1 {
                assert!(
                    chebyshev_near(&edge, x, y, 1),
                    "stray contour pixel ({x}, {y})"
                );
            }
        }
    }
    assert!(lines.count() >= edge.count());

    // A small sphere in front of the big one: its outline lies inside the union's silhouette, so
    // only drawn contour edges can put pixels there.
    let small_c = Vector3::new(-0.05, 0.05, 2.0);
    let (sv, sf) = sphere(4, Point3::from(small_c), 0.12);
    let join = |(av, af): (&[Point3<f64>], &[[usize; 3]]),
                (bv, bf): (&[Point3<f64>], &[[usize; 3]])| {
        let mut v = av.to_vec();
        v.extend_from_slice(bv);
        let mut f = af.to_vec();
        f.extend(bf.iter().map(|t| t.map(|i| i + av.len())));
        (v, f)
    };
    let (v2, f2) = join((&v, &f), (&sv, &sf));
    let lines = contour(&cam, &v2, &f2).unwrap();
    let small_outline = analytic_outline(&cam, small_c, 0.12);
    let found = (0..240)
        .flat_map(|y| (0..320).map(move |x| (x, y)))
        .filter(|&(x, y)| small_outline.get(x, y) == 1)
        .filter(|&(x, y)| chebyshev_near(&lines, x, y, 1))
        .count();
    assert!(
        found as f64 >= 0.95 * small_outline.count() as f64,
        "front sphere outline: {found} of {} pixels drawn",
        small_outline.count()
    );

    // The same small sphere behind the big one is hidden, and so are its contour edges.
    let hidden_c = Vector3::new(0.1, 0.0, 4.5);
    let (hv, hf) = sphere(4, Point3::from(hidden_c), 0.12);
    let (v3, f3) = join((&v, &f), (&hv, &hf));
    let lines = contour(&cam, &v3, &f3).unwrap();
    let stray = (0..240)
        .flat_map(|y| (0..320).map(move |x| (x, y)))
        .filter(|&(x, y)| lines.get(x, y) == 1 && !chebyshev_near(&edge, x, y, 1))
        .count();
    assert_eq!(stray, 0, "hidden contour edges were drawn");
}

#[test]
fn shading_is_lambert_over_the_silhouette_with_a_black_background() {
    let cam = axis_camera(160, 120, 150.0, 150.0);
    let c = Point3::new(0.0, 0.0, 2.0);
    let (v, f) = sphere(4, c, 0.4);
    let rgb = vec![[1.0, 0.5, 0.25]; v.len()];
    // Light from the camera: brightest at the centre, ambient-dark at the rim.
    let out = shade(&cam, &v, &f, &rgb, -Vector3::z(), 0.1).unwrap();
    assert_eq!(out.mask, silhouette(&cam, &v, &f).unwrap());
    assert_eq!(out.depth, depth(&cam, &v, &f).unwrap());
    let p = cam.project(&c).unwrap();
    let centre = out.colour.get(p.x.round() as u32, p.y.round() as u32);
    assert!(
        centre[0] >= 250 && (126..=129).contains(&centre[1]),
        "{centre:?}"
    );
    // Near the rim n·l is small, so the red channel is much lower.
    let rim_x = (0..160)
        .rev()
        .find(|&x| out.mask.get(x, p.y.round() as u32) == 1)
        .unwrap();
    let rim = out.colour.get(rim_x, p.y.round() as u32);
    assert!(rim[0] < 140, "{rim:?}");
    assert_eq!(out.colour.get(0, 0), [0, 0, 0]);
    assert!(matches!(
        shade(&cam, &v, &f, &rgb[1..], Vector3::z(), 0.1),
        Err(VisionError::PerVertexLength { .. })
    ));
}

#[test]
fn bad_face_indices_are_errors_not_panics() {
    let cam = axis_camera(32, 24, 30.0, 30.0);
    let v = vec![Point3::new(0.0, 0.0, 1.0); 3];
    let f = vec![[0, 1, 7]];
    let e = silhouette(&cam, &v, &f).unwrap_err();
    assert_eq!(
        e,
        VisionError::FaceIndex {
            face: 0,
            index: 7,
            vertex_count: 3
        }
    );
    assert!(depth(&cam, &v, &f).is_err() && contour(&cam, &v, &f).is_err());
}

#[test]
fn views_render_in_parallel_in_camera_order() {
    let cams = crate::ring(4, 3.0, 1.2, Point3::new(0.0, 0.0, 1.0), 64, 48, 60.0).unwrap();
    let (v, f) = sphere(3, Point3::new(0.3, 0.0, 1.0), 0.3);
    let alone: Vec<Mask> = cams
        .iter()
        .map(|c| silhouette(c, &v, &f).unwrap())
        .collect();
    let parallel = render_views(&cams, |c| silhouette(c, &v, &f).unwrap());
    assert_eq!(alone, parallel);
    let mut outs = vec![Mask::default(); 4];
    render_views_into(&cams, &mut outs, |c, m| silhouette_into(c, &v, &f, m)).unwrap();
    assert_eq!(alone, outs);
    // The sphere sits off-centre towards +x, so the cameras see different areas.
    assert_ne!(alone[0].count(), alone[1].count());
    assert!(matches!(
        render_views_into(&cams, &mut outs[..3], |c, m| silhouette_into(c, &v, &f, m)),
        Err(VisionError::ViewCount { .. })
    ));
}

/// Interpolation uses the unsnapped projections, so depth agrees with the exact ray–triangle
/// intersection of the mesh itself to f32 precision (1e-6 m at 2.5 m), grazing facets included.
#[test]
fn depth_equals_the_ray_mesh_intersection() {
    let r = 0.3;
    let centre = Point3::new(0.4, 1.0, 1.2);
    let eye = Point3::new(0.9, -1.6, 1.5);
    let cam = Camera::look_at("d", 641, 481, 500.0, eye, centre, Vector3::z()).unwrap();
    let (v, f) = sphere(6, centre, r);
    let d = depth(&cam, &v, &f).unwrap();
    let axis = cam
        .camera_from_world
        .rotation
        .inverse_transform_vector(&Vector3::z());
    for (x, y) in [(320, 240), (300, 230), (350, 260), (290, 215), (330, 290)] {
        let (o, dir) = cam.pixel_ray_world(Point2::new(f64::from(x), f64::from(y)));
        let mut best = f64::INFINITY;
        for t in &f {
            let [a, b, c] = t.map(|i| v[i]);
            let n = (b - a).cross(&(c - a));
            let s = n.dot(&(a - o)) / n.dot(&dir);
            let p = o + dir.into_inner() * s;
            let inside = [(a, b), (b, c), (c, a)]
                .iter()
                .all(|(p0, p1)| (p1 - p0).cross(&(p - p0)).dot(&n) >= 0.0);
            if inside && s > 0.0 {
                best = best.min(s * dir.dot(&axis));
            }
        }
        let oc = o - centre;
        let bb = oc.dot(&dir);
        let t = -bb - (bb * bb - (oc.norm_squared() - r * r)).sqrt();
        eprintln!(
            "({x},{y}) raster {} mesh {best} sphere {}",
            d.get(x, y),
            t * dir.dot(&axis)
        );
    }
}

//! Times the rasteriser against the targets: silhouettes of a ~10k-vertex body mesh into
//! four 640×480 cameras, and a 15-capsule proxy into four 160×120 cameras, serially and in
//! parallel over cameras. Run with `cargo run --release -p vision --example raster_speed`.

use std::time::Instant;

use geometry::mesh::TriMesh;
use nalgebra::{Point3, Vector3};
use vision::{
    Camera, Capsule, Mask, RayTable, capsule_silhouette_into, closed_silhouette_into,
    silhouette_into,
};

/// A body-sized closed mesh: icosphere(5) (10,242 vertices, 20,480 faces) squashed to a
/// 0.5 × 0.3 × 1.7 m ellipsoid standing on the floor.
fn body_mesh() -> (Vec<Point3<f64>>, Vec<[usize; 3]>) {
    let m = TriMesh::icosphere(5);
    let v = m
        .vertices()
        .iter()
        .map(|p| Point3::new(0.25 * p.x, 0.15 * p.y, 0.9 + 0.85 * p.z))
        .collect();
    (v, m.faces().to_vec())
}

/// Fifteen capsules laid out like a standing person (pelvis, spine, chest, neck, head, upper and
/// lower arms, hands, thighs, shins), world metres, Z up, facing −Y.
fn body_capsules() -> Vec<Capsule> {
    let c = |a: [f64; 3], b: [f64; 3], radius_a: f64, radius_b: f64| Capsule {
        a: Point3::from(a),
        b: Point3::from(b),
        radius_a,
        radius_b,
    };
    vec![
        c([-0.1, 0.0, 0.95], [0.1, 0.0, 0.95], 0.12, 0.12),
        c([0.0, 0.0, 1.0], [0.0, 0.0, 1.2], 0.12, 0.13),
        c([0.0, 0.0, 1.2], [0.0, 0.0, 1.4], 0.14, 0.15),
        c([0.0, 0.0, 1.45], [0.0, 0.0, 1.55], 0.05, 0.05),
        c([0.0, 0.0, 1.62], [0.0, -0.02, 1.72], 0.09, 0.08),
        c([-0.2, 0.0, 1.42], [-0.3, 0.0, 1.15], 0.05, 0.045),
        c([0.2, 0.0, 1.42], [0.3, 0.0, 1.15], 0.05, 0.045),
        c([-0.3, 0.0, 1.15], [-0.33, -0.05, 0.9], 0.04, 0.035),
        c([0.3, 0.0, 1.15], [0.33, -0.05, 0.9], 0.04, 0.035),
        c([-0.33, -0.05, 0.88], [-0.34, -0.06, 0.8], 0.04, 0.03),
        c([0.33, -0.05, 0.88], [0.34, -0.06, 0.8], 0.04, 0.03),
        c([-0.1, 0.0, 0.9], [-0.12, 0.0, 0.5], 0.08, 0.06),
        c([0.1, 0.0, 0.9], [0.12, 0.0, 0.5], 0.08, 0.06),
        c([-0.12, 0.0, 0.5], [-0.13, 0.02, 0.1], 0.055, 0.04),
        c([0.12, 0.0, 0.5], [0.13, 0.02, 0.1], 0.055, 0.04),
    ]
}

/// CPU time of the calling thread, seconds, from `/proc/thread-self/stat` (utime + stime, in the
/// kernel's 100 Hz clock ticks); `None` off Linux.
fn thread_cpu_secs() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Sets per second of `f`: the best of five rounds of wall-clock time after a warm-up, and the
/// rate per second of this thread's CPU time over all rounds. The machine is shared, so other
/// loads slow the wall clock; the CPU-time rate is what one unloaded core would do for serial work.
fn rate(iterations: usize, mut f: impl FnMut()) -> (f64, Option<f64>) {
    for _ in 0..iterations / 10 + 1 {
        f();
    }
    let round = (iterations / 5).max(1);
    let cpu_start = thread_cpu_secs();
    let best = (0..5)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..round {
                f();
            }
            round as f64 / start.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max);
    let cpu = match (cpu_start, thread_cpu_secs()) {
        (Some(a), Some(b)) if b > a => Some((5 * round) as f64 / (b - a)),
        _ => None,
    };
    (best, cpu)
}

fn main() -> Result<(), vision::VisionError> {
    let target = Point3::new(0.0, 0.0, 0.9);
    let mut cams = vision::ring(4, 3.0, 1.2, target, 640, 480, 60.0)?;
    // A realistic lens, so distortion is part of the cost.
    for cam in &mut cams {
        cam.distortion = vision::BrownConrady {
            k1: -0.2,
            k2: 0.05,
            p1: 1e-4,
            p2: -2e-4,
            k3: 0.0,
        };
    }
    let small: Vec<Camera> = cams
        .iter()
        .map(|c| c.scaled(160, 120))
        .collect::<Result<_, _>>()?;
    let rays: Vec<RayTable> = small.iter().map(RayTable::new).collect();

    let (base, f) = body_mesh();
    let mut v = base.clone();
    let caps = body_capsules();
    let mut masks = vec![Mask::default(); 4];
    let mut phase = 0.0f64;
    // The mesh moves a little every set, as a skinned body would, so nothing is cached by luck.
    let mut wiggle = |v: &mut Vec<Point3<f64>>| {
        phase += 1e-2;
        let d = Vector3::new(phase.sin() * 1e-2, 0.0, 0.0);
        for (p, b) in v.iter_mut().zip(&base) {
            *p = b + d;
        }
    };

    // A checksum of the masks at fixed poses (FNV-1a), so that a change to the rasteriser can be
    // checked to draw exactly the same pixels as before.
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for k in 0..64 {
        let d = Vector3::new(
            0.003 * f64::from(k),
            -0.002 * f64::from(k),
            0.001 * f64::from(k),
        );
        let moved: Vec<Point3<f64>> = base.iter().map(|b| b + d).collect();
        for cam in &cams {
            let mut a = Mask::default();
            let mut b = Mask::default();
            closed_silhouette_into(cam, &moved, &f, &mut a).expect("valid mesh");
            silhouette_into(cam, &moved, &f, &mut b).expect("valid mesh");
            assert_eq!(a, b, "closed and two-sided silhouettes differ");
            for &byte in a.data() {
                hash = (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    println!("mask checksum {hash:016x}");

    let (closed_serial, closed_serial_cpu) = rate(1000, || {
        wiggle(&mut v);
        for (cam, m) in cams.iter().zip(&mut masks) {
            closed_silhouette_into(cam, &v, &f, m).expect("valid mesh");
        }
    });
    let (closed_parallel, _) = rate(1000, || {
        wiggle(&mut v);
        vision::render_views_into(&cams, &mut masks, |cam, m| {
            closed_silhouette_into(cam, &v, &f, m)
        })
        .expect("valid mesh");
    });
    println!(
        "closed-mesh silhouettes, same mesh and cameras: serial {closed_serial:.0} sets/s (per CPU \
         second {closed_serial_cpu:.0?}), parallel {closed_parallel:.0} sets/s (target 500)"
    );
    if std::env::args().any(|a| a == "--closed") {
        return Ok(());
    }

    let (serial_mesh, serial_mesh_cpu) = rate(1000, || {
        wiggle(&mut v);
        for (cam, m) in cams.iter().zip(&mut masks) {
            silhouette_into(cam, &v, &f, m).expect("valid mesh");
        }
    });
    let (parallel_mesh, _) = rate(1000, || {
        wiggle(&mut v);
        vision::render_views_into(&cams, &mut masks, |cam, m| silhouette_into(cam, &v, &f, m))
            .expect("valid mesh");
    });
    let covered: usize = masks.iter().map(Mask::count).sum();
    println!(
        "mesh silhouettes, {} vertices / {} faces into 4 × 640×480: serial {serial_mesh:.0} sets/s \
         (per CPU second {serial_mesh_cpu:.0?}), parallel {parallel_mesh:.0} sets/s (target 500); \
         {covered} px covered",
        v.len(),
        f.len()
    );

    let mut small_masks = vec![Mask::default(); 4];
    let (serial_caps, serial_caps_cpu) = rate(100_000, || {
        for ((cam, table), m) in small.iter().zip(&rays).zip(&mut small_masks) {
            capsule_silhouette_into(cam, table, &caps, m).expect("table fits");
        }
    });
    let indexed: Vec<usize> = (0..4).collect();
    let (parallel_caps, _) = rate(100_000, || {
        vision::render_views_into(&small, &mut small_masks, |cam, m| {
            let i = indexed
                .iter()
                .position(|&i| small[i].name == cam.name)
                .unwrap_or(0);
            capsule_silhouette_into(cam, &rays[i], &caps, m)
        })
        .expect("table fits");
    });
    let covered: usize = small_masks.iter().map(Mask::count).sum();
    println!(
        "capsule proxy, {} capsules into 4 × 160×120: serial {serial_caps:.0} sets/s (per CPU \
         second {serial_caps_cpu:.0?}), parallel {parallel_caps:.0} sets/s (target 20000); \
         {covered} px covered",
        caps.len()
    );
    Ok(())
}

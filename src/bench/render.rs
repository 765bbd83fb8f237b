//! `orchesis bench render`: what the estimator pays per particle — the skinned body mesh drawn as
//! silhouettes into 4 cameras at 640×480, and the capsule proxy into 4 cameras at 160×120.
//!
//! Each set is one pose (skin or place the proxy, then draw every camera). Sets run in parallel
//! over the machine's cores, one set per task, as a particle filter evaluates particles; within a
//! set the cameras run one after another (at these sizes a camera is too little work to split).
//! Poses cycle through a built-in phrase so every set draws a different figure.

use nalgebra::{Isometry3, Point3};
use pose::phrases::{Phrase, Variation, phrase_motion};
use rayon::prelude::*;
use vision::raster::{Mask, RayTable, capsule_silhouette_into, closed_silhouette_into};

use super::{Record, time_runs};

const SUITE: &str = "render";

/// Runs both cases; `quick` cuts the repetitions.
pub fn run(quick: bool) -> anyhow::Result<Vec<Record>> {
    let runs = if quick { 2 } else { 9 };
    let proportions = pose::Proportions::default();
    let body = pose::body::BodyModel::new(&proportions)?;
    let motion = phrase_motion(
        &[Phrase::PortDeBras, Phrase::Turn],
        &Variation::default(),
        &proportions,
        30.0,
        None,
    );
    let poses: Vec<Vec<Isometry3<f64>>> = (0..motion.frame_count())
        .map(|f| {
            motion
                .skeleton
                .forward_kinematics(motion.channels(f).expect("a channel motion"))
        })
        .collect();
    let target = Point3::new(0.0, 0.0, 0.55 * proportions.height_m);
    let big = vision::ring(4, 3.6, 1.5, target, 640, 480, 60.0)?;
    let small: Vec<vision::Camera> = big
        .iter()
        .map(|c| c.scaled(160, 120))
        .collect::<Result<_, _>>()?;
    let tables: Vec<RayTable> = small.iter().map(RayTable::new).collect();
    let threads = rayon::current_num_threads();
    let mut out = Vec::new();

    // Mesh silhouettes: 64 sets per timed run.
    let sets = 64;
    let draw_mesh = || -> Result<usize, vision::VisionError> {
        (0..sets)
            .into_par_iter()
            .map_init(
                || (Vec::new(), vec![Mask::default(); big.len()]),
                |(verts, masks), i| {
                    body.skin_into(&poses[i % poses.len()], verts);
                    let mut area = 0;
                    for (cam, mask) in big.iter().zip(masks.iter_mut()) {
                        closed_silhouette_into(cam, verts, body.mesh().faces(), mask)?;
                        area += mask.count();
                    }
                    Ok(area)
                },
            )
            .try_reduce(|| 0, |a, b| Ok(a + b))
    };
    let area = draw_mesh()?;
    let t = time_runs(runs, draw_mesh);
    out.push(
        Record::new(SUITE, "mesh_silhouettes_4x640x480", t)
            .with("renders_per_s", sets as f64 / (t.median_ms / 1e3))
            .with("sets_per_run", sets)
            .with("vertices", body.mesh().vertex_count())
            .with("triangles", body.mesh().face_count())
            .with(
                "mean_silhouette_px",
                area as f64 / (sets * big.len()) as f64,
            )
            .with("threads", threads),
    );

    // Capsule proxy silhouettes: 4,096 sets per timed run.
    let sets = 4096;
    let draw_proxy = || -> Result<usize, vision::VisionError> {
        (0..sets)
            .into_par_iter()
            .map_init(
                || (Vec::new(), vec![Mask::default(); small.len()]),
                |(caps, masks), i| {
                    body.proxy_into(&poses[i % poses.len()], caps);
                    let mut area = 0;
                    for ((cam, table), mask) in small.iter().zip(&tables).zip(masks.iter_mut()) {
                        capsule_silhouette_into(cam, table, caps, mask)?;
                        area += mask.count();
                    }
                    Ok(area)
                },
            )
            .try_reduce(|| 0, |a, b| Ok(a + b))
    };
    let area = draw_proxy()?;
    let t = time_runs(runs, draw_proxy);
    let mut caps = Vec::new();
    body.proxy_into(&poses[0], &mut caps);
    out.push(
        Record::new(SUITE, "proxy_silhouettes_4x160x120", t)
            .with("renders_per_s", sets as f64 / (t.median_ms / 1e3))
            .with("sets_per_run", sets)
            .with("capsules", caps.len())
            .with(
                "mean_silhouette_px",
                area as f64 / (sets * small.len()) as f64,
            )
            .with("threads", threads),
    );
    Ok(out)
}

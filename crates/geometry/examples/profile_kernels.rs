//! Runs one kernel in a loop for profiling (`perf record`): `cargo run --release -p geometry --example
//! profile_kernels -- edt|edt640|edt1080|fps|kd|eigs [reps]`. `edt640` and `edt1080` time the bench's blob
//! silhouette at 640×480 and 1920×1080 and print the median per call.

use std::time::Instant;

use geometry::rng::SplitMix64;
use geometry::sampling::farthest_point_sampling;
use geometry::spatial::PointIndex;
use geometry::{
    DistanceField, EigenOptions, Point3, TriMesh, cotan_laplacian, smallest_eigenpairs,
};

fn main() -> Result<(), geometry::GeometryError> {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map_or("edt", String::as_str);
    let reps: usize = args.get(2).and_then(|r| r.parse().ok()).unwrap_or(20);
    let ico6 = TriMesh::icosphere(6);
    let mut rng = SplitMix64::new(1);
    let (w, h) = (1920, 1080);
    let img: Vec<u8> = (0..w * h)
        .map(|i| {
            if ((i % w) as i64 - 960).pow(2) + ((i / w) as i64 - 540).pow(2) < 90_000 {
                0
            } else {
                255
            }
        })
        .collect();
    if let Some((w, h)) = match which {
        "edt640" | "edt640raw" => Some((640, 480)),
        "edt1080" | "edt1080raw" => Some((1920, 1080)),
        _ => None,
    } {
        // `…raw` reads the peer script's own image (raw bytes, row-major) from EDT_IMAGE, to check that
        // the silhouette's pixels, which differ from ours, do not move the timing.
        let img = if which.ends_with("raw") {
            let path = std::env::var("EDT_IMAGE").unwrap_or_default();
            std::fs::read(&path).unwrap_or_else(|e| panic!("reading EDT_IMAGE={path}: {e}"))
        } else {
            blob_silhouette(w, h)
        };
        let mut ms = Vec::with_capacity(reps);
        DistanceField::from_zero_pixels(&img, w, h)?;
        for _ in 0..reps {
            let t0 = Instant::now();
            std::hint::black_box(DistanceField::from_zero_pixels(&img, w, h)?);
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        ms.sort_by(f64::total_cmp);
        println!(
            "{which}: median {:.3} ms, min {:.3} ms over {reps} calls",
            ms[reps / 2],
            ms[0]
        );
        return Ok(());
    }
    let start = Instant::now();
    for _ in 0..reps {
        match which {
            "edt" => {
                DistanceField::from_zero_pixels(&img, w, h)?;
            }
            "fps" => {
                farthest_point_sampling(ico6.vertices(), 500, 0)?;
            }
            "kd" => {
                let a: Vec<Point3<f64>> = (0..30_000)
                    .map(|_| Point3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()))
                    .collect();
                let b: Vec<Point3<f64>> = (0..30_000)
                    .map(|_| Point3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()))
                    .collect();
                PointIndex::new(&a)?.nearest(&b)?;
            }
            "kdvariants" => {
                use kiddo::batch::Executor;
                use kiddo::{ImmutableKdTree, SquaredEuclidean};
                let a: Vec<[f64; 3]> = (0..30_000)
                    .map(|_| [rng.next_f64(), rng.next_f64(), rng.next_f64()])
                    .collect();
                let b: Vec<[f64; 3]> = (0..30_000)
                    .map(|_| [rng.next_f64(), rng.next_f64(), rng.next_f64()])
                    .collect();
                for variant in 0..4 {
                    let t0 = Instant::now();
                    for _ in 0..10 {
                        let tree: ImmutableKdTree<f64, 3> = if variant % 2 == 0 {
                            ImmutableKdTree::new_from_slice(&a).unwrap()
                        } else {
                            ImmutableKdTree::new_from_slice_parallel(&a).unwrap()
                        };
                        let ex = if variant < 2 {
                            Executor::serial()
                        } else {
                            Executor::parallel().with_default_static_chunking()
                        };
                        let r = tree
                            .query_batch(&b)
                            .with_executor(&ex)
                            .nearest_one::<SquaredEuclidean<f64>>()
                            .execute();
                        std::hint::black_box(r);
                    }
                    println!(
                        "variant {variant}: {:.2} ms",
                        t0.elapsed().as_secs_f64() * 1e2
                    );
                }
            }
            "cotan" => {
                cotan_laplacian(&ico6)?;
            }
            _ => {
                let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<usize>().ok());
                let mut opts = EigenOptions::default();
                opts.block_size = env("BLOCK").unwrap_or(opts.block_size);
                opts.max_dim = env("MAXDIM");
                opts.parallel = env("PAR") == Some(1);
                let t0 = Instant::now();
                let lap = cotan_laplacian(&ico6)?;
                let e = smallest_eigenpairs(&lap, 100, &opts)?;
                println!("{:.0} ms", t0.elapsed().as_secs_f64() * 1e3);
                println!(
                    "restarts {} applications {} max residual {:e}",
                    e.restarts,
                    e.operator_applications,
                    e.max_residual()
                );
            }
        }
    }
    println!(
        "{which}: {:.2} ms per rep",
        start.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
    Ok(())
}

/// The blob silhouette of `src/bench/geometry.rs` (kept in step with it by hand): fourteen filled rotated
/// ellipses, 0 on the blob and 255 elsewhere.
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

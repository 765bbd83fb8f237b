//! Runs one kernel in a loop for profiling (`perf record`): `cargo run --release -p geometry --example
//! profile_kernels -- edt|fps|kd|eigs [reps]`.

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

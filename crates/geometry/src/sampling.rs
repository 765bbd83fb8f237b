//! Farthest-point sampling: greedy max–min selection in 3D Euclidean space or in any embedding (e.g. the heat
//! embedding from `heat`). Owns the sampling loop only, not the metric spaces.

use faer::MatRef;
use nalgebra::Point3;
use rayon::prelude::*;

use crate::GeometryError;

/// Points per parallel chunk: large enough that rayon's per-iteration fork/join cost (a few µs) stays small
/// against the chunk's work, small enough to split 40k points over the cores.
const CHUNK: usize = 8192;

fn check(n: usize, m: usize, start: usize) -> Result<(), GeometryError> {
    if start >= n {
        return Err(GeometryError::PointOutOfRange {
            index: start,
            count: n,
        });
    }
    if m > n {
        return Err(GeometryError::InvalidParameter {
            name: "m",
            reason: format!("cannot pick {m} of {n} points"),
        });
    }
    Ok(())
}

/// Picks the larger distance, and the lower index among equal distances (matching `numpy.argmax`).
fn better(a: (f64, usize), b: (f64, usize)) -> (f64, usize) {
    if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) {
        b
    } else {
        a
    }
}

/// The greedy loop shared by both spaces: `update(last, chunk_start, min_dist_chunk)` lowers each point's
/// squared distance to the chosen set by its squared distance to `last` and returns the chunk's arg-max.
fn fps_loop(
    n: usize,
    m: usize,
    start: usize,
    update: impl Fn(usize, usize, &mut [f64]) -> (f64, usize) + Sync,
) -> Vec<usize> {
    let mut chosen = Vec::with_capacity(m);
    if m == 0 {
        return chosen;
    }
    chosen.push(start);
    let mut min_dist = vec![f64::INFINITY; n];
    let mut last = start;
    for _ in 1..m {
        let best = if n <= CHUNK {
            update(last, 0, &mut min_dist)
        } else {
            min_dist
                .par_chunks_mut(CHUNK)
                .enumerate()
                .map(|(c, chunk)| update(last, c * CHUNK, chunk))
                .reduce(|| (f64::NEG_INFINITY, usize::MAX), better)
        };
        last = best.1;
        chosen.push(last);
    }
    chosen
}

/// Farthest-point sampling of `m` of `points`, starting at index `start`: each step picks the point farthest
/// (Euclidean) from all chosen so far. `O(n·m)`; returns indices in pick order.
pub fn farthest_point_sampling(
    points: &[Point3<f64>],
    m: usize,
    start: usize,
) -> Result<Vec<usize>, GeometryError> {
    let n = points.len();
    check(n, m, start)?;
    // Structure-of-arrays so the inner loop vectorizes.
    let xs: Vec<f64> = points.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = points.iter().map(|p| p.z).collect();
    Ok(fps_loop(n, m, start, |last, offset, md| {
        let (lx, ly, lz) = (xs[last], ys[last], zs[last]);
        let len = md.len();
        let (x, y, z) = (
            &xs[offset..offset + len],
            &ys[offset..offset + len],
            &zs[offset..offset + len],
        );
        for i in 0..len {
            let (dx, dy, dz) = (x[i] - lx, y[i] - ly, z[i] - lz);
            let d = dx * dx + dy * dy + dz * dz;
            if d < md[i] {
                md[i] = d;
            }
        }
        // Separate arg-max pass: keeps the update loop branch-free for vectorization.
        let mut best = (f64::NEG_INFINITY, usize::MAX);
        for (i, &d) in md.iter().enumerate() {
            if d > best.0 {
                best = (d, offset + i);
            }
        }
        best
    }))
}

/// Farthest-point sampling in an embedding: row `p` of `embedding` is point `p` (e.g. [`crate::heat::heat_embedding`],
/// where Euclidean distance is heat-diffusion distance).
pub fn farthest_point_sampling_embedding(
    embedding: MatRef<'_, f64>,
    m: usize,
    start: usize,
) -> Result<Vec<usize>, GeometryError> {
    let (n, dim) = (embedding.nrows(), embedding.ncols());
    check(n, m, start)?;
    // Row-major copy so each point's coordinates are contiguous.
    let mut rows = vec![0.0; n * dim];
    for c in 0..dim {
        for (r, &v) in embedding.col(c).iter().enumerate() {
            rows[r * dim + c] = v;
        }
    }
    Ok(fps_loop(n, m, start, |last, offset, md| {
        let pl = &rows[last * dim..(last + 1) * dim];
        let mut best = (f64::NEG_INFINITY, usize::MAX);
        for (i, slot) in md.iter_mut().enumerate() {
            let p = &rows[(offset + i) * dim..(offset + i + 1) * dim];
            let d: f64 = p.iter().zip(pl).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < *slot {
                *slot = d;
            }
            if *slot > best.0 {
                best = (*slot, offset + i);
            }
        }
        best
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// Straightforward serial reference.
    fn reference(points: &[Point3<f64>], m: usize, start: usize) -> Vec<usize> {
        let mut chosen = vec![start];
        while chosen.len() < m {
            let (mut best, mut arg) = (-1.0, 0);
            for (i, p) in points.iter().enumerate() {
                let d = chosen
                    .iter()
                    .map(|&c| (p - points[c]).norm_squared())
                    .fold(f64::INFINITY, f64::min);
                if d > best {
                    (best, arg) = (d, i);
                }
            }
            chosen.push(arg);
        }
        chosen
    }

    #[test]
    fn matches_reference_serial_and_parallel_sizes() {
        let mut rng = SplitMix64::new(3);
        for n in [50, 20_000] {
            let pts: Vec<Point3<f64>> = (0..n)
                .map(|_| Point3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()))
                .collect();
            let m = if n > 1000 { 12 } else { 30 };
            assert_eq!(
                farthest_point_sampling(&pts, m, 0).unwrap(),
                reference(&pts, m, 0)
            );
            let mut emb = faer::Mat::<f64>::zeros(n, 3);
            for (i, p) in pts.iter().enumerate() {
                for c in 0..3 {
                    emb[(i, c)] = p[c];
                }
            }
            assert_eq!(
                farthest_point_sampling_embedding(emb.as_ref(), m, 0).unwrap(),
                reference(&pts, m, 0)
            );
        }
    }

    #[test]
    fn rejects_bad_arguments() {
        let pts = vec![Point3::origin(); 3];
        assert!(farthest_point_sampling(&pts, 2, 3).is_err());
        assert!(farthest_point_sampling(&pts, 4, 0).is_err());
    }
}

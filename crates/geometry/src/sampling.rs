//! Farthest-point sampling: greedy max–min selection in 3D Euclidean space or in any embedding (e.g. the heat
//! embedding from `heat`). Owns the sampling loop only, not the metric spaces.

use faer::MatRef;
use nalgebra::Point3;

use crate::GeometryError;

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

/// The greedy max–min loop over any metric given by squared distances `dist_sq(i, j)`, pruned with the
/// triangle inequality (exact, not approximate).
///
/// Every point belongs to the cell of its nearest chosen centre, and each cell knows its radius (the largest
/// squared distance of its points). A new centre `c` can only capture points of cell `j` if
/// `d(centre_j, c) < 2·radius_j`, so each step scans the few cells near `c` instead of all `n` points, and
/// the next pick is the arg-max over cells. The result equals the plain `O(n·m)` loop's exactly: the same
/// distances are computed the same way, and ties go to the lowest index (like `numpy.argmax`).
fn fps_pruned(
    n: usize,
    m: usize,
    start: usize,
    dist_sq: impl Fn(usize, usize) -> f64,
) -> Vec<usize> {
    let mut chosen = Vec::with_capacity(m);
    if m == 0 {
        return chosen;
    }
    let mut min_dist = vec![f64::INFINITY; n];
    // Cell 0 (centre `start`) holds every point before the first scan.
    let mut cells: Vec<Vec<usize>> = vec![(0..n).collect()];
    let mut radius: Vec<f64> = vec![f64::INFINITY];
    let mut best: Vec<(f64, usize)> = vec![(f64::INFINITY, 0)];
    chosen.push(start);
    let mut captured = Vec::new();
    loop {
        let c = chosen.len() - 1;
        let p = chosen[c];
        captured.clear();
        for j in 0..c.max(1) {
            // Cell `c` itself is new (empty) except on the very first step, when cell 0 is `start`'s.
            if j == c && c != 0 {
                continue;
            }
            let centre_gap = if c == 0 { 0.0 } else { dist_sq(chosen[j], p) };
            // d(q, p) ≥ d(centre, p) − d(q, centre) ≥ radius when centre_gap ≥ 4·radius²: nothing to capture.
            // The 1e-9 margin covers rounding in the computed distances.
            if c != 0 && centre_gap >= 4.0 * radius[j] * (1.0 + 1e-9) {
                continue;
            }
            let (mut r, mut arg) = (f64::NEG_INFINITY, usize::MAX);
            cells[j].retain(|&q| {
                let d = dist_sq(q, p);
                if d < min_dist[q] {
                    min_dist[q] = d;
                    if c != 0 {
                        captured.push(q);
                        return false;
                    }
                }
                let mq = min_dist[q];
                if mq > r || (mq == r && q < arg) {
                    (r, arg) = (mq, q);
                }
                true
            });
            radius[j] = r.max(0.0);
            best[j] = (r, arg);
        }
        if c != 0 {
            let (mut r, mut arg) = (f64::NEG_INFINITY, usize::MAX);
            for &q in &captured {
                if min_dist[q] > r || (min_dist[q] == r && q < arg) {
                    (r, arg) = (min_dist[q], q);
                }
            }
            cells.push(captured.clone());
            radius.push(r.max(0.0));
            best.push((r, arg));
        }
        if chosen.len() == m {
            return chosen;
        }
        let next = best
            .iter()
            .fold((f64::NEG_INFINITY, usize::MAX), |acc, &b| better(acc, b));
        chosen.push(next.1);
    }
}

/// Farthest-point sampling of `m` of `points`, starting at index `start`: each step picks the point farthest
/// (Euclidean) from all chosen so far; ties go to the lowest index. Returns indices in pick order.
pub fn farthest_point_sampling(
    points: &[Point3<f64>],
    m: usize,
    start: usize,
) -> Result<Vec<usize>, GeometryError> {
    let n = points.len();
    check(n, m, start)?;
    if let Some(vertex) = points
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(GeometryError::NonFiniteVertex { vertex });
    }
    Ok(fps_pruned(n, m, start, |i, j| {
        let (a, b) = (&points[i], &points[j]);
        let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
        dx * dx + dy * dy + dz * dz
    }))
}

/// Farthest-point sampling in an embedding: row `p` of `embedding` is point `p` (e.g.
/// [`crate::heat::heat_embedding`], where Euclidean distance is heat-diffusion distance).
pub fn farthest_point_sampling_embedding(
    embedding: MatRef<'_, f64>,
    m: usize,
    start: usize,
) -> Result<Vec<usize>, GeometryError> {
    let (n, dim) = (embedding.nrows(), embedding.ncols());
    check(n, m, start)?;
    if (0..dim).any(|c| embedding.col(c).iter().any(|v| !v.is_finite())) {
        return Err(GeometryError::InvalidParameter {
            name: "embedding",
            reason: "non-finite coordinate".into(),
        });
    }
    // Row-major copy so each point's coordinates are contiguous.
    let mut rows = vec![0.0; n * dim];
    for c in 0..dim {
        for (r, &v) in embedding.col(c).iter().enumerate() {
            rows[r * dim + c] = v;
        }
    }
    Ok(fps_pruned(n, m, start, |i, j| {
        let (a, b) = (&rows[i * dim..(i + 1) * dim], &rows[j * dim..(j + 1) * dim]);
        a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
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
    fn matches_reference_on_symmetric_icosphere_with_ties() {
        // The icosphere is highly symmetric, so many candidates tie; the lowest index must win every time.
        let mesh = crate::TriMesh::icosphere(3);
        let got = farthest_point_sampling(mesh.vertices(), 60, 0).unwrap();
        assert_eq!(got, reference(mesh.vertices(), 60, 0));
    }

    #[test]
    fn rejects_bad_arguments() {
        let pts = vec![Point3::origin(); 3];
        assert!(farthest_point_sampling(&pts, 2, 3).is_err());
        assert!(farthest_point_sampling(&pts, 4, 0).is_err());
    }
}

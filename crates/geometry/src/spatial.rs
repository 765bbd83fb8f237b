//! Nearest-neighbour search over 3D point sets (a thin layer over kiddo's immutable KD-tree): k-NN queries,
//! bidirectional closest-point pairs and the chamfer distance. Owns no sampling and no metric other than Euclidean.

use std::num::NonZeroUsize;

use kiddo::batch::Executor;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;

use crate::GeometryError;

/// A KD-tree over a fixed set of 3D points, answering exact nearest-neighbour queries.
#[derive(Debug)]
pub struct PointIndex {
    tree: ImmutableKdTree<f64, 3>,
    len: usize,
}

/// One neighbour: the index into the indexed point set and the squared Euclidean distance to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the point in the set the index was built on.
    pub index: usize,
    /// Squared Euclidean distance from the query.
    pub distance_sq: f64,
}

/// Batch queries split statically into a few chunks per thread with a serial fallback for small batches:
/// fewer hand-offs than kiddo's default dynamic scheduling, which matters on a shared, oversubscribed machine.
fn executor() -> Executor {
    Executor::parallel()
        .with_default_static_chunking()
        .with_serial_fallback()
}

fn to_arrays(points: &[Point3<f64>]) -> Result<Vec<[f64; 3]>, GeometryError> {
    if let Some(vertex) = points
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(GeometryError::NonFiniteVertex { vertex });
    }
    Ok(points.iter().map(|p| [p.x, p.y, p.z]).collect())
}

impl PointIndex {
    /// Builds the tree (in parallel on the current rayon pool for large sets). Rejects empty sets, non-finite
    /// coordinates, and sets larger than `u32::MAX` points.
    pub fn new(points: &[Point3<f64>]) -> Result<Self, GeometryError> {
        if points.is_empty() {
            return Err(GeometryError::EmptyMesh);
        }
        let arrays = to_arrays(points)?;
        let tree = ImmutableKdTree::new_from_slice_parallel(&arrays).map_err(|e| {
            GeometryError::InvalidParameter {
                name: "points",
                reason: format!("{e:?}"),
            }
        })?;
        Ok(Self {
            tree,
            len: points.len(),
        })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no points are indexed (never, since construction rejects empty sets).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest indexed point to each query (queries run in parallel).
    pub fn nearest(&self, queries: &[Point3<f64>]) -> Result<Vec<Neighbour>, GeometryError> {
        let q = to_arrays(queries)?;
        if q.is_empty() {
            return Ok(Vec::new());
        }
        let found = self
            .tree
            .query_batch(&q)
            .with_executor(&executor())
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        Ok(found
            .into_iter()
            .map(|r| Neighbour {
                index: r.item as usize,
                distance_sq: r.distance,
            })
            .collect())
    }

    /// The `k` nearest indexed points to each query, closest first (`k` is capped at the set size).
    pub fn knn(
        &self,
        queries: &[Point3<f64>],
        k: usize,
    ) -> Result<Vec<Vec<Neighbour>>, GeometryError> {
        let Some(k) = NonZeroUsize::new(k.min(self.len)) else {
            return Err(GeometryError::InvalidParameter {
                name: "k",
                reason: "need k ≥ 1".into(),
            });
        };
        let q = to_arrays(queries)?;
        if q.is_empty() {
            return Ok(Vec::new());
        }
        let found = self
            .tree
            .query_batch(&q)
            .with_executor(&executor())
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute();
        Ok(found
            .into_iter()
            .map(|list| {
                list.iter()
                    .map(|r| Neighbour {
                        index: r.item as usize,
                        distance_sq: r.distance,
                    })
                    .collect()
            })
            .collect())
    }
}

/// Closest points in both directions between point sets `a` and `b`.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosestPairs {
    /// For each point of `a`, its nearest point in `b`.
    pub a_to_b: Vec<Neighbour>,
    /// For each point of `b`, its nearest point in `a`.
    pub b_to_a: Vec<Neighbour>,
}

impl ClosestPairs {
    /// Symmetric chamfer distance: mean squared nearest distance from `a` to `b` plus from `b` to `a`.
    pub fn chamfer(&self) -> f64 {
        let mean =
            |v: &[Neighbour]| v.iter().map(|n| n.distance_sq).sum::<f64>() / v.len().max(1) as f64;
        mean(&self.a_to_b) + mean(&self.b_to_a)
    }

    /// Pairs that are each other's nearest neighbour (`(i in a, j in b)`), sorted by `i`.
    pub fn mutual(&self) -> Vec<(usize, usize)> {
        (0..self.a_to_b.len())
            .filter_map(|i| {
                let j = self.a_to_b[i].index;
                (self.b_to_a.get(j).map(|n| n.index) == Some(i)).then_some((i, j))
            })
            .collect()
    }
}

/// Bidirectional closest-point pairs between `a` and `b` (two KD-trees, queries in parallel).
pub fn closest_pairs(a: &[Point3<f64>], b: &[Point3<f64>]) -> Result<ClosestPairs, GeometryError> {
    let (ia, ib) = (PointIndex::new(a)?, PointIndex::new(b)?);
    Ok(ClosestPairs {
        a_to_b: ib.nearest(a)?,
        b_to_a: ia.nearest(b)?,
    })
}

/// Symmetric chamfer distance between two point sets; see [`ClosestPairs::chamfer`].
pub fn chamfer_distance(a: &[Point3<f64>], b: &[Point3<f64>]) -> Result<f64, GeometryError> {
    Ok(closest_pairs(a, b)?.chamfer())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn cloud(rng: &mut SplitMix64, n: usize) -> Vec<Point3<f64>> {
        (0..n)
            .map(|_| Point3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()))
            .collect()
    }

    #[test]
    fn nearest_and_knn_equal_brute_force() {
        let mut rng = SplitMix64::new(11);
        let (a, q) = (cloud(&mut rng, 3000), cloud(&mut rng, 500));
        let index = PointIndex::new(&a).unwrap();
        let nn = index.nearest(&q).unwrap();
        let knn = index.knn(&q, 5).unwrap();
        for (i, p) in q.iter().enumerate() {
            let mut all: Vec<(f64, usize)> = a
                .iter()
                .enumerate()
                .map(|(j, x)| ((p - x).norm_squared(), j))
                .collect();
            all.sort_by(|x, y| x.0.total_cmp(&y.0));
            // Distances must agree exactly (same arithmetic); indices too, since random points have no ties.
            assert_eq!(nn[i].index, all[0].1);
            assert!((nn[i].distance_sq - all[0].0).abs() <= 1e-15);
            for r in 0..5 {
                assert_eq!(knn[i][r].index, all[r].1);
            }
        }
    }

    #[test]
    fn chamfer_zero_for_identical_and_positive_otherwise() {
        let mut rng = SplitMix64::new(5);
        let a = cloud(&mut rng, 200);
        assert_eq!(chamfer_distance(&a, &a).unwrap(), 0.0);
        let shifted: Vec<_> = a
            .iter()
            .map(|p| p + nalgebra::Vector3::new(10.0, 0.0, 0.0))
            .collect();
        let c = chamfer_distance(&a, &shifted).unwrap();
        assert!(c >= 2.0 * 81.0, "{c}");
        let pairs = closest_pairs(&a, &a).unwrap();
        assert_eq!(pairs.mutual().len(), a.len());
    }
}

//! Meshes the zero set of a signed distance field by marching tetrahedra on a regular grid, sampling
//! the field only in bricks near the surface. Owns extraction only; the remesher makes the triangles
//! well shaped.
//!
//! Marching tetrahedra rather than surface nets (`fast-surface-nets`) or marching cubes: on the Kuhn
//! tetrahedralisation of the grid, the zero set of the piecewise-linear interpolant is a closed
//! 2-manifold whenever no sample is exactly zero (we count zero as outside), with no ambiguous cases
//! to resolve and an orientation that follows from the tetrahedron's vertex order alone. Surface nets
//! give non-manifold vertices where two sheets pass through one cell, and marching cubes needs the
//! asymptotic decider to stay manifold. The slivers marching tetrahedra leave are the remesher's job.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

/// Cells per brick edge: a brick's field is sampled only when its centre lies near the surface.
const BRICK: usize = 8;

/// The 12 even permutations of the corners of a tetrahedron: they keep its orientation.
const EVEN: [[usize; 4]; 12] = [
    [0, 1, 2, 3],
    [0, 2, 3, 1],
    [0, 3, 1, 2],
    [1, 0, 3, 2],
    [1, 2, 0, 3],
    [1, 3, 2, 0],
    [2, 0, 1, 3],
    [2, 1, 3, 0],
    [2, 3, 0, 1],
    [3, 0, 2, 1],
    [3, 1, 0, 2],
    [3, 2, 1, 0],
];

/// A triangle soup with shared vertices: positions and counter-clockwise faces, normals outward.
pub(crate) type RawMesh = (Vec<Point3<f64>>, Vec<[usize; 3]>);

/// Extracts the surface `field = 0` inside the box `lo`–`hi` (which must hold the whole surface with
/// room to spare) on a grid of spacing `h_m`. `lipschitz` bounds how fast the field changes per metre;
/// it decides which bricks can be skipped.
pub(crate) fn marching_tetrahedra(
    field: impl Fn(&Point3<f64>) -> f64,
    lo: Point3<f64>,
    hi: Point3<f64>,
    h_m: f64,
    lipschitz: f64,
) -> RawMesh {
    // Two cells of padding keep the surface off the grid boundary, so it closes.
    let origin = lo - Vector3::repeat(2.0 * h_m);
    let span = hi - lo + Vector3::repeat(4.0 * h_m);
    let n = span.map(|s| (s / h_m).ceil() as usize + 1);
    let (nx, ny, nz) = (n.x, n.y, n.z);
    let index = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let point =
        |i: usize, j: usize, k: usize| origin + Vector3::new(i as f64, j as f64, k as f64) * h_m;

    // Samples far from the surface keep only their sign: no edge next to them can cross zero.
    let mut value = vec![0.0f32; nx * ny * nz];
    let bricks = n.map(|c| c.div_ceil(BRICK));
    let half_diag = (BRICK - 1) as f64 * h_m * 3f64.sqrt() / 2.0;
    for bk in 0..bricks.z {
        for bj in 0..bricks.y {
            for bi in 0..bricks.x {
                let c = (BRICK - 1) as f64 / 2.0;
                let centre = origin
                    + Vector3::new(
                        bi as f64 * BRICK as f64 + c,
                        bj as f64 * BRICK as f64 + c,
                        bk as f64 * BRICK as f64 + c,
                    ) * h_m;
                let d = field(&centre);
                let near = d.abs() <= lipschitz * (half_diag + 2.0 * h_m);
                for k in bk * BRICK..((bk + 1) * BRICK).min(nz) {
                    for j in bj * BRICK..((bj + 1) * BRICK).min(ny) {
                        for i in bi * BRICK..((bi + 1) * BRICK).min(nx) {
                            let v = if near {
                                field(&point(i, j, k))
                            } else {
                                d.signum()
                            };
                            value[index(i, j, k)] = v as f32;
                        }
                    }
                }
            }
        }
    }

    // Kuhn's six tetrahedra of a cube: corner 0 to corner 7 adding one axis at a time, in every
    // order. Corner bits are x + 2y + 4z; odd axis orders swap their last two corners so that every
    // tetrahedron is positively oriented.
    let mut tets = Vec::with_capacity(6);
    for (perm, even) in [
        ([0, 1, 2], true),
        ([1, 2, 0], true),
        ([2, 0, 1], true),
        ([0, 2, 1], false),
        ([2, 1, 0], false),
        ([1, 0, 2], false),
    ] {
        let v1 = 1usize << perm[0];
        let v2 = v1 | (1 << perm[1]);
        tets.push(if even { [0, v1, v2, 7] } else { [0, v1, 7, v2] });
    }

    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut faces: Vec<[usize; 3]> = Vec::new();
    let mut on_edge: HashMap<u64, usize> = HashMap::new();
    let inside = |v: f32| v < 0.0;
    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let corner_index: [usize; 8] = std::array::from_fn(|c| {
                    index(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1))
                });
                let corner_value = corner_index.map(|c| value[c]);
                let n_in = corner_value.iter().filter(|&&v| inside(v)).count();
                if n_in == 0 || n_in == 8 {
                    continue;
                }
                for tet in &tets {
                    let t_index = tet.map(|c| corner_index[c]);
                    let t_value = tet.map(|c| corner_value[c]);
                    let mask = t_value.map(inside);
                    let count = mask.iter().filter(|&&m| m).count();
                    if count == 0 || count == 4 {
                        continue;
                    }
                    let mut vertex_on = |a: usize, b: usize| {
                        let (pa, pb) = (t_index[a], t_index[b]);
                        let (lo_i, hi_i) = (pa.min(pb), pa.max(pb));
                        let key = ((lo_i as u64) << 32) | hi_i as u64;
                        *on_edge.entry(key).or_insert_with(|| {
                            let (fa, fb) = (value[lo_i] as f64, value[hi_i] as f64);
                            // Clamped so that no two edge vertices meet at a grid point.
                            let t = (fa / (fa - fb)).clamp(0.01, 0.99);
                            let grid = |q: usize| {
                                let (qi, qj, qk) = (q % nx, (q / nx) % ny, q / (nx * ny));
                                point(qi, qj, qk)
                            };
                            let (ga, gb) = (grid(lo_i), grid(hi_i));
                            vertices.push(ga + (gb - ga) * t);
                            vertices.len() - 1
                        })
                    };
                    match count {
                        1 | 3 => {
                            // The odd corner out, first in an even permutation: the triangle across
                            // its three edges faces away from it.
                            let odd = mask.iter().position(|&m| m == (count == 1)).unwrap_or(0);
                            let p = EVEN
                                .iter()
                                .find(|p| p[0] == odd)
                                .copied()
                                .unwrap_or(EVEN[0]);
                            let (e1, e2, e3) = (
                                vertex_on(p[0], p[1]),
                                vertex_on(p[0], p[2]),
                                vertex_on(p[0], p[3]),
                            );
                            faces.push(if count == 1 {
                                [e1, e2, e3]
                            } else {
                                [e1, e3, e2]
                            });
                        }
                        _ => {
                            // Inside corners a, b and outside c, d in an even permutation: the quad
                            // (ac, ad, bd, bc) faces from a, b towards c, d.
                            let p = EVEN
                                .iter()
                                .find(|p| mask[p[0]] && mask[p[1]])
                                .copied()
                                .unwrap_or(EVEN[0]);
                            let ac = vertex_on(p[0], p[2]);
                            let ad = vertex_on(p[0], p[3]);
                            let bd = vertex_on(p[1], p[3]);
                            let bc = vertex_on(p[1], p[2]);
                            faces.push([ac, ad, bd]);
                            faces.push([ac, bd, bc]);
                        }
                    }
                }
            }
        }
    }
    (vertices, faces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::TriMesh;

    #[test]
    fn a_sphere_comes_out_closed_manifold_outward_and_of_genus_zero() {
        let r = 0.3;
        let (v, f) = marching_tetrahedra(
            |p| p.coords.norm() - r,
            Point3::new(-r, -r, -r),
            Point3::new(r, r, r),
            0.03,
            1.0,
        );
        let mesh = TriMesh::new(v, f).expect("valid indices");
        let report = mesh.report();
        assert!(report.is_closed_manifold(), "{report:?}");
        let edges = 3 * mesh.face_count() / 2;
        let euler = mesh.vertex_count() as i64 - edges as i64 + mesh.face_count() as i64;
        assert_eq!(euler, 2);
        // Outward: the signed volume is positive and close to the sphere's.
        let volume: f64 = mesh
            .faces()
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.vertices()[i].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        assert!((volume - exact).abs() < 0.05 * exact, "{volume} vs {exact}");
    }
}

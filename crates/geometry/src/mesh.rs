//! Triangle meshes: the validated [`TriMesh`] type, its topology report, and the icosphere and grid generators.
//!
//! Owns connectivity checks only; differential operators live in `laplacian`.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use crate::GeometryError;

/// A triangle mesh: vertex positions and counter-clockwise faces of vertex indices.
///
/// Construction checks what would make later kernels index out of bounds or compute garbage (indices in range,
/// no repeated vertex in a face, finite coordinates). Properties that are legal but matter to callers —
/// zero-area faces, boundary, non-manifold edges and vertices — are listed by [`TriMesh::report`].
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    vertices: Vec<Point3<f64>>,
    faces: Vec<[usize; 3]>,
}

/// What [`TriMesh::report`] found about a mesh's topology and face quality.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshReport {
    /// Faces whose area is at most `1e-12 ×` the squared bounding-box diagonal (kept, but contribute nothing to
    /// the Laplacian or mass matrix; see `laplacian`).
    pub degenerate_faces: Vec<usize>,
    /// Number of undirected edges used by exactly one face.
    pub boundary_edges: usize,
    /// Undirected edges (as sorted vertex pairs) used by three or more faces.
    pub nonmanifold_edges: Vec<[usize; 2]>,
    /// Vertices whose incident faces form more than one fan (bow-tie vertices).
    pub nonmanifold_vertices: Vec<usize>,
    /// Interior edges whose two faces traverse them in the same direction (inconsistent orientation).
    pub misoriented_edges: usize,
    /// Vertices referenced by no face.
    pub isolated_vertices: usize,
}

impl MeshReport {
    /// True when every edge has exactly two consistently oriented faces and every vertex is a single fan.
    pub fn is_closed_manifold(&self) -> bool {
        self.boundary_edges == 0 && self.is_manifold()
    }

    /// True when no edge has more than two faces, no vertex is a bow-tie, and orientation is consistent.
    pub fn is_manifold(&self) -> bool {
        self.nonmanifold_edges.is_empty()
            && self.nonmanifold_vertices.is_empty()
            && self.misoriented_edges == 0
    }
}

impl TriMesh {
    /// A mesh from positions and faces, rejecting out-of-range indices, faces that repeat a vertex, and
    /// non-finite coordinates.
    pub fn new(vertices: Vec<Point3<f64>>, faces: Vec<[usize; 3]>) -> Result<Self, GeometryError> {
        if let Some(vertex) = vertices
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(GeometryError::NonFiniteVertex { vertex });
        }
        let vertex_count = vertices.len();
        for (face, f) in faces.iter().enumerate() {
            if let Some(&index) = f.iter().find(|&&i| i >= vertex_count) {
                return Err(GeometryError::IndexOutOfRange {
                    face,
                    index,
                    vertex_count,
                });
            }
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                return Err(GeometryError::RepeatedVertex { face, indices: *f });
            }
        }
        Ok(Self { vertices, faces })
    }

    /// Vertex positions.
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }

    /// Faces as vertex index triples.
    pub fn faces(&self) -> &[[usize; 3]] {
        &self.faces
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    /// Number of faces.
    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// The same connectivity with every vertex mapped through `f` (rigid motions, scaling, noise in tests).
    pub fn map_vertices(
        &self,
        f: impl FnMut(&Point3<f64>) -> Point3<f64>,
    ) -> Result<Self, GeometryError> {
        Self::new(self.vertices.iter().map(f).collect(), self.faces.clone())
    }

    /// Twice the area vector of face `f` (cross product of two edges).
    fn face_cross(&self, f: &[usize; 3]) -> Vector3<f64> {
        let [a, b, c] = f.map(|i| self.vertices[i]);
        (b - a).cross(&(c - a))
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| 0.5 * self.face_cross(f).norm())
            .sum()
    }

    /// Squared length of the bounding-box diagonal (0 for an empty mesh).
    fn bbox_diag_sq(&self) -> f64 {
        let Some(first) = self.vertices.first() else {
            return 0.0;
        };
        let (mut lo, mut hi) = (first.coords, first.coords);
        for p in &self.vertices {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        (hi - lo).norm_squared()
    }

    /// Checks topology and face quality; see [`MeshReport`] for what is reported.
    pub fn report(&self) -> MeshReport {
        let mut report = MeshReport::default();
        let area_floor = 0.5e-12 * self.bbox_diag_sq();
        report.degenerate_faces = (0..self.faces.len())
            .filter(|&f| 0.5 * self.face_cross(&self.faces[f]).norm() <= area_floor)
            .collect();

        // Directed half-edges sorted by their undirected key; runs of equal keys are one edge.
        let mut half: Vec<(usize, usize, bool)> = Vec::with_capacity(3 * self.faces.len());
        for f in &self.faces {
            for e in 0..3 {
                let (a, b) = (f[e], f[(e + 1) % 3]);
                half.push((a.min(b), a.max(b), a < b));
            }
        }
        half.sort_unstable();
        let mut i = 0;
        while i < half.len() {
            let mut j = i + 1;
            while j < half.len() && half[j].0 == half[i].0 && half[j].1 == half[i].1 {
                j += 1;
            }
            match j - i {
                1 => report.boundary_edges += 1,
                2 if half[i].2 == half[i + 1].2 => report.misoriented_edges += 1,
                2 => {}
                _ => report.nonmanifold_edges.push([half[i].0, half[i].1]),
            }
            i = j;
        }

        // A vertex is manifold when its link (the opposite edges of its faces) is one connected path or cycle.
        let mut link: Vec<Vec<[usize; 2]>> = vec![Vec::new(); self.vertices.len()];
        for f in &self.faces {
            for e in 0..3 {
                link[f[e]].push([f[(e + 1) % 3], f[(e + 2) % 3]]);
            }
        }
        for (v, edges) in link.iter().enumerate() {
            if edges.is_empty() {
                report.isolated_vertices += 1;
            } else if link_components(edges) > 1 {
                report.nonmanifold_vertices.push(v);
            }
        }
        report
    }

    /// The unit icosphere: an icosahedron subdivided `subdivisions` times (each face into four), with every new
    /// vertex projected onto the sphere after each step, as trimesh's `icosphere` does. Has `10·4^s + 2` vertices.
    pub fn icosphere(subdivisions: u32) -> Self {
        let t = (1.0 + 5.0f64.sqrt()) / 2.0;
        let raw = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ];
        let mut vertices: Vec<Point3<f64>> = raw
            .iter()
            .map(|&[x, y, z]| Point3::from(Vector3::new(x, y, z).normalize()))
            .collect();
        let mut faces: Vec<[usize; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut midpoint: HashMap<(usize, usize), usize> =
                HashMap::with_capacity(faces.len() * 3 / 2);
            let mut next = Vec::with_capacity(faces.len() * 4);
            for &[a, b, c] in &faces {
                let mut mid = |i: usize, j: usize| {
                    *midpoint.entry((i.min(j), i.max(j))).or_insert_with(|| {
                        let m = (vertices[i].coords + vertices[j].coords).normalize();
                        vertices.push(Point3::from(m));
                        vertices.len() - 1
                    })
                };
                let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            faces = next;
        }
        Self { vertices, faces }
    }

    /// A flat `nx × ny`-cell grid in the z = 0 plane covering `[0, width] × [0, height]`, two triangles per cell
    /// with alternating diagonals (so no direction is favoured). Vertex `(i, j)` has index `j·(nx+1) + i`.
    pub fn grid(nx: usize, ny: usize, width: f64, height: f64) -> Result<Self, GeometryError> {
        if nx == 0 || ny == 0 {
            return Err(GeometryError::InvalidParameter {
                name: "nx, ny",
                reason: "need at least one cell".into(),
            });
        }
        let mut vertices = Vec::with_capacity((nx + 1) * (ny + 1));
        for j in 0..=ny {
            for i in 0..=nx {
                vertices.push(Point3::new(
                    width * i as f64 / nx as f64,
                    height * j as f64 / ny as f64,
                    0.0,
                ));
            }
        }
        let id = |i: usize, j: usize| j * (nx + 1) + i;
        let mut faces = Vec::with_capacity(2 * nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                if (i + j) % 2 == 0 {
                    faces.extend([[a, b, c], [a, c, d]]);
                } else {
                    faces.extend([[a, b, d], [b, c, d]]);
                }
            }
        }
        Self::new(vertices, faces)
    }
}

/// Connected components of a small edge list (a vertex link), by union–find over its distinct vertices.
fn link_components(edges: &[[usize; 2]]) -> usize {
    let mut ids: Vec<usize> = edges.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let mut parent: Vec<usize> = (0..ids.len()).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut components = ids.len();
    for &[a, b] in edges {
        // Both ends are in `ids` by construction, so the searches succeed.
        let (Ok(ia), Ok(ib)) = (ids.binary_search(&a), ids.binary_search(&b)) else {
            continue;
        };
        let (ra, rb) = (find(&mut parent, ia), find(&mut parent, ib));
        if ra != rb {
            parent[ra] = rb;
            components -= 1;
        }
    }
    components
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_counts_and_closed_manifold() {
        for s in 0..4 {
            let m = TriMesh::icosphere(s);
            assert_eq!(m.vertex_count(), 10 * 4usize.pow(s) + 2);
            assert_eq!(m.face_count(), 20 * 4usize.pow(s));
            let r = m.report();
            assert!(r.is_closed_manifold(), "{r:?}");
            assert!(r.degenerate_faces.is_empty());
            for p in m.vertices() {
                assert!((p.coords.norm() - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn grid_has_boundary_and_is_manifold() {
        let g = TriMesh::grid(3, 2, 3.0, 2.0).unwrap();
        let r = g.report();
        assert!(r.is_manifold());
        assert_eq!(r.boundary_edges, 2 * (3 + 2));
        assert!((g.area() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_indices() {
        let v = vec![
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        assert!(matches!(
            TriMesh::new(v.clone(), vec![[0, 1, 3]]),
            Err(GeometryError::IndexOutOfRange { .. })
        ));
        assert!(matches!(
            TriMesh::new(v.clone(), vec![[0, 1, 1]]),
            Err(GeometryError::RepeatedVertex { .. })
        ));
        let mut bad = v;
        bad[1].x = f64::NAN;
        assert!(matches!(
            TriMesh::new(bad, vec![[0, 1, 2]]),
            Err(GeometryError::NonFiniteVertex { vertex: 1 })
        ));
    }

    #[test]
    fn reports_degenerate_and_nonmanifold() {
        // Three faces on edge (0,1) plus a collinear face.
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, -1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(2.0, 0.0, 0.0),
        ];
        let m = TriMesh::new(v, vec![[0, 1, 2], [1, 0, 3], [0, 1, 4], [0, 1, 5]]).unwrap();
        let r = m.report();
        assert_eq!(r.degenerate_faces, vec![3]);
        assert_eq!(r.nonmanifold_edges, vec![[0, 1]]);
        assert!(!r.is_manifold());
    }

    #[test]
    fn reports_bowtie_vertex() {
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(-1.0, -1.0, 0.0),
        ];
        let m = TriMesh::new(v, vec![[0, 1, 2], [0, 3, 4]]).unwrap();
        assert_eq!(m.report().nonmanifold_vertices, vec![0]);
    }
}

//! Isotropic remeshing of a closed manifold triangle mesh onto the body's signed distance field
//! (Botsch & Kobbelt, "A remeshing approach to multiresolution modeling", 2004): split long edges,
//! collapse short ones, flip toward valence 6, relax tangentially, project onto the zero set; then
//! a clean-up that removes every triangle with a small angle. Owns connectivity edits only; the field
//! and the sizing come from [`BodyShape`].
//!
//! Every edit keeps the mesh a closed 2-manifold: collapses check the link condition, flips refuse to
//! duplicate an edge, and no edit is taken that would fold a triangle against the field's normal.

use nalgebra::{Point3, Vector3};

use super::shape::BodyShape;

/// The smallest angle of a triangle, degrees (0 for a degenerate one).
pub(crate) fn min_angle_deg(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> f64 {
    let angle = |p: &Point3<f64>, q: &Point3<f64>, r: &Point3<f64>| {
        let (u, v) = (q - p, r - p);
        u.cross(&v).norm().atan2(u.dot(&v)).to_degrees()
    };
    angle(a, b, c).min(angle(b, c, a)).min(angle(c, a, b))
}

/// The largest angle of a triangle, degrees.
fn max_angle_deg(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> f64 {
    let angle = |p: &Point3<f64>, q: &Point3<f64>, r: &Point3<f64>| {
        let (u, v) = (q - p, r - p);
        u.cross(&v).norm().atan2(u.dot(&v)).to_degrees()
    };
    angle(a, b, c).max(angle(b, c, a)).max(angle(c, a, b))
}

/// A mesh under edit, with vertex-to-face incidence.
#[derive(Debug)]
pub(crate) struct Remesher<'a> {
    shape: &'a BodyShape,
    pos: Vec<Point3<f64>>,
    /// Unit outward normal of the field at each vertex.
    normal: Vec<Vector3<f64>>,
    /// Target edge length at each vertex, metres.
    size: Vec<f64>,
    faces: Vec<[usize; 3]>,
    face_alive: Vec<bool>,
    vf: Vec<Vec<usize>>,
    vertex_alive: Vec<bool>,
    cap_m: f64,
}

/// Fewest degrees a triangle may have after a split, collapse or flip of the main loop: the loop
/// tolerates poor triangles on the way (relaxation repairs most), but never near-degenerate ones.
const EDIT_MIN_DEG: f64 = 2.0;

impl<'a> Remesher<'a> {
    /// Starts from a closed manifold mesh; edge lengths will aim at the shape's local size, capped at
    /// `cap_m`.
    pub(crate) fn new(
        shape: &'a BodyShape,
        vertices: Vec<Point3<f64>>,
        faces: Vec<[usize; 3]>,
        cap_m: f64,
    ) -> Remesher<'a> {
        let mut r = Remesher {
            shape,
            pos: Vec::with_capacity(vertices.len()),
            normal: Vec::with_capacity(vertices.len()),
            size: Vec::with_capacity(vertices.len()),
            face_alive: vec![true; faces.len()],
            vf: Vec::with_capacity(vertices.len()),
            vertex_alive: Vec::with_capacity(vertices.len()),
            faces,
            cap_m,
        };
        for p in vertices {
            r.add_vertex(p);
        }
        for (f, face) in r.faces.iter().enumerate() {
            for &v in face {
                r.vf[v].push(f);
            }
        }
        r
    }

    fn add_vertex(&mut self, p: Point3<f64>) -> usize {
        self.pos.push(p);
        self.normal.push(Vector3::z());
        self.size.push(0.0);
        self.vf.push(Vec::new());
        self.vertex_alive.push(true);
        let v = self.pos.len() - 1;
        self.set_pos(v, p);
        v
    }

    fn set_pos(&mut self, v: usize, p: Point3<f64>) {
        self.pos[v] = p;
        self.normal[v] = self.unit_normal(&p);
        self.size[v] = self.shape.local_size_m(&p).min(self.cap_m);
    }

    fn unit_normal(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.shape
            .gradient(p)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::z)
    }

    fn neighbours(&self, v: usize) -> Vec<usize> {
        let mut n: Vec<usize> = self.vf[v]
            .iter()
            .flat_map(|&f| self.faces[f])
            .filter(|&u| u != v)
            .collect();
        n.sort_unstable();
        n.dedup();
        n
    }

    /// The face `f` rotated to start at `a`.
    fn rotated(&self, f: usize, a: usize) -> [usize; 3] {
        let t = self.faces[f];
        let i = t.iter().position(|&x| x == a).unwrap_or(0);
        [t[i], t[(i + 1) % 3], t[(i + 2) % 3]]
    }

    /// The two faces of edge `a`–`b`: the one running `a → b` and the one running `b → a`.
    fn edge_faces(&self, a: usize, b: usize) -> Option<(usize, usize)> {
        let mut ab = None;
        let mut ba = None;
        for &f in &self.vf[a] {
            let t = self.rotated(f, a);
            if t[1] == b {
                ab = Some(f);
            } else if t[2] == b {
                ba = Some(f);
            }
        }
        Some((ab?, ba?))
    }

    fn edges(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::with_capacity(self.faces.len() * 3 / 2);
        for (f, t) in self.faces.iter().enumerate() {
            if !self.face_alive[f] {
                continue;
            }
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                if a < b {
                    out.push((a, b));
                }
            }
        }
        out
    }

    fn target(&self, a: usize, b: usize) -> f64 {
        0.5 * (self.size[a] + self.size[b])
    }

    fn length(&self, a: usize, b: usize) -> f64 {
        (self.pos[a] - self.pos[b]).norm()
    }

    /// Whether a triangle at these positions is acceptable: not folded against the field's normals
    /// `reference` (the sum of its vertices'), and no angle under `min_deg`.
    fn triangle_ok(p: [&Point3<f64>; 3], reference: &Vector3<f64>, min_deg: f64) -> bool {
        let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
        let Some(n) = n.try_normalize(1e-20) else {
            return false;
        };
        let Some(r) = reference.try_normalize(1e-12) else {
            return false;
        };
        n.dot(&r) > 0.3 && min_angle_deg(p[0], p[1], p[2]) >= min_deg
    }

    fn split(&mut self, a: usize, b: usize) -> bool {
        let Some((f1, f2)) = self.edge_faces(a, b) else {
            return false;
        };
        let c = self.rotated(f1, a)[2];
        let d = self.rotated(f2, b)[2];
        let mid = Point3::from((self.pos[a].coords + self.pos[b].coords) / 2.0);
        let m = self.add_vertex(self.shape.project(&mid));
        let nf1 = self.faces.len();
        let nf2 = nf1 + 1;
        self.faces[f1] = [a, m, c];
        self.faces[f2] = [b, m, d];
        self.faces.push([m, b, c]);
        self.faces.push([m, a, d]);
        self.face_alive.extend([true, true]);
        self.vf[b].retain(|&f| f != f1);
        self.vf[b].push(nf1);
        self.vf[a].retain(|&f| f != f2);
        self.vf[a].push(nf2);
        self.vf[c].push(nf1);
        self.vf[d].push(nf2);
        self.vf[m] = vec![f1, nf1, f2, nf2];
        true
    }

    /// Collapses `b` into `a`, which moves to the surface point nearest the edge's midpoint, when
    /// that keeps the mesh manifold and unfolded, every new triangle's angles at least `min_deg`, and
    /// every new edge at most `max_len_factor` times its target.
    fn try_collapse(&mut self, a: usize, b: usize, min_deg: f64, max_len_factor: f64) -> bool {
        self.collapse_with(a, b, min_deg, max_len_factor, true)
    }

    /// [`Remesher::try_collapse`], projecting the new vertex onto the surface or (`project` false,
    /// for the first coarsening of the much finer grid mesh, whose edge midpoints lie on the
    /// surface to well within the grid's accuracy) leaving it at the midpoint.
    fn collapse_with(
        &mut self,
        a: usize,
        b: usize,
        min_deg: f64,
        max_len_factor: f64,
        project: bool,
    ) -> bool {
        let Some((f1, f2)) = self.edge_faces(a, b) else {
            return false;
        };
        let c = self.rotated(f1, a)[2];
        let d = self.rotated(f2, b)[2];
        if c == d {
            return false;
        }
        let na = self.neighbours(a);
        let nb = self.neighbours(b);
        let common = na.iter().filter(|v| nb.binary_search(v).is_ok()).count();
        if common != 2 || na.len() + nb.len() < 7 || self.vf[c].len() < 4 || self.vf[d].len() < 4 {
            return false;
        }
        let mid = Point3::from((self.pos[a].coords + self.pos[b].coords) / 2.0);
        let size_mid = 0.5 * (self.size[a] + self.size[b]);
        let too_long = |m: &Self, p: &Point3<f64>, size_p: f64| {
            na.iter().chain(&nb).any(|&n| {
                n != a
                    && n != b
                    && (p - m.pos[n]).norm() > max_len_factor * 0.5 * (size_p + m.size[n])
            })
        };
        // The cheap test first, at the midpoint: most refusals are made here.
        if too_long(self, &mid, size_mid) {
            return false;
        }
        let (p, n_p, size_p) = if project {
            let p = self.shape.project(&mid);
            (
                p,
                self.unit_normal(&p),
                self.shape.local_size_m(&p).min(self.cap_m),
            )
        } else {
            let n = (self.normal[a] + self.normal[b])
                .try_normalize(1e-12)
                .unwrap_or(self.normal[a]);
            (mid, n, size_mid)
        };
        if project && too_long(self, &p, size_p) {
            return false;
        }
        for &f in self.vf[a].iter().chain(&self.vf[b]) {
            if f == f1 || f == f2 {
                continue;
            }
            let t = self.faces[f];
            let q = t.map(|v| if v == a || v == b { &p } else { &self.pos[v] });
            let r: Vector3<f64> = t
                .iter()
                .map(|&v| {
                    if v == a || v == b {
                        n_p
                    } else {
                        self.normal[v]
                    }
                })
                .sum();
            if !Self::triangle_ok(q, &r, min_deg) {
                return false;
            }
        }
        // The edit itself.
        for f in [f1, f2] {
            self.face_alive[f] = false;
            for v in self.faces[f] {
                self.vf[v].retain(|&g| g != f);
            }
        }
        let moved = std::mem::take(&mut self.vf[b]);
        for &f in &moved {
            for v in self.faces[f].iter_mut() {
                if *v == b {
                    *v = a;
                }
            }
        }
        self.vf[a].extend(moved);
        self.vertex_alive[b] = false;
        self.pos[a] = p;
        self.normal[a] = n_p;
        self.size[a] = size_p;
        true
    }

    /// Collapses the grid mesh toward the target sizes without touching the field, then projects
    /// every vertex once.
    pub(crate) fn coarsen(&mut self) {
        for _ in 0..30 {
            let mut n = 0;
            for (a, b) in self.edges() {
                if self.vertex_alive[a]
                    && self.vertex_alive[b]
                    && self.length(a, b) < 0.8 * self.target(a, b)
                    && self.collapse_with(a, b, 0.0, 4.0 / 3.0, false)
                {
                    n += 1;
                }
            }
            if n * 100 < self.faces.len() {
                break;
            }
        }
        for v in 0..self.pos.len() {
            if self.vertex_alive[v] {
                let p = self.shape.project(&self.pos[v]);
                self.set_pos(v, p);
            }
        }
    }

    /// Flips edge `a`–`b` when the mesh stays manifold and `accept(old, new)` approves, given the
    /// smallest angle of the two faces before and after.
    fn try_flip(&mut self, a: usize, b: usize, accept: impl Fn(&Self, [usize; 4]) -> bool) -> bool {
        let Some((f1, f2)) = self.edge_faces(a, b) else {
            return false;
        };
        let c = self.rotated(f1, a)[2];
        let d = self.rotated(f2, b)[2];
        if c == d || self.vf[a].len() < 4 || self.vf[b].len() < 4 {
            return false;
        }
        if self.vf[c].iter().any(|&f| self.faces[f].contains(&d)) {
            return false;
        }
        let new1 = [c, a, d];
        let new2 = [d, b, c];
        for t in [new1, new2] {
            let r: Vector3<f64> = t.iter().map(|&v| self.normal[v]).sum();
            if !Self::triangle_ok(t.map(|v| &self.pos[v]), &r, EDIT_MIN_DEG) {
                return false;
            }
        }
        if !accept(self, [a, b, c, d]) {
            return false;
        }
        self.faces[f1] = new1;
        self.faces[f2] = new2;
        self.vf[a].retain(|&f| f != f2);
        self.vf[b].retain(|&f| f != f1);
        self.vf[c].push(f2);
        self.vf[d].push(f1);
        true
    }

    /// The smaller minimum angle of the quad's two triangles, before (`a b c`, `b a d`) and after
    /// (`c a d`, `d b c`) a flip of `a`–`b`.
    fn flip_angles(&self, [a, b, c, d]: [usize; 4]) -> (f64, f64) {
        let p = |v: usize| &self.pos[v];
        let before = min_angle_deg(p(a), p(b), p(c)).min(min_angle_deg(p(b), p(a), p(d)));
        let after = min_angle_deg(p(c), p(a), p(d)).min(min_angle_deg(p(d), p(b), p(c)));
        (before, after)
    }

    fn split_long(&mut self) -> usize {
        let mut n = 0;
        for (a, b) in self.edges() {
            if self.length(a, b) > 4.0 / 3.0 * self.target(a, b) && self.split(a, b) {
                n += 1;
            }
        }
        n
    }

    fn collapse_short(&mut self) -> usize {
        let mut n = 0;
        for (a, b) in self.edges() {
            if !(self.vertex_alive[a] && self.vertex_alive[b]) {
                continue;
            }
            if self.length(a, b) < 0.8 * self.target(a, b)
                && self.try_collapse(a, b, EDIT_MIN_DEG, 4.0 / 3.0)
            {
                n += 1;
            }
        }
        n
    }

    fn flip_to_valence_six(&mut self) -> usize {
        let mut n = 0;
        for (a, b) in self.edges() {
            let flipped = self.try_flip(a, b, |m, [a, b, c, d]| {
                let dev = |v: usize, delta: i64| {
                    let k = m.vf[v].len() as i64 + delta - 6;
                    k * k
                };
                let before = dev(a, 0) + dev(b, 0) + dev(c, 0) + dev(d, 0);
                let after = dev(a, -1) + dev(b, -1) + dev(c, 1) + dev(d, 1);
                after < before
            });
            if flipped {
                n += 1;
            }
        }
        n
    }

    /// Moves each vertex toward the centroid of its neighbours within its tangent plane, then back
    /// onto the surface; a move that would fold a triangle is not taken.
    fn relax(&mut self, min_deg: f64) {
        for v in 0..self.pos.len() {
            let Some((p, n_p)) = self.relaxed(v) else {
                continue;
            };
            if self.move_keeps_angles(v, &p, n_p, min_deg) {
                self.set_pos(v, p);
            }
        }
    }

    /// Where tangential relaxation would take live vertex `v` (its ring's centroid, the normal
    /// component removed, projected onto the surface), with the surface normal there; `None` for
    /// a dead or isolated vertex.
    fn relaxed(&self, v: usize) -> Option<(Point3<f64>, Vector3<f64>)> {
        if !self.vertex_alive[v] {
            return None;
        }
        let ring = self.neighbours(v);
        if ring.is_empty() {
            return None;
        }
        let centroid: Vector3<f64> = ring
            .iter()
            .map(|&u| self.pos[u].coords)
            .sum::<Vector3<f64>>()
            / ring.len() as f64;
        let n = self.normal[v];
        let step = centroid - self.pos[v].coords;
        let tangential = step - n * n.dot(&step);
        let p = self.shape.project(&(self.pos[v] + tangential));
        Some((p, self.unit_normal(&p)))
    }

    /// Whether moving `v` to `p` (normal `n_p`) keeps every triangle around it unfolded with no
    /// angle under `min_deg`.
    fn move_keeps_angles(
        &self,
        v: usize,
        p: &Point3<f64>,
        n_p: Vector3<f64>,
        min_deg: f64,
    ) -> bool {
        self.vf[v].iter().all(|&f| {
            let t = self.faces[f];
            let q = t.map(|u| if u == v { p } else { &self.pos[u] });
            let r: Vector3<f64> = t
                .iter()
                .map(|&u| if u == v { n_p } else { self.normal[u] })
                .sum();
            Self::triangle_ok(q, &r, min_deg)
        })
    }

    /// The main remeshing loop.
    pub(crate) fn remesh(&mut self, iterations: usize) {
        for _ in 0..iterations {
            self.split_long();
            // The mesh from the grid is much finer than the target: collapse until it settles.
            for _ in 0..8 {
                if self.collapse_short() == 0 {
                    break;
                }
            }
            self.flip_to_valence_six();
            self.relax(EDIT_MIN_DEG);
        }
    }

    fn face_min_angle(&self, f: usize) -> f64 {
        let [a, b, c] = self.faces[f].map(|v| &self.pos[v]);
        min_angle_deg(a, b, c)
    }

    /// Removes every triangle with an angle under `min_deg` by local edits that each improve the
    /// worst angle around them; returns how many such triangles are left.
    pub(crate) fn clean_angles(&mut self, min_deg: f64, passes: usize) -> usize {
        // Splitting a cap can leave new caps behind; a budget keeps a pathological surface from
        // growing the mesh without end (it then reports the triangles it could not mend).
        let mut split_budget = self.faces.len() / 50;
        for _ in 0..passes {
            let bad: Vec<usize> = (0..self.faces.len())
                .filter(|&f| self.face_alive[f] && self.face_min_angle(f) < min_deg)
                .collect();
            if bad.is_empty() {
                return 0;
            }
            for f in bad {
                if !self.face_alive[f] || self.face_min_angle(f) >= min_deg {
                    continue;
                }
                self.fix_face(f, min_deg, &mut split_budget);
            }
        }
        (0..self.faces.len())
            .filter(|&f| self.face_alive[f] && self.face_min_angle(f) < min_deg)
            .count()
    }

    fn fix_face(&mut self, f: usize, min_deg: f64, split_budget: &mut usize) {
        let t = self.faces[f];
        let worst_here = self.face_min_angle(f);
        // Edges by length, longest first.
        let mut edges: Vec<(usize, usize)> = (0..3).map(|e| (t[e], t[(e + 1) % 3])).collect();
        edges.sort_by(|x, y| self.length(y.0, y.1).total_cmp(&self.length(x.0, x.1)));
        let [pa, pb, pc] = t.map(|v| &self.pos[v]);
        let obtuse = max_angle_deg(pa, pb, pc) > 100.0;
        // A cap (one angle near 180°) is mended by flipping its longest edge; a needle (one short
        // edge) by collapsing that edge.
        let flip_improves = |m: &Self, quad: [usize; 4]| {
            let (before, after) = m.flip_angles(quad);
            after > before
        };
        if obtuse && self.try_flip(edges[0].0, edges[0].1, flip_improves) {
            return;
        }
        let (sa, sb) = edges[2];
        if self.try_collapse(sa, sb, worst_here.min(min_deg) + 1e-9, 2.0) {
            return;
        }
        for &(a, b) in &edges {
            if self.try_flip(a, b, flip_improves) {
                return;
            }
        }
        if obtuse && *split_budget > 0 {
            let (a, b) = edges[0];
            if self.split(a, b) {
                *split_budget -= 1;
                return;
            }
        }
        // Last resort: smooth the triangle's corners, each move accepted only if it keeps every
        // triangle around it at least as good as this one.
        for v in t {
            let Some((p, n_p)) = self.relaxed(v) else {
                continue;
            };
            let worst_before = self.vf[v]
                .iter()
                .map(|&g| self.face_min_angle(g))
                .fold(f64::INFINITY, f64::min);
            let ok = self.move_keeps_angles(v, &p, n_p, worst_before.min(min_deg) + 1e-9);
            if ok {
                self.set_pos(v, p);
            }
        }
    }

    /// The mesh with dead vertices and faces dropped and indices compacted.
    pub(crate) fn finish(self) -> (Vec<Point3<f64>>, Vec<[usize; 3]>) {
        let mut new_index = vec![usize::MAX; self.pos.len()];
        let mut vertices = Vec::new();
        for (v, p) in self.pos.iter().enumerate() {
            if self.vertex_alive[v] && !self.vf[v].is_empty() {
                new_index[v] = vertices.len();
                vertices.push(*p);
            }
        }
        let faces = self
            .faces
            .iter()
            .zip(&self.face_alive)
            .filter(|(_, alive)| **alive)
            .map(|(t, _)| t.map(|v| new_index[v]))
            .collect();
        (vertices, faces)
    }
}

//! Exact Euclidean distance transform of binary images (Felzenszwalb & Huttenlocher 2012, linear time) and
//! chamfer scoring of projected 2D points against it. Owns images as row-major slices; draws nothing.
//!
//! Two separable passes, each parallel over independent lines:
//! 1. per column, the distance to the nearest feature pixel in that column (a down and an up scan), computed in
//!    vertical strips so every thread walks rows of contiguous memory;
//! 2. per row, the lower envelope of the parabolas `(x − x')² + g(x')²` over the column distances `g`, which is
//!    exactly the squared distance to the nearest feature pixel in the whole image.
//!
//! Squared distances are exact integers (`u32`); the distance is their `f32` square root.

use rayon::prelude::*;

use crate::GeometryError;

/// Squared distance recorded for pixels when the image has no feature pixel at all.
pub const NO_FEATURE: u32 = u32::MAX;

/// Column-distance marker for "no feature in this column".
const INF: u32 = u32::MAX;

/// Rows handled by one parallel task in the row pass (amortizes scratch allocation).
const ROW_BAND: usize = 16;

/// The exact Euclidean distance transform of a binary image: for every pixel, the distance to the nearest
/// feature pixel (feature pixels have distance 0), in pixel units.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceField {
    width: usize,
    height: usize,
    dist_sq: Vec<u32>,
    dist: Vec<f32>,
}

impl DistanceField {
    /// The transform of a row-major `width × height` mask whose `true` pixels are the features.
    pub fn from_features(
        features: &[bool],
        width: usize,
        height: usize,
    ) -> Result<Self, GeometryError> {
        let image: Vec<u8> = features.iter().map(|&f| u8::from(!f)).collect();
        Self::from_zero_pixels(&image, width, height)
    }

    /// The transform with OpenCV's `distanceTransform` convention: features are the pixels equal to zero, so each
    /// non-zero pixel gets its distance to the nearest zero pixel.
    pub fn from_zero_pixels(
        image: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Self, GeometryError> {
        let expected = width
            .checked_mul(height)
            .ok_or(GeometryError::InvalidParameter {
                name: "width, height",
                reason: "image too large".into(),
            })?;
        if image.len() != expected {
            return Err(GeometryError::SizeMismatch {
                expected,
                actual: image.len(),
            });
        }
        if (width as u64).pow(2) + (height as u64).pow(2) >= u64::from(INF) {
            return Err(GeometryError::InvalidParameter {
                name: "width, height",
                reason: "squared diagonal must fit in u32".into(),
            });
        }
        if expected == 0 {
            return Ok(Self {
                width,
                height,
                dist_sq: Vec::new(),
                dist: Vec::new(),
            });
        }
        // Pass 1 writes column distances into `dist_sq`; pass 2 replaces each row by its squared distances.
        let mut dist_sq = vec![0u32; expected];
        column_pass(image, width, &mut dist_sq);
        let mut dist = vec![0f32; expected];
        let arch = pulp::Arch::new();
        dist_sq
            .par_chunks_mut(ROW_BAND * width)
            .zip(dist.par_chunks_mut(ROW_BAND * width))
            .for_each(|(dsq, d)| {
                arch.dispatch(|| {
                    let mut g = vec![INF; width];
                    let mut scratch = Envelope::new(width);
                    for (row_sq, row_d) in dsq.chunks_mut(width).zip(d.chunks_mut(width)) {
                        g.copy_from_slice(row_sq);
                        scratch.run(&g, row_sq);
                        for (o, &s) in row_d.iter_mut().zip(row_sq.iter()) {
                            *o = if s == NO_FEATURE {
                                f32::INFINITY
                            } else {
                                (s as f32).sqrt()
                            };
                        }
                    }
                })
            });
        Ok(Self {
            width,
            height,
            dist_sq,
            dist,
        })
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row-major squared distances ([`NO_FEATURE`] everywhere if the image has no feature pixel).
    pub fn squared(&self) -> &[u32] {
        &self.dist_sq
    }

    /// Row-major distances (`+∞` everywhere if the image has no feature pixel).
    pub fn distances(&self) -> &[f32] {
        &self.dist
    }

    /// Bilinearly interpolated distance at `(x, y)` in pixel coordinates (pixel centres at integers). Points
    /// outside the image read the nearest border value plus their Euclidean distance to the image rectangle, so
    /// the score keeps growing as a projection leaves the frame.
    pub fn sample(&self, x: f64, y: f64) -> f64 {
        if self.dist.is_empty() {
            return f64::INFINITY;
        }
        let (wmax, hmax) = ((self.width - 1) as f64, (self.height - 1) as f64);
        let (cx, cy) = (x.clamp(0.0, wmax), y.clamp(0.0, hmax));
        let outside = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
        let (x0, y0) = (cx.floor() as usize, cy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (cx - x0 as f64, cy - y0 as f64);
        let at = |xx: usize, yy: usize| f64::from(self.dist[yy * self.width + xx]);
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy + outside
    }

    /// Chamfer score of projected points: the mean of [`Self::sample`] over `points` (`[x, y]` pixels), each term
    /// truncated at `truncate` when given (robust to outliers). Non-finite points count as `truncate` (or `+∞`).
    pub fn chamfer_score(&self, points: &[[f64; 2]], truncate: Option<f64>) -> f64 {
        if points.is_empty() {
            return 0.0;
        }
        let cap = truncate.unwrap_or(f64::INFINITY);
        let total: f64 = points
            .par_iter()
            .with_min_len(1024)
            .map(|&[x, y]| {
                if x.is_finite() && y.is_finite() {
                    self.sample(x, y).min(cap)
                } else {
                    cap
                }
            })
            .sum();
        total / points.len() as f64
    }
}

/// Pass 1: `out[y·w + x]` = distance from `(x, y)` to the nearest zero pixel of `image` in column `x` (or
/// [`INF`]). The columns are cut into vertical strips, one parallel task each; a task holds the mutable row
/// pieces of its strip, so it walks rows of contiguous memory (vectorizable) while its strip stays independent.
fn column_pass(image: &[u8], width: usize, out: &mut [u32]) {
    // Strips of at least 64 columns: wide enough for vectorized row scans, enough of them to balance threads.
    let strip = width
        .div_ceil(2 * rayon::current_num_threads())
        .max(64)
        .min(width);
    let n_strips = width.div_ceil(strip);
    let mut pieces: Vec<Vec<&mut [u32]>> = (0..n_strips).map(|_| Vec::new()).collect();
    for row in out.chunks_mut(width) {
        for (s, piece) in row.chunks_mut(strip).enumerate() {
            pieces[s].push(piece);
        }
    }
    // Runtime-dispatched AVX2/AVX-512 context: the workspace targets baseline x86-64, which lacks the unsigned
    // 32-bit min these scans vectorize to. pulp is already in the tree through faer.
    let arch = pulp::Arch::new();
    pieces
        .into_par_iter()
        .enumerate()
        .for_each(|(s, mut rows)| {
            arch.dispatch(|| {
                let x0 = s * strip;
                let height = rows.len();
                for y in 0..height {
                    let src = &image[y * width + x0..][..rows[y].len()];
                    if y == 0 {
                        for (o, &p) in rows[0].iter_mut().zip(src) {
                            *o = if p == 0 { 0 } else { INF };
                        }
                    } else {
                        // Down scan: distance to the nearest feature at or above (INF stays INF via saturation).
                        let (above, below) = rows.split_at_mut(y);
                        let prev = &above[y - 1];
                        for ((o, &p), &u) in below[0].iter_mut().zip(src).zip(prev.iter()) {
                            *o = if p == 0 { 0 } else { u.saturating_add(1) };
                        }
                    }
                }
                // Up scan: the nearer of that and the nearest feature below.
                for y in (0..height.saturating_sub(1)).rev() {
                    let (above, below) = rows.split_at_mut(y + 1);
                    for (o, &b) in above[y].iter_mut().zip(below[0].iter()) {
                        let b = b.saturating_add(1);
                        if b < *o {
                            *o = b;
                        }
                    }
                }
            })
        });
}

/// Scratch for the 1D lower envelope of parabolas. Intersections are kept as exact fractions `zn / zd`
/// (`zd > 0`) and compared by cross-multiplication in `i64`: no division in the loop, and no rounding, so the
/// envelope is exact. Magnitudes stay below `(w² + h²) · 2w < 2⁶³` for any image the constructor accepts.
struct Envelope {
    v: Vec<usize>,
    zn: Vec<i64>,
    zd: Vec<i64>,
}

impl Envelope {
    fn new(n: usize) -> Self {
        Self {
            v: vec![0; n],
            zn: vec![0; n],
            zd: vec![1; n],
        }
    }

    /// `out[q] = min_p (q − p)² + g[p]²` over the `p` with finite `g[p]` ([`NO_FEATURE`] if there are none).
    fn run(&mut self, g: &[u32], out: &mut [u32]) {
        // f(p) + p², the parabola's value at the origin shifted: intersections of p < q lie at
        // ((f(q) + q²) − (f(p) + p²)) / (2(q − p)).
        let key = |p: usize| i64::from(g[p]) * i64::from(g[p]) + (p * p) as i64;
        // k parabolas on the envelope; boundary i (1 ≤ i < k) separates v[i−1] and v[i]; boundary 0 is −∞.
        let mut k = 0usize;
        for (q, &gq) in g.iter().enumerate() {
            if gq == INF {
                continue;
            }
            let kq = key(q);
            loop {
                if k == 0 {
                    self.v[0] = q;
                    k = 1;
                    break;
                }
                let p = self.v[k - 1];
                let (num, den) = (kq - key(p), 2 * (q - p) as i64);
                // Pop v[k−1] while the new intersection lies at or left of its left boundary (never boundary 0).
                if k > 1 && num * self.zd[k - 1] <= self.zn[k - 1] * den {
                    k -= 1;
                } else {
                    self.v[k] = q;
                    self.zn[k] = num;
                    self.zd[k] = den;
                    k += 1;
                    break;
                }
            }
        }
        if k == 0 {
            out.fill(NO_FEATURE);
            return;
        }
        let mut j = 0;
        for (q, o) in out.iter_mut().enumerate() {
            while j + 1 < k && self.zn[j + 1] < q as i64 * self.zd[j + 1] {
                j += 1;
            }
            let p = self.v[j];
            let dx = q.abs_diff(p) as u64;
            let gp = u64::from(g[p]);
            // Fits: dx < width and gp < height, and the constructor checked width² + height² < u32::MAX.
            *o = (dx * dx + gp * gp) as u32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn brute(features: &[bool], w: usize, h: usize) -> Vec<u32> {
        let pts: Vec<(usize, usize)> = (0..w * h)
            .filter(|&i| features[i])
            .map(|i| (i % w, i / w))
            .collect();
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                pts.iter()
                    .map(|&(px, py)| (x.abs_diff(px).pow(2) + y.abs_diff(py).pow(2)) as u32)
                    .min()
                    .unwrap_or(NO_FEATURE)
            })
            .collect()
    }

    #[test]
    fn equals_brute_force_on_random_images() {
        let mut rng = SplitMix64::new(42);
        for &(w, h) in &[
            (1, 1),
            (1, 9),
            (9, 1),
            (7, 5),
            (33, 17),
            (64, 64),
            (130, 70),
            (257, 31),
        ] {
            for density in [0.0, 0.002, 0.05, 0.5, 1.0] {
                let feats: Vec<bool> = (0..w * h).map(|_| rng.next_f64() < density).collect();
                let field = DistanceField::from_features(&feats, w, h).unwrap();
                assert_eq!(
                    field.squared(),
                    brute(&feats, w, h).as_slice(),
                    "{w}x{h} density {density}"
                );
                for (d, s) in field.distances().iter().zip(field.squared()) {
                    if *s != NO_FEATURE {
                        assert!((f64::from(*d) - f64::from(*s).sqrt()).abs() < 1e-4);
                    }
                }
            }
        }
    }

    #[test]
    fn chamfer_score_of_points_on_features_is_zero() {
        let (w, h) = (20, 10);
        let feats: Vec<bool> = (0..w * h).map(|i| i % w == 5).collect();
        let field = DistanceField::from_features(&feats, w, h).unwrap();
        assert_eq!(field.chamfer_score(&[[5.0, 0.0], [5.0, 9.0]], None), 0.0);
        assert!((field.chamfer_score(&[[7.5, 3.0]], None) - 2.5).abs() < 1e-6);
        // Outside the frame: the border value plus the distance outside.
        assert!((field.sample(-3.0, 4.0) - 8.0).abs() < 1e-6);
        assert_eq!(field.chamfer_score(&[[100.0, 4.0]], Some(3.0)), 3.0);
    }

    #[test]
    fn rejects_size_mismatch() {
        assert!(DistanceField::from_features(&[true; 5], 2, 3).is_err());
    }
}

//! Exact Euclidean distance transform of binary images (Felzenszwalb & Huttenlocher 2012, linear time) and
//! chamfer scoring of projected 2D points against it. Owns images as row-major slices; draws nothing.
//!
//! Two separable passes:
//! 1. per column, the distance `g` to the nearest feature pixel in that column (a down and an up scan, walking
//!    rows of contiguous memory so the scans vectorize);
//! 2. per row, the lower envelope of the parabolas `(x − x')² + g(x')²`, which is exactly the squared distance
//!    to the nearest feature pixel in the whole image.
//!
//! Images below [`PARALLEL_MIN_PIXELS`] run on the calling thread, with the up scan fused into the row pass
//! (each row's envelope runs as soon as its column distances are final) and no zero-filled buffers; larger ones
//! run the column scans in parallel vertical strips and the envelopes in parallel row bands.
//!
//! The envelope (`Envelope::run`) is where the time goes, so it avoids unpredictable branches: parabolas that
//! can only win at their own apex (inside runs of feature pixels, on plateaus and ridges of `g`) are left out and
//! their apex values folded in afterwards; the columns still needed are visited through bit masks rather than
//! tested one by one; each parabola's run of columns is filled in whole vector blocks; and turning a boundary into
//! a column index is a multiplication by a tabulated reciprocal with an exact correction, not a division.
//!
//! Squared distances are exact integers (`u32`); the distance is their `f32` square root.

use rayon::prelude::*;

use crate::GeometryError;

/// Squared distance recorded for pixels when the image has no feature pixel at all.
pub const NO_FEATURE: u32 = u32::MAX;

/// Column-distance marker for "no feature in this column".
const INF: u32 = u32::MAX;

/// Images with fewer pixels than this are transformed on the calling thread: below a millisecond per call, waking
/// rayon's workers (slow on a loaded machine) and the extra pass over memory the parallel layout needs cost more
/// than a second core saves. Measured on this project's machine at 640×480 (sequential faster) and 1920×1080
/// (parallel faster); the threshold sits between them (see the crate README).
pub const PARALLEL_MIN_PIXELS: usize = 1 << 20;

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

/// How [`DistanceField::compute`] lays the work out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    Sequential,
    Parallel,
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
        let layout = if image.len() >= PARALLEL_MIN_PIXELS && rayon::current_num_threads() > 1 {
            Layout::Parallel
        } else {
            Layout::Sequential
        };
        Self::compute(image, width, height, layout)
    }

    fn compute(
        image: &[u8],
        width: usize,
        height: usize,
        layout: Layout,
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
        // Runtime-dispatched AVX2/AVX-512 context: the workspace targets baseline x86-64, which lacks the unsigned
        // 32-bit min and conversions the scans and the square root vectorize to. pulp is already in the tree
        // through faer. Helpers called inside are `#[inline(always)]` so they are compiled with those features.
        let arch = pulp::Arch::new();
        let (dist_sq, dist) = match layout {
            Layout::Sequential => arch.dispatch(Sequential { image, width }),
            Layout::Parallel => parallel(arch, image, width),
        };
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

/// The distance of a squared distance (`+∞` for [`NO_FEATURE`]).
#[inline(always)]
fn root(s: u32) -> f32 {
    if s == NO_FEATURE {
        f32::INFINITY
    } else {
        (s as f32).sqrt()
    }
}

/// Down-scan step: `run` holds the distance from the previous row's pixels to the nearest zero pixel at or above
/// them in their column; afterwards it holds that for `row` (`INF` stays `INF` by saturation).
#[inline(always)]
fn down_step(run: &mut [u32], row: &[u8]) {
    for (r, &p) in run.iter_mut().zip(row) {
        *r = if p == 0 { 0 } else { r.saturating_add(1) };
    }
}

/// Up-scan step: `run` holds the final column distances of the row below; afterwards it holds those of the row
/// whose down-scan distances are `down`.
#[inline(always)]
fn up_step(run: &mut [u32], down: &[u32]) {
    for (r, &d) in run.iter_mut().zip(down) {
        *r = d.min(r.saturating_add(1));
    }
}

/// The whole transform on the calling thread. The down scan appends each row to a buffer reserved but not
/// zero-filled; the up scan then walks the rows bottom-up and runs each row's envelope as soon as the row's column
/// distances are final (kept in `run`, one row long), overwriting the down-scan row with the squared distances.
/// The roots are collected last, into another buffer that is never zero-filled.
#[inline(always)]
fn sequential(image: &[u8], width: usize) -> (Vec<u32>, Vec<f32>) {
    let mut run = vec![INF; width];
    let mut dist_sq = Vec::with_capacity(image.len());
    for row in image.chunks_exact(width) {
        down_step(&mut run, row);
        dist_sq.extend_from_slice(&run);
    }
    run.fill(INF);
    let mut envelope = Envelope::new(width);
    for row in dist_sq.chunks_exact_mut(width).rev() {
        up_step(&mut run, row);
        envelope.run(&run, row);
    }
    let dist = dist_sq.iter().map(|&s| root(s)).collect();
    (dist_sq, dist)
}

/// [`sequential`] as a pulp operation: `with_simd` is inlined into pulp's `#[target_feature]` entry point, so the
/// whole transform is compiled for the dispatched instruction set (a closure's body would not be inlined there).
struct Sequential<'a> {
    image: &'a [u8],
    width: usize,
}

impl pulp::WithSimd for Sequential<'_> {
    type Output = (Vec<u32>, Vec<f32>);

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        sequential(self.image, self.width)
    }
}

/// The transform on rayon's pool: column scans in vertical strips, then envelopes and roots in row bands.
fn parallel(arch: pulp::Arch, image: &[u8], width: usize) -> (Vec<u32>, Vec<f32>) {
    let mut dist_sq = vec![0u32; image.len()];
    column_pass(arch, image, width, &mut dist_sq);
    let mut dist = vec![0f32; image.len()];
    dist_sq
        .par_chunks_mut(ROW_BAND * width)
        .zip(dist.par_chunks_mut(ROW_BAND * width))
        .for_each_init(
            || (vec![INF; width], Envelope::new(width)),
            |(g, envelope), (dist_sq, dist)| {
                arch.dispatch(RowBand {
                    dist_sq,
                    dist,
                    g,
                    envelope,
                })
            },
        );
    (dist_sq, dist)
}

/// The row pass over a band of whole rows whose column distances are in `dist_sq`: each row's envelope replaces
/// them by squared distances, and `dist` gets their roots. `g` (one row) and `envelope` are the task's scratch,
/// reused across its bands. A pulp operation, like [`Sequential`].
struct RowBand<'a> {
    dist_sq: &'a mut [u32],
    dist: &'a mut [f32],
    g: &'a mut [u32],
    envelope: &'a mut Envelope,
}

impl pulp::WithSimd for RowBand<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let width = self.g.len();
        let rows = self.dist_sq.chunks_exact_mut(width);
        for (row_sq, row_d) in rows.zip(self.dist.chunks_exact_mut(width)) {
            self.g.copy_from_slice(row_sq);
            self.envelope.run(self.g, row_sq);
            for (o, &s) in row_d.iter_mut().zip(row_sq.iter()) {
                *o = root(s);
            }
        }
    }
}

/// Pass 1 in parallel: `out[y·w + x]` = distance from `(x, y)` to the nearest zero pixel of `image` in column `x`
/// (or [`INF`]). The columns are cut into vertical strips, one parallel task each; a task holds the mutable row
/// pieces of its strip, so it walks rows of contiguous memory (vectorizable) while its strip stays independent.
fn column_pass(arch: pulp::Arch, image: &[u8], width: usize, out: &mut [u32]) {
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
    pieces.into_par_iter().enumerate().for_each(|(s, rows)| {
        arch.dispatch(ColumnStrip {
            image,
            width,
            x0: s * strip,
            rows,
        })
    });
}

/// The down and up scans over one vertical strip starting at column `x0`, given as its piece of every row.
/// A pulp operation, like [`Sequential`].
struct ColumnStrip<'a, 'b> {
    image: &'a [u8],
    width: usize,
    x0: usize,
    rows: Vec<&'b mut [u32]>,
}

impl pulp::WithSimd for ColumnStrip<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            image,
            width,
            x0,
            mut rows,
        } = self;
        let mut run = vec![INF; rows.first().map_or(0, |r| r.len())];
        for (y, piece) in rows.iter_mut().enumerate() {
            down_step(&mut run, &image[y * width + x0..][..piece.len()]);
            piece.copy_from_slice(&run);
        }
        run.fill(INF);
        for piece in rows.iter_mut().rev() {
            up_step(&mut run, piece);
            piece.copy_from_slice(&run);
        }
    }
}

/// One parabola of a lower envelope: apex column `p`, `key = g(p)² + p²`, and its left boundary on the envelope
/// as the exact fraction `zn / zd` (`zd > 0`).
#[derive(Debug, Clone, Copy, Default)]
struct Parabola {
    p: i64,
    key: i64,
    zn: i64,
    zd: i64,
}

/// Left boundary of the envelope's first parabola: below every real boundary (their magnitude is under
/// `w² + h² < 2³²`), so that parabola is never popped, and small enough that `ZN_NEG_INF · 2w` cannot overflow.
const ZN_NEG_INF: i64 = -(1 << 40);

/// Columns filled per block by [`Envelope::run`]: one AVX2 vector of `u32`.
const LANES: usize = 8;

/// Scratch for the 1D lower envelope of parabolas. Boundaries are exact fractions compared by cross-multiplication
/// in `i64`: no division while building and no rounding, so the envelope is exact. Magnitudes stay below
/// `(w² + h²) · 2w < 2⁶³` for any image the constructor accepts.
struct Envelope {
    stack: Vec<Parabola>,
    /// Per column, 1 if its parabola may be on the envelope; padded with zeros to whole 64-column words.
    flags: Vec<u8>,
    /// The envelope's values, with [`LANES`] columns of slack for block-wise filling.
    row: Vec<u32>,
    /// `inv[d] = 1 / d` for the boundary denominators `d = 2(q − p) ≤ 2w`, so that turning a boundary into a
    /// column index is a multiplication and an exact one-step correction rather than a division.
    inv: Vec<f64>,
}

impl Envelope {
    fn new(n: usize) -> Self {
        Self {
            stack: vec![Parabola::default(); n],
            flags: vec![0; n.next_multiple_of(64)],
            row: vec![0; n + LANES],
            inv: (0..=2 * n).map(|d| 1.0 / d as f64).collect(),
        }
    }

    /// `out[q] = min_p (q − p)² + g[p]²` over the `p` with finite `g[p]` ([`NO_FEATURE`] if there are none).
    ///
    /// Parabolas that cannot win anywhere but at their own apex are left out of the envelope, and their apex value
    /// `g[q]²` is folded in by a last, vectorized pass. Parabola `q` loses to its left neighbour at every column
    /// left of `q` exactly when `g[q−1]² ≤ g[q]² + 1` (the difference `(x−q)² − (x−q+1)² + g[q]² − g[q−1]²` is
    /// smallest at `x = q − 1`, where it is `1 + g[q]² − g[q−1]²`), and likewise on the right. If both hold it is
    /// skipped: at any column `x > q` it is beaten by `q + 1`, which either is in the envelope, or has its apex at
    /// `x`, or was skipped in turn and is beaten by `q + 2`, and so on; left of `q` the same. Inside runs of feature
    /// pixels (`g = 0`) and on plateaus and ridges of `g`, that leaves most columns out.
    #[inline(always)]
    fn run(&mut self, g: &[u32], out: &mut [u32]) {
        let w = g.len();
        // Which parabolas are needed, one byte per column in a vectorizable pass, then packed eight at a time into
        // bit masks whose set bits the build loop visits: no branch per column. Parabola q is beaten on its left
        // when `g[q−1]² ≤ g[q]² + 1`, which for integers is `g[q−1] ≤ g[q] + [g[q] = 0]` (this form stays in u32:
        // `g[q] + 1` is only formed for `g[q] = 0`); a side without columns counts as beaten.
        let needed = |left: u32, gq: u32, right: u32| {
            let bar = gq + u32::from(gq == 0);
            u8::from(gq != INF && (left > bar || right > bar))
        };
        let flags = &mut self.flags[..w.next_multiple_of(64)];
        flags[w..].fill(0);
        if w == 1 {
            flags[0] = needed(0, g[0], 0);
        } else {
            flags[0] = needed(0, g[0], g[1]);
            flags[w - 1] = needed(g[w - 2], g[w - 1], 0);
            for (((f, &l), &c), &r) in flags[1..w - 1].iter_mut().zip(g).zip(&g[1..]).zip(&g[2..]) {
                *f = needed(l, c, r);
            }
        }
        let stack = &mut self.stack[..w];
        let mut k = 0usize;
        for (word, chunk) in flags.chunks_exact(64).enumerate() {
            let mut bits = 0u64;
            for (byte, eight) in chunk.chunks_exact(8).enumerate() {
                bits |= pack_flags(eight) << (8 * byte);
            }
            while bits != 0 {
                let q = word * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let gq = g[q];
                let q = q as i64;
                let key = i64::from(gq) * i64::from(gq) + q * q;
                let new = if k == 0 {
                    Parabola {
                        p: q,
                        key,
                        zn: ZN_NEG_INF,
                        zd: 1,
                    }
                } else {
                    // The parabolas of p < q intersect at (key(q) − key(p)) / (2(q − p)). Pop the top while that lies
                    // at or left of the top's own left boundary; the first parabola's is −∞, so `k` stays ≥ 1.
                    let (zn, zd) = loop {
                        let top = stack[k - 1];
                        let (num, den) = (key - top.key, 2 * (q - top.p));
                        if num * top.zd > top.zn * den {
                            break (num, den);
                        }
                        k -= 1;
                    };
                    Parabola { p: q, key, zn, zd }
                };
                stack[k] = new;
                k += 1;
            }
        }
        // Parabola j owns the columns strictly right of its boundary up to the next one's. Each such run is filled
        // in whole blocks of eight columns, a few vector instructions with no scalar tail; a block running past the
        // run is overwritten by the next run, and `row` has a block of slack at its end for the last one.
        let row = &mut self.row[..w + LANES];
        if k == 0 {
            row.fill(NO_FEATURE);
        }
        let mut lo = 0usize;
        for j in 0..k {
            let hi = match stack[..k].get(j + 1) {
                Some(next) => first_right_of(next.zn, next.zd, self.inv[next.zd as usize]).min(w),
                None => w,
            };
            let p = stack[j].p;
            // g(p)² = key − p²; fits u32 because g(p) < height, and (q − p)² + g(p)² < width² + height².
            let gp2 = (stack[j].key - p * p) as u32;
            let p = p as i32;
            let mut q0 = lo;
            while q0 < hi {
                for (o, q) in row[q0..q0 + LANES].iter_mut().zip(q0 as i32..) {
                    let dx = (q - p).unsigned_abs();
                    *o = dx * dx + gp2;
                }
                q0 += LANES;
            }
            lo = lo.max(hi);
        }
        // Out, with the skipped parabolas' apex values folded in (for the others this changes nothing).
        for ((o, &r), &gq) in out.iter_mut().zip(row.iter()).zip(g) {
            let apex = gq.wrapping_mul(gq);
            *o = if gq != INF && apex < r { apex } else { r };
        }
    }
}

/// Eight 0/1 bytes packed into the low eight bits, byte `i` to bit `i`: the multiplication shifts byte `i`'s bit
/// (at `8i`) to bit `56 + i`, and the other products land below bit 56 on distinct bits or above bit 63.
#[inline(always)]
fn pack_flags(eight: &[u8]) -> u64 {
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(eight);
    u64::from_le_bytes(bytes).wrapping_mul(0x0102_0408_1020_4080) >> 56
}

/// The smallest column index strictly greater than `zn / zd` (`zd > 0`), never below 0; `inv_zd` is `1 / zd`.
#[inline(always)]
fn first_right_of(zn: i64, zd: i64, inv_zd: f64) -> usize {
    // |zn| < w² + h² < 2³² and the product carries a relative error of at most about 2⁻⁵², so it is within 2⁻²⁰
    // of the true quotient, while a non-integer quotient lies at least 1/zd ≥ 1/(2w) > 2⁻¹⁷ from any integer: the
    // floor of the product is the true floor or, for an integer quotient approached from below, one less. One
    // step corrects that.
    let mut t = (zn as f64 * inv_zd).floor() as i64;
    if (t + 1) * zd <= zn {
        t += 1;
    }
    usize::try_from(t + 1).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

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
                let image: Vec<u8> = feats.iter().map(|&f| u8::from(!f)).collect();
                let expected = brute(&feats, w, h);
                // Both layouts, whatever size the public constructor would pick for this image.
                for layout in [Layout::Sequential, Layout::Parallel] {
                    let field = DistanceField::compute(&image, w, h, layout).unwrap();
                    assert_eq!(
                        field.squared(),
                        expected.as_slice(),
                        "{w}x{h} density {density} {layout:?}"
                    );
                    for (d, s) in field.distances().iter().zip(field.squared()) {
                        if *s == NO_FEATURE {
                            assert_eq!(*d, f32::INFINITY);
                        } else {
                            assert!((f64::from(*d) - f64::from(*s).sqrt()).abs() < 1e-4);
                        }
                    }
                }
                assert_eq!(
                    DistanceField::from_features(&feats, w, h)
                        .unwrap()
                        .squared(),
                    expected.as_slice()
                );
            }
        }
    }

    /// Filled discs (silhouette-like: long runs of features, distances far larger than in random images) and a
    /// single feature column, which makes every row's envelope one parabola per row of that column.
    #[test]
    fn equals_brute_force_on_shapes() {
        let (w, h) = (203, 151);
        let discs = [(40.0, 30.0, 25.0), (120.0, 90.0, 40.0), (190.0, 10.0, 8.0)];
        let blob: Vec<bool> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                discs
                    .iter()
                    .any(|&(cx, cy, r)| (x - cx).powi(2) + (y - cy).powi(2) <= r * r)
            })
            .collect();
        let column: Vec<bool> = (0..w * h).map(|i| i % w == 150 && i / w > 100).collect();
        for feats in [blob, column] {
            let image: Vec<u8> = feats.iter().map(|&f| u8::from(!f)).collect();
            let expected = brute(&feats, w, h);
            for layout in [Layout::Sequential, Layout::Parallel] {
                let field = DistanceField::compute(&image, w, h, layout).unwrap();
                assert_eq!(field.squared(), expected.as_slice(), "{layout:?}");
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

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 256,
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// Small images of every density, including plateaus and ridges of the column distances, where the envelope
        /// skips parabolas: both layouts equal brute force.
        #[test]
        fn small_images_equal_brute_force(
            (w, h, feats) in (1usize..24, 1usize..24).prop_flat_map(|(w, h)| {
                (Just(w), Just(h), proptest::collection::vec(proptest::bool::weighted(0.15), w * h))
            })
        ) {
            let image: Vec<u8> = feats.iter().map(|&f| u8::from(!f)).collect();
            let expected = brute(&feats, w, h);
            for layout in [Layout::Sequential, Layout::Parallel] {
                let field = DistanceField::compute(&image, w, h, layout).unwrap();
                prop_assert_eq!(field.squared(), expected.as_slice());
            }
        }
    }

    /// The reciprocal-table floor equals integer floor division, at exact multiples (where the product may land
    /// just below the integer) and next to them, for small and for the largest numerators an image can produce.
    #[test]
    fn first_right_of_equals_integer_floor() {
        let mut corrected = 0;
        for zd in 1..=4096i64 {
            let inv = 1.0 / zd as f64;
            for base in [0i64, 1 << 20, (1 << 32) - 4096 * 4097] {
                for m in -3..=3i64 {
                    for zn in [m * zd + base - 1, m * zd + base, m * zd + base + 1] {
                        let exact = usize::try_from(zn.div_euclid(zd) + 1).unwrap_or(0);
                        assert_eq!(first_right_of(zn, zd, inv), exact, "{zn} / {zd}");
                        if (zn as f64 * inv).floor() as i64 != zn.div_euclid(zd) {
                            corrected += 1;
                        }
                    }
                }
            }
        }
        // The correction step is exercised, not dead code.
        assert!(corrected > 0);
    }

    #[test]
    fn rejects_size_mismatch() {
        assert!(DistanceField::from_features(&[true; 5], 2, 3).is_err());
    }
}

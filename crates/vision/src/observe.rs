//! What one camera observes of one frame: the foreground against a background model, the image
//! edges near that foreground, and, at a working resolution, the masks, distance fields and edge
//! points that the pose cost terms read. It owns these per-camera images; it knows nothing of
//! bodies, particles or cost terms, and draws nothing (that is [`crate::raster`]).
//!
//! Coordinates follow [`crate::camera`]: integer pixel coordinates at pixel centres. A working
//! image of `w × h` resamples a `W × H` input the way [`Camera::scaled`](crate::Camera::scaled)
//! resamples the sensor: input column `x` falls into working column `⌊(x + ½)·w / W⌋` (likewise
//! rows), so [`Observation::edge_points`] are in the pixel frame of the camera scaled to `w × h`.
//!
//! Each function runs on the calling thread except [`Background::median`] (rayon over rows):
//! callers observe several cameras at once by running [`observe`] per camera in parallel.

use geometry::edt::DistanceField;
use imageproc::image::{GrayImage, Luma};
use imageproc::region_labelling::{Connectivity, connected_components};
use rayon::prelude::*;

use crate::{Mask, RgbImage, VisionError};

/// The Gaussian sigma (px) that `imageproc`'s Canny detector always smooths with first.
const CANNY_SIGMA: f32 = 1.4;

/// The empty scene one camera sees, at full resolution: what [`foreground`] compares frames with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Background {
    image: RgbImage,
}

impl Background {
    /// A background from a clean plate: a frame of the empty scene.
    pub fn clean_plate(image: RgbImage) -> Background {
        Background { image }
    }

    /// The per-pixel, per-channel median of frames of one size: a pixel that shows the empty scene
    /// in more than half of the frames gets exactly its empty-scene value, however the dancers
    /// cross it in the others. With an even number of frames it is the lower of the two middle
    /// values (always one of the observed values). An error when there are no frames or their
    /// sizes differ (naming the first one that differs from frame 0).
    pub fn median(frames: &[&RgbImage]) -> Result<Background, VisionError> {
        let Some(first) = frames.first() else {
            return Err(VisionError::BadParameter {
                what: "frames",
                expected: "at least one",
                value: 0.0,
            });
        };
        let (width, height) = (first.width(), first.height());
        for (i, frame) in frames.iter().enumerate().skip(1) {
            if (frame.width(), frame.height()) != (width, height) {
                return Err(VisionError::SizeMismatch {
                    what: format!("frame {i}"),
                    width: frame.width(),
                    height: frame.height(),
                    other: "frame 0",
                    other_width: width,
                    other_height: height,
                });
            }
        }
        let mut image = RgbImage::new(width, height);
        let row_bytes = 3 * width as usize;
        if row_bytes == 0 || height == 0 {
            return Ok(Background { image });
        }
        let middle = (frames.len() - 1) / 2;
        image
            .data_mut()
            .par_chunks_mut(row_bytes)
            .enumerate()
            .for_each(|(y, row)| {
                let start = y * row_bytes;
                let mut values = Vec::with_capacity(frames.len());
                for (i, out) in row.iter_mut().enumerate() {
                    values.clear();
                    values.extend(frames.iter().map(|f| f.data()[start + i]));
                    *out = *values.select_nth_unstable(middle).1;
                }
            });
        Ok(Background { image })
    }

    /// The background image.
    pub fn image(&self) -> &RgbImage {
        &self.image
    }
}

/// How [`foreground`] separates the dancers from the background.
///
/// A pixel differs from the background when the Euclidean distance of their RGB values (0–255 per
/// channel) exceeds `threshold`. It is still background when it looks like a shadow: darker by a
/// brightness ratio `α = f·b / b·b` in `shadow_ratio`, with a colour distortion `‖f − α·b‖` (what
/// is left once the brightness change is taken out, i.e. the change of chromaticity) of at most
/// `shadow_chroma·‖b‖`. The mask is then opened (removes specks), closed (fills cracks) and rid of
/// connected blobs smaller than `min_blob_px`.
#[derive(Debug, Clone, PartialEq)]
pub struct ForegroundOptions {
    /// RGB distance above which a pixel differs from the background (camera noise of σ per channel
    /// gives distances around `σ·√6` between a noisy frame and a noisy background).
    pub threshold: f32,
    /// Brightness ratios `[lo, hi]` of a shadow: a shadow keeps between `lo` and `hi` of the light.
    pub shadow_ratio: [f32; 2],
    /// Largest colour distortion of a shadow, as a fraction of the background's RGB norm.
    pub shadow_chroma: f32,
    /// Radius of the opening, px (0: none): erosion then dilation by a Euclidean disc.
    pub open_px: u8,
    /// Radius of the closing, px (0: none).
    pub close_px: u8,
    /// Foreground blobs (8-connected) of fewer pixels than this are dropped.
    pub min_blob_px: usize,
}

impl Default for ForegroundOptions {
    /// Values for 640×480 studio frames with sensor noise of a few grey levels: a distance of 30
    /// is five to seven noise σ; shadows that keep 40–95 % of the light with a 5 % colour change
    /// (on the synthetic takes, cast shadows change the colour by 0.6–3 % (10th–90th percentile)
    /// and skin over the wooden floor by 4–9 %: at 10 % the forearms and hands were taken for
    /// shadows and vanished from the silhouettes);
    /// a 1 px opening, a 2 px closing and blobs of at least 150 px (a hand at 4 m is about 120 px
    /// but is joined to its arm).
    fn default() -> Self {
        ForegroundOptions {
            threshold: 30.0,
            shadow_ratio: [0.4, 0.95],
            shadow_chroma: 0.05,
            open_px: 1,
            close_px: 2,
            min_blob_px: 150,
        }
    }
}

impl ForegroundOptions {
    fn check(&self) -> Result<(), VisionError> {
        let [lo, hi] = self.shadow_ratio;
        check(
            "foreground.threshold",
            "finite and ≥ 0",
            self.threshold,
            self.threshold.is_finite() && self.threshold >= 0.0,
        )?;
        check(
            "foreground.shadow_ratio[0]",
            "in [0, shadow_ratio[1]]",
            lo,
            lo >= 0.0 && lo <= hi,
        )?;
        check(
            "foreground.shadow_ratio[1]",
            "in [shadow_ratio[0], 1]",
            hi,
            hi >= lo && hi <= 1.0,
        )?;
        check(
            "foreground.shadow_chroma",
            "finite and ≥ 0",
            self.shadow_chroma,
            self.shadow_chroma.is_finite() && self.shadow_chroma >= 0.0,
        )
    }
}

/// How [`edges_near_silhouette`] finds edges: Canny's hysteresis thresholds on the Sobel gradient
/// magnitude of the smoothed grey image (`imageproc`'s scale: a step of `Δ` grey levels smoothed
/// at σ = 1.4 px peaks at about `2.3·Δ`; the largest possible value is about 1140), and the band
/// around the silhouette where edges are kept.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeOptions {
    /// Hysteresis low threshold: weaker pixels never become edges.
    pub low: f32,
    /// Hysteresis high threshold: stronger pixels always do, and weaker ones joined to them.
    pub high: f32,
    /// Total Gaussian smoothing before the gradient, px; at least 1.4, the smoothing `imageproc`'s
    /// Canny always applies (a larger sigma adds a blur of `√(σ² − 1.4²)` before it).
    pub sigma: f32,
    /// Edges are kept only within this distance (px) of a silhouette pixel: inside the silhouette
    /// (limbs in front of the body) and in a band around it, but not the background's clutter.
    pub band_px: f32,
}

impl Default for EdgeOptions {
    /// For 640×480 frames: seeds at steps of about 22 grey levels, continuation down to about 9,
    /// imageproc's smoothing, and an 8 px band (2 working pixels at 160×120).
    fn default() -> Self {
        EdgeOptions {
            low: 20.0,
            high: 50.0,
            sigma: CANNY_SIGMA,
            band_px: 8.0,
        }
    }
}

impl EdgeOptions {
    fn check(&self) -> Result<(), VisionError> {
        check(
            "edges.low",
            "finite, ≥ 0 and ≤ edges.high",
            self.low,
            self.low.is_finite() && self.low >= 0.0 && self.low <= self.high,
        )?;
        check(
            "edges.high",
            "finite and ≥ edges.low",
            self.high,
            self.high.is_finite() && self.high >= self.low,
        )?;
        check(
            "edges.sigma",
            "finite and at least 1.4 px (imageproc's Canny smooths at 1.4)",
            self.sigma,
            self.sigma.is_finite() && self.sigma >= CANNY_SIGMA,
        )?;
        check(
            "edges.band_px",
            "finite and ≥ 0",
            self.band_px,
            self.band_px.is_finite() && self.band_px >= 0.0,
        )
    }
}

/// Everything [`observe`] needs: how to find the foreground and the edges, at the input resolution,
/// and the working resolution the observation is returned at.
#[derive(Debug, Clone, PartialEq)]
pub struct ObserveOptions {
    /// Background subtraction.
    pub foreground: ForegroundOptions,
    /// Edge detection.
    pub edges: EdgeOptions,
    /// Whether to look for edges at all: a caller whose cost has no edge term saves the Canny pass
    /// (a third of the time of an observation); the observation then has no edges.
    pub find_edges: bool,
    /// Working width, pixels: at most the input width (best a divisor of it).
    pub width: u32,
    /// Working height, pixels: at most the input height (best a divisor of it).
    pub height: u32,
}

impl Default for ObserveOptions {
    /// The default foreground and edge options and a 160×120 working size (a quarter of 640×480).
    fn default() -> Self {
        ObserveOptions {
            foreground: ForegroundOptions::default(),
            edges: EdgeOptions::default(),
            find_edges: true,
            width: 160,
            height: 120,
        }
    }
}

fn check(
    what: &'static str,
    expected: &'static str,
    value: f32,
    ok: bool,
) -> Result<(), VisionError> {
    if ok {
        Ok(())
    } else {
        Err(VisionError::BadParameter {
            what,
            expected,
            value: f64::from(value),
        })
    }
}

fn same_size(
    what: &str,
    width: u32,
    height: u32,
    other: &'static str,
    other_width: u32,
    other_height: u32,
) -> Result<(), VisionError> {
    if (width, height) == (other_width, other_height) {
        return Ok(());
    }
    Err(VisionError::SizeMismatch {
        what: what.to_owned(),
        width,
        height,
        other,
        other_width,
        other_height,
    })
}

/// The foreground mask of `frame` against `background` (1 = foreground), at the frame's size; see
/// [`ForegroundOptions`] for the test. An error when the sizes differ or an option is out of range.
pub fn foreground(
    frame: &RgbImage,
    background: &Background,
    opts: &ForegroundOptions,
) -> Result<Mask, VisionError> {
    let bg = background.image();
    same_size(
        "frame",
        frame.width(),
        frame.height(),
        "background",
        bg.width(),
        bg.height(),
    )?;
    opts.check()?;
    let (width, height) = (frame.width(), frame.height());
    let threshold_sq = opts.threshold * opts.threshold;
    let [lo, hi] = opts.shadow_ratio;
    let chroma_sq = opts.shadow_chroma * opts.shadow_chroma;
    let mut mask = Mask::new(width, height);
    let pixels = frame.data().chunks_exact(3).zip(bg.data().chunks_exact(3));
    for (out, (f, b)) in mask.data_mut().iter_mut().zip(pixels) {
        let f = [f[0], f[1], f[2]].map(f32::from);
        let b = [b[0], b[1], b[2]].map(f32::from);
        let d = [f[0] - b[0], f[1] - b[1], f[2] - b[2]];
        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= threshold_sq {
            continue;
        }
        let bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2];
        let fb = f[0] * b[0] + f[1] * b[1] + f[2] * b[2];
        // The ratio test on α·bb, without dividing; a black background casts no shadow.
        if bb > 0.0 && fb >= lo * bb && fb <= hi * bb {
            let alpha = fb / bb;
            let e = [
                f[0] - alpha * b[0],
                f[1] - alpha * b[1],
                f[2] - alpha * b[2],
            ];
            if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] <= chroma_sq * bb {
                continue;
            }
        }
        *out = 1;
    }
    if width == 0 || height == 0 {
        return Ok(mask);
    }
    if opts.open_px > 0 {
        erode(&mut mask, opts.open_px)?;
        dilate(&mut mask, opts.open_px)?;
    }
    if opts.close_px > 0 {
        dilate(&mut mask, opts.close_px)?;
        erode(&mut mask, opts.close_px)?;
    }
    if opts.min_blob_px > 1 {
        drop_small_blobs(&mut mask, opts.min_blob_px);
    }
    Ok(mask)
}

// Erosion and dilation by a Euclidean disc, through `geometry`'s exact distance transform rather
// than `imageproc::morphology` with `Norm::L2`: the same pixels (imageproc keeps a pixel when the
// ceiling of its distance is within the radius, i.e. when the distance is), but imageproc computes
// that distance in f64 over the whole image, 3.2 ms per erosion or dilation at 640×480 on the
// project's machine against 0.7 ms here, which took `foreground` from 17 ms to 6 ms. The test
// `morphology_matches_imageproc` holds the two to the same pixels.

/// Clears the set pixels of `mask` within `radius` px of an unset one.
fn erode(mask: &mut Mask, radius: u8) -> Result<(), VisionError> {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    // The features are the unset pixels: zeros of the mask itself.
    let to_unset = DistanceField::from_zero_pixels(mask.data(), w, h)?;
    let r_sq = u32::from(radius).pow(2);
    for (m, &d_sq) in mask.data_mut().iter_mut().zip(to_unset.squared()) {
        *m &= u8::from(d_sq > r_sq);
    }
    Ok(())
}

/// Sets the pixels of `mask` within `radius` px of a set one.
fn dilate(mask: &mut Mask, radius: u8) -> Result<(), VisionError> {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let unset: Vec<u8> = mask.data().iter().map(|&v| u8::from(v == 0)).collect();
    let to_set = DistanceField::from_zero_pixels(&unset, w, h)?;
    let r_sq = u32::from(radius).pow(2);
    for (m, &d_sq) in mask.data_mut().iter_mut().zip(to_set.squared()) {
        *m = u8::from(d_sq <= r_sq);
    }
    Ok(())
}

/// Clears from `mask` its 8-connected blobs of fewer than `min_px` pixels.
fn drop_small_blobs(mask: &mut Mask, min_px: usize) {
    let mut image = GrayImage::new(mask.width(), mask.height());
    image.copy_from_slice(mask.data());
    let labels = connected_components(&image, Connectivity::Eight, Luma([0u8]));
    let mut sizes: Vec<usize> = Vec::new();
    for &label in labels.as_raw() {
        let label = label as usize;
        if label >= sizes.len() {
            sizes.resize(label + 1, 0);
        }
        sizes[label] += 1;
    }
    for (m, &label) in mask.data_mut().iter_mut().zip(labels.as_raw()) {
        if label != 0 && sizes[label as usize] < min_px {
            *m = 0;
        }
    }
}

/// Canny edges of `frame` within `opts.band_px` of a pixel of `silhouette` (same size as the frame,
/// 1 = foreground); 1 = edge. Only the silhouette's bounding box, grown by the band and the
/// smoothing's reach, is searched, so the cost follows the dancer's size rather than the frame's.
/// (A weak edge in the band that joins a strong one only outside that box is not found.)
pub fn edges_near_silhouette(
    frame: &RgbImage,
    silhouette: &Mask,
    opts: &EdgeOptions,
) -> Result<Mask, VisionError> {
    same_size(
        "silhouette",
        silhouette.width(),
        silhouette.height(),
        "frame",
        frame.width(),
        frame.height(),
    )?;
    opts.check()?;
    let (width, height) = (frame.width(), frame.height());
    let mut out = Mask::new(width, height);
    let Some([x0, y0, x1, y1]) = bounding_box(silhouette) else {
        return Ok(out);
    };
    // The band, three sigmas of smoothing and the Sobel and suppression neighbourhoods.
    let margin = (opts.band_px.ceil() as u32)
        .saturating_add((3.0 * opts.sigma).ceil() as u32)
        .saturating_add(2);
    let (cx0, cy0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
    let (cx1, cy1) = (
        x1.saturating_add(margin).min(width - 1),
        y1.saturating_add(margin).min(height - 1),
    );
    let (cw, ch) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
    let mut grey = GrayImage::new(cw, ch);
    for (y, row) in grey.as_mut().chunks_exact_mut(cw as usize).enumerate() {
        for (x, g) in row.iter_mut().enumerate() {
            *g = luma(frame.get(cx0 + x as u32, cy0 + y as u32));
        }
    }
    if opts.sigma > CANNY_SIGMA + 1e-3 {
        let extra = (opts.sigma * opts.sigma - CANNY_SIGMA * CANNY_SIGMA).sqrt();
        grey = imageproc::filter::gaussian_blur_f32(&grey, extra);
    }
    let edges = if cw >= 3 && ch >= 3 {
        imageproc::edges::canny(&grey, opts.low, opts.high)
    } else {
        // Canny has no interior to work on; nothing is an edge.
        return Ok(out);
    };
    // Distance to the silhouette within the box: every silhouette pixel lies inside it, so the
    // nearest one to any pixel of the box does too.
    let not_silhouette: Vec<u8> = (cy0..=cy1)
        .flat_map(|y| (cx0..=cx1).map(move |x| (x, y)))
        .map(|(x, y)| u8::from(silhouette.get(x, y) == 0))
        .collect();
    let near = DistanceField::from_zero_pixels(&not_silhouette, cw as usize, ch as usize)?;
    let band_sq = opts.band_px * opts.band_px;
    for (i, (&e, &d_sq)) in edges.as_raw().iter().zip(near.squared()).enumerate() {
        if e != 0 && (d_sq as f32) <= band_sq {
            let (x, y) = (i as u32 % cw, i as u32 / cw);
            out.set(cx0 + x, cy0 + y, true);
        }
    }
    Ok(out)
}

/// Rec. 601 luma of an sRGB pixel, rounded, in integers.
#[inline]
fn luma([r, g, b]: [u8; 3]) -> u8 {
    ((77 * u32::from(r) + 150 * u32::from(g) + 29 * u32::from(b) + 128) >> 8) as u8
}

/// `[x0, y0, x1, y1]` (inclusive) of the set pixels, or `None` when there are none.
fn bounding_box(mask: &Mask) -> Option<[u32; 4]> {
    let w = mask.width() as usize;
    if w == 0 {
        return None;
    }
    let mut bbox: Option<[u32; 4]> = None;
    for (y, row) in mask.data().chunks_exact(w).enumerate() {
        let Some(first) = row.iter().position(|&v| v != 0) else {
            continue;
        };
        let last = row.iter().rposition(|&v| v != 0).unwrap_or(first);
        let (y, first, last) = (y as u32, first as u32, last as u32);
        bbox = Some(match bbox {
            None => [first, y, last, y],
            Some([x0, y0, x1, _]) => [x0.min(first), y0, x1.max(last), y],
        });
    }
    bbox
}

/// Everything the cost terms read for one camera and one frame, at the working resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// 1 = foreground: a working pixel is foreground when at least half its input pixels are.
    pub silhouette: Mask,
    /// 1 = edge: a working pixel is an edge when any of its input pixels is.
    pub edges: Mask,
    /// Distance (working px) to the nearest silhouette pixel; 0 on the silhouette, `+∞` everywhere
    /// when the silhouette is empty.
    pub silhouette_dt: DistanceField,
    /// Distance (working px) to the nearest pixel off the silhouette; 0 off it, `+∞` everywhere
    /// when the whole image is silhouette. With `silhouette_dt` a cost can penalise model pixels
    /// far outside the observation and observed pixels deep inside it alike.
    pub outside_dt: DistanceField,
    /// Distance (working px) to the nearest edge pixel; `+∞` everywhere when there is no edge.
    pub edge_dt: DistanceField,
    /// Centres `(x, y)` of the edge pixels, working px, in row-major order.
    pub edge_points: Vec<[f32; 2]>,
    /// Number of silhouette pixels.
    pub silhouette_area: usize,
}

impl Observation {
    /// The observation of given working-resolution masks (1 = set): their distance fields, edge
    /// points and area. [`observe`] ends here; a synthetic observation (rendered silhouettes and
    /// contours) starts here. An error when the two masks differ in size.
    pub fn from_masks(silhouette: Mask, edges: Mask) -> Result<Observation, VisionError> {
        same_size(
            "edges",
            edges.width(),
            edges.height(),
            "silhouette",
            silhouette.width(),
            silhouette.height(),
        )?;
        let (w, h) = (silhouette.width() as usize, silhouette.height() as usize);
        let inverted = |m: &Mask| {
            m.data()
                .iter()
                .map(|&v| u8::from(v == 0))
                .collect::<Vec<_>>()
        };
        let silhouette_dt = DistanceField::from_zero_pixels(&inverted(&silhouette), w, h)?;
        let outside_dt = DistanceField::from_zero_pixels(silhouette.data(), w, h)?;
        let edge_dt = DistanceField::from_zero_pixels(&inverted(&edges), w, h)?;
        let edge_points = edges
            .data()
            .iter()
            .enumerate()
            .filter(|&(_, &v)| v != 0)
            .map(|(i, _)| [(i % w) as f32, (i / w) as f32])
            .collect();
        let silhouette_area = silhouette.count();
        Ok(Observation {
            silhouette,
            edges,
            silhouette_dt,
            outside_dt,
            edge_dt,
            edge_points,
            silhouette_area,
        })
    }
}

/// For each of `input` pixels along one axis, the working pixel (of `working`) whose area holds
/// its centre: `⌊(x + ½)·working / input⌋`, the resampling of
/// [`Camera::scaled`](crate::Camera::scaled).
fn bins(input: u32, working: u32) -> Vec<usize> {
    (0..u64::from(input))
        .map(|x| ((2 * x + 1) * u64::from(working) / (2 * u64::from(input))) as usize)
        .collect()
}

/// How many input pixels of `mask` are set in each working pixel, and how many input pixels each
/// working pixel holds.
fn bin_counts(mask: &Mask, width: u32, height: u32) -> (Vec<u32>, Vec<u32>) {
    let (xs, ys) = (bins(mask.width(), width), bins(mask.height(), height));
    let w = width as usize;
    let mut set = vec![0u32; w * height as usize];
    let mut total = vec![0u32; w * height as usize];
    let mut col_sizes = vec![0u32; w];
    for &bx in &xs {
        col_sizes[bx] += 1;
    }
    let mut row_sizes = vec![0u32; height as usize];
    for &by in &ys {
        row_sizes[by] += 1;
    }
    for (by, &rows) in row_sizes.iter().enumerate() {
        for (bx, &cols) in col_sizes.iter().enumerate() {
            total[by * w + bx] = rows * cols;
        }
    }
    let in_w = mask.width() as usize;
    if in_w > 0 {
        for (row, &by) in mask.data().chunks_exact(in_w).zip(&ys) {
            let out = &mut set[by * w..(by + 1) * w];
            for (&v, &bx) in row.iter().zip(&xs) {
                out[bx] += u32::from(v);
            }
        }
    }
    (set, total)
}

/// `mask` at `width × height`: a working pixel is set when at least half its input pixels are.
fn downsample_majority(mask: &Mask, width: u32, height: u32) -> Mask {
    let (set, total) = bin_counts(mask, width, height);
    let mut out = Mask::new(width, height);
    for ((o, &s), &t) in out.data_mut().iter_mut().zip(&set).zip(&total) {
        *o = u8::from(t > 0 && 2 * s >= t);
    }
    out
}

/// `mask` at `width × height`: a working pixel is set when any of its input pixels is.
fn downsample_any(mask: &Mask, width: u32, height: u32) -> Mask {
    let (set, _) = bin_counts(mask, width, height);
    let mut out = Mask::new(width, height);
    for (o, &s) in out.data_mut().iter_mut().zip(&set) {
        *o = u8::from(s > 0);
    }
    out
}

/// The observation of one frame: [`foreground`] and (unless `opts.find_edges` is off)
/// [`edges_near_silhouette`] at the input resolution, both brought to `opts.width × opts.height`,
/// with their distance fields. An error when the frame and background sizes differ, the working
/// size is zero or larger than the frame, or an option is out of range.
pub fn observe(
    frame: &RgbImage,
    background: &Background,
    opts: &ObserveOptions,
) -> Result<Observation, VisionError> {
    let (width, height) = (opts.width, opts.height);
    if width == 0 || height == 0 || width > frame.width() || height > frame.height() {
        return Err(VisionError::WorkingSize {
            width,
            height,
            input_width: frame.width(),
            input_height: frame.height(),
        });
    }
    let silhouette = foreground(frame, background, &opts.foreground)?;
    let edges = if opts.find_edges {
        downsample_any(
            &edges_near_silhouette(frame, &silhouette, &opts.edges)?,
            width,
            height,
        )
    } else {
        Mask::new(width, height)
    };
    Observation::from_masks(downsample_majority(&silhouette, width, height), edges)
}

#[cfg(test)]
#[path = "observe_tests.rs"]
mod tests;

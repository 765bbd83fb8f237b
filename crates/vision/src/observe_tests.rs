//! The observations against rendered scenes whose truth is known: a shaded body composited over a
//! textured, noisy studio with a cast shadow, rendered by this crate's own rasteriser.

use geometry::mesh::TriMesh;
use nalgebra::{Point3, Vector3};

use super::*;
use crate::{Camera, contour, shade};

/// splitmix64, so that every run draws the same noise.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A standard normal deviate (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u = self.next().max(1e-300);
        let v = self.next();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

const W: u32 = 640;
const H: u32 = 480;
/// Sensor noise, grey levels per channel.
const NOISE: f64 = 3.0;
/// Image rows from here down are floor.
const HORIZON: u32 = 330;

fn camera() -> Camera {
    let fx = 0.5 * f64::from(W) / 30f64.to_radians().tan();
    Camera::look_at(
        "cam_01",
        W,
        H,
        fx,
        Point3::new(0.0, -3.2, 1.3),
        Point3::new(0.0, 0.0, 1.0),
        Vector3::z(),
    )
    .unwrap()
}

/// Vertices (world metres), faces and per-vertex linear RGB.
type ColouredMesh = (Vec<Point3<f64>>, Vec<[usize; 3]>, Vec<[f32; 3]>);

/// A standing "body": a navy ellipsoid torso-and-legs and a skin-coloured head, one mesh of two
/// closed parts, with per-vertex colours.
fn body() -> ColouredMesh {
    let s4 = TriMesh::icosphere(4);
    let mut v: Vec<Point3<f64>> = s4
        .vertices()
        .iter()
        .map(|p| Point3::new(0.24 * p.x, 0.16 * p.y, 0.92 + 0.8 * p.z))
        .collect();
    let mut f: Vec<[usize; 3]> = s4.faces().to_vec();
    let mut rgb = vec![[0.2f32, 0.15, 0.45]; v.len()];
    let offset = v.len();
    v.extend(
        s4.vertices()
            .iter()
            .map(|p| Point3::new(0.1 * p.x, 0.11 * p.y, 1.84 + 0.12 * p.z)),
    );
    f.extend(s4.faces().iter().map(|t| t.map(|i| i + offset)));
    rgb.resize(v.len(), [0.85, 0.62, 0.48]);
    (v, f, rgb)
}

/// The studio without noise: a blue-grey wall with soft blotches and a poster, and a plank floor.
fn studio(x: u32, y: u32) -> [f64; 3] {
    let (xf, yf) = (f64::from(x), f64::from(y));
    if (470..570).contains(&x) && (90..170).contains(&y) {
        [205.0, 190.0, 160.0 - 0.3 * (yf - 90.0)]
    } else if y < HORIZON {
        let blotch =
            14.0 * (xf / 37.0).sin() * (yf / 23.0).cos() + 6.0 * (xf / 9.0 + yf / 13.0).sin();
        [100.0 + blotch, 120.0 + blotch, 150.0 + 0.8 * blotch]
    } else {
        let plank = if (x / 48).is_multiple_of(2) {
            0.0
        } else {
            14.0
        };
        let grain = 7.0 * (yf * 0.9 + xf * 0.05).sin();
        [
            110.0 + plank + grain,
            85.0 + plank + grain,
            60.0 + 0.5 * plank + grain,
        ]
    }
}

fn to_byte(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// The studio with fresh noise, each pixel scaled by `light(x, y)`.
fn noisy_studio(rng: &mut Rng, light: impl Fn(u32, u32) -> f64) -> RgbImage {
    let mut img = RgbImage::new(W, H);
    let data = img.data_mut();
    for y in 0..H {
        for x in 0..W {
            let c = studio(x, y);
            let l = light(x, y);
            let i = 3 * (y * W + x) as usize;
            for ch in 0..3 {
                data[i + ch] = to_byte(l * c[ch] + NOISE * rng.normal());
            }
        }
    }
    img
}

/// The shadow on the floor: an ellipse from under the body's feet to its right, in pixels.
fn in_shadow(x: u32, y: u32) -> bool {
    let (dx, dy) = ((f64::from(x) - 380.0) / 95.0, (f64::from(y) - 392.0) / 16.0);
    dx * dx + dy * dy <= 1.0
}

struct Scene {
    cam: Camera,
    background: Background,
    frame: RgbImage,
    truth: Mask,
    truth_contour: Mask,
}

/// The scene: the background as the median of five noisy empty plates; the frame as the studio
/// with the shadow (the floor at 0.6 of its light under the ellipse), fresh noise, a 5×5 px green
/// speck on the wall (smaller than the smallest kept blob) and the shaded body composited over it.
fn scene() -> Scene {
    let cam = camera();
    let mut rng = Rng(2026);
    let plates: Vec<RgbImage> = (0..5).map(|_| noisy_studio(&mut rng, |_, _| 1.0)).collect();
    let background = Background::median(&plates.iter().collect::<Vec<_>>()).unwrap();
    let mut frame = noisy_studio(&mut rng, |x, y| if in_shadow(x, y) { 0.6 } else { 1.0 });
    let (v, f, rgb) = body();
    let render = shade(&cam, &v, &f, &rgb, Vector3::new(-0.8, -0.6, 0.5), 0.5).unwrap();
    let data = frame.data_mut();
    for y in 60..65 {
        for x in 80..85 {
            let i = 3 * (y * W + x) as usize;
            data[i..i + 3].copy_from_slice(&[40, 190, 60]);
        }
    }
    for (i, &m) in render.mask.data().iter().enumerate() {
        if m != 0 {
            for ch in 0..3 {
                let c = f64::from(render.colour.data()[3 * i + ch]);
                data[3 * i + ch] = to_byte(c + NOISE * rng.normal());
            }
        }
    }
    let truth_contour = contour(&cam, &v, &f).unwrap();
    Scene {
        cam,
        background,
        frame,
        truth: render.mask,
        truth_contour,
    }
}

fn iou(a: &Mask, b: &Mask) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&p, &q) in a.data().iter().zip(b.data()) {
        inter += usize::from(p != 0 && q != 0);
        union += usize::from(p != 0 || q != 0);
    }
    inter as f64 / union as f64
}

/// Frames of a textured background crossed by a square that moves 7 px per frame.
fn moving_square_frames(n: usize) -> (RgbImage, Vec<RgbImage>) {
    let (w, h) = (64u32, 48u32);
    let mut plate = RgbImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let i = 3 * (y * w + x) as usize;
            plate.data_mut()[i..i + 3].copy_from_slice(&[
                (x * 4) as u8,
                (y * 5) as u8,
                ((x * y) % 251) as u8,
            ]);
        }
    }
    let frames = (0..n)
        .map(|k| {
            let mut f = plate.clone();
            let (sx, sy) = (7 * k as u32 % w, (3 * k as u32 + 10) % (h - 10));
            for y in sy..(sy + 10).min(h) {
                for x in sx..(sx + 10).min(w) {
                    let i = 3 * (y * w + x) as usize;
                    f.data_mut()[i..i + 3].copy_from_slice(&[255, 0, 255]);
                }
            }
            f
        })
        .collect();
    (plate, frames)
}

#[test]
fn median_of_frames_recovers_the_background_exactly() {
    for n in [9, 8, 5] {
        let (plate, frames) = moving_square_frames(n);
        // The square moves 7 px per frame and is 10 px wide: it covers a pixel in at most two
        // consecutive frames, which is fewer than half for n ≥ 5.
        let refs: Vec<&RgbImage> = frames.iter().collect();
        let covered_max = (0..plate.data().len() / 3)
            .map(|p| {
                refs.iter()
                    .filter(|f| f.data()[3 * p..3 * p + 3] != plate.data()[3 * p..3 * p + 3])
                    .count()
            })
            .max()
            .unwrap();
        assert!(
            2 * covered_max < n,
            "the square covers a pixel in {covered_max} of {n} frames"
        );
        let bg = Background::median(&refs).unwrap();
        assert_eq!(bg.image(), &plate, "{n} frames");
        // A single frame is its own median; a clean plate is kept as it is.
        assert_eq!(Background::median(&refs[..1]).unwrap().image(), &frames[0]);
        assert_eq!(Background::clean_plate(plate.clone()).image(), &plate);
    }
}

#[test]
fn median_refuses_no_frames_and_mixed_sizes() {
    assert!(matches!(
        Background::median(&[]),
        Err(VisionError::BadParameter { what: "frames", .. })
    ));
    let (a, b) = (RgbImage::new(64, 48), RgbImage::new(64, 40));
    let e = Background::median(&[&a, &a, &b]).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("frame 2") && text.contains("64×40") && text.contains("64×48"),
        "{text}"
    );
}

#[test]
fn foreground_of_a_rendered_scene_matches_the_truth_and_ignores_the_shadow() {
    let s = scene();
    let fg = foreground(&s.frame, &s.background, &ForegroundOptions::default()).unwrap();
    let score = iou(&fg, &s.truth);
    println!(
        "foreground IoU {score:.4} over {} true pixels",
        s.truth.count()
    );
    assert!(score >= 0.97, "IoU {score:.4}");
    // The shadow, away from the feet that touch it: not one pixel of foreground. Pixels within
    // 3 px of the body are left out, since closing may join a pixel or two of them to it.
    let near_body = DistanceField::from_zero_pixels(
        &s.truth
            .data()
            .iter()
            .map(|&v| u8::from(v == 0))
            .collect::<Vec<_>>(),
        W as usize,
        H as usize,
    )
    .unwrap();
    let mut shadow_px = 0;
    let mut shadow_fg = 0;
    for y in 0..H {
        for x in 0..W {
            if in_shadow(x, y) && near_body.squared()[(y * W + x) as usize] > 9 {
                shadow_px += 1;
                shadow_fg += usize::from(fg.get(x, y) != 0);
            }
        }
    }
    assert!(
        shadow_px > 3000,
        "the shadow must be a real test: {shadow_px} px"
    );
    assert_eq!(
        shadow_fg, 0,
        "{shadow_fg} of {shadow_px} shadow pixels called foreground"
    );
    // The same shadow with shadow suppression off is foreground: the test above can fail.
    let no_shadows = ForegroundOptions {
        shadow_ratio: [0.0, 0.0],
        ..ForegroundOptions::default()
    };
    let raw = foreground(&s.frame, &s.background, &no_shadows).unwrap();
    let raw_shadow = (0..H)
        .flat_map(|y| (0..W).map(move |x| (x, y)))
        .filter(|&(x, y)| in_shadow(x, y) && raw.get(x, y) != 0)
        .count();
    assert!(raw_shadow > 3000, "{raw_shadow}");
    // The green speck is a 25 px blob: dropped by the blob size, kept without it.
    assert_eq!(fg.get(82, 62), 0);
    let keep_specks = ForegroundOptions {
        min_blob_px: 0,
        ..ForegroundOptions::default()
    };
    let specks = foreground(&s.frame, &s.background, &keep_specks).unwrap();
    assert_eq!(specks.get(82, 62), 1);
}

/// A forearm in shade over the wooden floor (the colour measured on the synthetic takes): darker
/// than the floor by about a quarter with an 8–9 % colour change, which a cast shadow (under 3 %)
/// never has. It must stay foreground; with the old 10 % tolerance it was taken for a shadow.
#[test]
fn skin_in_shade_over_the_floor_is_foreground_not_shadow() {
    let mut rng = Rng(7);
    let plates: Vec<RgbImage> = (0..5).map(|_| noisy_studio(&mut rng, |_, _| 1.0)).collect();
    let background = Background::median(&plates.iter().collect::<Vec<_>>()).unwrap();
    let mut frame = noisy_studio(&mut rng, |_, _| 1.0);
    // A 10 × 60 px strip on one plank, clear of everything else.
    let strip = |x: u32, y: u32| (150..160).contains(&x) && (360..420).contains(&y);
    let skin = [92.0, 58.0, 36.0];
    let data = frame.data_mut();
    for y in 360..420 {
        for x in 150..160 {
            let i = 3 * (y * W + x) as usize;
            for ch in 0..3 {
                data[i + ch] = to_byte(skin[ch] + NOISE * rng.normal());
            }
        }
    }
    let share = |opts: &ForegroundOptions| {
        let fg = foreground(&frame, &background, opts).unwrap();
        let set = (0..H)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&(x, y)| strip(x, y) && fg.get(x, y) != 0)
            .count();
        set as f64 / 600.0
    };
    let kept = share(&ForegroundOptions::default());
    assert!(kept >= 0.95, "{:.0} % of the strip kept", 100.0 * kept);
    let loose = share(&ForegroundOptions {
        shadow_chroma: 0.1,
        ..ForegroundOptions::default()
    });
    assert!(loose <= 0.1, "{:.0} % kept at 10 %", 100.0 * loose);
}

#[test]
fn foreground_refuses_mismatched_sizes_naming_both() {
    let frame = RgbImage::new(640, 480);
    let bg = Background::clean_plate(RgbImage::new(320, 240));
    let e = foreground(&frame, &bg, &ForegroundOptions::default()).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("640×480") && text.contains("320×240"),
        "{text}"
    );
    let e = observe(&frame, &bg, &ObserveOptions::default()).unwrap_err();
    assert!(matches!(e, VisionError::SizeMismatch { .. }), "{e}");
    let e =
        edges_near_silhouette(&frame, &Mask::new(320, 240), &EdgeOptions::default()).unwrap_err();
    assert!(e.to_string().contains("320×240"), "{e}");
    let bad = ForegroundOptions {
        shadow_ratio: [0.9, 0.5],
        ..ForegroundOptions::default()
    };
    let same = Background::clean_plate(RgbImage::new(640, 480));
    assert!(matches!(
        foreground(&frame, &same, &bad),
        Err(VisionError::BadParameter { .. })
    ));
}

#[test]
fn edges_lie_in_the_band_and_find_the_true_contour() {
    let s = scene();
    let opts = EdgeOptions::default();
    let fg = foreground(&s.frame, &s.background, &ForegroundOptions::default()).unwrap();
    let edges = edges_near_silhouette(&s.frame, &fg, &opts).unwrap();
    let to_fg = DistanceField::from_zero_pixels(
        &fg.data()
            .iter()
            .map(|&v| u8::from(v == 0))
            .collect::<Vec<_>>(),
        W as usize,
        H as usize,
    )
    .unwrap();
    let band_sq = opts.band_px * opts.band_px;
    let mut count = 0;
    for (i, &e) in edges.data().iter().enumerate() {
        if e != 0 {
            count += 1;
            assert!(
                to_fg.squared()[i] as f32 <= band_sq,
                "edge pixel ({}, {}) is {} px from the silhouette",
                i as u32 % W,
                i as u32 / W,
                to_fg.distances()[i]
            );
        }
    }
    // The band matters: the poster, the wall's blotches and the floor's planks have edges
    // beyond it.
    let everywhere = edges_near_silhouette(&s.frame, &all_set(W, H), &opts).unwrap();
    assert!(
        everywhere.count() > count + 1000,
        "{} vs {count}",
        everywhere.count()
    );
    assert!(edges.get(520, 90) == 0 && everywhere.get(520, 90) + everywhere.get(520, 89) > 0);
    // Recall of the true occluding contour: within 2 px of a detected edge.
    let to_edge = DistanceField::from_zero_pixels(
        &edges
            .data()
            .iter()
            .map(|&v| u8::from(v == 0))
            .collect::<Vec<_>>(),
        W as usize,
        H as usize,
    )
    .unwrap();
    let (mut total, mut found) = (0usize, 0usize);
    for (i, &c) in s.truth_contour.data().iter().enumerate() {
        if c != 0 {
            total += 1;
            found += usize::from(to_edge.squared()[i] <= 4);
        }
    }
    let recall = found as f64 / total as f64;
    println!("{count} edge pixels; {found} of {total} contour pixels within 2 px ({recall:.4})");
    assert!(total > 1000, "{total} contour pixels");
    assert!(
        recall >= 0.9,
        "{found} of {total} contour pixels near an edge ({recall:.3})"
    );
    // Nothing to search without a silhouette.
    assert_eq!(
        edges_near_silhouette(&s.frame, &Mask::new(W, H), &opts)
            .unwrap()
            .count(),
        0
    );
    // A wider smoothing still finds the contour (fewer, smoother edges).
    let smooth = EdgeOptions {
        sigma: 2.0,
        ..opts.clone()
    };
    let smoother = edges_near_silhouette(&s.frame, &fg, &smooth).unwrap();
    assert!(smoother.count() > 0 && smoother.count() < count + count / 2);
    let sharp = EdgeOptions { sigma: 1.0, ..opts };
    assert!(edges_near_silhouette(&s.frame, &fg, &sharp).is_err());
}

/// A mask with every pixel set.
fn all_set(width: u32, height: u32) -> Mask {
    let mut m = Mask::new(width, height);
    m.data_mut().fill(1);
    m
}

/// The working-resolution masks computed the plain way: 4×4 blocks, majority and any.
fn blocks(mask: &Mask, factor: u32, majority: bool) -> Mask {
    let (w, h) = (mask.width() / factor, mask.height() / factor);
    let mut out = Mask::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut n = 0;
            for dy in 0..factor {
                for dx in 0..factor {
                    n += u32::from(mask.get(factor * x + dx, factor * y + dy));
                }
            }
            let set = if majority {
                2 * n >= factor * factor
            } else {
                n > 0
            };
            out.set(x, y, set);
        }
    }
    out
}

#[test]
fn observation_at_working_resolution_is_consistent() {
    let s = scene();
    let opts = ObserveOptions::default();
    let obs = observe(&s.frame, &s.background, &opts).unwrap();
    let full_fg = foreground(&s.frame, &s.background, &opts.foreground).unwrap();
    let full_edges = edges_near_silhouette(&s.frame, &full_fg, &opts.edges).unwrap();
    let (w, h) = (160usize, 120usize);
    assert_eq!(
        (obs.silhouette.width(), obs.silhouette.height()),
        (160, 120)
    );
    assert_eq!((obs.edges.width(), obs.edges.height()), (160, 120));
    for dt in [&obs.silhouette_dt, &obs.outside_dt, &obs.edge_dt] {
        assert_eq!((dt.width(), dt.height()), (w, h));
    }
    assert_eq!(obs.silhouette, blocks(&full_fg, 4, true));
    assert_eq!(obs.edges, blocks(&full_edges, 4, false));
    assert_eq!(obs.silhouette_area, obs.silhouette.count());
    assert!(obs.silhouette_area > 1000, "{}", obs.silhouette_area);
    for i in 0..w * h {
        let inside = obs.silhouette.data()[i] != 0;
        assert_eq!(obs.silhouette_dt.distances()[i] == 0.0, inside, "pixel {i}");
        assert_eq!(obs.outside_dt.distances()[i] == 0.0, !inside, "pixel {i}");
        assert_eq!(
            obs.edge_dt.distances()[i] == 0.0,
            obs.edges.data()[i] != 0,
            "pixel {i}"
        );
    }
    // The distances are Euclidean: checked by brute force at a spread of pixels.
    let sil_px: Vec<(f64, f64)> = (0..w * h)
        .filter(|&i| obs.silhouette.data()[i] != 0)
        .map(|i| ((i % w) as f64, (i / w) as f64))
        .collect();
    for i in (0..w * h).step_by(97) {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        let brute = sil_px
            .iter()
            .map(|&(a, b)| ((a - x).powi(2) + (b - y).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!((f64::from(obs.silhouette_dt.distances()[i]) - brute).abs() < 1e-4);
    }
    // Edge points: the centres of the edge pixels, row-major, nothing else.
    let expected: Vec<[f32; 2]> = (0..w * h)
        .filter(|&i| obs.edges.data()[i] != 0)
        .map(|i| [(i % w) as f32, (i / w) as f32])
        .collect();
    assert_eq!(obs.edge_points, expected);
    assert!(obs.edge_points.len() > 100);
    // Pixel centres follow `Camera::scaled`: the body's centroid at full resolution, mapped by
    // u' = (u + ½)/4 − ½, is the working silhouette's centroid, and the scaled camera projects
    // the head's centre where the full camera's projection maps to.
    let centroid = |m: &Mask| {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in 0..m.height() {
            for x in 0..m.width() {
                if m.get(x, y) != 0 {
                    (sx, sy, n) = (sx + f64::from(x), sy + f64::from(y), n + 1.0);
                }
            }
        }
        (sx / n, sy / n)
    };
    let (fx, fy) = centroid(&full_fg);
    let (wx, wy) = centroid(&obs.silhouette);
    assert!((wx - ((fx + 0.5) / 4.0 - 0.5)).abs() < 0.1, "{wx} vs {fx}");
    assert!((wy - ((fy + 0.5) / 4.0 - 0.5)).abs() < 0.1, "{wy} vs {fy}");
    let small = s.cam.scaled(160, 120).unwrap();
    let head = Point3::new(0.0, 0.0, 1.84);
    let (p, q) = (s.cam.project(&head).unwrap(), small.project(&head).unwrap());
    assert!((q.x - ((p.x + 0.5) / 4.0 - 0.5)).abs() < 1e-9);
    let (hx, hy) = (q.x.round() as u32, q.y.round() as u32);
    assert_eq!(
        obs.silhouette.get(hx, hy),
        1,
        "the head's centre projects onto the silhouette"
    );
}

#[test]
fn working_sizes_that_do_not_divide_the_input_keep_every_pixel() {
    let all = all_set(640, 480);
    for (w, h) in [(150, 100), (640, 480), (1, 1), (213, 160)] {
        let (set, total) = bin_counts(&all, w, h);
        assert_eq!(total.iter().sum::<u32>(), 640 * 480, "{w}×{h}");
        assert!(
            total.iter().all(|&t| t > 0),
            "{w}×{h}: an empty working pixel"
        );
        assert_eq!(set, total);
        assert_eq!(downsample_majority(&all, w, h).count(), (w * h) as usize);
    }
    let frame = RgbImage::new(640, 480);
    let bg = Background::clean_plate(frame.clone());
    for (w, h) in [(0, 120), (641, 480), (160, 481)] {
        let opts = ObserveOptions {
            width: w,
            height: h,
            ..ObserveOptions::default()
        };
        let e = observe(&frame, &bg, &opts).unwrap_err();
        assert!(matches!(e, VisionError::WorkingSize { .. }), "{e}");
    }
    // An empty scene observes nothing, with infinite distances to nothing.
    let obs = observe(&frame, &bg, &ObserveOptions::default()).unwrap();
    assert_eq!(obs.silhouette_area, 0);
    assert!(obs.edge_points.is_empty());
    assert!(
        obs.silhouette_dt
            .distances()
            .iter()
            .all(|d| d.is_infinite())
    );
    assert!(obs.outside_dt.distances().iter().all(|&d| d == 0.0));
}

/// Times `observe` on the 640×480 scene, and its parts (`cargo test -p vision --release --
/// --ignored --nocapture observe_speed`).
#[test]
#[ignore]
fn observe_speed() {
    let s = scene();
    let opts = ObserveOptions::default();
    let best = |f: &mut dyn FnMut()| {
        (0..30)
            .map(|_| {
                let t = std::time::Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min)
    };
    let fg = foreground(&s.frame, &s.background, &opts.foreground).unwrap();
    let steps = [
        ("classification", 0, 0, 0),
        ("+ opening", 1, 0, 0),
        ("+ closing", 1, 2, 0),
        ("+ blobs", 1, 2, 150),
    ];
    for (name, open_px, close_px, min_blob_px) in steps {
        let fo = ForegroundOptions {
            open_px,
            close_px,
            min_blob_px,
            ..opts.foreground.clone()
        };
        let t = best(&mut || {
            foreground(&s.frame, &s.background, &fo).unwrap();
        });
        println!("foreground {name}: {t:.2} ms");
    }
    let t_edges = best(&mut || {
        edges_near_silhouette(&s.frame, &fg, &opts.edges).unwrap();
    });
    let t_all = best(&mut || {
        observe(&s.frame, &s.background, &opts).unwrap();
    });
    println!("edges: {t_edges:.2} ms; observe 640×480 → 160×120: {t_all:.2} ms (best of 30)");
}

#[test]
fn an_observation_without_edges_has_the_same_silhouette_and_no_edges() {
    let s = scene();
    let with = observe(&s.frame, &s.background, &ObserveOptions::default()).unwrap();
    let opts = ObserveOptions {
        find_edges: false,
        ..ObserveOptions::default()
    };
    let without = observe(&s.frame, &s.background, &opts).unwrap();
    assert!(with.edges.count() > 100, "{}", with.edges.count());
    assert_eq!(without.edges.count(), 0);
    assert!(without.edge_points.is_empty());
    assert_eq!(without.silhouette, with.silhouette);
    assert_eq!(
        without.silhouette_dt.distances(),
        with.silhouette_dt.distances()
    );
}

#[test]
fn morphology_matches_imageproc() {
    use imageproc::distance_transform::Norm;
    let s = scene();
    let raw_opts = ForegroundOptions {
        open_px: 0,
        close_px: 0,
        min_blob_px: 0,
        ..ForegroundOptions::default()
    };
    let raw = foreground(&s.frame, &s.background, &raw_opts).unwrap();
    let mut grey = GrayImage::new(W, H);
    for (g, &m) in grey.iter_mut().zip(raw.data()) {
        *g = 255 * m;
    }
    for radius in [1u8, 2, 3, 5] {
        for (name, ours, theirs) in [
            (
                "erode",
                erode as fn(&mut Mask, u8) -> Result<(), VisionError>,
                imageproc::morphology::erode as fn(&GrayImage, Norm, u8) -> GrayImage,
            ),
            ("dilate", dilate, imageproc::morphology::dilate),
        ] {
            let mut mine = raw.clone();
            ours(&mut mine, radius).unwrap();
            let reference = theirs(&grey, Norm::L2, radius);
            let same = mine
                .data()
                .iter()
                .zip(reference.as_raw())
                .all(|(&a, &b)| (a != 0) == (b != 0));
            assert!(same, "{name} by {radius} px differs from imageproc");
        }
    }
    // The speck and the noise give both operations something to do.
    let mut opened = raw.clone();
    erode(&mut opened, 1).unwrap();
    assert!(opened.count() < raw.count());
}

//! `orchesis estimate`: markerless 3D motion from a take directory (the format `orchesis synth`
//! writes, and studios can write by hand): reads the calibration, every camera's frames (image
//! sequences, H.264 MP4, other codecs through ffmpeg), the clean plates and the 2D keypoints, checks
//! all of it before any compute starts, then tracks the body frame by frame.
//!
//! The pieces are public for the `estimate` job (`worker/estimate.rs`), which builds a [`Take`] from
//! the store's cameras and assets with [`check_take`] and tracks it through an [`Estimation`]
//! whose [`EstimationState`] it keeps in checkpoints.
//!
//! The take directory:
//!
//! ```text
//! take.json          {"fps": 30, "frames": 60, "calibration": "calibration.toml",
//!                     "cameras": [{"name": "cam_01", "images": "cam_01" | "video": "cam_01.mp4",
//!                                  "background": "cam_01_background.png",        (optional)
//!                                  "keypoints": "cam_01_keypoints",              (optional)
//!                                  "keypoint_format": "body_25",                 (optional)
//!                                  "offset_s": 0.0}]}                            (optional)
//! calibration.toml   Pose2Sim TOML, or an OpenCV JSON/YAML, or a Qualisys .qca
//! ```

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, bail};
use motion::{JointNaming, Motion, MotionData, SourceFrame};
use pose::estimate::cost::{CostWeights, ViewObservation};
use pose::estimate::topo::TopoFrame;
use pose::estimate::{FrameEstimate, Tracker, TrackerOptions};
use rayon::prelude::*;
use serde::Deserialize;

/// `take.json`, as far as estimation reads it (other fields are left alone).
#[derive(Debug, Deserialize)]
struct TakeJson {
    fps: f64,
    frames: Option<usize>,
    calibration: String,
    cameras: Vec<CameraJson>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraJson {
    name: String,
    images: Option<String>,
    video: Option<String>,
    background: Option<String>,
    keypoints: Option<String>,
    keypoint_format: Option<String>,
    #[serde(default, alias = "time_offset_s")]
    offset_s: f64,
}

/// One camera of a take, checked.
#[derive(Debug, Clone)]
pub struct TakeCamera {
    /// Its name in `take.json` and the calibration.
    pub name: String,
    /// Its calibration at full resolution.
    pub camera: vision::Camera,
    /// Image directory, archive or video file.
    pub frames: PathBuf,
    /// Clean plate, when supplied.
    pub background: Option<PathBuf>,
    /// Per-frame 2D keypoints, when supplied: BODY_25 order, full-resolution pixels, one list of
    /// people per frame.
    pub keypoints: Option<Vec<Vec<[[f64; 3]; 25]>>>,
    /// This camera's clock minus the take's, seconds.
    pub offset_s: f64,
    /// What the frames are and how many.
    pub info: media::source::SourceInfo,
}

/// A take directory, read and validated.
#[derive(Debug, Clone)]
pub struct Take {
    /// Where it is.
    pub root: PathBuf,
    /// Frames per second of the take's clock.
    pub fps: f64,
    /// Frames to estimate.
    pub frames: usize,
    /// The cameras used.
    pub cameras: Vec<TakeCamera>,
}

/// One camera of a take as its description names it, before anything is read: what
/// [`check_take`] checks. `orchesis estimate` makes these from `take.json` and the calibration
/// file, the `estimate` job from the store's cameras and assets.
#[derive(Debug, Clone)]
pub struct CameraSource {
    /// Its name (in messages, and to pick views).
    pub name: String,
    /// Its calibration at full resolution.
    pub camera: vision::Camera,
    /// Image directory, archive or video file.
    pub frames: PathBuf,
    /// Clean plate, when supplied.
    pub background: Option<PathBuf>,
    /// Directory of per-frame OpenPose JSON files, when supplied.
    pub keypoints: Option<PathBuf>,
    /// `body_25`, `body_25b`, `halpe_26` or `coco_17`; detected from the files when None.
    pub keypoint_format: Option<String>,
    /// This camera's clock minus the take's, seconds.
    pub offset_s: f64,
}

/// Reads and checks a take directory: every camera has a calibration of its image size, every view
/// has the same number of frames (after its offset), every video decodes (or names its codec and
/// the fix), every keypoint sequence has one file per frame. `views` picks cameras by name.
pub fn load_take(root: &Path, views: Option<&[String]>) -> anyhow::Result<Take> {
    let path = root.join("take.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let take: TakeJson =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if !(take.fps.is_finite() && take.fps > 0.0) {
        bail!(
            "{}: fps must be a positive number, got {}",
            path.display(),
            take.fps
        );
    }
    let cal_path = root.join(&take.calibration);
    let cal_file = std::fs::File::open(&cal_path)
        .with_context(|| format!("opening the calibration {}", cal_path.display()))?;
    let calibration = formats::calibration::read_any(cal_file, &take.calibration)
        .with_context(|| format!("reading the calibration {}", cal_path.display()))?;
    if let Some(v) = views {
        for name in v {
            if !take.cameras.iter().any(|c| &c.name == name) {
                bail!(
                    "--views names `{name}`, which take.json does not list (it has {})",
                    take.cameras
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
    }
    let chosen: Vec<&CameraJson> = take
        .cameras
        .iter()
        .filter(|c| views.is_none_or(|v| v.contains(&c.name)))
        .collect();
    if chosen.len() < 2 {
        bail!(
            "pose estimation needs at least two cameras, the take gives {}",
            chosen.len()
        );
    }
    let mut cameras = Vec::new();
    for c in chosen {
        let cal = calibration
            .iter()
            .find(|k| k.name == c.name)
            .with_context(|| {
                format!(
                    "camera `{}` has no calibration in {} (it calibrates {})",
                    c.name,
                    take.calibration,
                    calibration
                        .iter()
                        .map(|k| k.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?;
        let camera = vision::Camera::try_from(cal)
            .map_err(|e| anyhow::anyhow!("camera `{}`: {e}", c.name))?;
        let frames = match (&c.images, &c.video) {
            (Some(i), None) => root.join(i),
            (None, Some(v)) => root.join(v),
            _ => bail!(
                "camera `{}`: give exactly one of `images` and `video`",
                c.name
            ),
        };
        cameras.push(CameraSource {
            name: c.name.clone(),
            camera,
            frames,
            background: c.background.as_ref().map(|b| root.join(b)),
            keypoints: c.keypoints.as_ref().map(|k| root.join(k)),
            keypoint_format: c.keypoint_format.clone(),
            offset_s: c.offset_s,
        });
    }
    check_take(root, take.fps, take.frames, cameras)
}

/// Checks a take's cameras before any compute: at least two; each one's frames readable (a video
/// decodes, or its codec and the fix are named) at its calibration's image size; every view has the
/// same number of frames after its offset (or at least `frames`, when given); every keypoint
/// sequence has one file per frame. `root` is where the take is, for the record.
pub fn check_take(
    root: &Path,
    fps: f64,
    frames: Option<usize>,
    sources: Vec<CameraSource>,
) -> anyhow::Result<Take> {
    if !(fps.is_finite() && fps > 0.0) {
        bail!("the take's fps must be a positive number, got {fps}");
    }
    if sources.len() < 2 {
        bail!(
            "pose estimation needs at least two cameras, the take gives {}",
            sources.len()
        );
    }
    let options = media::source::SourceOptions {
        fps: Some(crate::pose_cli::fps_rational(fps)?),
        ffmpeg: None,
    };
    let mut cameras = Vec::new();
    for c in sources {
        let info = media::source::probe_source(&c.frames, &options)
            .with_context(|| format!("camera `{}`: {}", c.name, c.frames.display()))?;
        if (info.width, info.height) != (c.camera.width, c.camera.height) {
            bail!(
                "camera `{}`: its frames are {}x{} but its calibration is for {}x{}",
                c.name,
                info.width,
                info.height,
                c.camera.width,
                c.camera.height
            );
        }
        let keypoints = match &c.keypoints {
            None => None,
            Some(k) => Some(
                read_keypoints(k, c.keypoint_format.as_deref())
                    .with_context(|| format!("camera `{}`: keypoints {}", c.name, k.display()))?,
            ),
        };
        cameras.push(TakeCamera {
            name: c.name,
            camera: c.camera,
            frames: c.frames,
            background: c.background,
            keypoints,
            offset_s: c.offset_s,
            info,
        });
    }
    // Frames every view can give after its offset.
    let usable = |c: &TakeCamera| {
        let shift = (c.offset_s * fps).round() as i64;
        (c.info.frame_count as i64 - shift.max(0)).max(0) as usize
    };
    let counts: Vec<usize> = cameras.iter().map(usable).collect();
    let wanted = frames;
    let frames = match wanted {
        Some(n) => n,
        None => *counts.iter().min().unwrap_or(&0),
    };
    for (c, &n) in cameras.iter().zip(&counts) {
        if n != frames && wanted.is_none_or(|want| n < want) {
            bail!(
                "mismatched frame counts: camera `{}` has {} frames, {}",
                c.name,
                n,
                cameras
                    .iter()
                    .zip(&counts)
                    .map(|(c, n)| format!("{} {n}", c.name))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        if let Some(k) = &c.keypoints
            && k.len() != c.info.frame_count
        {
            bail!(
                "camera `{}`: {} keypoint files for {} frames",
                c.name,
                k.len(),
                c.info.frame_count
            );
        }
    }
    if frames == 0 {
        bail!("the take has no frames");
    }
    Ok(Take {
        root: root.to_path_buf(),
        fps,
        frames,
        cameras,
    })
}

/// Reads a camera's keypoint directory into BODY_25 order (other layouts' joints are placed at the
/// BODY_25 keypoint of the same canonical joint; the rest are missing).
fn read_keypoints(dir: &Path, format: Option<&str>) -> anyhow::Result<Vec<Vec<[[f64; 3]; 25]>>> {
    let layout = match format.map(|f| f.to_ascii_lowercase().replace(['-', '_'], "")) {
        None => None,
        Some(f) => Some(match f.as_str() {
            "body25" => JointNaming::Body25,
            "body25b" => JointNaming::Body25B,
            "halpe26" => JointNaming::Halpe26,
            "coco17" | "coco" => JointNaming::Coco17,
            other => {
                bail!("unknown keypoint_format `{other}` (body_25, body_25b, halpe_26 or coco_17)")
            }
        }),
    };
    let seq = formats::keypoints::read_openpose_dir(dir, layout)?;
    let body25 = JointNaming::Body25
        .keypoint_layout()
        .expect("BODY_25 is a keypoint layout");
    let theirs = seq
        .layout
        .keypoint_layout()
        .context("the keypoint layout names no joints")?;
    let map: Vec<Option<usize>> = theirs
        .iter()
        .map(|j| body25.iter().position(|b| b == j))
        .collect();
    Ok(seq
        .frames
        .iter()
        .map(|people| {
            people
                .iter()
                .map(|p| {
                    let mut out = [[0.0; 3]; 25];
                    for (i, m) in map.iter().enumerate() {
                        if let Some(m) = *m {
                            let [x, y] = p.points[i];
                            let c = f64::from(p.confidence[i]);
                            if x.is_finite() && y.is_finite() && c > 0.0 {
                                out[m] = [x, y, c];
                            }
                        }
                    }
                    out
                })
                .collect()
        })
        .collect())
}

/// The performer's heights, metres, that may be given (`--body-height`, the job's `body_height_m`).
pub const BODY_HEIGHT_M: std::ops::RangeInclusive<f64> = 0.5..=2.5;

/// The builds that may be given (`--girth`, the job's `girth`): those
/// [`pose::Proportions::validate`] accepts.
pub const GIRTH: std::ops::RangeInclusive<f64> = 0.5..=2.0;

/// `v` when it lies in `range`, else what is wrong with it (`unit` says what the bounds are in).
/// The CLI's flags and the estimate job's parameters give the same message.
pub fn within(v: f64, range: &std::ops::RangeInclusive<f64>, unit: &str) -> Result<f64, String> {
    if range.contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "must be between {:.1} and {:.1} ({unit})",
            range.start(),
            range.end()
        ))
    }
}

/// How to estimate.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Tracker options (seed, adaptive or fixed, weights, budgets).
    pub tracker: TrackerOptions,
    /// Working resolution = full resolution / this.
    pub downscale: Option<u32>,
    /// The performer's height, metres; estimated from the silhouettes when None.
    pub body_height: Option<f64>,
    /// The performer's build (every girth times this; see [`pose::Proportions::girth`]); 1, an
    /// average build, when None.
    pub girth: Option<f64>,
    /// Only the first this many frames.
    pub max_frames: Option<usize>,
    /// σ in frames of the smoothing over time of the finished motion (0: none; see
    /// [`pose::estimate::settle`]).
    pub smoothing_frames: f64,
    /// Print progress on stderr.
    pub progress: bool,
    /// Write what the estimator saw and fitted for every tenth frame here (PNG per camera).
    pub debug_dir: Option<PathBuf>,
}

/// One PNG per camera: the observed silhouette (grey), image edges (red) and the fitted proxy's
/// outline (green), at working resolution.
fn write_debug(
    dir: &Path,
    f: usize,
    cams: &[vision::Camera],
    masks: &[vision::raster::Mask],
    obs: &[ViewObservation],
    body: &pose::body::BodyModel,
    fk: &[nalgebra::Isometry3<f64>],
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut caps = Vec::new();
    body.proxy_into(fk, &mut caps);
    for ((cam, mask), o) in cams.iter().zip(masks).zip(obs) {
        let rays = vision::raster::RayTable::new(cam);
        let mut model = vision::raster::Mask::default();
        vision::raster::capsule_silhouette_into(cam, &rays, &caps, &mut model)?;
        let outline = model.boundary();
        let (w, h) = (cam.width, cam.height);
        // Drawn four times enlarged, so that a working-resolution pixel is visible.
        const ZOOM: u32 = 4;
        let mut img = image::RgbImage::new(w * ZOOM, h * ZOOM);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let mut px = if mask.data()[i] != 0 {
                    [110, 110, 110]
                } else {
                    [0, 0, 0]
                };
                if o.edge_dt.distances()[i] == 0.0 {
                    px = [220, 40, 40];
                }
                if outline.data()[i] != 0 {
                    px = [40, 230, 40];
                }
                for dy in 0..ZOOM {
                    for dx in 0..ZOOM {
                        img.put_pixel(x * ZOOM + dx, y * ZOOM + dy, image::Rgb(px));
                    }
                }
            }
        }
        let path = dir.join(format!("{}_{f:06}.png", cam.name));
        img.save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// What an estimation produced.
#[derive(Debug)]
pub struct Estimated {
    /// The motion on the body skeleton.
    pub motion: Motion,
    /// Per frame: what the tracker reported.
    pub frames: Vec<FrameEstimate>,
    /// The height used, metres, and whether it was estimated.
    pub body_height_m: (f64, bool),
    /// The build used (see [`pose::Proportions::girth`]).
    pub girth: f64,
    /// Wall-clock seconds spent on observations (decoding, silhouettes, hulls) and on tracking.
    pub seconds: (f64, f64),
}

/// Per camera while estimating: its frames and background.
struct Reader {
    source: Box<dyn media::source::FrameSource>,
    next_index: usize,
    last: Option<vision::raster::RgbImage>,
    background: vision::observe::Background,
}

fn to_rgb(f: &media::source::VideoFrame) -> vision::raster::RgbImage {
    let mut img = vision::raster::RgbImage::new(f.width, f.height);
    img.data_mut().copy_from_slice(&f.rgb);
    img
}

fn read_png(path: &Path) -> anyhow::Result<vision::raster::RgbImage> {
    let img = image::open(path)
        .with_context(|| format!("reading {}", path.display()))?
        .to_rgb8();
    let mut out = vision::raster::RgbImage::new(img.width(), img.height());
    out.data_mut().copy_from_slice(img.as_raw());
    Ok(out)
}

/// Median background of up to 25 frames spread over the take (when no clean plate is given).
fn median_background(
    c: &TakeCamera,
    opts: &media::source::SourceOptions,
) -> anyhow::Result<vision::observe::Background> {
    let n = c.info.frame_count.max(1);
    let step = (n / 25).max(1);
    let mut src = media::source::open_source(&c.frames, opts)?;
    let mut frames = Vec::new();
    let mut i = 0;
    while let Some(f) = src.next_frame()? {
        if i % step == 0 {
            frames.push(to_rgb(&f));
        }
        i += 1;
    }
    let refs: Vec<&vision::raster::RgbImage> = frames.iter().collect();
    vision::observe::Background::median(&refs)
        .map_err(|e| anyhow::anyhow!("camera `{}`: median background: {e}", c.name))
}

impl Reader {
    /// Reads forward to the frame with index `index` (into `last`).
    fn frame(&mut self, index: usize) -> anyhow::Result<()> {
        while self.next_index <= index {
            let f = self
                .source
                .next_frame()?
                .with_context(|| format!("the video ended before frame {index}"))?;
            self.last = Some(to_rgb(&f));
            self.next_index += 1;
        }
        Ok(())
    }
}

/// The person in `people` whose keypoints lie closest to `centre_px` (the projection of the body's
/// current position): with several people in view, the one being tracked.
fn pick_person(people: &[[[f64; 3]; 25]], centre_px: Option<[f64; 2]>) -> Option<[[f64; 3]; 25]> {
    let mean = |p: &[[f64; 3]; 25]| {
        let (mut x, mut y, mut n) = (0.0, 0.0, 0.0);
        for k in p.iter().filter(|k| k[2] > 0.0) {
            x += k[0];
            y += k[1];
            n += 1.0;
        }
        (n > 0.0).then(|| [x / n, y / n])
    };
    match centre_px {
        None => people
            .iter()
            .max_by(|a, b| {
                let s = |p: &[[f64; 3]; 25]| p.iter().map(|k| k[2]).sum::<f64>();
                s(a).total_cmp(&s(b))
            })
            .copied(),
        Some(c) => people
            .iter()
            .filter_map(|p| mean(p).map(|m| ((m[0] - c[0]).hypot(m[1] - c[1]), p)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, p)| *p),
    }
}

/// How many frames an estimation of `take` with `settings` has.
pub fn frames_to_estimate(take: &Take, settings: &Settings) -> usize {
    settings
        .max_frames
        .map_or(take.frames, |m| m.min(take.frames))
}

/// Estimates the motion of a loaded take.
pub fn estimate_take(take: &Take, settings: &Settings) -> anyhow::Result<Estimated> {
    let mut estimation = Estimation::start(take, settings)?;
    let mut frames = Vec::with_capacity(estimation.frames());
    while !estimation.is_done() {
        frames.push(estimation.step()?);
    }
    estimation.finish(frames)
}

/// Where an estimation stands between two frames: with the same take and settings, all that
/// [`Estimation::resume`] needs to carry on exactly as the estimation it was taken from would
/// have (the frames already estimated are the caller's to keep).
#[derive(Debug, Clone, PartialEq, serde::Serialize, Deserialize)]
pub struct EstimationState {
    /// The frame to estimate next.
    pub next_frame: usize,
    /// The performer's height in use, metres, and whether it was measured from the silhouettes.
    pub body_height_m: f64,
    pub body_height_estimated: bool,
    /// The body's root after the last frame (for picking the person in keypoints, and the hull).
    pub centre: Option<[f64; 3]>,
    /// The tracker's generator and temporal prior.
    pub tracker: pose::estimate::TrackerState,
}

/// Reads one frame of every camera and observes it: the frame sources, backgrounds and working
/// resolution of a take.
struct Observer<'t> {
    take: &'t Take,
    readers: Vec<Mutex<Reader>>,
    working: Vec<vision::Camera>,
    observe_opts: vision::observe::ObserveOptions,
}

impl Observer<'_> {
    /// Camera `c`'s own frame index for take frame `f` (its clock offset applied).
    fn frame_index(&self, f: usize, c: &TakeCamera) -> usize {
        let fps = self.take.fps;
        ((f as f64 / fps + c.offset_s) * fps).round().max(0.0) as usize
    }

    /// Frame `f` of camera `c` (through its reader `r`), with its background.
    fn with_frame<T>(
        &self,
        f: usize,
        c: &TakeCamera,
        r: &Mutex<Reader>,
        then: impl FnOnce(&vision::raster::RgbImage, &vision::observe::Background) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let index = self.frame_index(f, c);
        let mut r = r.lock().expect("a reader is used by one thread at a time");
        r.frame(index)
            .with_context(|| format!("camera `{}` frame {index}", c.name))?;
        let img = r.last.as_ref().context("no frame read")?;
        then(img, &r.background).with_context(|| format!("camera `{}` frame {index}", c.name))
    }

    /// Frame `f`'s foreground per view at the cameras' full resolution (for measuring the
    /// performer, where a working pixel is too coarse).
    fn full_silhouettes(&self, f: usize) -> anyhow::Result<Vec<vision::raster::Mask>> {
        self.take
            .cameras
            .par_iter()
            .zip(&self.readers)
            .map(|(c, r)| {
                self.with_frame(f, c, r, |img, background| {
                    vision::observe::foreground(img, background, &self.observe_opts.foreground)
                        .map_err(|e| anyhow::anyhow!("{e}"))
                })
            })
            .collect()
    }

    /// One frame's observations: silhouettes, edges (when the cost reads them), keypoints per view.
    fn observe(
        &self,
        f: usize,
        centre: Option<nalgebra::Point3<f64>>,
    ) -> anyhow::Result<(Vec<ViewObservation>, Vec<vision::raster::Mask>)> {
        let take = self.take;
        let per_view: Vec<(ViewObservation, vision::raster::Mask)> = take
            .cameras
            .par_iter()
            .zip(&self.readers)
            .zip(&self.working)
            .map(|((c, r), w)| -> anyhow::Result<_> {
                let index = self.frame_index(f, c);
                let o = self.with_frame(f, c, r, |img, background| {
                    vision::observe::observe(img, background, &self.observe_opts)
                        .map_err(|e| anyhow::anyhow!("{e}"))
                })?;
                let kp = c.keypoints.as_ref().and_then(|k| {
                    let centre_px = centre
                        .and_then(|p| c.camera.project(&p))
                        .map(|p| [p.x, p.y]);
                    pick_person(&k[index.min(k.len() - 1)], centre_px).map(|p| {
                        // Full-resolution pixels to working pixels (pixel centres at integers).
                        let sx = f64::from(w.width) / f64::from(c.camera.width);
                        let sy = f64::from(w.height) / f64::from(c.camera.height);
                        p.iter()
                            .map(|k| [(k[0] + 0.5) * sx - 0.5, (k[1] + 0.5) * sy - 0.5, k[2]])
                            .collect()
                    })
                });
                let v = ViewObservation::new(
                    w.width as usize,
                    w.height as usize,
                    o.silhouette.data(),
                    o.edges.data(),
                    kp,
                )
                .map_err(|e| anyhow::anyhow!("camera `{}`: {e}", c.name))?;
                Ok((v, o.silhouette))
            })
            .collect::<anyhow::Result<_>>()?;
        Ok(per_view.into_iter().unzip())
    }
}

/// An estimation frame by frame: [`Estimation::step`] estimates the next frame, and
/// [`Estimation::state`] between two steps is what a later [`Estimation::resume`] continues from,
/// so a long take can be estimated in pieces (the `estimate` job's checkpoints) with the same
/// result, bit for bit, as in one go.
pub struct Estimation<'t> {
    observer: Observer<'t>,
    settings: Settings,
    frames: usize,
    tracker: Tracker,
    centre: Option<nalgebra::Point3<f64>>,
    next: usize,
    body_height_m: (f64, bool),
    /// Wall-clock seconds of this run spent on observations and on tracking.
    seconds: (f64, f64),
}

impl std::fmt::Debug for Estimation<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimation")
            .field("frames", &self.frames)
            .field("next", &self.next)
            .finish_non_exhaustive()
    }
}

impl<'t> Estimation<'t> {
    /// Opens every camera's frames, finds the backgrounds and (unless given) the performer's
    /// height, and builds the body and its tracker: ready for frame 0.
    pub fn start(take: &'t Take, settings: &Settings) -> anyhow::Result<Self> {
        Self::open(take, settings, None)
    }

    /// Continues an estimation of the same take with the same settings from `state`, taken from
    /// it between two frames: the next [`Estimation::step`] estimates `state.next_frame`.
    pub fn resume(
        take: &'t Take,
        settings: &Settings,
        state: &EstimationState,
    ) -> anyhow::Result<Self> {
        Self::open(take, settings, Some(state))
    }

    fn open(
        take: &'t Take,
        settings: &Settings,
        state: Option<&EstimationState>,
    ) -> anyhow::Result<Self> {
        let started = std::time::Instant::now();
        let frames = frames_to_estimate(take, settings);
        let opts = media::source::SourceOptions {
            fps: Some(crate::pose_cli::fps_rational(take.fps)?),
            ffmpeg: None,
        };
        // Working resolution: about 120 pixels on the short side unless told.
        let full = &take.cameras[0].camera;
        let factor = settings
            .downscale
            .unwrap_or_else(|| (full.width.min(full.height) / 120).max(1))
            .max(1);
        let working: Vec<vision::Camera> = take
            .cameras
            .iter()
            .map(|c| {
                c.camera
                    .scaled(c.camera.width / factor, c.camera.height / factor)
            })
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow::anyhow!("scaling the cameras: {e}"))?;
        let readers: Vec<Mutex<Reader>> = take
            .cameras
            .par_iter()
            .map(|c| -> anyhow::Result<Mutex<Reader>> {
                let background = match &c.background {
                    Some(p) => vision::observe::Background::clean_plate(read_png(p)?),
                    None => median_background(c, &opts)?,
                };
                Ok(Mutex::new(Reader {
                    source: media::source::open_source(&c.frames, &opts)
                        .with_context(|| format!("camera `{}`", c.name))?,
                    next_index: 0,
                    last: None,
                    background,
                }))
            })
            .collect::<anyhow::Result<_>>()?;
        let observe_opts = vision::observe::ObserveOptions {
            width: working[0].width,
            height: working[0].height,
            // Edges only for a cost that reads them (the Canny pass is a third of an observation).
            find_edges: settings.tracker.weights.edge > 0.0,
            ..Default::default()
        };
        let observer = Observer {
            take,
            readers,
            working,
            observe_opts,
        };
        let opened_secs = started.elapsed().as_secs_f64();
        // The performer's height: kept, given, or from the first frames' silhouettes.
        let (height, estimated) = match (state, settings.body_height) {
            (Some(s), _) => (s.body_height_m, s.body_height_estimated),
            (None, Some(h)) => (h, false),
            (None, None) => {
                let mut tops = Vec::new();
                let full: Vec<vision::Camera> =
                    take.cameras.iter().map(|c| c.camera.clone()).collect();
                for f in (0..frames).step_by((frames / 10).max(1)).take(10) {
                    let masks = observer.full_silhouettes(f)?;
                    if let Some(h) = pose::estimate::silhouette_height(&full, &masks) {
                        tops.push(h);
                    }
                }
                // Restart the readers (they only go forward).
                for (c, r) in take.cameras.iter().zip(&observer.readers) {
                    let mut r = r.lock().expect("no other user");
                    r.source = media::source::open_source(&c.frames, &opts)?;
                    r.next_index = 0;
                    r.last = None;
                }
                tops.sort_by(f64::total_cmp);
                let h = tops.get(tops.len() / 2).copied().context(
                    "no silhouette found in the first frames: is the performer in view, and is the background right?",
                )?;
                (h.clamp(1.0, 2.3), true)
            }
        };
        let mut proportions = pose::Proportions::from_height(height);
        if let Some(g) = settings.girth {
            proportions.girth = g;
        }
        let body = pose::body::BodyModel::new(&proportions)
            .map_err(|e| anyhow::anyhow!("building the body: {e}"))?;
        let mut tracker = Tracker::new(body, observer.working.clone(), settings.tracker.clone())
            .map_err(|e| anyhow::anyhow!("preparing the body's heat-diffusion basis: {e}"))?;
        let (mut next, mut centre) = (0, None);
        if let Some(s) = state {
            if s.next_frame > frames {
                bail!(
                    "cannot resume at frame {}: the estimation has {frames} frames",
                    s.next_frame
                );
            }
            tracker
                .restore(s.tracker.clone())
                .map_err(|e| anyhow::anyhow!("resuming the estimation: {e}"))?;
            next = s.next_frame;
            centre = s.centre.map(nalgebra::Point3::from);
        }
        Ok(Estimation {
            observer,
            settings: settings.clone(),
            frames,
            tracker,
            centre,
            next,
            body_height_m: (height, estimated),
            seconds: (opened_secs, 0.0),
        })
    }

    /// Frames to estimate in all.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The frame the next [`Estimation::step`] estimates.
    pub fn next_frame(&self) -> usize {
        self.next
    }

    /// Every frame has been estimated.
    pub fn is_done(&self) -> bool {
        self.next >= self.frames
    }

    /// Where the estimation stands (see [`EstimationState`]).
    pub fn state(&self) -> EstimationState {
        EstimationState {
            next_frame: self.next,
            body_height_m: self.body_height_m.0,
            body_height_estimated: self.body_height_m.1,
            centre: self.centre.map(|p| [p.x, p.y, p.z]),
            tracker: self.tracker.state(),
        }
    }

    /// Estimates the next frame: its observations per camera in parallel, optionally the visual
    /// hull's shape, one tracker step.
    pub fn step(&mut self) -> anyhow::Result<FrameEstimate> {
        let f = self.next;
        if f >= self.frames {
            bail!("all {} frames are estimated", self.frames);
        }
        let working = &self.observer.working;
        let t0 = std::time::Instant::now();
        let (obs, masks) = self.observer.observe(f, self.centre)?;
        let shape = if self.settings.tracker.weights.topology > 0.0 {
            hull_shape(working, &masks, &obs, self.centre)?
        } else {
            None
        };
        let t1 = std::time::Instant::now();
        let est = self.tracker.track(&obs, shape.as_ref());
        let t2 = std::time::Instant::now();
        self.seconds.0 += (t1 - t0).as_secs_f64();
        self.seconds.1 += (t2 - t1).as_secs_f64();
        let fk = self
            .tracker
            .body()
            .skeleton()
            .forward_kinematics(&est.channels);
        self.centre = Some(nalgebra::Point3::from(fk[0].translation.vector));
        if self.settings.progress {
            eprintln!(
                "estimate: frame {}/{}  cost {:.3} (sil {:.3} edge {:.3} topo {:.3} kp {:.3})  {} evals{}",
                f + 1,
                self.frames,
                est.cost,
                est.terms.silhouette,
                est.terms.edge,
                est.terms.topology,
                est.terms.keypoints,
                est.evaluations,
                if est.initialised {
                    "  (initialised)"
                } else {
                    ""
                }
            );
        }
        if let Some(dir) = &self.settings.debug_dir
            && f.is_multiple_of(10)
        {
            write_debug(dir, f, working, &masks, &obs, self.tracker.body(), &fk)?;
        }
        self.next += 1;
        Ok(est)
    }

    /// The motion of `frames`, the estimates of every frame in order (those of earlier runs of a
    /// resumed estimation included).
    pub fn finish(self, frames: Vec<FrameEstimate>) -> anyhow::Result<Estimated> {
        if frames.len() != self.frames {
            bail!(
                "{} frame estimates for a take of {} frames",
                frames.len(),
                self.frames
            );
        }
        // The rival's revisions applied and the frames smoothed over time; the report keeps
        // each frame as it was tracked.
        let values = pose::estimate::settle(&frames, self.settings.smoothing_frames).concat();
        let motion = Motion::new(
            self.tracker.body().skeleton().clone(),
            self.observer.take.fps,
            SourceFrame::WORLD,
            MotionData::Channels { values },
        )
        .map_err(|e| anyhow::anyhow!("assembling the motion: {e}"))?;
        Ok(Estimated {
            motion,
            frames,
            body_height_m: self.body_height_m,
            girth: self.tracker.body().proportions().girth,
            seconds: self.seconds,
        })
    }
}

/// The visual hull of one frame as the topology term's shape.
fn hull_shape(
    cams: &[vision::Camera],
    masks: &[vision::raster::Mask],
    obs: &[ViewObservation],
    centre: Option<nalgebra::Point3<f64>>,
) -> anyhow::Result<Option<TopoFrame>> {
    let c = centre
        .or_else(|| pose::estimate::silhouette_centre_of(cams, obs))
        .unwrap_or_else(nalgebra::Point3::origin);
    let lo = [c.x - 1.2, c.y - 1.2, -0.05];
    let hi = [c.x + 1.2, c.y + 1.2, 2.4];
    let opts = vision::hull::HullOptions {
        lo,
        hi,
        voxel_m: 0.03,
        levels: 3,
        min_views: usize::MAX,
    };
    // With four or more views, the union of the hulls that leave one camera out: a voxel is kept
    // when all views but one see it as foreground, so a prop hiding the performer from one camera
    // does not carve the body away (the silhouette term trims its worst view likewise).
    let subsets: Vec<Vec<usize>> = if cams.len() >= 4 {
        (0..cams.len())
            .map(|skip| (0..cams.len()).filter(|&i| i != skip).collect())
            .collect()
    } else {
        vec![(0..cams.len()).collect()]
    };
    let hulls: Vec<vision::hull::VisualHull> = subsets
        .par_iter()
        .map(|idx| {
            let c: Vec<vision::Camera> = idx.iter().map(|&i| cams[i].clone()).collect();
            let m: Vec<vision::raster::Mask> = idx.iter().map(|&i| masks[i].clone()).collect();
            vision::hull::carve(&c, &m, &opts)
        })
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("carving the visual hull: {e}"))?;
    if hulls.iter().map(|h| h.occupied_count()).max().unwrap_or(0) < 8 {
        return Ok(None);
    }
    TopoFrame::from_field(
        |p| {
            hulls
                .iter()
                .map(|h| h.field(p))
                .fold(f64::NEG_INFINITY, f64::max)
        },
        nalgebra::Point3::from(lo),
        nalgebra::Point3::from(hi),
        0.045,
    )
    .map_err(|e| anyhow::anyhow!("the hull's heat-diffusion basis: {e}"))
}

/// `orchesis estimate`.
pub fn estimate(args: crate::config::EstimateArgs) -> anyhow::Result<()> {
    let views: Option<Vec<String>> = args.views.as_ref().map(|v| {
        v.split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect()
    });
    let take = load_take(&args.take, views.as_deref())?;
    let base = match &args.weights {
        None => CostWeights::default(),
        Some(w) => {
            if w.len() != 4 || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                bail!(
                    "--weights takes four numbers ≥ 0 (silhouette, edge, topology, keypoints), got {w:?}"
                );
            }
            CostWeights {
                silhouette: w[0],
                edge: w[1],
                topology: w[2],
                keypoints: w[3],
            }
        }
    };
    let weights = weights_without(base, &args.without)?;
    let settings = Settings {
        tracker: TrackerOptions {
            seed: args.seed,
            adaptive: !args.no_adapt,
            weights,
            ..TrackerOptions::default()
        },
        downscale: args.downscale,
        body_height: args.body_height,
        girth: args.girth,
        max_frames: args.frames,
        smoothing_frames: args.smooth,
        progress: !args.quiet,
        debug_dir: args.debug_dir.clone(),
    };
    eprintln!(
        "estimate: {} cameras ({}), {} frames at {} fps, {} search",
        take.cameras.len(),
        take.cameras
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        settings
            .max_frames
            .map_or(take.frames, |m| m.min(take.frames)),
        take.fps,
        if settings.tracker.adaptive {
            "adaptive"
        } else {
            "fixed (classic APF)"
        }
    );
    let est = estimate_take(&take, &settings)?;
    write_outputs(&args.out, &est, &settings)?;
    let evals: usize = est.frames.iter().map(|f| f.evaluations).sum();
    eprintln!(
        "estimate: wrote {} ({} frames; body height {:.3} m{}; {:.1} evals/frame; observations {:.1} s, tracking {:.1} s)",
        args.out.display(),
        est.frames.len(),
        est.body_height_m.0,
        if est.body_height_m.1 {
            ", estimated"
        } else {
            ""
        },
        evals as f64 / est.frames.len().max(1) as f64,
        est.seconds.0,
        est.seconds.1
    );
    Ok(())
}

/// `base` with the named terms switched off.
pub fn weights_without(base: CostWeights, without: &[String]) -> anyhow::Result<CostWeights> {
    let mut w = base;
    for t in without {
        match t.as_str() {
            "silhouette" | "sil" => w.silhouette = 0.0,
            "edge" | "edges" => w.edge = 0.0,
            "topology" | "topo" => w.topology = 0.0,
            "keypoints" | "kp" => w.keypoints = 0.0,
            other => {
                bail!("--without takes silhouette, edge, topology or keypoints, not `{other}`")
            }
        }
    }
    Ok(w)
}

/// Writes the motion JSON and, beside it, `NAME.report.json` with a confidence per frame and joint,
/// evaluations and cost terms.
pub fn write_outputs(out: &Path, est: &Estimated, settings: &Settings) -> anyhow::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    formats::json::write(std::io::BufWriter::new(file), &est.motion)
        .with_context(|| format!("writing {}", out.display()))?;
    let report = serde_json::json!({
        "tracker": settings.tracker,
        "body_height_m": est.body_height_m.0,
        "body_height_estimated": est.body_height_m.1,
        "girth": est.girth,
        "seconds_observations": est.seconds.0,
        "seconds_tracking": est.seconds.1,
        "joints": est.motion.skeleton.joints().iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
        "frames": est.frames.iter().map(|f| serde_json::json!({
            "confidence": f.confidence,
            "evaluations": f.evaluations,
            "cost": f.cost,
            "terms": f.terms,
            "initialised": f.initialised,
            "rival_took_over": !f.revises.is_empty(),
        })).collect::<Vec<_>>(),
    });
    let path = report_path(out);
    std::fs::write(&path, serde_json::to_string(&report)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// `MOTION.report.json` beside `MOTION.json`.
pub fn report_path(out: &Path) -> PathBuf {
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("motion");
    out.with_file_name(format!("{stem}.report.json"))
}

/// One row of `orchesis eval --batch`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BatchRow {
    /// The take directory's name.
    pub take: String,
    /// Frames compared.
    pub frames: usize,
    /// PCK at 150 mm, 0–1.
    pub pck_150: f64,
    /// Mean per-joint position error, mm.
    pub mpjpe_mm: f64,
    /// Procrustes-aligned MPJPE, mm.
    pub pa_mpjpe_mm: f64,
    /// Cost evaluations per frame of the estimate (from its report), when known.
    pub evals_per_frame: Option<f64>,
}

/// `orchesis eval --batch DIR`.
pub fn eval_batch(dir: &Path, no_adapt: bool, json: bool) -> anyhow::Result<()> {
    let mut takes: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("take.json").is_file() && p.join("truth.json").is_file())
        .collect();
    takes.sort();
    if takes.is_empty() {
        bail!(
            "{} holds no take directory with take.json and truth.json",
            dir.display()
        );
    }
    let mut rows = Vec::with_capacity(takes.len());
    for (i, t) in takes.iter().enumerate() {
        let name = t
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("?")
            .to_string();
        let out = t.join("estimate.json");
        if !out.is_file() {
            let take = load_take(t, None)?;
            let settings = Settings {
                tracker: TrackerOptions {
                    adaptive: !no_adapt,
                    ..TrackerOptions::default()
                },
                downscale: None,
                body_height: None,
                girth: None,
                max_frames: None,
                smoothing_frames: pose::estimate::SMOOTHING_FRAMES,
                progress: false,
                debug_dir: None,
            };
            let est =
                estimate_take(&take, &settings).with_context(|| format!("estimating {name}"))?;
            write_outputs(&out, &est, &settings)?;
        }
        let (_, estimate) = crate::motion_cli::read_file(&out, None)?;
        let (_, truth) = crate::motion_cli::read_file(&t.join("truth.json"), None)?;
        let e = pose::eval::evaluate_motions(&estimate.motion, &truth.motion)
            .with_context(|| format!("evaluating {name}"))?;
        let evals_per_frame = std::fs::read_to_string(report_path(&out))
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .and_then(|v| {
                let f = v["frames"].as_array()?.clone();
                let n = f.len().max(1) as f64;
                Some(
                    f.iter()
                        .filter_map(|x| x["evaluations"].as_f64())
                        .sum::<f64>()
                        / n,
                )
            });
        let row = BatchRow {
            take: name,
            frames: e.frames,
            pck_150: e.pck_150,
            mpjpe_mm: e.mpjpe_mm,
            pa_mpjpe_mm: e.pa_mpjpe_mm,
            evals_per_frame,
        };
        eprintln!(
            "eval: {}/{} {}  PCK@150 {:.1} %  MPJPE {:.1} mm",
            i + 1,
            takes.len(),
            row.take,
            row.pck_150 * 100.0,
            row.mpjpe_mm
        );
        rows.push(row);
    }
    let n = rows.len() as f64;
    let mean_pck = rows.iter().map(|r| r.pck_150).sum::<f64>() / n;
    let min_pck = rows.iter().map(|r| r.pck_150).fold(f64::INFINITY, f64::min);
    let mean_mpjpe = rows.iter().map(|r| r.mpjpe_mm).sum::<f64>() / n;
    let max_mpjpe = rows.iter().map(|r| r.mpjpe_mm).fold(0.0, f64::max);
    let mut csv = String::from("take,frames,pck_150,mpjpe_mm,pa_mpjpe_mm,evals_per_frame\n");
    for r in &rows {
        csv += &format!(
            "{},{},{:.4},{:.2},{:.2},{}\n",
            r.take,
            r.frames,
            r.pck_150,
            r.mpjpe_mm,
            r.pa_mpjpe_mm,
            r.evals_per_frame
                .map_or(String::new(), |v| format!("{v:.1}"))
        );
    }
    std::fs::write(dir.join("eval.csv"), csv)?;
    std::fs::write(dir.join("eval.svg"), batch_svg(&rows, mean_pck, min_pck))?;
    if json {
        println!(
            "{}",
            serde_json::json!({
                "takes": rows,
                "mean_pck_150": mean_pck,
                "min_pck_150": min_pck,
                "mean_mpjpe_mm": mean_mpjpe,
                "max_mpjpe_mm": max_mpjpe,
            })
        );
        return Ok(());
    }
    println!(
        "{:<24} {:>7} {:>9} {:>10}",
        "take", "frames", "PCK@150", "MPJPE mm"
    );
    for r in &rows {
        println!(
            "{:<24} {:>7} {:>8.1}% {:>10.1}",
            r.take,
            r.frames,
            r.pck_150 * 100.0,
            r.mpjpe_mm
        );
    }
    println!(
        "\n{} takes: PCK@150 mean {:.2} %, minimum {:.2} %; MPJPE mean {:.1} mm, worst {:.1} mm",
        rows.len(),
        mean_pck * 100.0,
        min_pck * 100.0,
        mean_mpjpe,
        max_mpjpe
    );
    println!(
        "wrote {} and {}",
        dir.join("eval.csv").display(),
        dir.join("eval.svg").display()
    );
    Ok(())
}

/// Bar chart of per-take PCK@150 (bars) and MPJPE (dots, right axis), with the mean and minimum.
fn batch_svg(rows: &[BatchRow], mean_pck: f64, min_pck: f64) -> String {
    let (w, h, left, top, bottom) = (1000.0, 420.0, 60.0, 40.0, 360.0);
    let n = rows.len().max(1) as f64;
    let bar = (w - 2.0 * left) / n;
    let max_mm = rows.iter().map(|r| r.mpjpe_mm).fold(50.0, f64::max);
    let y_pck = |p: f64| bottom - (bottom - top) * p;
    let y_mm = |m: f64| bottom - (bottom - top) * (m / max_mm);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{left}\" y=\"24\" font-size=\"15\">Per-take PCK@150 mm (bars, left axis) and MPJPE (dots, right axis): mean PCK {:.2} %, minimum {:.2} %</text>\n",
        mean_pck * 100.0,
        min_pck * 100.0
    );
    for k in 0..=4 {
        let p = k as f64 / 4.0;
        s += &format!(
            "<line x1=\"{left}\" x2=\"{}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{:.0}%</text><text x=\"{}\" y=\"{:.1}\">{:.0} mm</text>\n",
            w - left,
            left - 6.0,
            y_pck(p) + 4.0,
            p * 100.0,
            w - left + 6.0,
            y_pck(p) + 4.0,
            p * max_mm,
            y = y_pck(p)
        );
    }
    for (i, r) in rows.iter().enumerate() {
        let x = left + i as f64 * bar;
        s += &format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#4c78a8\"><title>{}: PCK@150 {:.1} %, MPJPE {:.1} mm</title></rect>\n<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"2.5\" fill=\"#e45756\"/>\n",
            x + 0.1 * bar,
            y_pck(r.pck_150),
            0.8 * bar,
            bottom - y_pck(r.pck_150),
            r.take,
            r.pck_150 * 100.0,
            r.mpjpe_mm,
            x + 0.5 * bar,
            y_mm(r.mpjpe_mm)
        );
    }
    s += &format!(
        "<line x1=\"{left}\" x2=\"{}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#222\" stroke-dasharray=\"4 3\"/>\n<text x=\"{left}\" y=\"{}\">{} takes</text>\n</svg>\n",
        w - left,
        y_pck(0.95),
        y_pck(0.95),
        bottom + 24.0,
        rows.len()
    );
    s
}

//! `orchesis eval` (and, beside it, synthetic capture): compares an estimated motion with ground
//! truth and prints the field's metrics, without a server.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use motion::{Motion, MotionData};

use crate::config::{EvalArgs, SynthArgs};
use crate::motion_cli::read_file;

/// `orchesis eval --estimate E --truth T [--json] [--plot FILE.svg]`.
pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    if let Some(dir) = &args.batch {
        return crate::estimate_cli::eval_batch(dir, args.no_adapt, args.json);
    }
    let (Some(estimate_path), Some(truth_path)) = (&args.estimate, &args.truth) else {
        anyhow::bail!("give --estimate and --truth, or --batch DIR");
    };
    let (_, estimate) = read_file(estimate_path, None)?;
    let (_, truth) = read_file(truth_path, None)?;
    let e = pose::eval::evaluate_motions(&estimate.motion, &truth.motion).with_context(|| {
        format!(
            "comparing {} with {}",
            estimate_path.display(),
            truth_path.display()
        )
    })?;
    if let Some(path) = &args.plot {
        std::fs::write(path, pose::eval::plot_svg(&e, truth.motion.fps))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer(&mut out, &e)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "{} frames, 15 HumanEva joints\nMPJPE     {:8.1} mm (± {:.1} over frames)\nPA-MPJPE  {:8.1} mm\nPCK@50    {:8.1} %\nPCK@100   {:8.1} %\nPCK@150   {:8.1} %",
        e.frames,
        e.mpjpe_mm,
        e.mpjpe_std_mm,
        e.pa_mpjpe_mm,
        e.pck_50 * 100.0,
        e.pck_100 * 100.0,
        e.pck_150 * 100.0
    )?;
    if e.missing > 0 {
        writeln!(out, "missing   {:8} joint samples", e.missing)?;
    }
    writeln!(out, "\n{:<16} {:>10} {:>9}", "joint", "MPJPE mm", "PCK@150")?;
    for j in &e.per_joint {
        writeln!(
            out,
            "{:<16} {:>10.1} {:>8.1}%",
            j.joint,
            j.mpjpe_mm,
            j.pck_150 * 100.0
        )?;
    }
    Ok(())
}
/// `orchesis synth`: films a synthetic take into a take directory (see the README's "Synthetic
/// capture"): `take.json`, `calibration.toml` (Pose2Sim), per camera a PNG sequence or an H.264
/// MP4 and a clean background plate, optionally OpenPose BODY_25 keypoints, and `truth.json`.
pub fn synth(args: SynthArgs) -> anyhow::Result<()> {
    let out = synth_take(args)?;
    println!("{}", out.display());
    Ok(())
}

/// Films the take [`synth`] describes and returns its directory, printing nothing on stdout
/// (progress goes to stderr), for callers that speak JSON there, such as `bench estimate`.
pub fn synth_take(args: SynthArgs) -> anyhow::Result<std::path::PathBuf> {
    use rayon::prelude::*;
    let (width, height) = parse_size(&args.size)?;
    anyhow::ensure!(
        (1..=64).contains(&args.cameras),
        "--cameras must be 1–64, got {}",
        args.cameras
    );
    anyhow::ensure!(
        args.fps.is_finite() && args.fps > 0.0 && args.fps <= 1000.0,
        "--fps must be a positive rate up to 1000, got {}",
        args.fps
    );
    anyhow::ensure!(
        args.noise.is_finite() && (0.0..=64.0).contains(&args.noise),
        "--noise is a standard deviation in 8-bit levels, 0–64; got {}",
        args.noise
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.keypoint_dropout),
        "--keypoint-dropout is a share in 0–1, got {}",
        args.keypoint_dropout
    );
    anyhow::ensure!(
        args.keypoint_noise_px.is_finite() && args.keypoint_noise_px >= 0.0,
        "--keypoint-noise-px must be ≥ 0, got {}",
        args.keypoint_noise_px
    );
    if args.video {
        anyhow::ensure!(
            width % 2 == 0 && height % 2 == 0,
            "--video needs an even width and height (H.264 4:2:0), got {width}x{height}"
        );
    }
    let (proportions, motion, source_name) = synth_motion(&args)?;
    let frames = args
        .frames
        .unwrap_or_else(|| (motion.duration_secs() * args.fps).round().max(1.0) as usize);
    anyhow::ensure!(frames > 0, "--frames must be at least 1");
    let body = pose::body::BodyModel::new(&proportions)
        .map_err(|e| anyhow::anyhow!("building the body: {e}"))?;
    // The ring looks at the performer's chest height.
    let target = nalgebra::Point3::new(0.0, 0.0, 0.55 * proportions.height_m);
    let cameras = vision::ring(
        args.cameras,
        args.rig_radius,
        args.rig_height,
        target,
        width,
        height,
        args.fov,
    )
    .map_err(|e| anyhow::anyhow!("placing the cameras: {e}"))?;
    let scene = pose::scene::Scene::new(
        body,
        cameras,
        pose::scene::SceneOptions {
            noise_levels: args.noise,
            occluder: !args.no_occluder,
            seed: args.seed,
            ..pose::scene::SceneOptions::default()
        },
    )
    .map_err(|e| anyhow::anyhow!("setting up the studio: {e}"))?;
    // The truth is the body's own motion at the take's rate, frame for frame.
    let truth = resample(&motion, args.fps, frames);
    let skeleton = truth.skeleton.clone();
    let poses: Vec<Vec<nalgebra::Isometry3<f64>>> = (0..frames)
        .map(|f| {
            skeleton.forward_kinematics(truth.channels(f).expect("channel data at every frame"))
        })
        .collect();

    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let names: Vec<String> = scene.cameras().iter().map(|c| c.name.clone()).collect();
    let calibration: Vec<formats::calibration::Camera> = scene
        .cameras()
        .iter()
        .map(vision::Camera::to_calibration)
        .collect();
    write_text(
        &out.join("calibration.toml"),
        &formats::calibration::write_pose2sim_toml(&calibration),
    )?;
    {
        let path = out.join("truth.json");
        let file =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        formats::json::write(std::io::BufWriter::new(file), &truth)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let progress = std::sync::atomic::AtomicUsize::new(0);
    let total = frames * names.len();
    let step = (total / 20).max(1);
    // Cameras render in parallel; every image is a pure function of (seed, camera, frame), so the
    // order in which threads finish changes no byte.
    (0..names.len())
        .into_par_iter()
        .try_for_each(|c| -> anyhow::Result<()> {
            let name = &names[c];
            write_png(
                &out.join(format!("{name}_background.png")),
                &scene.background(c),
            )?;
            let mut video = if args.video {
                let path = out.join(format!("{name}.mp4"));
                let file = std::fs::File::create(&path)
                    .with_context(|| format!("creating {}", path.display()))?;
                Some(
                    media::Mp4H264Writer::new(
                        std::io::BufWriter::new(file),
                        width,
                        height,
                        fps_rational(args.fps)?,
                    )
                    .with_context(|| format!("starting {}", path.display()))?,
                )
            } else {
                std::fs::create_dir_all(out.join(name))?;
                None
            };
            if args.keypoints {
                std::fs::create_dir_all(out.join(format!("{name}_keypoints")))?;
            }
            for (f, pose) in poses.iter().enumerate() {
                let img = scene.render(c, pose, f as u64)?;
                match &mut video {
                    Some(v) => v.push_rgb(img.data())?,
                    None => write_png(&out.join(name).join(format!("{f:06}.png")), &img)?,
                }
                if args.keypoints {
                    let points = scene.keypoints(
                        c,
                        pose,
                        f as u64,
                        args.keypoint_noise_px,
                        args.keypoint_dropout,
                    )?;
                    let path = out
                        .join(format!("{name}_keypoints"))
                        .join(format!("{f:06}_keypoints.json"));
                    write_text(&path, &openpose_json(&points))?;
                }
                let done = progress.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                if done.is_multiple_of(step) || done == total {
                    eprintln!("synth: {done}/{total} images ({}%)", done * 100 / total);
                }
            }
            if let Some(v) = video {
                v.finish()?;
            }
            Ok(())
        })?;
    let take = serde_json::json!({
        "fps": args.fps,
        "frames": frames,
        "calibration": "calibration.toml",
        "truth": "truth.json",
        "cameras": names.iter().map(|name| {
            let mut cam = serde_json::json!({ "name": name, "background": format!("{name}_background.png") });
            if args.video {
                cam["video"] = format!("{name}.mp4").into();
            } else {
                cam["images"] = name.clone().into();
            }
            if args.keypoints {
                cam["keypoints"] = format!("{name}_keypoints").into();
                cam["keypoint_format"] = "body_25".into();
            }
            cam
        }).collect::<Vec<_>>(),
        "generator": {
            "tool": concat!("orchesis ", env!("CARGO_PKG_VERSION")),
            "motion": source_name,
            "seed": args.seed,
            "noise": args.noise,
            "size": [width, height],
            "proportions": proportions,
        },
    });
    write_text(
        &out.join("take.json"),
        &(serde_json::to_string_pretty(&take)? + "\n"),
    )?;
    Ok(out.clone())
}

/// The body's proportions and motion, and a name for the take's notes.
fn synth_motion(args: &SynthArgs) -> anyhow::Result<(pose::Proportions, Motion, String)> {
    if let Some(path) = &args.motion {
        let (_, imported) = read_file(path, None)?;
        let (p, mut m) = pose::retarget::retarget(&imported.motion)
            .with_context(|| format!("putting {} on the body", path.display()))?;
        pose::retarget::centre_on_floor(&mut m);
        return Ok((p, m, path.display().to_string()));
    }
    let mut phrases = Vec::new();
    for name in &args.phrases {
        let Some(p) = pose::phrases::Phrase::parse(name.trim()) else {
            let known: Vec<&str> = pose::phrases::Phrase::ALL
                .iter()
                .map(|p| p.name())
                .collect();
            anyhow::bail!(
                "unknown phrase {name:?}; the phrases are {}",
                known.join(", ")
            );
        };
        phrases.push(p);
    }
    anyhow::ensure!(!phrases.is_empty(), "--phrase names no phrase");
    let mut proportions = pose::Proportions::from_height(args.body_height);
    proportions.girth = args.girth;
    proportions
        .validate()
        .map_err(|e| anyhow::anyhow!("--body-height/--girth: {e}"))?;
    // Sample the phrases finely; `resample` picks the take's frames from this.
    let m = pose::phrases::phrase_motion(
        &phrases,
        &pose::phrases::Variation {
            amplitude: args.amplitude,
            tempo: args.tempo,
            mirror: args.mirror,
            facing_deg: args.facing,
        },
        &proportions,
        args.fps,
        args.frames,
    );
    Ok((proportions, m, args.phrases.join(",")))
}

/// The motion at `fps` for `frames` frames: each frame takes the source frame nearest in time
/// (holding the last one past the end).
fn resample(m: &Motion, fps: f64, frames: usize) -> Motion {
    let n = m.skeleton.channel_count();
    let last = m.frame_count().saturating_sub(1);
    let mut values = Vec::with_capacity(frames * n);
    for f in 0..frames {
        let src = ((f as f64 / fps * m.fps).round() as usize).min(last);
        values.extend_from_slice(m.channels(src).expect("a channel motion"));
    }
    Motion::new(
        m.skeleton.clone(),
        fps,
        m.source,
        MotionData::Channels { values },
    )
    .expect("same skeleton, whole frames")
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let parsed = s
        .split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse::<u32>().ok()?, h.trim().parse::<u32>().ok()?)));
    match parsed {
        Some((w, h)) if (16..=4096).contains(&w) && (16..=4096).contains(&h) => Ok((w, h)),
        _ => {
            anyhow::bail!("--size must be WIDTHxHEIGHT with each 16–4096, e.g. 640x480; got {s:?}")
        }
    }
}

/// The exact rational of a frame rate: whole rates as n/1, NTSC rates as n·1000/1001.
/// The exact rational rate of `fps`: whole rates, NTSC's `N·1000/1001`, else millihertz.
pub(crate) fn fps_rational(fps: f64) -> anyhow::Result<media::Fps> {
    let whole = fps.round();
    let ntsc = (fps * 1.001).round();
    let r = if (fps - whole).abs() < 1e-9 {
        media::Fps::new(whole as u64, 1)
    } else if (fps - ntsc / 1.001).abs() < 1e-6 {
        media::Fps::new(ntsc as u64 * 1000, 1001)
    } else {
        media::Fps::new((fps * 1000.0).round() as u64, 1000)
    };
    r.map_err(|e| anyhow::anyhow!("frame rate {fps}: {e}"))
}

/// One OpenPose frame file with one person.
fn openpose_json(points: &[[f64; 3]]) -> String {
    let flat: Vec<f64> = points
        .iter()
        .flat_map(|p| [round3(p[0]), round3(p[1]), round3(p[2])])
        .collect();
    let doc = serde_json::json!({
        "version": 1.3,
        "people": [{
            "person_id": [-1],
            "pose_keypoints_2d": flat,
            "face_keypoints_2d": [],
            "hand_left_keypoints_2d": [],
            "hand_right_keypoints_2d": [],
            "pose_keypoints_3d": [],
            "face_keypoints_3d": [],
            "hand_left_keypoints_3d": [],
            "hand_right_keypoints_3d": []
        }]
    });
    doc.to_string() + "\n"
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn write_png(path: &Path, img: &vision::raster::RgbImage) -> anyhow::Result<()> {
    use image::ImageEncoder;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(
        img.data(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    )
    .with_context(|| format!("writing {}", path.display()))
}

//! `orchesis bench estimate`: the whole markerless pipeline on a synthetic take — 4 cameras at
//! 640×480 filmed by `orchesis synth` (patterned clothes, shadows, sensor noise, a pillar), read
//! back from PNG, silhouettes and edges extracted, the hull carved, and the body tracked — once
//! with the adaptive filter and once with the classic fixed one.
//!
//! `frames_per_s` is frames over the wall-clock time of the whole estimate (decoding and
//! observations included); `ms_per_eval` is tracking time over cost evaluations (with the
//! machine's cores evaluating particles in parallel); `mpjpe_mm` is against the take's truth.

use clap::Parser;

use super::{Record, time_runs};
use crate::config::{Cli, Command};
use crate::estimate_cli::{Settings, estimate_take, load_take};

const SUITE: &str = "estimate";

/// Films the take, then times both filters on it; `quick` films fewer frames and runs once.
pub fn run(quick: bool) -> anyhow::Result<Vec<Record>> {
    let frames = if quick { 4 } else { 60 };
    let runs = if quick { 1 } else { 3 };
    let dir = tempfile::tempdir()?;
    let take_dir = dir.path().join("take");
    let cli = Cli::try_parse_from([
        "orchesis",
        "synth",
        "--out",
        take_dir.to_str().expect("a UTF-8 temp path"),
        "--phrase",
        "port-de-bras",
        "--cameras",
        "4",
        "--size",
        "640x480",
        "--fps",
        "30",
        "--frames",
        &frames.to_string(),
        "--seed",
        "7",
    ])?;
    let Command::Synth(args) = cli.command else {
        unreachable!("parsed a synth command")
    };
    crate::pose_cli::synth_take(args)?;
    let take = load_take(&take_dir, None)?;
    let (_, truth) = crate::motion_cli::read_file(&take_dir.join("truth.json"), None)?;
    let mut out = Vec::new();
    for (case, adaptive) in [
        ("estimate_4x640x480_adaptive", true),
        ("estimate_4x640x480_fixed", false),
    ] {
        let settings = Settings {
            tracker: pose::estimate::TrackerOptions {
                adaptive,
                ..Default::default()
            },
            downscale: None,
            body_height: None,
            girth: None,
            max_frames: None,
            smoothing_frames: pose::estimate::SMOOTHING_FRAMES,
            progress: false,
            debug_dir: None,
        };
        let mut last = None;
        let t = time_runs(runs, || {
            let r = estimate_take(&take, &settings);
            let ok = r.is_ok();
            last = Some(r);
            ok
        });
        let est = last.expect("at least one run")?;
        let evals: usize = est.frames.iter().map(|f| f.evaluations).sum();
        let n = est.frames.len() as f64;
        let e = pose::eval::evaluate_motions(&est.motion, &truth.motion)?;
        out.push(
            Record::new(SUITE, case, t)
                .with("frames", est.frames.len())
                .with("frames_per_s", n / (t.median_ms / 1e3))
                .with("evals_per_frame", evals as f64 / n)
                .with("ms_per_eval", est.seconds.1 * 1e3 / evals.max(1) as f64)
                .with("observe_ms_per_frame", est.seconds.0 * 1e3 / n)
                .with("track_ms_per_frame", est.seconds.1 * 1e3 / n)
                .with("mpjpe_mm", e.mpjpe_mm)
                .with("pck_150", e.pck_150)
                .with("threads", rayon::current_num_threads()),
        );
    }
    Ok(out)
}

//! `orchesis bench formats`: BVH parse, C3D parse and MCAP write throughput on generated takes.
//!
//! Inputs are generated in memory before timing (the synthetic 31-joint humanoid of
//! `formats::synth`), so the figures measure parsing and writing, not the disk. `mb_per_s` is
//! wall-clock (median run); `cpu_mb_per_s` divides by the thread's on-CPU time instead, which is the
//! one-core figure when the machine is shared.

use std::io::Cursor;

use super::{Record, time_runs};

fn mb_per_s(bytes: usize, median_ms: f64) -> f64 {
    bytes as f64 / 1e6 / (median_ms / 1e3)
}

/// Nanoseconds this thread has spent on a CPU (Linux `schedstat`), to report throughput per
/// core-second when the machine is shared and wall-clock time includes waiting for a core.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Times `f` like [`time_runs`] and also returns the mean CPU seconds per run (warm-up included).
fn timed<T>(runs: usize, f: impl FnMut() -> T) -> (super::Timing, Option<f64>) {
    let before = thread_cpu_ns();
    let timing = time_runs(runs, f);
    let cpu_secs = match (before, thread_cpu_ns()) {
        (Some(a), Some(b)) if b > a => Some((b - a) as f64 / 1e9 / (timing.runs + 1) as f64),
        _ => None,
    };
    (timing, cpu_secs)
}

/// MB per CPU-second, when the CPU time is known.
fn cpu_mb_per_s(bytes: usize, cpu_secs: Option<f64>) -> Option<f64> {
    cpu_secs.map(|s| bytes as f64 / 1e6 / s)
}

/// Runs the suite; `quick` uses smaller inputs and fewer runs.
pub fn run(quick: bool) -> Vec<Record> {
    let runs = if quick { 2 } else { 5 };
    let mut out = Vec::new();

    // BVH: a long humanoid take (81 channels per frame).
    let frames = if quick { 5_000 } else { 60_000 };
    let take = ::formats::synth::humanoid_take(frames, 120.0);
    let mut bvh = Vec::new();
    if let Err(e) = ::formats::bvh::write(&mut bvh, &take) {
        panic!("bench input: BVH write failed: {e}");
    }
    let opts = ::formats::bvh::BvhOptions {
        metres_per_unit: Some(0.01),
        ..Default::default()
    };
    let (timing, cpu) = timed(runs, || {
        ::formats::bvh::read_with(bvh.as_slice(), &opts).map(|i| i.motion.frame_count())
    });
    out.push(
        Record::new("formats", "bvh_parse", timing)
            .with("cpu_mb_per_s", cpu_mb_per_s(bvh.len(), cpu))
            .with("mb_per_s", mb_per_s(bvh.len(), timing.median_ms))
            .with("bytes", bvh.len())
            .with("frames", frames)
            .with("channels", take.skeleton.channel_count()),
    );

    // C3D: 60 markers at 120 Hz, float storage, 16 analog channels at 10 samples per frame.
    let frames = if quick { 5_000 } else { 60_000 };
    let markers = 60;
    let channels = 16;
    let spf = 10;
    let positions = (0..frames * markers)
        .map(|i| {
            let t = i as f32 * 0.001;
            [
                1000.0 * t.sin(),
                800.0 * t.cos(),
                900.0 + 50.0 * (3.0 * t).sin(),
            ]
        })
        .collect();
    let spec = ::formats::c3d::C3dSpec {
        processor: ::formats::c3d::Processor::Intel,
        float_storage: true,
        scale: 0.1,
        rate: 120.0,
        labels: (0..markers).map(|i| format!("M{i:02}")).collect(),
        units: "mm".into(),
        positions,
        analog: Some(::formats::c3d::AnalogSpec {
            labels: (0..channels).map(|i| format!("A{i}")).collect(),
            samples_per_frame: spf,
            values: (0..frames * spf * channels)
                .map(|i| (i % 1000) as f32 * 0.01)
                .collect(),
            scale: vec![1.0; channels],
        }),
        events: vec![],
    };
    let mut c3d = Vec::new();
    if let Err(e) = ::formats::c3d::write(&mut c3d, &spec) {
        panic!("bench input: C3D write failed: {e}");
    }
    let (timing, cpu) = timed(runs, || {
        ::formats::c3d::read(c3d.as_slice()).map(|c| c.motion.frame_count())
    });
    out.push(
        Record::new("formats", "c3d_parse", timing)
            .with("cpu_mb_per_s", cpu_mb_per_s(c3d.len(), cpu))
            .with("mb_per_s", mb_per_s(c3d.len(), timing.median_ms))
            .with("bytes", c3d.len())
            .with("frames", frames)
            .with("markers", markers)
            .with("analog_channels", channels),
    );

    // MCAP: a 10-minute 120 fps 31-joint take (one minute when quick), zstd level 1, in memory.
    let frames = if quick { 7_200 } else { 72_000 };
    let take = ::formats::synth::humanoid_take(frames, 120.0);
    let opts = ::formats::mcap_export::McapOptions::default();
    let mut last = (0u64, 0usize);
    let (timing, cpu) = timed(runs, || {
        let mut file = Cursor::new(Vec::with_capacity(64 << 20));
        match ::formats::mcap_export::write(&mut file, &take, &opts) {
            Ok(stats) => last = (stats.payload_bytes, file.get_ref().len()),
            Err(e) => panic!("MCAP write failed: {e}"),
        }
    });
    let (payload, file_bytes) = last;
    out.push(
        Record::new("formats", "mcap_write", timing)
            .with("mb_per_s", mb_per_s(payload as usize, timing.median_ms))
            .with("cpu_mb_per_s", cpu_mb_per_s(payload as usize, cpu))
            .with("file_mb_per_s", mb_per_s(file_bytes, timing.median_ms))
            .with("payload_bytes", payload)
            .with("file_bytes", file_bytes)
            .with("frames", frames)
            .with("joints", take.skeleton.len()),
    );
    out
}

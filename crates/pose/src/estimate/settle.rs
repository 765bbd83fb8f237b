//! What the tracked frames become once all of them are in: the motion to keep.
//!
//! The tracker reports each frame as it goes, so what it reported before a rival took over is
//! the wrong facing's; those frames are replaced by the rival's path ([`FrameEstimate::revises`]).
//! Then every channel is smoothed over time by a small Gaussian, within each run of frames tracked
//! on from one initialisation (a re-initialisation may jump, and nothing is blended across it).
//! A search's draws scatter each frame's estimate about the pose, and the scatter of neighbouring
//! frames is independent while the dancer's motion is not: on the held-out takes (4 cameras,
//! tracker seeds 1–4) a σ of 1.2 frames took the mean MPJPE from 40.0 to 38.1 mm, 1.5 gave
//! 38.1, 2 gave 38.8 and 3 gave 42.0 (fast movement blurred). Channels are Euler angles and
//! positions; within a run they come from parameters that move continuously (the facing is not
//! wrapped), so averaging them channel by channel is sound.

use super::FrameEstimate;

/// The default σ of [`settle`], in frames.
pub const SMOOTHING_FRAMES: f64 = 1.2;

/// The largest σ the CLI and the estimate job accept, in frames (a wider kernel only blurs).
pub const MAX_SMOOTHING_FRAMES: f64 = 10.0;

/// The channel frames of `frames` (a whole estimation, in order): revisions applied, then
/// smoothed by a Gaussian of `sigma_frames` (0: not smoothed) within each run from one
/// initialisation. A revision reaching before the frame it was initialised at (which the tracker
/// never writes) is ignored.
pub fn settle(frames: &[FrameEstimate], sigma_frames: f64) -> Vec<Vec<f64>> {
    let mut channels: Vec<Vec<f64>> = frames.iter().map(|f| f.channels.clone()).collect();
    // Runs: the index of the frame each frame's run started at.
    let mut run_start = vec![0; frames.len()];
    let mut start = 0;
    for (t, f) in frames.iter().enumerate() {
        if f.initialised {
            start = t;
        }
        run_start[t] = start;
        if let Some(first) = t.checked_sub(f.revises.len())
            && first >= start
        {
            for (slot, revised) in channels[first..t].iter_mut().zip(&f.revises) {
                slot.clone_from(revised);
            }
        }
    }
    if sigma_frames.is_nan() || sigma_frames <= 0.0 || frames.len() < 2 {
        return channels;
    }
    let radius = (3.0 * sigma_frames).ceil() as usize;
    let weights: Vec<f64> = (0..=radius)
        .map(|k| (-0.5 * (k as f64 / sigma_frames).powi(2)).exp())
        .collect();
    (0..channels.len())
        .map(|t| {
            let lo = t.saturating_sub(radius).max(run_start[t]);
            let hi = (t + radius).min(channels.len() - 1);
            let mut sum = vec![0.0; channels[t].len()];
            let mut total = 0.0;
            for (u, frame) in channels.iter().enumerate().take(hi + 1).skip(lo) {
                if run_start[u] != run_start[t] || frame.len() != sum.len() {
                    continue;
                }
                let w = weights[t.abs_diff(u)];
                total += w;
                for (s, v) in sum.iter_mut().zip(frame) {
                    *s += w * v;
                }
            }
            sum.iter().map(|s| s / total).collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::cost::Terms;

    fn frame(channels: Vec<f64>, initialised: bool) -> FrameEstimate {
        FrameEstimate {
            channels,
            confidence: Vec::new(),
            evaluations: 0,
            terms: Terms::default(),
            cost: 0.0,
            initialised,
            revises: Vec::new(),
        }
    }

    #[test]
    fn smoothing_keeps_a_straight_line_and_evens_out_scatter() {
        // A steady change stays as it is away from the ends (the kernel is symmetric)…
        let line: Vec<_> = (0..20)
            .map(|t| frame(vec![t as f64, 2.0 * t as f64], t == 0))
            .collect();
        let settled = settle(&line, 1.2);
        for (t, c) in settled.iter().enumerate().skip(4).take(12) {
            assert!((c[0] - t as f64).abs() < 1e-9 && (c[1] - 2.0 * t as f64).abs() < 1e-9);
        }
        // …and alternating scatter about a constant shrinks to a fraction.
        let scatter: Vec<_> = (0..20)
            .map(|t| frame(vec![if t % 2 == 0 { 1.0 } else { -1.0 }], t == 0))
            .collect();
        let settled = settle(&scatter, 1.2);
        for c in &settled[4..16] {
            assert!(c[0].abs() < 0.1, "{}", c[0]);
        }
        // σ 0 leaves every frame as tracked.
        let raw = settle(&scatter, 0.0);
        assert!(raw.iter().zip(&scatter).all(|(a, b)| *a == b.channels));
    }

    #[test]
    fn nothing_is_blended_across_a_reinitialisation() {
        let frames: Vec<_> = (0..10)
            .map(|t| frame(vec![if t < 5 { 0.0 } else { 100.0 }], t == 0 || t == 5))
            .collect();
        let settled = settle(&frames, 2.0);
        for (t, c) in settled.iter().enumerate() {
            let run = if t < 5 { 0.0 } else { 100.0 };
            assert!((c[0] - run).abs() < 1e-9, "frame {t}: {}", c[0]);
        }
    }

    #[test]
    fn a_takeover_revises_the_frames_since_the_initialisation() {
        let mut frames: Vec<_> = (0..6).map(|t| frame(vec![0.0], t == 0)).collect();
        // The rival took over at frame 3, with its path for frames 0–2.
        frames[3].channels = vec![180.0];
        frames[3].revises = vec![vec![180.0]; 3];
        frames[4].channels = vec![180.0];
        frames[5].channels = vec![180.0];
        let settled = settle(&frames, 0.0);
        assert!(settled.iter().all(|c| c[0] == 180.0), "{settled:?}");
        // One that would reach before its run's initialisation is not applied.
        let mut frames: Vec<_> = (0..4).map(|t| frame(vec![0.0], t == 0 || t == 2)).collect();
        frames[3].revises = vec![vec![9.0]; 2];
        let settled = settle(&frames, 0.0);
        assert!(settled.iter().all(|c| c[0] == 0.0), "{settled:?}");
    }
}

//! Evaluation of an estimated motion against ground truth, as the field reports it (HumanEva,
//! Sigal, Balan & Black 2010): the 15 HumanEva joints, MPJPE in millimetres without alignment, the
//! Procrustes-aligned variant (per frame, rotation, translation and scale, Umeyama 1991), and PCK
//! at 50, 100 and 150 mm; per joint and per frame. An SVG chart draws the error over time.
//!
//! A joint the estimate lacks in a frame (NaN) counts as a miss for PCK and is left out of the
//! mean errors (reported as `missing`); frames where the truth lacks a joint leave that joint out.

use motion::{HUMANEVA_15, JointNaming, Motion};
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Why two motions cannot be compared.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The motion lacks some of the 15 joints under every naming convention we know.
    #[error("the {which} motion lacks the HumanEva joints {missing:?}")]
    MissingJoints {
        /// `estimate` or `truth`.
        which: &'static str,
        /// Names of the canonical joints not found.
        missing: Vec<&'static str>,
    },
    /// Frame counts or rates differ.
    #[error(
        "the estimate has {estimate_frames} frames at {estimate_fps} fps, the truth {truth_frames} at {truth_fps} fps; they must match"
    )]
    Mismatch {
        /// Frames of the estimate.
        estimate_frames: usize,
        /// Rate of the estimate.
        estimate_fps: f64,
        /// Frames of the truth.
        truth_frames: usize,
        /// Rate of the truth.
        truth_fps: f64,
    },
    /// A motion has no frames.
    #[error("the {0} motion has no frames")]
    Empty(&'static str),
}

/// Positions of the 15 HumanEva joints in one frame, world metres; `None` where missing.
pub type Frame15 = [Option<Vector3<f64>>; 15];

/// The metrics of one joint over the whole sequence.
#[derive(Debug, Clone, Serialize)]
pub struct JointMetrics {
    /// Canonical name of the joint.
    pub joint: &'static str,
    /// Mean error, millimetres.
    pub mpjpe_mm: f64,
    /// Share of frames within 150 mm.
    pub pck_150: f64,
    /// Frames where the estimate lacks the joint.
    pub missing: usize,
}

/// The result of [`evaluate`].
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Frames compared.
    pub frames: usize,
    /// Mean per-joint position error over all joints and frames, millimetres.
    pub mpjpe_mm: f64,
    /// Standard deviation over frames of the per-frame MPJPE, millimetres.
    pub mpjpe_std_mm: f64,
    /// MPJPE after a per-frame similarity (Procrustes) alignment, millimetres.
    pub pa_mpjpe_mm: f64,
    /// Share of joint samples within 50 mm.
    pub pck_50: f64,
    /// Share of joint samples within 100 mm.
    pub pck_100: f64,
    /// Share of joint samples within 150 mm.
    pub pck_150: f64,
    /// Joint samples the estimate lacks.
    pub missing: usize,
    /// The same per joint, in HumanEva order.
    pub per_joint: Vec<JointMetrics>,
    /// MPJPE of each frame, millimetres.
    pub per_frame_mm: Vec<f64>,
    /// Error of each joint in each frame, millimetres (NaN where missing), frame-major.
    #[serde(skip)]
    pub per_frame_joint_mm: Vec<[f64; 15]>,
}

/// Finds the 15 HumanEva joints in a motion's skeleton: by the naming convention its names fit
/// best, then by index for the detector layouts, then by canonical snake_case names.
pub fn humaneva_joints(motion: &Motion, which: &'static str) -> Result<[usize; 15], EvalError> {
    let sk = &motion.skeleton;
    let names: Vec<&str> = sk.joints().iter().map(|j| j.name.as_str()).collect();
    let mut conventions: Vec<JointNaming> = JointNaming::guess(names.iter().copied())
        .into_iter()
        .collect();
    conventions.extend([
        JointNaming::HumanEva15,
        JointNaming::Halpe26,
        JointNaming::Body25,
        JointNaming::Cmu,
        JointNaming::Mixamo,
        JointNaming::Lafan1,
        JointNaming::KinectV2,
    ]);
    let mut best: Option<[Option<usize>; 15]> = None;
    for naming in conventions {
        let idx = motion::humaneva_indices(sk, naming);
        if best.is_none_or(|b| count(&idx) > count(&b)) {
            best = Some(idx);
        }
    }
    // Canonical names themselves (`left_knee`), as the estimator writes them.
    let by_name: [Option<usize>; 15] =
        HUMANEVA_15.map(|c| names.iter().position(|n| n.eq_ignore_ascii_case(c.name())));
    let best = match best {
        Some(b) if count(&b) >= count(&by_name) => b,
        _ => by_name,
    };
    let missing: Vec<&'static str> = HUMANEVA_15
        .iter()
        .zip(&best)
        .filter(|(_, i)| i.is_none())
        .map(|(c, _)| c.name())
        .collect();
    if !missing.is_empty() {
        return Err(EvalError::MissingJoints { which, missing });
    }
    Ok(best.map(|i| i.unwrap_or_default()))
}

fn count(idx: &[Option<usize>; 15]) -> usize {
    idx.iter().filter(|i| i.is_some()).count()
}

/// The 15 HumanEva joints of every frame of `motion`, world metres.
pub fn humaneva_track(motion: &Motion, which: &'static str) -> Result<Vec<Frame15>, EvalError> {
    let idx = humaneva_joints(motion, which)?;
    let frames = motion.frame_count();
    if frames == 0 {
        return Err(EvalError::Empty(which));
    }
    Ok((0..frames)
        .map(|f| {
            let w = motion
                .world_positions(f)
                .expect("frame index is within the motion");
            idx.map(|i| Some(w[i]).filter(|p| p.iter().all(|c| c.is_finite())))
        })
        .collect())
}

/// Compares two motions frame by frame (same rate and frame count).
pub fn evaluate_motions(estimate: &Motion, truth: &Motion) -> Result<Evaluation, EvalError> {
    let (ef, tf) = (estimate.frame_count(), truth.frame_count());
    if ef != tf || (estimate.fps - truth.fps).abs() > 1e-6 * truth.fps {
        return Err(EvalError::Mismatch {
            estimate_frames: ef,
            estimate_fps: estimate.fps,
            truth_frames: tf,
            truth_fps: truth.fps,
        });
    }
    let e = humaneva_track(estimate, "estimate")?;
    let t = humaneva_track(truth, "truth")?;
    Ok(evaluate(&e, &t))
}

/// The metrics of `estimate` against `truth` (equal lengths; the shorter one bounds the frames).
pub fn evaluate(estimate: &[Frame15], truth: &[Frame15]) -> Evaluation {
    let frames = estimate.len().min(truth.len());
    let mut per_frame_joint_mm = Vec::with_capacity(frames);
    let mut per_frame_mm = Vec::with_capacity(frames);
    let mut pa_sum = 0.0;
    let mut pa_n = 0usize;
    let mut within = [0usize; 3];
    let mut samples = 0usize;
    let mut missing = 0usize;
    let mut joint_sum = [0.0f64; 15];
    let mut joint_n = [0usize; 15];
    let mut joint_pck = [0usize; 15];
    let mut joint_samples = [0usize; 15];
    let mut joint_missing = [0usize; 15];
    for (e, t) in estimate.iter().zip(truth).take(frames) {
        let mut errs = [f64::NAN; 15];
        let mut pairs = Vec::with_capacity(15);
        for j in 0..15 {
            let Some(tj) = t[j] else { continue };
            samples += 1;
            joint_samples[j] += 1;
            let Some(ej) = e[j] else {
                missing += 1;
                joint_missing[j] += 1;
                continue;
            };
            let d = (ej - tj).norm() * 1000.0;
            errs[j] = d;
            joint_sum[j] += d;
            joint_n[j] += 1;
            for (k, limit) in [50.0, 100.0, 150.0].into_iter().enumerate() {
                if d <= limit {
                    within[k] += 1;
                }
            }
            if d <= 150.0 {
                joint_pck[j] += 1;
            }
            pairs.push((ej, tj));
        }
        let present: Vec<f64> = errs.iter().copied().filter(|d| d.is_finite()).collect();
        per_frame_mm.push(mean(&present));
        if pairs.len() >= 3 {
            for d in procrustes_errors(&pairs) {
                pa_sum += d * 1000.0;
                pa_n += 1;
            }
        }
        per_frame_joint_mm.push(errs);
    }
    let total_n: usize = joint_n.iter().sum();
    let mpjpe = joint_sum.iter().sum::<f64>() / total_n.max(1) as f64;
    let finite_frames: Vec<f64> = per_frame_mm
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .collect();
    let m = mean(&finite_frames);
    let var = finite_frames.iter().map(|d| (d - m).powi(2)).sum::<f64>()
        / finite_frames.len().max(1) as f64;
    let share = |n: usize| n as f64 / samples.max(1) as f64;
    Evaluation {
        frames,
        mpjpe_mm: if total_n == 0 { f64::NAN } else { mpjpe },
        mpjpe_std_mm: var.sqrt(),
        pa_mpjpe_mm: if pa_n == 0 {
            f64::NAN
        } else {
            pa_sum / pa_n as f64
        },
        pck_50: share(within[0]),
        pck_100: share(within[1]),
        pck_150: share(within[2]),
        missing,
        per_joint: (0..15)
            .map(|j| JointMetrics {
                joint: HUMANEVA_15[j].name(),
                mpjpe_mm: if joint_n[j] == 0 {
                    f64::NAN
                } else {
                    joint_sum[j] / joint_n[j] as f64
                },
                pck_150: joint_pck[j] as f64 / joint_samples[j].max(1) as f64,
                missing: joint_missing[j],
            })
            .collect(),
        per_frame_mm,
        per_frame_joint_mm,
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Distances (metres) of each estimated point to its truth after the similarity transform
/// `s·R·e + t` that best maps the estimate onto the truth in the least-squares sense (Umeyama 1991,
/// with the reflection fix).
fn procrustes_errors(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> Vec<f64> {
    let n = pairs.len() as f64;
    let me = pairs.iter().map(|(e, _)| e).sum::<Vector3<f64>>() / n;
    let mt = pairs.iter().map(|(_, t)| t).sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var_e = 0.0;
    for (e, t) in pairs {
        let (de, dt) = (e - me, t - mt);
        cov += dt * de.transpose();
        var_e += de.norm_squared();
    }
    cov /= n;
    var_e /= n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return pairs.iter().map(|(e, t)| (e - t).norm()).collect();
    };
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * v_t;
    let sv = svd.singular_values;
    let trace = sv[0] * d[(0, 0)] + sv[1] * d[(1, 1)] + sv[2] * d[(2, 2)];
    let s = if var_e > 0.0 { trace / var_e } else { 1.0 };
    let t = mt - s * r * me;
    pairs
        .iter()
        .map(|(e, tr)| (s * r * e + t - tr).norm())
        .collect()
}

/// An SVG chart of the error over time: one line per joint (thin, coloured) and the frame MPJPE
/// (thick, black), with axes in seconds and millimetres.
pub fn plot_svg(eval: &Evaluation, fps: f64) -> String {
    use std::fmt::Write;
    let (w, h) = (960.0, 480.0);
    let (left, right, top, bottom) = (64.0, 180.0, 24.0, 48.0);
    let pw = w - left - right;
    let ph = h - top - bottom;
    let max_err = eval
        .per_frame_joint_mm
        .iter()
        .flat_map(|f| f.iter().copied())
        .filter(|d| d.is_finite())
        .fold(1.0f64, f64::max);
    let y_max = nice_ceiling(max_err);
    let n = eval.frames.max(2);
    let x = |f: usize| left + pw * f as f64 / (n - 1) as f64;
    let y = |mm: f64| top + ph * (1.0 - (mm / y_max).clamp(0.0, 1.0));
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12"><rect width="{w}" height="{h}" fill="#fff"/>"##
    );
    let _ = write!(
        s,
        r##"<text x="{left}" y="16">Per-joint position error over time (MPJPE {:.1} mm, PCK@150 {:.1} %)</text>"##,
        eval.mpjpe_mm,
        eval.pck_150 * 100.0
    );
    for k in 0..=4 {
        let v = y_max * k as f64 / 4.0;
        let yy = y(v);
        let _ = write!(
            s,
            r##"<line x1="{left}" x2="{}" y1="{yy:.1}" y2="{yy:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{v:.0}</text>"##,
            left + pw,
            left - 6.0,
            yy + 4.0
        );
    }
    let secs = (n - 1) as f64 / fps;
    for k in 0..=5 {
        let f = ((n - 1) as f64 * k as f64 / 5.0).round() as usize;
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{}" text-anchor="middle">{:.2}</text>"##,
            x(f),
            top + ph + 18.0,
            secs * k as f64 / 5.0
        );
    }
    let _ = write!(
        s,
        r##"<text x="{:.1}" y="{}" text-anchor="middle">time (s)</text><text x="16" y="{:.1}" transform="rotate(-90 16 {:.1})" text-anchor="middle">error (mm)</text>"##,
        left + pw / 2.0,
        h - 8.0,
        top + ph / 2.0,
        top + ph / 2.0
    );
    let path = |values: &mut dyn Iterator<Item = f64>| {
        let mut d = String::new();
        let mut pen_up = true;
        for (f, v) in values.enumerate() {
            if !v.is_finite() {
                pen_up = true;
                continue;
            }
            let _ = write!(
                d,
                "{}{:.1},{:.1}",
                if pen_up { "M" } else { "L" },
                x(f),
                y(v)
            );
            pen_up = false;
        }
        d
    };
    for (j, jm) in eval.per_joint.iter().enumerate() {
        let hue = j * 360 / 15;
        let d = path(&mut eval.per_frame_joint_mm.iter().map(|f| f[j]));
        let _ = write!(
            s,
            r##"<path d="{d}" fill="none" stroke="hsl({hue},70%,45%)" stroke-width="1"/><rect x="{}" y="{}" width="10" height="10" fill="hsl({hue},70%,45%)"/><text x="{}" y="{}">{} {:.0}</text>"##,
            w - right + 12.0,
            top + 14.0 * j as f64,
            w - right + 26.0,
            top + 14.0 * j as f64 + 9.0,
            jm.joint,
            jm.mpjpe_mm
        );
    }
    let d = path(&mut eval.per_frame_mm.iter().copied());
    let _ = write!(
        s,
        r##"<path d="{d}" fill="none" stroke="#000" stroke-width="2.5"/><text x="{}" y="{}" font-weight="bold">MPJPE</text></svg>"##,
        w - right + 12.0,
        top + 14.0 * 15.0 + 14.0
    );
    s.push('\n');
    s
}

/// The smallest of 1, 2 or 5 times a power of ten at or above `v`.
fn nice_ceiling(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|c| *c >= v)
        .unwrap_or(10.0 * p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phrases::{Phrase, Variation, phrase_motion};
    use crate::skeleton::Proportions;
    use motion::MotionData;
    use nalgebra::{Rotation3, Vector3};

    fn positions_motion(m: &Motion, f: impl Fn(usize, Vector3<f64>) -> Vector3<f64>) -> Motion {
        let n = m.skeleton.len();
        let mut positions = Vec::new();
        for fr in 0..m.frame_count() {
            for (j, p) in m.world_positions(fr).unwrap().into_iter().enumerate() {
                positions.push(f(fr * n + j, p));
            }
        }
        Motion::new(
            m.skeleton.clone(),
            m.fps,
            motion::SourceFrame::WORLD,
            MotionData::Positions {
                positions,
                confidence: None,
            },
        )
        .unwrap()
    }

    fn truth() -> Motion {
        phrase_motion(
            &[Phrase::Kick],
            &Variation::default(),
            &Proportions::default(),
            30.0,
            Some(40),
        )
    }

    #[test]
    fn truth_against_itself_is_zero() {
        let t = truth();
        let e = evaluate_motions(&t, &t).unwrap();
        assert_eq!(e.frames, 40);
        assert_eq!(e.mpjpe_mm, 0.0);
        assert!(e.pa_mpjpe_mm < 1e-9);
        assert_eq!((e.pck_50, e.pck_100, e.pck_150), (1.0, 1.0, 1.0));
        assert_eq!(e.per_joint.len(), 15);
    }

    #[test]
    fn a_constant_offset_is_its_length_and_procrustes_removes_it() {
        let t = truth();
        let shifted = positions_motion(&t, |_, p| p + Vector3::new(0.03, -0.04, 0.0));
        let e = evaluate_motions(&shifted, &t).unwrap();
        assert!((e.mpjpe_mm - 50.0).abs() < 1e-9, "{}", e.mpjpe_mm);
        assert!(e.pa_mpjpe_mm < 1e-6, "{}", e.pa_mpjpe_mm);
        assert_eq!(e.pck_100, 1.0);
        let far = positions_motion(&t, |_, p| p + Vector3::new(0.0, 0.0, 0.051));
        assert_eq!(evaluate_motions(&far, &t).unwrap().pck_50, 0.0);
        let near = positions_motion(&t, |_, p| p + Vector3::new(0.0, 0.0, 0.049));
        assert_eq!(evaluate_motions(&near, &t).unwrap().pck_50, 1.0);
        // A rotation and a scale about the pelvis are removed too.
        let rot = Rotation3::from_euler_angles(0.1, 0.2, -0.3);
        let turned = positions_motion(&t, |_, p| rot * p * 1.1);
        let e = evaluate_motions(&turned, &t).unwrap();
        assert!(e.mpjpe_mm > 50.0);
        assert!(e.pa_mpjpe_mm < 1e-6, "{}", e.pa_mpjpe_mm);
    }

    #[test]
    fn missing_joints_are_misses_for_pck_and_left_out_of_the_mean() {
        let t = truth();
        let n = t.skeleton.len();
        let holes = positions_motion(&t, |i, p| {
            if i % n == crate::skeleton::joint::LEFT_HAND && (i / n).is_multiple_of(2) {
                Vector3::repeat(f64::NAN)
            } else {
                p + Vector3::new(0.0, 0.0, 0.12)
            }
        });
        let e = evaluate_motions(&holes, &t).unwrap();
        assert_eq!(e.missing, 20);
        assert!((e.mpjpe_mm - 120.0).abs() < 1e-9);
        assert!((e.pck_150 - (600.0 - 20.0) / 600.0).abs() < 1e-12);
        assert_eq!(e.pck_100, 0.0);
        let wrist = &e.per_joint[9];
        assert_eq!((wrist.joint, wrist.missing), ("left_wrist", 20));
        assert!(plot_svg(&e, 30.0).contains("left_wrist"));
    }

    #[test]
    fn mismatched_motions_are_refused() {
        let t = truth();
        let short = phrase_motion(
            &[Phrase::Kick],
            &Variation::default(),
            &Proportions::default(),
            30.0,
            Some(39),
        );
        assert!(matches!(
            evaluate_motions(&short, &t),
            Err(EvalError::Mismatch { .. })
        ));
    }
}

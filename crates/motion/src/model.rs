//! [`Motion`]: a skeleton, a frame rate and per-frame data — either channel values driving the skeleton
//! (BVH-style) or global positions of each joint or marker (C3D, TRC, Kinect, keypoints).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::{MotionError, SourceFrame, skeleton::Skeleton};

/// Per-frame data of a motion, row-major by frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MotionData {
    /// `frames × skeleton.channel_count()` channel values (source units, degrees).
    Channels {
        /// The values, frame after frame.
        values: Vec<f64>,
    },
    /// `frames × skeleton.len()` global positions in source coordinates; NaN marks a missing sample.
    Positions {
        /// The positions, frame after frame.
        positions: Vec<Vector3<f64>>,
        /// Optional per-sample confidence in [0, 1] (same shape as `positions`).
        confidence: Option<Vec<f32>>,
    },
}

/// A take: skeleton, rate, data and the meaning of its coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Joints (or markers, for position data).
    pub skeleton: Skeleton,
    /// Frames per second.
    pub fps: f64,
    /// Axes and unit of the data.
    pub source: SourceFrame,
    /// The per-frame data.
    pub data: MotionData,
}

impl Motion {
    /// Builds a motion, checking that the data fits the skeleton and the rate is sane.
    pub fn new(
        skeleton: Skeleton,
        fps: f64,
        source: SourceFrame,
        data: MotionData,
    ) -> Result<Motion, MotionError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(MotionError::BadRate(fps));
        }
        let (got, per_frame) = match &data {
            MotionData::Channels { values } => (values.len(), skeleton.channel_count()),
            MotionData::Positions {
                positions,
                confidence,
            } => {
                if let Some(c) = confidence
                    && c.len() != positions.len()
                {
                    return Err(MotionError::BadShape {
                        got: c.len(),
                        per_frame: positions.len(),
                    });
                }
                (positions.len(), skeleton.len())
            }
        };
        let bad = if per_frame == 0 {
            got != 0
        } else {
            got % per_frame != 0
        };
        if bad {
            return Err(MotionError::BadShape { got, per_frame });
        }
        Ok(Motion {
            skeleton,
            fps,
            source,
            data,
        })
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        match &self.data {
            MotionData::Channels { values } => values
                .len()
                .checked_div(self.skeleton.channel_count())
                .unwrap_or(0),
            MotionData::Positions { positions, .. } => positions
                .len()
                .checked_div(self.skeleton.len())
                .unwrap_or(0),
        }
    }

    /// Duration in seconds (frames / fps).
    pub fn duration_secs(&self) -> f64 {
        self.frame_count() as f64 / self.fps
    }

    /// Channel values of frame `f`, when this is channel data.
    pub fn channels(&self, f: usize) -> Option<&[f64]> {
        let MotionData::Channels { values } = &self.data else {
            return None;
        };
        let n = self.skeleton.channel_count();
        values.get(f * n..(f + 1) * n)
    }

    /// Global positions of every joint in frame `f`, in source coordinates.
    pub fn source_positions(&self, f: usize) -> Result<Vec<Vector3<f64>>, MotionError> {
        let frames = self.frame_count();
        if f >= frames {
            return Err(MotionError::FrameOutOfRange { frame: f, frames });
        }
        Ok(match &self.data {
            MotionData::Channels { values } => {
                let n = self.skeleton.channel_count();
                self.skeleton
                    .forward_kinematics(&values[f * n..(f + 1) * n])
                    .iter()
                    .map(|g| g.translation.vector)
                    .collect()
            }
            MotionData::Positions { positions, .. } => {
                let n = self.skeleton.len();
                positions[f * n..(f + 1) * n].to_vec()
            }
        })
    }

    /// Global positions of every joint in frame `f`, in the Orchesis world (Z up, metres).
    pub fn world_positions(&self, f: usize) -> Result<Vec<Vector3<f64>>, MotionError> {
        let mut out = Vec::with_capacity(self.skeleton.len());
        self.world_positions_into(f, &mut Vec::new(), &mut out)?;
        Ok(out)
    }

    /// [`Motion::world_positions`] into buffers the caller reuses across frames: `fk` holds the
    /// joint transforms of channel data, `out` receives the positions.
    pub fn world_positions_into(
        &self,
        f: usize,
        fk: &mut Vec<Isometry3<f64>>,
        out: &mut Vec<Vector3<f64>>,
    ) -> Result<(), MotionError> {
        let frames = self.frame_count();
        if f >= frames {
            return Err(MotionError::FrameOutOfRange { frame: f, frames });
        }
        // The same arithmetic as `SourceFrame::to_world`, point by point, so results stay bit-identical.
        let rot = self.source.axes.world_from_source();
        let s = self.source.metres_per_unit;
        out.clear();
        match &self.data {
            MotionData::Channels { values } => {
                let n = self.skeleton.channel_count();
                self.skeleton
                    .forward_kinematics_into(&values[f * n..(f + 1) * n], fk);
                out.extend(fk.iter().map(|g| rot * g.translation.vector * s));
            }
            MotionData::Positions { positions, .. } => {
                let n = self.skeleton.len();
                out.extend(positions[f * n..(f + 1) * n].iter().map(|p| rot * p * s));
            }
        }
        Ok(())
    }

    /// Per-joint transforms of frame `f` relative to the parent joint (the world for roots), with
    /// translations in metres and the source-to-world axis change folded into the roots. Composing them
    /// down the hierarchy gives world poses. Position data yields pure translations (identity rotations).
    pub fn world_local_transforms(&self, f: usize) -> Result<Vec<Isometry3<f64>>, MotionError> {
        let frames = self.frame_count();
        if f >= frames {
            return Err(MotionError::FrameOutOfRange { frame: f, frames });
        }
        let axes = UnitQuaternion::from_rotation_matrix(&self.source.axes.world_from_source());
        let s = self.source.metres_per_unit;
        let joints = self.skeleton.joints();
        Ok(match &self.data {
            MotionData::Channels { values } => {
                let n = self.skeleton.channel_count();
                let frame = &values[f * n..(f + 1) * n];
                (0..joints.len())
                    .map(|j| {
                        let local = self.skeleton.local_transform(j, frame);
                        let t = local.translation.vector * s;
                        match joints[j].parent {
                            Some(_) => Isometry3::from_parts(Translation3::from(t), local.rotation),
                            None => Isometry3::from_parts(
                                Translation3::from(axes * t),
                                axes * local.rotation,
                            ),
                        }
                    })
                    .collect()
            }
            MotionData::Positions { .. } => {
                let world = self.world_positions(f)?;
                (0..joints.len())
                    .map(|j| {
                        let t = match joints[j].parent {
                            Some(p) => world[j] - world[p],
                            None => world[j],
                        };
                        Isometry3::from_parts(Translation3::from(t), UnitQuaternion::identity())
                    })
                    .collect()
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Axes, Channel, Joint};

    fn two_joint() -> Skeleton {
        Skeleton::new(vec![
            Joint {
                name: "Hips".into(),
                parent: None,
                offset: Vector3::zeros(),
                channels: Channel::ALL.to_vec(),
                end_site: false,
            },
            Joint {
                name: "Spine".into(),
                parent: Some(0),
                offset: Vector3::new(0.0, 10.0, 0.0),
                channels: vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
                end_site: false,
            },
        ])
        .unwrap()
    }

    #[test]
    fn shape_is_checked() {
        let e = Motion::new(
            two_joint(),
            30.0,
            SourceFrame::WORLD,
            MotionData::Channels {
                values: vec![0.0; 10],
            },
        );
        assert_eq!(
            e,
            Err(MotionError::BadShape {
                got: 10,
                per_frame: 9
            })
        );
        let e = Motion::new(
            two_joint(),
            0.0,
            SourceFrame::WORLD,
            MotionData::Channels { values: vec![] },
        );
        assert_eq!(e, Err(MotionError::BadRate(0.0)));
    }

    #[test]
    fn world_positions_and_local_transforms_agree() {
        let src = SourceFrame {
            axes: Axes::YUp,
            metres_per_unit: 0.01,
        };
        let values = vec![1.0, 2.0, 3.0, 10.0, 20.0, 30.0, 5.0, -7.0, 11.0];
        let m = Motion::new(two_joint(), 120.0, src, MotionData::Channels { values }).unwrap();
        let w = m.world_positions(0).unwrap();
        let l = m.world_local_transforms(0).unwrap();
        let g1 = l[0] * l[1];
        assert!((l[0].translation.vector - w[0]).norm() < 1e-12);
        assert!((g1.translation.vector - w[1]).norm() < 1e-12);
        // Spine is 10 cm from the hips.
        assert!(((w[1] - w[0]).norm() - 0.1).abs() < 1e-12);
        assert!(m.world_positions(1).is_err());
    }
}

//! Property tests: write → read round trips of BVH, TRC and motion JSON on generated motions. Channel
//! values and positions must come back within 1e-9 (relative to magnitude, at least absolute 1e-9).

use formats::{bvh, json, trc};
use motion::{Axes, Channel, Joint, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;
use proptest::prelude::*;

fn close(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-9 * a.abs().max(1.0)
}

fn channels() -> impl Strategy<Value = Vec<Channel>> {
    (Just(Channel::ALL.to_vec()).prop_shuffle(), 0usize..=6).prop_map(|(all, n)| all[..n].to_vec())
}

/// A skeleton with random parents, channel sets (any order, positions anywhere) and End Sites on
/// some leaves; names carry colons and spaces.
fn skeleton() -> impl Strategy<Value = Skeleton> {
    proptest::collection::vec(
        (
            any::<prop::sample::Index>(),
            prop::array::uniform3(-100.0..100.0f64),
            channels(),
            any::<bool>(),
        ),
        1..10,
    )
    .prop_map(|specs| {
        let mut joints: Vec<Joint> = Vec::new();
        for (i, (pi, off, ch, end)) in specs.into_iter().enumerate() {
            // Parents are never End Sites.
            let parent = if i == 0 {
                None
            } else {
                let candidates: Vec<usize> = (0..i).filter(|&k| !joints[k].end_site).collect();
                Some(candidates[pi.index(candidates.len())])
            };
            let end_site = end && parent.is_some();
            let name = match (end_site, parent) {
                (true, Some(p)) => format!("{}_End", joints[p].name),
                _ => format!("rig:Joint {i}"),
            };
            let channels = if end_site { vec![] } else { ch };
            joints.push(Joint {
                name,
                parent,
                offset: Vector3::from(off),
                channels,
                end_site,
            });
        }
        // An End Site name could collide with a later End Site of the same parent; keep one.
        let mut seen = std::collections::HashSet::new();
        let mut keep = vec![true; joints.len()];
        for (i, j) in joints.iter().enumerate() {
            if !seen.insert(j.name.clone()) {
                keep[i] = false;
            }
        }
        let kept: Vec<usize> = (0..joints.len()).filter(|&i| keep[i]).collect();
        let joints: Vec<Joint> = kept
            .iter()
            .map(|&i| {
                let mut j = joints[i].clone();
                j.parent = j
                    .parent
                    .map(|p| kept.iter().position(|&k| k == p).unwrap_or(0));
                j
            })
            .collect();
        Skeleton::new(joints).unwrap()
    })
}

fn channel_motion() -> impl Strategy<Value = Motion> {
    (skeleton(), 0usize..6, 1.0..500.0f64)
        .prop_flat_map(|(sk, frames, fps)| {
            let n = sk.channel_count() * frames;
            (
                Just(sk),
                proptest::collection::vec(-1e4..1e4f64, n),
                Just(fps),
            )
        })
        .prop_map(|(sk, values, fps)| {
            let src = SourceFrame {
                axes: Axes::YUp,
                metres_per_unit: 0.01,
            };
            Motion::new(sk, fps, src, MotionData::Channels { values }).unwrap()
        })
}

fn position_motion() -> impl Strategy<Value = Motion> {
    (
        1usize..8,
        0usize..6,
        1.0..500.0f64,
        prop::sample::select(vec!["m", "mm", "cm"]),
    )
        .prop_flat_map(|(markers, frames, fps, unit)| {
            let p = prop_oneof![
                9 => prop::array::uniform3(-5e3..5e3f64).prop_map(Vector3::from),
                1 => Just(Vector3::repeat(f64::NAN)),
            ];
            (
                Just(markers),
                proptest::collection::vec(p, markers * frames),
                Just(fps),
                Just(unit),
            )
        })
        .prop_map(|(markers, positions, fps, unit)| {
            let joints = (0..markers)
                .map(|i| Joint {
                    name: format!("M{i}:marker {i}"),
                    parent: None,
                    offset: Vector3::zeros(),
                    channels: vec![],
                    end_site: false,
                })
                .collect();
            let src = SourceFrame::from_unit_name(Axes::YUp, unit).unwrap();
            Motion::new(
                Skeleton::new(joints).unwrap(),
                fps,
                src,
                MotionData::Positions {
                    positions,
                    confidence: None,
                },
            )
            .unwrap()
        })
}

/// Channel values of `b` per joint name equal those of `a`.
fn same_channels(a: &Motion, b: &Motion) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.frame_count(), b.frame_count());
    prop_assert_eq!(a.skeleton.len(), b.skeleton.len());
    for (i, ja) in a.skeleton.joints().iter().enumerate() {
        let k = b.skeleton.find(&ja.name);
        prop_assert!(k.is_some(), "joint {} missing after round trip", ja.name);
        let k = k.unwrap_or(0);
        let jb = &b.skeleton.joints()[k];
        prop_assert_eq!(&ja.channels, &jb.channels);
        prop_assert_eq!(ja.end_site, jb.end_site);
        prop_assert_eq!(
            ja.parent.map(|p| &a.skeleton.joints()[p].name),
            jb.parent.map(|p| &b.skeleton.joints()[p].name)
        );
        for c in 0..3 {
            prop_assert!(close(ja.offset[c], jb.offset[c]));
        }
        for f in 0..a.frame_count() {
            let (fa, fb) = (a.channels(f).unwrap_or(&[]), b.channels(f).unwrap_or(&[]));
            let (sa, sb) = (a.skeleton.channel_start(i), b.skeleton.channel_start(k));
            for c in 0..ja.channels.len() {
                prop_assert!(
                    close(fa[sa + c], fb[sb + c]),
                    "frame {f} joint {} channel {c}",
                    ja.name
                );
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn bvh_round_trip(m in channel_motion()) {
        let mut out = Vec::new();
        bvh::write(&mut out, &m).unwrap();
        let opts = bvh::BvhOptions { metres_per_unit: Some(0.01), ..Default::default() };
        let back = bvh::read_with(out.as_slice(), &opts).unwrap();
        prop_assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        let back = back.motion;
        prop_assert!(close(back.fps, m.fps));
        same_channels(&m, &back)?;
    }

    #[test]
    fn json_round_trip_channels(m in channel_motion()) {
        let mut out = Vec::new();
        json::write(&mut out, &m).unwrap();
        let back = json::read(out.as_slice()).unwrap().motion;
        prop_assert_eq!(&back.skeleton, &m.skeleton);
        prop_assert!(close(back.fps, m.fps));
        same_channels(&m, &back)?;
        // The stored world positions are the FK positions.
        let doc: serde_json::Value = serde_json::from_slice(&out).unwrap();
        for f in 0..m.frame_count() {
            let w = m.world_positions(f).unwrap();
            for (j, p) in doc["frames"][f]["positions"].as_array().unwrap().iter().enumerate() {
                for a in 0..3 { prop_assert!(close(p[a].as_f64().unwrap(), w[j][a])); }
            }
        }
    }

    #[test]
    fn json_channels_carry_a_given_confidence(m in channel_motion()) {
        let n = m.skeleton.len();
        let conf: Vec<f32> = (0..m.frame_count() * n).map(|i| (i % 7) as f32 / 7.0).collect();
        let mut out = Vec::new();
        json::write_with_confidence(&mut out, &m, Some(&conf)).unwrap();
        let doc: serde_json::Value = serde_json::from_slice(&out).unwrap();
        for f in 0..m.frame_count() {
            let c = doc["frames"][f]["confidence"].as_array().unwrap();
            prop_assert_eq!(c.len(), n);
            for (j, v) in c.iter().enumerate() {
                prop_assert!((v.as_f64().unwrap() as f32 - conf[f * n + j]).abs() < 1e-6);
            }
        }
        // The channels read back as without it.
        let back = json::read(out.as_slice()).unwrap().motion;
        same_channels(&m, &back)?;
        if !conf.is_empty() {
            prop_assert!(json::write_with_confidence(&mut Vec::new(), &m, Some(&conf[1..])).is_err());
        }
    }

    #[test]
    fn json_round_trip_positions(m in position_motion()) {
        let mut out = Vec::new();
        json::write(&mut out, &m).unwrap();
        let back = json::read(out.as_slice()).unwrap().motion;
        same_positions(&m, &back)?;
    }

    #[test]
    fn trc_round_trip(m in position_motion()) {
        let mut out = Vec::new();
        trc::write(&mut out, &m, "take.trc").unwrap();
        let back = trc::read(out.as_slice()).unwrap();
        prop_assert!(back.warnings.is_empty(), "{:?}", back.warnings);
        prop_assert!(close(back.motion.fps, m.fps));
        prop_assert_eq!(back.motion.source, m.source);
        same_positions(&m, &back.motion)?;
    }
}

fn same_positions(a: &Motion, b: &Motion) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.frame_count(), b.frame_count());
    let names = |m: &Motion| {
        m.skeleton
            .joints()
            .iter()
            .map(|j| j.name.clone())
            .collect::<Vec<_>>()
    };
    prop_assert_eq!(names(a), names(b));
    for f in 0..a.frame_count() {
        let (pa, pb) = (
            a.source_positions(f).unwrap(),
            b.source_positions(f).unwrap(),
        );
        for (x, y) in pa.iter().zip(&pb) {
            for c in 0..3 {
                prop_assert!(close(x[c], y[c]), "frame {f}: {} vs {}", x, y);
            }
        }
    }
    Ok(())
}

/// A reader that hands out the bytes in small, varying pieces, as sockets and decompressors do.
struct Trickle<'a> {
    data: &'a [u8],
    sizes: Vec<usize>,
    k: usize,
}

impl std::io::Read for Trickle<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let want = self.sizes[self.k % self.sizes.len()]
            .min(buf.len())
            .min(self.data.len());
        self.k += 1;
        buf[..want].copy_from_slice(&self.data[..want]);
        self.data = &self.data[want..];
        Ok(want)
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The block scanner must give the same result however the input is split across reads.
    #[test]
    fn bvh_reads_the_same_in_any_pieces(m in channel_motion(), sizes in proptest::collection::vec(1usize..40, 1..8)) {
        let mut out = Vec::new();
        bvh::write(&mut out, &m).unwrap();
        let opts = bvh::BvhOptions { metres_per_unit: Some(0.01), ..Default::default() };
        let whole = bvh::read_with(out.as_slice(), &opts).unwrap().motion;
        let pieces = bvh::read_with(Trickle { data: &out, sizes, k: 0 }, &opts).unwrap().motion;
        prop_assert_eq!(whole, pieces);
    }
}

/// A BVH larger than the 1 MiB scan block, read whole and in odd pieces, gives the written values.
#[test]
fn bvh_larger_than_a_block_round_trips() {
    let m = formats::synth::humanoid_take(3_000, 120.0);
    let mut out = Vec::new();
    bvh::write(&mut out, &m).unwrap();
    assert!(out.len() > 3 << 20, "only {} bytes", out.len());
    let opts = bvh::BvhOptions {
        metres_per_unit: Some(0.01),
        ..Default::default()
    };
    let a = bvh::read_with(out.as_slice(), &opts).unwrap().motion;
    let b = bvh::read_with(
        Trickle {
            data: &out,
            sizes: vec![65_521, 7, 1 << 20, 3],
            k: 0,
        },
        &opts,
    )
    .unwrap()
    .motion;
    assert_eq!(a.data, m.data);
    assert_eq!(b.data, m.data);
}

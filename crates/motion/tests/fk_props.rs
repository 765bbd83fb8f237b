//! Property test: forward kinematics of generated skeletons against positions computed independently
//! with plain 3×3 arrays and explicit sines and cosines (no nalgebra, no quaternions).

use motion::{Channel, Joint, Skeleton};
use nalgebra::Vector3;
use proptest::prelude::*;

type M3 = [[f64; 3]; 3];

fn mul(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn apply(a: &M3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn axis_rot(axis: usize, deg: f64) -> M3 {
    let (s, c) = deg.to_radians().sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

#[derive(Debug, Clone)]
struct Case {
    joints: Vec<Joint>,
    frame: Vec<f64>,
}

fn channel_set() -> impl Strategy<Value = Vec<Channel>> {
    // Any permutation of rotation axes, optionally preceded by some position channels.
    (
        Just(Channel::ALL[3..].to_vec()).prop_shuffle(),
        0usize..=3,
        proptest::bool::ANY,
    )
        .prop_map(|(rot, n_pos, pos_first)| {
            let pos: Vec<Channel> = Channel::ALL[..n_pos].to_vec();
            if pos_first {
                [pos, rot].concat()
            } else {
                [rot, pos].concat()
            }
        })
}

fn case() -> impl Strategy<Value = Case> {
    proptest::collection::vec(
        (
            any::<prop::sample::Index>(),
            prop::array::uniform3(-50.0..50.0f64),
            channel_set(),
        ),
        1..12,
    )
    .prop_flat_map(|specs| {
        let joints: Vec<Joint> = specs
            .iter()
            .enumerate()
            .map(|(i, (pi, off, ch))| Joint {
                name: format!("j{i}"),
                parent: if i == 0 { None } else { Some(pi.index(i)) },
                offset: Vector3::from(*off),
                channels: ch.clone(),
                end_site: false,
            })
            .collect();
        let n: usize = joints.iter().map(|j| j.channels.len()).sum();
        (Just(joints), proptest::collection::vec(-180.0..180.0f64, n))
    })
    .prop_map(|(joints, frame)| Case { joints, frame })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn fk_matches_independent_computation(c in case()) {
        let sk = Skeleton::new(c.joints.clone()).unwrap();
        let got = sk.forward_kinematics(&c.frame);
        let mut rot: Vec<M3> = Vec::new();
        let mut pos: Vec<[f64; 3]> = Vec::new();
        let mut k = 0;
        for j in &c.joints {
            let mut t = [j.offset.x, j.offset.y, j.offset.z];
            let mut r: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            for ch in &j.channels {
                let v = c.frame[k];
                k += 1;
                if ch.is_rotation() { r = mul(&r, &axis_rot(ch.axis(), v)); } else { t[ch.axis()] = v; }
            }
            let (gr, gp) = match j.parent {
                None => (r, t),
                Some(p) => {
                    let d = apply(&rot[p], t);
                    (mul(&rot[p], &r), [pos[p][0] + d[0], pos[p][1] + d[1], pos[p][2] + d[2]])
                }
            };
            rot.push(gr);
            pos.push(gp);
        }
        for (i, g) in got.iter().enumerate() {
            let e = (g.translation.vector - Vector3::from(pos[i])).norm();
            prop_assert!(e < 1e-9, "joint {i}: error {e}");
            let m = g.rotation.to_rotation_matrix();
            for a in 0..3 { for b in 0..3 { prop_assert!((m[(a, b)] - rot[i][a][b]).abs() < 1e-12); } }
        }
    }
}

//! Acceptance tests of the body model: mesh topology and quality, weights, skinning, proxy, limits
//! and fitting.

use std::sync::OnceLock;

use motion::{Axes, Channel, Joint, Skeleton, SourceFrame};
use nalgebra::{Point3, Vector3};

use super::remesh::min_angle_deg;
use super::*;
use crate::skeleton::joint;

fn default_body() -> &'static BodyModel {
    static BODY: OnceLock<BodyModel> = OnceLock::new();
    BODY.get_or_init(|| BodyModel::new(&Proportions::default()).expect("default body builds"))
}

/// Checks the mesh promises and returns (vertices, faces, smallest angle in degrees).
fn check_mesh(body: &BodyModel, what: &str) -> (usize, usize, f64) {
    let mesh = body.mesh();
    let report = mesh.report();
    assert!(report.is_closed_manifold(), "{what}: {report:?}");
    assert!(
        report.degenerate_faces.is_empty(),
        "{what}: degenerate faces"
    );
    assert_eq!(report.isolated_vertices, 0, "{what}");
    let (v, f) = (mesh.vertex_count(), mesh.face_count());
    // Closed: every edge has two faces, so E = 3F/2; genus 0 means V − E + F = 2.
    let euler = v as i64 - (3 * f / 2) as i64 + f as i64;
    assert_eq!(euler, 2, "{what}: Euler characteristic {euler}");
    assert!((5_000..=20_000).contains(&v), "{what}: {v} vertices");
    let min_angle = mesh
        .faces()
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices()[i]);
            min_angle_deg(&a, &b, &c)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(min_angle >= 5.0, "{what}: smallest angle {min_angle}°");
    (v, f, min_angle)
}

#[test]
fn default_mesh_is_a_closed_genus_zero_manifold_of_well_shaped_triangles() {
    let body = default_body();
    let (v, f, a) = check_mesh(body, "default");
    eprintln!("default body: {v} vertices, {f} faces, smallest angle {a:.2}°");
    // The mesh is the body: it spans the stature and the arm span, and stands on the floor.
    let p = body.proportions();
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for q in body.mesh().vertices() {
        lo = lo.inf(&q.coords);
        hi = hi.sup(&q.coords);
    }
    assert!((hi.z - p.height_m).abs() < 0.01, "top {}", hi.z);
    assert!(lo.z.abs() < 0.01, "sole {}", lo.z);
    let span = hi.x - lo.x;
    let tips = 2.0 * body.rest_world()[joint::LEFT_HAND_END].translation.vector.x;
    assert!(
        (span - tips).abs() < 0.02,
        "span {span} vs finger tips {tips}"
    );
}

#[test]
fn the_arms_stand_clear_of_the_torso_in_the_t_pose() {
    let body = default_body();
    let shoulder = body.rest_world()[joint::LEFT_ARM].translation.vector;
    // Beyond the pelvis and the thighs (at most 0.17 m out) only the arms reach, and they hang no
    // lower than their own radius below the shoulder: there is a clear gap under each arm.
    for p in body.mesh().vertices() {
        if p.x.abs() > 0.22 {
            assert!(p.z > shoulder.z - 0.07, "vertex at {p} hangs under the arm");
        }
    }
}

#[test]
fn other_builds_and_statures_mesh_as_well() {
    for (what, p) in [
        (
            "girth 0.8",
            Proportions {
                girth: 0.8,
                ..Proportions::default()
            },
        ),
        (
            "girth 1.3",
            Proportions {
                girth: 1.3,
                ..Proportions::default()
            },
        ),
        ("height 1.5", Proportions::from_height(1.5)),
        ("height 1.95", Proportions::from_height(1.95)),
    ] {
        let body = BodyModel::new(&p).expect(what);
        let (v, f, a) = check_mesh(&body, what);
        eprintln!("{what}: {v} vertices, {f} faces, smallest angle {a:.2}°");
    }
}

#[test]
fn weights_are_a_partition_of_unity_over_at_most_four_joints() {
    let body = default_body();
    let w = body.weights();
    assert_eq!(w.len(), body.mesh().vertex_count());
    for v in 0..w.len() {
        let (js, ws) = w.of(v);
        let sum: f64 = ws.iter().sum();
        assert!((sum - 1.0).abs() <= 1e-12, "vertex {v}: sum {sum}");
        assert!(ws.iter().all(|&x| x >= 0.0), "vertex {v}: {ws:?}");
        let used = ws.iter().filter(|&&x| x > 0.0).count();
        assert!((1..=MAX_INFLUENCES).contains(&used));
        assert!(js.iter().all(|&j| (j as usize) < joint::COUNT));
    }
}

/// The joint with the largest weight at each vertex.
fn dominant(body: &BodyModel, v: usize) -> usize {
    let (js, ws) = body.weights().of(v);
    let k = (0..MAX_INFLUENCES)
        .max_by(|&a, &b| ws[a].total_cmp(&ws[b]))
        .unwrap_or(0);
    js[k] as usize
}

#[test]
fn each_vertex_is_dominated_by_the_bone_it_sits_on_and_never_weighted_far_away() {
    let body = default_body();
    let rest = |j: usize| body.rest_world()[j].translation.vector;
    let (elbow, wrist) = (rest(joint::LEFT_FORE_ARM), rest(joint::LEFT_HAND));
    let (knee, ankle) = (rest(joint::RIGHT_LEG), rest(joint::RIGHT_FOOT));
    let hand_side = [
        joint::LEFT_HAND,
        joint::LEFT_FORE_ARM,
        joint::LEFT_ARM,
        joint::LEFT_SHOULDER,
    ];
    let mut forearm_mid = 0;
    let mut shank_mid = 0;
    for (v, p) in body.mesh().vertices().iter().enumerate() {
        let (js, ws) = body.weights().of(v);
        // Mid-forearm (away from elbow and wrist) is the forearm's.
        if p.x > elbow.x + 0.05 && p.x < wrist.x - 0.05 {
            assert_eq!(dominant(body, v), joint::LEFT_FORE_ARM, "vertex {v} at {p}");
            forearm_mid += 1;
        }
        // Mid-shank is the shank's.
        if p.x < -0.02 && p.z < knee.z - 0.08 && p.z > ankle.z + 0.08 {
            assert_eq!(dominant(body, v), joint::RIGHT_LEG, "vertex {v} at {p}");
            shank_mid += 1;
        }
        // Past the wrist only the arm's joints move a vertex: never a leg, never the other side.
        if p.x > wrist.x {
            for (j, w) in js.iter().zip(ws) {
                if w > 0.0 {
                    assert!(
                        hand_side.contains(&(*j as usize)),
                        "hand vertex {v} on joint {j}"
                    );
                }
            }
        }
    }
    assert!(
        forearm_mid > 50 && shank_mid > 50,
        "{forearm_mid} {shank_mid}"
    );
}

#[test]
fn skinning_the_rest_pose_reproduces_the_rest_mesh_bit_for_bit() {
    let body = default_body();
    let posed = body.skin(body.rest_world());
    assert_eq!(posed.len(), body.mesh().vertex_count());
    for (a, b) in posed.iter().zip(body.mesh().vertices()) {
        assert!(a.x == b.x && a.y == b.y && a.z == b.z, "{a} != {b}");
    }
    // The rest frame through forward kinematics gives the same transforms, hence the same mesh.
    let fk = body.skeleton().forward_kinematics(&body.rest_frame());
    assert_eq!(body.skin(&fk), posed);
}

fn set(body: &BodyModel, frame: &mut [f64], j: usize, channel: Channel, deg: f64) {
    let sk = body.skeleton();
    let k = sk.joints()[j]
        .channels
        .iter()
        .position(|&c| c == channel)
        .expect("the joint has the channel");
    frame[sk.channel_start(j) + k] = deg;
}

#[test]
fn bending_the_left_elbow_moves_the_forearm_with_it_and_not_the_legs() {
    let body = default_body();
    let mut frame = body.rest_frame();
    // Elbow flexion of the left arm is −Z: the forearm swings forward (−Y).
    set(
        body,
        &mut frame,
        joint::LEFT_FORE_ARM,
        Channel::Zrotation,
        -90.0,
    );
    assert!(body.within_limits(&frame));
    let fk = body.skeleton().forward_kinematics(&frame);
    let posed = body.skin(&fk);
    let rest = body.mesh().vertices();
    let forearm = fk[joint::LEFT_FORE_ARM];
    let rest_forearm = body.rest_world()[joint::LEFT_FORE_ARM];
    let elbow = rest_forearm.translation.vector;
    let wrist = body.rest_world()[joint::LEFT_HAND].translation.vector;
    let posed_wrist = fk[joint::LEFT_HAND].translation.vector;
    assert!(posed_wrist.y < elbow.y - 0.9 * body.proportions().forearm_m);
    let mut checked = 0;
    for (v, (p, q)) in rest.iter().zip(&posed).enumerate() {
        // Past the elbow's blend (its weights fade over about 8 cm), rigidly with the forearm:
        // where the forearm's transform takes the rest point.
        if p.x > elbow.x + 0.09 && p.x < wrist.x - 0.03 {
            let expected = forearm * (rest_forearm.inverse() * p);
            assert!(
                (q - expected).norm() < 1e-3,
                "vertex {v}: {q} vs {expected}"
            );
            checked += 1;
        }
        if p.z < body.proportions().hip_joint_height_m() - 0.1 {
            assert_eq!(p, q, "leg vertex {v} moved");
        }
    }
    assert!(checked > 50);
}

/// Whether `p` is inside the capsule (distance at most `slack_m` outside its surface).
fn inside(c: &vision::Capsule, p: &Point3<f64>, slack_m: f64) -> bool {
    capsule_distance(c, p) <= slack_m
}

#[test]
fn the_proxy_holds_its_joints_and_resembles_the_mesh() {
    let body = default_body();
    let mut caps = Vec::new();
    body.proxy_into(body.rest_world(), &mut caps);
    assert_eq!(caps.len(), 18);
    for spec in body.proxy_spec() {
        let p = Point3::from(body.rest_world()[spec.joint].translation.vector);
        // A trunk part is a pair of capsules side by side: the pair holds the joint.
        let held = body
            .proxy_spec()
            .iter()
            .zip(&caps)
            .filter(|(s, _)| s.joint == spec.joint)
            .any(|(_, c)| inside(c, &p, 0.0));
        assert!(held, "{} does not hold joint {}", spec.name, spec.joint);
    }
    // Most of the skin lies near the proxy's surface: the silhouettes agree.
    let near = body
        .mesh()
        .vertices()
        .iter()
        .filter(|p| {
            let d = caps
                .iter()
                .map(|c| capsule_distance(c, p))
                .fold(f64::INFINITY, f64::min);
            d.abs() < 0.03
        })
        .count();
    let share = near as f64 / body.mesh().vertex_count() as f64;
    assert!(share > 0.9, "{share}");
    // Posed, the capsules follow the joints: the left forearm's ends are at the posed elbow and wrist.
    let mut frame = body.rest_frame();
    set(body, &mut frame, joint::LEFT_ARM, Channel::Yrotation, 60.0);
    set(
        body,
        &mut frame,
        joint::LEFT_FORE_ARM,
        Channel::Zrotation,
        -70.0,
    );
    let fk = body.skeleton().forward_kinematics(&frame);
    body.proxy_into(&fk, &mut caps);
    let k = body
        .proxy_spec()
        .iter()
        .position(|c| c.name == "left_forearm")
        .expect("a forearm capsule");
    let elbow = Point3::from(fk[joint::LEFT_FORE_ARM].translation.vector);
    let wrist = Point3::from(fk[joint::LEFT_HAND].translation.vector);
    assert!((caps[k].a - elbow).norm() < 1e-9 && (caps[k].b - wrist).norm() < 1e-9);
}

#[test]
fn joint_limits_clamp_and_check() {
    let body = default_body();
    let mut frame = body.rest_frame();
    assert!(body.within_limits(&frame));
    // A knee bent forwards, an elbow bent backwards, a twisted neck.
    set(body, &mut frame, joint::LEFT_LEG, Channel::Xrotation, -40.0);
    set(
        body,
        &mut frame,
        joint::RIGHT_FORE_ARM,
        Channel::Zrotation,
        -90.0,
    );
    set(body, &mut frame, joint::NECK, Channel::Zrotation, 170.0);
    // The root is free.
    set(body, &mut frame, joint::HIPS, Channel::Zrotation, 170.0);
    assert!(!body.within_limits(&frame));
    body.clamp_to_limits(&mut frame);
    assert!(body.within_limits(&frame));
    let get = |frame: &[f64], j: usize, c: Channel| {
        let sk = body.skeleton();
        let k = sk.joints()[j]
            .channels
            .iter()
            .position(|&x| x == c)
            .unwrap_or(0);
        frame[sk.channel_start(j) + k]
    };
    assert_eq!(get(&frame, joint::LEFT_LEG, Channel::Xrotation), -5.0);
    assert_eq!(get(&frame, joint::RIGHT_FORE_ARM, Channel::Zrotation), -5.0);
    assert_eq!(get(&frame, joint::NECK, Channel::Zrotation), 45.0);
    assert_eq!(get(&frame, joint::HIPS, Channel::Zrotation), 170.0);
    // Knee flexion is one way only, and the two sides mirror.
    let knee = body.limits()[joint::LEFT_LEG];
    assert!(knee.allows(0, 120.0) && !knee.allows(0, -30.0));
    let (l, r) = (
        body.limits()[joint::LEFT_ARM],
        body.limits()[joint::RIGHT_ARM],
    );
    assert_eq!((l.min_deg[2], l.max_deg[2]), (-r.max_deg[2], -r.min_deg[2]));
    let mut short = vec![0.0; 3];
    assert!(!body.within_limits(&short));
    body.clamp_to_limits(&mut short);
    frame[10] = f64::NAN;
    assert!(!body.within_limits(&frame));
}

/// A CMU-like BVH skeleton, centimetres, Y up, facing +Z (BVH's usual way), left arm along +X.
fn cmu_skeleton(thigh_cm: f64, forearm_cm: f64) -> Skeleton {
    let rot = vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let mut joints: Vec<Joint> = Vec::new();
    let mut push = |name: &str, parent: Option<usize>, offset: [f64; 3]| {
        joints.push(Joint {
            name: name.into(),
            parent,
            offset: Vector3::from(offset),
            channels: match parent {
                None => Channel::ALL.to_vec(),
                Some(_) if name.ends_with("_End") => vec![],
                Some(_) => rot.clone(),
            },
            end_site: name.ends_with("_End"),
        });
        joints.len() - 1
    };
    let hips = push("Hips", None, [0.0, 95.0, 0.0]);
    for (side, x) in [("Left", 9.0), ("Right", -9.0)] {
        let up = push(&format!("{side}UpLeg"), Some(hips), [x, -6.0, 0.0]);
        let leg = push(&format!("{side}Leg"), Some(up), [0.0, -thigh_cm, 0.0]);
        let foot = push(&format!("{side}Foot"), Some(leg), [0.0, -40.0, 0.0]);
        let toe = push(&format!("{side}ToeBase"), Some(foot), [0.0, -5.6, 12.0]);
        // Importers name an End Site after its parent, as Orchesis does.
        push(&format!("{side}ToeBase_End"), Some(toe), [0.0, 0.0, 5.0]);
    }
    let lower = push("LowerBack", Some(hips), [0.0, 5.0, 0.0]);
    let spine = push("Spine", Some(lower), [0.0, 12.0, 0.0]);
    let spine1 = push("Spine1", Some(spine), [0.0, 12.0, 0.0]);
    let neck = push("Neck", Some(spine1), [0.0, 18.0, 0.0]);
    let head = push("Head", Some(neck), [0.0, 10.0, 0.0]);
    push("Head_End", Some(head), [0.0, 16.0, 0.0]);
    for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
        let sh = push(
            &format!("{side}Shoulder"),
            Some(spine1),
            [x * 3.0, 12.0, 0.0],
        );
        let arm = push(&format!("{side}Arm"), Some(sh), [x * 15.0, 0.0, 0.0]);
        let fore = push(&format!("{side}ForeArm"), Some(arm), [x * 29.0, 0.0, 0.0]);
        let hand = push(
            &format!("{side}Hand"),
            Some(fore),
            [x * forearm_cm, 0.0, 0.0],
        );
        push(&format!("{side}Hand_End"), Some(hand), [x * 18.0, 0.0, 0.0]);
    }
    Skeleton::new(joints).expect("a valid tree")
}

#[test]
fn fitting_a_cmu_skeleton_in_centimetres_recovers_its_segments() {
    let sk = cmu_skeleton(43.0, 26.0);
    let cm_y_up = SourceFrame {
        axes: Axes::YUp,
        metres_per_unit: 0.01,
    };
    let p = BodyModel::fit(&sk, &cm_y_up).expect("fits");
    assert!((p.thigh_m - 0.43).abs() < 1e-9, "{}", p.thigh_m);
    assert!((p.forearm_m - 0.26).abs() < 1e-9, "{}", p.forearm_m);
    assert!((p.shank_m - 0.40).abs() < 1e-9);
    assert!((p.upper_arm_m - 0.29).abs() < 1e-9);
    assert!((p.hip_width_m - 0.18).abs() < 1e-9);
    assert!((p.shoulder_width_m - 0.36).abs() < 1e-9);
    // The ball of the foot is at 95 − 6 − 43 − 40 − 5.6 = 0.4 cm and the ankle 5.6 cm above it, so
    // the floor is a quarter of that (1.4 cm) below the ball, at −1 cm: the ankle stands 7 cm high,
    // and the head top (95 + 5 + 12 + 12 + 18 + 10 + 16 = 168 cm) 1.69 m.
    assert!(
        (p.ankle_height_m - 0.07).abs() < 1e-9,
        "{}",
        p.ankle_height_m
    );
    assert!((p.height_m - 1.69).abs() < 1e-9, "{}", p.height_m);
    // A body can be built from what was fitted.
    assert!(p.validate().is_ok());
}

#[test]
fn fitting_our_own_skeleton_gives_back_its_proportions() {
    let p0 = Proportions::from_height(1.83);
    let sk = crate::body_skeleton(&p0);
    let p = BodyModel::fit(&sk, &SourceFrame::WORLD).expect("fits");
    for (name, a, b) in [
        ("height", p.height_m, p0.height_m),
        ("thigh", p.thigh_m, p0.thigh_m),
        ("shank", p.shank_m, p0.shank_m),
        ("upper arm", p.upper_arm_m, p0.upper_arm_m),
        ("forearm", p.forearm_m, p0.forearm_m),
        ("hip width", p.hip_width_m, p0.hip_width_m),
        ("shoulder width", p.shoulder_width_m, p0.shoulder_width_m),
        ("ankle height", p.ankle_height_m, p0.ankle_height_m),
    ] {
        assert!((a - b).abs() < 1e-9, "{name}: {a} vs {b}");
    }
}

#[test]
fn fitting_refuses_skeletons_it_cannot_read() {
    let joint = |name: &str, parent| Joint {
        name: name.into(),
        parent,
        offset: Vector3::new(0.0, 10.0, 0.0),
        channels: vec![],
        end_site: false,
    };
    let unknown = Skeleton::new(vec![joint("foo", None), joint("bar", Some(0))]).expect("tree");
    assert_eq!(
        BodyModel::fit(&unknown, &SourceFrame::WORLD),
        Err(BodyError::UnknownNaming)
    );
    let trunk =
        Skeleton::new(vec![joint("Hips", None), joint("LowerBack", Some(0))]).expect("tree");
    assert!(matches!(
        BodyModel::fit(&trunk, &SourceFrame::WORLD),
        Err(BodyError::TooFewJoints { .. })
    ));
    let bad = Proportions {
        girth: 3.0,
        ..Proportions::default()
    };
    assert!(matches!(
        BodyModel::new(&bad),
        Err(BodyError::Proportions(_))
    ));
}

/// Timings, for the record (run with `cargo test --release -p pose -- --ignored --nocapture`).
#[test]
#[ignore = "a measurement, not a check; run in release"]
fn timings() {
    use std::time::Instant;
    let t = Instant::now();
    let body = BodyModel::new(&Proportions::default()).expect("builds");
    let build = t.elapsed();
    let mut frame = body.rest_frame();
    set(
        &body,
        &mut frame,
        joint::LEFT_FORE_ARM,
        Channel::Zrotation,
        -90.0,
    );
    set(
        &body,
        &mut frame,
        joint::RIGHT_UP_LEG,
        Channel::Xrotation,
        -60.0,
    );
    set(&body, &mut frame, joint::SPINE1, Channel::Yrotation, 15.0);
    let fk = body.skeleton().forward_kinematics(&frame);
    let mut out = Vec::new();
    let mut caps = Vec::new();
    body.skin_into(&fk, &mut out);
    let n = 2000;
    let t = Instant::now();
    for _ in 0..n {
        body.skin_into(&fk, &mut out);
    }
    let skin = t.elapsed() / n;
    let t = Instant::now();
    for _ in 0..n {
        body.proxy_into(&fk, &mut caps);
    }
    let proxy = t.elapsed() / n;
    eprintln!(
        "build {build:?}; {} vertices: skin_into {skin:?}, proxy_into {proxy:?}",
        body.mesh().vertex_count()
    );
}

#[test]
#[ignore = "writes /tmp/body_vertices.txt for a look"]
fn dump_vertices() {
    let body = default_body();
    let mut frame = body.rest_frame();
    set(
        body,
        &mut frame,
        joint::LEFT_FORE_ARM,
        Channel::Zrotation,
        -90.0,
    );
    set(
        body,
        &mut frame,
        joint::RIGHT_UP_LEG,
        Channel::Xrotation,
        -60.0,
    );
    set(body, &mut frame, joint::RIGHT_LEG, Channel::Xrotation, 60.0);
    let posed = body.skin(&body.skeleton().forward_kinematics(&frame));
    let mut s = String::new();
    for (p, q) in body.mesh().vertices().iter().zip(&posed) {
        s += &format!("{} {} {} {} {} {}\n", p.x, p.y, p.z, q.x, q.y, q.z);
    }
    std::fs::write("/tmp/body_vertices.txt", s).expect("writes");
}

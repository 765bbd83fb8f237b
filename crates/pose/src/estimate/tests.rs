//! The tracker against perfect observations of the body it fits: silhouettes and contours of the
//! skinned mesh (not of the capsule proxy the cost draws), so the terms meet the same model
//! mismatch as on rendered footage.

use nalgebra::Point3;
use vision::raster;

use super::cost::{CostWeights, FrameCost, Scratch, View, ViewObservation};
use super::params::{Part, Space};
use super::topo::{TopoFrame, TopoModel};
use super::{Tracker, TrackerOptions};
use crate::Proportions;
use crate::body::BodyModel;
use crate::phrases::{Phrase, Variation, phrase_motion};

/// One phrase danced by `body` at 30 fps, its full length.
fn phrase(body: &BodyModel, phrase: Phrase, variation: &Variation) -> motion::Motion {
    phrase_motion(&[phrase], variation, body.proportions(), 30.0, None)
}

fn cameras(n: usize, w: u32, h: u32) -> Vec<vision::Camera> {
    vision::ring(n, 3.6, 1.5, Point3::new(0.0, 0.0, 0.95), w, h, 60.0).unwrap()
}

/// Silhouette and contour of the skinned mesh in every camera.
fn observe(body: &BodyModel, cams: &[vision::Camera], frame: &[f64]) -> Vec<ViewObservation> {
    let fk = body.skeleton().forward_kinematics(frame);
    let verts = body.skin(&fk);
    let faces = body.mesh().faces();
    cams.iter()
        .map(|c| {
            let sil = raster::silhouette(c, &verts, faces).unwrap();
            let edges = raster::contour(c, &verts, faces).unwrap();
            ViewObservation::new(
                c.width as usize,
                c.height as usize,
                sil.data(),
                edges.data(),
                None,
            )
            .unwrap()
        })
        .collect()
}

/// One frame tracked by a tracker with `options` that comes to it with `history` (the
/// parameters of the two frames before), with no rival in the running.
fn track_after(
    body: &BodyModel,
    cams: &[vision::Camera],
    options: TrackerOptions,
    history: Vec<Vec<f64>>,
    obs: &[ViewObservation],
) -> super::FrameEstimate {
    let mut tracker = Tracker::new(body.clone(), cams.to_vec(), options).unwrap();
    let mut state = tracker.state();
    state.history = history;
    tracker.restore(state).unwrap();
    let est = tracker.track(obs, None);
    assert!(!est.initialised);
    est
}

fn mpjpe_mm(body: &BodyModel, a: &[f64], b: &[f64]) -> f64 {
    let sk = body.skeleton();
    let (fa, fb) = (sk.forward_kinematics(a), sk.forward_kinematics(b));
    let idx = motion::humaneva_indices(sk, motion::JointNaming::Lafan1);
    let joints: Vec<usize> = idx.iter().flatten().copied().collect();
    joints
        .iter()
        .map(|&j| (fa[j].translation.vector - fb[j].translation.vector).norm())
        .sum::<f64>()
        / joints.len() as f64
        * 1000.0
}

#[test]
fn each_term_is_lowest_at_the_truth_and_grows_with_the_error() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let motion = phrase(&body, Phrase::ArmCircles, &Variation::default());
    let truth = motion.channels(20).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let views: Vec<View> = cams.iter().cloned().map(View::new).collect();
    let space = Space::new(&body);
    let topo_model = TopoModel::new(&body).unwrap();
    let fk = body.skeleton().forward_kinematics(&truth);
    let mesh = geometry::TriMesh::new(body.skin(&fk), body.mesh().faces().to_vec()).unwrap();
    let shape = TopoFrame::from_mesh(&mesh).unwrap();
    let x0 = space.from_frame(&truth);
    // Perturb the left shoulder, the left knee and the root, one at a time, by growing amounts.
    // Silhouettes and edges are tested where a 1-D slice is unambiguous. The topology term compares where samples land on the shape: it answers a limb moved onto
    // another part of the body or out of the hull (elevation, the root, a bent knee), not a limb
    // swung through free air, whose samples still land on that limb.
    for (name, steps, terms) in [
        (
            "left_shoulder.z",
            [0.0, 15.0, 30.0, 60.0],
            &["silhouette", "edge"][..],
        ),
        // Lowering the arm past the torso makes the silhouettes overlap again, so only the
        // topology term must grow all the way (that ambiguity is what it is for).
        (
            "left_shoulder.y",
            [0.0, 15.0, 30.0, 60.0],
            &["topology"][..],
        ),
        (
            "left_knee.x",
            [0.0, 30.0, 60.0, 90.0],
            &["silhouette", "edge", "topology"][..],
        ),
        (
            "root.px",
            [0.0, 0.04, 0.1, 0.25],
            &["silhouette", "edge", "topology"][..],
        ),
    ] {
        let d = space.dofs().iter().position(|d| d.name == name).unwrap();
        for (term, weights) in [
            (
                "silhouette",
                CostWeights {
                    silhouette: 1.0,
                    edge: 0.0,
                    topology: 0.0,
                    keypoints: 0.0,
                },
            ),
            (
                "edge",
                CostWeights {
                    silhouette: 0.0,
                    edge: 1.0,
                    topology: 0.0,
                    keypoints: 0.0,
                },
            ),
            (
                "topology",
                CostWeights {
                    silhouette: 0.0,
                    edge: 0.0,
                    topology: 1.0,
                    keypoints: 0.0,
                },
            ),
        ] {
            if !terms.contains(&term) {
                continue;
            }
            let cost = FrameCost {
                body: &body,
                views: &views,
                observations: &obs,
                weights,
                topology: Some((&topo_model, &shape)),
                trim_worst_view: false,
            };
            let values: Vec<f64> = steps
                .iter()
                .map(|&delta| {
                    let mut x = x0.clone();
                    x[d] += delta;
                    let mut s = Scratch::default();
                    space.to_frame(&x, &mut s.frame);
                    cost.cost(&mut s)
                })
                .collect();
            // The silhouette term grows at every step. The edge term compares the proxy's
            // contour with the mesh's, so its minimum may sit a little off the truth: the first
            // step may lower it by at most 2 %, every later step must raise it. The topology term
            // sees a joint's rotation only once it moves a sample onto another part of the shape.
            for (k, w) in values.windows(2).enumerate() {
                let ok = match term {
                    "silhouette" => w[1] > w[0],
                    "edge" if k == 0 => w[1] > 0.98 * w[0],
                    "edge" => w[1] > w[0],
                    _ => w[1] >= w[0] - 1e-3,
                };
                assert!(ok, "{term} not monotone in {name}: {values:?}");
            }
            // A mean over the whole body: one limb far off must still show.
            assert!(
                values[3] > values[0] + 0.015,
                "{term} flat in {name}: {values:?}"
            );
        }
    }
}

#[test]
fn the_adaptive_tracker_follows_a_phrase_from_four_views() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let motion = phrase(
        &body,
        Phrase::PortDeBras,
        &Variation {
            facing_deg: 30.0,
            ..Variation::default()
        },
    );
    // The edge term is on here although it is off by default: these perfect observations' edges
    // are the mesh's own contours (no costume), and with silhouettes alone this tracker, given
    // every third frame at 160×120, is lost from the first frame on (281 mm); on rendered takes
    // the default silhouette-only cost is measured in the README.
    let options = TrackerOptions {
        weights: CostWeights {
            edge: 0.5,
            topology: 0.0,
            ..CostWeights::default()
        },
        ..TrackerOptions::default()
    };
    let mut tracker = Tracker::new(body.clone(), cams.clone(), options).unwrap();
    let mut errors = Vec::new();
    for f in (0..motion.frame_count()).step_by(3).take(12) {
        let truth = motion.channels(f).unwrap().to_vec();
        let obs = observe(&body, &cams, &truth);
        let est = tracker.track(&obs, None);
        errors.push(mpjpe_mm(&body, &est.channels, &truth));
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("per-frame MPJPE mm: {errors:.0?}, mean {mean:.1}");
    assert!(mean < 60.0, "mean MPJPE {mean:.1} mm: {errors:.0?}");
}

/// A tracker stopped after some frames and another one given its state (through JSON, as a
/// checkpoint keeps it) estimate the remaining frames exactly as one tracker running through,
/// an opposite-facing rival in the running included.
#[test]
fn a_restored_tracker_continues_bit_for_bit() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(3, 96, 72);
    let motion = phrase(&body, Phrase::Kick, &Variation::default());
    let obs: Vec<Vec<ViewObservation>> = (0..5)
        .map(|f| observe(&body, &cams, motion.channels(2 * f).unwrap()))
        .collect();
    let options = TrackerOptions {
        seed: 9,
        // Wide enough that the rival is still tracked when the state is taken.
        rival_margin: 10.0,
        ..TrackerOptions::default()
    };
    let mut through = Tracker::new(body.clone(), cams.clone(), options.clone()).unwrap();
    let all: Vec<_> = obs.iter().map(|o| through.track(o, None)).collect();

    let mut first = Tracker::new(body.clone(), cams.clone(), options.clone()).unwrap();
    let mut resumed: Vec<_> = obs[..2].iter().map(|o| first.track(o, None)).collect();
    assert!(first.state().rival.is_some_and(|r| r.path.len() == 2));
    let saved = serde_json::to_string(&first.state()).unwrap();
    drop(first);
    let mut second = Tracker::new(body.clone(), cams.clone(), options).unwrap();
    second
        .restore(serde_json::from_str(&saved).unwrap())
        .unwrap();
    resumed.extend(obs[2..].iter().map(|o| second.track(o, None)));
    assert_eq!(resumed, all);
    assert_eq!(second.state(), through.state());

    // A state of another search space is refused, and the tracker keeps its own.
    let before = second.state();
    let bad = super::TrackerState {
        rng: 1,
        history: vec![vec![0.0; 3]],
        rival: None,
    };
    assert!(second.restore(bad).is_err());
    let rival = |path: Vec<Vec<f64>>, estimate_path: Vec<Vec<f64>>| super::TrackerState {
        rival: Some(super::Rival {
            path,
            estimate_path,
            cost: 0.0,
            estimate_cost: 0.0,
        }),
        ..before.clone()
    };
    let n = second.space().len();
    for (path, estimate_path) in [
        (vec![vec![0.0; 3]], vec![vec![0.0; 3]]),
        (vec![vec![0.0; n]; 2], vec![vec![0.0; n]]),
        (vec![], vec![]),
        (vec![vec![0.0; n]; 9], vec![vec![0.0; n]; 9]),
    ] {
        assert!(second.restore(rival(path, estimate_path)).is_err());
    }
    assert_eq!(second.state(), before);
}

/// A tracker that took the wrong facing at the start cannot turn round by searching (its facing
/// hypotheses are 10° apart); the rival facing the other way, tracked alongside, takes over once
/// it explains the frames better, and the wrong one becomes the rival.
#[test]
fn the_rival_facing_takes_over_when_it_explains_the_frames_better() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let space = Space::new(&body);
    let yaw = space
        .dofs()
        .iter()
        .position(|d| d.name == "root.rz")
        .unwrap();
    let motion = phrase(&body, Phrase::Kick, &Variation::default());
    let params = |f: usize| space.from_frame(motion.channels(f).unwrap());
    let turned = |f: usize| {
        let mut x = params(f);
        x[yaw] += 180.0;
        x
    };
    let f = 35;
    let truth = motion.channels(f).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let track_from_the_wrong_facing = |rival: bool| {
        let mut tracker =
            Tracker::new(body.clone(), cams.clone(), TrackerOptions::default()).unwrap();
        let mut state = tracker.state();
        state.history = vec![turned(f - 2), turned(f - 1)];
        state.rival = rival.then(|| super::Rival {
            path: vec![params(f - 2), params(f - 1)],
            estimate_path: state.history.clone(),
            cost: 0.1,
            estimate_cost: 0.1,
        });
        tracker.restore(state).unwrap();
        let est = tracker.track(&obs, None);
        assert!(!est.initialised);
        (
            mpjpe_mm(&body, &est.channels, &truth),
            est.revises,
            tracker.state().rival,
        )
    };
    let (with, revises, rival) = track_from_the_wrong_facing(true);
    let (without, unrevised, _) = track_from_the_wrong_facing(false);
    eprintln!("MPJPE from the wrong facing: {with:.1} mm with the rival, {without:.1} without");
    assert!(
        with < 20.0 && without > 150.0,
        "{with:.1} vs {without:.1} mm"
    );
    // The frames reported before are revised to the rival's path: the right facing.
    assert_eq!(revises.len(), 2);
    for (k, channels) in revises.iter().enumerate() {
        let e = mpjpe_mm(&body, channels, motion.channels(f - 2 + k).unwrap());
        assert!(e < 1.0, "revised frame {}: {e:.2} mm", f - 2 + k);
    }
    assert!(unrevised.is_empty());
    // Far behind now, the wrong facing is dropped.
    assert!(rival.is_none(), "{rival:?}");
}

/// While tracking, the root and torso are searched once per facing hypothesis (their benefit on
/// fast turns is measured on rendered takes, see the README); an empty list is one search from
/// the prediction.
#[test]
fn each_facing_hypothesis_gets_its_own_torso_search() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(3, 96, 72);
    let motion = phrase(&body, Phrase::Turn, &Variation::default());
    let obs: Vec<Vec<ViewObservation>> = (0..3)
        .map(|f| observe(&body, &cams, motion.channels(f).unwrap()))
        .collect();
    let tracked_evaluations = |yaw_hypotheses: Vec<f64>| {
        let options = TrackerOptions {
            yaw_hypotheses,
            ..TrackerOptions::default()
        };
        let mut tracker = Tracker::new(body.clone(), cams.clone(), options).unwrap();
        let first = tracker.track(&obs[0], None);
        assert!(first.initialised);
        obs[1..]
            .iter()
            .map(|o| tracker.track(o, None).evaluations)
            .sum::<usize>()
    };
    let one = tracked_evaluations(Vec::new());
    let three = tracked_evaluations(vec![0.0, 10.0, -10.0]);
    let five = tracked_evaluations(vec![0.0, 10.0, -10.0, 20.0, -20.0]);
    assert!(one < three && three < five, "{one} < {three} < {five}");
}

/// A tracker that has the legs the wrong way round (the kicking leg taken for the standing one)
/// gets them back with the leg exchange, and keeps them wrong without it: each leg's own search
/// starts with the other leg in its place.
#[test]
fn the_leg_exchange_puts_swapped_legs_back() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let space = Space::new(&body);
    let motion = phrase(&body, Phrase::Kick, &Variation::default());
    // Frame 35: the kick on its way up, the legs far apart; the tracker comes to it with the
    // two frames before it estimated the wrong way round.
    let params = |f: usize| space.from_frame(motion.channels(f).unwrap());
    let f = 35;
    let (x, swapped) = (params(f), space.exchange_legs(&params(f)));
    let gap = x
        .iter()
        .zip(&swapped)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(gap > 40.0, "the kick parts the legs: {gap:.0}°");
    let truth = motion.channels(f).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let history = vec![
        space.exchange_legs(&params(f - 2)),
        space.exchange_legs(&params(f - 1)),
    ];
    let error_with = |exchange: bool| {
        let defaults = TrackerOptions::default();
        let options = TrackerOptions {
            leg_exchange: defaults.leg_exchange.filter(|_| exchange),
            ..defaults
        };
        let est = track_after(&body, &cams, options, history.clone(), &obs);
        mpjpe_mm(&body, &est.channels, &truth)
    };
    let (with, without) = (error_with(true), error_with(false));
    eprintln!("MPJPE from swapped legs: {with:.1} mm with the exchange, {without:.1} without");
    assert!(
        with < 15.0 && without > 100.0,
        "{with:.1} vs {without:.1} mm"
    );
}

/// A tracker that lost an arm (the right arm held at the far end of its limits while the dancer
/// swings both arms forward and up in a jump) gets it back by mirroring the other arm, and
/// searching from where it went wrong does not. (The arm reach, off here to tell the two apart,
/// finds that arm too: 12.6 mm without the mirror.)
#[test]
fn the_arm_mirror_brings_a_lost_arm_back() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let space = Space::new(&body);
    let motion = phrase(&body, Phrase::Jump, &Variation::default());
    let f = 36;
    let params = |f: usize| space.from_frame(motion.channels(f).unwrap());
    let lost = |f: usize| {
        let mut x = params(f);
        for d in space.of_part(Part::RightArm) {
            let dof = &space.dofs()[d];
            x[d] = if x[d] > 0.5 * (dof.lo + dof.hi) {
                dof.lo
            } else {
                dof.hi
            };
        }
        x
    };
    let (truth_x, lost_x) = (params(f), lost(f));
    let gap = truth_x
        .iter()
        .zip(&lost_x)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(gap > 45.0, "the arm is far out: {gap:.0}°");
    let truth = motion.channels(f).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let error_with = |mirror: bool| {
        let defaults = TrackerOptions::default();
        let options = TrackerOptions {
            arm_mirror: defaults.arm_mirror.filter(|_| mirror),
            arm_reach: None,
            ..defaults
        };
        let est = track_after(&body, &cams, options, vec![lost(f - 2), lost(f - 1)], &obs);
        mpjpe_mm(&body, &est.channels, &truth)
    };
    let (with, without) = (error_with(true), error_with(false));
    eprintln!("MPJPE from a lost arm: {with:.1} mm with the mirror, {without:.1} without");
    assert!(
        with < 15.0 && without > 30.0,
        "{with:.1} vs {without:.1} mm"
    );
}

/// The height measured from the mesh's silhouettes at 640×480 (where `orchesis estimate` measures
/// it) is within a few millimetres of the mesh's top; at the 160×120 working size a pixel spans
/// about 27 mm at the cameras' distance, and the measurement is only as good as that.
#[test]
fn silhouette_height_is_finer_at_full_resolution() {
    let mut worst = [0.0f64; 2];
    for height in [1.55, 1.62, 1.7, 1.78, 1.86] {
        let body = BodyModel::new(&Proportions::from_height(height)).unwrap();
        let space = Space::new(&body);
        let mut frame = Vec::new();
        space.to_frame(&space.rest(), &mut frame);
        let fk = body.skeleton().forward_kinematics(&frame);
        let verts = body.skin(&fk);
        let top = verts.iter().map(|v| v.z).fold(f64::NEG_INFINITY, f64::max);
        for (k, (w, h)) in [(640, 480), (160, 120)].into_iter().enumerate() {
            let cams = cameras(4, w, h);
            let masks: Vec<raster::Mask> = cams
                .iter()
                .map(|c| raster::silhouette(c, &verts, body.mesh().faces()).unwrap())
                .collect();
            let measured = super::silhouette_height(&cams, &masks).unwrap();
            worst[k] = worst[k].max((measured - top).abs() * 1000.0);
        }
    }
    eprintln!(
        "worst height error: {:.1} mm at 640×480, {:.1} mm at 160×120",
        worst[0], worst[1]
    );
    assert!(worst[0] < 4.0, "{:.1} mm at 640×480", worst[0]);
    assert!(
        worst[1] > 2.0 * worst[0],
        "no finer at 640×480: {worst:.1?}"
    );
}

/// A fixed annealing run evaluates its first layer in full and, in every later layer, all but
/// the elite (whose cost it already has); the cost it returns is its best pose's true cost. A
/// start whose cost is known is not evaluated either.
#[test]
fn annealing_does_not_evaluate_known_costs_again() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(3, 96, 72);
    let motion = phrase(&body, Phrase::ArmCircles, &Variation::default());
    let truth = motion.channels(10).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let views: Vec<View> = cams.iter().cloned().map(View::new).collect();
    let space = Space::new(&body);
    let cost = FrameCost {
        body: &body,
        views: &views,
        observations: &obs,
        weights: CostWeights::default(),
        topology: None,
        trim_worst_view: false,
    };
    let dims = space.of_part(Part::LeftArm);
    let mut start = space.from_frame(&truth);
    for &d in &dims {
        start[d] += 0.3;
    }
    space.clamp(&mut start);
    let sigma: Vec<f64> = dims.iter().map(|&d| space.dofs()[d].sigma).collect();
    let floor: Vec<f64> = sigma.iter().map(|s| s * 0.02).collect();
    let shape = super::apf::Anneal {
        particles: 30,
        layers: 4,
        alpha: 0.5,
        min_improvement: None,
        kld: None,
    };
    let mut rng = geometry::rng::SplitMix64::new(5);
    let no_key = |_: &[f64]| Vec::new();
    let from = super::apf::Start {
        x: &start,
        cost: None,
    };
    let r = super::apf::anneal(
        &space, &cost, from, &dims, &sigma, &floor, &shape, &mut rng, &no_key,
    );
    assert_eq!(r.layers, 4);
    // 30 in the first layer, 29 in each of the three after it, and the final weighted mean.
    assert_eq!(r.evaluations, 30 + 3 * 29 + 1);
    let again = super::apf::evaluate(&space, &cost, std::slice::from_ref(&r.best))[0];
    assert_eq!(r.best_cost, again);
    let at_start = super::apf::evaluate(&space, &cost, std::slice::from_ref(&start))[0];
    assert!(r.best_cost < at_start, "{} < {at_start}", r.best_cost);
    // Given the start's cost, as the hierarchical search hands on a part's best to the next
    // part, the run is the same with one evaluation fewer.
    let known = super::apf::Start {
        x: &start,
        cost: Some(at_start),
    };
    let mut rng = geometry::rng::SplitMix64::new(5);
    let k = super::apf::anneal(
        &space, &cost, known, &dims, &sigma, &floor, &shape, &mut rng, &no_key,
    );
    assert_eq!(k.evaluations, r.evaluations - 1);
    assert_eq!((k.best, k.best_cost), (r.best, r.best_cost));
}

/// Confidence is per joint: with the right arm put where the performer's is not, the right
/// wrist's and elbow's confidence falls well below the left's (every joint's falls a little, with
/// the frame's fit), while at the truth both sides are alike and high.
#[test]
fn confidence_is_lower_for_a_joint_the_silhouettes_do_not_support() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let space = Space::new(&body);
    let motion = phrase(&body, Phrase::Jump, &Variation::default());
    let truth = motion.channels(36).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let tracker = Tracker::new(body.clone(), cams.clone(), TrackerOptions::default()).unwrap();
    let cost = FrameCost {
        body: &body,
        views: &tracker.views,
        observations: &obs,
        weights: CostWeights::default(),
        topology: None,
        trim_worst_view: true,
    };
    let truth_x = space.from_frame(&truth);
    // The right arm raised straight out to the side, the elbow straight.
    let mut off = truth_x.clone();
    for d in space.of_part(Part::RightArm) {
        off[d] = 0.0;
    }
    space.clamp(&mut off);
    let confidence = |x: &[f64]| {
        let terms = super::terms_of(&space, &cost, x);
        tracker.confidence(&cost, x, &terms)
    };
    let sk = body.skeleton();
    let at = |name: &str| sk.joints().iter().position(|j| j.name == name).unwrap();
    let (at_truth, at_off) = (confidence(&truth_x), confidence(&off));
    assert_eq!(at_truth.len(), sk.joints().len());
    eprintln!("confidence at the truth {at_truth:.2?}, with the right arm off {at_off:.2?}");
    for (l, r) in [("LeftHand", "RightHand"), ("LeftForeArm", "RightForeArm")] {
        let (l, r) = (at(l), at(r));
        assert!(
            at_truth[l] > 0.5 && (at_truth[l] - at_truth[r]).abs() < 0.1,
            "at the truth {l}: {:.2}, {r}: {:.2}",
            at_truth[l],
            at_truth[r]
        );
        assert!(
            at_off[r] < at_off[l] - 0.15,
            "arm off: {l}: {:.2}, {r}: {:.2}",
            at_off[l],
            at_off[r]
        );
    }
    // The legs do not move: their joints keep their confidence, but for the frame's fit.
    let foot = at("LeftFoot");
    assert!(at_off[foot] > 0.5 * at_truth[foot], "{:.2}", at_off[foot]);
}

/// The arm recovery: at a frame with the arms down, the right arm held straight up (off the
/// performer's silhouette in most views) is searched again from hanging and found; at the truth no
/// arm lacks support, and nothing is spent.
#[test]
fn the_arm_recovery_searches_again_an_arm_the_silhouettes_do_not_support() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let space = Space::new(&body);
    let motion = phrase(&body, Phrase::Jump, &Variation::default());
    let truth = motion.channels(3).unwrap().to_vec();
    let obs = observe(&body, &cams, &truth);
    let tracker = Tracker::new(body.clone(), cams.clone(), TrackerOptions::default()).unwrap();
    let recovery = TrackerOptions::default().arm_recovery.unwrap();
    let cost = FrameCost {
        body: &body,
        views: &tracker.views,
        observations: &obs,
        weights: CostWeights::default(),
        topology: None,
        trim_worst_view: true,
    };
    let cost_of = |x: &[f64]| super::apf::evaluate(&space, &cost, &[x.to_vec()])[0];
    let recover = |x: &[f64]| {
        let mut rng = geometry::rng::SplitMix64::new(7);
        let mut evaluations = 0;
        let (y, c) =
            tracker.recover_arms(&cost, x, cost_of(x), recovery, &mut rng, &mut evaluations);
        (y, c, evaluations)
    };
    let truth_x = space.from_frame(&truth);
    let (_, _, spent) = recover(&truth_x);
    assert_eq!(spent, 0, "no arm of the truth lacks support");
    let mut up = truth_x.clone();
    for d in space.of_part(Part::RightArm) {
        up[d] = if space.dofs()[d].name == "right_shoulder.y" {
            80.0
        } else {
            0.0
        };
    }
    space.clamp(&mut up);
    let (y, c, spent) = recover(&up);
    let mut frame = Vec::new();
    space.to_frame(&up, &mut frame);
    let before = mpjpe_mm(&body, &frame, &truth);
    space.to_frame(&y, &mut frame);
    let after = mpjpe_mm(&body, &frame, &truth);
    eprintln!("arm up: {before:.1} mm; recovered: {after:.1} mm, {spent} evaluations");
    assert!(spent > 0 && c < cost_of(&up));
    assert!(
        before > 50.0 && after < 20.0,
        "{before:.1} -> {after:.1} mm"
    );
}

#[test]
fn the_arm_reach_searches_an_arm_where_the_silhouettes_say_it_is() {
    let body = BodyModel::new(&Proportions::default()).unwrap();
    let cams = cameras(4, 160, 120);
    let space = Space::new(&body);
    // Port de bras frame 80: the arms up in fifth.
    let truth = phrase(&body, Phrase::PortDeBras, &Variation::default())
        .channels(80)
        .unwrap()
        .to_vec();
    let obs = observe(&body, &cams, &truth);
    let tracker = Tracker::new(body.clone(), cams.clone(), TrackerOptions::default()).unwrap();
    let reach = TrackerOptions::default().arm_reach.unwrap();
    let cost = FrameCost {
        body: &body,
        views: &tracker.views,
        observations: &obs,
        weights: CostWeights::default(),
        topology: None,
        trim_worst_view: true,
    };
    let cost_of = |x: &[f64]| super::apf::evaluate(&space, &cost, &[x.to_vec()])[0];
    let truth_x = space.from_frame(&truth);
    assert!(
        tracker.unexplained_point(&cost, &truth_x, reach).is_none(),
        "the truth leaves nothing out"
    );
    let mut down = truth_x.clone();
    tracker.hang_arm(&mut down, Part::RightArm);
    let mut rng = geometry::rng::SplitMix64::new(7);
    let mut evaluations = 0;
    let (y, c) = tracker
        .reach_arms(
            &cost,
            &down,
            cost_of(&down),
            reach,
            &mut rng,
            &mut evaluations,
        )
        .expect("the raised arm is found");
    let mut frame = Vec::new();
    space.to_frame(&down, &mut frame);
    let before = mpjpe_mm(&body, &frame, &truth);
    space.to_frame(&y, &mut frame);
    let after = mpjpe_mm(&body, &frame, &truth);
    eprintln!("arm down: {before:.1} mm; reached: {after:.1} mm, {evaluations} evaluations");
    assert!(c < cost_of(&down));
    assert!(
        before > 50.0 && after < 20.0,
        "{before:.1} -> {after:.1} mm"
    );
}

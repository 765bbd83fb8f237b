//! Notation of a synthetic Kinect-named body whose movement is known: the right arm rises forward
//! and comes back, the body turns a quarter to the left, then jumps.

use laban::{Direction, Level, NotateOptions, Part, Rotation, SymbolKind, TempoSource, notate};
use motion::{Joint, KINECT_V2_NAMES, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::{Rotation3, Vector3};

const FPS: f64 = 30.0;

/// Index of a Kinect joint by name.
fn j(name: &str) -> usize {
    KINECT_V2_NAMES.iter().position(|n| *n == name).unwrap()
}

/// A standing body facing +X (left = +Y), Z up, metres; the right arm at `raise` (0 = down, 1 =
/// forward horizontal), turned by `yaw_deg` about the vertical, lifted by `lift` metres.
fn pose(raise: f64, yaw_deg: f64, lift: f64) -> Vec<Vector3<f64>> {
    let mut p = vec![Vector3::zeros(); 25];
    let set = |p: &mut Vec<Vector3<f64>>, n: &str, x: f64, y: f64, z: f64| {
        p[j(n)] = Vector3::new(x, y, z)
    };
    set(&mut p, "SpineBase", 0.0, 0.0, 1.0);
    set(&mut p, "SpineMid", 0.0, 0.0, 1.25);
    set(&mut p, "SpineShoulder", 0.0, 0.0, 1.45);
    set(&mut p, "Neck", 0.0, 0.0, 1.52);
    set(&mut p, "Head", 0.0, 0.0, 1.68);
    for (side, y) in [("Left", 1.0), ("Right", -1.0)] {
        set(&mut p, &format!("Shoulder{side}"), 0.0, 0.2 * y, 1.45);
        set(&mut p, &format!("Hip{side}"), 0.0, 0.1 * y, 0.95);
        set(&mut p, &format!("Knee{side}"), 0.02, 0.1 * y, 0.52);
        set(&mut p, &format!("Ankle{side}"), 0.0, 0.1 * y, 0.08);
        set(&mut p, &format!("Foot{side}"), 0.1, 0.1 * y, 0.02);
    }
    // Arms hang; the right one swings forward about the shoulder by `raise` × 90°.
    for (side, y, r) in [("Left", 1.0, 0.0), ("Right", -1.0, raise)] {
        let a = r * std::f64::consts::FRAC_PI_2;
        let sh = Vector3::new(0.0, 0.2 * y, 1.45);
        let dir = Vector3::new(a.sin(), 0.0, -a.cos());
        for (n, len) in [
            ("Elbow", 0.28),
            ("Wrist", 0.53),
            ("Hand", 0.6),
            ("HandTip", 0.68),
            ("Thumb", 0.62),
        ] {
            let q = sh + dir * len;
            p[j(&format!("{n}{side}"))] = q;
        }
    }
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians());
    p.iter()
        .map(|v| rot * v + Vector3::new(0.0, 0.0, lift))
        .collect()
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

fn take() -> Motion {
    let mut positions = Vec::new();
    for f in 0..180 {
        let t = f as f64;
        // Raise over frames 10–30, hold to 50, lower over 50–70.
        let raise = smoothstep((t - 10.0) / 20.0) - smoothstep((t - 50.0) / 20.0);
        // A quarter turn to the left over frames 80–110.
        let yaw = 90.0 * smoothstep((t - 80.0) / 30.0);
        // A jump over frames 130–142: up 25 cm and back.
        let lift = if (130.0..=142.0).contains(&t) {
            0.25 * ((t - 130.0) / 12.0 * std::f64::consts::PI).sin()
        } else {
            0.0
        };
        positions.extend(pose(raise, yaw, lift));
    }
    let skeleton = Skeleton::new(
        KINECT_V2_NAMES
            .iter()
            .map(|n| Joint {
                name: (*n).into(),
                parent: None,
                offset: Vector3::zeros(),
                channels: vec![],
                end_site: false,
            })
            .collect(),
    )
    .unwrap();
    Motion::new(
        skeleton,
        FPS,
        SourceFrame::WORLD,
        MotionData::Positions {
            positions,
            confidence: None,
        },
    )
    .unwrap()
}

#[test]
fn arm_raise_turn_and_jump_are_notated() {
    let score = notate(&take(), &NotateOptions::default()).unwrap();
    let ms = |f: f64| f * 1000.0 / FPS;

    // The right upper arm starts hanging (place low), reaches forward middle, returns.
    assert_eq!(
        score
            .start_position
            .get(&Part::RightUpperArm)
            .map(|p| (p.dir, p.level)),
        Some((Direction::Place, Level::Low))
    );
    let dirs: Vec<(Direction, Level)> = score
        .column(Part::RightUpperArm)
        .filter(|s| s.kind == SymbolKind::Direction)
        .map(|s| (s.dir, s.level))
        .collect();
    assert!(
        dirs.contains(&(Direction::Forward, Level::Middle)),
        "right upper arm: {dirs:?}"
    );
    let forward = score
        .column(Part::RightUpperArm)
        .find(|s| s.dir == Direction::Forward && s.kind == SymbolKind::Direction)
        .unwrap();
    // It arrives when the raise ends (frame 30), within a keyframe's smoothing.
    assert!(
        (forward.t_end_ms - ms(30.0)).abs() <= 150.0,
        "forward arrives at {} ms",
        forward.t_end_ms
    );
    // The left arm never moves: it is only ever place low.
    assert!(
        score
            .column(Part::LeftUpperArm)
            .all(|s| s.dir == Direction::Place && s.level == Level::Low)
    );
    // The per-frame track at the top of the raise.
    assert_eq!(
        score.frames[40]
            .parts
            .get(&Part::RightForearm)
            .map(|p| (p.dir, p.level)),
        Some((Direction::Forward, Level::Middle))
    );

    // One quarter turn to the left, during frames 80–110.
    assert_eq!(score.turns.len(), 1, "{:?}", score.turns);
    let turn = &score.turns[0];
    assert_eq!((turn.rotation, turn.eighths), (Rotation::Left, 2));
    assert!(
        turn.t_start_ms >= ms(78.0) && turn.t_end_ms <= ms(112.0),
        "{turn:?}"
    );

    // One jump: both ankles more than 6 cm up from about frame 131 to 141.
    assert_eq!(score.jumps.len(), 1, "{:?}", score.jumps);
    let jump = &score.jumps[0];
    assert!(
        jump.t_start_ms >= ms(130.0) && jump.t_end_ms <= ms(143.0),
        "{jump:?}"
    );

    // Supports: the feet carry weight, standing in place, straight knees.
    let supports: Vec<_> = score.column(Part::RightSupport).collect();
    assert!(!supports.is_empty());
    assert!(
        supports
            .iter()
            .all(|s| s.dir == Direction::Place && s.level == Level::Middle),
        "{supports:?}"
    );
    assert!(score.columns.contains(&Part::LeftSupport));

    // The JSON round-trips; no tempo was given.
    assert_ne!(score.tempo.source, TempoSource::Given);
    assert_eq!(laban::Score::from_json(&score.to_json()).unwrap(), score);
}

#[test]
fn a_given_tempo_sets_the_half_beat_grid() {
    let opts = NotateOptions {
        tempo_bpm: Some(60.0),
        ..NotateOptions::default()
    };
    let score = notate(&take(), &opts).unwrap();
    assert_eq!(score.tempo.source, TempoSource::Given);
    for s in &score.symbols {
        assert_eq!((s.start_beat * 2.0).fract(), 0.0, "{s:?}");
        assert!(
            s.dur_beats >= 0.5 && (s.dur_beats * 2.0).fract() == 0.0,
            "{s:?}"
        );
        // At 60 bpm a beat is a second: the grid is within a quarter beat of the times.
        assert!(
            (s.start_beat * 1000.0 - s.t_start_ms).abs() <= 250.0,
            "{s:?}"
        );
    }
}

#[test]
fn bad_options_and_skeletons_are_errors() {
    let m = take();
    for opts in [
        NotateOptions {
            tempo_bpm: Some(0.0),
            ..NotateOptions::default()
        },
        NotateOptions {
            hysteresis_deg: 30.0,
            ..NotateOptions::default()
        },
        NotateOptions {
            keyframe_sigma: f64::NAN,
            ..NotateOptions::default()
        },
    ] {
        assert!(matches!(
            notate(&m, &opts),
            Err(laban::NotateError::BadOption { .. })
        ));
    }
    let headless = Skeleton::new(vec![Joint {
        name: "SpineBase".into(),
        parent: None,
        offset: Vector3::zeros(),
        channels: vec![],
        end_site: false,
    }])
    .unwrap();
    let m = Motion::new(
        headless,
        30.0,
        SourceFrame::WORLD,
        MotionData::Positions {
            positions: vec![Vector3::zeros(); 3],
            confidence: None,
        },
    )
    .unwrap();
    assert!(matches!(
        notate(&m, &NotateOptions::default()),
        Err(laban::NotateError::MissingJoints(_))
    ));
}

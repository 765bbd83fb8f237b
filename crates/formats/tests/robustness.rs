//! Robustness: a hand-made corpus of malformed files per format must give errors (never panics), and
//! a bounded proptest fuzz pass (random bytes and mutations of valid files) must never panic or hang.
//! Files that declare huge sizes must fail or succeed quickly without allocating for the declaration.

use std::time::{Duration, Instant};

use formats::{bvh, c3d, calibration, json, keypoints, kinect, trc};
use proptest::prelude::*;

const BVH: &str = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  JOINT Spine\n  {\n    OFFSET 0 10 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 5 0\n    }\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.01\n0 0 0 0 0 0 1 2 3\n1 1 1 1 1 1 4 5 6\n";

const TRC: &str = "PathFileType\t4\t(X/Y/Z)\tt.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n100\t100\t2\t2\tmm\t100\t1\t2\nFrame#\tTime\tA\t\t\tB\t\t\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n1\t0\t1\t2\t3\t4\t5\t6\n2\t0.01\t1\t2\t3\t4\t5\t6\n";

fn kinect_row(t: i64) -> String {
    let mut s = t.to_string();
    for j in 0..25 {
        s.push_str(&format!(",{},{},{},2", j as f64 * 0.01, 0.5, 2.0));
    }
    s.push_str(",\n");
    s
}

fn c3d_file() -> Vec<u8> {
    let spec = c3d::C3dSpec {
        processor: c3d::Processor::Intel,
        float_storage: false,
        scale: 0.1,
        rate: 100.0,
        labels: vec!["A".into(), "B".into()],
        units: "mm".into(),
        positions: vec![[1.0, 2.0, 3.0]; 8],
        analog: None,
        events: vec![("E".into(), "General".into(), 0.01)],
    };
    let mut out = Vec::new();
    c3d::write(&mut out, &spec).unwrap();
    out
}

const OPENCV_YAML: &str = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0.,\n      500., 240., 0., 0., 1. ]\ndist_coeffs: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\n";

/// Byte offset of the data section of an Intel C3D file (header word 9).
fn data_start(c3d: &[u8]) -> usize {
    (usize::from(u16::from_le_bytes([c3d[16], c3d[17]])) - 1) * 512
}

const TOML: &str = "[cam_01]\nname = \"a\"\nsize = [ 640.0, 480.0,]\nmatrix = [ [ 500.0, 0.0, 320.0,], [ 0.0, 500.0, 240.0,], [ 0.0, 0.0, 1.0,],]\ndistortions = [ 0.0, 0.0, 0.0, 0.0,]\nrotation = [ 0.0, 0.0, 0.0,]\ntranslation = [ 0.0, 0.0, 2.0,]\n";

/// Runs every reader on `bytes`; returns how many accepted it. Panics propagate (and fail the test).
fn all_readers(bytes: &[u8]) -> usize {
    let mut ok = 0;
    ok += usize::from(bvh::read(bytes).is_ok());
    ok += usize::from(trc::read(bytes).is_ok());
    ok += usize::from(c3d::read(bytes).is_ok());
    ok += usize::from(kinect::read(bytes).is_ok());
    ok += usize::from(json::read(bytes).is_ok());
    ok += usize::from(keypoints::read_openpose_frame(bytes).is_ok());
    ok += usize::from(keypoints::read_coco_results(bytes).is_ok());
    ok += usize::from(calibration::read_pose2sim_toml(bytes).is_ok());
    ok += usize::from(calibration::read_opencv_json(bytes, "c").is_ok());
    ok += usize::from(calibration::read_opencv_yaml(bytes, "c").is_ok());
    ok += usize::from(calibration::read_qualisys_qca(bytes).is_ok());
    ok += usize::from(formats::MocapFormat::sniff(bytes).is_some());
    ok
}

const QCA: &str = r#"<calibration><cameras><camera serial="1"><fov_video left="0" top="0" right="639" bottom="479"/><transform x="0" y="-3000" z="1000" r11="1" r12="0" r13="0" r21="0" r22="0" r23="1" r31="0" r32="-1" r33="0"/><intrinsic focalLengthU="32000" focalLengthV="32000" centerPointU="20480" centerPointV="15360" radialDistortion1="0" radialDistortion2="0" tangentalDistortion1="0" tangentalDistortion2="0"/></camera></cameras></calibration>"#;

fn expect_err<T: std::fmt::Debug, E: std::fmt::Display>(name: &str, r: Result<T, E>, needle: &str) {
    match r {
        Ok(v) => panic!("{name}: expected an error, got {v:?}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(needle),
                "{name}: error `{msg}` should mention `{needle}`"
            );
        }
    }
}

#[test]
fn valid_fixtures_are_valid() {
    assert_eq!(
        calibration::read_qualisys_qca(QCA.as_bytes())
            .unwrap()
            .len(),
        1
    );
    assert!(bvh::read(BVH.as_bytes()).is_ok());
    assert!(trc::read(TRC.as_bytes()).is_ok());
    assert!(c3d::read(c3d_file().as_slice()).is_ok());
    assert!(kinect::read((kinect_row(0) + &kinect_row(333_333)).as_bytes()).is_ok());
    assert!(calibration::read_pose2sim_toml(TOML.as_bytes()).is_ok());
    assert!(calibration::read_opencv_yaml(OPENCV_YAML.as_bytes(), "c").is_ok());
}

#[test]
fn bvh_corpus() {
    let cases: Vec<(&str, String, &str)> = vec![
        ("empty", String::new(), "HIERARCHY"),
        ("truncated header", BVH[..60].to_owned(), "line"),
        ("truncated row", BVH[..BVH.len() - 4].to_owned(), "line 20"),
        ("garbled number", BVH.replace("4 5 6", "4 5x 6"), "5x"),
        ("nan", BVH.replace("4 5 6", "4 NaN 6"), "line 20"),
        ("inf", BVH.replace("4 5 6", "4 inf 6"), "line 20"),
        ("long row", BVH.replace("4 5 6", "4 5 6 7"), "line 20"),
        (
            "channel count",
            BVH.replace("CHANNELS 3", "CHANNELS 4"),
            "line 9",
        ),
        (
            "huge channel count",
            BVH.replace("CHANNELS 3", "CHANNELS 4000000000"),
            "line 9",
        ),
        (
            "bad channel",
            BVH.replace(
                "Zrotation Xrotation Yrotation",
                "Zrotation Xrotation Wrotation",
            ),
            "Wrotation",
        ),
        (
            "unbalanced",
            BVH.replace("    }\n  }\n}", "    }\n  }"),
            "line",
        ),
        (
            "offset",
            BVH.replace("OFFSET 0 10 0", "OFFSET 0 10"),
            "line 8",
        ),
        (
            "no frame time",
            BVH.replace("Frame Time: 0.01", "Frame Time: 0"),
            "line 18",
        ),
        (
            "bad frames",
            BVH.replace("Frames: 2", "Frames: many"),
            "line 17",
        ),
        (
            "binary junk",
            String::from_utf8_lossy(&[0xff, 0x00, 0x13, 0x37, 0x80, 0x0a, 0x00]).into_owned(),
            "HIERARCHY",
        ),
        (
            "channels in end site",
            BVH.replace("OFFSET 0 5 0", "OFFSET 0 5 0\n CHANNELS 1 Xrotation"),
            "End Site",
        ),
    ];
    for (name, text, needle) in cases {
        expect_err(name, bvh::read(text.as_bytes()), needle);
    }
    // A huge declared frame count is a warning, and must not allocate for the declaration.
    let start = Instant::now();
    let imp = bvh::read(
        BVH.replace("Frames: 2", "Frames: 999999999999999")
            .as_bytes(),
    )
    .unwrap();
    assert_eq!(imp.motion.frame_count(), 2);
    assert!(imp.warnings.iter().any(|w| w.contains("999999999999999")));
    assert!(start.elapsed() < Duration::from_secs(1));
    // A megabyte of junk without whitespace in the motion section is an error, not a growing buffer.
    let junk = format!(
        "{}{}",
        &BVH[..BVH.find("0 0 0 0").unwrap()],
        "9".repeat(3 << 20)
    );
    expect_err("endless token", bvh::read(junk.as_bytes()), "line 19");
}

#[test]
fn trc_corpus() {
    let cases: Vec<(&str, String, &str)> = vec![
        ("empty", String::new(), "PathFileType"),
        ("not trc", "hello\n1\n2\n3\n4\n".into(), "PathFileType"),
        ("garbled", TRC.replace("\t5\t6\n2", "\t5x\t6\n2"), "line 7"),
        (
            "too many fields",
            TRC.replace("5\t6\n2", "5\t6\t7\n2"),
            "line 7",
        ),
        (
            "huge markers",
            TRC.replace("100\t100\t2\t2", "100\t100\t2\t2000000000"),
            "marker count",
        ),
        (
            "marker names",
            TRC.replace("2\t2\tmm", "2\t3\tmm"),
            "line 4",
        ),
        (
            "bad rate",
            TRC.replace("100\t100\t2", "-1\t-1\t2"),
            "DataRate",
        ),
        ("bad unit", TRC.replace("\tmm\t", "\tparsecs\t"), "Units"),
        ("nan", TRC.replace("\t5\t6\n2", "\tnan\t6\n2"), "line 7"),
        ("truncated header", TRC[..100].to_owned(), "line"),
    ];
    for (name, text, needle) in cases {
        expect_err(name, trc::read(text.as_bytes()), needle);
    }
}

#[test]
fn c3d_corpus() {
    let good = c3d_file();
    let mut cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty", vec![], "header"),
        ("truncated header", good[..300].to_vec(), "header"),
        ("truncated params", good[..600].to_vec(), "parameter"),
        // 4 frames × 2 points × 8 bytes from the data-start block; the rest of the block is padding.
        (
            "truncated data",
            good[..data_start(&good) + 61].to_vec(),
            "frame 4 of 4",
        ),
        ("junk", vec![0xAB; 4096], "key byte"),
    ];
    let mut bad_key = good.clone();
    bad_key[1] = 0x51;
    cases.push(("key", bad_key, "0x50"));
    let mut bad_proc = good.clone();
    bad_proc[512 + 3] = 99;
    cases.push(("processor", bad_proc, "processor type 99"));
    let mut huge_points = good.clone();
    huge_points[2..4].copy_from_slice(&65535u16.to_le_bytes());
    cases.push(("huge point count", huge_points, "frame 1 of 4"));
    let mut huge_frames = good.clone();
    huge_frames[8..10].copy_from_slice(&65535u16.to_le_bytes());
    // The block padding after the 4 real frames reads as more (zero) frames; then the file ends.
    cases.push(("huge frame count", huge_frames, "of 65535 declared"));
    let mut backwards = good.clone();
    backwards[6..8].copy_from_slice(&9u16.to_le_bytes());
    backwards[8..10].copy_from_slice(&3u16.to_le_bytes());
    cases.push(("last before first", backwards, "precedes"));
    let mut zero_scale = good.clone();
    zero_scale[12..16].copy_from_slice(&0f32.to_le_bytes());
    // POINT:SCALE in the parameters overrides the header, so corrupt the parameter block start instead.
    zero_scale[0] = 200;
    cases.push(("parameter block past end", zero_scale, "parameter section"));
    let mut data_overlap = good.clone();
    data_overlap[16..18].copy_from_slice(&1u16.to_le_bytes());
    cases.push(("data overlaps params", data_overlap, "overlaps"));
    let mut analog_mismatch = good.clone();
    analog_mismatch[4..6].copy_from_slice(&7u16.to_le_bytes());
    cases.push(("analog without channels", analog_mismatch, "ANALOG:USED"));
    for (name, bytes, needle) in cases {
        let start = Instant::now();
        expect_err(name, c3d::read(bytes.as_slice()), needle);
        assert!(
            start.elapsed() < Duration::from_secs(1),
            "{name} took too long"
        );
    }
    // Group id −128 (found by the fuzz pass: negating it overflowed an i8) must not panic.
    let mut group_min = good.clone();
    group_min[512 + 5] = 0x80;
    let _ = c3d::read(group_min.as_slice());
    // A parameter whose dimensions claim far more data than the section holds.
    let mut dims = good.clone();
    let pos = dims.windows(4).position(|w| w == b"USED").unwrap();
    // name(4) + offset(2) + type(1) + ndims(1): make USED a 3-dimensional 255×255×255 float array.
    dims[pos + 6] = 4;
    dims[pos + 7] = 3;
    dims[pos + 8] = 255;
    dims[pos + 9] = 255;
    dims[pos + 10] = 255;
    expect_err("huge parameter", c3d::read(dims.as_slice()), "runs past");
    // Twenty dimensions of 255: the element count overflows 64 bits (found by the fuzz pass).
    let mut overflow = good.clone();
    overflow[pos + 7] = 20;
    for k in 0..20 {
        overflow[pos + 8 + k] = 255;
    }
    expect_err(
        "overflowing dimensions",
        c3d::read(overflow.as_slice()),
        "overflow",
    );
}

#[test]
fn text_and_json_corpora() {
    let row = kinect_row(0);
    expect_err(
        "kinect fields",
        kinect::read(row.replacen(",2,", ",", 1).as_bytes()),
        "fields",
    );
    expect_err(
        "kinect garbled",
        kinect::read(row.replacen("0.5", "0..5", 1).as_bytes()),
        "0..5",
    );
    expect_err(
        "kinect state",
        kinect::read(row.replacen(",2,2,0.01,", ",2,7,0.01,", 1).as_bytes()),
        "tracking state",
    );
    expect_err(
        "kinect time order",
        kinect::read((kinect_row(5) + &kinect_row(5)).as_bytes()),
        "line 2",
    );
    expect_err("json junk", json::read(&b"\x00\x01{"[..]), "JSON");
    expect_err("json version", json::read(&br#"{"format":"orchesis.motion","version":9,"fps":1,"frame_count":0,"source":{"axes":"z-up","unit":"m","metres_per_unit":1},"data":"channels","skeleton":{"joints":[]},"frames":[]}"#[..]), "version");
    expect_err(
        "openpose count",
        keypoints::read_openpose_frame(&br#"{"people":[{"pose_keypoints_2d":[1,2]}]}"#[..]),
        "multiple of 3",
    );
    expect_err(
        "openpose type",
        keypoints::read_openpose_frame(&br#"{"people":[{"pose_keypoints_2d":[1,"a",1]}]}"#[..]),
        "finite",
    );
    expect_err(
        "toml truncated",
        calibration::read_pose2sim_toml(&TOML.as_bytes()[..80]),
        "TOML",
    );
    expect_err(
        "toml matrix",
        calibration::read_pose2sim_toml(TOML.replace(", [ 0.0, 0.0, 1.0,],]", ",]").as_bytes()),
        "cam_01",
    );
    expect_err(
        "toml size",
        calibration::read_pose2sim_toml(TOML.replace("640.0", "-640.0").as_bytes()),
        "size",
    );
    expect_err(
        "opencv",
        calibration::read_opencv_json(
            &br#"{"camera_matrix":{"rows":2,"cols":2,"data":[1,2,3,4]}}"#[..],
            "c",
        ),
        "camera_matrix",
    );
}

fn mutate(base: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let len = base.len();
    proptest::collection::vec((0..len.max(1), any::<u8>(), 0u8..4), 1..8).prop_map(move |edits| {
        let mut b = base.clone();
        for (pos, byte, kind) in edits {
            if b.is_empty() {
                break;
            }
            let p = pos % b.len();
            match kind {
                0 => b[p] = byte,
                1 => b.truncate(p),
                2 => b.insert(p, byte),
                _ => {
                    b.remove(p);
                }
            }
        }
        b
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn fuzz_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        all_readers(&bytes);
    }

    #[test]
    fn fuzz_mutated_bvh(bytes in mutate(BVH.as_bytes().to_vec())) {
        let _ = bvh::read(bytes.as_slice());
    }

    #[test]
    fn fuzz_mutated_trc(bytes in mutate(TRC.as_bytes().to_vec())) {
        let _ = trc::read(bytes.as_slice());
    }

    #[test]
    fn fuzz_mutated_c3d(bytes in mutate(c3d_file())) {
        let start = Instant::now();
        let _ = c3d::read(bytes.as_slice());
        prop_assert!(start.elapsed() < Duration::from_secs(2));
    }

    #[test]
    fn fuzz_mutated_kinect(bytes in mutate((kinect_row(0) + &kinect_row(333_333)).into_bytes())) {
        let _ = kinect::read(bytes.as_slice());
    }

    #[test]
    fn fuzz_mutated_toml(bytes in mutate(TOML.as_bytes().to_vec())) {
        let _ = calibration::read_pose2sim_toml(bytes.as_slice());
    }

    #[test]
    fn fuzz_mutated_opencv_yaml(bytes in mutate(OPENCV_YAML.as_bytes().to_vec())) {
        let _ = calibration::read_opencv_yaml(bytes.as_slice(), "c");
    }

    #[test]
    fn fuzz_mutated_qca(bytes in mutate(QCA.as_bytes().to_vec())) {
        let _ = calibration::read_qualisys_qca(bytes.as_slice());
    }

    #[test]
    fn fuzz_mutated_motion_json(bytes in mutate({
        let m = formats::synth::humanoid_take(2, 30.0);
        let mut out = Vec::new();
        json::write(&mut out, &m).unwrap();
        out
    })) {
        let _ = json::read(bytes.as_slice());
    }
}

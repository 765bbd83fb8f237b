//! `orchesis synth` and `orchesis eval` as a user runs them: a small take written twice with one
//! seed (byte for byte the same), its files readable by our own readers, and the truth evaluated
//! against itself at 0 mm.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

fn orchesis(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args(args)
        .output()
        .expect("run orchesis");
    assert!(
        out.status.success(),
        "orchesis {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Every file under `dir` with its bytes, by relative path.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn synth_is_byte_identical_for_a_seed_and_eval_of_truth_is_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    let common = [
        "synth",
        "--cameras",
        "3",
        "--size",
        "160x120",
        "--frames",
        "6",
        "--phrase",
        "kick",
        "--keypoints",
    ];
    for (dir, seed) in [(&a, "7"), (&b, "7"), (&c, "8")] {
        let mut args = common.to_vec();
        args.extend(["--seed", seed, "--out", dir.to_str().unwrap()]);
        orchesis(&args);
    }
    let (ta, tb, tc) = (tree(&a), tree(&b), tree(&c));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        assert!(tb[k] == *v, "{k} differs between two runs with one seed");
    }
    // Another seed changes the noise, not the geometry.
    assert_ne!(ta["cam_01/000003.png"], tc["cam_01/000003.png"]);
    assert_eq!(ta["truth.json"], tc["truth.json"]);
    assert_eq!(ta["calibration.toml"], tc["calibration.toml"]);
    // 3 cameras × (6 frames + background + 6 keypoint files) + take, calibration, truth.
    assert_eq!(ta.len(), 3 * 13 + 3, "{:?}", ta.keys().collect::<Vec<_>>());

    // The take description names what is there.
    let take: serde_json::Value = serde_json::from_slice(&ta["take.json"]).unwrap();
    assert_eq!(take["frames"], 6);
    assert_eq!(take["cameras"].as_array().unwrap().len(), 3);
    assert_eq!(take["cameras"][0]["images"], "cam_01");
    assert_eq!(take["cameras"][0]["keypoints"], "cam_01_keypoints");
    // Our own readers take the calibration and the keypoints.
    let cams = formats::calibration::read_pose2sim_toml(&ta["calibration.toml"][..]).unwrap();
    assert_eq!(cams.len(), 3);
    assert_eq!(cams[0].size, [160, 120]);
    let kp = formats::keypoints::read_openpose_dir(&a.join("cam_02_keypoints"), None).unwrap();
    assert_eq!(kp.frames.len(), 6);
    assert_eq!(kp.frames[0].len(), 1);

    let truth = a.join("truth.json");
    let out = orchesis(&[
        "eval",
        "--estimate",
        truth.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--json",
        "--plot",
        tmp.path().join("plot.svg").to_str().unwrap(),
    ]);
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e["mpjpe_mm"], 0.0);
    assert!(e["pa_mpjpe_mm"].as_f64().unwrap() < 1e-9);
    assert_eq!(e["pck_150"], 1.0);
    assert_eq!(e["per_joint"].as_array().unwrap().len(), 15);
    assert!(
        std::fs::read_to_string(tmp.path().join("plot.svg"))
            .unwrap()
            .starts_with("<svg")
    );
}

#[test]
fn synth_writes_h264_video_that_decodes_to_its_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("v");
    orchesis(&[
        "synth",
        "--cameras",
        "2",
        "--size",
        "160x120",
        "--frames",
        "5",
        "--phrase",
        "bow",
        "--video",
        "--noise",
        "0",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let file = std::fs::File::open(dir.join("cam_02.mp4")).unwrap();
    let mut r = media::Mp4H264Reader::new(std::io::BufReader::new(file)).unwrap();
    assert_eq!((r.width(), r.height(), r.frame_count()), (160, 120, 5));
    assert_eq!(r.fps().as_f64(), 30.0);
    let mut n = 0;
    while let Some(f) = r.next_frame().unwrap() {
        assert_eq!(f.rgb.len(), 160 * 120 * 3);
        n += 1;
    }
    assert_eq!(n, 5);
    let take: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("take.json")).unwrap()).unwrap();
    assert_eq!(take["cameras"][1]["video"], "cam_02.mp4");
}

#[test]
fn synth_and_eval_refuse_bad_input_with_a_clear_message() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    for (args, needle) in [
        (vec!["--size", "640by480"], "--size"),
        (vec!["--phrase", "moonwalk"], "unknown phrase"),
        (vec!["--cameras", "0"], "--cameras"),
        (vec!["--video", "--size", "161x120"], "even"),
    ] {
        let mut all = vec!["synth", "--out", out.to_str().unwrap(), "--frames", "1"];
        all.extend(args);
        let o = Command::new(env!("CARGO_BIN_EXE_orchesis"))
            .args(&all)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{all:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{all:?}: {err}");
    }
    // Two motions of different lengths are refused by eval, naming both counts.
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for (dir, frames) in [(&a, "4"), (&b, "5")] {
        orchesis(&[
            "synth",
            "--cameras",
            "1",
            "--size",
            "32x24",
            "--frames",
            frames,
            "--out",
            dir.to_str().unwrap(),
        ]);
    }
    let o = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args([
            "eval",
            "--estimate",
            a.join("truth.json").to_str().unwrap(),
            "--truth",
            b.join("truth.json").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("4 frames") && err.contains("5 at"), "{err}");
}

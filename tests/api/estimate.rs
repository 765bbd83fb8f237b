//! `orchesis estimate` as a user runs it: a small synthetic take estimated twice with one seed
//! (byte for byte the same motion, which `eval` reads), and each kind of broken take refused with a
//! message that names the problem before any tracking starts.

use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args(args)
        .output()
        .expect("run orchesis")
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "orchesis {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A 4-camera, 3-frame take at 320×240 with keypoints.
fn take(dir: &Path) {
    let d = dir.to_str().unwrap();
    ok(&[
        "synth",
        "--out",
        d,
        "--cameras",
        "4",
        "--size",
        "320x240",
        "--frames",
        "3",
        "--phrase",
        "kick",
        "--keypoints",
        "--seed",
        "5",
    ]);
}

/// Runs estimate on `dir` and returns its stderr, asserting failure without any frame tracked.
fn refused(dir: &Path) -> String {
    let out_path = dir.join("est.json");
    let out = run(&[
        "estimate",
        "--take",
        dir.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "a broken take was accepted: {err}");
    assert!(!err.contains("estimate: frame"), "tracking started: {err}");
    assert!(!out_path.exists());
    err
}

#[test]
fn estimate_is_deterministic_and_eval_reads_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("t");
    take(&dir);
    let d = dir.to_str().unwrap();
    let (a, b) = (dir.join("a.json"), dir.join("b.json"));
    for out in [&a, &b] {
        let o = ok(&[
            "estimate",
            "--take",
            d,
            "--out",
            out.to_str().unwrap(),
            "--seed",
            "3",
        ]);
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(log.contains("frame 3/3"), "no per-frame progress: {log}");
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("a.report.json")).unwrap()).unwrap();
    let frames = report["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[0]["confidence"].as_array().unwrap().len(), 27);
    assert!(frames[0]["evaluations"].as_u64().unwrap() > 100);
    let e = ok(&[
        "eval",
        "--estimate",
        a.to_str().unwrap(),
        "--truth",
        dir.join("truth.json").to_str().unwrap(),
        "--json",
    ]);
    let e: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    // Three frames from a cold start: the figure itself is measured on longer takes (README);
    // here the motion must at least be the performer's, not a body somewhere else.
    assert!(e["mpjpe_mm"].as_f64().unwrap() < 250.0, "{e}");
}

#[test]
fn a_known_build_is_used_and_an_impossible_build_or_height_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("t");
    take(&dir);
    let d = dir.to_str().unwrap();
    let out = dir.join("g.json");
    let o = out.to_str().unwrap();
    ok(&[
        "estimate", "--take", d, "--out", o, "--frames", "1", "--girth", "1.2", "--quiet",
    ]);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("g.report.json")).unwrap()).unwrap();
    assert_eq!(report["girth"].as_f64(), Some(1.2), "{report}");
    let bad = run(&["estimate", "--take", d, "--out", o, "--girth", "3"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(
        err.contains("--girth") && err.contains("between 0.5 and 2.0"),
        "{err}"
    );
    let bad = run(&["estimate", "--take", d, "--out", o, "--body-height", "17"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(
        err.contains("--body-height") && err.contains("between 0.5 and 2.5"),
        "{err}"
    );
}

#[test]
fn broken_takes_are_refused_before_any_compute() {
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base");
    take(&base);
    let copy = |name: &str| {
        let d = tmp.path().join(name);
        let status = Command::new("cp")
            .args(["-r", base.to_str().unwrap(), d.to_str().unwrap()])
            .status()
            .unwrap();
        assert!(status.success());
        d
    };

    // A camera the calibration does not know.
    let d = copy("nocal");
    let cal = std::fs::read_to_string(d.join("calibration.toml")).unwrap();
    let cut = cal.find("[cam_04]").unwrap();
    let rest = &cal[cut..];
    let end = rest.find("[metadata]").unwrap();
    std::fs::write(
        d.join("calibration.toml"),
        format!("{}{}", &cal[..cut], &rest[end..]),
    )
    .unwrap();
    let err = refused(&d);
    assert!(
        err.contains("cam_04") && err.contains("no calibration"),
        "{err}"
    );

    // One view with a frame fewer than the others.
    let d = copy("short");
    std::fs::remove_file(d.join("cam_02").join("000002.png")).unwrap();
    let err = refused(&d);
    assert!(
        err.contains("mismatched frame counts") && err.contains("cam_02"),
        "{err}"
    );

    // A video that does not decode.
    let d = copy("badvideo");
    std::fs::write(d.join("cam_01.mp4"), b"not an mp4 at all").unwrap();
    let json = std::fs::read_to_string(d.join("take.json"))
        .unwrap()
        .replacen("\"images\": \"cam_01\"", "\"video\": \"cam_01.mp4\"", 1);
    std::fs::write(d.join("take.json"), json).unwrap();
    let err = refused(&d);
    assert!(
        err.contains("cam_01") && err.contains("cam_01.mp4"),
        "{err}"
    );

    // A codec only ffmpeg reads, on a machine without ffmpeg: the container and the fix named.
    let d = copy("mkv");
    std::fs::write(d.join("cam_01.mkv"), [0x1a, 0x45, 0xdf, 0xa3, 0, 0, 0, 0]).unwrap();
    let json = std::fs::read_to_string(d.join("take.json"))
        .unwrap()
        .replacen("\"images\": \"cam_01\"", "\"video\": \"cam_01.mkv\"", 1);
    std::fs::write(d.join("take.json"), json).unwrap();
    if which_ffmpeg().is_none() {
        let err = refused(&d);
        assert!(err.contains("mkv") && err.contains("ffmpeg"), "{err}");
    }

    // Keypoints for the wrong number of frames.
    let d = copy("keypoints");
    std::fs::remove_file(d.join("cam_03_keypoints").join("000001_keypoints.json")).unwrap();
    let err = refused(&d);
    assert!(
        err.contains("cam_03") && err.contains("2 keypoint files for 3 frames"),
        "{err}"
    );

    // --views naming a camera the take does not have.
    let out = run(&[
        "estimate",
        "--take",
        base.to_str().unwrap(),
        "--out",
        tmp.path().join("x.json").to_str().unwrap(),
        "--views",
        "cam_01,cam_09",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cam_09"));
}

fn which_ffmpeg() -> Option<std::path::PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|p| p.join("ffmpeg"))
            .find(|p| p.is_file())
    })
}

//! The binary's commands, run as child processes: first-start token, admin commands while a
//! server runs on the same store, migrate and check-config.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::helpers::TestServer;

fn orchesis() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_orchesis"));
    c.env_remove("ORCHESIS_DATABASE_URL")
        .env_remove("ORCHESIS_DATA_DIR")
        .env("ORCHESIS_LOG", "warn");
    c
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = orchesis().args(args).output().expect("run orchesis");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

// Multi-threaded: the child commands are waited for synchronously, and the in-process
// server (with its workers) must keep running meanwhile.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn admin_tokens_while_the_server_runs() {
    let server = TestServer::start().await;
    let dir = server.data_path();
    let dir = dir.to_str().unwrap();
    // The store flags may follow the subcommand, as in `serve`.
    let (ok, out, err) = run(&[
        "admin",
        "token",
        "create",
        "--data-dir",
        dir,
        "--scope",
        "read,upload",
        "--name",
        "studio A",
    ]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 1, "the secret alone on one line: {out:?}");
    let secret = lines[0];
    assert!(secret.starts_with("orc_"));
    // The running server accepts it at once.
    let (s, _) = server.get_json("/api/v1/takes", secret).await;
    assert_eq!(s, 200);
    let (s, _) = server
        .post_json(
            "/api/v1/performers",
            &serde_json::json!({"name": "x"}),
            secret,
        )
        .await;
    assert_eq!(s, 201);

    let (ok, out, _) = run(&["admin", "--data-dir", dir, "token", "list"]);
    assert!(ok);
    let row = out
        .lines()
        .find(|l| l.ends_with("studio A"))
        .expect("listed");
    assert!(
        row.contains("active") && row.contains("read,upload"),
        "{row}"
    );
    assert!(!out.contains(secret), "list never prints secrets");
    let id = row.split('\t').next().unwrap();
    let (ok, _, err) = run(&["admin", "--data-dir", dir, "token", "revoke", id]);
    assert!(ok, "{err}");
    let (s, _) = server.get_json("/api/v1/takes", secret).await;
    assert_eq!(s, 401);

    let (ok, _, err) = run(&[
        "admin",
        "--data-dir",
        dir,
        "token",
        "create",
        "--scope",
        "root",
    ]);
    assert!(!ok);
    assert!(err.contains("unknown scope"), "{err}");
    server.stop().await;
}

#[test]
fn first_start_prints_one_admin_token() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path().to_str().unwrap().to_owned();
    let start = |expect_token: bool| {
        let mut child = orchesis()
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--data-dir",
                &dir,
                "--min-free-bytes",
                "0",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        assert!(
            line.starts_with("orchesis listening on http://127.0.0.1:"),
            "{line}"
        );
        std::thread::sleep(Duration::from_millis(200));
        child.kill().unwrap();
        let _ = child.wait();
        let mut err = String::new();
        let _ = std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err);
        let token_lines: Vec<&str> = err
            .lines()
            .map(str::trim)
            .filter(|l| l.starts_with("orc_"))
            .collect();
        if expect_token {
            assert_eq!(token_lines.len(), 1, "{err}");
            assert!(err.contains("shown only this once"));
        } else {
            assert!(token_lines.is_empty(), "no second bootstrap token: {err}");
        }
    };
    start(true);
    start(false);
    assert!(std::path::Path::new(&dir).join("orchesis.db").exists());
}

#[test]
fn migrate_and_check_config() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let (ok, out, err) = run(&["migrate", "--data-dir", d]);
    assert!(ok, "{err}");
    assert!(out.contains("migrations applied"));
    let (ok, out, _) = run(&["check-config", "--data-dir", d]);
    assert!(ok);
    assert!(out.contains("configuration ok"));
    let (ok, out, _) = run(&["check-config", "--database-url", "postgres://u:secret@db/x"]);
    assert!(ok);
    assert!(
        out.contains("postgres://u:***@db/x") && !out.contains("secret"),
        "{out}"
    );
    let (ok, _, err) = run(&["check-config", "--database-url", "mysql://x"]);
    assert!(!ok);
    assert!(err.contains("--database-url must start with"), "{err}");
    let (ok, _, err) = run(&[
        "check-config",
        "--max-concurrent-uploads",
        "0",
        "--cors-origins",
        "ftp://x",
    ]);
    assert!(!ok);
    assert!(
        err.contains("--max-concurrent-uploads") && err.contains("ftp://x"),
        "every problem at once: {err}"
    );
    // Environment variables are options too.
    let out = orchesis()
        .args(["check-config"])
        .env("ORCHESIS_LISTEN", "0.0.0.0:9999")
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("listen: 0.0.0.0:9999"));
}

/// `orchesis motion import|info|export` work on files alone: a BVH becomes motion JSON, whose
/// info is right, and which exports back to BVH with the same channels; bad input fails with a
/// message that names the file and line, and leaves no output file behind.
#[test]
fn motion_import_info_export() {
    let dir = tempfile::tempdir().unwrap();
    let m = formats::synth::humanoid_take(90, 30.0);
    let bvh = dir.path().join("take.bvh");
    let mut text = Vec::new();
    formats::bvh::write(&mut text, &m).unwrap();
    std::fs::write(&bvh, &text).unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();

    let (ok, out, err) = run(&["motion", "import", &p("take.bvh"), "--out", &p("m.json")]);
    assert!(ok, "{err}");
    assert!(out.contains("90 frames at 30 fps"), "{out}");
    let (ok, out, err) = run(&["motion", "info", &p("m.json"), "--json"]);
    assert!(ok, "{err}");
    let info: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(info["format"], "json");
    assert_eq!(info["frames"], 90);
    assert_eq!(info["fps"], 30.0);
    assert_eq!(info["joints"], m.skeleton.joints().len());
    assert_eq!(info["source_unit"], m.source.unit_name());
    let (ok, out, _) = run(&["motion", "info", &p("take.bvh")]);
    assert!(
        ok && out.contains("format:    bvh") && out.contains("duration:  3.000 s"),
        "{out}"
    );

    for format in ["bvh", "trc", "mcap", "json"] {
        let target = p(&format!("back.{format}"));
        let (ok, _, err) = run(&[
            "motion",
            "export",
            &p("m.json"),
            "--format",
            format,
            "--out",
            &target,
        ]);
        assert!(ok, "{format}: {err}");
        assert!(std::fs::metadata(&target).unwrap().len() > 0);
    }
    let back = formats::bvh::read(std::fs::File::open(p("back.bvh")).unwrap())
        .unwrap()
        .motion;
    let (motion::MotionData::Channels { values: a }, motion::MotionData::Channels { values: b }) =
        (&m.data, &back.data)
    else {
        panic!("channels expected");
    };
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9));

    // A garbled number: an error naming the file and the line, and no output file.
    let lines: Vec<String> = String::from_utf8(text)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    let mut bad = lines.clone();
    let last = bad.len() - 1;
    bad[last] = bad[last].replacen(' ', " x ", 1);
    std::fs::write(dir.path().join("bad.bvh"), bad.join("\n")).unwrap();
    let (ok, _, err) = run(&["motion", "import", &p("bad.bvh"), "--out", &p("bad.json")]);
    assert!(!ok);
    assert!(
        err.contains("bad.bvh") && err.contains(&format!("line {}", last + 1)),
        "{err}"
    );
    assert!(!dir.path().join("bad.json").exists());
    let (ok, _, err) = run(&[
        "motion",
        "import",
        &p("m.json"),
        "--format",
        "fbx",
        "--out",
        &p("x.json"),
    ]);
    assert!(!ok && err.contains("unknown mocap format"), "{err}");
    let (ok, _, err) = run(&[
        "motion",
        "export",
        &p("m.json"),
        "--format",
        "fbx",
        "--out",
        &p("x"),
    ]);
    assert!(!ok && err.contains("unknown export format"), "{err}");
}

/// `orchesis laban notate|render` on a real Kinect recording from LabanotationSuite.
#[test]
fn laban_notate_and_render() {
    let csv = std::path::Path::new("../shared/data/labanotationsuite/Ges01_wavehand.csv");
    if !csv.exists() {
        eprintln!("skipped: {} is missing", csv.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let (ok, out, err) = run(&[
        "laban",
        "notate",
        csv.to_str().unwrap(),
        "--out",
        &p("s.json"),
        "--tempo",
        "90",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("symbols"), "{out}");
    let score: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("s.json")).unwrap()).unwrap();
    assert!(!score["symbols"].as_array().unwrap().is_empty());
    assert!(score["frames"].as_array().unwrap().len() > 100);
    let (ok, _, err) = run(&["laban", "render", &p("s.json"), "--out", &p("s.svg")]);
    assert!(ok, "{err}");
    assert!(
        std::fs::read_to_string(p("s.svg"))
            .unwrap()
            .contains("<svg")
    );
    let (ok, _, err) = run(&[
        "laban",
        "notate",
        csv.to_str().unwrap(),
        "--out",
        &p("x.json"),
        "--tempo",
        "0",
    ]);
    assert!(!ok && err.contains("--tempo"), "{err}");
    let (ok, _, err) = run(&[
        "laban",
        "render",
        csv.to_str().unwrap(),
        "--out",
        &p("x.svg"),
    ]);
    assert!(!ok && err.contains("as a score"), "{err}");
}

#[test]
fn laban_notate_writes_labanotationsuite_json_and_render_reads_it() {
    let csv = std::path::Path::new("../shared/data/labanotationsuite/Ges01_wavehand.csv");
    if !csv.exists() {
        eprintln!("skipped: {} is missing", csv.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let (ok, _, err) = run(&[
        "laban",
        "notate",
        csv.to_str().unwrap(),
        "--out",
        &p("ls.json"),
        "--format",
        "labanotationsuite",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("ls.json")).unwrap()).unwrap();
    let rec = v["Ges01_wavehand"]
        .as_object()
        .expect("one recording, named after the file");
    assert!(rec.len() > 100, "one entry per frame: {}", rec.len());
    assert!(rec["Position0"]["right elbow"].is_array());
    // Render reads either format, told apart by content.
    let (ok, _, err) = run(&["laban", "render", &p("ls.json"), "--out", &p("ls.svg")]);
    assert!(ok, "{err}");
    assert!(
        std::fs::read_to_string(p("ls.svg"))
            .unwrap()
            .contains("<svg")
    );
    let (ok, _, err) = run(&[
        "laban",
        "notate",
        csv.to_str().unwrap(),
        "--out",
        &p("x.json"),
        "--format",
        "xml",
    ]);
    assert!(!ok && err.contains("--format"), "{err}");
}

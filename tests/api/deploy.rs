//! `deploy/`: the compose file, the systemd units and the Dockerfile are parsed; every command
//! line they hold must parse with the real CLI and every `ORCHESIS_…` variable must be one the
//! command reads; the units pass `systemd-analyze verify`; and the `serve` and `work` command
//! lines are started, as child processes, against the real PostgreSQL on loopback.
//!
//! No Docker engine (and no systemd as PID 1) runs on the machines these tests run on: the
//! image is not built and the units are not started by systemd. What differs from a real
//! deployment is said where it is replaced: the database URL and data directory (hosts and
//! paths of the deployment), the listen address (loopback, port 0), the S3 blob URL (no S3
//! server here; the local blob store is used) and the free-space headroom (0: test disks are
//! small).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use clap::{CommandFactory, Parser};
use orchesis::config::Cli;
use yaml_rust2::{Yaml, YamlLoader};

fn deploy(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("deploy")
        .join(file)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// One process a deployment file runs: its argv after the binary, and its environment.
#[derive(Debug, Clone)]
struct Process {
    origin: String,
    args: Vec<String>,
    env: BTreeMap<String, String>,
}

impl Process {
    fn subcommand(&self) -> &str {
        self.args.first().map(String::as_str).unwrap_or("")
    }
}

/// The Dockerfile's instructions, with `\` continuations joined and comments dropped.
/// Hand-written: the few crates that parse Dockerfiles are unmaintained, and this file uses
/// only plain instructions.
fn dockerfile() -> Vec<(String, String)> {
    let text = read(&deploy("Dockerfile"));
    let mut out = Vec::new();
    let mut current = String::new();
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with('#') || (trimmed.is_empty() && current.is_empty()) {
            continue;
        }
        if let Some(part) = trimmed.strip_suffix('\\') {
            current.push_str(part);
            current.push(' ');
            continue;
        }
        current.push_str(trimmed);
        if let Some((word, rest)) = current.split_once(char::is_whitespace) {
            out.push((word.to_ascii_uppercase(), rest.trim().to_owned()));
        }
        current.clear();
    }
    out
}

/// The final stage's ENTRYPOINT and ENV, which every compose service built from it inherits.
fn image_defaults() -> (Vec<String>, BTreeMap<String, String>) {
    let instructions = dockerfile();
    let last_from = instructions
        .iter()
        .rposition(|(i, _)| i == "FROM")
        .expect("a FROM");
    let mut entrypoint = Vec::new();
    let mut env = BTreeMap::new();
    for (instruction, rest) in &instructions[last_from..] {
        match instruction.as_str() {
            "ENTRYPOINT" => entrypoint = serde_json::from_str(rest).expect("exec-form ENTRYPOINT"),
            "ENV" => {
                for pair in rest.split_whitespace() {
                    let (k, v) = pair.split_once('=').expect("ENV key=value");
                    env.insert(k.to_owned(), v.to_owned());
                }
            }
            _ => {}
        }
    }
    (entrypoint, env)
}

fn yaml_strings(y: &Yaml) -> Vec<String> {
    y.as_vec()
        .map(|v| {
            v.iter()
                .map(|s| s.as_str().expect("a string").to_owned())
                .collect()
        })
        .unwrap_or_default()
}

fn yaml_map(y: &Yaml) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    if let Some(h) = y.as_hash() {
        for (k, v) in h {
            let value = match v {
                Yaml::String(s) => s.clone(),
                Yaml::Integer(i) => i.to_string(),
                Yaml::Boolean(b) => b.to_string(),
                other => panic!("unexpected environment value {other:?}"),
            };
            out.insert(k.as_str().expect("a string key").to_owned(), value);
        }
    }
    out
}

/// The compose file's services, and the `orchesis` processes it runs (one per replica).
fn compose() -> (Yaml, Vec<Process>) {
    let docs = YamlLoader::load_from_str(&read(&deploy("compose.yaml"))).expect("valid YAML");
    let doc = docs.into_iter().next().expect("one document");
    let (entrypoint, image_env) = image_defaults();
    assert_eq!(entrypoint, ["/usr/local/bin/orchesis"]);
    let mut processes = Vec::new();
    let services = doc["services"].as_hash().expect("services");
    for (name, service) in services {
        let name = name.as_str().unwrap();
        if service["image"].as_str() != Some("orchesis") {
            continue;
        }
        let mut env = image_env.clone();
        env.extend(yaml_map(&service["environment"]));
        let replicas = service["deploy"]["replicas"].as_i64().unwrap_or(1);
        for i in 0..replicas {
            processes.push(Process {
                origin: format!("compose service {name} #{}", i + 1),
                args: yaml_strings(&service["command"]),
                env: env.clone(),
            });
        }
    }
    (doc, processes)
}

/// A unit file: the `[Service]` section's properties.
fn unit(file: &str) -> ini::Properties {
    // No escapes: systemd's own `\` rules differ from INI's, and the units use none.
    let ini = ini::Ini::load_from_str_noescape(&read(&deploy(&format!("systemd/{file}"))))
        .unwrap_or_else(|e| panic!("{file}: {e}"));
    ini.section(Some("Service"))
        .unwrap_or_else(|| panic!("{file} has no [Service]"))
        .clone()
}

/// The process a unit runs; `%i` is instance `instance`.
fn unit_process(file: &str, instance: &str) -> Process {
    let service = unit(file);
    let exec: Vec<String> = service
        .get("ExecStart")
        .expect("ExecStart")
        .replace("%i", instance)
        .split_whitespace()
        .map(str::to_owned)
        .collect();
    // systemd splits on whitespace and honours quotes; these units use no quotes, so a
    // plain split is exact.
    assert!(!exec.iter().any(|a| a.contains(['"', '\''])), "{exec:?}");
    assert_eq!(exec[0], "/usr/local/bin/orchesis", "{file}");
    let mut env = BTreeMap::new();
    for assignment in service.get_all("Environment") {
        let (k, v) = assignment.split_once('=').expect("Environment=KEY=VALUE");
        env.insert(k.to_owned(), v.replace("%i", instance));
    }
    Process {
        origin: format!("unit {file}"),
        args: exec[1..].to_vec(),
        env,
    }
}

/// Checks the argv parses with the real CLI and every `ORCHESIS_…` variable is read by that
/// subcommand (or is the log filter). Returns the variables it does not know yet.
fn check_process(p: &Process) -> Vec<String> {
    let argv = std::iter::once("orchesis".to_owned()).chain(p.args.iter().cloned());
    if let Err(e) = Cli::try_parse_from(argv) {
        panic!(
            "{}: `orchesis {}` does not parse:\n{e}",
            p.origin,
            p.args.join(" ")
        );
    }
    let cli = Cli::command();
    let sub = cli
        .find_subcommand(p.subcommand())
        .unwrap_or_else(|| panic!("{}: no subcommand {}", p.origin, p.subcommand()));
    let known: Vec<String> = sub
        .get_arguments()
        .chain(cli.get_arguments())
        .filter_map(|a| a.get_env())
        .map(|e| e.to_string_lossy().into_owned())
        .collect();
    let mut pending = Vec::new();
    for key in p.env.keys().filter(|k| k.starts_with("ORCHESIS_")) {
        if key == "ORCHESIS_LOG" || known.contains(key) {
            continue;
        }
        // ORCHESIS_BLOB_URL is a real flag now (it is in `known`), so nothing reaches this;
        // kept so a compose variable the CLI does not read fails loudly with its name.
        assert_eq!(
            key,
            "ORCHESIS_BLOB_URL",
            "{}: `orchesis {}` reads no {key}",
            p.origin,
            p.subcommand()
        );
        pending.push(key.clone());
    }
    pending
}

#[test]
fn compose_and_units_run_real_commands() {
    let (doc, processes) = compose();
    let services = &doc["services"];
    assert!(
        services["postgres"]["image"]
            .as_str()
            .is_some_and(|i| i.starts_with("postgres")),
        "a PostgreSQL service"
    );
    assert!(
        services["minio"]["image"]
            .as_str()
            .is_some_and(|i| i.contains("minio")),
        "an S3-compatible store"
    );
    let count = |sub: &str| processes.iter().filter(|p| p.subcommand() == sub).count();
    assert_eq!((count("serve"), count("work")), (1, 2), "{processes:#?}");
    for p in &processes {
        assert!(
            p.env["ORCHESIS_DATABASE_URL"].starts_with("postgres://"),
            "{}",
            p.origin
        );
        assert!(
            p.env["ORCHESIS_BLOB_URL"].starts_with("s3://"),
            "{}",
            p.origin
        );
        let pending = check_process(p);
        if !pending.is_empty() {
            eprintln!("{}: {pending:?} not yet read by this build's CLI", p.origin);
        }
    }

    for (file, sub) in [
        ("orchesis-serve.service", "serve"),
        ("orchesis-work@.service", "work"),
    ] {
        let p = unit_process(file, "1");
        assert_eq!(p.subcommand(), sub);
        assert!(
            check_process(&p).is_empty(),
            "{file} names only known variables"
        );
        let service = unit(file);
        for (key, want) in [
            ("User", "orchesis"),
            ("NoNewPrivileges", "yes"),
            ("ProtectSystem", "strict"),
            ("ProtectHome", "yes"),
            ("PrivateTmp", "yes"),
            ("PrivateDevices", "yes"),
            ("CapabilityBoundingSet", ""),
            ("RestrictNamespaces", "yes"),
            ("MemoryDenyWriteExecute", "yes"),
            ("StateDirectory", "orchesis"),
            ("KillSignal", "SIGTERM"),
        ] {
            assert_eq!(service.get(key), Some(want), "{file}: {key}");
        }
    }

    // The check can fail: a flag or a variable the CLI does not have is caught.
    assert!(Cli::try_parse_from(["orchesis", "work", "--listen", "127.0.0.1:0"]).is_err());
    let bogus = Process {
        origin: "bogus".into(),
        args: vec!["work".into()],
        env: [("ORCHESIS_LISTEN".to_owned(), "x".to_owned())].into(),
    };
    assert!(std::panic::catch_unwind(|| check_process(&bogus)).is_err());
}

#[test]
fn dockerfile_builds_from_what_the_repository_has() {
    let instructions = dockerfile();
    let froms: Vec<&String> = instructions
        .iter()
        .filter(|(i, _)| i == "FROM")
        .map(|(_, r)| r)
        .collect();
    assert_eq!(
        froms.len(),
        2,
        "a build stage and a runtime stage: {froms:?}"
    );
    assert!(froms[0].starts_with("rust:") && froms[0].ends_with(" AS build"));
    assert!(froms[1].starts_with("debian:") && froms[1].contains("slim"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut copied = 0;
    for (instruction, rest) in &instructions {
        match instruction.as_str() {
            "COPY" if !rest.starts_with("--from") => {
                let words: Vec<&str> = rest.split_whitespace().collect();
                for source in &words[..words.len() - 1] {
                    assert!(root.join(source).exists(), "COPY {source}: no such path");
                    copied += 1;
                }
            }
            "RUN" if rest.contains("cargo build") => {
                assert!(
                    rest.contains("--release") && rest.contains("--locked"),
                    "{rest}"
                );
            }
            "RUN" if rest.contains("apt-get install") => {
                assert!(
                    rest.contains("ffmpeg") && rest.contains("ca-certificates"),
                    "{rest}"
                );
            }
            _ => {}
        }
    }
    assert!(copied >= 5, "the sources are copied in");
    // Everything the build needs is copied: the workspace members and what macros read.
    for needed in [
        "Cargo.toml",
        "Cargo.lock",
        "crates",
        "migrations",
        "src",
        "static",
    ] {
        assert!(
            instructions.iter().any(|(i, r)| {
                let words: Vec<&str> = r.split_whitespace().collect();
                i == "COPY" && words[..words.len() - 1].contains(&needed)
            }),
            "the image build does not copy {needed}"
        );
    }
    let cmd = instructions
        .iter()
        .rev()
        .find(|(i, _)| i == "CMD")
        .map(|(_, r)| r.clone())
        .expect("CMD");
    let cmd: Vec<String> = serde_json::from_str(&cmd).expect("exec-form CMD");
    let mut argv = vec!["orchesis".to_owned()];
    argv.extend(cmd);
    Cli::try_parse_from(argv).expect("the image's default command parses");
}

#[test]
fn units_pass_systemd_analyze_verify() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("systemd-analyze not installed: unit verification skipped");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for (file, instance_name) in [
        ("orchesis-serve.service", "orchesis-serve.service"),
        ("orchesis-work@.service", "orchesis-work@1.service"),
    ] {
        // verify also checks that ExecStart's binary exists: point it at the one just built.
        let text = read(&deploy(&format!("systemd/{file}")))
            .replace("/usr/local/bin/orchesis", env!("CARGO_BIN_EXE_orchesis"));
        let path = dir.path().join(instance_name);
        std::fs::write(&path, text).unwrap();
        let out = Command::new("systemd-analyze")
            .args(["verify", "--man=no"])
            .arg(&path)
            .output()
            .unwrap();
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            out.status.success() && said.trim().is_empty(),
            "{file}: {said}"
        );
    }
    // verify does complain about a wrong key, so silence above means something.
    let bad = dir.path().join("bad.service");
    std::fs::write(
        &bad,
        "[Service]\nExecStart=/bin/true\nProtectSystem=sometimes\n",
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!String::from_utf8_lossy(&out.stderr).trim().is_empty());
}

struct Running {
    origin: String,
    child: Child,
    first_line: String,
}

/// Starts `p` as a child with exactly its environment, except for the deployment's own hosts
/// and paths (see the module comment).
fn start(p: &Process, database_url: &str, data_dir: &Path) -> Running {
    let mut args = p.args.clone();
    if let Some(i) = args.iter().position(|a| a == "--listen") {
        args[i + 1] = "127.0.0.1:0".into();
    }
    let mut env = p.env.clone();
    env.insert("ORCHESIS_DATABASE_URL".into(), database_url.into());
    env.insert("ORCHESIS_DATA_DIR".into(), data_dir.display().to_string());
    if env.contains_key("ORCHESIS_LISTEN") {
        env.insert("ORCHESIS_LISTEN".into(), "127.0.0.1:0".into());
    }
    if env.remove("ORCHESIS_BLOB_URL").is_some() {
        eprintln!(
            "{}: ORCHESIS_BLOB_URL left out (no S3 server here); local blobs",
            p.origin
        );
    }
    env.retain(|k, _| k.starts_with("ORCHESIS_"));
    env.insert("ORCHESIS_MIN_FREE_BYTES".into(), "0".into());
    let mut child = Command::new(env!("CARGO_BIN_EXE_orchesis"))
        .args(&args)
        .env_clear()
        .envs(&env)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", p.origin));
    let mut first_line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first_line)
        .unwrap();
    Running {
        origin: p.origin.clone(),
        child,
        first_line: first_line.trim().to_owned(),
    }
}

/// SIGTERM, then the exit status must say the shutdown was clean.
fn stop(mut r: Running) {
    let pid = r.child.id().to_string();
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    for _ in 0..300 {
        if let Some(status) = r.child.try_wait().unwrap() {
            assert!(status.success(), "{} exited with {status}", r.origin);
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = r.child.kill();
    panic!("{} did not stop within 15 s of SIGTERM", r.origin);
}

async fn healthy(base: &str) {
    let client = reqwest::Client::new();
    for path in ["/healthz", "/readyz"] {
        let r = client.get(format!("{base}{path}")).send().await.unwrap();
        assert_eq!(r.status(), 200, "{base}{path}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deployed_commands_run_against_postgres() {
    let Ok(pg) = std::env::var(store::testing::POSTGRES_URL_VAR) else {
        eprintln!("PostgreSQL not configured: deploy commands not started");
        return;
    };
    let db = store::testing::ScratchDb::create(&pg).await.unwrap();
    let store = store::Store::connect(&db.url).await.unwrap();
    store.migrate().await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (_, processes) = compose();

    // Compose: `serve` (no workers of its own) and two `work` processes on one database.
    let serve = processes
        .iter()
        .find(|p| p.subcommand() == "serve")
        .unwrap();
    let serve = start(serve, &db.url, &dir.path().join("serve"));
    let base = serve
        .first_line
        .strip_prefix("orchesis listening on ")
        .unwrap_or_else(|| panic!("{}: {}", serve.origin, serve.first_line))
        .to_owned();
    healthy(&base).await;
    let workers: Vec<Running> = processes
        .iter()
        .filter(|p| p.subcommand() == "work")
        .enumerate()
        .map(|(i, p)| start(p, &db.url, &dir.path().join(format!("work{i}"))))
        .collect();
    for w in &workers {
        assert!(
            w.first_line.starts_with("orchesis worker pool running"),
            "{}: {}",
            w.origin,
            w.first_line
        );
    }
    let token = store
        .create_token("test", "deploy", &[store::Scope::Admin])
        .await
        .unwrap();
    let client = reqwest::Client::new();
    let mut ids = Vec::new();
    for _ in 0..4 {
        let r = client
            .post(format!("{base}/api/v1/jobs"))
            .bearer_auth(token.secret.expose())
            .json(&serde_json::json!({"kind": "noop", "params": {"sleep_ms": 600}}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        let job: serde_json::Value = r.json().await.unwrap();
        ids.push(uuid::Uuid::parse_str(job["id"].as_str().unwrap()).unwrap());
    }
    // Watch who runs them: only the work processes (their pid is in the lease owner).
    let worker_pids: Vec<String> = workers
        .iter()
        .map(|w| format!("pid{}-", w.child.id()))
        .collect();
    let mut done = 0;
    for _ in 0..400 {
        done = 0;
        for id in &ids {
            let job = store.get_job(*id).await.unwrap();
            if let Some(owner) = &job.lease_owner {
                assert!(
                    worker_pids.iter().any(|p| owner.starts_with(p.as_str())),
                    "job {id} is run by {owner}, not by a work process"
                );
            }
            done += usize::from(job.state == store::jobs::JobState::Succeeded);
        }
        if done == ids.len() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    assert_eq!(done, ids.len(), "the work processes ran every job");
    stop(serve);
    for w in workers {
        stop(w);
    }

    // systemd: `work@1` alone runs jobs; then `serve` answers health checks.
    let work = start(
        &unit_process("orchesis-work@.service", "1"),
        &db.url,
        &dir.path().join("unit"),
    );
    assert!(work.first_line.starts_with("orchesis worker pool running"));
    let job = store
        .enqueue(
            "test",
            store::jobs::NewJob::new(store::jobs::JobKind::Noop, serde_json::json!({})),
        )
        .await
        .unwrap();
    let mut state = job.state;
    for _ in 0..200 {
        state = store.get_job(job.id).await.unwrap().state;
        if state == store::jobs::JobState::Succeeded {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    assert_eq!(state, store::jobs::JobState::Succeeded);
    let serve = start(
        &unit_process("orchesis-serve.service", "1"),
        &db.url,
        &dir.path().join("unit"),
    );
    let base = serve
        .first_line
        .strip_prefix("orchesis listening on ")
        .unwrap()
        .to_owned();
    healthy(&base).await;
    stop(serve);
    stop(work);
    store.close().await;
    db.drop_database().await.unwrap();
}

//! The job queue under process death and shutdown, with the real binary as child
//! processes: `serve` and `work` sharing one store (PostgreSQL, or one SQLite file), random
//! processes SIGKILLed and restarted while 300 jobs run; and SIGTERM, which must finish
//! short jobs, release long ones and exit 0 within its bound. Owns the process handling and
//! the kill schedule; the queue's rules one by one are the store's contract tests.
//!
//! What the crash tests assert: every job ends `succeeded` with the result its parameters
//! imply, there is exactly one result row per job, and no result row was written twice
//! (`updated_ms > created_ms` would mean two runs of one job both reported, i.e. a lease
//! was lost while its job still ran).

use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};
use store::Store;
use store::jobs::{JobKind, JobState, NewJob};
use store::testing::{POSTGRES_URL_VAR, ScratchDb};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, ChildStdout, Command};
use uuid::Uuid;

const JOBS: usize = 300;
const KILLS: usize = 10;
/// Short enough that killed processes' jobs come back within seconds, long enough that a
/// heartbeat (every lease/3) is never late on a loaded two-core machine.
const LEASE_SECS: &str = "3";
const WORKERS_PER_PROCESS: &str = "4";

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_orchesis")
}

/// Where the child processes keep their data.
#[derive(Clone)]
struct Target {
    data_dir: PathBuf,
    /// PostgreSQL scratch database URL; `None` for SQLite in `data_dir`.
    database_url: Option<String>,
}

impl Target {
    fn args(&self) -> Vec<String> {
        let mut a = vec!["--data-dir".to_owned(), self.data_dir.display().to_string()];
        if let Some(url) = &self.database_url {
            a.extend(["--database-url".to_owned(), url.clone()]);
        }
        a
    }

    async fn store(&self) -> Store {
        let url = match &self.database_url {
            Some(url) => url.clone(),
            None => format!("sqlite://{}", self.data_dir.join("orchesis.db").display()),
        };
        let store = Store::connect(&url).await.expect("test's own store");
        store.migrate().await.expect("migrate");
        store
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Serve,
    Work,
}

/// A running `orchesis serve` or `orchesis work` child.
struct Proc {
    mode: Mode,
    extra: Vec<String>,
    child: Child,
    /// `serve`'s base URL.
    base: Option<String>,
    // Kept open so the child never writes to a closed pipe.
    _stdout: BufReader<ChildStdout>,
}

impl Proc {
    async fn start(mode: Mode, target: &Target, extra: &[&str], log: &Path) -> Self {
        let log_file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .expect("log file");
        let mut cmd = Command::new(bin());
        match mode {
            Mode::Serve => cmd.args(["serve", "--listen", "127.0.0.1:0", "--min-free-bytes", "0"]),
            Mode::Work => cmd.arg("work"),
        };
        let mut child = cmd
            .args(target.args())
            .args(extra)
            .env_remove("ORCHESIS_DATABASE_URL")
            .env_remove("ORCHESIS_DATA_DIR")
            .env("ORCHESIS_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log_file)
            .kill_on_drop(true)
            .spawn()
            .expect("orchesis starts");
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout piped"));
        let ready = match mode {
            Mode::Serve => "orchesis listening on ",
            Mode::Work => "orchesis worker pool running",
        };
        let mut line = String::new();
        let base = tokio::time::timeout(Duration::from_secs(60), async {
            loop {
                line.clear();
                let n = stdout.read_line(&mut line).await.expect("read stdout");
                assert!(
                    n > 0,
                    "{mode:?} exited before it was ready; see {}",
                    log.display()
                );
                if let Some(rest) = line.trim().strip_prefix(ready) {
                    return (mode == Mode::Serve).then(|| rest.to_owned());
                }
            }
        })
        .await
        .expect("ready within 60 s");
        Self {
            mode,
            extra: extra.iter().map(|s| s.to_string()).collect(),
            child,
            base,
            _stdout: stdout,
        }
    }

    fn pid(&self) -> u32 {
        self.child.id().expect("running child has a pid")
    }

    async fn sigkill(&mut self) {
        self.child.start_kill().expect("SIGKILL");
        let status = self.child.wait().await.expect("wait");
        assert!(!status.success(), "killed, not stopped");
    }

    fn sigterm(&self) {
        let ok = std::process::Command::new("kill")
            .args(["-TERM", &self.pid().to_string()])
            .status()
            .expect("run kill")
            .success();
        assert!(ok, "kill -TERM");
    }

    async fn restart(&mut self, target: &Target, log: &Path) {
        let extra: Vec<&str> = self.extra.iter().map(String::as_str).collect();
        *self = Self::start(self.mode, target, &extra, log).await;
    }
}

async fn admin_token(target: &Target) -> String {
    let out = Command::new(bin())
        .arg("admin")
        .args(target.args())
        .args([
            "token",
            "create",
            "--scope",
            "admin",
            "--name",
            "crash-jobs",
        ])
        .env("ORCHESIS_LOG", "warn")
        .output()
        .await
        .expect("admin token create runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8")
        .trim()
        .to_owned()
}

/// Jobs running under a lease of the process `pid` (lease owners start `pid{pid}-`).
async fn running_in(store: &Store, pid: u32) -> usize {
    let prefix = format!("pid{pid}-");
    store
        .list_jobs(
            &store::jobs::JobFilter {
                state: Some(JobState::Running),
                ..Default::default()
            },
            None,
            1000,
        )
        .await
        .expect("list running jobs")
        .iter()
        .filter(|j| {
            j.lease_owner
                .as_deref()
                .is_some_and(|o| o.starts_with(&prefix))
        })
        .count()
}

async fn count(store: &Store, state: JobState) -> i64 {
    let (states, _) = store.job_counts().await.expect("counts");
    states
        .iter()
        .find(|(s, _)| *s == state)
        .map_or(0, |(_, n)| *n)
}

/// 300 noop jobs through `serve`'s API; `work_processes` `work` children beside it; 10
/// SIGKILLs of random processes (any of them runs workers), each restarted at once.
async fn crash_run(target: Target, work_processes: usize, label: &str) {
    let seed: u64 = std::env::var("ORCHESIS_CRASH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_261_215);
    let mut rng = StdRng::seed_from_u64(seed);
    let started = Instant::now();
    std::fs::create_dir_all(&target.data_dir).expect("data dir");
    let log = target.data_dir.join("processes.log");
    println!(
        "crash jobs ({label}): seed {seed}, process log {}",
        log.display()
    );
    let token = admin_token(&target).await;
    let flags = [
        "--workers",
        WORKERS_PER_PROCESS,
        "--job-lease-secs",
        LEASE_SECS,
    ];
    let mut procs = vec![Proc::start(Mode::Serve, &target, &flags, &log).await];
    for _ in 0..work_processes {
        procs.push(Proc::start(Mode::Work, &target, &flags, &log).await);
    }
    let store = target.store().await;
    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(30))
        .build()
        .expect("client");

    // Each job sleeps 50–500 ms; distinct inputs give each its own result key. Attempts are
    // generous: a job on a killed process loses an attempt each time, and the test is about
    // losing nothing, not about dead-lettering.
    let base = procs[0].base.clone().expect("serve base");
    let mut jobs: Vec<(Uuid, u64)> = Vec::with_capacity(JOBS);
    for i in 0..JOBS {
        let sleep_ms: u64 = rng.gen_range(50..=500);
        let r = http
            .post(format!("{base}/api/v1/jobs"))
            .bearer_auth(&token)
            .json(&json!({
                "kind": "noop",
                "params": {"sleep_ms": sleep_ms},
                "inputs": [format!("crash-{label}-{i}")],
                "max_attempts": 20,
            }))
            .send()
            .await
            .expect("enqueue");
        assert_eq!(r.status(), 201);
        let job: Value = r.json().await.expect("job json");
        let id = Uuid::parse_str(job["id"].as_str().expect("id")).expect("uuid");
        jobs.push((id, sleep_ms));
    }

    // Kill points: thresholds on the number of succeeded jobs, spread over the run.
    let mut thresholds: Vec<i64> = (0..KILLS)
        .map(|_| (rng.gen_range(0.05..0.85) * JOBS as f64) as i64)
        .collect();
    thresholds.sort_unstable();
    let (mut kills, mut kills_with_jobs, mut interrupted) = (0, 0, 0);
    for threshold in thresholds {
        let deadline = Instant::now() + Duration::from_secs(120);
        while count(&store, JobState::Succeeded).await < threshold {
            assert!(Instant::now() < deadline, "no progress for 120 s");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let victim = rng.gen_range(0..procs.len());
        let running = running_in(&store, procs[victim].pid()).await;
        procs[victim].sigkill().await;
        kills += 1;
        if running > 0 {
            kills_with_jobs += 1;
            interrupted += running;
        }
        procs[victim].restart(&target, &log).await;
        // Let the restarted process take jobs before the next kill can come.
        tokio::time::sleep(Duration::from_millis(rng.gen_range(100..=400))).await;
    }
    let deadline = Instant::now() + Duration::from_secs(120);
    while count(&store, JobState::Succeeded).await < JOBS as i64 {
        if Instant::now() > deadline {
            let (states, results) = store.job_counts().await.expect("counts");
            panic!(
                "not every job succeeded within 120 s of the last kill: {states:?}, {results} results"
            );
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // Every job: succeeded, its own result (through the API), written by itself, once.
    let base = procs[0].base.clone().expect("serve base");
    let (mut ok, mut rewritten, mut reruns) = (0, 0, 0);
    for (id, sleep_ms) in &jobs {
        let job = store.get_job(*id).await.expect("job");
        let r = http
            .get(format!("{base}/api/v1/jobs/{id}/result"))
            .bearer_auth(&token)
            .send()
            .await
            .expect("result");
        let status = r.status();
        let result: Value = r.json().await.unwrap_or(Value::Null);
        let meta = store
            .job_result_meta(&job.result_key)
            .await
            .expect("result meta");
        let written_by_itself = meta.as_ref().is_some_and(|m| m.job_id == *id);
        if meta.as_ref().is_some_and(|m| m.updated_at != m.created_at) {
            rewritten += 1;
        }
        if job.attempts > 1 {
            reruns += 1;
        }
        if job.state == JobState::Succeeded
            && status == 200
            && result == json!({"slept_ms": sleep_ms})
            && written_by_itself
        {
            ok += 1;
        } else {
            eprintln!(
                "job {id}: {:?} attempts {}, result {status} {result}, {meta:?}",
                job.state, job.attempts
            );
        }
    }
    let (states, results) = store.job_counts().await.expect("counts");
    let extra_rows = (results - JOBS as i64).max(0);
    let duplicates = rewritten + extra_rows as usize;
    println!(
        "crash jobs ({label}): {kills} SIGKILLs ({kills_with_jobs} with jobs running, {interrupted} jobs interrupted), \
         {reruns} jobs ran more than once, {results} result rows, states {states:?}, {:.1} s",
        started.elapsed().as_secs_f64()
    );
    println!("jobs ok {ok}/{JOBS}, duplicates {duplicates}");
    for p in &mut procs {
        p.sigkill().await;
    }
    store.close().await;
    assert_eq!(kills, KILLS);
    assert_eq!(results, JOBS as i64, "one result row per job");
    assert_eq!(
        (ok, duplicates),
        (JOBS, 0),
        "jobs ok {ok}/{JOBS}, duplicates {duplicates}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_jobs_postgres_serve_and_two_workers_sigkilled_10_times() {
    let Ok(url) = std::env::var(POSTGRES_URL_VAR) else {
        eprintln!("{POSTGRES_URL_VAR} not set: PostgreSQL job crash test skipped");
        return;
    };
    let db = ScratchDb::create(&url).await.expect("scratch database");
    let dir = tempfile::tempdir().expect("temp dir");
    let target = Target {
        data_dir: dir.path().join("data"),
        database_url: Some(db.url.clone()),
    };
    crash_run(target, 2, "postgres").await;
    db.drop_database().await.expect("drop scratch database");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_jobs_sqlite_two_processes_on_one_file_sigkilled_10_times() {
    let dir = tempfile::tempdir().expect("temp dir");
    let target = Target {
        data_dir: dir.path().join("data"),
        database_url: None,
    };
    crash_run(target, 1, "sqlite").await;
}

/// SIGTERM to a process running a short and a long job: the short one finishes within the
/// grace period, the long one's lease is released when it ends (queued, the attempt not
/// counted, runnable at once although its 30 s lease had long to run), nothing new is
/// claimed after the signal, and the process exits 0 within the bound. For `serve`, a client
/// follows the long job's event stream meanwhile, which would hold a graceful HTTP shutdown
/// open for as long as the job lives: the bound must hold anyway.
async fn sigterm_run(mode: Mode, target: Target) {
    const GRACE_SECS: u64 = 3;
    // `serve` waits this much longer for HTTP connections (`orchesis::HTTP_DRAIN_EXTRA`).
    let http_extra = match mode {
        Mode::Serve => orchesis::HTTP_DRAIN_EXTRA,
        Mode::Work => Duration::ZERO,
    };
    let log = target.data_dir.join("processes.log");
    std::fs::create_dir_all(&target.data_dir).expect("data dir");
    let store = target.store().await;
    let long = store
        .enqueue("t", NewJob::new(JobKind::Noop, json!({"sleep_ms": 60_000})))
        .await
        .expect("enqueue");
    let short = store
        .enqueue("t", NewJob::new(JobKind::Noop, json!({"sleep_ms": 1_500})))
        .await
        .expect("enqueue");
    let grace = GRACE_SECS.to_string();
    let mut proc = Proc::start(
        mode,
        &target,
        &[
            "--workers",
            "2",
            "--job-lease-secs",
            "30",
            "--shutdown-grace-secs",
            &grace,
        ],
        &log,
    )
    .await;
    let deadline = Instant::now() + Duration::from_secs(30);
    while running_in(&store, proc.pid()).await < 2 {
        assert!(Instant::now() < deadline, "both jobs running within 30 s");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let _events = match mode {
        Mode::Work => None,
        Mode::Serve => {
            let token = admin_token(&target).await;
            let base = proc.base.clone().expect("serve base");
            let r = reqwest::Client::new()
                .get(format!("{base}/api/v1/jobs/{}/events", long.id))
                .bearer_auth(&token)
                .send()
                .await
                .expect("event stream");
            assert_eq!(r.status(), 200);
            Some(r)
        }
    };
    let signalled = Instant::now();
    proc.sigterm();
    // Enqueued after the signal, while both workers are busy: the one that finishes the
    // short job must not take it.
    let late = store
        .enqueue("t", NewJob::new(JobKind::Noop, json!({})))
        .await
        .expect("enqueue");
    let status: ExitStatus = tokio::time::timeout(
        Duration::from_secs(GRACE_SECS + 10) + http_extra,
        proc.child.wait(),
    )
    .await
    .expect("exits within the grace period plus 10 s")
    .expect("wait");
    let took = signalled.elapsed();
    println!(
        "sigterm ({mode:?}): exited {status} after {:.2} s (grace {GRACE_SECS} s)",
        took.as_secs_f64()
    );
    assert!(status.success(), "exit 0 on SIGTERM, got {status}");
    assert!(
        took >= Duration::from_millis(GRACE_SECS * 1000 - 200),
        "it waited for the grace period while the long job ran ({took:?})"
    );
    assert!(
        took <= Duration::from_secs(GRACE_SECS + 3) + http_extra,
        "bounded: grace {GRACE_SECS} s plus the release (and the HTTP drain), took {took:?}"
    );
    let short = store.get_job(short.id).await.expect("job");
    assert_eq!(
        short.state,
        JobState::Succeeded,
        "the short job finished within the grace period"
    );
    let long_now = store.get_job(long.id).await.expect("job");
    assert_eq!(
        long_now.state,
        JobState::Queued,
        "the long job was released"
    );
    assert_eq!(long_now.attempts, 0, "the released attempt is not counted");
    assert_eq!(long_now.lease_owner, None);
    let late_now = store.get_job(late.id).await.expect("job");
    assert_eq!(
        (late_now.state, late_now.attempts),
        (JobState::Queued, 0),
        "nothing claimed after SIGTERM"
    );
    // Re-runnable at once (its old lease would have lasted about 30 s more).
    let again = store
        .claim("next-worker", 60_000)
        .await
        .expect("claim")
        .expect("claimable now");
    assert_eq!((again.id, again.attempts), (long.id, 1));
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_work_finishes_short_jobs_and_releases_long_ones() {
    let dir = tempfile::tempdir().expect("temp dir");
    let target = Target {
        data_dir: dir.path().join("data"),
        database_url: None,
    };
    sigterm_run(Mode::Work, target).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_serve_finishes_short_jobs_and_releases_long_ones() {
    let Ok(url) = std::env::var(POSTGRES_URL_VAR) else {
        // The same run on SQLite: `serve`'s shutdown path matters more than the backend.
        let dir = tempfile::tempdir().expect("temp dir");
        let target = Target {
            data_dir: dir.path().join("data"),
            database_url: None,
        };
        sigterm_run(Mode::Serve, target).await;
        return;
    };
    let db = ScratchDb::create(&url).await.expect("scratch database");
    let dir = tempfile::tempdir().expect("temp dir");
    let target = Target {
        data_dir: dir.path().join("data"),
        database_url: Some(db.url.clone()),
    };
    sigterm_run(Mode::Serve, target).await;
    db.drop_database().await.expect("drop scratch database");
}

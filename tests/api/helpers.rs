//! Test support: a real server on port 0 (in-process), with its own data directory and,
//! when `ORCHESIS_TEST_POSTGRES_URL` is set, optionally its own PostgreSQL database.

use std::path::PathBuf;

use clap::Parser;
use orchesis::config::{Cli, Command, ServeArgs};
use serde_json::{Value, json};
use tokio::sync::oneshot;

/// Which metadata backend a test server uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

pub struct TestServer {
    pub base: String,
    pub client: reqwest::Client,
    /// A token with the admin scope.
    pub admin: String,
    pub data_dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
    scratch: Option<store::testing::ScratchDb>,
}

impl TestServer {
    /// Starts a server on SQLite with default settings.
    pub async fn start() -> Self {
        Self::start_with(Backend::Sqlite, &[])
            .await
            .expect("sqlite server starts")
    }

    /// Starts a server with extra `serve` flags. Returns `None` for PostgreSQL when no test
    /// server is configured.
    pub async fn start_with(backend: Backend, extra: &[&str]) -> Option<Self> {
        let data_dir = tempfile::tempdir().expect("temp dir");
        let scratch = match backend {
            Backend::Sqlite => None,
            Backend::Postgres => {
                let url = std::env::var(store::testing::POSTGRES_URL_VAR).ok()?;
                Some(
                    store::testing::ScratchDb::create(&url)
                        .await
                        .expect("scratch database"),
                )
            }
        };
        let dir = data_dir.path().to_str().expect("utf-8 path").to_owned();
        let mut argv = vec![
            "orchesis".to_owned(),
            "serve".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--data-dir".into(),
            dir,
        ];
        if let Some(db) = &scratch {
            argv.push("--database-url".into());
            argv.push(db.url.clone());
        }
        // Tests run on small disks too: no headroom unless a test asks for it.
        if !extra.contains(&"--min-free-bytes") {
            argv.extend(["--min-free-bytes".to_owned(), "0".to_owned()]);
        }
        argv.extend(extra.iter().map(|s| s.to_string()));
        let Command::Serve(args) = Cli::parse_from(argv).command else {
            unreachable!()
        };
        Some(Self::from_args(args, data_dir, scratch).await)
    }

    async fn from_args(
        args: ServeArgs,
        data_dir: tempfile::TempDir,
        scratch: Option<store::testing::ScratchDb>,
    ) -> Self {
        let state = orchesis::build_state(&args).await.expect("state builds");
        let pool = args.worker.pool_config();
        let admin = state
            .store
            .create_token("test", "admin", &[store::Scope::Admin])
            .await
            .expect("token")
            .secret
            .expose()
            .to_owned();
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            orchesis::serve(state, listener, pool, async move {
                let _ = rx.await;
            })
            .await
            .expect("server runs");
        });
        Self {
            base: format!("http://{addr}"),
            client: reqwest::Client::new(),
            admin,
            data_dir,
            stop: Some(tx),
            task: Some(task),
            scratch,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub fn data_path(&self) -> PathBuf {
        self.data_dir.path().to_path_buf()
    }

    /// Creates a token with `scopes` through the API and returns its secret.
    pub async fn token(&self, scopes: &[&str]) -> String {
        let r = self
            .post_json(
                "/api/v1/tokens",
                &json!({"name": "t", "scopes": scopes}),
                &self.admin,
            )
            .await;
        assert_eq!(r.0, 201, "{}", r.1);
        r.1["secret"].as_str().expect("secret").to_owned()
    }

    pub async fn post_json(&self, path: &str, body: &Value, token: &str) -> (u16, Value) {
        let r = self
            .client
            .post(self.url(path))
            .bearer_auth(token)
            .json(body)
            .send()
            .await
            .expect("request");
        status_json(r).await
    }

    pub async fn get_json(&self, path: &str, token: &str) -> (u16, Value) {
        let r = self
            .client
            .get(self.url(path))
            .bearer_auth(token)
            .send()
            .await
            .expect("request");
        status_json(r).await
    }

    /// A session and a take in it; returns the take id.
    pub async fn take(&self) -> String {
        let (s, session) = self
            .post_json("/api/v1/sessions", &json!({"title": "s"}), &self.admin)
            .await;
        assert_eq!(s, 201, "{session}");
        let body = json!({"session_id": session["id"], "name": "take", "fps": 60.0});
        let (s, take) = self.post_json("/api/v1/takes", &body, &self.admin).await;
        assert_eq!(s, 201, "{take}");
        take["id"].as_str().expect("id").to_owned()
    }

    /// `PUT /api/v1/takes/{take}/assets/{name}?kind=KIND[&camera=…]` with the bytes' SHA-256, as
    /// the admin; returns the status and the body.
    pub async fn put_asset(
        &self,
        take: &str,
        name: &str,
        kind: &str,
        camera: Option<&str>,
        bytes: Vec<u8>,
    ) -> (u16, Value) {
        let camera = camera.map_or(String::new(), |c| format!("&camera={c}"));
        let r = self
            .client
            .put(self.url(&format!(
                "/api/v1/takes/{take}/assets/{name}?kind={kind}{camera}"
            )))
            .bearer_auth(&self.admin)
            .header("x-checksum-sha256", sha256_hex(&bytes))
            .body(bytes)
            .send()
            .await
            .unwrap();
        status_json(r).await
    }

    /// Polls `GET /api/v1/jobs/{id}` until the job is in state `want` (up to 15 s).
    pub async fn wait_for_job(&self, id: &str, want: &str) -> Value {
        for _ in 0..300 {
            let (_, job) = self
                .get_json(&format!("/api/v1/jobs/{id}"), &self.admin)
                .await;
            if job["state"] == want {
                return job;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        panic!("job {id} never became {want}");
    }

    /// Stops the server and removes its scratch database.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(task) = self.task.take() {
            let _ = task.await;
        }
        if let Some(db) = self.scratch.take() {
            db.drop_database().await.expect("drop scratch database");
        }
    }
}

pub async fn status_json(r: reqwest::Response) -> (u16, Value) {
    let status = r.status().as_u16();
    let text = r.text().await.expect("body");
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

/// tus `Upload-Metadata` from pairs.
pub fn tus_metadata(pairs: &[(&str, &str)]) -> String {
    use base64::Engine;
    pairs
        .iter()
        .map(|(k, v)| {
            format!(
                "{k} {}",
                base64::engine::general_purpose::STANDARD.encode(v)
            )
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Lowercase hex SHA-256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}

/// Deterministic pseudo-random bytes.
pub fn random_bytes(len: usize, seed: u64) -> Vec<u8> {
    use rand::{RngCore, SeedableRng};
    let mut v = vec![0u8; len];
    rand::rngs::StdRng::seed_from_u64(seed).fill_bytes(&mut v);
    v
}

//! Command line and environment: one clap struct, parsed once, validated at start-up.
//!
//! Every option is also an environment variable `ORCHESIS_…`; the flag wins over the
//! variable. `check-config` prints the resolved configuration without starting anything.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use store::Scope;

#[derive(Debug, Parser)]
#[command(
    name = "orchesis",
    version,
    about = "Archive server for dance and movement arts"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP API and embedded workers.
    Serve(ServeArgs),
    /// Run workers only (any number of `work` and `serve` processes may share one store).
    Work(WorkArgs),
    /// Apply database migrations and exit.
    Migrate(StoreArgs),
    /// Validate the configuration, print it (passwords redacted) and exit.
    CheckConfig(ServeArgs),
    /// Administrative commands; safe to run while a server uses the same store.
    Admin {
        #[command(flatten)]
        store: StoreArgs,
        #[command(subcommand)]
        command: AdminCommand,
    },
    /// Run a benchmark suite and print one JSON object per case and line.
    Bench(BenchArgs),
    /// Read and write mocap files without a server: import, export, info.
    Motion {
        #[command(subcommand)]
        command: MotionCommand,
    },
    /// Labanotation: notate a motion, render a score (no server needed); search a server's archive.
    Laban {
        #[command(subcommand)]
        command: LabanCommand,
    },
    /// Compare an estimated motion with ground truth: MPJPE, Procrustes-aligned MPJPE and PCK over
    /// the 15 HumanEva joints, per joint and over time.
    Eval(EvalArgs),
    /// Film a synthetic multi-camera take with exact ground truth: a body dancing a built-in phrase
    /// (or any motion file), rendered by a ring of calibrated cameras into a take directory.
    Synth(SynthArgs),
    /// Estimate the 3D motion of the performer in a take directory (calibrated cameras, image
    /// sequences or video, optional clean plates and 2D keypoints), without markers.
    Estimate(EstimateArgs),
}

#[derive(Debug, Args)]
pub struct EstimateArgs {
    /// The take directory (`take.json`, the calibration, each camera's frames).
    #[arg(long)]
    pub take: PathBuf,
    /// Where to write the motion JSON; per-frame confidence, cost terms and evaluations go to
    /// `NAME.report.json` beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the particle filter (same seed, same take: same motion, byte for byte).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The classic annealed particle filter (every parameter at once, fixed particles and layers)
    /// instead of the adaptive one.
    #[arg(long)]
    pub no_adapt: bool,
    /// Use only these cameras (comma-separated names).
    #[arg(long)]
    pub views: Option<String>,
    /// Switch cost terms off (repeatable): silhouette, edge, topology, keypoints.
    #[arg(long, value_delimiter = ',')]
    pub without: Vec<String>,
    /// Weights of the cost terms: silhouette, edge, topology, keypoints (default 1,0,0,1; the edge
    /// term adds a Canny pass per view and frame, the topology term a visual hull and an eigenbasis).
    #[arg(long, value_delimiter = ',')]
    pub weights: Option<Vec<f64>>,
    /// Work at full resolution / N (default: about 120 pixels on the short side).
    #[arg(long)]
    pub downscale: Option<u32>,
    /// The performer's height in metres (default: measured from the silhouettes).
    #[arg(long, value_parser = parse_body_height)]
    pub body_height: Option<f64>,
    /// The performer's build, when known: every girth of the body times this (default 1, an
    /// average build; 0.8 slender, 1.3 heavy), as `synth --girth` films it.
    #[arg(long, value_parser = parse_girth)]
    pub girth: Option<f64>,
    /// Only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Smooth the finished motion over time by a Gaussian of this σ in frames (0: keep every
    /// frame as tracked). Never across a re-initialisation.
    #[arg(long, default_value_t = pose::estimate::SMOOTHING_FRAMES, value_parser = parse_smoothing)]
    pub smooth: f64,
    /// No per-frame progress on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Write, for every tenth frame, what the estimator saw and fitted: one PNG per camera
    /// with the observed silhouette (grey), image edges (red) and the fitted body's outline (green).
    #[arg(long)]
    pub debug_dir: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// The take directory to write (created; files in it are replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// A motion to film (motion JSON, BVH, C3D, TRC…), retargeted onto the body; by default the
    /// built-in phrases.
    #[arg(long, conflicts_with = "phrases")]
    pub motion: Option<PathBuf>,
    /// Built-in phrases to dance one after another (comma-separated): arm-circles, port-de-bras,
    /// turn, jump, travelling-steps, deep-bend, kick, bow.
    #[arg(
        long = "phrase",
        value_delimiter = ',',
        default_value = "port-de-bras,turn,jump,kick"
    )]
    pub phrases: Vec<String>,
    /// Number of cameras, on a ring around the performer.
    #[arg(long, default_value_t = 4)]
    pub cameras: usize,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480")]
    pub size: String,
    /// Frame rate of the take.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Number of frames (by default the whole motion; longer phrases repeat).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Sensor noise, standard deviation in 8-bit levels (0 for clean images).
    #[arg(long, default_value_t = 2.0)]
    pub noise: f64,
    /// Also write the OpenPose BODY_25 keypoints a detector would report, per camera and frame.
    #[arg(long)]
    pub keypoints: bool,
    /// Pixel noise of the keypoints (standard deviation, pixels).
    #[arg(long, default_value_t = 3.0)]
    pub keypoint_noise_px: f64,
    /// Share of keypoints dropped (reported with confidence 0).
    #[arg(long, default_value_t = 0.05)]
    pub keypoint_dropout: f64,
    /// Write each camera as an H.264 MP4 instead of a PNG sequence.
    #[arg(long)]
    pub video: bool,
    /// Seed of every random choice; the same seed writes the same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The performer's standing height, metres (ignored with --motion, whose proportions are used).
    #[arg(long, default_value_t = 1.70)]
    pub body_height: f64,
    /// The performer's build: 1 average, 0.8 slender, 1.3 heavy.
    #[arg(long, default_value_t = 1.0)]
    pub girth: f64,
    /// Turn the built-in phrases about the vertical by this many degrees (positive towards +X).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub facing: f64,
    /// Dance the built-in phrases mirrored (left and right swapped).
    #[arg(long)]
    pub mirror: bool,
    /// Scale the phrases' gestures (clamped to 0.5–1.3).
    #[arg(long, default_value_t = 1.0)]
    pub amplitude: f64,
    /// Scale the phrases' tempo (2 = twice as fast; clamped to 0.5–2).
    #[arg(long, default_value_t = 1.0)]
    pub tempo: f64,
    /// Radius of the camera ring, metres.
    #[arg(long, default_value_t = 3.6)]
    pub rig_radius: f64,
    /// Height of the cameras, metres.
    #[arg(long, default_value_t = 1.5)]
    pub rig_height: f64,
    /// Horizontal field of view of every camera, degrees.
    #[arg(long, default_value_t = 60.0)]
    pub fov: f64,
    /// No pillar hiding part of the performer from the last camera.
    #[arg(long)]
    pub no_occluder: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The estimated motion (motion JSON or any readable mocap file).
    #[arg(long, required_unless_present = "batch")]
    pub estimate: Option<PathBuf>,
    /// The ground truth (e.g. `truth.json` of a synthetic take).
    #[arg(long, required_unless_present = "batch")]
    pub truth: Option<PathBuf>,
    /// Evaluate every take directory under DIR (each with `take.json` and `truth.json`): estimate
    /// the takes that have no `estimate.json` yet, then print per-take PCK@150 mm and MPJPE with
    /// their mean and minimum, and write `DIR/eval.csv` and `DIR/eval.svg`.
    #[arg(long, conflicts_with_all = ["estimate", "truth"])]
    pub batch: Option<PathBuf>,
    /// With --batch: the classic filter instead of the adaptive one for takes still to estimate.
    #[arg(long, requires = "batch")]
    pub no_adapt: bool,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also draw the error over time per joint into this SVG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum LabanCommand {
    /// Write a motion (motion JSON or any readable mocap file) down as a Labanotation score JSON.
    Notate {
        /// The motion to notate.
        file: PathBuf,
        /// Where to write the score JSON.
        #[arg(long)]
        out: PathBuf,
        /// Tempo in beats per minute; estimated from the movement by default.
        #[arg(long)]
        tempo: Option<f64>,
        /// Output format: Orchesis score JSON, or LabanotationSuite JSON (its per-frame "naive"
        /// layout; the four arm columns only).
        #[arg(long, value_enum, default_value_t = ScoreFormat::Orchesis)]
        format: ScoreFormat,
    },
    /// Draw a score (Orchesis or LabanotationSuite JSON, told apart by content) as an SVG staff
    /// (read bottom to top).
    Render {
        /// The score JSON.
        file: PathBuf,
        /// Where to write the SVG.
        #[arg(long)]
        out: PathBuf,
    },
    /// Search a running server's archive by Laban symbols, e.g.
    /// `"right_arm: forward high 1, right middle 1 @mirror"`.
    Search {
        /// The query text.
        query: String,
        /// The server's base URL.
        #[arg(long, env = "ORCHESIS_SERVER", default_value = "http://127.0.0.1:8080")]
        server: String,
        /// An API token with scope `read` (not needed when the server allows anonymous reads).
        #[arg(long, env = "ORCHESIS_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Print the server's JSON answer instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// The score formats `laban notate` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScoreFormat {
    /// Orchesis score JSON (every column, the per-frame track).
    Orchesis,
    /// LabanotationSuite JSON (arm columns only).
    Labanotationsuite,
}

#[derive(Debug, Subcommand)]
pub enum MotionCommand {
    /// Read a mocap file (BVH, C3D, TRC, Kinect CSV) and write it as Orchesis motion JSON.
    Import {
        /// The file to read.
        file: PathBuf,
        /// Its format; by default from the file name, else from its first bytes.
        #[arg(long)]
        format: Option<formats::MocapFormat>,
        /// Where to write the motion JSON.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write a motion (motion JSON, or any readable mocap file) in another format.
    Export {
        /// The motion to read (motion JSON, BVH, C3D, TRC or Kinect CSV).
        file: PathBuf,
        /// Output format.
        #[arg(long)]
        format: crate::export::ExportFormat,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print what a mocap file holds: joints, frames, rate, duration, units, warnings.
    Info {
        /// The file to read.
        file: PathBuf,
        /// Its format; by default from the file name, else from its first bytes.
        #[arg(long)]
        format: Option<formats::MocapFormat>,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Free disk space the blob store keeps by default: 1 GiB.
pub const DEFAULT_MIN_FREE_BYTES: u64 = 1 << 30;

#[derive(Debug, Subcommand)]
pub enum AdminCommand {
    /// API tokens.
    Token {
        #[command(subcommand)]
        command: TokenCommand,
    },
    /// Copy every row of one database into another, empty one (e.g. SQLite to PostgreSQL),
    /// then check that every blob the rows name is in the blob store with the right hash.
    CopyStore(CopyStoreArgs),
    /// Check that every blob the database names is in the blob store and hashes to its name
    /// (e.g. after restoring a backup); exits non-zero on any missing or corrupt blob.
    VerifyBlobs,
}

#[derive(Debug, Clone, Args)]
pub struct CopyStoreArgs {
    /// Database to copy from: `sqlite://PATH` or `postgres://…` (at this binary's migration).
    #[arg(long)]
    pub from: String,
    /// Database to copy into: migrated first, and it must hold no rows.
    #[arg(long)]
    pub to: String,
    /// Rows per INSERT statement.
    #[arg(long, default_value_t = 500)]
    pub batch_size: usize,
}

#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Create a token and print its secret alone on one line (it is shown only once).
    Create {
        /// Comma-separated scopes: read, upload, admin (upload includes read; admin includes all).
        #[arg(long, value_delimiter = ',', required = true)]
        scope: Vec<Scope>,
        /// A name to recognise the token by, e.g. the studio that uses it.
        #[arg(long, default_value = "unnamed")]
        name: String,
    },
    /// List tokens (never their secrets).
    List,
    /// Revoke a token by id; it stops working at once.
    Revoke { id: uuid::Uuid },
}

/// Where the metadata and blobs live.
#[derive(Debug, Clone, Args)]
pub struct StoreArgs {
    /// Directory for the embedded database, blobs and uploads in flight.
    #[arg(
        long,
        global = true,
        env = "ORCHESIS_DATA_DIR",
        default_value = "./data"
    )]
    pub data_dir: PathBuf,
    /// Database URL: `sqlite://PATH` or `postgres://USER@HOST/DB`. Default: SQLite at
    /// DATA_DIR/orchesis.db.
    #[arg(long, global = true, env = "ORCHESIS_DATABASE_URL")]
    pub database_url: Option<String>,
    /// Blob store: `s3://BUCKET/PREFIX` keeps blobs in S3 (endpoint and credentials from the
    /// standard AWS_* variables), staging uploads in DATA_DIR/blobs. Default: DATA_DIR/blobs.
    #[arg(long, global = true, env = "ORCHESIS_BLOB_URL")]
    pub blob_url: Option<String>,
    /// Write the whole blocks of tus uploads with O_DIRECT (past the page cache), where the
    /// filesystem allows it; `false` writes everything through the page cache.
    #[arg(
        long,
        global = true,
        env = "ORCHESIS_DIRECT_IO",
        default_value_t = true,
        action = clap::ArgAction::Set
    )]
    pub direct_io: bool,
}

impl StoreArgs {
    pub fn database_url(&self) -> String {
        match &self.database_url {
            Some(url) => url.clone(),
            None => format!("sqlite://{}", self.data_dir.join("orchesis.db").display()),
        }
    }

    /// The local blob directory: the blob store, or with `--blob-url` its staging area.
    pub fn blob_dir(&self) -> PathBuf {
        self.data_dir.join("blobs")
    }

    /// The S3 location of `--blob-url`, if one is given.
    pub fn blob_location(&self) -> Result<Option<blob::S3Location>, String> {
        match &self.blob_url {
            None => Ok(None),
            Some(url) => url
                .parse()
                .map(Some)
                .map_err(|e| format!("--blob-url `{url}`: {e}")),
        }
    }
}

/// How `serve` delivers webhooks (events about ended jobs, see docs/operations.md).
#[derive(Debug, Clone, Args)]
pub struct WebhookArgs {
    /// Attempts to deliver one event before it is marked failed.
    #[arg(long, env = "ORCHESIS_WEBHOOK_MAX_ATTEMPTS", default_value_t = 8)]
    pub webhook_max_attempts: u32,
    /// Milliseconds before the first retry; each further retry waits about twice as long.
    #[arg(long, env = "ORCHESIS_WEBHOOK_RETRY_BASE_MS", default_value_t = 10_000)]
    pub webhook_retry_base_ms: u64,
    /// Seconds one delivery (connect, send, answer) may take.
    #[arg(long, env = "ORCHESIS_WEBHOOK_TIMEOUT_SECS", default_value_t = 10)]
    pub webhook_timeout_secs: u64,
}

impl WebhookArgs {
    pub fn sender_config(&self) -> crate::webhook::SenderConfig {
        crate::webhook::SenderConfig {
            max_attempts: i64::from(self.webhook_max_attempts.max(1)),
            retry_base: Duration::from_millis(self.webhook_retry_base_ms.max(1)),
            timeout: Duration::from_secs(self.webhook_timeout_secs.max(1)),
            ..crate::webhook::SenderConfig::default()
        }
    }
}

/// How many jobs run at once in this process.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// Workers in this process (0: none). Default: the number of CPU cores.
    #[arg(long, env = "ORCHESIS_WORKERS")]
    pub workers: Option<usize>,
    /// Seconds a worker's lease on a job lasts without a heartbeat.
    #[arg(long, env = "ORCHESIS_JOB_LEASE_SECS", default_value_t = 10)]
    pub job_lease_secs: u64,
    /// Seconds running jobs may take to finish after SIGTERM; the leases of jobs still
    /// running then are released, so other workers run them at once.
    #[arg(long, env = "ORCHESIS_SHUTDOWN_GRACE_SECS", default_value_t = 5)]
    pub shutdown_grace_secs: u64,
}

impl WorkerArgs {
    pub fn pool_config(&self) -> crate::worker::PoolConfig {
        let mut config = crate::worker::PoolConfig::default();
        if let Some(n) = self.workers {
            config.workers = n;
        }
        config.lease = Duration::from_secs(self.job_lease_secs.max(1));
        config.shutdown_grace = Duration::from_secs(self.shutdown_grace_secs);
        config
    }
}

#[derive(Debug, Clone, Args)]
pub struct WorkArgs {
    #[command(flatten)]
    pub store: StoreArgs,
    #[command(flatten)]
    pub worker: WorkerArgs,
}

#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    #[command(flatten)]
    pub store: StoreArgs,
    #[command(flatten)]
    pub worker: WorkerArgs,
    #[command(flatten)]
    pub webhooks: WebhookArgs,
    /// Address to listen on; port 0 picks a free port.
    #[arg(long, env = "ORCHESIS_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Allow reading without a token (for public archives). Writes always need a token.
    #[arg(long, env = "ORCHESIS_ANONYMOUS_READ")]
    pub anonymous_read: bool,
    /// Accept the parameters that exist only for the test suite (an estimate job's
    /// `interrupt_after_chunks`); off, they are refused as unknown fields. Not for production.
    #[arg(long, env = "ORCHESIS_TEST_HOOKS", hide = true)]
    pub test_hooks: bool,
    /// Largest accepted upload, in bytes.
    #[arg(long, env = "ORCHESIS_MAX_UPLOAD_BYTES", default_value_t = 1 << 40)]
    pub max_upload_bytes: u64,
    /// Uploads receiving data at the same time; more get 503 with Retry-After.
    #[arg(long, env = "ORCHESIS_MAX_CONCURRENT_UPLOADS", default_value_t = 32)]
    pub max_concurrent_uploads: usize,
    /// Free disk space to keep on the data disk; uploads that would eat into it get 507.
    #[arg(long, env = "ORCHESIS_MIN_FREE_BYTES", default_value_t = DEFAULT_MIN_FREE_BYTES)]
    pub min_free_bytes: u64,
    /// Largest JSON request body, in bytes.
    #[arg(long, env = "ORCHESIS_JSON_BODY_LIMIT", default_value_t = 1 << 20)]
    pub json_body_limit: usize,
    /// Largest body of one tus PATCH or small-file PUT, in bytes.
    #[arg(long, env = "ORCHESIS_CHUNK_BODY_LIMIT", default_value_t = 256 << 20)]
    pub chunk_body_limit: usize,
    /// Seconds an unfinished upload is kept before it expires (default three days).
    #[arg(long, env = "ORCHESIS_UPLOAD_EXPIRY_SECS", default_value_t = 72 * 3600)]
    pub upload_expiry_secs: u64,
    /// Seconds a non-upload request may take before it is answered 408.
    #[arg(long, env = "ORCHESIS_REQUEST_TIMEOUT_SECS", default_value_t = 30)]
    pub request_timeout_secs: u64,
    /// Origins allowed by CORS (comma-separated); `*` allows any. Default: none (same origin).
    #[arg(long, env = "ORCHESIS_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
}

impl ServeArgs {
    /// Checks what clap cannot; returns every problem at once.
    pub fn validate(&self) -> Result<(), String> {
        let mut problems = Vec::new();
        if self.max_concurrent_uploads == 0 {
            problems.push("--max-concurrent-uploads must be at least 1".to_owned());
        }
        if self.json_body_limit < 1024 {
            problems.push("--json-body-limit must be at least 1024 bytes".to_owned());
        }
        if self.chunk_body_limit < 64 * 1024 {
            problems.push("--chunk-body-limit must be at least 65536 bytes".to_owned());
        }
        if self.upload_expiry_secs == 0 {
            problems.push("--upload-expiry-secs must be at least 1".to_owned());
        }
        if self.request_timeout_secs == 0 {
            problems.push("--request-timeout-secs must be at least 1".to_owned());
        }
        for o in &self.cors_origins {
            if o != "*" && !(o.starts_with("http://") || o.starts_with("https://")) {
                problems.push(format!(
                    "CORS origin `{o}` must be `*` or start with http:// or https://"
                ));
            }
        }
        if let Some(url) = &self.store.database_url
            && !(url.starts_with("sqlite:")
                || url.starts_with("postgres://")
                || url.starts_with("postgresql://"))
        {
            problems.push(
                "--database-url must start with sqlite:, postgres:// or postgresql://".to_owned(),
            );
        }
        if let Err(e) = self.store.blob_location() {
            problems.push(e);
        }
        if self.webhooks.webhook_max_attempts == 0 || self.webhooks.webhook_max_attempts > 100 {
            problems.push("--webhook-max-attempts must be between 1 and 100".to_owned());
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems.join("\n"))
        }
    }

    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs(self.request_timeout_secs)
    }

    pub fn upload_expiry(&self) -> Duration {
        Duration::from_secs(self.upload_expiry_secs)
    }
}

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Suite to run, e.g. `ingest`.
    pub suite: String,
    /// Print JSON lines (the only output format; accepted for clarity in scripts).
    #[arg(long)]
    pub json: bool,
    /// Fewer runs and smaller inputs, for smoke tests.
    #[arg(long)]
    pub quick: bool,
    /// PostgreSQL server for the `queue` suite (default: ORCHESIS_TEST_POSTGRES_URL); the
    /// bench creates and drops a scratch database there, touching nothing else.
    #[arg(long, env = "ORCHESIS_BENCH_DATABASE_URL")]
    pub database_url: Option<String>,
}

/// `--smooth`: a σ in frames between 0 and [`pose::estimate::MAX_SMOOTHING_FRAMES`].
fn parse_smoothing(s: &str) -> Result<f64, String> {
    let most = pose::estimate::MAX_SMOOTHING_FRAMES;
    match s.parse::<f64>() {
        Ok(v) if (0.0..=most).contains(&v) => Ok(v),
        Ok(_) => Err(format!("must be between 0 and {most} (frames)")),
        Err(e) => Err(format!("not a number: {e}")),
    }
}

/// A performer's height (`estimate --body-height`), metres.
fn parse_body_height(s: &str) -> Result<f64, String> {
    let v = s.parse::<f64>().map_err(|e| format!("not a number: {e}"))?;
    crate::estimate_cli::within(v, &crate::estimate_cli::BODY_HEIGHT_M, "metres")
}

/// A build (`estimate --girth`).
fn parse_girth(s: &str) -> Result<f64, String> {
    let v = s.parse::<f64>().map_err(|e| format!("not a number: {e}"))?;
    crate::estimate_cli::within(v, &crate::estimate_cli::GIRTH, "1 is an average build")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_is_well_formed() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }

    #[test]
    fn defaults_and_scopes_parse() {
        let cli = Cli::try_parse_from(["orchesis", "serve"]).unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("serve")
        };
        assert_eq!(args.listen.to_string(), "127.0.0.1:8080");
        assert_eq!(args.store.database_url(), "sqlite://./data/orchesis.db");
        args.validate().unwrap();

        let cli = Cli::try_parse_from([
            "orchesis",
            "admin",
            "token",
            "create",
            "--scope",
            "read,upload",
        ])
        .unwrap();
        let Command::Admin {
            command:
                AdminCommand::Token {
                    command: TokenCommand::Create { scope, .. },
                },
            ..
        } = cli.command
        else {
            panic!("token create")
        };
        assert_eq!(scope, vec![Scope::Read, Scope::Upload]);

        let cli =
            Cli::try_parse_from(["orchesis", "serve", "--blob-url", "s3://archive/blobs"]).unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("serve")
        };
        args.validate().unwrap();
        let location = args.store.blob_location().unwrap().unwrap();
        assert_eq!((location.bucket(), location.prefix()), ("archive", "blobs"));
        let cli = Cli::try_parse_from(["orchesis", "serve", "--blob-url", "/srv/blobs"]).unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("serve")
        };
        let problems = args.validate().unwrap_err();
        assert!(problems.contains("--blob-url `/srv/blobs`"), "{problems}");
        assert!(
            Cli::try_parse_from(["orchesis", "admin", "token", "create", "--scope", "root"])
                .is_err()
        );
    }
}

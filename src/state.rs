//! The application state: one `Clone` struct of cheap handles, passed to handlers with `State`.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::Semaphore;

use crate::metrics::Metrics;

/// Settings the request handlers consult, resolved once from the configuration.
#[derive(Debug, Clone)]
pub struct Settings {
    pub anonymous_read: bool,
    /// Test-only parameters are accepted (`--test-hooks`).
    pub test_hooks: bool,
    pub max_upload_bytes: u64,
    pub chunk_body_limit: usize,
    pub json_body_limit: usize,
    pub upload_expiry: Duration,
    pub request_timeout: Duration,
    pub cors_origins: Vec<String>,
    /// How the webhook sender posts events.
    pub webhooks: crate::webhook::SenderConfig,
}

impl Settings {
    pub fn from_args(args: &crate::config::ServeArgs) -> Self {
        Self {
            anonymous_read: args.anonymous_read,
            test_hooks: args.test_hooks,
            max_upload_bytes: args.max_upload_bytes,
            chunk_body_limit: args.chunk_body_limit,
            json_body_limit: args.json_body_limit,
            upload_expiry: args.upload_expiry(),
            request_timeout: args.request_timeout(),
            cors_origins: args.cors_origins.clone(),
            webhooks: args.webhooks.sender_config(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct AppState {
    pub store: store::Store,
    pub blobs: blob::BlobStore,
    pub settings: Arc<Settings>,
    pub metrics: Arc<Metrics>,
    /// Bounds the uploads that receive data at the same time.
    pub upload_slots: Arc<Semaphore>,
    /// Wakes this process's idle workers when a job is enqueued here.
    pub job_wake: Arc<tokio::sync::Notify>,
    /// The in-memory Laban search index, kept current from the store.
    pub search: crate::search::SearchIndex,
}

//! Orchesis, the server package: configuration, application state, the HTTP layer and the
//! run modes. Library crates under `crates/` do the work; this package wires them together.

pub mod bench;
pub mod config;
pub mod copy_store;
pub mod estimate_cli;
pub mod export;
pub mod http;
pub mod metrics;
pub mod motion_cli;
pub mod pose_cli;
pub mod search;
pub mod state;
pub mod webhook;
pub mod worker;

use std::future::{Future, IntoFuture};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use tokio::net::TcpListener;

pub use http::app;
use state::{AppState, Settings};

/// Opens the metadata store of `args`, creating the data directory for SQLite, and runs
/// migrations.
pub async fn open_store(args: &config::StoreArgs) -> anyhow::Result<store::Store> {
    if args.database_url.is_none() {
        std::fs::create_dir_all(&args.data_dir)
            .with_context(|| format!("creating data directory {}", args.data_dir.display()))?;
    }
    let url = args.database_url();
    let store = store::Store::connect(&url)
        .await
        .with_context(|| format!("opening {}", store::redact_url(&url)))?;
    store.migrate().await.context("running migrations")?;
    Ok(store)
}

/// Opens the blob store of `args`: the local directory, or the S3 bucket of `--blob-url`
/// (whose uploads and publishes stage under the local blob directory).
pub async fn open_blobs(
    args: &config::StoreArgs,
    min_free_bytes: u64,
) -> anyhow::Result<blob::BlobStore> {
    let config = blob::StoreConfig {
        root: args.blob_dir(),
        min_free_bytes,
        direct_io: args.direct_io,
    };
    Ok(match args.blob_location().map_err(anyhow::Error::msg)? {
        None => blob::BlobStore::open_local(config)
            .await
            .with_context(|| format!("opening blob store in {}", args.blob_dir().display()))?,
        Some(location) => {
            let name = location.to_string();
            blob::BlobStore::open_s3(location, config)
                .await
                .with_context(|| format!("opening blob store {name}"))?
        }
    })
}

/// Builds the application state for `serve`.
pub async fn build_state(args: &config::ServeArgs) -> anyhow::Result<AppState> {
    let store = open_store(&args.store).await?;
    let blobs = open_blobs(&args.store, args.min_free_bytes).await?;
    let stale = blobs
        .cleanup_tmp()
        .await
        .context("cleaning the blob store's temp files")?;
    if stale > 0 {
        tracing::info!(
            files = stale,
            "removed unfinished blob writes left by an earlier run"
        );
    }
    let sent = blobs
        .publish_leftovers()
        .await
        .context("sending blobs an earlier run verified but did not send")?;
    if sent > 0 {
        tracing::info!(
            blobs = sent,
            "sent blobs an earlier run verified but did not send"
        );
    }
    Ok(AppState {
        blobs,
        settings: Arc::new(Settings::from_args(args)),
        metrics: Arc::new(metrics::Metrics::default()),
        upload_slots: Arc::new(tokio::sync::Semaphore::new(args.max_concurrent_uploads)),
        job_wake: store.job_wake(),
        search: search::SearchIndex::default(),
        store,
    })
}

/// How long past the workers' grace period `serve` waits for HTTP connections to close.
pub const HTTP_DRAIN_EXTRA: Duration = Duration::from_secs(5);

/// Serves `state` on `listener` with `pool` workers until `shutdown` resolves, then finishes
/// requests in flight and, at the same time, lets running jobs finish (within the pool's
/// grace period, after which their leases are released). Connections still open
/// [`HTTP_DRAIN_EXTRA`] after the grace period (an event stream of a job that is not going
/// to end) are closed, so shutdown is bounded. Also sweeps expired uploads every minute and sends webhook events from the outbox.
pub async fn serve(
    state: AppState,
    listener: TcpListener,
    mut pool: worker::PoolConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    pool.blobs = Some(state.blobs.clone());
    pool.metrics.get_or_insert_with(|| state.metrics.clone());
    // The workers hear the shutdown when the HTTP side does, not after it has drained (a
    // long-lived request such as an event stream must not hold the workers' bound up).
    let shutdown = async move {
        shutdown.await;
        let _ = stop_tx.send(true);
    };
    let mut stopping = stop_rx.clone();
    let drain_bound = pool.shutdown_grace + HTTP_DRAIN_EXTRA;
    let workers = tokio::spawn(worker::run_pool(
        state.store.clone(),
        pool,
        state.job_wake.clone(),
        stop_rx.clone(),
    ));
    let webhooks = {
        let (store, config) = (state.store.clone(), state.settings.webhooks.clone());
        tokio::spawn(async move {
            if let Err(e) = webhook::run_sender(store, config, stop_rx).await {
                tracing::error!(error = %e, "the webhook sender stopped; webhooks are not sent");
            }
        })
    };
    let sweeper = {
        let state = state.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(60));
            loop {
                tick.tick().await;
                match http::uploads::expire_uploads(&state).await {
                    Ok(0) => {}
                    Ok(n) => tracing::info!(uploads = n, "removed expired uploads"),
                    Err(e) => tracing::warn!(error = ?e, "sweeping expired uploads failed"),
                }
            }
        })
    };
    // Load the search index now, not at the first search, and keep it near the store's state.
    let indexer = {
        let state = state.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(10));
            loop {
                tick.tick().await;
                let started = std::time::Instant::now();
                match state.search.refresh(&state.store).await {
                    Ok(n) => tracing::debug!(
                        scores = n,
                        ms = started.elapsed().as_millis() as u64,
                        "search index current"
                    ),
                    Err(e) => tracing::warn!(error = %e, "refreshing the search index failed"),
                }
            }
        })
    };
    let store = state.store.clone();
    let server = axum::serve(listener, app(state))
        .with_graceful_shutdown(shutdown)
        .into_future();
    let result = tokio::select! {
        result = server => result,
        () = async {
            let _ = stopping.wait_for(|stop| *stop).await;
            tokio::time::sleep(drain_bound).await;
        } => {
            tracing::warn!("HTTP connections still open at the shutdown bound; closing them");
            Ok(())
        }
    };
    sweeper.abort();
    indexer.abort();
    let _ = workers.await;
    let _ = webhooks.await;
    store.close().await;
    result.context("serving HTTP")
}

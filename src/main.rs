//! The `orchesis` binary: parses configuration, sets up logging and runs one mode.

use anyhow::Context;
use clap::Parser;
use orchesis::config::{AdminCommand, Cli, Command, TokenCommand};
use tracing_subscriber::EnvFilter;

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_env("ORCHESIS_LOG").unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Command::Bench(args) = &cli.command {
        // Benchmarks build their own runtimes where they need one.
        for record in orchesis::bench::run_suite(args)? {
            println!("{}", record.to_json());
        }
        return Ok(());
    }
    let command = match cli.command {
        Command::Motion { command } => return orchesis::motion_cli::run(command),
        Command::Laban { command } => return orchesis::motion_cli::laban(command),
        Command::Eval(args) => return orchesis::pose_cli::eval(args),
        Command::Synth(args) => return orchesis::pose_cli::synth(args),
        Command::Estimate(args) => return orchesis::estimate_cli::estimate(args),
        other => other,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let result = runtime.block_on(run(command));
    // A job that ignores its stop flag may still hold a blocking thread after shutdown
    // released its lease; do not wait for it (dropping the runtime would).
    runtime.shutdown_timeout(std::time::Duration::from_millis(500));
    result
}

async fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Serve(args) => {
            args.validate()
                .map_err(|e| anyhow::anyhow!("invalid configuration:\n{e}"))?;
            let state = orchesis::build_state(&args).await?;
            if let Some(first) = state.store.bootstrap_admin_token().await? {
                eprintln!(
                    "This is a new, empty archive. An admin token was created and is shown only this once:\n\n    {}\n\n\
                     Use it as `Authorization: Bearer <token>`; create others with `orchesis admin token create`.",
                    first.secret.expose()
                );
            }
            let listener = tokio::net::TcpListener::bind(args.listen)
                .await
                .with_context(|| format!("listening on {}", args.listen))?;
            let addr = listener.local_addr()?;
            println!("orchesis listening on http://{addr}");
            tracing::info!(%addr, database = %store::redact_url(&args.store.database_url()), "serving");
            orchesis::serve(
                state,
                listener,
                args.worker.pool_config(),
                shutdown_signal(),
            )
            .await
        }
        Command::Work(args) => {
            let store = orchesis::open_store(&args.store).await?;
            let mut config = args.worker.pool_config();
            config.blobs = Some(
                orchesis::open_blobs(&args.store, orchesis::config::DEFAULT_MIN_FREE_BYTES).await?,
            );
            println!("orchesis worker pool running {} workers", config.workers);
            let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
            let pool = tokio::spawn(orchesis::worker::run_pool(
                store.clone(),
                config,
                store.job_wake(),
                stop_rx,
            ));
            shutdown_signal().await;
            let _ = stop_tx.send(true);
            let _ = pool.await;
            store.close().await;
            Ok(())
        }
        Command::Migrate(args) => {
            orchesis::open_store(&args).await?;
            println!(
                "migrations applied to {}",
                store::redact_url(&args.database_url())
            );
            Ok(())
        }
        Command::CheckConfig(args) => {
            args.validate()
                .map_err(|e| anyhow::anyhow!("invalid configuration:\n{e}"))?;
            let url = store::redact_url(&args.store.database_url());
            println!("listen: {}", args.listen);
            println!("database: {url}");
            match &args.store.blob_url {
                Some(url) => println!(
                    "blobs: {url} (staging in {})",
                    args.store.blob_dir().display()
                ),
                None => println!("blobs: {}", args.store.blob_dir().display()),
            }
            println!("anonymous read: {}", args.anonymous_read);
            println!(
                "max upload: {} bytes; chunk body limit {} bytes",
                args.max_upload_bytes, args.chunk_body_limit
            );
            println!("configuration ok");
            Ok(())
        }
        Command::Admin {
            store: store_args,
            command: AdminCommand::CopyStore(copy),
        } => orchesis::copy_store::run(&store_args, &copy).await,
        Command::Admin {
            store: store_args,
            command: AdminCommand::VerifyBlobs,
        } => orchesis::copy_store::verify(&store_args).await,
        Command::Admin {
            store: store_args,
            command: AdminCommand::Token { command },
        } => {
            let store = orchesis::open_store(&store_args).await?;
            match command {
                TokenCommand::Create { scope, name } => {
                    let new = store.create_token("cli", &name, &scope).await?;
                    println!("{}", new.secret.expose());
                }
                TokenCommand::List => {
                    for t in store.list_tokens().await? {
                        let scopes: Vec<String> =
                            t.scopes.iter().map(ToString::to_string).collect();
                        let state = if t.revoked_at.is_some() {
                            "revoked"
                        } else {
                            "active"
                        };
                        println!("{}\t{}\t{}\t{}", t.id, state, scopes.join(","), t.name);
                    }
                }
                TokenCommand::Revoke { id } => {
                    store.revoke_token("cli", id).await?;
                    println!("revoked {id}");
                }
            }
            store.close().await;
            Ok(())
        }
        Command::Bench(_)
        | Command::Motion { .. }
        | Command::Laban { .. }
        | Command::Eval(_)
        | Command::Synth(_)
        | Command::Estimate(_) => {
            unreachable!("handled before the runtime starts")
        }
    }
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
    tracing::info!("shutting down: finishing requests in flight");
}

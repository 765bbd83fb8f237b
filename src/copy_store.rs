//! `orchesis admin copy-store`: copies an archive's metadata into another database (the
//! store does the rows), then checks that every blob the rows name is in the blob store and
//! hashes to its name. Prints what it did; fails (non-zero exit) on any missing or corrupt blob.

use anyhow::Context;
use sha2::{Digest, Sha256};
use tokio::io::AsyncReadExt;

use crate::config::{CopyStoreArgs, StoreArgs};

/// What the blob check found.
#[derive(Debug, Default)]
pub struct BlobCheck {
    pub ok: u64,
    pub bytes: u64,
    /// Named by the metadata, absent from the blob store.
    pub missing: Vec<String>,
    /// Present but with another hash or length than their name and row say, with why.
    pub corrupt: Vec<(String, String)>,
}

/// Reads every blob in `refs` (hex SHA-256 → recorded size) and compares hash and length.
pub async fn check_blobs(
    blobs: &blob::BlobStore,
    refs: &std::collections::BTreeMap<String, i64>,
) -> anyhow::Result<BlobCheck> {
    let mut check = BlobCheck::default();
    let mut buf = vec![0u8; 1 << 20];
    for (name, size) in refs {
        let Ok(digest) = blob::Sha256Digest::from_hex(name) else {
            check
                .corrupt
                .push((name.clone(), "the name is not a SHA-256".into()));
            continue;
        };
        let mut reader = match blobs.open(&digest).await {
            Ok((reader, _len)) => reader,
            Err(blob::BlobError::NotFound(_)) => {
                check.missing.push(name.clone());
                continue;
            }
            Err(e) => return Err(e).with_context(|| format!("opening blob {name}")),
        };
        let mut hasher = Sha256::new();
        let mut len = 0u64;
        loop {
            let n = reader
                .read(&mut buf)
                .await
                .with_context(|| format!("reading blob {name}"))?;
            if n == 0 {
                break;
            }
            hasher.update(&buf[..n]);
            len += n as u64;
        }
        let actual = hex::encode(hasher.finalize());
        if actual != *name {
            check
                .corrupt
                .push((name.clone(), format!("its content hashes to {actual}")));
        } else if i64::try_from(len).ok() != Some(*size) {
            check.corrupt.push((
                name.clone(),
                format!("it is {len} bytes but the database says {size}"),
            ));
        } else {
            check.ok += 1;
            check.bytes += len;
        }
    }
    Ok(check)
}

/// The blob store of `store_args`, which must exist: the S3 bucket of `--blob-url`, or the
/// local directory (opening a local store creates its directories, and a mistyped --data-dir
/// would then show every blob as missing). Returns the store and a name for messages.
async fn existing_blobs(store_args: &StoreArgs) -> anyhow::Result<(blob::BlobStore, String)> {
    if let Some(location) = store_args.blob_location().map_err(anyhow::Error::msg)? {
        let name = location.to_string();
        return Ok((crate::open_blobs(store_args, 0).await?, name));
    }
    let blob_root = store_args.blob_dir();
    if !blob_root.join("sha256").is_dir() {
        anyhow::bail!(
            "no blob store at {}: pass the archive's --data-dir",
            blob_root.display()
        );
    }
    let blobs = crate::open_blobs(store_args, 0).await?;
    Ok((blobs, blob_root.display().to_string()))
}

/// Checks every blob `store` names against `blobs` (named `where_` in messages); prints the
/// problems and the counts; fails if any blob is missing or corrupt.
async fn verify_and_report(
    store: &store::Store,
    blobs: &blob::BlobStore,
    where_: &str,
) -> anyhow::Result<()> {
    let refs = store
        .blob_refs()
        .await
        .context("listing the blobs the metadata names")?;
    println!("verifying {} blobs in {where_}", refs.len());
    let check = check_blobs(blobs, &refs).await?;
    for name in &check.missing {
        println!("  missing  {name}");
    }
    for (name, why) in &check.corrupt {
        println!("  corrupt  {name}: {why}");
    }
    println!(
        "blobs: {} ok ({} bytes), {} missing, {} corrupt",
        check.ok,
        check.bytes,
        check.missing.len(),
        check.corrupt.len()
    );
    let bad = check.missing.len() + check.corrupt.len();
    if bad > 0 {
        anyhow::bail!(
            "{bad} blobs failed verification; the blob store does not match the metadata"
        );
    }
    Ok(())
}

/// `orchesis admin verify-blobs`: the blob check alone, on the store of `store_args` (read
/// only: no migrations are run).
pub async fn verify(store_args: &StoreArgs) -> anyhow::Result<()> {
    let (blobs, blob_where) = existing_blobs(store_args).await?;
    let url = store_args.database_url();
    let store = store::Store::connect(&url)
        .await
        .with_context(|| format!("opening {}", store::redact_url(&url)))?;
    let result = verify_and_report(&store, &blobs, &blob_where).await;
    store.close().await;
    result
}

/// Runs the command: migrate the target, copy, check blobs, report.
pub async fn run(store_args: &StoreArgs, args: &CopyStoreArgs) -> anyhow::Result<()> {
    let (blobs, blob_where) = existing_blobs(store_args).await?;
    let source = store::Store::connect(&args.from)
        .await
        .with_context(|| format!("opening the source {}", store::redact_url(&args.from)))?;
    let target = store::Store::connect(&args.to)
        .await
        .with_context(|| format!("opening the target {}", store::redact_url(&args.to)))?;
    target
        .migrate()
        .await
        .context("running migrations on the target")?;
    println!(
        "copying {} -> {}",
        store::redact_url(&args.from),
        store::redact_url(&args.to)
    );
    let report = source
        .copy_into(&target, args.batch_size)
        .await
        .context("copying rows")?;
    for (table, rows) in &report.tables {
        println!("  {table:<20} {rows:>10} rows");
    }
    println!(
        "copied {} rows in {} tables",
        report.rows(),
        report.tables.len()
    );

    source.close().await;
    let result = verify_and_report(&target, &blobs, &blob_where)
        .await
        .context("the metadata was copied, but not every blob it names is sound");
    target.close().await;
    result
}

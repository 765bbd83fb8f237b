//! `Sink`: a file being appended to on the blocking pool while the async caller keeps receiving.
//!
//! Bytes are gathered into a buffer of at least [`DISPATCH_BYTES`]; each full buffer goes to one
//! `spawn_blocking` task that writes it while a scoped thread hashes it, so hashing never runs
//! on an async worker thread, and the next buffer fills while the previous one is written (one
//! write in flight at most; memory per sink is about twice the larger of a received frame and
//! 1 MiB). Uploads differ: their hash runs on a [`HashLane`] behind the writes; one blocking
//! task writes for the whole append, taking full buffers from a queue of
//! [`QUEUE_BUFFERS`], so the receiver never waits for a write unless the disk falls that far
//! behind; and where the filesystem allows, whole blocks bypass the page cache (`direct.rs`)
//! in buffers of [`DIRECT_DISPATCH_BYTES`]. An error from a write surfaces on a later call
//! (`write`, `finish`, `into_job`). It owns no path policy: callers decide where the file lives
//! and what happens after it is synced.

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use sha2::{Digest as _, Sha256};
use tokio::task::JoinHandle;

use crate::direct::{Appended, BLOCK as DIRECT_BLOCK, DirectAppender, phase_pad};
use crate::error::{BlobError, Result, io_err};

/// Buffered bytes that trigger a write. Large enough that a stream of small HTTP frames costs
/// one blocking task per MiB rather than per frame.
pub(crate) const DISPATCH_BYTES: usize = 1 << 20;

/// The buffer size for sinks that write whole blocks with `O_DIRECT`: a direct write waits for
/// the device, which on the disks measured reaches full speed from about 2 MiB per request
/// (1.1–1.3 GB/s at 1 MiB, 1.4–1.5 GB/s at 2 MiB, no better at 8 MiB, `dd oflag=direct`).
pub(crate) const DIRECT_DISPATCH_BYTES: usize = 2 << 20;

/// Bytes that may wait for an upload's hash thread.
const LANE_BYTES: usize = 64 << 20;

/// Full buffers that may wait for an upload's writer task. With one more being written, a
/// whole 8 MiB tus chunk of 2 MiB buffers is received without waiting for the disk, and the
/// writer always has the next buffer at hand: measured (`bench ingest`), the receiver of a
/// one-write-in-flight pipeline spent 4.4 of its 5.3 ms per chunk waiting, and each hand-over
/// to a fresh blocking task left the disk idle for a while. An upload's append holds at most
/// this many buffers plus the one being filled and the one being written (about 3 MiB each),
/// besides its hash lane's [`LANE_BYTES`].
const QUEUE_BUFFERS: usize = 4;

/// Room beyond the dispatch size in a receive buffer, so the frame that fills it (hyper hands
/// over up to about 400 KB at a time) does not make it reallocate and copy.
const FRAME_ROOM: usize = 1 << 20;

/// Buffers at least this large are hashed on a second thread while they are written; for
/// smaller ones (the tail of a body, small blobs) a thread costs more than it saves.
const PARALLEL_HASH_BYTES: usize = 256 << 10;

/// Free space is re-checked after this many bytes have been written since the last check.
const SPACE_CHECK_EVERY: u64 = 32 << 20;

/// Bytes available to unprivileged users on the filesystem holding `path`.
pub(crate) fn available_space(path: &Path) -> Result<u64> {
    let st = rustix::fs::statvfs(path).map_err(|e| io_err("statvfs", path, e.into()))?;
    Ok(st.f_bavail.saturating_mul(st.f_frsize))
}

/// The length of `file` (open at `path`, named in the error).
pub(crate) fn file_len(file: &File, path: &Path) -> Result<u64> {
    Ok(file.metadata().map_err(|e| io_err("stat", path, e))?.len())
}

/// Fails with `InsufficientStorage` unless `min_free + incoming` bytes are available.
pub(crate) fn ensure_space(path: &Path, min_free: u64, incoming: u64) -> Result<()> {
    let required = min_free.saturating_add(incoming);
    if required == 0 {
        return Ok(());
    }
    let available = available_space(path)?;
    if available < required {
        return Err(BlobError::InsufficientStorage {
            available: Some(available),
            required,
        });
    }
    Ok(())
}

/// Periodic headroom check, run on the blocking thread before each buffer is written.
#[derive(Debug)]
pub(crate) struct SpaceWatch {
    pub(crate) root: PathBuf,
    pub(crate) min_free: u64,
    unchecked: u64,
}

impl SpaceWatch {
    /// A watch whose first check happens after `SPACE_CHECK_EVERY` bytes (callers check once
    /// up front, before accepting the write).
    pub(crate) fn new(root: PathBuf, min_free: u64) -> Self {
        Self {
            root,
            min_free,
            unchecked: 0,
        }
    }

    fn before_write(&mut self, n: u64) -> Result<()> {
        self.unchecked = self.unchecked.saturating_add(n);
        if self.unchecked >= SPACE_CHECK_EVERY {
            ensure_space(&self.root, self.min_free, n)?;
            self.unchecked = 0;
        }
        Ok(())
    }
}

/// A running SHA-256 on its own thread, fed the bytes in the order they were written. Used by
/// uploads: a tus chunk is acknowledged once its bytes are fsynced, and the hash (needed only
/// when the upload completes) catches up behind, so the acknowledgement waits for
/// max(write, hash) + fsync rather than hash + fsync. Buffers are moved to the thread, not
/// copied, and come back through a second channel for reuse. Written by hand on a std thread
/// and bounded channels because no crate offers a "hash behind the writer" primitive; the
/// bound ([`LANE_BYTES`], counted in buffers of the larger dispatch size) keeps memory fixed
/// when hashing is slower than the disk.
#[derive(Debug)]
pub(crate) struct HashLane {
    /// A buffer and the number of padding bytes in front of its data.
    tx: std::sync::mpsc::SyncSender<(Vec<u8>, usize)>,
    spare: std::sync::mpsc::Receiver<Vec<u8>>,
    handle: std::thread::JoinHandle<Option<Sha256>>,
}

impl HashLane {
    /// Continues hashing from `start`, which may itself still be catching up (the previous
    /// append's lane): the new thread waits for it, so the next chunk is accepted at once.
    /// `None` if no thread can be started.
    pub(crate) fn spawn(start: crate::local::HashState) -> Option<Self> {
        let depth = LANE_BYTES / DIRECT_DISPATCH_BYTES;
        let (tx, rx) = std::sync::mpsc::sync_channel::<(Vec<u8>, usize)>(depth);
        let (spare_tx, spare) = std::sync::mpsc::sync_channel::<Vec<u8>>(2);
        let handle = std::thread::Builder::new()
            .name("upload-hash".into())
            .spawn(move || {
                lower_priority();
                let mut hasher = start.resolve();
                for (mut buf, pad) in rx {
                    if let Some(h) = hasher.as_mut() {
                        h.update(&buf[pad..]);
                    }
                    buf.clear();
                    // Two spares are plenty; the rest are freed.
                    let _ = spare_tx.try_send(buf);
                }
                hasher
            })
            .ok()?;
        Some(Self { tx, spare, handle })
    }

    /// Hands `buf` (whose data starts after `pad` bytes) to the hash thread; returns an empty
    /// buffer to fill next (a returned one, or a new one of `capacity`). `Err` gives `buf`
    /// back if the thread is gone.
    fn send(&self, buf: Vec<u8>, pad: usize, capacity: usize) -> Result<Vec<u8>, Vec<u8>> {
        self.tx.send((buf, pad)).map_err(|e| e.0.0)?;
        Ok(self
            .spare
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(capacity)))
    }

    /// Closes the lane; the returned handle yields the hash of everything sent.
    pub(crate) fn close(self) -> PendingHash {
        drop(self.tx);
        PendingHash(self.handle)
    }
}

/// How much less CPU priority (in nice steps) a hash lane's thread takes than the thread that
/// starts it. The lane is behind the writes, off the acknowledgement's critical path, while
/// the request path is a chain of short wake-ups (HTTP, token lookup, writer, fsync) that each
/// waited for a core on a two-core machine with the hash running at equal priority. Measured
/// with `bench ingest` (alternating runs, 4 rounds of 4 uploads): 1.25-1.46 s per GiB at +0,
/// 1.03-1.31 s at +10, 1.10-1.27 s at +19. +10 keeps about a tenth of a contended core for
/// the hash, so a busy machine (pose jobs on every core) still completes a GiB's hash in
/// seconds rather than the minute +19 could take.
const HASH_NICE_STEPS: i32 = 10;

/// Lowers the calling thread's CPU priority by [`HASH_NICE_STEPS`] (on Linux a nice value
/// set with `setpriority(PRIO_PROCESS, 0)` is the calling thread's own). Best effort: where it
/// fails the hash simply runs at the same priority as before.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    if let Ok(current) = rustix::process::getpriority_process(None) {
        let _ = rustix::process::setpriority_process(None, (current + HASH_NICE_STEPS).min(19));
    }
}

/// A hash still being computed by a closed [`HashLane`].
#[derive(Debug)]
pub(crate) struct PendingHash(std::thread::JoinHandle<Option<Sha256>>);

impl PendingHash {
    /// Waits for the hash; `None` if it was lost (its thread panicked).
    pub(crate) fn wait(self) -> Option<Sha256> {
        self.0.join().ok().flatten()
    }
}

/// The state a blocking write task owns: the file, the running hash and the reusable buffer.
#[derive(Debug)]
pub(crate) struct Job {
    pub(crate) file: File,
    /// `None` once a write failed part-way: the file and any hash would no longer agree.
    pub(crate) hasher: Option<Sha256>,
    /// For uploads: the hash runs on its own thread behind the writes (then `hasher` is
    /// `None`). Dropped when a write fails, for the same reason.
    pub(crate) lane: Option<HashLane>,
    /// File length implied by the successful writes (start offset plus bytes written).
    pub(crate) written: u64,
    pub(crate) path: PathBuf,
    /// For uploads: whole blocks go out through `O_DIRECT` (see `direct.rs`); then up to a
    /// block of accepted bytes may wait in it, written by `sync`.
    direct: Option<DirectAppender>,
    buf: Vec<u8>,
    /// Padding in front of `buf`'s data (which starts in phase with the file for direct writes).
    pad: usize,
    error: Option<BlobError>,
    space: SpaceWatch,
    /// For uploads whose sink was asked to [`Sink::sync_on_close`]: the writer task's
    /// [`Job::sync`] and the file length after it, done as its queue closed.
    pub(crate) closed: Option<Result<u64>>,
}

impl Job {
    fn run(&mut self) {
        if self.error.is_some() || self.buf.len() <= self.pad {
            return;
        }
        let n = (self.buf.len() - self.pad) as u64;
        if let Err(e) = self.space.before_write(n) {
            self.error = Some(e);
            return;
        }
        let result = if self.lane.is_some() {
            self.write_to_lane()
        } else {
            self.write_and_hash().map(|()| self.written += n)
        };
        if let Err(e) = result {
            self.forget_state();
            self.error = Some(io_err("write", &self.path, e));
        }
    }

    /// After a write failed part-way, the file and any hash or held-back bytes no longer agree:
    /// drop them (the file's length stays the resume point; finalize re-hashes from disk).
    fn forget_state(&mut self) {
        self.hasher = None;
        self.lane = None;
        self.direct = None;
    }

    /// Upload path: writes the buffer (direct where it can) and moves it to the hash lane.
    /// Advances `written` by what reached the file.
    fn write_to_lane(&mut self) -> io::Result<()> {
        let capacity = self.buf.capacity().max(DISPATCH_BYTES);
        let buf = std::mem::take(&mut self.buf);
        let pad = std::mem::take(&mut self.pad);
        let data = &buf[pad..];
        let mut from = 0;
        if let Some(direct) = &mut self.direct {
            match direct.append(&self.file, self.written, data) {
                Ok(Appended::Done(end)) => {
                    self.written = end;
                    from = data.len();
                }
                Ok(Appended::Refused { from: f, end }) => {
                    tracing::debug!(path = %self.path.display(), "O_DIRECT refused; writing buffered");
                    self.direct = None;
                    self.written = end;
                    from = f;
                }
                Err(e) => {
                    self.buf = buf;
                    return Err(e);
                }
            }
        }
        if from < data.len() {
            if let Err(e) = self.file.write_all_at(&data[from..], self.written) {
                self.buf = buf;
                return Err(e);
            }
            self.written += (data.len() - from) as u64;
        }
        let lane = self.lane.as_ref().expect("write_to_lane needs a lane");
        match lane.send(buf, pad, capacity) {
            Ok(next) => self.buf = next,
            Err(buf) => {
                // The hash thread is gone (it panicked): the upload will be re-hashed from disk,
                // and the rest of this append is written buffered, in order.
                self.lane = None;
                self.buf = buf;
                self.buf.clear();
                if let Some(mut direct) = self.direct.take() {
                    self.written = direct.flush(&self.file, self.written)?;
                }
            }
        }
        Ok(())
    }

    /// Writes the buffer while a scoped thread hashes it, so a chunk costs the slower of the
    /// two rather than their sum. Falls back to hashing in line if no thread can be spawned.
    fn write_and_hash(&mut self) -> io::Result<()> {
        let (buf, file, at) = (&self.buf, &self.file, self.written);
        let Some(hasher) = self.hasher.as_mut() else {
            return file.write_all_at(buf, at);
        };
        if buf.len() < PARALLEL_HASH_BYTES {
            file.write_all_at(buf, at)?;
            hasher.update(buf);
            return Ok(());
        }
        let (written, hashed) = std::thread::scope(|s| {
            let worker = std::thread::Builder::new()
                .name("blob-hash".into())
                .spawn_scoped(s, || hasher.update(buf));
            let written = file.write_all_at(buf, at);
            let hashed = match worker {
                Ok(handle) => handle
                    .join()
                    .map(|()| true)
                    .map_err(|_| io::Error::other("hash thread panicked")),
                Err(_) => Ok(false),
            };
            (written, hashed)
        });
        written?;
        if !hashed? {
            hasher.update(buf);
        }
        Ok(())
    }

    /// Writes the bytes still held back (a direct append's last partial block), then `fsync`s
    /// the file's data and metadata.
    pub(crate) fn sync(&mut self) -> Result<()> {
        if let Some(direct) = &mut self.direct {
            match direct.flush(&self.file, self.written) {
                Ok(end) => self.written = end,
                Err(e) => {
                    self.forget_state();
                    return Err(io_err("write", &self.path, e));
                }
            }
        }
        self.file
            .sync_all()
            .map_err(|e| io_err("fsync", &self.path, e))
    }

    /// [`Job::sync`], then the file's length: the durable offset a commit reports.
    pub(crate) fn sync_and_len(&mut self) -> Result<u64> {
        self.sync()?;
        file_len(&self.file, &self.path)
    }

    /// Forgets bytes accepted but not yet in the file (before a rollback truncates it).
    pub(crate) fn discard_unwritten(&mut self) {
        if let Some(direct) = &mut self.direct {
            direct.discard();
        }
    }
}

#[derive(Debug)]
enum State {
    Idle(Box<Job>),
    Busy(JoinHandle<Box<Job>>),
    /// Uploads: a writer task owns the job for the rest of the append.
    Queued(Writer),
    /// Only seen if a blocking task panicked; the file handle is lost with it.
    Lost,
}

/// One blocking task that writes every buffer of an append, in order, as it arrives through a
/// bounded queue; emptied buffers come back through `spare` for reuse. The task stops at the
/// first error (raising `failed`, so the receiver learns of it without waiting) and returns
/// the job when the queue closes.
#[derive(Debug)]
struct Writer {
    /// A buffer and the padding in front of its data.
    tx: tokio::sync::mpsc::Sender<(Vec<u8>, usize)>,
    spare: std::sync::mpsc::Receiver<Vec<u8>>,
    failed: Arc<AtomicBool>,
    task: JoinHandle<Box<Job>>,
}

impl Writer {
    /// Starts the task; once its queue closes without an error and `sync_on_close` is set, it
    /// also syncs the file, so a commit needs no second blocking task.
    fn start(mut job: Box<Job>, sync_on_close: Arc<AtomicBool>) -> Self {
        let (tx, mut rx) = tokio::sync::mpsc::channel::<(Vec<u8>, usize)>(QUEUE_BUFFERS);
        let (spare_tx, spare) = std::sync::mpsc::sync_channel(QUEUE_BUFFERS);
        let failed = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&failed);
        let task = tokio::task::spawn_blocking(move || {
            while let Some((buf, pad)) = rx.blocking_recv() {
                job.buf = buf;
                job.pad = pad;
                job.run();
                if job.error.is_some() {
                    flag.store(true, Ordering::Release);
                    break;
                }
                let _ = spare_tx.try_send(std::mem::take(&mut job.buf));
            }
            if job.error.is_none() && sync_on_close.load(Ordering::Acquire) {
                job.closed = Some(job.sync_and_len());
            }
            job
        });
        Self {
            tx,
            spare,
            failed,
            task,
        }
    }
}

/// A pipelined, hashing appender. See the module docs.
#[derive(Debug)]
pub(crate) struct Sink {
    state: State,
    pending: Vec<u8>,
    /// Padding in front of `pending`'s data: with `in_phase`, the data starts at an address
    /// in phase with its file offset ([`phase_pad`]), so the writer writes it without a copy.
    pending_pad: usize,
    /// Lay buffers out in phase with the file and cut them at block boundaries (direct writes).
    in_phase: bool,
    /// Buffered bytes that trigger a write ([`DISPATCH_BYTES`], or
    /// [`DIRECT_DISPATCH_BYTES`] for direct writes).
    dispatch_bytes: usize,
    accepted: u64,
    poisoned: bool,
    /// Write through a [`Writer`] task (uploads), started at the first dispatch.
    queued: bool,
    /// Shared with the writer task: sync when the queue closes ([`Sink::sync_on_close`]).
    sync_on_close: Arc<AtomicBool>,
}

impl Sink {
    /// Wraps an open file positioned at its end; `start` is its current length.
    pub(crate) fn new(
        file: File,
        hasher: Option<Sha256>,
        start: u64,
        path: PathBuf,
        space: SpaceWatch,
    ) -> Self {
        let job = Job {
            file,
            hasher,
            lane: None,
            written: start,
            path,
            direct: None,
            buf: Vec::new(),
            pad: 0,
            error: None,
            space,
            closed: None,
        };
        Self {
            state: State::Idle(Box::new(job)),
            pending: Vec::new(),
            pending_pad: 0,
            in_phase: false,
            dispatch_bytes: DISPATCH_BYTES,
            accepted: start,
            poisoned: false,
            queued: false,
            sync_on_close: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Like [`Sink::new`], but hashing on a [`HashLane`] behind the writes,
    /// and with whole blocks written through `direct` when given.
    pub(crate) fn with_lane(
        file: File,
        lane: Option<HashLane>,
        direct: Option<DirectAppender>,
        start: u64,
        path: PathBuf,
        space: SpaceWatch,
    ) -> Self {
        let mut sink = Self::new(file, None, start, path, space);
        if let State::Idle(job) = &mut sink.state {
            // Direct writes need the lane: without it the hash is computed from `buf` after a
            // buffered write, in `write_and_hash`.
            job.direct = direct.filter(|_| lane.is_some());
            sink.queued = lane.is_some();
            job.lane = lane;
            if job.direct.is_some() {
                sink.dispatch_bytes = DIRECT_DISPATCH_BYTES;
                sink.in_phase = true;
            }
        }
        if sink.in_phase {
            sink.pending = sink.fresh_buffer(None, start);
        }
        sink
    }

    /// An empty receive buffer (`spare`, or a new one) laid out for data starting at file
    /// offset `at`; sets `pending_pad` to match.
    fn fresh_buffer(&mut self, spare: Option<Vec<u8>>, at: u64) -> Vec<u8> {
        let mut buf = spare.unwrap_or_default();
        buf.clear();
        let room = self.dispatch_bytes + FRAME_ROOM + DIRECT_BLOCK;
        if buf.capacity() < room {
            buf = Vec::with_capacity(room);
        }
        self.pending_pad = if self.in_phase {
            phase_pad(buf.as_ptr() as usize, at)
        } else {
            0
        };
        buf.resize(self.pending_pad, 0);
        buf
    }

    /// Asks a writer task to [`Job::sync`] as soon as everything queued is written (the result
    /// lands in [`Job::closed`]); without a writer task, or after a write error, nothing is
    /// synced and the caller syncs as before.
    pub(crate) fn sync_on_close(&self) {
        self.sync_on_close.store(true, Ordering::Release);
    }

    /// Start offset plus every byte accepted by `write` (some may still be buffered).
    pub(crate) fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Waits for the write in flight, if any (for a writer task: closes its queue and waits for
    /// everything queued), and returns the idle job.
    async fn settle(&mut self) -> Result<&mut Box<Job>> {
        if matches!(self.state, State::Queued(_)) {
            let State::Queued(writer) = std::mem::replace(&mut self.state, State::Lost) else {
                unreachable!("matched above");
            };
            let Writer { tx, task, .. } = writer;
            drop(tx);
            self.state = State::Busy(task);
        }
        if let State::Busy(handle) = &mut self.state {
            match handle.await {
                Ok(job) => self.state = State::Idle(job),
                Err(e) => {
                    self.poisoned = true;
                    self.state = State::Lost;
                    return Err(BlobError::Io {
                        op: "write (task)",
                        path: PathBuf::new(),
                        source: e.into(),
                    });
                }
            }
        }
        match &mut self.state {
            State::Idle(job) => Ok(job),
            _ => Err(BlobError::Poisoned),
        }
    }

    /// Hands the pending buffer to a blocking task; returns the previous task's error, if any.
    /// Unless `all`, a sink writing in phase keeps the bytes after the last block boundary for
    /// the next buffer.
    async fn dispatch(&mut self, all: bool) -> Result<()> {
        if self.queued {
            return self.enqueue(all).await;
        }
        let job = self.settle().await?;
        if let Some(e) = job.error.take() {
            self.poisoned = true;
            return Err(e);
        }
        let State::Idle(mut job) = std::mem::replace(&mut self.state, State::Lost) else {
            return Err(BlobError::Poisoned);
        };
        std::mem::swap(&mut job.buf, &mut self.pending);
        job.pad = std::mem::take(&mut self.pending_pad);
        self.pending.clear();
        self.state = State::Busy(tokio::task::spawn_blocking(move || {
            job.run();
            job
        }));
        Ok(())
    }

    /// Queues the pending buffer for the writer task (starting it if need be). An error the
    /// task has met is returned instead, and the sink is poisoned.
    async fn enqueue(&mut self, all: bool) -> Result<()> {
        if matches!(self.state, State::Idle(_)) {
            let State::Idle(job) = std::mem::replace(&mut self.state, State::Lost) else {
                unreachable!("matched above");
            };
            self.state = State::Queued(Writer::start(job, Arc::clone(&self.sync_on_close)));
        }
        let State::Queued(writer) = &mut self.state else {
            return Err(BlobError::Poisoned);
        };
        if !writer.failed.load(Ordering::Acquire) {
            let spare = writer.spare.try_recv().ok();
            // The bytes after the last block boundary start the next buffer, so that it begins
            // block-aligned in the file as well as in memory.
            let data = self.pending.len() - self.pending_pad;
            let tail = if self.in_phase && !all {
                let kept = (self.accepted % DIRECT_BLOCK as u64) as usize;
                if kept < data { kept } else { 0 }
            } else {
                0
            };
            let pad = self.pending_pad;
            let mut next = self.fresh_buffer(spare, self.accepted - tail as u64);
            let cut = self.pending.len() - tail;
            next.extend_from_slice(&self.pending[cut..]);
            self.pending.truncate(cut);
            let buf = std::mem::replace(&mut self.pending, next);
            let State::Queued(writer) = &mut self.state else {
                return Err(BlobError::Poisoned);
            };
            if writer.tx.send((buf, pad)).await.is_ok() {
                return Ok(());
            }
        }
        // The task stopped: at an error, or it panicked (then `settle` says so).
        self.poisoned = true;
        let job = self.settle().await?;
        Err(job.error.take().unwrap_or(BlobError::Poisoned))
    }

    /// Accepts `data`; it is written once a full buffer has gathered (or at `finish`).
    pub(crate) async fn write(&mut self, data: &[u8]) -> Result<()> {
        if self.poisoned {
            return Err(BlobError::Poisoned);
        }
        self.pending.extend_from_slice(data);
        self.accepted += data.len() as u64;
        if self.pending.len() - self.pending_pad >= self.dispatch_bytes {
            self.dispatch(false).await?;
        }
        Ok(())
    }

    /// Writes what is buffered, waits for it and returns the job, or the first write error.
    pub(crate) async fn finish(mut self) -> Result<Box<Job>> {
        if self.poisoned {
            return Err(BlobError::Poisoned);
        }
        if self.pending.len() > self.pending_pad {
            self.dispatch(true).await?;
        }
        let job = self.settle().await?;
        if let Some(e) = job.error.take() {
            return Err(e);
        }
        self.take_job()
    }

    /// Like `finish`, but returns the job even after a write error, together with that error;
    /// for callers that keep whatever reached the file (`commit_partial`, `rollback`).
    pub(crate) async fn into_job(mut self) -> Result<(Box<Job>, Option<BlobError>)> {
        if self.pending.len() > self.pending_pad && !self.poisoned {
            // A dispatch error is the previous write's; it is kept in the job's slot below.
            if let Err(e) = self.dispatch(true).await {
                let job = self.take_job()?;
                return Ok((job, Some(e)));
            }
        }
        let poisoned = self.poisoned;
        let job = self.settle().await?;
        // An error already returned by `write` is gone from the job; say so again here.
        let err = job
            .error
            .take()
            .or_else(|| poisoned.then_some(BlobError::Poisoned));
        Ok((self.take_job()?, err))
    }

    /// Lets a test move the headroom after the up-front check passed.
    #[cfg(test)]
    pub(crate) fn set_min_free(&mut self, min_free: u64) {
        if let State::Idle(job) = &mut self.state {
            job.space.min_free = min_free;
        }
    }

    fn take_job(&mut self) -> Result<Box<Job>> {
        match std::mem::replace(&mut self.state, State::Lost) {
            State::Idle(job) => Ok(job),
            _ => Err(BlobError::Poisoned),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    fn hash_threads_run_at_lower_priority_than_their_starter() {
        let (before, after) = std::thread::spawn(|| {
            let before = rustix::process::getpriority_process(None).unwrap();
            lower_priority();
            (before, rustix::process::getpriority_process(None).unwrap())
        })
        .join()
        .unwrap();
        assert_eq!(after, (before + HASH_NICE_STEPS).min(19));
        // Only that thread changed: this one keeps its priority.
        assert_eq!(rustix::process::getpriority_process(None).unwrap(), before);
    }
}

//! `DirectAppender`: the block-aligned middle of an upload's appends written with `O_DIRECT`.
//!
//! A buffered `write` copies every byte into the page cache, and on the machines we measure
//! that copy (plus the dirty-page writeback behind it) costs more CPU than SHA-256 does: it
//! was the largest cost of a tus upload (`orchesis bench ingest`). An `O_DIRECT` write hands
//! the pages straight to the device, so receiving, hashing and writing stop competing for
//! the same cores. Direct I/O needs aligned offsets, lengths and memory, which tus chunks do
//! not have, so an append is split three ways:
//! - the *head*, up to the next block boundary of the file, goes through the ordinary
//!   (buffered) handle;
//! - whole blocks are written through the direct handle: from where they are when the
//!   caller's buffer is laid out in phase with the file (block-aligned addresses for
//!   block-aligned offsets; the upload sink does this, see [`phase_pad`]), else copied into an
//!   aligned staging buffer first;
//! - the *carry*, the last partial block, waits for the next call and is written buffered by
//!   [`DirectAppender::flush`] (before an fsync).
//!
//! Buffered and direct ranges never overlap, so the kernel keeps them coherent. If the
//! filesystem refuses `O_DIRECT` (tmpfs, some network filesystems) at open or at the first
//! write (`EINVAL`), the appender is not used and every byte goes through the page cache, as
//! before. Written by hand: no crate offers aligned appends at arbitrary start offsets, and
//! the workspace forbids the `unsafe` an aligned allocator would need (the staging buffer is
//! a `Vec` addressed from its first aligned byte instead).

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt as _;
use std::path::Path;

/// The alignment used for offsets, lengths and memory: the page size, which satisfies every
/// logical block size in practice.
pub const BLOCK: usize = 4096;

/// `EINVAL`: the filesystem or device does not accept this direct write.
const EINVAL: i32 = 22;

/// A second, `O_DIRECT` handle on a file, plus the bytes of its last partial block.
#[derive(Debug)]
pub(crate) struct DirectAppender {
    file: File,
    stage: Vec<u8>,
    /// Bytes after the file's current end that do not yet fill a block (`< BLOCK`); present
    /// only while the file's length is block-aligned.
    carry: Vec<u8>,
}

/// Where [`DirectAppender::append`] left things.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Appended {
    /// Every byte is in the file or in the carry; the file now ends at this offset.
    Done(u64),
    /// The filesystem refused a direct write before writing anything: the appender must not be
    /// used again; the bytes from `from` on (of the slice given) still have to be written.
    /// The file ends at `end`.
    Refused { from: usize, end: u64 },
}

impl DirectAppender {
    /// Opens `path` for direct writes; `None` where the filesystem or platform does not offer
    /// them (the caller then writes buffered).
    pub(crate) fn open(path: &Path) -> Option<Self> {
        Some(Self {
            file: open_direct(path, false)?,
            stage: Vec::new(),
            carry: Vec::with_capacity(BLOCK),
        })
    }

    /// Bytes held in the carry, not yet in the file.
    #[cfg(test)]
    pub(crate) fn pending(&self) -> usize {
        self.carry.len()
    }

    /// Appends `bytes` at `end` (the file's current length): head buffered through
    /// `buffered`, whole blocks direct, the rest carried.
    pub(crate) fn append(
        &mut self,
        buffered: &File,
        end: u64,
        bytes: &[u8],
    ) -> io::Result<Appended> {
        let mut end = end;
        let mut rest = bytes;
        let misalign = (end % BLOCK as u64) as usize;
        if misalign != 0 {
            debug_assert!(self.carry.is_empty(), "a carry implies an aligned end");
            let head = (BLOCK - misalign).min(rest.len());
            buffered.write_all_at(&rest[..head], end)?;
            end += head as u64;
            rest = &rest[head..];
            if !end.is_multiple_of(BLOCK as u64) {
                return Ok(Appended::Done(end));
            }
        }
        let carried = self.carry.len();
        let total = carried + rest.len();
        let whole = total / BLOCK * BLOCK;
        if whole == 0 {
            self.carry.extend_from_slice(rest);
            return Ok(Appended::Done(end));
        }
        // Bytes that already sit on an aligned address (the caller lays its buffers out in
        // phase with the file) are written from where they are; otherwise they are copied
        // into the aligned staging buffer, behind the carry.
        let in_place = carried == 0 && (rest.as_ptr() as usize).is_multiple_of(BLOCK);
        let from_rest = whole - carried;
        let blocks: &[u8] = if in_place {
            &rest[..whole]
        } else {
            if self.stage.len() < whole + BLOCK {
                self.stage.resize(whole + BLOCK, 0);
            }
            let start = self.stage.as_ptr().align_offset(BLOCK);
            let stage = &mut self.stage[start..start + whole];
            stage[..carried].copy_from_slice(&self.carry);
            stage[carried..].copy_from_slice(&rest[..from_rest]);
            &self.stage[start..start + whole]
        };
        match self.file.write_all_at(blocks, end) {
            Ok(()) => {}
            Err(e) if e.raw_os_error() == Some(EINVAL) && file_len(buffered)? == end => {
                // Nothing was written: hand the carry back as file bytes and stop.
                buffered.write_all_at(&self.carry, end)?;
                let end = end + carried as u64;
                self.carry.clear();
                return Ok(Appended::Refused {
                    from: bytes.len() - rest.len(),
                    end,
                });
            }
            Err(e) => return Err(e),
        }
        end += whole as u64;
        self.carry.clear();
        self.carry.extend_from_slice(&rest[from_rest..]);
        Ok(Appended::Done(end))
    }

    /// Writes the carry (buffered) at `end`, the file's current length; returns the new end.
    pub(crate) fn flush(&mut self, buffered: &File, end: u64) -> io::Result<u64> {
        if self.carry.is_empty() {
            return Ok(end);
        }
        buffered.write_all_at(&self.carry, end)?;
        let end = end + self.carry.len() as u64;
        self.carry.clear();
        Ok(end)
    }

    /// Forgets the carry (the append is being rolled back).
    pub(crate) fn discard(&mut self) {
        self.carry.clear();
    }
}

/// Bytes to put in front of a buffer at `addr` so that its data starts in phase with file
/// offset `offset`: at an address whose remainder modulo [`BLOCK`] is the offset's. Whole blocks
/// of such a buffer can be written with `O_DIRECT` without a copy.
pub(crate) fn phase_pad(addr: usize, offset: u64) -> usize {
    let want = (offset % BLOCK as u64) as usize;
    (want + BLOCK - addr % BLOCK) % BLOCK
}

/// Opens (with `create`, creates) `path` for writing with `O_DIRECT`; `None` where the
/// platform or filesystem does not offer it. Writes through it need offsets, lengths and
/// memory aligned to [`BLOCK`]. Public for `orchesis bench ingest`, which measures the disk
/// the way uploads write to it.
pub fn open_direct(path: &Path, create: bool) -> Option<File> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::OpenOptionsExt as _;
        let flags = rustix::fs::OFlags::DIRECT.bits() as i32;
        std::fs::OpenOptions::new()
            .write(true)
            .create(create)
            .truncate(create)
            .custom_flags(flags)
            .open(path)
            .ok()
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (path, create);
        None
    }
}

fn file_len(file: &File) -> io::Result<u64> {
    Ok(file.metadata()?.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::OpenOptions;

    fn bytes(n: usize, seed: u8) -> Vec<u8> {
        (0..n)
            .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
            .collect()
    }

    /// An empty file opened buffered, in a temp dir under `target/` when it exists: `/tmp` may
    /// be a tmpfs that refuses O_DIRECT, and then the tests would only exercise the fallback.
    fn scratch_file() -> (tempfile::TempDir, std::path::PathBuf, File) {
        let parent = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target");
        let dir = if parent.is_dir() {
            tempfile::tempdir_in(parent).unwrap()
        } else {
            tempfile::tempdir().unwrap()
        };
        let path = dir.path().join("f");
        let buffered = OpenOptions::new()
            .create(true)
            .truncate(true)
            .read(true)
            .write(true)
            .open(&path)
            .unwrap();
        (dir, path, buffered)
    }

    /// Appends in pieces of every awkward size, from unaligned start offsets, and checks the
    /// file byte for byte against what was sent.
    #[test]
    fn unaligned_appends_land_byte_for_byte() {
        let (_dir, path, buffered) = scratch_file();
        let first = bytes(1000, 1);
        buffered.write_all_at(&first, 0).unwrap();
        let mut expect = first.clone();
        let mut end = first.len() as u64;
        let Some(mut d) = DirectAppender::open(&path) else {
            eprintln!("no O_DIRECT here; nothing to test");
            return;
        };
        for (k, n) in [1usize, 3095, 4096, 5000, 1 << 20, 7, 8191, 12288, 3]
            .into_iter()
            .enumerate()
        {
            let b = bytes(n, k as u8);
            match d.append(&buffered, end, &b).unwrap() {
                Appended::Done(e) => end = e,
                Appended::Refused { .. } => {
                    eprintln!("O_DIRECT refused at the first write; nothing to test");
                    return;
                }
            }
            expect.extend_from_slice(&b);
            assert_eq!(end + d.pending() as u64, expect.len() as u64);
            if k == 4 {
                // A commit in the middle: the carry goes out, and the next append starts at an
                // unaligned offset again.
                end = d.flush(&buffered, end).unwrap();
                assert_eq!(d.pending(), 0);
            }
        }
        end = d.flush(&buffered, end).unwrap();
        buffered.sync_all().unwrap();
        assert_eq!(end, expect.len() as u64);
        assert_eq!(std::fs::read(&path).unwrap(), expect);
    }

    /// Buffers laid out in phase with the file (as the upload sink lays them out) are written
    /// from where they are: the staging buffer is never used.
    #[test]
    fn in_phase_buffers_are_written_without_a_copy() {
        let (_dir, path, buffered) = scratch_file();
        let Some(mut d) = DirectAppender::open(&path) else {
            return;
        };
        let mut expect = Vec::new();
        let mut end = 0u64;
        for (k, n) in [1000usize, 3096 + (1 << 20), 5000, 100]
            .into_iter()
            .enumerate()
        {
            let b = bytes(n, k as u8);
            let mut buf = Vec::with_capacity(n + BLOCK);
            let at = end + d.pending() as u64;
            // The carry must be empty for bytes to go out in place: only start after a flush.
            end = d.flush(&buffered, end).unwrap();
            assert_eq!(end, at);
            let pad = phase_pad(buf.as_ptr() as usize, end);
            buf.resize(pad, 0);
            buf.extend_from_slice(&b);
            match d.append(&buffered, end, &buf[pad..]).unwrap() {
                Appended::Done(e) => end = e,
                Appended::Refused { .. } => return,
            }
            expect.extend_from_slice(&b);
        }
        end = d.flush(&buffered, end).unwrap();
        assert_eq!(end, expect.len() as u64);
        assert!(d.stage.is_empty(), "a buffer in phase was copied");
        assert_eq!(std::fs::read(&path).unwrap(), expect);
    }

    #[test]
    fn phase_pad_puts_data_in_phase() {
        for addr in [0usize, 1, 4095, 4096, 12_345] {
            for offset in [0u64, 1, 1000, 4096, 10_000] {
                let pad = phase_pad(addr, offset);
                assert!(pad < BLOCK);
                assert_eq!((addr + pad) % BLOCK, (offset % BLOCK as u64) as usize);
            }
        }
    }

    #[test]
    fn discard_drops_the_carry() {
        let (_dir, path, buffered) = scratch_file();
        let Some(mut d) = DirectAppender::open(&path) else {
            return;
        };
        let Appended::Done(end) = d.append(&buffered, 0, &bytes(5000, 9)).unwrap() else {
            return;
        };
        assert_eq!((end, d.pending()), (4096, 904));
        d.discard();
        assert_eq!(d.flush(&buffered, end).unwrap(), 4096);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 4096);
    }
}

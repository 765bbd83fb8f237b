//! Image sequences: PNG/JPEG frames in a directory, a zip or a tar (plain or gzipped), listed
//! and checked from their headers up front, then read and decoded one at a time. Knows nothing
//! about video.

use std::cmp::Ordering;
use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use image::{ImageFormat, ImageReader};

use crate::error::{MediaError, Result};
use crate::fps::Fps;
use crate::source::{FrameSource, SourceInfo, SourceKind, VideoFrame, sequence_time_secs};

/// An image file larger than this is refused rather than read into memory: a 4K 16-bit PNG
/// without compression is under 50 MiB.
const MAX_IMAGE_BYTES: u64 = 1 << 30;

/// How much of an image is read to find its size; PNG's IHDR is at byte 16 and a JPEG's frame
/// header normally follows a few KiB of EXIF. Larger headers are read in full.
const HEADER_PREFIX_BYTES: u64 = 64 << 10;

/// Where an image sequence is stored, as told by the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StoreKind {
    Directory,
    Zip,
    Tar,
    TarGz,
}

impl StoreKind {
    fn source_kind(self) -> SourceKind {
        match self {
            Self::Directory => SourceKind::ImageDirectory,
            Self::Zip => SourceKind::ImageZip,
            Self::Tar | Self::TarGz => SourceKind::ImageTar,
        }
    }
}

/// Whether a lower-case file extension is one of the image formats read here.
pub(crate) fn is_image_extension(ext: &str) -> bool {
    matches!(ext, "png" | "jpg" | "jpeg")
}

/// Whether a `/`-separated name is a frame: an image extension, and no hidden component
/// (`.DS_Store`, the `__MACOSX/._frame_1.png` resource forks macOS puts in zips).
fn is_frame_name(name: &str) -> bool {
    // `.` components come from archives made with `tar -C dir .` and are not hidden.
    let mut parts = name
        .split('/')
        .filter(|p| !p.is_empty() && *p != ".")
        .peekable();
    let mut last = "";
    while let Some(part) = parts.next() {
        if part.starts_with('.') || part == "__MACOSX" {
            return false;
        }
        if parts.peek().is_none() {
            last = part;
        }
    }
    last.rsplit_once('.')
        .is_some_and(|(stem, ext)| !stem.is_empty() && is_image_extension(&ext.to_lowercase()))
}

/// Compares names in natural order: runs of digits compare as numbers, so `frame_2` sorts
/// before `frame_10`; other runs compare byte by byte. Names equal in that order (`01` and
/// `1`) fall back to plain byte order, so the order is total and deterministic.
pub(crate) fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(p), Some(q)) if p.is_ascii_digit() && q.is_ascii_digit() => {
                let (dx, rx) = split_digits(x);
                let (dy, ry) = split_digits(y);
                let (nx, ny) = (trim_zeros(dx), trim_zeros(dy));
                let by_value = nx.len().cmp(&ny.len()).then_with(|| nx.cmp(ny));
                if by_value != Ordering::Equal {
                    return by_value;
                }
                (x, y) = (rx, ry);
            }
            (Some(p), Some(q)) => {
                if p != q {
                    return p.cmp(q);
                }
                (x, y) = (&x[1..], &y[1..]);
            }
        }
    }
}

fn split_digits(s: &[u8]) -> (&[u8], &[u8]) {
    let n = s.iter().take_while(|c| c.is_ascii_digit()).count();
    s.split_at(n)
}

fn trim_zeros(digits: &[u8]) -> &[u8] {
    let n = digits.iter().take_while(|&&c| c == b'0').count();
    &digits[n..]
}

/// One image of the sequence, listed but not decoded.
#[derive(Debug, Clone)]
struct Member {
    /// Name within the directory or archive; the sort key.
    key: String,
    /// How errors name it: a path, or `entry in archive`.
    label: String,
    locator: Locator,
    width: u32,
    height: u32,
    format: ImageFormat,
}

#[derive(Debug, Clone)]
enum Locator {
    Path(PathBuf),
    ZipIndex(usize),
    /// Byte range of the member's data in a plain tar.
    TarRange {
        offset: u64,
        size: u64,
    },
}

/// The open container the members are read from.
enum Store {
    Directory,
    Zip(zip::ZipArchive<BufReader<File>>),
    /// A plain tar, or a gzipped one inflated into an anonymous temporary file.
    Tar(File),
    /// A gzipped tar streamed through once for a probe; its members cannot be read back.
    Streamed,
}

/// A checked, sorted list of members and the store they are read from.
struct Listing {
    members: Vec<Member>,
    store: Store,
}

fn file_error(path: &Path) -> impl FnOnce(std::io::Error) -> MediaError + '_ {
    move |source| MediaError::File {
        path: path.to_path_buf(),
        source,
    }
}

fn archive_error(path: &Path, what: impl std::fmt::Display) -> MediaError {
    MediaError::Archive {
        path: path.to_path_buf(),
        what: what.to_string(),
    }
}

/// Lists, sorts and checks the members of the sequence at `path`. With `seekable` false a
/// gzipped tar is only streamed through (enough for a probe); with it true the tar is inflated
/// to a temporary file so members can be read back in sorted order.
fn list(path: &Path, kind: StoreKind, seekable: bool) -> Result<Listing> {
    let mut members = Vec::new();
    let store = match kind {
        StoreKind::Directory => {
            for entry in std::fs::read_dir(path).map_err(file_error(path))? {
                let entry = entry.map_err(file_error(path))?;
                let key = entry.file_name().to_string_lossy().into_owned();
                let file_path = entry.path();
                // fs::metadata follows symbolic links, so a link to a frame counts.
                if !is_frame_name(&key) || !std::fs::metadata(&file_path).is_ok_and(|m| m.is_file())
                {
                    continue;
                }
                let label = file_path.display().to_string();
                let file = File::open(&file_path).map_err(file_error(&file_path))?;
                let (width, height, format) = header(file, &label)?;
                members.push(Member {
                    key,
                    label,
                    locator: Locator::Path(file_path),
                    width,
                    height,
                    format,
                });
            }
            Store::Directory
        }
        StoreKind::Zip => {
            let file = File::open(path).map_err(file_error(path))?;
            let mut zip =
                zip::ZipArchive::new(BufReader::new(file)).map_err(|e| archive_error(path, e))?;
            for index in 0..zip.len() {
                let entry = zip
                    .by_index(index)
                    .map_err(|e| archive_error(path, format!("entry {index}: {e}")))?;
                let key = entry
                    .name()
                    .map_err(|e| archive_error(path, format!("entry {index}: {e}")))?
                    .into_owned();
                if !entry.is_file() || !is_frame_name(&key) {
                    continue;
                }
                let label = format!("{key} in {}", path.display());
                let (width, height, format) = header(entry, &label)?;
                members.push(Member {
                    key,
                    label,
                    locator: Locator::ZipIndex(index),
                    width,
                    height,
                    format,
                });
            }
            Store::Zip(zip)
        }
        StoreKind::Tar => {
            let mut file = File::open(path).map_err(file_error(path))?;
            let mut archive = tar::Archive::new(BufReader::new(&mut file));
            let entries = archive
                .entries_with_seek()
                .map_err(|e| archive_error(path, e))?;
            list_tar(path, entries, &mut members)?;
            drop(archive);
            check_in_bounds(path, &file, &members)?;
            Store::Tar(file)
        }
        StoreKind::TarGz => {
            let file = File::open(path).map_err(file_error(path))?;
            let gz = flate2::read::MultiGzDecoder::new(BufReader::new(file));
            if seekable {
                // A gzip stream can only be read forwards, but archives are often not in
                // frame order (GNU tar stores a directory in readdir order), so the tar is
                // inflated once to an unnamed temporary file and read like a plain one.
                let mut tmp = tempfile::tempfile().map_err(|e| {
                    archive_error(
                        path,
                        format!("creating a temporary file to inflate into: {e}"),
                    )
                })?;
                let mut gz = gz;
                std::io::copy(&mut gz, &mut tmp)
                    .map_err(|e| archive_error(path, format!("inflating: {e}")))?;
                tmp.rewind().map_err(|e| archive_error(path, e))?;
                let mut archive = tar::Archive::new(BufReader::new(&mut tmp));
                let entries = archive
                    .entries_with_seek()
                    .map_err(|e| archive_error(path, e))?;
                list_tar(path, entries, &mut members)?;
                drop(archive);
                check_in_bounds(path, &tmp, &members)?;
                Store::Tar(tmp)
            } else {
                let mut archive = tar::Archive::new(gz);
                let entries = archive.entries().map_err(|e| archive_error(path, e))?;
                list_tar(path, entries, &mut members)?;
                Store::Streamed
            }
        }
    };

    if members.is_empty() {
        return Err(MediaError::NoFrames {
            path: path.to_path_buf(),
        });
    }
    members.sort_by(|a, b| natural_cmp(&a.key, &b.key));

    // One camera per archive: images in two folders would otherwise interleave two cameras.
    let folder = |m: &Member| m.key.rsplit_once('/').map_or("", |(d, _)| d).to_string();
    let first_folder = folder(&members[0]);
    if let Some(other) = members.iter().find(|m| folder(m) != first_folder) {
        return Err(archive_error(
            path,
            format!(
                "frames in more than one folder (`{}` and `{}`); an archive holds one \
                 camera's frames in one folder",
                members[0].key, other.key
            ),
        ));
    }

    let first = &members[0];
    if let Some(odd) = members
        .iter()
        .find(|m| (m.width, m.height) != (first.width, first.height))
    {
        return Err(MediaError::FrameSize {
            file: odd.label.clone(),
            width: odd.width,
            height: odd.height,
            first: first.label.clone(),
            first_width: first.width,
            first_height: first.height,
        });
    }
    Ok(Listing { members, store })
}

/// Checks that every member's data lies inside the tar `file`: listing seeks over member data,
/// so a tar cut inside a member lists it whole.
fn check_in_bounds(path: &Path, file: &File, members: &[Member]) -> Result<()> {
    let len = file.metadata().map_err(file_error(path))?.len();
    for m in members {
        if let Locator::TarRange { offset, size } = m.locator
            && offset.saturating_add(size) > len
        {
            return Err(archive_error(
                path,
                format!(
                    "`{}` ({size} bytes at offset {offset}) is cut short: the archive ends \
                     at {len} bytes (truncated?)",
                    m.key
                ),
            ));
        }
    }
    Ok(())
}

/// Adds the image members of a tar stream to `members`, with their data's byte ranges.
fn list_tar<R: Read>(
    path: &Path,
    entries: tar::Entries<'_, R>,
    members: &mut Vec<Member>,
) -> Result<()> {
    for entry in entries {
        let entry = entry.map_err(|e| archive_error(path, e))?;
        let key = String::from_utf8_lossy(&entry.path_bytes()).into_owned();
        if !is_frame_name(&key) {
            continue;
        }
        let entry_type = entry.header().entry_type();
        if entry_type == tar::EntryType::GNUSparse {
            return Err(archive_error(
                path,
                format!("`{key}` is a sparse entry, which is not read here"),
            ));
        }
        if !entry_type.is_file() {
            continue;
        }
        let (offset, size) = (entry.raw_file_position(), entry.size());
        let label = format!("{key} in {}", path.display());
        let (width, height, format) = header(entry, &label)?;
        members.push(Member {
            key,
            label,
            locator: Locator::TarRange { offset, size },
            width,
            height,
            format,
        });
    }
    Ok(())
}

/// Size and format of the image `input`, from its header alone when the first
/// [`HEADER_PREFIX_BYTES`] hold it, else from the whole file.
fn header(input: impl Read, label: &str) -> Result<(u32, u32, ImageFormat)> {
    let mut input = input.take(MAX_IMAGE_BYTES);
    let mut bytes = Vec::new();
    (&mut input)
        .take(HEADER_PREFIX_BYTES)
        .read_to_end(&mut bytes)
        .map_err(|e| image_error(label, format!("reading: {e}")))?;
    match dimensions(&bytes, label) {
        Ok(found) => Ok(found),
        Err(_) if bytes.len() as u64 == HEADER_PREFIX_BYTES => {
            input
                .read_to_end(&mut bytes)
                .map_err(|e| image_error(label, format!("reading: {e}")))?;
            dimensions(&bytes, label)
        }
        Err(e) => Err(e),
    }
}

fn dimensions(bytes: &[u8], label: &str) -> Result<(u32, u32, ImageFormat)> {
    let reader = image_reader(bytes, label)?;
    let format = reader.format().unwrap_or(ImageFormat::Png);
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| image_error(label, e))?;
    Ok((w, h, format))
}

/// A reader for a PNG or JPEG held in `bytes`, the format told by its signature.
fn image_reader<'a>(bytes: &'a [u8], label: &str) -> Result<ImageReader<Cursor<&'a [u8]>>> {
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| image_error(label, e))?;
    match reader.format() {
        Some(ImageFormat::Png | ImageFormat::Jpeg) => Ok(reader),
        Some(other) => Err(image_error(
            label,
            format!("is {other:?}, not a PNG or JPEG image"),
        )),
        None => Err(image_error(label, "not a PNG or JPEG image")),
    }
}

fn image_error(label: &str, what: impl std::fmt::Display) -> MediaError {
    MediaError::Image {
        file: label.to_string(),
        what: what.to_string(),
    }
}

/// ffmpeg's name for the formats of a sequence: `png`, `jpeg`, or `jpeg+png` when mixed.
fn codec_name(members: &[Member]) -> String {
    let mut names: Vec<&str> = members
        .iter()
        .map(|m| match m.format {
            ImageFormat::Jpeg => "jpeg",
            _ => "png",
        })
        .collect();
    names.sort_unstable();
    names.dedup();
    names.join("+")
}

/// Kind, size and count of the sequence at `path` from the images' headers.
pub(crate) fn probe(path: &Path, kind: StoreKind) -> Result<SourceInfo> {
    let listing = list(path, kind, false)?;
    let first = &listing.members[0];
    Ok(SourceInfo {
        kind: kind.source_kind(),
        width: first.width,
        height: first.height,
        frame_count: listing.members.len(),
        codec: codec_name(&listing.members),
    })
}

/// An image sequence read and decoded one frame per [`FrameSource::next_frame`].
pub(crate) struct ImageSequence {
    kind: StoreKind,
    path: PathBuf,
    fps: Fps,
    width: u32,
    height: u32,
    members: Vec<Member>,
    store: Store,
    next: usize,
    /// The encoded bytes of the frame being decoded, reused.
    bytes: Vec<u8>,
}

impl ImageSequence {
    /// Lists and checks the sequence at `path`; timestamps are `index / fps`.
    pub(crate) fn open(path: &Path, kind: StoreKind, fps: Fps) -> Result<Self> {
        let Listing { members, store } = list(path, kind, true)?;
        let (width, height) = (members[0].width, members[0].height);
        Ok(Self {
            kind,
            path: path.to_path_buf(),
            fps,
            width,
            height,
            members,
            store,
            next: 0,
            bytes: Vec::new(),
        })
    }

    /// Reads member `i`'s encoded bytes into `self.bytes`.
    fn load(&mut self, i: usize) -> Result<()> {
        let member = &self.members[i];
        let label = member.label.as_str();
        self.bytes.clear();
        match (&member.locator, &mut self.store) {
            (Locator::Path(p), _) => {
                let file = File::open(p).map_err(file_error(p))?;
                file.take(MAX_IMAGE_BYTES)
                    .read_to_end(&mut self.bytes)
                    .map_err(file_error(p))?;
            }
            (&Locator::ZipIndex(index), Store::Zip(zip)) => {
                let entry = zip
                    .by_index(index)
                    .map_err(|e| image_error(label, format!("opening in the zip: {e}")))?;
                entry
                    .take(MAX_IMAGE_BYTES)
                    .read_to_end(&mut self.bytes)
                    .map_err(|e| image_error(label, format!("reading from the zip: {e}")))?;
            }
            (&Locator::TarRange { offset, size }, Store::Tar(file)) => {
                if size > MAX_IMAGE_BYTES {
                    return Err(image_error(label, format!("{size} bytes is too large")));
                }
                file.seek(SeekFrom::Start(offset))
                    .map_err(file_error(&self.path))?;
                file.take(size)
                    .read_to_end(&mut self.bytes)
                    .map_err(file_error(&self.path))?;
                if self.bytes.len() as u64 != size {
                    return Err(archive_error(
                        &self.path,
                        format!("`{}` is cut short (truncated archive?)", member.key),
                    ));
                }
            }
            _ => {
                return Err(MediaError::Archive {
                    path: self.path.clone(),
                    what: "internal: member and store disagree".to_string(),
                });
            }
        }
        Ok(())
    }
}

impl FrameSource for ImageSequence {
    fn kind(&self) -> SourceKind {
        self.kind.source_kind()
    }
    fn width(&self) -> u32 {
        self.width
    }
    fn height(&self) -> u32 {
        self.height
    }
    fn frame_count(&self) -> usize {
        self.members.len()
    }
    fn timestamps_secs(&self) -> Vec<f64> {
        (0..self.members.len())
            .map(|i| sequence_time_secs(i, self.fps))
            .collect()
    }
    fn next_frame(&mut self) -> Result<Option<VideoFrame>> {
        let i = self.next;
        if i >= self.members.len() {
            return Ok(None);
        }
        self.load(i)?;
        let member = &self.members[i];
        let image = image_reader(&self.bytes, &member.label)?
            .decode()
            .map_err(|e| image_error(&member.label, e))?;
        // Grey and 16-bit images are converted (16-bit rounded to 8); alpha is dropped, not
        // composited.
        let rgb = image.into_rgb8();
        if rgb.dimensions() != (self.width, self.height) {
            let first = &self.members[0];
            return Err(MediaError::FrameSize {
                file: member.label.clone(),
                width: rgb.width(),
                height: rgb.height(),
                first: first.label.clone(),
                first_width: self.width,
                first_height: self.height,
            });
        }
        self.next += 1;
        Ok(Some(VideoFrame {
            index: i,
            pts_secs: sequence_time_secs(i, self.fps),
            width: self.width,
            height: self.height,
            rgb: rgb.into_raw(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_compares_numbers_by_value() {
        let mut names = vec![
            "frame_10.png",
            "frame_2.png",
            "frame_1.png",
            "frame_010.png",
            "frame_0002.png",
            "a.png",
            "frame_1b.png",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            [
                "a.png",
                "frame_1.png",
                "frame_1b.png",
                "frame_0002.png",
                "frame_2.png",
                "frame_010.png",
                "frame_10.png",
            ]
        );
        // Beyond 64 bits the digits still compare by value.
        assert_eq!(
            natural_cmp("x99999999999999999999999", "x100000000000000000000000"),
            Ordering::Less
        );
    }

    #[test]
    fn frame_names() {
        assert!(is_frame_name("frame_1.png"));
        assert!(is_frame_name("cam0/frame_1.JPG"));
        assert!(is_frame_name("cam0/frame_1.jpeg"));
        assert!(is_frame_name("./frame_1.png"));
        assert!(!is_frame_name("notes.txt"));
        assert!(!is_frame_name("cam0/"));
        assert!(!is_frame_name(".png"));
        assert!(!is_frame_name("__MACOSX/cam0/._frame_1.png"));
        assert!(!is_frame_name(".hidden/frame_1.png"));
    }
}

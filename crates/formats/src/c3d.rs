//! C3D reader (and a small writer for tests and benchmarks): the 512-byte header, the parameter
//! section, 3D points with residuals and camera masks, analog channels with their rates and scaling,
//! events (the EVENT group, else the header's event block) and labels, in the Intel, DEC (VAX floats)
//! and MIPS (big-endian) processor formats, with integer (scaled) or float storage.
//!
//! Every declared size is checked before anything is allocated for it, and point and analog data
//! are read frame by frame, so memory grows only with bytes actually present. A file that ends
//! before its declared last frame is an error naming the byte offset and frame.

use std::collections::BTreeMap;
use std::io::{self, Read, Write};

use motion::{Axes, Joint, Motion, MotionData, Skeleton, SourceFrame};
use nalgebra::Vector3;

use crate::{Error, Result};

const FORMAT: &str = "C3D";
const BLOCK: usize = 512;

/// Processor (number) format of a C3D file, from byte 3 of the parameter section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Processor {
    /// Little-endian integers, IEEE floats (84).
    Intel,
    /// Little-endian integers, VAX F floats (85).
    Dec,
    /// Big-endian integers and IEEE floats (86).
    Mips,
}

impl Processor {
    fn from_code(code: u8) -> Option<Processor> {
        match code {
            84 => Some(Processor::Intel),
            85 => Some(Processor::Dec),
            86 => Some(Processor::Mips),
            _ => None,
        }
    }

    fn code(self) -> u8 {
        match self {
            Processor::Intel => 84,
            Processor::Dec => 85,
            Processor::Mips => 86,
        }
    }

    fn i16(self, b: &[u8]) -> i16 {
        let a = [b[0], b[1]];
        if self == Processor::Mips {
            i16::from_be_bytes(a)
        } else {
            i16::from_le_bytes(a)
        }
    }

    fn u16(self, b: &[u8]) -> u16 {
        self.i16(b) as u16
    }

    fn f32(self, b: &[u8]) -> f32 {
        match self {
            Processor::Intel => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            Processor::Mips => f32::from_be_bytes([b[0], b[1], b[2], b[3]]),
            // VAX F: the 16-bit halves are swapped relative to IEEE little-endian and the exponent
            // bias is larger by 2, so the same bits read as IEEE are 4× too large.
            Processor::Dec => f32::from_le_bytes([b[2], b[3], b[0], b[1]]) / 4.0,
        }
    }

    fn put_i16(self, out: &mut Vec<u8>, v: i16) {
        if self == Processor::Mips {
            out.extend(v.to_be_bytes())
        } else {
            out.extend(v.to_le_bytes())
        }
    }

    fn put_f32(self, out: &mut Vec<u8>, v: f32) {
        match self {
            Processor::Intel => out.extend(v.to_le_bytes()),
            Processor::Mips => out.extend(v.to_be_bytes()),
            Processor::Dec => {
                let c = (v * 4.0).to_le_bytes();
                out.extend([c[2], c[3], c[0], c[1]]);
            }
        }
    }
}

/// The value of one parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamData {
    /// Character data with its dimensions (first dimension = string length).
    Chars {
        /// Dimensions.
        dims: Vec<usize>,
        /// Raw bytes.
        bytes: Vec<u8>,
    },
    /// Signed bytes.
    Bytes(Vec<i8>),
    /// 16-bit integers.
    Ints(Vec<i16>),
    /// Floats.
    Floats(Vec<f32>),
}

impl ParamData {
    /// Values as f64 (empty for characters).
    pub fn numbers(&self) -> Vec<f64> {
        match self {
            ParamData::Chars { .. } => vec![],
            ParamData::Bytes(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ParamData::Ints(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ParamData::Floats(v) => v.iter().map(|&x| f64::from(x)).collect(),
        }
    }

    /// Strings (trailing blanks trimmed), for character data.
    pub fn strings(&self) -> Vec<String> {
        let ParamData::Chars { dims, bytes } = self else {
            return vec![];
        };
        let len = dims.first().copied().unwrap_or(bytes.len()).max(1);
        bytes
            .chunks(len)
            .map(|c| {
                String::from_utf8_lossy(c)
                    .trim_end_matches([' ', '\0'])
                    .trim_start()
                    .to_owned()
            })
            .collect()
    }
}

/// An event (foot strike, annotation …).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Label.
    pub label: String,
    /// Context (`Left`, `Right`, `General`), empty when absent.
    pub context: String,
    /// Time from the start of the trial, seconds.
    pub time_secs: f64,
}

/// Analog channels.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Analog {
    /// Channel labels.
    pub labels: Vec<String>,
    /// Units per channel (empty when absent).
    pub units: Vec<String>,
    /// Samples per second.
    pub rate: f64,
    /// Scaled values, sample-major: `samples × labels.len()`.
    pub values: Vec<f64>,
}

/// A C3D file read into memory.
#[derive(Debug, Clone)]
pub struct C3d {
    /// Points as a position motion (labels as joint names, source unit and axes recorded;
    /// invalid samples are NaN with confidence 0).
    pub motion: Motion,
    /// Residual per sample (same shape as the positions; negative = invalid).
    pub residuals: Vec<f32>,
    /// Camera contribution mask per sample.
    pub camera_masks: Vec<u8>,
    /// Analog data.
    pub analog: Analog,
    /// Events, sorted by time.
    pub events: Vec<Event>,
    /// All parameters by `GROUP:NAME` (upper case).
    pub parameters: BTreeMap<String, ParamData>,
    /// Number format of the file.
    pub processor: Processor,
    /// Whether data was stored as floats.
    pub float_storage: bool,
    /// Non-fatal problems.
    pub warnings: Vec<String>,
}

fn bin(offset: usize, message: impl Into<String>) -> Error {
    Error::Binary {
        format: FORMAT,
        offset: offset as u64,
        message: message.into(),
    }
}

fn read_exact_at<R: Read>(r: &mut R, buf: &mut [u8], offset: usize, what: &str) -> Result<()> {
    r.read_exact(buf).map_err(|e| match e.kind() {
        io::ErrorKind::UnexpectedEof => bin(offset, format!("file ends inside {what}")),
        _ => Error::Io(e),
    })
}

/// Parses the parameter section (`bytes` starts at the section's first byte).
fn parse_parameters(bytes: &[u8], p: Processor) -> Result<BTreeMap<String, ParamData>> {
    let base = 0usize;
    let mut groups: BTreeMap<i16, String> = BTreeMap::new();
    let mut params: Vec<(i16, String, ParamData)> = Vec::new();
    let mut pos = 4usize;
    let get = |from: usize, n: usize| -> Result<&[u8]> {
        bytes.get(from..from.saturating_add(n)).ok_or_else(|| {
            bin(
                base + from,
                format!(
                    "parameter record runs past the parameter section ({} bytes)",
                    bytes.len()
                ),
            )
        })
    };
    while pos + 2 <= bytes.len() {
        let head = get(pos, 2)?;
        let name_len = (head[0] as i8).unsigned_abs() as usize;
        let id = head[1] as i8;
        if name_len == 0 || id == 0 {
            break;
        }
        let name = String::from_utf8_lossy(get(pos + 2, name_len)?)
            .trim()
            .to_ascii_uppercase();
        let off_pos = pos + 2 + name_len;
        let next = p.i16(get(off_pos, 2)?);
        let mut q = off_pos + 2;
        if id < 0 {
            // Group ids are negative; −128 has no positive i8 counterpart, hence i16.
            groups.insert(-i16::from(id), name);
        } else {
            let dtype = get(q, 1)?[0] as i8;
            let ndims = get(q + 1, 1)?[0] as usize;
            q += 2;
            let dims: Vec<usize> = get(q, ndims)?.iter().map(|&d| usize::from(d)).collect();
            q += ndims;
            // Up to 255 dimensions of up to 255 each: the product can overflow, which is an error.
            let Some(count) = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)) else {
                return Err(bin(
                    q,
                    format!("parameter `{name}` dimensions {dims:?} overflow"),
                ));
            };
            let size = match dtype {
                -1 | 1 => 1,
                2 => 2,
                4 => 4,
                _ => {
                    return Err(bin(
                        off_pos + 2,
                        format!("parameter `{name}` has data type {dtype}, expected -1, 1, 2 or 4"),
                    ));
                }
            };
            let data = get(q, count.saturating_mul(size))?;
            let value = match dtype {
                -1 => ParamData::Chars {
                    dims,
                    bytes: data.to_vec(),
                },
                1 => ParamData::Bytes(data.iter().map(|&b| b as i8).collect()),
                2 => ParamData::Ints(data.chunks_exact(2).map(|c| p.i16(c)).collect()),
                _ => ParamData::Floats(data.chunks_exact(4).map(|c| p.f32(c)).collect()),
            };
            params.push((i16::from(id), name, value));
        }
        if next == 0 {
            break;
        }
        let Some(np) = off_pos
            .checked_add_signed(isize::from(next))
            .filter(|&np| np > pos)
        else {
            return Err(bin(
                off_pos,
                format!("parameter offset {next} does not move forward"),
            ));
        };
        pos = np;
    }
    let mut out = BTreeMap::new();
    for (gid, name, value) in params {
        let group = groups
            .get(&gid)
            .cloned()
            .unwrap_or_else(|| format!("GROUP{gid}"));
        out.insert(format!("{group}:{name}"), value);
    }
    Ok(out)
}

/// Reads a C3D file.
pub fn read<R: Read>(mut r: R) -> Result<C3d> {
    let mut header = [0u8; BLOCK];
    read_exact_at(&mut r, &mut header, 0, "the 512-byte header")?;
    if header[1] != 0x50 {
        return Err(bin(
            1,
            format!("key byte is 0x{:02x}, expected 0x50", header[1]),
        ));
    }
    let param_block = usize::from(header[0]);
    if param_block < 2 {
        return Err(bin(
            0,
            format!("parameter section starts at block {param_block}, expected ≥ 2"),
        ));
    }
    // Skip to the parameter section.
    let mut offset = BLOCK;
    let skip = (param_block - 2) * BLOCK;
    let skipped = io::copy(&mut (&mut r).take(skip as u64), &mut io::sink())?;
    if skipped < skip as u64 {
        return Err(bin(
            offset + skipped as usize,
            "file ends before the parameter section",
        ));
    }
    offset += skip;
    let mut phead = [0u8; 4];
    read_exact_at(&mut r, &mut phead, offset, "the parameter section header")?;
    let Some(p) = Processor::from_code(phead[3]) else {
        return Err(bin(
            offset + 3,
            format!(
                "processor type {}, expected 84 (Intel), 85 (DEC) or 86 (MIPS)",
                phead[3]
            ),
        ));
    };
    let n_blocks = usize::from(phead[2]).max(1);
    let mut pbytes = vec![0u8; n_blocks * BLOCK];
    pbytes[..4].copy_from_slice(&phead);
    read_exact_at(
        &mut r,
        &mut pbytes[4..],
        offset + 4,
        "the parameter section",
    )?;
    let params = parse_parameters(&pbytes, p).map_err(|e| match e {
        Error::Binary {
            offset: o, message, ..
        } => bin(offset + o as usize, message),
        e => e,
    })?;
    offset += n_blocks * BLOCK;

    let mut warnings = Vec::new();
    let num = |k: &str| params.get(k).and_then(|v| v.numbers().first().copied());
    let points = usize::from(p.u16(&header[2..4]));
    let analog_per_frame = usize::from(p.u16(&header[4..6]));
    let first = usize::from(p.u16(&header[6..8]));
    let mut last = usize::from(p.u16(&header[8..10]));
    let header_scale = p.f32(&header[12..16]);
    let data_start = usize::from(p.u16(&header[16..18]));
    let header_rate = p.f32(&header[20..24]);
    if let Some(ParamData::Ints(v)) = params.get("TRIAL:ACTUAL_END_FIELD")
        && v.len() >= 2
        && last == 65535
    {
        last = usize::from(v[0] as u16) + (usize::from(v[1] as u16) << 16);
    }
    if last < first && !(points == 0 && analog_per_frame == 0) {
        return Err(bin(
            8,
            format!("last frame {last} precedes first frame {first}"),
        ));
    }
    let frames = if last >= first { last - first + 1 } else { 0 };
    if let Some(used) = num("POINT:USED")
        && used as usize != points
        && (used as u16 as usize) != points
    {
        warnings.push(format!(
            "POINT:USED {used} disagrees with the header's {points} points; using the header"
        ));
    }
    let scale = num("POINT:SCALE").map_or(header_scale, |s| s as f32);
    if !scale.is_finite() || scale == 0.0 {
        return Err(bin(
            12,
            format!("point scale {scale} is zero or not finite"),
        ));
    }
    let float_storage = scale < 0.0;
    let abs_scale = f64::from(scale.abs());
    let rate = num("POINT:RATE").unwrap_or(f64::from(header_rate));
    if !(rate.is_finite() && rate > 0.0) {
        return Err(bin(20, format!("frame rate {rate} is not positive")));
    }
    let mut labels = params
        .get("POINT:LABELS")
        .map(ParamData::strings)
        .unwrap_or_default();
    // Files with more than 255 points continue the labels in LABELS2, LABELS3, …
    for k in 2.. {
        let Some(more) = params.get(&format!("POINT:LABELS{k}")) else {
            break;
        };
        labels.extend(more.strings());
    }
    labels.truncate(points);
    let mut seen = std::collections::HashSet::new();
    let names: Vec<String> = (0..points)
        .map(|i| {
            let base = labels
                .get(i)
                .filter(|l| !l.is_empty())
                .cloned()
                .unwrap_or_else(|| format!("POINT{}", i + 1));
            let mut n = base.clone();
            let mut k = 2;
            while !seen.insert(n.clone()) {
                n = format!("{base}_{k}");
                k += 1;
            }
            n
        })
        .collect();
    let unit = params
        .get("POINT:UNITS")
        .and_then(|u| u.strings().into_iter().next())
        .unwrap_or_else(|| "mm".into());
    let Some(mut source) = SourceFrame::from_unit_name(Axes::ZUp, &unit) else {
        return Err(bin(
            offset,
            format!("POINT:UNITS `{unit}` is not a length unit this reader knows"),
        ));
    };
    let y_screen = params
        .get("POINT:Y_SCREEN")
        .and_then(|u| u.strings().into_iter().next())
        .unwrap_or_default();
    if y_screen.ends_with('Y') {
        source.axes = Axes::YUp;
    }

    // Analog layout.
    let mut analog = Analog::default();
    let mut channels = 0usize;
    let mut samples_per_frame = 0usize;
    if analog_per_frame > 0 {
        channels = num("ANALOG:USED").map_or(0, |u| u as u16 as usize);
        if channels == 0 || analog_per_frame % channels != 0 {
            return Err(bin(
                4,
                format!(
                    "{analog_per_frame} analog values per frame do not divide into ANALOG:USED = {channels} channels"
                ),
            ));
        }
        samples_per_frame = analog_per_frame / channels;
        analog.rate = num("ANALOG:RATE").unwrap_or(rate * samples_per_frame as f64);
        analog.labels = params
            .get("ANALOG:LABELS")
            .map(ParamData::strings)
            .unwrap_or_default();
        analog.labels.resize_with(channels, String::new);
        for (i, l) in analog.labels.iter_mut().enumerate() {
            if l.is_empty() {
                *l = format!("A{}", i + 1);
            }
        }
        analog.units = params
            .get("ANALOG:UNITS")
            .map(ParamData::strings)
            .unwrap_or_default();
    }
    let gen_scale = num("ANALOG:GEN_SCALE").unwrap_or(1.0);
    let ch_scale: Vec<f64> = params
        .get("ANALOG:SCALE")
        .map(ParamData::numbers)
        .unwrap_or_default();
    let unsigned = params
        .get("ANALOG:FORMAT")
        .and_then(|f| f.strings().into_iter().next())
        .is_some_and(|f| f.eq_ignore_ascii_case("UNSIGNED"));
    let ch_offset: Vec<f64> = match params.get("ANALOG:OFFSET") {
        Some(ParamData::Ints(v)) if unsigned => v.iter().map(|&x| f64::from(x as u16)).collect(),
        Some(v) => v.numbers(),
        None => vec![],
    };

    // Skip to the data section.
    if data_start == 0 {
        return Err(bin(16, "data section block is 0"));
    }
    let data_offset = (data_start - 1) * BLOCK;
    if data_offset < offset {
        return Err(bin(
            16,
            format!("data section at block {data_start} overlaps the parameter section"),
        ));
    }
    let skip = data_offset - offset;
    let skipped = io::copy(&mut (&mut r).take(skip as u64), &mut io::sink())?;
    if skipped < skip as u64 {
        return Err(bin(
            offset + skipped as usize,
            "file ends before the data section",
        ));
    }
    offset = data_offset;

    let word = if float_storage { 4 } else { 2 };
    let frame_bytes = (points * 4 + analog_per_frame) * word;
    let mut frame_buf = vec![0u8; frame_bytes];
    // Pre-allocate no more than what a modest file holds; vectors grow with data actually read.
    let cap = frames.min((1 << 18) / points.max(1));
    let mut positions: Vec<Vector3<f64>> = Vec::with_capacity(cap * points);
    let mut residuals: Vec<f32> = Vec::with_capacity(cap * points);
    let mut confidence: Vec<f32> = Vec::with_capacity(cap * points);
    let mut masks: Vec<u8> = Vec::with_capacity(cap * points);
    let value = |b: &[u8]| -> f64 {
        if float_storage {
            f64::from(p.f32(b))
        } else {
            f64::from(p.i16(b))
        }
    };
    for f in 0..frames {
        read_exact_at(
            &mut r,
            &mut frame_buf,
            offset,
            &format!("frame {} of {frames} declared", f + 1),
        )?;
        let mut k = 0usize;
        let next = |k: &mut usize| {
            let v = &frame_buf[*k..*k + word];
            *k += word;
            v
        };
        for _ in 0..points {
            let x = value(next(&mut k));
            let y = value(next(&mut k));
            let z = value(next(&mut k));
            let rb = next(&mut k);
            let rword: i32 = if float_storage {
                p.f32(rb) as i32
            } else {
                i32::from(p.i16(rb))
            };
            let scale_xyz = if float_storage { 1.0 } else { abs_scale };
            if rword < 0 || !(x.is_finite() && y.is_finite() && z.is_finite()) {
                positions.push(Vector3::repeat(f64::NAN));
                residuals.push(-1.0);
                confidence.push(0.0);
                masks.push(0);
            } else {
                positions.push(Vector3::new(x, y, z) * scale_xyz);
                residuals.push(((rword & 0xff) as f64 * abs_scale) as f32);
                confidence.push(1.0);
                masks.push(((rword >> 8) & 0x7f) as u8);
            }
        }
        for _ in 0..samples_per_frame {
            for c in 0..channels {
                let b = next(&mut k);
                let raw = if float_storage {
                    f64::from(p.f32(b))
                } else if unsigned {
                    f64::from(p.u16(b))
                } else {
                    f64::from(p.i16(b))
                };
                let off = ch_offset.get(c).copied().unwrap_or(0.0);
                let s = ch_scale.get(c).copied().unwrap_or(1.0);
                analog.values.push((raw - off) * gen_scale * s);
            }
        }
        offset += frame_bytes;
    }

    // Events: the EVENT group when present, else the header's 18-slot event block.
    let mut events = Vec::new();
    let used = num("EVENT:USED").map_or(0, |u| u as usize);
    if used > 0 {
        let times = params
            .get("EVENT:TIMES")
            .map(ParamData::numbers)
            .unwrap_or_default();
        let elabels = params
            .get("EVENT:LABELS")
            .map(ParamData::strings)
            .unwrap_or_default();
        let contexts = params
            .get("EVENT:CONTEXTS")
            .map(ParamData::strings)
            .unwrap_or_default();
        if times.len() < 2 * used {
            warnings.push(format!(
                "EVENT:USED {used} but only {} times",
                times.len() / 2
            ));
        }
        for i in 0..used.min(times.len() / 2) {
            events.push(Event {
                label: elabels.get(i).cloned().unwrap_or_default(),
                context: contexts.get(i).cloned().unwrap_or_default(),
                time_secs: times[2 * i] * 60.0 + times[2 * i + 1],
            });
        }
    } else if p.u16(&header[298..300]) == 12345 {
        let n = usize::from(p.u16(&header[300..302])).min(18);
        for i in 0..n {
            let t = p.f32(&header[304 + 4 * i..308 + 4 * i]);
            let l = String::from_utf8_lossy(&header[396 + 4 * i..400 + 4 * i])
                .trim_end_matches([' ', '\0'])
                .to_owned();
            events.push(Event {
                label: l,
                context: String::new(),
                time_secs: f64::from(t),
            });
        }
    }
    events.sort_by(|a, b| a.time_secs.total_cmp(&b.time_secs));

    let joints = names
        .into_iter()
        .map(|name| Joint {
            name,
            parent: None,
            offset: Vector3::zeros(),
            channels: vec![],
            end_site: false,
        })
        .collect();
    let skeleton = Skeleton::new(joints)?;
    let data = MotionData::Positions {
        positions,
        confidence: Some(confidence),
    };
    let motion = Motion::new(skeleton, rate, source, data)?;
    Ok(C3d {
        motion,
        residuals,
        camera_masks: masks,
        analog,
        events,
        parameters: params,
        processor: p,
        float_storage,
        warnings,
    })
}

/// What [`write`] writes.
#[derive(Debug, Clone)]
pub struct C3dSpec {
    /// Number format.
    pub processor: Processor,
    /// Float storage (scale written negative) or integer storage.
    pub float_storage: bool,
    /// |POINT:SCALE|: source units per integer step (ignored for float storage beyond the residual unit).
    pub scale: f32,
    /// Frame rate.
    pub rate: f32,
    /// Point labels.
    pub labels: Vec<String>,
    /// Unit name (`mm`, …).
    pub units: String,
    /// `frames × labels.len()` positions in `units`; NaN = invalid sample.
    pub positions: Vec<[f32; 3]>,
    /// Analog channels.
    pub analog: Option<AnalogSpec>,
    /// Events (label, context, seconds).
    pub events: Vec<(String, String, f32)>,
}

/// Analog channels for [`write`].
#[derive(Debug, Clone)]
pub struct AnalogSpec {
    /// Channel labels.
    pub labels: Vec<String>,
    /// Analog samples per point frame.
    pub samples_per_frame: usize,
    /// Scaled values, `frames × samples × channels`.
    pub values: Vec<f32>,
    /// Per-channel ANALOG:SCALE (storage holds `value / scale`).
    pub scale: Vec<f32>,
}

struct ParamWriter {
    p: Processor,
    out: Vec<u8>,
}

impl ParamWriter {
    fn group(&mut self, id: i8, name: &str) {
        self.out.push(name.len() as u8);
        self.out.push((-id) as u8);
        self.out.extend(name.as_bytes());
        self.p.put_i16(&mut self.out, 3); // offset field (2) + desc length (1), no description
        self.out.push(0);
    }

    fn param(&mut self, gid: i8, name: &str, dtype: i8, dims: &[usize], data: &[u8]) {
        self.out.push(name.len() as u8);
        self.out.push(gid as u8);
        self.out.extend(name.as_bytes());
        let next = 2 + 1 + 1 + dims.len() + data.len() + 1;
        self.p.put_i16(&mut self.out, next as i16);
        self.out.push(dtype as u8);
        self.out.push(dims.len() as u8);
        self.out.extend(dims.iter().map(|&d| d as u8));
        self.out.extend(data);
        self.out.push(0);
    }

    fn ints(&mut self, gid: i8, name: &str, v: &[i16]) {
        let mut d = Vec::new();
        for &x in v {
            self.p.put_i16(&mut d, x);
        }
        let dims: &[usize] = if v.len() == 1 { &[] } else { &[v.len()] };
        self.param(gid, name, 2, dims, &d);
    }

    fn floats(&mut self, gid: i8, name: &str, v: &[f32], dims: &[usize]) {
        let mut d = Vec::new();
        for &x in v {
            self.p.put_f32(&mut d, x);
        }
        self.param(gid, name, 4, dims, &d);
    }

    fn strings(&mut self, gid: i8, name: &str, v: &[String]) {
        let len = v.iter().map(String::len).max().unwrap_or(0).max(1);
        let mut d = Vec::new();
        for s in v {
            d.extend(s.as_bytes());
            d.extend(std::iter::repeat_n(b' ', len - s.len()));
        }
        self.param(gid, name, -1, &[len, v.len()], &d);
    }
}

/// Writes a C3D file (points, optional analog, events) — enough for tests, benchmarks and fixtures.
/// Labels must be under 256 bytes and there must be fewer than 256 of them.
pub fn write<W: Write>(mut w: W, spec: &C3dSpec) -> Result<()> {
    let p = spec.processor;
    let n = spec.labels.len();
    if n > 255 || n == 0 || !spec.positions.len().is_multiple_of(n) {
        return Err(Error::Unsupported {
            format: FORMAT,
            reason: "1–255 labels and frames × labels positions".into(),
        });
    }
    let frames = spec.positions.len() / n;
    if frames > 65535 {
        return Err(Error::Unsupported {
            format: FORMAT,
            reason: "more than 65535 frames".into(),
        });
    }
    let (a_labels, spf, a_values, a_scale) = match &spec.analog {
        Some(a) => (
            a.labels.clone(),
            a.samples_per_frame,
            a.values.clone(),
            a.scale.clone(),
        ),
        None => (vec![], 0, vec![], vec![]),
    };
    let nch = a_labels.len();
    if a_values.len() != frames * spf * nch || a_scale.len() != nch {
        return Err(Error::Unsupported {
            format: FORMAT,
            reason: "analog values must be frames × samples × channels".into(),
        });
    }
    let mut pw = ParamWriter {
        p,
        out: vec![0x01, 0x50, 0, p.code()],
    };
    pw.group(1, "POINT");
    pw.ints(1, "USED", &[n as i16]);
    let scale = if spec.float_storage {
        -spec.scale
    } else {
        spec.scale
    };
    pw.floats(1, "SCALE", &[scale], &[]);
    pw.floats(1, "RATE", &[spec.rate], &[]);
    pw.ints(1, "FRAMES", &[frames as u16 as i16]);
    pw.strings(1, "LABELS", &spec.labels);
    pw.strings(1, "UNITS", std::slice::from_ref(&spec.units));
    pw.strings(1, "DESCRIPTIONS", &vec![String::new(); n]);
    pw.ints(1, "DATA_START", &[0]); // patched below once the parameter size is known
    pw.group(2, "ANALOG");
    pw.ints(2, "USED", &[nch as i16]);
    if nch > 0 {
        pw.strings(2, "LABELS", &a_labels);
        pw.floats(2, "RATE", &[spec.rate * spf as f32], &[]);
        pw.floats(2, "SCALE", &a_scale, &[nch]);
        pw.floats(2, "GEN_SCALE", &[1.0], &[]);
        pw.ints(2, "OFFSET", &vec![0; nch]);
        pw.strings(2, "UNITS", &vec!["V".to_owned(); nch]);
        pw.strings(2, "DESCRIPTIONS", &vec![String::new(); nch]);
    }
    if !spec.events.is_empty() {
        pw.group(3, "EVENT");
        pw.ints(3, "USED", &[spec.events.len() as i16]);
        let times: Vec<f32> = spec
            .events
            .iter()
            .flat_map(|e| [(e.2 / 60.0).floor(), e.2 % 60.0])
            .collect();
        pw.floats(3, "TIMES", &times, &[2, spec.events.len()]);
        let l: Vec<String> = spec.events.iter().map(|e| e.0.clone()).collect();
        let c: Vec<String> = spec.events.iter().map(|e| e.1.clone()).collect();
        pw.strings(3, "LABELS", &l);
        pw.strings(3, "CONTEXTS", &c);
    }
    pw.out.extend([0, 0]);
    let pblocks = pw.out.len().div_ceil(BLOCK);
    pw.out.resize(pblocks * BLOCK, 0);
    pw.out[2] = pblocks as u8;
    let data_start = 2 + pblocks; // 1-based: header, then the parameter blocks
    if let Some(pos) = pw.out.windows(10).position(|w| w == b"DATA_START") {
        // name, next-offset (2), type (1), dims (1, zero dimensions), then the value.
        let at = pos + 10 + 4;
        let mut v = Vec::new();
        p.put_i16(&mut v, data_start as i16);
        pw.out[at..at + 2].copy_from_slice(&v);
    }
    let mut header = vec![0u8; 0];
    header.push(2);
    header.push(0x50);
    p.put_i16(&mut header, n as i16);
    p.put_i16(&mut header, (spf * nch) as i16);
    p.put_i16(&mut header, 1);
    p.put_i16(&mut header, frames as u16 as i16);
    p.put_i16(&mut header, 10);
    p.put_f32(&mut header, scale);
    p.put_i16(&mut header, data_start as i16);
    p.put_i16(&mut header, spf as i16);
    p.put_f32(&mut header, spec.rate);
    header.resize(BLOCK, 0);
    w.write_all(&header)?;
    w.write_all(&pw.out)?;
    let mut frame = Vec::new();
    let mut written = 0usize;
    for f in 0..frames {
        frame.clear();
        for pt in &spec.positions[f * n..(f + 1) * n] {
            let valid = pt.iter().all(|c| c.is_finite());
            if spec.float_storage {
                for &c in pt {
                    p.put_f32(&mut frame, if valid { c } else { 0.0 });
                }
                p.put_f32(&mut frame, if valid { 1.0 } else { -1.0 });
            } else {
                for &c in pt {
                    let q = if valid {
                        (c / spec.scale).round().clamp(-32768.0, 32767.0) as i16
                    } else {
                        0
                    };
                    p.put_i16(&mut frame, q);
                }
                p.put_i16(&mut frame, if valid { 1 } else { -1 });
            }
        }
        for (i, &v) in a_values[f * spf * nch..(f + 1) * spf * nch]
            .iter()
            .enumerate()
        {
            if spec.float_storage {
                p.put_f32(&mut frame, v / a_scale[i % nch]);
            } else {
                p.put_i16(
                    &mut frame,
                    (v / a_scale[i % nch]).round().clamp(-32768.0, 32767.0) as i16,
                );
            }
        }
        w.write_all(&frame)?;
        written += frame.len();
    }
    // Vendors pad the data section to whole 512-byte blocks, and some readers insist on it.
    w.write_all(&vec![0u8; written.next_multiple_of(BLOCK) - written])?;
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(processor: Processor, float_storage: bool) -> C3dSpec {
        let frames = 7;
        let labels: Vec<String> = ["LASI", "RASI", "LKNE"]
            .iter()
            .map(|s| (*s).into())
            .collect();
        let positions = (0..frames * 3)
            .map(|i| {
                if i == 4 {
                    [f32::NAN; 3]
                } else {
                    [i as f32 * 10.0, -(i as f32) * 5.0, 1000.0 + i as f32]
                }
            })
            .collect();
        let analog = AnalogSpec {
            labels: vec!["Fz".into(), "Fx".into()],
            samples_per_frame: 4,
            values: (0..frames * 8).map(|i| i as f32 * 0.5).collect(),
            scale: vec![0.5, 0.25],
        };
        C3dSpec {
            processor,
            float_storage,
            scale: 0.1,
            rate: 100.0,
            labels,
            units: "mm".into(),
            positions,
            analog: Some(analog),
            events: vec![
                ("Foot Strike".into(), "Left".into(), 0.03),
                ("Foot Off".into(), "Right".into(), 61.5),
            ],
        }
    }

    #[test]
    fn every_processor_and_storage_reads_back() {
        for proc in [Processor::Intel, Processor::Dec, Processor::Mips] {
            for float_storage in [false, true] {
                let s = spec(proc, float_storage);
                let mut bytes = Vec::new();
                write(&mut bytes, &s).unwrap();
                let c = read(bytes.as_slice()).unwrap();
                let ctx = format!("{proc:?} float={float_storage}");
                assert_eq!(c.processor, proc, "{ctx}");
                assert_eq!(c.float_storage, float_storage, "{ctx}");
                assert_eq!(c.motion.frame_count(), 7, "{ctx}");
                assert_eq!(c.motion.skeleton.joints()[2].name, "LKNE");
                assert!((c.motion.fps - 100.0).abs() < 1e-9, "{ctx}");
                let pos = c.motion.source_positions(2).unwrap();
                let want = Vector3::new(70.0, -35.0, 1007.0);
                assert!(
                    (pos[1] - want).norm() < 0.051,
                    "{ctx}: {} vs {want}",
                    pos[1]
                );
                assert!(
                    c.motion.source_positions(1).unwrap()[1].x.is_nan(),
                    "{ctx}: invalid sample"
                );
                assert_eq!(c.residuals[4], -1.0);
                assert_eq!(c.analog.labels, vec!["Fz", "Fx"]);
                assert!((c.analog.rate - 400.0).abs() < 1e-9);
                assert_eq!(c.analog.values.len(), 7 * 8);
                assert!(
                    (c.analog.values[13] - 6.5).abs() < 1e-6,
                    "{ctx}: {}",
                    c.analog.values[13]
                );
                assert_eq!(c.events.len(), 2);
                assert_eq!(c.events[1].label, "Foot Off");
                assert_eq!(c.events[1].context, "Right");
                assert!((c.events[1].time_secs - 61.5).abs() < 1e-4, "{ctx}");
                // Z up, millimetres: world z of LASI in frame 0 is 1.0 m.
                assert!((c.motion.world_positions(0).unwrap()[0].z - 1.0).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn dec_floats_decode() {
        // 1.0 in VAX F is 0x4080 0x0000 (word-swapped): bytes 80 40 00 00.
        assert_eq!(Processor::Dec.f32(&[0x80, 0x40, 0, 0]), 1.0);
        assert_eq!(Processor::Dec.f32(&[0, 0, 0, 0]), 0.0);
    }

    #[test]
    fn truncated_file_names_offset_and_frame() {
        let mut bytes = Vec::new();
        write(&mut bytes, &spec(Processor::Intel, true)).unwrap();
        // Data: 7 frames × (3 points × 16 + 8 analog values × 4) bytes from the data-start block;
        // cut inside the last frame (the block padding after it is not data).
        let start = (usize::from(u16::from_le_bytes([bytes[16], bytes[17]])) - 1) * BLOCK;
        bytes.truncate(start + 7 * 80 - 10);
        let e = read(bytes.as_slice()).unwrap_err().to_string();
        assert!(e.contains("frame 7 of 7") && e.contains("byte"), "{e}");
    }
}

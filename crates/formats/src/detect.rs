//! Which mocap format a file is in, from an explicit name, its file name or its first bytes, and
//! one entry point that reads any of them into a [`Motion`](motion::Motion).

use std::fmt;
use std::io::Read;
use std::str::FromStr;

use crate::{Error, Imported, Result};

/// A mocap format Orchesis reads into a motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MocapFormat {
    Bvh,
    C3d,
    Trc,
    /// The LabanotationSuite Kinect v2 CSV layout.
    KinectCsv,
    /// The Orchesis motion JSON.
    Json,
}

impl MocapFormat {
    /// Every format, in the order the CLI lists them.
    pub const ALL: [MocapFormat; 5] = [
        MocapFormat::Bvh,
        MocapFormat::C3d,
        MocapFormat::Trc,
        MocapFormat::KinectCsv,
        MocapFormat::Json,
    ];

    /// The name used on the command line and in job parameters.
    pub fn name(self) -> &'static str {
        match self {
            MocapFormat::Bvh => "bvh",
            MocapFormat::C3d => "c3d",
            MocapFormat::Trc => "trc",
            MocapFormat::KinectCsv => "kinect-csv",
            MocapFormat::Json => "json",
        }
    }

    /// The format a file name's extension names, if any (case-insensitive).
    pub fn from_file_name(name: &str) -> Option<Self> {
        let ext = name.rsplit_once('.')?.1.to_ascii_lowercase();
        match ext.as_str() {
            "bvh" => Some(MocapFormat::Bvh),
            "c3d" => Some(MocapFormat::C3d),
            "trc" => Some(MocapFormat::Trc),
            "csv" => Some(MocapFormat::KinectCsv),
            "json" => Some(MocapFormat::Json),
            _ => None,
        }
    }

    /// The format the first bytes of a file show, if they show one.
    pub fn sniff(head: &[u8]) -> Option<Self> {
        // C3D: the header's second byte is the key 0x50; the first names the parameter block.
        if head.len() >= 2 && head[1] == 0x50 && head[0] >= 2 {
            return Some(MocapFormat::C3d);
        }
        let text = head.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(head);
        let start = text.iter().position(|b| !b.is_ascii_whitespace())?;
        let text = &text[start..];
        if text.starts_with(b"HIERARCHY") {
            Some(MocapFormat::Bvh)
        } else if text.starts_with(b"PathFileType") {
            Some(MocapFormat::Trc)
        } else if text.starts_with(b"{") {
            Some(MocapFormat::Json)
        } else {
            // A Kinect CSV row is a timestamp, then 25 joints × (x, y, z, state): 101 fields.
            let line = text.split(|&b| b == b'\n').next()?;
            let commas = line.iter().filter(|&&b| b == b',').count();
            (commas >= 100).then_some(MocapFormat::KinectCsv)
        }
    }

    /// The format to read: `explicit` if given, else the file name's extension, else the content.
    pub fn resolve(explicit: Option<Self>, file_name: Option<&str>, head: &[u8]) -> Result<Self> {
        explicit
            .or_else(|| file_name.and_then(Self::from_file_name))
            .or_else(|| Self::sniff(head))
            .ok_or_else(|| {
                Error::UnknownFormat(
                    "the file's format is not BVH, C3D, TRC, Kinect CSV or motion JSON by its \
                     name or first bytes; name the format explicitly"
                        .into(),
                )
            })
    }

    /// Reads a file of this format.
    pub fn read<R: Read>(self, r: R) -> Result<Imported> {
        match self {
            MocapFormat::Bvh => crate::bvh::read(r),
            MocapFormat::C3d => {
                let c = crate::c3d::read(r)?;
                Ok(Imported {
                    motion: c.motion,
                    warnings: c.warnings,
                })
            }
            MocapFormat::Trc => crate::trc::read(r),
            MocapFormat::KinectCsv => crate::kinect::read(r),
            MocapFormat::Json => crate::json::read(r),
        }
    }
}

impl fmt::Display for MocapFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MocapFormat {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let s = s.to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|f| f.name() == s || (s == "kinect" && *f == MocapFormat::KinectCsv))
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|f| f.name()).collect();
                format!(
                    "unknown mocap format `{s}`; expected one of {}",
                    names.join(", ")
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_extensions_and_content() {
        for f in MocapFormat::ALL {
            assert_eq!(f.name().parse::<MocapFormat>().unwrap(), f);
        }
        assert!(
            "fbx"
                .parse::<MocapFormat>()
                .unwrap_err()
                .contains("bvh, c3d")
        );
        assert_eq!(
            MocapFormat::from_file_name("Take 1.BVH"),
            Some(MocapFormat::Bvh)
        );
        assert_eq!(MocapFormat::from_file_name("noext"), None);
        assert_eq!(
            MocapFormat::sniff(b"\xEF\xBB\xBF\r\nHIERARCHY\r\n"),
            Some(MocapFormat::Bvh)
        );
        assert_eq!(
            MocapFormat::sniff(b"PathFileType\t4"),
            Some(MocapFormat::Trc)
        );
        assert_eq!(MocapFormat::sniff(&[2, 0x50, 0, 0]), Some(MocapFormat::C3d));
        assert_eq!(
            MocapFormat::sniff(b"  {\"format\""),
            Some(MocapFormat::Json)
        );
        assert_eq!(MocapFormat::sniff(b"hello"), None);
        let row = format!("1{}\n", ",0".repeat(100));
        assert_eq!(
            MocapFormat::sniff(row.as_bytes()),
            Some(MocapFormat::KinectCsv)
        );
        // The explicit name wins over the file name, which wins over the content.
        assert_eq!(
            MocapFormat::resolve(Some(MocapFormat::Trc), Some("a.bvh"), b"HIERARCHY").unwrap(),
            MocapFormat::Trc
        );
        assert_eq!(
            MocapFormat::resolve(None, Some("a.bvh"), b"PathFileType").unwrap(),
            MocapFormat::Bvh
        );
        assert!(MocapFormat::resolve(None, Some("a.mov"), b"\0\0\0 ftyp").is_err());
    }
}

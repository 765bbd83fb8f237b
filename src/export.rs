//! Export formats of a stored motion, shared by `orchesis motion export` and
//! `GET /api/v1/motions/{id}.{json,bvh,trc,mcap}`.

use std::fmt;
use std::io::{BufWriter, Seek, Write};
use std::str::FromStr;

use formats::mcap_export::McapOptions;
use motion::Motion;

/// A format a motion can be written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    Json,
    Bvh,
    Trc,
    Mcap,
}

impl ExportFormat {
    pub const ALL: [ExportFormat; 4] = [
        ExportFormat::Json,
        ExportFormat::Bvh,
        ExportFormat::Trc,
        ExportFormat::Mcap,
    ];

    /// The name on the command line, which is also the URL suffix.
    pub fn name(self) -> &'static str {
        match self {
            ExportFormat::Json => "json",
            ExportFormat::Bvh => "bvh",
            ExportFormat::Trc => "trc",
            ExportFormat::Mcap => "mcap",
        }
    }

    /// The media type a download of this format is sent with.
    pub fn media_type(self) -> &'static str {
        match self {
            ExportFormat::Json => "application/vnd.orchesis.motion+json",
            ExportFormat::Bvh => "application/x-bvh",
            ExportFormat::Trc => "text/x-trc",
            ExportFormat::Mcap => "application/x-mcap",
        }
    }

    /// The format an `Accept` media type asks for (exact type, parameters ignored).
    pub fn from_media_type(media: &str) -> Option<Self> {
        let media = media.split(';').next().unwrap_or("").trim();
        Self::ALL.into_iter().find(|f| {
            f.media_type().eq_ignore_ascii_case(media)
                || (*f == ExportFormat::Bvh && media.eq_ignore_ascii_case("text/x-bvh"))
        })
    }

    /// Whether the writer needs to seek (MCAP writes its summary offsets at the end).
    pub fn needs_seek(self) -> bool {
        self == ExportFormat::Mcap
    }

    /// Writes `m` in this format. `name` is the take's name, recorded where the format has a
    /// place for one (TRC's file name, MCAP's metadata).
    pub fn write<W: Write + Seek>(self, w: W, m: &Motion, name: &str) -> formats::Result<()> {
        self.write_full(w, m, name, None, Vec::new())
    }

    /// [`ExportFormat::write`], with what MCAP can carry besides the motion: the motion's Laban
    /// score (the score JSON, on `/laban/score`) and the take's calibrated cameras.
    pub fn write_full<W: Write + Seek>(
        self,
        w: W,
        m: &Motion,
        name: &str,
        score: Option<serde_json::Value>,
        cameras: Vec<formats::calibration::Camera>,
    ) -> formats::Result<()> {
        let mut out = BufWriter::with_capacity(1 << 20, w);
        match self {
            ExportFormat::Json => formats::json::write(&mut out, m)?,
            ExportFormat::Bvh => formats::bvh::write(&mut out, m)?,
            ExportFormat::Trc => formats::trc::write(&mut out, m, name)?,
            ExportFormat::Mcap => {
                let mut opts = McapOptions::default();
                opts.metadata.insert("name".into(), name.to_owned());
                opts.score = score;
                opts.cameras = cameras;
                formats::mcap_export::write(&mut out, m, &opts)?;
            }
        }
        // Flushed here, not on drop, so that a failed write is reported.
        out.flush()?;
        Ok(())
    }
}

impl fmt::Display for ExportFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ExportFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let lower = s.to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|f| f.name() == lower)
            .ok_or_else(|| format!("unknown export format `{s}`; expected json, bvh, trc or mcap"))
    }
}

/// The take's camera record as the calibration model the MCAP writer draws (the inverse of the
/// calibration import's mapping: the record holds the camera's pose in the world).
pub fn camera_of(record: &store::model::CameraData) -> formats::calibration::Camera {
    use nalgebra::{Matrix3, Rotation3, Vector3};
    let r = &record.world_from_camera.rotation;
    let world_from_camera = Rotation3::from_matrix(&Matrix3::from_row_slice(r));
    let camera_from_world = world_from_camera.inverse();
    let centre = Vector3::from_row_slice(&record.world_from_camera.translation);
    formats::calibration::Camera {
        name: record.name.clone(),
        size: [record.width, record.height],
        k: Matrix3::from_row_slice(&record.intrinsics),
        distortion: record.distortion.clone(),
        fisheye: false,
        translation_m: -(camera_from_world * centre),
        camera_from_world,
    }
}

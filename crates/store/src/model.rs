//! The archive's records as data: what a client writes (`…Data`), how each field is stored
//! (the [`Column`] trait), and the rules that make a record valid.
//!
//! Validation lives here, beside the data, so that every way into the store (REST, admin
//! commands, importers) enforces the same rules.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use sqlx::Row;
use sqlx::any::AnyRow;
use utoipa::ToSchema;
use uuid::Uuid;

use crate::FieldError;
use crate::entity::{Entity, Reference, Val};

/// A point in time, stored as milliseconds since the Unix epoch and written as RFC 3339.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Timestamp(pub i64);

impl Serialize for Timestamp {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let nanos = i128::from(self.0) * 1_000_000;
        let t = time::OffsetDateTime::from_unix_timestamp_nanos(nanos)
            .map_err(serde::ser::Error::custom)?;
        let text = t
            .format(&time::format_description::well_known::Rfc3339)
            .map_err(serde::ser::Error::custom)?;
        s.serialize_str(&text)
    }
}

impl utoipa::PartialSchema for Timestamp {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        utoipa::openapi::ObjectBuilder::new()
            .schema_type(utoipa::openapi::schema::Type::String)
            .format(Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::DateTime,
            )))
            .into()
    }
}
impl ToSchema for Timestamp {}

/// How a field of a record is stored in one column. Implemented for the few shapes the
/// schema uses; structured values (matrices, id lists) are stored as JSON text.
pub trait Column: Sized {
    fn to_val(&self) -> Val;
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error>;
}

impl Column for String {
    fn to_val(&self) -> Val {
        Val::Text(Some(self.clone()))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        row.try_get(column)
    }
}

impl Column for Option<String> {
    fn to_val(&self) -> Val {
        Val::Text(self.clone())
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        row.try_get(column)
    }
}

impl Column for i64 {
    fn to_val(&self) -> Val {
        Val::Int(Some(*self))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        row.try_get(column)
    }
}

impl Column for Option<i64> {
    fn to_val(&self) -> Val {
        Val::Int(*self)
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        row.try_get(column)
    }
}

impl Column for u32 {
    fn to_val(&self) -> Val {
        Val::Int(Some(i64::from(*self)))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        let v: i64 = row.try_get(column)?;
        u32::try_from(v).map_err(|e| decode_error(column, e))
    }
}

impl Column for f64 {
    fn to_val(&self) -> Val {
        Val::Real(Some(*self))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        row.try_get(column)
    }
}

impl Column for Option<f64> {
    fn to_val(&self) -> Val {
        Val::Real(*self)
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        row.try_get(column)
    }
}

impl Column for bool {
    fn to_val(&self) -> Val {
        Val::Int(Some(i64::from(*self)))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        Ok(row.try_get::<i64, _>(column)? != 0)
    }
}

impl Column for Uuid {
    fn to_val(&self) -> Val {
        Val::Text(Some(self.to_string()))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        let s: String = row.try_get(column)?;
        Uuid::parse_str(&s).map_err(|e| decode_error(column, e))
    }
}

impl Column for Option<Uuid> {
    fn to_val(&self) -> Val {
        Val::Text(self.map(|u| u.to_string()))
    }
    fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
        let s: Option<String> = row.try_get(column)?;
        s.map(|s| Uuid::parse_str(&s).map_err(|e| decode_error(column, e)))
            .transpose()
    }
}

/// Stores any serde value as JSON text.
macro_rules! json_column {
    ($($t:ty),*) => {$(
        impl Column for $t {
            fn to_val(&self) -> Val {
                Val::Text(Some(serde_json::to_string(self).unwrap_or_default()))
            }
            fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
                let s: String = row.try_get(column)?;
                serde_json::from_str(&s).map_err(|e| decode_error(column, e))
            }
        }
    )*};
}
json_column!(Vec<Uuid>, Vec<f64>, Vec<String>, [f64; 9], RigidPose);

/// Stores a closed enum as its kebab-case text.
macro_rules! text_enum_column {
    ($($t:ty),*) => {$(
        impl Column for $t {
            fn to_val(&self) -> Val {
                Val::Text(Some(self.to_string()))
            }
            fn read(row: &AnyRow, column: &str) -> Result<Self, sqlx::Error> {
                let s: String = row.try_get(column)?;
                s.parse().map_err(|e: String| decode_error(column, e))
            }
        }
    )*};
}
text_enum_column!(DistortionModel, AssetKind);

fn decode_error(column: &str, e: impl fmt::Display) -> sqlx::Error {
    sqlx::Error::ColumnDecode {
        index: column.to_owned(),
        source: e.to_string().into(),
    }
}

/// Implements [`Entity`]'s column plumbing for a data struct: each listed field is stored in
/// the column of the same name.
macro_rules! columns {
    ($($field:ident),* $(,)?) => {
        const COLUMNS: &'static [&'static str] = &[$(stringify!($field)),*];
        fn values(&self) -> Vec<Val> {
            vec![$(Column::to_val(&self.$field)),*]
        }
        fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
            Ok(Self { $($field: Column::read(row, stringify!($field))?),* })
        }
    };
}

// ---------------------------------------------------------------------------------------
// Validation helpers

fn check_text(
    errors: &mut Vec<FieldError>,
    path: &str,
    value: &str,
    max_len: usize,
    required: bool,
) {
    if required && value.trim().is_empty() {
        errors.push(FieldError::new(path, "must not be empty"));
    }
    if value.len() > max_len {
        errors.push(FieldError::new(
            path,
            format!("must be at most {max_len} bytes"),
        ));
    }
    if value.chars().any(|c| c == '\0') {
        errors.push(FieldError::new(path, "must not contain NUL characters"));
    }
}

fn check_opt_text(
    errors: &mut Vec<FieldError>,
    path: &str,
    value: &Option<String>,
    max_len: usize,
) {
    if let Some(v) = value {
        check_text(errors, path, v, max_len, false);
    }
}

/// A calendar date `YYYY-MM-DD`.
fn check_date(errors: &mut Vec<FieldError>, path: &str, value: &Option<String>) {
    if let Some(v) = value {
        let format = time::macros::format_description!("[year]-[month]-[day]");
        if time::Date::parse(v, &format).is_err() {
            errors.push(FieldError::new(path, "must be a date written YYYY-MM-DD"));
        }
    }
}

/// Checks a name that a client gives a file or camera. Names are metadata only and never
/// become paths, but a name that looks like a path is almost always a client bug, so it is
/// refused with a clear message.
pub fn check_file_name(errors: &mut Vec<FieldError>, path: &str, name: &str) {
    if name.is_empty() || name.len() > 255 {
        errors.push(FieldError::new(path, "must be 1 to 255 bytes long"));
    } else if name.contains('\0') {
        errors.push(FieldError::new(path, "must not contain NUL bytes"));
    } else if name.contains('/') || name.contains('\\') {
        errors.push(FieldError::new(
            path,
            "must be a plain file name, without `/` or `\\`",
        ));
    } else if name == "." || name == ".." {
        errors.push(FieldError::new(path, "must not be `.` or `..`"));
    } else if name.chars().any(char::is_control) {
        errors.push(FieldError::new(path, "must not contain control characters"));
    }
}

const SHORT: usize = 500;
const LONG: usize = 20_000;

// ---------------------------------------------------------------------------------------
// Performers and works

/// A dancer, musician or other performer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PerformerData {
    pub name: String,
    #[serde(default)]
    pub birth_year: Option<i64>,
    #[serde(default)]
    pub notes: Option<String>,
}

impl Entity for PerformerData {
    const TABLE: &'static str = "performers";
    const NAME: &'static str = "performer";
    const TEXT_COLUMNS: &'static [&'static str] = &["name", "notes"];
    columns!(name, birth_year, notes);

    fn validate(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        check_text(&mut e, "/name", &self.name, SHORT, true);
        check_opt_text(&mut e, "/notes", &self.notes, LONG);
        if let Some(y) = self.birth_year
            && !(1000..=9999).contains(&y)
        {
            e.push(FieldError::new("/birth_year", "must be a four-digit year"));
        }
        e
    }
}

/// A choreographic work, with its tradition (e.g. "Yang Opera, Huaihua, Hunan") and genre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkData {
    pub title: String,
    #[serde(default)]
    pub choreographer: Option<String>,
    #[serde(default)]
    pub tradition: Option<String>,
    #[serde(default)]
    pub genre: Option<String>,
    #[serde(default)]
    pub notes: Option<String>,
}

impl Entity for WorkData {
    const TABLE: &'static str = "works";
    const NAME: &'static str = "work";
    const TEXT_COLUMNS: &'static [&'static str] =
        &["title", "choreographer", "tradition", "genre", "notes"];
    columns!(title, choreographer, tradition, genre, notes);

    fn validate(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        check_text(&mut e, "/title", &self.title, SHORT, true);
        check_opt_text(&mut e, "/choreographer", &self.choreographer, SHORT);
        check_opt_text(&mut e, "/tradition", &self.tradition, SHORT);
        check_opt_text(&mut e, "/genre", &self.genre, SHORT);
        check_opt_text(&mut e, "/notes", &self.notes, LONG);
        e
    }
}

// ---------------------------------------------------------------------------------------
// Sessions and takes

/// A recording session: when and where, who performed which work, and the rights attached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SessionData {
    pub title: String,
    /// Calendar date, `YYYY-MM-DD`.
    #[serde(default)]
    pub date: Option<String>,
    #[serde(default)]
    pub place: Option<String>,
    #[serde(default)]
    pub studio: Option<String>,
    #[serde(default)]
    pub notes: Option<String>,
    #[serde(default)]
    pub work_id: Option<Uuid>,
    #[serde(default)]
    pub performer_ids: Vec<Uuid>,
    /// Licence of the recordings, e.g. an SPDX id or "all rights reserved".
    #[serde(default)]
    pub licence: Option<String>,
    /// Whether the performers consented to the recording being archived.
    #[serde(default)]
    pub performer_consent: bool,
    /// The recordings must not be published before this date (`YYYY-MM-DD`).
    #[serde(default)]
    pub embargo_until: Option<String>,
}

impl Entity for SessionData {
    const TABLE: &'static str = "sessions";
    const NAME: &'static str = "session";
    const TEXT_COLUMNS: &'static [&'static str] = &["title", "place", "studio", "notes"];
    columns!(
        title,
        date,
        place,
        studio,
        notes,
        work_id,
        performer_ids,
        licence,
        performer_consent,
        embargo_until
    );

    fn validate(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        check_text(&mut e, "/title", &self.title, SHORT, true);
        check_date(&mut e, "/date", &self.date);
        check_date(&mut e, "/embargo_until", &self.embargo_until);
        check_opt_text(&mut e, "/place", &self.place, SHORT);
        check_opt_text(&mut e, "/studio", &self.studio, SHORT);
        check_opt_text(&mut e, "/notes", &self.notes, LONG);
        check_opt_text(&mut e, "/licence", &self.licence, SHORT);
        let mut seen = std::collections::HashSet::new();
        for (i, id) in self.performer_ids.iter().enumerate() {
            if !seen.insert(id) {
                e.push(FieldError::new(
                    format!("/performer_ids/{i}"),
                    "is listed twice",
                ));
            }
        }
        e
    }

    fn references(&self) -> Vec<Reference> {
        let mut r: Vec<Reference> = self
            .work_id
            .iter()
            .map(|id| Reference::new("/work_id", "works", *id))
            .collect();
        r.extend(
            self.performer_ids
                .iter()
                .enumerate()
                .map(|(i, id)| Reference::new(format!("/performer_ids/{i}"), "performers", *id)),
        );
        r
    }

    fn links(&self) -> Option<crate::entity::Links<'_>> {
        Some(crate::entity::Links {
            table: "session_performers",
            owner_column: "session_id",
            other_column: "performer_id",
            ids: &self.performer_ids,
        })
    }
}

/// One continuous recording within a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TakeData {
    pub session_id: Uuid,
    pub name: String,
    /// Frames per second of the take's common clock.
    #[serde(default)]
    pub fps: Option<f64>,
    #[serde(default)]
    pub frame_count: Option<i64>,
    /// SMPTE timecode of the first frame, `HH:MM:SS:FF` (or `HH:MM:SS;FF` for drop-frame).
    #[serde(default)]
    pub start_timecode: Option<String>,
    #[serde(default)]
    pub notes: Option<String>,
}

impl Entity for TakeData {
    const TABLE: &'static str = "takes";
    const NAME: &'static str = "take";
    const TEXT_COLUMNS: &'static [&'static str] = &["name", "notes"];
    columns!(session_id, name, fps, frame_count, start_timecode, notes);

    fn validate(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        check_text(&mut e, "/name", &self.name, SHORT, true);
        check_opt_text(&mut e, "/notes", &self.notes, LONG);
        if let Some(fps) = self.fps
            && !(fps.is_finite() && fps > 0.0 && fps <= 10_000.0)
        {
            e.push(FieldError::new(
                "/fps",
                "must be a positive number of frames per second (at most 10000)",
            ));
        }
        if let Some(n) = self.frame_count
            && n < 0
        {
            e.push(FieldError::new("/frame_count", "must not be negative"));
        }
        if let Some(tc) = &self.start_timecode
            && !is_timecode(tc)
        {
            e.push(FieldError::new(
                "/start_timecode",
                "must be a SMPTE timecode HH:MM:SS:FF",
            ));
        }
        e
    }

    fn references(&self) -> Vec<Reference> {
        vec![Reference::new("/session_id", "sessions", self.session_id)]
    }
}

fn is_timecode(tc: &str) -> bool {
    let b = tc.as_bytes();
    if b.len() != 11 || b[2] != b':' || b[5] != b':' || !(b[8] == b':' || b[8] == b';') {
        return false;
    }
    let field = |i: usize| -> Option<u32> {
        let s = tc.get(i..i + 2)?;
        if s.bytes().all(|c| c.is_ascii_digit()) {
            s.parse().ok()
        } else {
            None
        }
    };
    matches!((field(0), field(3), field(6), field(9)), (Some(h), Some(m), Some(s), Some(f)) if h < 24 && m < 60 && s < 60 && f < 120)
}

// ---------------------------------------------------------------------------------------
// Cameras

/// Lens distortion model of a camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// No distortion: `distortion` is empty.
    None,
    /// Brown–Conrady as in OpenCV: `distortion` = [k1, k2, p1, p2, k3].
    BrownConrady,
}

impl DistortionModel {
    fn coefficients(self) -> usize {
        match self {
            Self::None => 0,
            Self::BrownConrady => 5,
        }
    }
}

impl fmt::Display for DistortionModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::None => "none",
            Self::BrownConrady => "brown_conrady",
        })
    }
}

impl FromStr for DistortionModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "brown_conrady" => Ok(Self::BrownConrady),
            other => Err(format!("unknown distortion model `{other}`")),
        }
    }
}

/// A rigid transform: `p_world = rotation · p_camera + translation` (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RigidPose {
    /// 3×3 rotation matrix, row-major.
    pub rotation: [f64; 9],
    /// Translation in metres.
    pub translation: [f64; 3],
}

/// A calibrated camera of a take (OpenCV conventions: pixel centres at integer
/// coordinates, +x right, +y down, +z forward).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraData {
    pub take_id: Uuid,
    pub name: String,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Intrinsic matrix K, row-major: [fx, s, cx, 0, fy, cy, 0, 0, 1].
    pub intrinsics: [f64; 9],
    pub distortion_model: DistortionModel,
    #[serde(default)]
    pub distortion: Vec<f64>,
    /// Pose of the camera in the world frame.
    pub world_from_camera: RigidPose,
}

impl Entity for CameraData {
    const TABLE: &'static str = "cameras";
    const NAME: &'static str = "camera";
    const TEXT_COLUMNS: &'static [&'static str] = &["name"];
    columns!(
        take_id,
        name,
        width,
        height,
        intrinsics,
        distortion_model,
        distortion,
        world_from_camera
    );

    fn validate(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        check_text(&mut e, "/name", &self.name, SHORT, true);
        if self.width == 0 || self.width > 100_000 {
            e.push(FieldError::new(
                "/width",
                "must be between 1 and 100000 pixels",
            ));
        }
        if self.height == 0 || self.height > 100_000 {
            e.push(FieldError::new(
                "/height",
                "must be between 1 and 100000 pixels",
            ));
        }
        // serde_json cannot produce NaN or infinities, but other callers (importers) can.
        let k = &self.intrinsics;
        for (i, v) in k.iter().enumerate() {
            if !v.is_finite() {
                e.push(FieldError::new(
                    format!("/intrinsics/{i}"),
                    "must be a finite number",
                ));
            }
        }
        if k[0].is_nan() || k[0] <= 0.0 {
            e.push(FieldError::new(
                "/intrinsics/0",
                "focal length fx must be positive",
            ));
        }
        if k[4].is_nan() || k[4] <= 0.0 {
            e.push(FieldError::new(
                "/intrinsics/4",
                "focal length fy must be positive",
            ));
        }
        if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            e.push(FieldError::new(
                "/intrinsics",
                "last row must be [0, 0, 1] and K[1][0] must be 0",
            ));
        }
        let want = self.distortion_model.coefficients();
        if self.distortion.len() != want {
            e.push(FieldError::new(
                "/distortion",
                format!(
                    "model {} takes {want} coefficients, got {}",
                    self.distortion_model,
                    self.distortion.len()
                ),
            ));
        }
        for (i, v) in self.distortion.iter().enumerate() {
            if !v.is_finite() {
                e.push(FieldError::new(
                    format!("/distortion/{i}"),
                    "must be a finite number",
                ));
            }
        }
        let pose = &self.world_from_camera;
        if pose
            .rotation
            .iter()
            .chain(&pose.translation)
            .any(|v| !v.is_finite())
        {
            e.push(FieldError::new(
                "/world_from_camera",
                "must contain finite numbers only",
            ));
        } else if let Some(why) = rotation_problem(&pose.rotation) {
            e.push(FieldError::new("/world_from_camera/rotation", why));
        }
        e
    }

    fn references(&self) -> Vec<Reference> {
        vec![Reference::new("/take_id", "takes", self.take_id)]
    }

    fn unique_violation_message(&self) -> String {
        format!(
            "take {} already has a camera named `{}`",
            self.take_id, self.name
        )
    }
}

/// Why a row-major 3×3 matrix is not a rotation, if it is not: R·Rᵀ must be the identity
/// and det R = +1, each within 1e-6 (calibration files print about 8 significant digits).
fn rotation_problem(r: &[f64; 9]) -> Option<String> {
    const TOL: f64 = 1e-6;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[3 * i + k] * r[3 * j + k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > TOL {
                return Some(format!(
                    "is not orthonormal: row {i} · row {j} = {dot}, expected {want}"
                ));
            }
        }
    }
    let det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6])
        + r[2] * (r[3] * r[7] - r[4] * r[6]);
    if (det - 1.0).abs() > TOL {
        return Some(format!(
            "has determinant {det}; a rotation has determinant +1"
        ));
    }
    None
}

// ---------------------------------------------------------------------------------------
// Assets

/// What an asset holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum AssetKind {
    Video,
    ImageSequence,
    Mocap,
    Keypoints,
    Calibration,
    Other,
}

impl fmt::Display for AssetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Video => "video",
            Self::ImageSequence => "image-sequence",
            Self::Mocap => "mocap",
            Self::Keypoints => "keypoints",
            Self::Calibration => "calibration",
            Self::Other => "other",
        })
    }
}

impl FromStr for AssetKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "video" => Ok(Self::Video),
            "image-sequence" => Ok(Self::ImageSequence),
            "mocap" => Ok(Self::Mocap),
            "keypoints" => Ok(Self::Keypoints),
            "calibration" => Ok(Self::Calibration),
            "other" => Ok(Self::Other),
            other => Err(format!(
                "unknown asset kind `{other}`: expected video, image-sequence, mocap, keypoints, calibration or other"
            )),
        }
    }
}

/// A stored file of a take: a video, image sequence archive, mocap file, keypoints,
/// calibration… Its bytes are the blob `sha256`; `name` is unique within the take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AssetData {
    pub take_id: Uuid,
    #[serde(default)]
    pub camera_id: Option<Uuid>,
    pub kind: AssetKind,
    /// Name of the asset within its take (a plain file name; never used as a path).
    pub name: String,
    /// SHA-256 of the content, lowercase hex.
    pub sha256: String,
    pub media_type: String,
    /// Size in bytes.
    pub size: i64,
    /// The file name the client uploaded it under, kept as metadata only.
    #[serde(default)]
    pub original_name: Option<String>,
}

impl Entity for AssetData {
    const TABLE: &'static str = "assets";
    const NAME: &'static str = "asset";
    const TEXT_COLUMNS: &'static [&'static str] = &["name", "original_name", "media_type"];
    columns!(
        take_id,
        camera_id,
        kind,
        name,
        sha256,
        media_type,
        size,
        original_name
    );

    fn validate(&self) -> Vec<FieldError> {
        let mut e = Vec::new();
        check_file_name(&mut e, "/name", &self.name);
        if let Some(o) = &self.original_name {
            check_text(&mut e, "/original_name", o, 1024, false);
        }
        if self.sha256.len() != 64
            || !self
                .sha256
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        {
            e.push(FieldError::new(
                "/sha256",
                "must be 64 lowercase hex digits",
            ));
        }
        if self.size < 0 {
            e.push(FieldError::new("/size", "must not be negative"));
        }
        if !is_media_type(&self.media_type) {
            e.push(FieldError::new(
                "/media_type",
                "must be a media type such as video/mp4",
            ));
        }
        e
    }

    fn references(&self) -> Vec<Reference> {
        let mut r = vec![Reference::new("/take_id", "takes", self.take_id)];
        r.extend(
            self.camera_id.map(|c| {
                Reference::new("/camera_id", "cameras", c).within("take_id", self.take_id)
            }),
        );
        r
    }

    fn check_update(old: &Self, new: &Self) -> Vec<FieldError> {
        let mut e = Vec::new();
        if old.sha256 != new.sha256 || old.size != new.size {
            e.push(FieldError::new(
                "/sha256",
                "an asset's content cannot change; upload a new asset instead",
            ));
        }
        if old.take_id != new.take_id {
            e.push(FieldError::new(
                "/take_id",
                "an asset cannot move to another take",
            ));
        }
        e
    }

    fn unique_violation_message(&self) -> String {
        format!(
            "take {} already has an asset named `{}`",
            self.take_id, self.name
        )
    }
}

/// `type/subtype` with RFC 6838 restricted-name characters, optional parameters ignored.
pub fn is_media_type(s: &str) -> bool {
    let essence = s.split(';').next().unwrap_or("").trim();
    let ok = |p: &str| {
        !p.is_empty()
            && p.len() <= 127
            && p.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"!#$&-^_.+".contains(&b))
    };
    matches!(essence.split_once('/'), Some((t, sub)) if ok(t) && ok(sub))
}

/// One line of the audit log.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct AuditEntry {
    pub seq: i64,
    pub at: Timestamp,
    /// Token id, or `cli` for admin commands.
    pub actor: String,
    pub action: String,
    pub entity: String,
    pub entity_id: String,
}

/// A motion of a take: joints over time, made by an import job from a mocap asset (later also
/// by pose estimation). The motion itself is the Orchesis motion JSON in blob `sha256`; this
/// record describes it. Only jobs create motions, so there is no validation for clients here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MotionInfo {
    pub take_id: Uuid,
    /// The asset it was imported from, if any (and while that asset exists).
    #[serde(default)]
    pub asset_id: Option<Uuid>,
    /// The asset's name, or what the motion was made by.
    pub name: String,
    /// The source format (`bvh`, `c3d`, `trc`, `kinect-csv`, `json`).
    pub format: String,
    /// `channels` (joint rotations, as BVH) or `positions` (markers or keypoints).
    pub data_kind: String,
    pub fps: f64,
    pub frame_count: i64,
    pub joint_count: i64,
    pub duration_ms: i64,
    /// SHA-256 of the motion JSON blob.
    pub sha256: String,
    /// Size of the motion JSON, bytes.
    pub size: i64,
    /// Non-fatal problems the reader reported.
    pub warnings: Vec<String>,
    /// Result key of the job that made it: a re-run replaces this record, never adds one.
    pub source_key: String,
    /// SHA-256 of the motion's Labanotation score (score JSON blob), once a notate job made it.
    #[serde(default)]
    pub score_sha256: Option<String>,
}

impl Entity for MotionInfo {
    const TABLE: &'static str = "motions";
    const NAME: &'static str = "motion";
    const TEXT_COLUMNS: &'static [&'static str] = &["name", "format"];
    columns!(
        take_id,
        asset_id,
        name,
        format,
        data_kind,
        fps,
        frame_count,
        joint_count,
        duration_ms,
        sha256,
        size,
        warnings,
        source_key,
        score_sha256
    );

    fn references(&self) -> Vec<Reference> {
        let mut r = vec![Reference::new("/take_id", "takes", self.take_id)];
        r.extend(
            self.asset_id
                .map(|a| Reference::new("/asset_id", "assets", a).within("take_id", self.take_id)),
        );
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timecodes() {
        assert!(is_timecode("10:00:00:00"));
        assert!(is_timecode("01:02:03;29"));
        assert!(!is_timecode("24:00:00:00"));
        assert!(!is_timecode("1:00:00:00"));
        assert!(!is_timecode("10:00:00"));
    }

    #[test]
    fn file_names() {
        for bad in ["", "../x", "/etc/passwd", "a\0b", "..", "a\\b", "x\ny"] {
            let mut e = Vec::new();
            check_file_name(&mut e, "/name", bad);
            assert_eq!(e.len(), 1, "{bad:?} should be refused");
        }
        let mut e = Vec::new();
        check_file_name(&mut e, "/name", "cam01 take 3.mp4");
        assert!(e.is_empty());
    }

    #[test]
    fn rotations() {
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(rotation_problem(&id).is_none());
        let c = std::f64::consts::FRAC_1_SQRT_2;
        assert!(rotation_problem(&[c, -c, 0.0, c, c, 0.0, 0.0, 0.0, 1.0]).is_none());
        // A reflection is orthonormal but not a rotation.
        assert!(rotation_problem(&[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).is_some());
        assert!(rotation_problem(&[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).is_some());
    }

    #[test]
    fn media_types() {
        assert!(is_media_type("video/mp4"));
        assert!(is_media_type("application/octet-stream; charset=binary"));
        assert!(!is_media_type("video"));
        assert!(!is_media_type("video/"));
        assert!(!is_media_type("vi deo/mp4"));
    }
}

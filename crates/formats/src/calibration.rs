//! Camera calibration files: Pose2Sim TOML (`[cam_NN]` sections), OpenCV FileStorage JSON or
//! YAML (`camera_matrix`, `dist_coeffs`, `R` or `rvec`, `T` or `tvec`) and Qualisys QTM `.qca`
//! XML (see [`read_qualisys_qca`] for how its conventions are mapped).
//!
//! Conventions (all formats, stated once): extrinsics map world to camera, `p_camera = R · p_world + t`
//! (OpenCV's `rvec`/`tvec`), with `rotation` a Rodrigues vector in radians and `translation` in metres.
//! The camera frame is OpenCV's: +x right, +y down, +z forward (the Foxglove camera frame too). Pixel
//! coordinates have their origin at the top-left corner, with integer coordinates at pixel centres.

use std::io::Read;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Deserialize;

use crate::{Error, Result};

/// A calibrated pinhole camera with distortion.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Camera name.
    pub name: String,
    /// Image width and height, pixels.
    pub size: [u32; 2],
    /// Intrinsic matrix K (fx, 0, cx; 0, fy, cy; 0, 0, 1), pixels.
    pub k: Matrix3<f64>,
    /// Distortion coefficients in OpenCV order (k1, k2, p1, p2[, k3 …]); fisheye: k1..k4.
    pub distortion: Vec<f64>,
    /// Whether the distortion is the fisheye (Kannala–Brandt) model.
    pub fisheye: bool,
    /// Rotation taking world vectors into the camera frame.
    pub camera_from_world: Rotation3<f64>,
    /// Translation of the world→camera transform, metres.
    pub translation_m: Vector3<f64>,
}

impl Camera {
    /// The camera centre in world coordinates, metres: `−Rᵀ t`.
    pub fn centre_world(&self) -> Vector3<f64> {
        -(self.camera_from_world.inverse() * self.translation_m)
    }

    /// Projects a world point (metres) to pixels, ignoring distortion. `None` behind the camera.
    pub fn project_undistorted(&self, p_world: &Vector3<f64>) -> Option<[f64; 2]> {
        let p = self.camera_from_world * p_world + self.translation_m;
        if p.z <= 0.0 {
            return None;
        }
        let h = self.k * (p / p.z);
        Some([h.x, h.y])
    }
}

fn err(format: &'static str, msg: impl Into<String>) -> Error {
    Error::Syntax {
        format,
        line: 0,
        expected: msg.into(),
        found: "something else".into(),
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Reads a Pose2Sim calibration TOML: every table with a `matrix` key is a camera, in file order.
pub fn read_pose2sim_toml<R: Read>(mut r: R) -> Result<Vec<Camera>> {
    const F: &str = "Pose2Sim TOML";
    let mut text = String::new();
    (&mut r).take(16 << 20).read_to_string(&mut text)?;
    #[derive(Deserialize)]
    struct Cam {
        name: Option<String>,
        size: [f64; 2],
        matrix: [[f64; 3]; 3],
        distortions: Vec<f64>,
        rotation: [f64; 3],
        translation: [f64; 3],
        #[serde(default)]
        fisheye: bool,
    }
    let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        let line = e.span().map_or(0, |s| {
            text[..s.start.min(text.len())].matches('\n').count() + 1
        });
        Error::Syntax {
            format: F,
            line,
            expected: "valid TOML".into(),
            found: e.message().to_owned(),
        }
    })?;
    let mut cams = Vec::new();
    for (key, value) in doc {
        let toml::Value::Table(t) = value else {
            continue;
        };
        if !t.contains_key("matrix") {
            continue; // [metadata] and similar
        }
        let c: Cam = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| err(F, format!("[{key}]: {}", e.message())))?;
        let flat: Vec<f64> = c
            .matrix
            .iter()
            .flatten()
            .copied()
            .chain(c.rotation)
            .chain(c.translation)
            .chain(c.size)
            .collect();
        if !finite(&flat)
            || !finite(&c.distortions)
            || c.size.iter().any(|&s| !(1.0..=1e6).contains(&s))
        {
            return Err(err(
                F,
                format!("[{key}]: finite numbers and a positive size"),
            ));
        }
        cams.push(Camera {
            name: c.name.unwrap_or_else(|| key.clone()),
            size: [c.size[0] as u32, c.size[1] as u32],
            k: Matrix3::from_row_slice(&c.matrix.concat()),
            distortion: c.distortions,
            fisheye: c.fisheye,
            camera_from_world: Rotation3::from_scaled_axis(Vector3::from(c.rotation)),
            translation_m: Vector3::from(c.translation),
        });
    }
    Ok(cams)
}

/// Writes cameras as Pose2Sim TOML.
pub fn write_pose2sim_toml(cams: &[Camera]) -> String {
    use std::fmt::Write as _;
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut s = String::new();
    for (i, c) in cams.iter().enumerate() {
        let rows: Vec<String> = (0..3)
            .map(|r| format!("[{}]", list(&[c.k[(r, 0)], c.k[(r, 1)], c.k[(r, 2)]])))
            .collect();
        // Through a quaternion: `Rotation3::scaled_axis` reads the axis off `R − Rᵀ`, which
        // vanishes at a half turn, and gives a zero vector for a camera on the far side of a ring.
        let rv = nalgebra::UnitQuaternion::from_rotation_matrix(&c.camera_from_world).scaled_axis();
        let _ = writeln!(s, "[cam_{:02}]", i + 1);
        let _ = writeln!(s, "name = {:?}", c.name);
        let _ = writeln!(
            s,
            "size = [{}]",
            list(&[f64::from(c.size[0]), f64::from(c.size[1])])
        );
        let _ = writeln!(s, "matrix = [{}]", rows.join(", "));
        let _ = writeln!(s, "distortions = [{}]", list(&c.distortion));
        let _ = writeln!(s, "rotation = [{}]", list(rv.as_slice()));
        let _ = writeln!(s, "translation = [{}]", list(c.translation_m.as_slice()));
        let _ = writeln!(s, "fisheye = {}\n", c.fisheye);
    }
    s.push_str("[metadata]\nadjusted = false\nerror = 0.0\n");
    s
}

/// Reads one camera from OpenCV FileStorage JSON (`cv::FileStorage` with a `.json` name).
pub fn read_opencv_json<R: Read>(r: R, name: &str) -> Result<Camera> {
    let v: serde_json::Value = serde_json::from_reader(std::io::BufReader::new(r))?;
    camera_from_opencv(&v, name, "OpenCV JSON")
}

/// Reads one camera from OpenCV FileStorage YAML (`%YAML:1.0`, `!!opencv-matrix` nodes with
/// `rows`, `cols`, `dt`, `data`; flat top-level scalars). Only this subset of YAML is understood.
pub fn read_opencv_yaml<R: Read>(mut r: R, name: &str) -> Result<Camera> {
    const F: &str = "OpenCV YAML";
    let mut text = String::new();
    (&mut r).take(16 << 20).read_to_string(&mut text)?;
    let mut root = serde_json::Map::new();
    let mut current: Option<(String, serde_json::Map<String, serde_json::Value>)> = None;
    let mut pending_data: Option<String> = None;
    let flush =
        |root: &mut serde_json::Map<String, serde_json::Value>,
         cur: &mut Option<(String, serde_json::Map<String, serde_json::Value>)>| {
            if let Some((k, m)) = cur.take() {
                root.insert(k, serde_json::Value::Object(m));
            }
        };
    let parse_list = |line: usize, list: &str| -> Result<serde_json::Value> {
        let inner = list.trim().trim_start_matches('[').trim_end_matches(']');
        let nums: Option<Vec<serde_json::Value>> = inner
            .split(',')
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .map(|t| crate::num::parse_f64(t.as_bytes()).map(serde_json::Value::from))
            .collect();
        nums.map(serde_json::Value::Array)
            .ok_or_else(|| Error::syntax(F, line, "a list of finite numbers", list))
    };
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        if let Some(acc) = pending_data.as_mut() {
            acc.push_str(raw);
            if raw.contains(']') {
                let list = parse_list(line_no, acc)?;
                if let Some((_, m)) = current.as_mut() {
                    m.insert("data".into(), list);
                }
                pending_data = None;
            }
            continue;
        }
        let line = raw.trim_end();
        if line.trim().is_empty()
            || line.starts_with('%')
            || line.trim() == "---"
            || line.trim().starts_with('#')
        {
            continue;
        }
        let indented = line.starts_with([' ', '\t']);
        let Some((key, value)) = line.trim().split_once(':') else {
            return Err(Error::syntax(F, line_no, "`key: value`", line));
        };
        let (key, value) = (key.trim().to_owned(), value.trim());
        if indented && current.is_some() {
            if key == "data" {
                if value.contains(']') {
                    let list = parse_list(line_no, value)?;
                    if let Some((_, m)) = current.as_mut() {
                        m.insert("data".into(), list);
                    }
                } else {
                    pending_data = Some(value.to_owned());
                }
            } else if let Some((_, m)) = current.as_mut() {
                let v = value
                    .parse::<u64>()
                    .map(serde_json::Value::from)
                    .unwrap_or_else(|_| value.into());
                m.insert(key, v);
            }
            continue;
        }
        flush(&mut root, &mut current);
        if value.starts_with("!!opencv-matrix") {
            current = Some((key, serde_json::Map::new()));
        } else if value.starts_with('[') {
            root.insert(key, parse_list(line_no, value)?);
        } else {
            let v = crate::num::parse_f64(value.as_bytes())
                .map(|x| {
                    if x.fract() == 0.0 && x >= 0.0 {
                        serde_json::Value::from(x as u64)
                    } else {
                        x.into()
                    }
                })
                .unwrap_or_else(|| value.trim_matches('"').into());
            root.insert(key, v);
        }
    }
    if pending_data.is_some() {
        return Err(Error::syntax(
            F,
            text.lines().count(),
            "`]` closing the data list",
            "",
        ));
    }
    flush(&mut root, &mut current);
    camera_from_opencv(&serde_json::Value::Object(root), name, F)
}

/// Builds a camera from the FileStorage tree (JSON, or YAML converted to the same shape).
fn camera_from_opencv(v: &serde_json::Value, name: &str, f: &'static str) -> Result<Camera> {
    let mat = |keys: &[&str]| -> Option<(usize, usize, Vec<f64>)> {
        let m = keys.iter().find_map(|k| v.get(*k))?;
        let data: Vec<f64> = m
            .get("data")?
            .as_array()?
            .iter()
            .map(serde_json::Value::as_f64)
            .collect::<Option<_>>()?;
        let rows = m
            .get("rows")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(data.len() as u64) as usize;
        let cols = m
            .get("cols")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(1) as usize;
        (rows.checked_mul(cols) == Some(data.len()) && finite(&data)).then_some((rows, cols, data))
    };
    let Some((3, 3, k)) = mat(&["camera_matrix", "K", "cameraMatrix"]) else {
        return Err(err(f, "a 3×3 `camera_matrix`"));
    };
    let distortion = mat(&["dist_coeffs", "distortion_coefficients", "D", "distCoeffs"])
        .map(|m| m.2)
        .unwrap_or_default();
    let rot = match (mat(&["R"]), mat(&["rvec", "r"])) {
        (Some((3, 3, r)), _) => Rotation3::from_matrix(&Matrix3::from_row_slice(&r)),
        (_, Some((_, _, r))) if r.len() == 3 => {
            Rotation3::from_scaled_axis(Vector3::new(r[0], r[1], r[2]))
        }
        (None, None) => Rotation3::identity(),
        _ => return Err(err(f, "`R` as 3×3 or `rvec` with 3 values")),
    };
    let t = match mat(&["T", "tvec", "t"]) {
        Some((_, _, t)) if t.len() == 3 => Vector3::new(t[0], t[1], t[2]),
        None => Vector3::zeros(),
        _ => return Err(err(f, "`T` with 3 values")),
    };
    let w = v
        .get("image_width")
        .and_then(serde_json::Value::as_u64)
        .unwrap_or(0) as u32;
    let h = v
        .get("image_height")
        .and_then(serde_json::Value::as_u64)
        .unwrap_or(0) as u32;
    Ok(Camera {
        name: name.into(),
        size: [w, h],
        k: Matrix3::from_row_slice(&k),
        distortion,
        fisheye: false,
        camera_from_world: rot,
        translation_m: t,
    })
}

/// Reads a calibration file in any supported format, chosen by `file_name`'s extension
/// (`.toml` Pose2Sim, `.qca`/`.qca.txt`/`.xml` Qualisys, `.json`/`.yml`/`.yaml` OpenCV) or else by
/// its first bytes. A single-camera OpenCV file names its camera after the file's stem.
pub fn read_any<R: Read>(mut r: R, file_name: &str) -> Result<Vec<Camera>> {
    let mut bytes = Vec::new();
    (&mut r).take(16 << 20).read_to_end(&mut bytes)?;
    let lower = file_name.to_ascii_lowercase();
    let stem = file_name
        .split('.')
        .next()
        .filter(|s| !s.is_empty())
        .unwrap_or("camera");
    let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes);
    let head = text.trim_ascii_start();
    if lower.ends_with(".toml") {
        read_pose2sim_toml(text)
    } else if lower.ends_with(".qca") || lower.ends_with(".qca.txt") || lower.ends_with(".xml") {
        read_qualisys_qca(text)
    } else if lower.ends_with(".json") {
        read_opencv_json(text, stem).map(|c| vec![c])
    } else if lower.ends_with(".yml") || lower.ends_with(".yaml") {
        read_opencv_yaml(text, stem).map(|c| vec![c])
    } else if head.starts_with(b"<") {
        read_qualisys_qca(text)
    } else if head.starts_with(b"%YAML") {
        read_opencv_yaml(text, stem).map(|c| vec![c])
    } else if head.starts_with(b"{") {
        read_opencv_json(text, stem).map(|c| vec![c])
    } else if head.starts_with(b"[") {
        read_pose2sim_toml(text)
    } else {
        Err(Error::UnknownFormat(format!(
            "`{file_name}` is not a calibration Orchesis reads (Pose2Sim TOML, OpenCV JSON or YAML, \
             Qualisys .qca) by its name or first bytes"
        )))
    }
}

/// Reads a Qualisys QTM calibration (`.qca`, `.qca.txt`): XML with `calibration/cameras/camera`
/// elements, each holding `fov_video`, `intrinsic` and `transform`. Only cameras with a `transform`
/// and an `intrinsic` element are returned, in file order, named by their `serial`.
///
/// QTM's conventions and how they are mapped (the same mapping as Pose2Sim's `calib_qca_to_toml`):
/// - `transform` gives the camera *position* `x, y, z` in millimetres in the QTM world (Z up, which is
///   also the Orchesis world), and a rotation `r11 … r33` whose row-major matrix `M` takes world
///   vectors into QTM's camera frame.
/// - QTM's camera frame looks along −z with +y up; OpenCV's looks along +z with +y down, a half
///   turn about x: `camera_from_world = Rx(π) · M`, `t = −camera_from_world · position`.
/// - `intrinsic` values are in sub-pixel units of 1/64 pixel of the full sensor: `fx =
///   focalLengthU / 64`, `cx = centerPointU / 64 − fov_video.left` (likewise v/top), and the
///   radial/tangential coefficients are scaled the same way as Pose2Sim does.
/// - Image size is `right − left + 1` by `bottom − top + 1` of `fov_video`.
pub fn read_qualisys_qca<R: Read>(mut r: R) -> Result<Vec<Camera>> {
    fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
        n.children().find(|c| c.has_tag_name(tag))
    }
    const F: &str = "Qualisys QCA";
    let mut text = String::new();
    (&mut r).take(16 << 20).read_to_string(&mut text)?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| {
        let pos = e.pos();
        Error::syntax(F, pos.row as usize, "well-formed XML", e.to_string())
    })?;
    let line_of = |n: roxmltree::Node<'_, '_>| doc.text_pos_at(n.range().start).row as usize;
    let num = |n: roxmltree::Node<'_, '_>, attr: &str| -> Result<f64> {
        let raw = n.attribute(attr).ok_or_else(|| {
            Error::syntax(
                F,
                line_of(n),
                format!("attribute `{attr}` on <{}>", n.tag_name().name()),
                "no such attribute",
            )
        })?;
        crate::num::parse_f64(raw.trim().as_bytes()).ok_or_else(|| {
            Error::syntax(F, line_of(n), format!("a finite number in `{attr}`"), raw)
        })
    };
    let mut cams = Vec::new();
    let cameras = doc.descendants().filter(|n| {
        n.has_tag_name("camera") && n.parent().is_some_and(|p| p.has_tag_name("cameras"))
    });
    for cam in cameras {
        let (Some(intr), Some(tf)) = (child(cam, "intrinsic"), child(cam, "transform")) else {
            continue;
        };
        let name = cam.attribute("serial").unwrap_or("").trim().to_owned();
        let name = if name.is_empty() {
            format!("cam_{:02}", cams.len() + 1)
        } else {
            name
        };
        let (left, top, size) = match child(cam, "fov_video") {
            Some(fov) => {
                let (l, r, t, b) = (
                    num(fov, "left")?,
                    num(fov, "right")?,
                    num(fov, "top")?,
                    num(fov, "bottom")?,
                );
                if r < l || b < t || r - l >= 65_536.0 || b - t >= 65_536.0 {
                    return Err(Error::syntax(
                        F,
                        line_of(fov),
                        "a field of view with left ≤ right and top ≤ bottom",
                        format!("left {l}, right {r}, top {t}, bottom {b}"),
                    ));
                }
                (l, t, [(r - l + 1.0) as u32, (b - t + 1.0) as u32])
            }
            None => (0.0, 0.0, [0, 0]),
        };
        const SUB: f64 = 64.0;
        let fx = num(intr, "focalLengthU")? / SUB;
        let fy = num(intr, "focalLengthV")? / SUB;
        let cx = num(intr, "centerPointU")? / SUB - left;
        let cy = num(intr, "centerPointV")? / SUB - top;
        if fx <= 0.0 || fy <= 0.0 {
            return Err(Error::syntax(
                F,
                line_of(intr),
                "positive focal lengths",
                format!("{fx}, {fy}"),
            ));
        }
        let mut distortion = Vec::with_capacity(4);
        for a in [
            "radialDistortion1",
            "radialDistortion2",
            "tangentalDistortion1",
            "tangentalDistortion2",
        ] {
            distortion.push(if intr.attribute(a).is_some() {
                num(intr, a)? / SUB
            } else {
                0.0
            });
        }
        let mut m = [0.0; 9];
        for (i, slot) in m.iter_mut().enumerate() {
            *slot = num(tf, &format!("r{}{}", i / 3 + 1, i % 3 + 1))?;
        }
        let m = Matrix3::from_row_slice(&m);
        // A calibration's rotation must be orthonormal; renormalise tiny rounding, refuse the rest.
        if (m * m.transpose() - Matrix3::identity()).norm() > 1e-3 {
            return Err(Error::syntax(
                F,
                line_of(tf),
                "an orthonormal rotation r11 … r33",
                "a matrix that is not a rotation",
            ));
        }
        let position: Vector3<f64> =
            Vector3::new(num(tf, "x")?, num(tf, "y")?, num(tf, "z")?) / 1000.0;
        let flip = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let camera_from_world = flip * Rotation3::from_matrix(&m);
        let translation_m: Vector3<f64> = -(camera_from_world * position);
        cams.push(Camera {
            name,
            size,
            k: Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0),
            distortion,
            fisheye: false,
            camera_from_world,
            translation_m,
        });
    }
    if cams.is_empty() {
        return Err(Error::syntax(
            F,
            1,
            "at least one <camera> with <intrinsic> and <transform> under <cameras>",
            "none",
        ));
    }
    Ok(cams)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOML: &str = "[cam_01]\nname = \"cam_01\"\nsize = [ 1920.0, 1080.0,]\nmatrix = [ [ 1000.0, 0.0, 960.0,], [ 0.0, 1000.0, 540.0,], [ 0.0, 0.0, 1.0,],]\ndistortions = [ -0.1, 0.01, 0.0, 0.0,]\nrotation = [ 0.0, 1.5707963267948966, 0.0,]\ntranslation = [ 0.5, 0.2, 3.0,]\nfisheye = false\n\n[cam_02]\nname = \"side\"\nsize = [ 640.0, 480.0,]\nmatrix = [ [ 500.0, 0.0, 320.0,], [ 0.0, 500.0, 240.0,], [ 0.0, 0.0, 1.0,],]\ndistortions = [ 0.0, 0.0, 0.0, 0.0,]\nrotation = [ 0.0, 0.0, 0.0,]\ntranslation = [ 0.0, 0.0, 2.0,]\nfisheye = false\n\n[metadata]\nadjusted = false\nerror = 0.0\n";

    #[test]
    fn pose2sim_toml_reads_and_round_trips() {
        let cams = read_pose2sim_toml(TOML.as_bytes()).unwrap();
        assert_eq!(cams.len(), 2);
        assert_eq!(cams[1].name, "side");
        assert_eq!(cams[0].size, [1920, 1080]);
        // World→camera: the world origin sits at t in camera coordinates, projecting to cx + fx·tx/tz.
        let px = cams[1].project_undistorted(&Vector3::zeros()).unwrap();
        assert_eq!(px, [320.0, 240.0]);
        assert!((cams[1].centre_world() - Vector3::new(0.0, 0.0, -2.0)).norm() < 1e-12);
        let back = read_pose2sim_toml(write_pose2sim_toml(&cams).as_bytes()).unwrap();
        for (a, b) in cams.iter().zip(&back) {
            assert!(
                (a.k - b.k).norm() < 1e-12 && (a.translation_m - b.translation_m).norm() < 1e-12
            );
            assert!(a.camera_from_world.angle_to(&b.camera_from_world) < 1e-12);
        }
    }

    #[test]
    fn half_turn_rotations_survive_the_toml_round_trip() {
        // A camera on the far side of a ring is a half turn from one on the near side: the
        // rotation-vector conversion must not collapse it to the identity.
        for axis in [
            Vector3::x(),
            Vector3::new(0.0, 0.6, 0.8),
            Vector3::new(1.0, 1.0, 1.0),
        ] {
            for angle in [std::f64::consts::PI, std::f64::consts::PI - 1e-9, 3.0] {
                let mut cams = read_pose2sim_toml(TOML.as_bytes()).unwrap();
                cams[0].camera_from_world =
                    Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
                let back = read_pose2sim_toml(write_pose2sim_toml(&cams).as_bytes()).unwrap();
                let err = (cams[0].camera_from_world.matrix() - back[0].camera_from_world.matrix())
                    .norm();
                assert!(err < 1e-9, "axis {axis:?} angle {angle}: off by {err} rad");
            }
        }
    }

    #[test]
    fn bad_toml_names_line() {
        let e = read_pose2sim_toml("[cam_01]\nmatrix = [1, 2\n".as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line"), "{e}");
        let e = read_pose2sim_toml("[cam_01]\nmatrix = 3\n".as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("cam_01"), "{e}");
    }

    #[test]
    fn opencv_yaml_multiline_data() {
        let doc = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5.0e+02, 0., 3.2e+02, 0.,\n       5.0e+02, 2.4e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\nR: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 0., 2. ]\n";
        let c = read_opencv_yaml(doc.as_bytes(), "cam").unwrap();
        assert_eq!(c.size, [640, 480]);
        assert_eq!(c.distortion, vec![-0.1, 0.01, 0.0, 0.0, 0.0]);
        assert_eq!(
            c.project_undistorted(&Vector3::new(0.2, 0.0, 0.0)).unwrap(),
            [370.0, 240.0]
        );
        let e = read_opencv_yaml(
            doc.replace("5.0e+02, 2.4e+02", "5.0e+02, x").as_bytes(),
            "cam",
        )
        .unwrap_err();
        assert!(e.to_string().contains("line 10"), "{e}");
    }

    #[test]
    fn opencv_json_with_rvec() {
        let doc = r#"{"image_width":640,"image_height":480,
            "camera_matrix":{"type_id":"opencv-matrix","rows":3,"cols":3,"dt":"d","data":[500,0,320,0,500,240,0,0,1]},
            "dist_coeffs":{"type_id":"opencv-matrix","rows":1,"cols":5,"dt":"d","data":[0.1,0,0,0,0]},
            "rvec":{"type_id":"opencv-matrix","rows":3,"cols":1,"dt":"d","data":[0,0,0]},
            "tvec":{"type_id":"opencv-matrix","rows":3,"cols":1,"dt":"d","data":[0,0,2]}}"#;
        let c = read_opencv_json(doc.as_bytes(), "cam").unwrap();
        assert_eq!(c.distortion.len(), 5);
        assert_eq!(
            c.project_undistorted(&Vector3::new(0.2, 0.0, 0.0)).unwrap(),
            [370.0, 240.0]
        );
    }

    const QCA: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<QTM_Parameters_Ver_1.25>
  <calibration source="test.qca" type="regular" wandLength="601.1">
    <results std-dev="1.9" min-max-diff="41.0"/>
    <cameras>
      <camera active="1" serial="12345" model="Miqus Video" avg-residual="0.4">
        <fov_marker left="0" top="0" right="1919" bottom="1087"/>
        <fov_video left="64" top="32" right="1983" bottom="1111"/>
        <transform x="0" y="-3000" z="1000" r11="1" r12="0" r13="0" r21="0" r22="0" r23="1" r31="0" r32="-1" r33="0"/>
        <intrinsic focallength="8.0" sensorMinU="0" sensorMaxU="1" sensorMinV="0" sensorMaxV="1"
                   focalLengthU="64000" focalLengthV="64000" centerPointU="65536" centerPointV="36608"
                   skew="0" radialDistortion1="-6.4" radialDistortion2="0.64" radialDistortion3="0"
                   tangentalDistortion1="0" tangentalDistortion2="0"/>
      </camera>
      <camera active="1" serial="marker-only" model="Miqus M3"/>
    </cameras>
  </calibration>
</QTM_Parameters_Ver_1.25>"#;

    #[test]
    fn qualisys_qca_maps_to_opencv_conventions() {
        let cams = read_qualisys_qca(QCA.as_bytes()).unwrap();
        assert_eq!(cams.len(), 1, "cameras without intrinsics are skipped");
        let c = &cams[0];
        assert_eq!(c.name, "12345");
        assert_eq!(c.size, [1920, 1080]);
        // 65536 / 64 − left 64 = 960; 36608 / 64 − top 32 = 540.
        assert_eq!(
            (c.k[(0, 0)], c.k[(0, 2)], c.k[(1, 2)]),
            (1000.0, 960.0, 540.0)
        );
        assert_eq!(c.distortion, vec![-0.1, 0.01, 0.0, 0.0]);
        assert!((c.centre_world() - Vector3::new(0.0, -3.0, 1.0)).norm() < 1e-12);
        // The camera looks along world +y with Z up: straight ahead hits the principal point,
        // a point to the right lands right of it and a point above lands higher in the image.
        let ahead = c.project_undistorted(&Vector3::new(0.0, 0.0, 1.0)).unwrap();
        assert!(
            (ahead[0] - 960.0).abs() < 1e-9 && (ahead[1] - 540.0).abs() < 1e-9,
            "{ahead:?}"
        );
        let right = c.project_undistorted(&Vector3::new(0.3, 0.0, 1.0)).unwrap();
        assert!((right[0] - 1060.0).abs() < 1e-9, "{right:?}");
        let up = c.project_undistorted(&Vector3::new(0.0, 0.0, 1.3)).unwrap();
        assert!((up[1] - 440.0).abs() < 1e-9, "{up:?}");
        assert!(
            c.project_undistorted(&Vector3::new(0.0, -6.0, 1.0))
                .is_none(),
            "behind the camera"
        );
    }

    #[test]
    fn read_any_picks_the_reader_by_name_or_content() {
        assert_eq!(read_any(TOML.as_bytes(), "calib.toml").unwrap().len(), 2);
        assert_eq!(read_any(TOML.as_bytes(), "calib").unwrap().len(), 2);
        assert_eq!(
            read_any(QCA.as_bytes(), "x.qca.txt").unwrap()[0].name,
            "12345"
        );
        assert_eq!(read_any(QCA.as_bytes(), "noext").unwrap().len(), 1);
        let e = read_any("hello".as_bytes(), "notes.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("notes.txt"), "{e}");
    }

    #[test]
    fn bad_qca_is_an_error_with_a_line() {
        let e = read_qualisys_qca("<calibration><cameras>".as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("XML"), "{e}");
        let e = read_qualisys_qca(QCA.replace("r22=\"0\"", "r22=\"x\"").as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 9") && e.contains("r22"), "{e}");
        let e = read_qualisys_qca(QCA.replace("r11=\"1\"", "r11=\"3\"").as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("orthonormal"), "{e}");
        let e = read_qualisys_qca(QCA.replace("<intrinsic", "<lens").as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least one <camera>"), "{e}");
        assert!(read_qualisys_qca("<a/>".as_bytes()).is_err());
    }
}

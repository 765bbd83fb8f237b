//! 2D keypoint detections: OpenPose per-frame JSON (`people[].pose_keypoints_2d`, BODY_25, BODY_25B,
//! COCO_17 or HALPE_26 layouts), and COCO-style result lists (`[{image_id, keypoints, score}]`, as
//! AlphaPose writes for COCO_17 and HALPE_26). Several people per frame; a keypoint with confidence 0
//! is missing (NaN). Pixel coordinates, origin at the top-left image corner, +x right, +y down.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use motion::JointNaming;
use serde::Deserialize;
use serde_json::Value;

use crate::{Error, Result};

/// Largest keypoint count accepted per person.
const MAX_KEYPOINTS: usize = 1024;

/// One detected person in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    /// Tracking id when the detector gives one.
    pub id: Option<i64>,
    /// Pixel positions (x right, y down); NaN where missing.
    pub points: Vec<[f64; 2]>,
    /// Confidence per keypoint, 0–1.
    pub confidence: Vec<f32>,
    /// Detection score when given.
    pub score: Option<f64>,
}

/// A camera's keypoint sequence: one entry per frame, each with any number of people.
#[derive(Debug, Clone, PartialEq)]
pub struct KeypointSequence {
    /// The keypoint layout.
    pub layout: JointNaming,
    /// People per frame.
    pub frames: Vec<Vec<Person>>,
}

fn err(msg: impl Into<String>) -> Error {
    Error::Syntax {
        format: "keypoint JSON",
        line: 0,
        expected: msg.into(),
        found: "something else".into(),
    }
}

/// Guesses the layout from the number of keypoints (25 is taken as BODY_25; pass BODY_25B
/// explicitly).
pub fn layout_for_count(n: usize) -> Option<JointNaming> {
    match n {
        17 => Some(JointNaming::Coco17),
        25 => Some(JointNaming::Body25),
        26 => Some(JointNaming::Halpe26),
        _ => None,
    }
}

fn person_from_flat(
    flat: &[Value],
    id: Option<i64>,
    score: Option<f64>,
    what: &str,
) -> Result<Person> {
    if !flat.len().is_multiple_of(3) || flat.len() / 3 > MAX_KEYPOINTS {
        return Err(err(format!(
            "{what}: a multiple of 3 numbers (x, y, confidence), at most {MAX_KEYPOINTS} keypoints; got {}",
            flat.len()
        )));
    }
    let mut points = Vec::with_capacity(flat.len() / 3);
    let mut confidence = Vec::with_capacity(flat.len() / 3);
    for (k, t) in flat.chunks_exact(3).enumerate() {
        let nums: Option<Vec<f64>> = t.iter().map(Value::as_f64).collect();
        let Some(nums) = nums.filter(|n| n.iter().all(|v| v.is_finite())) else {
            return Err(err(format!("{what}: finite numbers for keypoint {k}")));
        };
        let c = nums[2].clamp(0.0, 1.0) as f32;
        points.push(if c > 0.0 {
            [nums[0], nums[1]]
        } else {
            [f64::NAN; 2]
        });
        confidence.push(c);
    }
    Ok(Person {
        id,
        points,
        confidence,
        score,
    })
}

/// Reads one OpenPose frame file (`{"people": [{"pose_keypoints_2d": [...]}, …]}`).
pub fn read_openpose_frame<R: Read>(r: R) -> Result<Vec<Person>> {
    #[derive(Deserialize)]
    struct Frame {
        #[serde(default)]
        people: Vec<PersonJson>,
    }
    #[derive(Deserialize)]
    struct PersonJson {
        #[serde(default)]
        person_id: Value,
        #[serde(default)]
        pose_keypoints_2d: Vec<Value>,
    }
    let f: Frame = serde_json::from_reader(std::io::BufReader::new(r))?;
    f.people
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let id = match &p.person_id {
                Value::Array(a) => a.first().and_then(Value::as_i64),
                v => v.as_i64(),
            }
            .filter(|&id| id >= 0);
            person_from_flat(
                &p.pose_keypoints_2d,
                id,
                None,
                &format!("people[{i}].pose_keypoints_2d"),
            )
        })
        .collect()
}

/// Reads a COCO-style result list, grouping people by `image_id` (sorted).
pub fn read_coco_results<R: Read>(r: R) -> Result<BTreeMap<String, Vec<Person>>> {
    #[derive(Deserialize)]
    struct Det {
        image_id: Value,
        keypoints: Vec<Value>,
        #[serde(default)]
        score: Option<f64>,
        #[serde(default)]
        idx: Option<Value>,
    }
    let dets: Vec<Det> = serde_json::from_reader(std::io::BufReader::new(r))?;
    let mut out: BTreeMap<String, Vec<Person>> = BTreeMap::new();
    for (i, d) in dets.into_iter().enumerate() {
        let image = match d.image_id {
            Value::String(s) => s,
            v => v.to_string(),
        };
        let id = d
            .idx
            .as_ref()
            .and_then(|v| v.as_i64().or_else(|| v.as_array()?.first()?.as_i64()));
        let p = person_from_flat(&d.keypoints, id, d.score, &format!("[{i}].keypoints"))?;
        out.entry(image).or_default().push(p);
    }
    Ok(out)
}

/// Reads a directory of OpenPose frame files (`*.json`, in file-name order, as Pose2Sim expects),
/// checking that every person has the layout's keypoint count.
pub fn read_openpose_dir(dir: &Path, layout: Option<JointNaming>) -> Result<KeypointSequence> {
    let mut files: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    let mut frames = Vec::with_capacity(files.len());
    let mut layout = layout;
    for f in &files {
        let people = read_openpose_frame(std::fs::File::open(f)?)?;
        for p in &people {
            let l = match layout {
                Some(l) => l,
                None => {
                    let l = layout_for_count(p.points.len())
                        .ok_or_else(|| err(format!("{}: 17, 25 or 26 keypoints", f.display())))?;
                    layout = Some(l);
                    l
                }
            };
            let want = l
                .keypoint_layout()
                .map_or(0, <[motion::CanonicalJoint]>::len);
            if p.points.len() != want {
                return Err(err(format!(
                    "{}: {want} keypoints per person for {l:?}",
                    f.display()
                )));
            }
        }
        frames.push(people);
    }
    Ok(KeypointSequence {
        layout: layout.unwrap_or(JointNaming::Body25),
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn openpose_two_people_and_missing_points() {
        let kp = |n: usize| {
            (0..n)
                .flat_map(|i| [i as f64, 2.0 * i as f64, if i == 3 { 0.0 } else { 0.9 }])
                .collect::<Vec<_>>()
        };
        let doc = serde_json::json!({
            "version": 1.3,
            "people": [
                { "person_id": [-1], "pose_keypoints_2d": kp(25), "face_keypoints_2d": [] },
                { "person_id": [7], "pose_keypoints_2d": kp(25) }
            ]
        });
        let people = read_openpose_frame(doc.to_string().as_bytes()).unwrap();
        assert_eq!(people.len(), 2);
        assert_eq!(people[0].id, None);
        assert_eq!(people[1].id, Some(7));
        assert!(people[0].points[3][0].is_nan());
        assert_eq!(people[0].points[4], [4.0, 8.0]);
        assert_eq!(
            layout_for_count(people[0].points.len()),
            Some(JointNaming::Body25)
        );
    }

    #[test]
    fn coco_results_group_by_image() {
        let doc = r#"[{"image_id":"0001.jpg","category_id":1,"keypoints":[1,2,0.5,3,4,1.0],"score":0.8},
                      {"image_id":"0001.jpg","category_id":1,"keypoints":[5,6,0.5,7,8,1.0],"score":0.7,"idx":[3]},
                      {"image_id":2,"keypoints":[1,1,1,1,1,1]}]"#;
        let m = read_coco_results(doc.as_bytes()).unwrap();
        assert_eq!(m["0001.jpg"].len(), 2);
        assert_eq!(m["0001.jpg"][1].id, Some(3));
        assert_eq!(m["2"].len(), 1);
        assert!(read_coco_results(r#"[{"image_id":1,"keypoints":[1,2]}]"#.as_bytes()).is_err());
    }
}

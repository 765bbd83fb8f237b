//! Camera rigs: synthetic arrangements of cameras around a capture volume (no calibration I/O).

use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};

use crate::{Camera, VisionError};

/// `n` distortion-free cameras evenly spaced on a horizontal circle of `radius_m` around
/// `target_world` (world Z up), at world height `height_m`, each looking at the target, with a
/// horizontal field of view of `horizontal_fov_deg` across the `width`-pixel image. Named `cam_01`,
/// `cam_02`, …; camera 1 stands on the −Y side of the target (the body faces −Y, so it sees the
/// front) and the others follow anticlockwise seen from above.
pub fn ring(
    n: usize,
    radius_m: f64,
    height_m: f64,
    target_world: Point3<f64>,
    width: u32,
    height: u32,
    horizontal_fov_deg: f64,
) -> Result<Vec<Camera>, VisionError> {
    if !(horizontal_fov_deg > 0.0 && horizontal_fov_deg < 180.0) {
        return Err(VisionError::BadParameter {
            what: "horizontal_fov_deg",
            expected: "in (0, 180)",
            value: horizontal_fov_deg,
        });
    }
    if !(radius_m > 0.0 && radius_m.is_finite()) {
        return Err(VisionError::BadParameter {
            what: "radius_m",
            expected: "positive and finite",
            value: radius_m,
        });
    }
    // The image spans `width` pixels edge to edge (pixel centres at 0 … width − 1).
    let fx_px = 0.5 * f64::from(width) / (0.5 * horizontal_fov_deg.to_radians()).tan();
    (0..n)
        .map(|i| {
            let angle_rad = -0.5 * PI + 2.0 * PI * i as f64 / n as f64;
            let eye_world = Point3::new(
                target_world.x + radius_m * angle_rad.cos(),
                target_world.y + radius_m * angle_rad.sin(),
                height_m,
            );
            Camera::look_at(
                format!("cam_{:02}", i + 1),
                width,
                height,
                fx_px,
                eye_world,
                target_world,
                Vector3::z(),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_cameras_surround_the_target_and_look_at_it() {
        let target = Point3::new(0.5, -0.2, 1.0);
        let cams = ring(8, 3.0, 1.6, target, 640, 480, 60.0).unwrap();
        assert_eq!(cams.len(), 8);
        assert_eq!(cams[0].name, "cam_01");
        assert_eq!(cams[7].name, "cam_08");
        let c1 = cams[0].centre_world();
        assert!((c1 - Point3::new(0.5, -3.2, 1.6)).norm() < 1e-12, "{c1}");
        // Camera 3 of 8 is a quarter turn anticlockwise: on the +X side.
        assert!((cams[2].centre_world() - Point3::new(3.5, -0.2, 1.6)).norm() < 1e-12);
        for cam in &cams {
            let c = cam.project(&target).unwrap();
            assert!((c.x - 319.5).abs() < 1e-9 && (c.y - 239.5).abs() < 1e-9);
            let d = cam.centre_world() - target;
            assert!(((d.x * d.x + d.y * d.y).sqrt() - 3.0).abs() < 1e-12);
        }
        // Level cameras: a point 30° right of camera 1's axis lands on the right image edge
        // (u = 639.5, the outer edge of the last pixel), which is what a 60° field of view means.
        let level = ring(4, 3.0, 1.0, target, 640, 480, 60.0).unwrap();
        let eye = level[0].centre_world();
        let right = eye + Vector3::new(30f64.to_radians().tan(), 1.0, 0.0);
        let edge = level[0].project(&right).unwrap();
        assert!(
            (edge.x - 639.5).abs() < 1e-9 && (edge.y - 239.5).abs() < 1e-9,
            "{edge}"
        );
        assert!(ring(4, 3.0, 1.0, target, 64, 48, 180.0).is_err());
        assert!(ring(0, 3.0, 1.0, target, 64, 48, 60.0).unwrap().is_empty());
    }
}

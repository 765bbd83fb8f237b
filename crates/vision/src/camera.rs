//! The pinhole camera with Brown–Conrady distortion: projection, undistortion, pixel rays,
//! rescaling, and conversion to and from the calibration-file camera of `formats`.
//!
//! Conventions are OpenCV's (the same as `formats::calibration`): the camera frame has +x right,
//! +y down, +z forward; pixel coordinates start at the top-left corner with integer coordinates at
//! pixel centres, so a `width`-pixel image spans `[-0.5, width - 0.5]` in u. It does no file I/O.

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

use crate::VisionError;

/// Points closer to the camera plane than this (camera z, metres) do not project.
pub const NEAR_M: f64 = 1e-6;

/// Brown–Conrady lens distortion in OpenCV's order and meaning: radial `k1`, `k2`, `k3` and
/// tangential `p1`, `p2`, applied to normalised image coordinates. All zero is an ideal pinhole.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BrownConrady {
    /// Radial coefficient of r².
    pub k1: f64,
    /// Radial coefficient of r⁴.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of r⁶.
    pub k3: f64,
}

impl BrownConrady {
    /// True when every coefficient is zero (projection is then an ideal pinhole).
    pub fn is_zero(&self) -> bool {
        *self == Self::default()
    }

    /// The coefficients as an array in OpenCV order `[k1, k2, p1, p2, k3]`.
    pub fn to_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Distorts ideal normalised coordinates `(x', y') = (X/Z, Y/Z)` into `(x'', y'')`.
    #[inline]
    pub fn distort_normalized(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xy2 = 2.0 * x * y;
        (
            x * radial + self.p1 * xy2 + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + self.p2 * xy2,
        )
    }

    /// Inverts [`BrownConrady::distort_normalized`]: the ideal normalised coordinates that distort
    /// to `(xd, yd)`.
    ///
    /// Newton's method on the 2×2 system, started at the distorted point and damped (a step that
    /// does not reduce the residual is halved), so it converges to about 1e-14 over the whole image
    /// even for strong barrel lenses where OpenCV's fixed-point iteration oscillates. Beyond the
    /// radius where the polynomial folds back there is no inverse; the result is then the best
    /// point found.
    pub fn undistort_normalized(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_zero() {
            return (xd, yd);
        }
        let residual = |x: f64, y: f64| {
            let (u, v) = self.distort_normalized(x, y);
            (u - xd, v - yd)
        };
        let (mut x, mut y) = (xd, yd);
        let (mut rx, mut ry) = residual(x, y);
        let mut norm2 = rx * rx + ry * ry;
        for _ in 0..50 {
            if norm2 < 1e-30 {
                break;
            }
            let [[a, b], [c, d]] = self.jacobian(x, y);
            let det = a * d - b * c;
            if det.abs() < 1e-300 || !det.is_finite() {
                break;
            }
            // Newton step J⁻¹ r.
            let mut sx = (d * rx - b * ry) / det;
            let mut sy = (a * ry - c * rx) / det;
            let mut improved = false;
            for _ in 0..30 {
                let (nx, ny) = (x - sx, y - sy);
                let (nrx, nry) = residual(nx, ny);
                let n2 = nrx * nrx + nry * nry;
                if n2 < norm2 {
                    (x, y, rx, ry, norm2) = (nx, ny, nrx, nry, n2);
                    improved = true;
                    break;
                }
                sx *= 0.5;
                sy *= 0.5;
            }
            if !improved {
                break;
            }
        }
        (x, y)
    }

    /// The Jacobian of the distortion at `(x, y)`, rows `[∂x''/∂x, ∂x''/∂y]`, `[∂y''/∂x, ∂y''/∂y]`.
    fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r²).
        let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let (p1, p2) = (self.p1, self.p2);
        [
            [
                radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
                2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
            ],
            [
                2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
                radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x,
            ],
        ]
    }
}

/// A calibrated camera: intrinsics `k` (pixels), Brown–Conrady distortion, image size and the
/// world→camera rigid transform. Build it with [`Camera::new`] (or [`Camera::look_at`]), which
/// checks the invariants every method relies on; the fields are public for reading and for
/// callers who keep them valid.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Camera name (`cam_01` …).
    pub name: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Intrinsic matrix `fx 0 cx; 0 fy cy; 0 0 1`, pixels.
    pub k: Matrix3<f64>,
    /// Lens distortion.
    pub distortion: BrownConrady,
    /// Takes world points (metres) into the camera frame: `p_camera = camera_from_world · p_world`.
    pub camera_from_world: Isometry3<f64>,
}

impl Camera {
    /// A camera after checking that every number is finite, `fx, fy > 0`, the size is non-zero,
    /// K has no skew and a bottom row `(0, 0, 1)`, and the rotation is a unit quaternion.
    pub fn new(
        name: impl Into<String>,
        width: u32,
        height: u32,
        k: Matrix3<f64>,
        distortion: BrownConrady,
        camera_from_world: Isometry3<f64>,
    ) -> Result<Camera, VisionError> {
        let camera = name.into();
        if width == 0 || height == 0 {
            return Err(VisionError::EmptyImage {
                camera,
                width,
                height,
            });
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for (what, ok) in [
            ("K", finite(k.as_slice())),
            ("distortion", finite(&distortion.to_array())),
            (
                "rotation",
                finite(camera_from_world.rotation.coords.as_slice()),
            ),
            (
                "translation",
                finite(camera_from_world.translation.vector.as_slice()),
            ),
        ] {
            if !ok {
                return Err(VisionError::NonFinite { camera, what });
            }
        }
        let (fx_px, fy_px) = (k[(0, 0)], k[(1, 1)]);
        if fx_px <= 0.0 || fy_px <= 0.0 {
            return Err(VisionError::NonPositiveFocal {
                camera,
                fx_px,
                fy_px,
            });
        }
        let bottom = [k[(2, 0)], k[(2, 1)], k[(2, 2)]];
        if bottom != [0.0, 0.0, 1.0] || k[(0, 1)] != 0.0 || k[(1, 0)] != 0.0 {
            return Err(VisionError::BadIntrinsics {
                camera,
                skew: k[(0, 1)],
                k10: k[(1, 0)],
                bottom_row: bottom,
            });
        }
        // `Unit` can be built unchecked; a rotation that is not one would silently scale.
        let deviation = (camera_from_world.rotation.coords.norm() - 1.0).abs();
        if deviation > 1e-9 {
            return Err(VisionError::NotOrthonormal { camera, deviation });
        }
        Ok(Camera {
            name: camera,
            width,
            height,
            k,
            distortion,
            camera_from_world,
        })
    }

    /// A distortion-free camera at `eye_world` looking at `target_world`, with `up_world` pointing
    /// up in the image (−y); principal point at the image centre `((w−1)/2, (h−1)/2)`, `fy = fx`.
    #[allow(clippy::too_many_arguments)]
    pub fn look_at(
        name: impl Into<String>,
        width: u32,
        height: u32,
        fx_px: f64,
        eye_world: Point3<f64>,
        target_world: Point3<f64>,
        up_world: Vector3<f64>,
    ) -> Result<Camera, VisionError> {
        let name = name.into();
        let forward = target_world - eye_world;
        let right = forward.cross(&up_world);
        let (Some(z_cam), Some(x_cam)) = (
            Unit::try_new(forward, 1e-12),
            Unit::try_new(right, 1e-12 * forward.norm().max(1e-300)),
        ) else {
            return Err(VisionError::DegenerateLookAt { camera: name });
        };
        let y_cam = z_cam.cross(&x_cam);
        // Columns are the camera axes in world coordinates: this is world_from_camera's rotation.
        let world_from_camera =
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[*x_cam, y_cam, *z_cam]));
        let rotation = UnitQuaternion::from_rotation_matrix(&world_from_camera).inverse();
        let translation = -(rotation * eye_world.coords);
        let k = Matrix3::new(
            fx_px,
            0.0,
            (f64::from(width) - 1.0) / 2.0,
            0.0,
            fx_px,
            (f64::from(height) - 1.0) / 2.0,
            0.0,
            0.0,
            1.0,
        );
        Camera::new(
            name,
            width,
            height,
            k,
            BrownConrady::default(),
            Isometry3::from_parts(Translation3::from(translation), rotation),
        )
    }

    /// Focal length in x, pixels.
    #[inline]
    pub fn fx_px(&self) -> f64 {
        self.k[(0, 0)]
    }

    /// Focal length in y, pixels.
    #[inline]
    pub fn fy_px(&self) -> f64 {
        self.k[(1, 1)]
    }

    /// Principal point, pixels.
    #[inline]
    pub fn principal_px(&self) -> Point2<f64> {
        Point2::new(self.k[(0, 2)], self.k[(1, 2)])
    }

    /// The camera centre in world coordinates, metres.
    pub fn centre_world(&self) -> Point3<f64> {
        self.camera_from_world
            .inverse_transform_point(&Point3::origin())
    }

    /// A world point in the camera frame, metres.
    #[inline]
    pub fn p_camera(&self, p_world: &Point3<f64>) -> Point3<f64> {
        self.camera_from_world * p_world
    }

    /// Projects a world point (metres) to distorted pixel coordinates; `None` when its camera z is
    /// at most [`NEAR_M`]. Follows OpenCV's `projectPoints`, including for points outside the image.
    #[inline]
    pub fn project(&self, p_world: &Point3<f64>) -> Option<Point2<f64>> {
        self.project_camera(&self.p_camera(p_world))
    }

    /// Projects a camera-frame point (metres) like [`Camera::project`].
    #[inline]
    pub fn project_camera(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if p_camera.z <= NEAR_M {
            return None;
        }
        let (x, y) = self
            .distortion
            .distort_normalized(p_camera.x / p_camera.z, p_camera.y / p_camera.z);
        Some(self.pixel_from_normalized(x, y))
    }

    /// Distorts ideal normalised coordinates (see [`BrownConrady::distort_normalized`]).
    pub fn distort_normalized(&self, p: Point2<f64>) -> Point2<f64> {
        let (x, y) = self.distortion.distort_normalized(p.x, p.y);
        Point2::new(x, y)
    }

    /// Undistorts normalised coordinates (see [`BrownConrady::undistort_normalized`]).
    pub fn undistort_normalized(&self, p: Point2<f64>) -> Point2<f64> {
        let (x, y) = self.distortion.undistort_normalized(p.x, p.y);
        Point2::new(x, y)
    }

    /// Normalised (distorted) coordinates of a pixel: `((u − cx)/fx, (v − cy)/fy)`.
    #[inline]
    pub fn normalized_from_pixel(&self, p_px: Point2<f64>) -> (f64, f64) {
        (
            (p_px.x - self.k[(0, 2)]) / self.k[(0, 0)],
            (p_px.y - self.k[(1, 2)]) / self.k[(1, 1)],
        )
    }

    #[inline]
    fn pixel_from_normalized(&self, x: f64, y: f64) -> Point2<f64> {
        Point2::new(
            self.k[(0, 0)] * x + self.k[(0, 2)],
            self.k[(1, 1)] * y + self.k[(1, 2)],
        )
    }

    /// Where an ideal pinhole with the same K would have seen what this camera sees at pixel `p_px`.
    pub fn undistort_pixel(&self, p_px: Point2<f64>) -> Point2<f64> {
        let (xd, yd) = self.normalized_from_pixel(p_px);
        let (x, y) = self.distortion.undistort_normalized(xd, yd);
        self.pixel_from_normalized(x, y)
    }

    /// The viewing ray of pixel `p_px` (distorted coordinates) in the world: the camera centre and
    /// the unit direction of the points that project there.
    pub fn pixel_ray_world(&self, p_px: Point2<f64>) -> (Point3<f64>, Unit<Vector3<f64>>) {
        let (xd, yd) = self.normalized_from_pixel(p_px);
        let (x, y) = self.distortion.undistort_normalized(xd, yd);
        let d_world = self
            .camera_from_world
            .rotation
            .inverse_transform_vector(&Vector3::new(x, y, 1.0));
        (self.centre_world(), Unit::new_normalize(d_world))
    }

    /// The same camera at another resolution (the sensor resampled, same field of view): with the
    /// pixel-centre convention, `cx' = (cx + 0.5)·sx − 0.5` and `fx' = fx·sx`, likewise in y.
    pub fn scaled(&self, width: u32, height: u32) -> Result<Camera, VisionError> {
        if width == 0 || height == 0 {
            return Err(VisionError::EmptyImage {
                camera: self.name.clone(),
                width,
                height,
            });
        }
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        let mut k = self.k;
        k[(0, 0)] *= sx;
        k[(1, 1)] *= sy;
        k[(0, 2)] = (k[(0, 2)] + 0.5) * sx - 0.5;
        k[(1, 2)] = (k[(1, 2)] + 0.5) * sy - 0.5;
        Ok(Camera {
            width,
            height,
            k,
            ..self.clone()
        })
    }

    /// The calibration-file camera of `formats` (five coefficients, not fisheye).
    pub fn to_calibration(&self) -> formats::calibration::Camera {
        formats::calibration::Camera {
            name: self.name.clone(),
            size: [self.width, self.height],
            k: self.k,
            distortion: self.distortion.to_array().to_vec(),
            fisheye: false,
            camera_from_world: self.camera_from_world.rotation.to_rotation_matrix(),
            translation_m: self.camera_from_world.translation.vector,
        }
    }
}

impl TryFrom<&formats::calibration::Camera> for Camera {
    type Error = VisionError;

    /// Converts a calibration-file camera, refusing fisheye lenses, more than five coefficients
    /// and rotations that are not orthonormal; fewer than five coefficients are padded with zeros.
    fn try_from(c: &formats::calibration::Camera) -> Result<Camera, VisionError> {
        if c.fisheye {
            return Err(VisionError::Fisheye {
                camera: c.name.clone(),
            });
        }
        if c.distortion.len() > 5 {
            return Err(VisionError::TooManyCoefficients {
                camera: c.name.clone(),
                count: c.distortion.len(),
            });
        }
        let mut d = [0.0; 5];
        d[..c.distortion.len()].copy_from_slice(&c.distortion);
        let r = c.camera_from_world.matrix();
        if !r.iter().all(|x| x.is_finite()) {
            return Err(VisionError::NonFinite {
                camera: c.name.clone(),
                what: "rotation",
            });
        }
        let deviation = (r.transpose() * r - Matrix3::identity()).norm();
        if deviation > 1e-6 || r.determinant() <= 0.0 {
            return Err(VisionError::NotOrthonormal {
                camera: c.name.clone(),
                deviation,
            });
        }
        let rotation = UnitQuaternion::from_rotation_matrix(&c.camera_from_world);
        Camera::new(
            c.name.clone(),
            c.size[0],
            c.size[1],
            c.k,
            BrownConrady {
                k1: d[0],
                k2: d[1],
                p1: d[2],
                p2: d[3],
                k3: d[4],
            },
            Isometry3::from_parts(Translation3::from(c.translation_m), rotation),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> BrownConrady {
        BrownConrady {
            k1: -0.28,
            k2: 0.09,
            p1: 1e-3,
            p2: -5e-4,
            k3: -0.01,
        }
    }

    fn distorted_camera() -> Camera {
        let k = Matrix3::new(500.0, 0.0, 321.3, 0.0, 498.0, 238.7, 0.0, 0.0, 1.0);
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 3.0),
            UnitQuaternion::from_euler_angles(0.2, -0.3, 0.1),
        );
        Camera::new("cam_01", 640, 480, k, lens(), pose).unwrap()
    }

    #[test]
    fn projection_matches_the_opencv_formula_written_out() {
        let cam = distorted_camera();
        let (k1, k2, p1, p2, k3) = (-0.28, 0.09, 1e-3, -5e-4, -0.01);
        let r = cam.camera_from_world.rotation.to_rotation_matrix();
        let t = cam.camera_from_world.translation.vector;
        let mut checked = 0;
        for i in -4..=4 {
            for j in -4..=4 {
                let p_world = Point3::new(0.15 * f64::from(i), 0.11 * f64::from(j), 0.3);
                let p = r * p_world.coords + t;
                let (xp, yp) = (p.x / p.z, p.y / p.z);
                let r2 = xp * xp + yp * yp;
                let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
                let xpp = xp * radial + 2.0 * p1 * xp * yp + p2 * (r2 + 2.0 * xp * xp);
                let ypp = yp * radial + p1 * (r2 + 2.0 * yp * yp) + 2.0 * p2 * xp * yp;
                let (u, v) = (500.0 * xpp + 321.3, 498.0 * ypp + 238.7);
                let got = cam.project(&p_world).unwrap();
                assert!(
                    (got.x - u).abs() < 1e-9 && (got.y - v).abs() < 1e-9,
                    "{got} vs ({u}, {v})"
                );
                checked += usize::from((0.0..640.0).contains(&u) && (0.0..480.0).contains(&v));
            }
        }
        assert!(checked > 40, "most test points land in the image");
        // Behind and on the camera plane nothing projects.
        let behind = cam.centre_world()
            - cam
                .camera_from_world
                .rotation
                .inverse_transform_vector(&Vector3::z());
        assert_eq!(cam.project(&behind), None);
        assert_eq!(cam.project(&cam.centre_world()), None);
    }

    #[test]
    fn undistort_inverts_distort_over_the_whole_image() {
        let cam = distorted_camera();
        let mut worst_px: f64 = 0.0;
        // A dense grid from corner to corner, including the image border.
        for j in 0..=96 {
            for i in 0..=128 {
                let p_px = Point2::new(-0.5 + 5.0 * f64::from(i), -0.5 + 5.0 * f64::from(j));
                let ideal = cam.undistort_pixel(p_px);
                let (x, y) = cam.normalized_from_pixel(ideal);
                let back = cam.distort_normalized(Point2::new(x, y));
                let back_px = cam.pixel_from_normalized(back.x, back.y);
                worst_px = worst_px.max((back_px - p_px).norm());
                // The ray through the pixel projects back onto it.
                let (origin, dir) = cam.pixel_ray_world(p_px);
                let seen = cam.project(&(origin + 2.5 * dir.into_inner())).unwrap();
                worst_px = worst_px.max((seen - p_px).norm());
            }
        }
        assert!(worst_px < 1e-6, "worst round trip {worst_px} px");
        // Barrel distortion moves corners inwards, so the ideal corner lies outside the image.
        let corner = cam.undistort_pixel(Point2::new(-0.5, -0.5));
        assert!(corner.x < -10.0 && corner.y < -10.0, "{corner}");
    }

    #[test]
    fn calibration_round_trip_keeps_the_camera() {
        let cam = distorted_camera();
        let file = cam.to_calibration();
        assert_eq!(file.distortion, vec![-0.28, 0.09, 1e-3, -5e-4, -0.01]);
        let back = Camera::try_from(&file).unwrap();
        assert_eq!(back.name, cam.name);
        assert_eq!((back.width, back.height, back.k), (640, 480, cam.k));
        assert_eq!(back.distortion, cam.distortion);
        let p = Point3::new(0.2, 0.1, 0.4);
        assert!((back.project(&p).unwrap() - cam.project(&p).unwrap()).norm() < 1e-9);
        // formats' own projection agrees with ours where distortion is zero.
        let pin = Camera {
            distortion: BrownConrady::default(),
            ..cam.clone()
        };
        let theirs = pin.to_calibration().project_undistorted(&p.coords).unwrap();
        let ours = pin.project(&p).unwrap();
        assert!((ours.x - theirs[0]).abs() < 1e-9 && (ours.y - theirs[1]).abs() < 1e-9);
        // Four coefficients are padded with k3 = 0.
        let mut four = file.clone();
        four.distortion.truncate(4);
        assert_eq!(Camera::try_from(&four).unwrap().distortion.k3, 0.0);
    }

    #[test]
    fn unsupported_calibrations_are_refused_with_reasons() {
        let file = distorted_camera().to_calibration();
        let mut fisheye = file.clone();
        fisheye.fisheye = true;
        assert!(matches!(
            Camera::try_from(&fisheye),
            Err(VisionError::Fisheye { .. })
        ));
        let mut eight = file.clone();
        eight.distortion = vec![0.0; 8];
        let e = Camera::try_from(&eight).unwrap_err();
        assert!(e.to_string().contains('8'), "{e}");
        let mut skewed = file.clone();
        skewed.camera_from_world = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0,
        ));
        assert!(matches!(
            Camera::try_from(&skewed),
            Err(VisionError::NotOrthonormal { .. })
        ));
        let mut zero_f = file.clone();
        zero_f.k[(0, 0)] = 0.0;
        assert!(matches!(
            Camera::try_from(&zero_f),
            Err(VisionError::NonPositiveFocal { .. })
        ));
        let mut bad_row = file.clone();
        bad_row.k[(2, 2)] = 2.0;
        assert!(matches!(
            Camera::try_from(&bad_row),
            Err(VisionError::BadIntrinsics { .. })
        ));
        let mut nan = file.clone();
        nan.translation_m.x = f64::NAN;
        assert!(matches!(
            Camera::try_from(&nan),
            Err(VisionError::NonFinite { .. })
        ));
        let mut empty = file;
        empty.size = [0, 480];
        assert!(matches!(
            Camera::try_from(&empty),
            Err(VisionError::EmptyImage { .. })
        ));
    }

    #[test]
    fn look_at_puts_the_target_at_the_image_centre_with_up_up() {
        let eye = Point3::new(1.0, -3.0, 1.5);
        let target = Point3::new(0.2, 0.4, 1.0);
        let cam = Camera::look_at("c", 640, 480, 500.0, eye, target, Vector3::z()).unwrap();
        let c = cam.project(&target).unwrap();
        assert!((c - Point2::new(319.5, 239.5)).norm() < 1e-9, "{c}");
        assert!((cam.centre_world() - eye).norm() < 1e-12);
        // A point above the target appears higher (smaller v) in the image.
        let above = cam.project(&(target + Vector3::z() * 0.1)).unwrap();
        assert!(above.y < c.y - 1.0 && (above.x - c.x).abs() < 15.0);
        assert!(matches!(
            Camera::look_at("d", 640, 480, 500.0, eye, eye, Vector3::z()),
            Err(VisionError::DegenerateLookAt { .. })
        ));
    }

    #[test]
    fn scaled_camera_sees_the_same_point_at_the_scaled_pixel() {
        let cam = distorted_camera();
        let small = cam.scaled(160, 120).unwrap();
        let p = Point3::new(0.3, -0.2, 0.5);
        let big_px = cam.project(&p).unwrap();
        let small_px = small.project(&p).unwrap();
        // Pixel edges map to pixel edges: u + 0.5 scales by the ratio of widths.
        assert!(((small_px.x + 0.5) - (big_px.x + 0.5) / 4.0).abs() < 1e-9);
        assert!(((small_px.y + 0.5) - (big_px.y + 0.5) / 4.0).abs() < 1e-9);
        assert!(cam.scaled(0, 10).is_err());
    }
}

//! Source coordinate frames: which way is up in the source, how long its unit is, and the conversion
//! into the Orchesis world (right-handed, Z up, metres).

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// The axis convention of a source file (all are right-handed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Axes {
    /// Z up (C3D from Vicon/Qualisys, the Orchesis world itself).
    ZUp,
    /// Y up, Z towards the viewer (BVH, TRC/OpenSim, Kinect camera space).
    YUp,
}

impl Axes {
    /// Rotation taking vectors in these axes to the Orchesis world (Z up).
    pub fn world_from_source(self) -> Rotation3<f64> {
        match self {
            Axes::ZUp => Rotation3::identity(),
            // +90° about X: source +Y (up) becomes world +Z, source +Z becomes world −Y.
            Axes::YUp => Rotation3::from_matrix_unchecked(Matrix3::new(
                1.0, 0.0, 0.0, //
                0.0, 0.0, -1.0, //
                0.0, 1.0, 0.0,
            )),
        }
    }
}

/// What the source's coordinates mean: its axes and the length of one unit in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SourceFrame {
    /// Axis convention of the source data.
    pub axes: Axes,
    /// Metres per source length unit (0.01 for centimetres, 0.001 for millimetres).
    pub metres_per_unit: f64,
}

impl SourceFrame {
    /// The Orchesis world itself: Z up, metres.
    pub const WORLD: SourceFrame = SourceFrame {
        axes: Axes::ZUp,
        metres_per_unit: 1.0,
    };

    /// Builds a frame from axes and a unit name (`m`, `cm`, `mm`, `in`, `ft`); `None` for unknown units.
    pub fn from_unit_name(axes: Axes, unit: &str) -> Option<SourceFrame> {
        let metres_per_unit = metres_per_unit(unit)?;
        Some(SourceFrame {
            axes,
            metres_per_unit,
        })
    }

    /// Converts a point from source coordinates to world metres.
    pub fn to_world(&self, p_source: &Vector3<f64>) -> Vector3<f64> {
        self.axes.world_from_source() * p_source * self.metres_per_unit
    }

    /// Converts a point from world metres back to source coordinates.
    pub fn from_world(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.axes.world_from_source().inverse() * p_world / self.metres_per_unit
    }

    /// The conventional short name of the unit (`m`, `cm`, `mm`, …) when it is one of the known ones.
    pub fn unit_name(&self) -> &'static str {
        let m = self.metres_per_unit;
        let close = |x: f64| (m - x).abs() <= 1e-12 * x;
        if close(1.0) {
            "m"
        } else if close(0.01) {
            "cm"
        } else if close(0.001) {
            "mm"
        } else if close(0.0254) {
            "in"
        } else if close(0.3048) {
            "ft"
        } else {
            "custom"
        }
    }
}

/// Metres per unit for a unit name as mocap files spell it.
pub fn metres_per_unit(unit: &str) -> Option<f64> {
    match unit.trim().to_ascii_lowercase().as_str() {
        "m" | "meter" | "meters" | "metre" | "metres" => Some(1.0),
        "cm" | "centimeter" | "centimeters" | "centimetre" | "centimetres" => Some(0.01),
        "mm" | "millimeter" | "millimeters" | "millimetre" | "millimetres" => Some(0.001),
        "in" | "inch" | "inches" => Some(0.0254),
        "ft" | "feet" | "foot" => Some(0.3048),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn y_up_maps_up_to_z_and_round_trips() {
        let f = SourceFrame::from_unit_name(Axes::YUp, "cm").unwrap();
        let w = f.to_world(&Vector3::new(0.0, 100.0, 0.0));
        assert!((w - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        let p = Vector3::new(1.5, -2.0, 3.25);
        assert!((f.from_world(&f.to_world(&p)) - p).norm() < 1e-12);
        assert_eq!(f.unit_name(), "cm");
        assert!((Axes::YUp.world_from_source().matrix().determinant() - 1.0).abs() < 1e-12);
    }
}

//! The capsule proxy: eighteen tapered capsules whose radii come from the same parts as the mesh, each
//! end carried by a joint, so that a pose's proxy follows its skin. Owns the specification only; the
//! rasteriser in `vision` draws the capsules.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::shape::{BodyShape, Solid};
use crate::skeleton::joint;

/// One capsule of the proxy in the rest pose: each end is a rest-pose point carried by a joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProxyCapsule {
    /// What the capsule stands for (`"left_forearm"`, …).
    pub name: &'static str,
    /// The joint whose bone the capsule models; its rest position lies inside the capsule.
    pub joint: usize,
    /// The joint that carries end `a`.
    pub joint_a: usize,
    /// End `a` in the rest pose, world metres.
    pub rest_a: Point3<f64>,
    /// The joint that carries end `b`.
    pub joint_b: usize,
    /// End `b` in the rest pose, world metres.
    pub rest_b: Point3<f64>,
    /// Radius at `a`, metres.
    pub radius_a: f64,
    /// Radius at `b`, metres.
    pub radius_b: f64,
}

fn mean_xy(s: &Vector3<f64>) -> f64 {
    0.5 * (s.x + s.y)
}

/// The proxy of a body shape over rest joint positions `rest`.
pub(crate) fn proxy_spec(shape: &BodyShape, rest: &[Vector3<f64>]) -> Vec<ProxyCapsule> {
    let ix = &shape.index;
    let at = |j: usize| Point3::from(rest[j]);
    let part = |i: usize| shape.parts[i].solid;
    let mut out = Vec::with_capacity(16);
    let fixed = |name, j, a, b, ra, rb| ProxyCapsule {
        name,
        joint: j,
        joint_a: j,
        rest_a: a,
        joint_b: j,
        rest_b: b,
        radius_a: ra,
        radius_b: rb,
    };
    // A vertical capsule as wide as the ellipsoid's mean horizontal radius and as tall as it.
    let upright = |name, j, solid: Solid| {
        if let Solid::Ellipsoid { centre, semi_m } = solid {
            let r = mean_xy(&semi_m);
            let half = Vector3::new(0.0, 0.0, (semi_m.z - r).max(0.0));
            Some(fixed(name, j, centre - half, centre + half, r, r))
        } else {
            None
        }
    };
    out.extend(upright("head", joint::HEAD, part(ix.head)));
    if let Solid::Ellipsoid { semi_m, .. } = part(ix.neck) {
        let r = mean_xy(&semi_m);
        out.push(fixed(
            "neck",
            joint::NECK,
            at(joint::NECK),
            at(joint::HEAD),
            r,
            r,
        ));
    }
    // The trunk is wider than deep, and a round capsule would make its facing invisible (a
    // tracker then turns the pelvis freely and bends the legs back): each trunk part is two
    // upright capsules side by side, as deep as the part, together as wide.
    if let Solid::Ellipsoid { centre, semi_m } = part(ix.chest) {
        let r = semi_m.y.min(semi_m.x);
        let half = Vector3::new(0.0, 0.0, (semi_m.z - r).max(0.0));
        for (name, side) in [("chest_left", 1.0), ("chest_right", -1.0)] {
            let dx = Vector3::new(side * (semi_m.x - r), 0.0, 0.0);
            out.push(fixed(
                name,
                joint::SPINE2,
                centre + dx - half,
                centre + dx + half,
                r,
                r,
            ));
        }
    }
    if let (
        Solid::Ellipsoid { centre, semi_m },
        Solid::Ellipsoid {
            semi_m: abdomen, ..
        },
    ) = (part(ix.pelvis), part(ix.abdomen))
    {
        let (ra, rb) = (semi_m.y.min(semi_m.x), abdomen.y.min(abdomen.x));
        for (name, side) in [("pelvis_abdomen_left", 1.0), ("pelvis_abdomen_right", -1.0)] {
            out.push(ProxyCapsule {
                name,
                joint: joint::HIPS,
                joint_a: joint::HIPS,
                rest_a: centre + Vector3::new(side * (semi_m.x - ra), 0.0, 0.0),
                joint_b: joint::SPINE,
                rest_b: at(joint::SPINE1) + Vector3::new(side * (abdomen.x - rb), 0.0, 0.0),
                radius_a: ra,
                radius_b: rb,
            });
        }
    }
    let names = [
        [
            "left_upper_arm",
            "left_forearm",
            "left_hand",
            "left_thigh",
            "left_shank",
            "left_foot",
        ],
        [
            "right_upper_arm",
            "right_forearm",
            "right_hand",
            "right_thigh",
            "right_shank",
            "right_foot",
        ],
    ];
    for (s, names) in names.into_iter().enumerate() {
        let limbs = [
            (names[0], ix.upper_arm[s]),
            (names[1], ix.forearm[s]),
            (names[3], ix.thigh[s]),
            (names[4], ix.shank[s]),
        ];
        for (name, i) in limbs {
            if let Solid::RoundCone { a, b, r_a, r_b } = part(i) {
                out.push(fixed(name, shape.parts[i].joint, a, b, r_a, r_b));
            }
        }
        // The mitten: a capsule from the wrist whose radius is the mean of its half width and half
        // thickness, so it neither hides the fingers' sides nor fattens their edge-on view much.
        let hand_joint = shape.parts[ix.hand[s]].joint;
        if let Solid::Slab { centre, half_m, r } = part(ix.hand[s]) {
            let radius = 0.5 * (half_m.y + r + r);
            let wrist = at(hand_joint);
            let dir = (centre - wrist)
                .try_normalize(1e-12)
                .unwrap_or_else(Vector3::x);
            let tip = wrist + dir * (2.0 * (centre - wrist).norm() - radius);
            out.push(fixed(names[2], hand_joint, wrist, tip, radius, radius));
        }
        // The foot: from the ankle, as wide as the foot, to the toe tip, as thick as the toes.
        let foot_joint = shape.parts[ix.foot[s]].joint;
        if let (
            Solid::Slab { half_m, r, .. },
            Solid::Slab {
                centre,
                half_m: toe,
                r: toe_r,
            },
        ) = (part(ix.foot[s]), part(ix.toe[s]))
        {
            let ankle = at(foot_joint);
            let radius_b = toe.z + toe_r;
            let tip = Point3::new(ankle.x, centre.y - toe.y - toe_r + radius_b, radius_b);
            out.push(fixed(
                names[5],
                foot_joint,
                ankle,
                tip,
                half_m.x + r,
                radius_b,
            ));
        }
    }
    out
}

/// Signed distance from `p` to a tapered capsule (negative inside), metres.
pub fn capsule_distance(c: &vision::Capsule, p: &Point3<f64>) -> f64 {
    let solid = Solid::RoundCone {
        a: c.a,
        b: c.b,
        r_a: c.radius_a,
        r_b: c.radius_b,
    };
    solid.distance(p)
}

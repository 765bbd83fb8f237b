//! The body's shape as a signed distance field in the rest (T-pose) world frame: tapered capsules along
//! the limbs, flat rounded slabs for the hands and feet, ellipsoids for the trunk, neck and head, joined
//! by a polynomial smooth minimum. Owns the dimensions of every part (which the capsule proxy reuses);
//! does no meshing.

use nalgebra::{Point3, Vector3};

use crate::skeleton::{Proportions, joint};

/// One solid part of the body, in the rest world frame (metres). Slabs and ellipsoids are axis-aligned:
/// the body is only ever meshed in its T-pose, where every bone lies along a world axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Solid {
    /// A tapered capsule ("round cone"): spheres of radius `r_a` at `a` and `r_b` at `b`, and their
    /// tangent cone.
    RoundCone {
        a: Point3<f64>,
        b: Point3<f64>,
        r_a: f64,
        r_b: f64,
    },
    /// An axis-aligned ellipsoid with these semi-axes.
    Ellipsoid {
        centre: Point3<f64>,
        semi_m: Vector3<f64>,
    },
    /// An axis-aligned box of these half extents, inflated by `r` (a mitten or a foot).
    Slab {
        centre: Point3<f64>,
        half_m: Vector3<f64>,
        r: f64,
    },
}

impl Solid {
    /// Signed distance (negative inside), metres. Exact for the round cone and the slab; the usual
    /// first-order bound for the ellipsoid, which is good near its surface, where it matters here.
    pub(crate) fn distance(&self, p: &Point3<f64>) -> f64 {
        match *self {
            Solid::RoundCone { a, b, r_a, r_b } => round_cone(p, &a, &b, r_a, r_b),
            Solid::Ellipsoid { centre, semi_m } => {
                let q = p - centre;
                let k0 = q.component_div(&semi_m).norm();
                let k1 = q.component_div(&semi_m.component_mul(&semi_m)).norm();
                if k1 < 1e-12 {
                    -semi_m.min()
                } else {
                    k0 * (k0 - 1.0) / k1
                }
            }
            Solid::Slab { centre, half_m, r } => {
                let q = (p - centre).abs() - half_m;
                let outside = q.sup(&Vector3::zeros()).norm();
                outside + q.max().min(0.0) - r
            }
        }
    }

    /// The smallest radius of curvature of the surface, which sets how short mesh edges must be here.
    pub(crate) fn feature_radius_m(&self) -> f64 {
        match *self {
            Solid::RoundCone { r_a, r_b, .. } => r_a.min(r_b),
            Solid::Ellipsoid { semi_m, .. } => semi_m.min() * semi_m.min() / semi_m.max(),
            Solid::Slab { r, .. } => r,
        }
    }

    /// Axis-aligned bounds, metres.
    fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        match *self {
            Solid::RoundCone { a, b, r_a, r_b } => {
                let r = r_a.max(r_b);
                let lo = a.coords.inf(&b.coords).add_scalar(-r);
                let hi = a.coords.sup(&b.coords).add_scalar(r);
                (lo.into(), hi.into())
            }
            Solid::Ellipsoid { centre, semi_m } => (centre - semi_m, centre + semi_m),
            Solid::Slab { centre, half_m, r } => {
                (centre - half_m.add_scalar(r), centre + half_m.add_scalar(r))
            }
        }
    }
}

/// Exact signed distance to a round cone (Inigo Quilez's formulation, one square root).
fn round_cone(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>, r1: f64, r2: f64) -> f64 {
    let ba = b - a;
    let l2 = ba.norm_squared();
    let rr = r1 - r2;
    if rr * rr >= l2 * (1.0 - 1e-9) {
        // One end's sphere holds the other's (or the axis has no length): the union is one sphere.
        return ((p - a).norm() - r1).min((p - b).norm() - r2);
    }
    let a2 = l2 - rr * rr;
    let il2 = 1.0 / l2;
    let pa = p - a;
    let y = pa.dot(&ba);
    let z = y - l2;
    let x2 = (pa * l2 - ba * y).norm_squared();
    let y2 = y * y * l2;
    let z2 = z * z * l2;
    let k = sign(rr) * rr * rr * x2;
    if sign(z) * a2 * z2 > k {
        return (x2 + z2).sqrt() * il2 - r2;
    }
    if sign(y) * a2 * y2 < k {
        return (x2 + y2).sqrt() * il2 - r1;
    }
    ((x2 * a2 * il2).sqrt() + y * rr) * il2 - r1
}

/// GLSL's `sign`: zero at zero (`f64::signum` gives ±1 there, which breaks the round cone's case split).
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Polynomial smooth minimum (quadratic): equals `min(a, b)` where the two differ by more than `k`,
/// and rounds the crease into a fillet of about `k` where they are close.
pub(crate) fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

/// A part of the body: its solid and the joint whose bone it models (which drives it in skinning).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Part {
    pub(crate) solid: Solid,
    pub(crate) joint: usize,
}

/// Which trunk joints share the trunk parts' skinning, bottom to top.
pub(crate) const TRUNK_JOINTS: [usize; 4] =
    [joint::HIPS, joint::SPINE, joint::SPINE1, joint::SPINE2];

/// The body's parts and blend radius, built from proportions and the skeleton's rest joint positions.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BodyShape {
    pub(crate) parts: Vec<Part>,
    /// Width of the smooth-minimum fillet, metres.
    pub(crate) blend_m: f64,
    /// Index in `parts` of the named parts, for the capsule proxy.
    pub(crate) index: PartIndex,
    /// A bounding sphere of each part whose distance is exact (so 1-Lipschitz): centre and radius.
    bounds: Vec<Option<(Point3<f64>, f64)>>,
}

/// Where in [`BodyShape::parts`] each named part sits (sides: `[left, right]`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct PartIndex {
    pub(crate) pelvis: usize,
    pub(crate) abdomen: usize,
    pub(crate) chest: usize,
    pub(crate) neck: usize,
    pub(crate) head: usize,
    pub(crate) clavicle: [usize; 2],
    pub(crate) upper_arm: [usize; 2],
    pub(crate) forearm: [usize; 2],
    pub(crate) hand: [usize; 2],
    pub(crate) thigh: [usize; 2],
    pub(crate) shank: [usize; 2],
    pub(crate) foot: [usize; 2],
    pub(crate) toe: [usize; 2],
}

impl BodyShape {
    /// The body of these proportions. `rest` holds the skeleton's rest joint positions (world metres).
    ///
    /// Radii are those of an average adult 1.70 m tall, scaled by `height_m / 1.70` and by `girth`
    /// (the head by height only: heads vary far less with build than limbs do).
    pub(crate) fn new(p: &Proportions, rest: &[Vector3<f64>]) -> BodyShape {
        let stature = p.height_m / 1.70;
        let rs = stature * p.girth;
        let at = |j: usize| Point3::from(rest[j]);
        let mut parts = Vec::new();
        let mut push = |solid: Solid, joint: usize| {
            parts.push(Part { solid, joint });
            parts.len() - 1
        };
        let mut ix = PartIndex::default();
        let hips = at(joint::HIPS);
        let spine = at(joint::SPINE);
        let spine1 = at(joint::SPINE1);
        let spine2 = at(joint::SPINE2);
        let neck = at(joint::NECK);
        let head = at(joint::HEAD);
        let head_end = at(joint::HEAD_END);
        ix.pelvis = push(
            Solid::Ellipsoid {
                centre: hips + Vector3::new(0.0, 0.005 * stature, -0.015 * stature),
                semi_m: Vector3::new(0.165 * rs, 0.115 * rs, 0.12 * stature),
            },
            joint::HIPS,
        );
        // Tall enough to overlap pelvis and chest well, so the trunk has no waists between them.
        ix.abdomen = push(
            Solid::Ellipsoid {
                centre: Point3::from((spine.coords + spine1.coords) / 2.0),
                semi_m: Vector3::new(0.14 * rs, 0.10 * rs, 0.17 * stature),
            },
            joint::SPINE,
        );
        ix.chest = push(
            Solid::Ellipsoid {
                centre: spine2,
                semi_m: Vector3::new(0.16 * rs, 0.11 * rs, 0.16 * stature),
            },
            joint::SPINE2,
        );
        ix.neck = push(
            Solid::Ellipsoid {
                centre: Point3::from((neck.coords + head.coords) / 2.0)
                    + Vector3::new(0.0, 0.005 * stature, 0.0),
                semi_m: Vector3::new(0.055 * rs, 0.055 * rs, 0.085 * stature),
            },
            joint::NECK,
        );
        ix.head = push(
            Solid::Ellipsoid {
                centre: head_end + Vector3::new(0.0, -0.01 * stature, -0.115 * stature),
                semi_m: Vector3::new(0.078, 0.098, 0.115) * stature,
            },
            joint::HEAD,
        );
        use joint::*;
        let sides = [
            (
                1.0,
                [
                    LEFT_SHOULDER,
                    LEFT_ARM,
                    LEFT_FORE_ARM,
                    LEFT_HAND,
                    LEFT_HAND_END,
                ],
                [LEFT_UP_LEG, LEFT_LEG, LEFT_FOOT, LEFT_TOE, LEFT_TOE_END],
            ),
            (
                -1.0,
                [
                    RIGHT_SHOULDER,
                    RIGHT_ARM,
                    RIGHT_FORE_ARM,
                    RIGHT_HAND,
                    RIGHT_HAND_END,
                ],
                [
                    RIGHT_UP_LEG,
                    RIGHT_LEG,
                    RIGHT_FOOT,
                    RIGHT_TOE,
                    RIGHT_TOE_END,
                ],
            ),
        ];
        for (s, (sign_x, arm, leg)) in sides.into_iter().enumerate() {
            let [_, shoulder, elbow, wrist, tips] = arm.map(at);
            // The clavicle part rounds the top of the shoulder from the base of the neck out.
            ix.clavicle[s] = push(
                Solid::RoundCone {
                    a: Point3::new(sign_x * 0.03 * stature, 0.0, shoulder.z + 0.03 * stature),
                    b: shoulder,
                    r_a: 0.045 * rs,
                    r_b: 0.05 * rs,
                },
                arm[0],
            );
            ix.upper_arm[s] = push(
                Solid::RoundCone {
                    a: shoulder,
                    b: elbow,
                    r_a: 0.05 * rs,
                    r_b: 0.04 * rs,
                },
                arm[1],
            );
            ix.forearm[s] = push(
                Solid::RoundCone {
                    a: elbow,
                    b: wrist,
                    r_a: 0.038 * rs,
                    r_b: 0.027 * rs,
                },
                arm[2],
            );
            // A mitten, palm down as in the T-pose of motion-capture rigs: flat in Z.
            let hand_r = 0.0135 * rs;
            let hand_len = (tips.x - wrist.x).abs();
            ix.hand[s] = push(
                Solid::Slab {
                    centre: Point3::from((wrist.coords + tips.coords) / 2.0),
                    half_m: Vector3::new(
                        (hand_len / 2.0 - hand_r).max(0.0),
                        (0.042 * stature - hand_r).max(0.0),
                        0.0,
                    ),
                    r: hand_r,
                },
                arm[3],
            );
            let [hip, knee, ankle, ball, toe_tip] = leg.map(at);
            ix.thigh[s] = push(
                Solid::RoundCone {
                    a: hip,
                    b: knee,
                    r_a: 0.085 * rs,
                    r_b: 0.055 * rs,
                },
                leg[0],
            );
            ix.shank[s] = push(
                Solid::RoundCone {
                    a: knee,
                    b: ankle,
                    r_a: 0.052 * rs,
                    r_b: 0.035 * rs,
                },
                leg[1],
            );
            // The heel is a quarter of the foot behind the ankle (as `body_skeleton` places the ankle).
            let heel_y = ankle.y + 0.25 * p.foot_m;
            let foot_half_w = 0.045 * rs;
            let foot_top = 0.06 * stature;
            let foot_r = (0.025 * rs).min(0.5 * foot_top).min(foot_half_w);
            ix.foot[s] = push(
                slab_between(
                    Point3::new(ankle.x - foot_half_w, ball.y, 0.0),
                    Point3::new(ankle.x + foot_half_w, heel_y, foot_top),
                    foot_r,
                ),
                leg[2],
            );
            let toe_top = 0.035 * stature;
            let toe_r = (0.016 * rs).min(0.5 * toe_top);
            ix.toe[s] = push(
                slab_between(
                    Point3::new(ankle.x - 0.043 * rs, toe_tip.y, 0.0),
                    Point3::new(ankle.x + 0.043 * rs, ball.y + 0.01 * stature, toe_top),
                    toe_r,
                ),
                leg[3],
            );
        }
        let bounds = parts
            .iter()
            .map(|part| match part.solid {
                Solid::Ellipsoid { .. } => None,
                solid => {
                    let (lo, hi) = solid.bounds();
                    let centre = Point3::from((lo.coords + hi.coords) / 2.0);
                    Some((centre, (hi - lo).norm() / 2.0))
                }
            })
            .collect();
        BodyShape {
            parts,
            blend_m: 0.02 * stature,
            index: ix,
            bounds,
        }
    }

    /// Signed distance of the whole body (negative inside), metres; a smooth union of the parts.
    pub(crate) fn distance(&self, p: &Point3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        for (part, bound) in self.parts.iter().zip(&self.bounds) {
            // A part whose distance is at least the blend width above the running minimum leaves
            // the smooth minimum exactly as it is, so its exact distance need not be computed.
            if let Some((centre, radius)) = bound
                && (p - centre).norm() - radius >= d + self.blend_m
            {
                continue;
            }
            let di = part.solid.distance(p);
            d = if d.is_finite() {
                smooth_min(d, di, self.blend_m)
            } else {
                di
            };
        }
        d
    }

    /// Gradient of [`BodyShape::distance`] by central differences (the smooth union has no closed form
    /// worth the code).
    pub(crate) fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        let e = 1e-6;
        let mut g = Vector3::zeros();
        for k in 0..3 {
            let mut dp = Vector3::zeros();
            dp[k] = e;
            g[k] = (self.distance(&(p + dp)) - self.distance(&(p - dp))) / (2.0 * e);
        }
        g
    }

    /// Moves `p` onto the zero set along the gradient (Newton steps on the distance), metres.
    pub(crate) fn project(&self, p: &Point3<f64>) -> Point3<f64> {
        let mut q = *p;
        for _ in 0..8 {
            let d = self.distance(&q);
            if d.abs() < 1e-9 {
                break;
            }
            let g = self.gradient(&q);
            let g2 = g.norm_squared();
            if g2 < 1e-12 {
                break;
            }
            q -= g * (d / g2);
        }
        q
    }

    /// Axis-aligned bounds of the body, metres.
    pub(crate) fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for part in &self.parts {
            let (a, b) = part.solid.bounds();
            lo = lo.inf(&a.coords);
            hi = hi.sup(&b.coords);
        }
        (lo.into(), hi.into())
    }

    /// The smallest feature radius of any part, metres.
    pub(crate) fn min_feature_radius_m(&self) -> f64 {
        self.parts
            .iter()
            .map(|p| p.solid.feature_radius_m())
            .fold(f64::INFINITY, f64::min)
    }

    /// Target edge length at `p` before the global cap: the part's feature radius near small parts,
    /// growing with distance from them so the sizing grades smoothly.
    pub(crate) fn local_size_m(&self, p: &Point3<f64>) -> f64 {
        self.parts
            .iter()
            .map(|part| {
                0.7 * part.solid.feature_radius_m() + 0.25 * part.solid.distance(p).max(0.0)
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// A slab filling the box `lo`–`hi`, its edges rounded by `r`.
fn slab_between(lo: Point3<f64>, hi: Point3<f64>, r: f64) -> Solid {
    let half = (hi - lo) / 2.0;
    Solid::Slab {
        centre: Point3::from((lo.coords + hi.coords) / 2.0),
        half_m: half.add_scalar(-r).sup(&Vector3::zeros()),
        r,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_distances_of_the_solids() {
        let cone = Solid::RoundCone {
            a: Point3::origin(),
            b: Point3::new(1.0, 0.0, 0.0),
            r_a: 0.2,
            r_b: 0.1,
        };
        assert!((cone.distance(&Point3::new(-0.5, 0.0, 0.0)) - 0.3).abs() < 1e-12);
        assert!((cone.distance(&Point3::new(1.5, 0.0, 0.0)) - 0.4).abs() < 1e-12);
        assert!(cone.distance(&Point3::new(0.5, 0.0, 0.0)) < -0.1);
        let slab = slab_between(Point3::origin(), Point3::new(0.2, 0.1, 0.02), 0.01);
        assert!((slab.distance(&Point3::new(0.1, 0.05, 0.05)) - 0.03).abs() < 1e-12);
        let e = Solid::Ellipsoid {
            centre: Point3::origin(),
            semi_m: Vector3::new(0.3, 0.2, 0.1),
        };
        assert!(e.distance(&Point3::new(0.3, 0.0, 0.0)).abs() < 1e-12);
        assert!(e.distance(&Point3::new(0.0, 0.0, 0.2)) > 0.05);
        assert!((smooth_min(0.0, 1.0, 0.1) - 0.0).abs() < 1e-15);
        assert!(smooth_min(0.0, 0.0, 0.1) < 0.0);
    }
}

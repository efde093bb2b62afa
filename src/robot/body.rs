//! The arm's body as capsules in the cell frame: what a depth sensor sees of a robot, so that the
//! monitor can take the robots out of a cloud before it looks for the sheet in it.
//!
//! Each standard-DH link is two straight pieces, the offset d along the previous joint axis and
//! the length a along the common normal (`T = Rz(θ)·Tz(d)·Tx(a)·Rx(α)`); each non-zero piece
//! becomes a capsule of the link radius. The tool (flange → TCP) is one capsule of the tool
//! radius that stops that radius short of the TCP, so that it covers the gripper's body and not
//! the sheet held at the TCP.

use super::{RobotSetup, joint_frames};
use crate::geometry::Point3;

/// A segment `a`–`b` (cell frame, m) swept by a ball of `radius_m`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    pub a: Point3,
    pub b: Point3,
    pub radius_m: f64,
}

impl Capsule {
    /// Distance (m) from `p` to the segment.
    pub fn axis_distance_m(&self, p: &Point3) -> f64 {
        let ab = self.b - self.a;
        let len2 = ab.norm_squared();
        let t = if len2 > 0.0 {
            ((p - self.a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (self.a + ab * t)).norm()
    }

    /// Whether `p` lies inside (or on) the capsule.
    pub fn contains(&self, p: &Point3) -> bool {
        self.axis_distance_m(p) <= self.radius_m
    }

    /// Gap (m) between this capsule's surface and `other`'s: the distance between the two axes
    /// less both radii (negative where they overlap).
    pub fn gap_to(&self, other: &Capsule) -> f64 {
        segment_distance_m(&self.a, &self.b, &other.a, &other.b) - self.radius_m - other.radius_m
    }

    /// Two unit vectors perpendicular to the axis and to each other (right-handed with the
    /// axis direction a → b).
    pub fn axis_frame(&self) -> (Point3, Point3) {
        let e = (self.b - self.a).normalize();
        let helper = if e.x.abs() < 0.9 {
            Point3::x()
        } else {
            Point3::y()
        };
        let n1 = e.cross(&helper).normalize();
        (n1, e.cross(&n1))
    }

    /// The axis-aligned box around the capsule (lower, upper corner; m).
    pub fn bounds(&self) -> (Point3, Point3) {
        let r = Point3::repeat(self.radius_m);
        (self.a.inf(&self.b) - r, self.a.sup(&self.b) + r)
    }
}

/// Smallest distance (m) between the segments p1–q1 and p2–q2 (Ericson, "Real-Time Collision
/// Detection", 5.1.9), degenerate segments included.
fn segment_distance_m(p1: &Point3, q1: &Point3, p2: &Point3, q2: &Point3) -> f64 {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&r));
    const EPS: f64 = 1e-24;
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s = if denom > EPS * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    ((p1 + d1 * s) - (p2 + d2 * t)).norm()
}

/// Which part of the arm a capsule covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyPart {
    /// A piece of DH link `i` (0-based): its offset d along joint i's axis, or its length a.
    Link(usize),
    /// Flange to TCP.
    Tool,
}

/// The capsules of `setup`'s arm at joint angles `q` (rad), links of `link_radius_m` and the
/// tool of `tool_radius_m` (m; a radius of 0 leaves that part out).
pub fn body_capsules(
    setup: &RobotSetup,
    q: &[f64],
    link_radius_m: f64,
    tool_radius_m: f64,
) -> Vec<Capsule> {
    body_parts(setup, q, link_radius_m, tool_radius_m)
        .into_iter()
        .map(|(_, c)| c)
        .collect()
}

/// [`body_capsules`] with the part each capsule covers, from the base to the tool.
pub fn body_parts(
    setup: &RobotSetup,
    q: &[f64],
    link_radius_m: f64,
    tool_radius_m: f64,
) -> Vec<(BodyPart, Capsule)> {
    let frames = joint_frames(&setup.arm, q);
    let to_cell = |p: &Point3| setup.base.transform_point(p);
    let mut out = Vec::new();
    if link_radius_m > 0.0 {
        for (i, j) in setup.arm.joints.iter().enumerate() {
            let start = frames[i].translation;
            let elbow = start + frames[i].rotation * Point3::z() * j.d_m;
            let end = frames[i + 1].translation;
            for (a, b) in [(start, elbow), (elbow, end)] {
                if (b - a).norm() > 1e-9 {
                    let capsule = Capsule {
                        a: to_cell(&a),
                        b: to_cell(&b),
                        radius_m: link_radius_m,
                    };
                    out.push((BodyPart::Link(i), capsule));
                }
            }
        }
    }
    if tool_radius_m > 0.0 {
        let flange = setup.base.compose(&frames[frames.len() - 1]);
        let tcp = flange.compose(&setup.tcp);
        let (a, tip) = (flange.translation, tcp.translation);
        let length = (tip - a).norm();
        if length > tool_radius_m {
            let capsule = Capsule {
                a,
                b: a + (tip - a) * ((length - tool_radius_m) / length),
                radius_m: tool_radius_m,
            };
            out.push((BodyPart::Tool, capsule));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{ArmBody, ArmModel, Jaw, Pose, forward};
    use nalgebra::Vector3;

    fn ur10_setup() -> RobotSetup {
        RobotSetup {
            arm: ArmModel::ur10(),
            base: Pose::from_vectors(Vector3::new(1.1, -0.35, 0.0), Vector3::new(0.0, 0.0, 0.3)),
            tcp: Pose::from_vectors(Vector3::new(0.0, 0.0, 0.1), Vector3::new(3.0, 0.0, 0.0)),
            jaw: Jaw::default(),
            body: ArmBody::for_arm(&ArmModel::ur10()),
        }
    }

    #[test]
    fn a_capsule_holds_what_is_within_its_radius_of_the_segment() {
        let c = Capsule {
            a: Point3::new(0.0, 0.0, 0.0),
            b: Point3::new(1.0, 0.0, 0.0),
            radius_m: 0.1,
        };
        assert!((c.axis_distance_m(&Point3::new(0.5, 0.3, 0.4)) - 0.5).abs() < 1e-15);
        assert!((c.axis_distance_m(&Point3::new(-0.3, 0.4, 0.0)) - 0.5).abs() < 1e-15);
        assert!((c.axis_distance_m(&Point3::new(1.6, 0.0, 0.8)) - 1.0).abs() < 1e-15);
        assert!(c.contains(&Point3::new(1.05, 0.05, 0.05)));
        assert!(!c.contains(&Point3::new(1.1, 0.05, 0.0)));
        let (lo, hi) = c.bounds();
        assert_eq!(
            (lo, hi),
            (Point3::new(-0.1, -0.1, -0.1), Point3::new(1.1, 0.1, 0.1))
        );
    }

    /// Segment distances against hand-computed cases: crossing, parallel, end to end, a point.
    #[test]
    fn the_gap_between_capsules_is_the_axes_distance_less_both_radii() {
        let cap = |a: [f64; 3], b: [f64; 3], r: f64| Capsule {
            a: Point3::from(a),
            b: Point3::from(b),
            radius_m: r,
        };
        let x = cap([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1);
        // Skew, crossing above the middle at height 0.5.
        let g = x.gap_to(&cap([0.0, -1.0, 0.5], [0.0, 1.0, 0.5], 0.05));
        assert!((g - 0.35).abs() < 1e-15, "{g}");
        // Parallel, offset by (0, 0.3, 0.4): distance 0.5.
        let g = x.gap_to(&cap([0.5, 0.3, 0.4], [3.0, 0.3, 0.4], 0.1));
        assert!((g - 0.3).abs() < 1e-15, "{g}");
        // Collinear beyond the end: 2 − 1 = 1 apart.
        let g = x.gap_to(&cap([2.0, 0.0, 0.0], [4.0, 0.0, 0.0], 0.0));
        assert!((g - 0.9).abs() < 1e-15, "{g}");
        // Past the end of both: (1,0,0) to (2,1,0) is √2.
        let g = x.gap_to(&cap([2.0, 1.0, 0.0], [2.0, 3.0, 0.0], 0.0));
        assert!((g - (2f64.sqrt() - 0.1)).abs() < 1e-15, "{g}");
        // A point (degenerate segment) over the middle, and overlapping capsules.
        let g = x.gap_to(&cap([0.3, 0.0, 0.2], [0.3, 0.0, 0.2], 0.05));
        assert!((g - 0.05).abs() < 1e-15, "{g}");
        assert!(x.gap_to(&cap([0.0, -1.0, 0.1], [0.0, 1.0, 0.1], 0.05)) < 0.0);
        // Symmetric.
        let y = cap([0.2, -0.7, 0.3], [0.9, 0.4, -0.2], 0.02);
        assert!((x.gap_to(&y) - y.gap_to(&x)).abs() < 1e-15);
    }

    /// The capsules run from the base through every joint to the flange (each DH piece its own
    /// capsule, joined end to end), and the tool capsule ends its radius short of the TCP.
    #[test]
    fn the_capsules_follow_the_arm_from_base_to_tool() {
        let s = ur10_setup();
        let q = [0.3, -1.2, 1.5, -1.9, -1.57, 0.4];
        let caps = body_capsules(&s, &q, 0.08, 0.05);
        // UR10: d1, a2, a3, d4, d5, d6 non-zero → 6 link pieces, plus the tool.
        assert_eq!(caps.len(), 7);
        assert_eq!(caps[0].a, s.base.translation);
        for w in caps[..6].windows(2) {
            assert!((w[0].b - w[1].a).norm() < 1e-12);
        }
        let flange = s.base.compose(&forward(&s.arm, &q));
        assert!((caps[5].b - flange.translation).norm() < 1e-12);
        let tcp = s.tcp_pose(&q).translation;
        let tool = caps[6];
        assert_eq!(tool.a, flange.translation);
        assert!(((tool.b - tcp).norm() - 0.05).abs() < 1e-12);
        assert!(!tool.contains(&(tcp + (tcp - tool.b) * 0.1)));
        // Link lengths: |a2| = 0.612 m and d4 = 0.163941 m.
        assert!(((caps[1].b - caps[1].a).norm() - 0.612).abs() < 1e-12);
        assert!(((caps[3].b - caps[3].a).norm() - 0.163941).abs() < 1e-12);
        assert!(body_capsules(&s, &q, 0.0, 0.0).is_empty());
    }
}

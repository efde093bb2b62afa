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

/// The capsules of `setup`'s arm at joint angles `q` (rad), links of `link_radius_m` and the
/// tool of `tool_radius_m` (m; a radius of 0 leaves that part out).
pub fn body_capsules(
    setup: &RobotSetup,
    q: &[f64],
    link_radius_m: f64,
    tool_radius_m: f64,
) -> Vec<Capsule> {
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
                    out.push(Capsule {
                        a: to_cell(&a),
                        b: to_cell(&b),
                        radius_m: link_radius_m,
                    });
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
            out.push(Capsule {
                a,
                b: a + (tip - a) * ((length - tool_radius_m) / length),
                radius_m: tool_radius_m,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{ArmModel, Jaw, Pose, forward};
    use nalgebra::Vector3;

    fn ur10_setup() -> RobotSetup {
        RobotSetup {
            arm: ArmModel::ur10(),
            base: Pose::from_vectors(Vector3::new(1.1, -0.35, 0.0), Vector3::new(0.0, 0.0, 0.3)),
            tcp: Pose::from_vectors(Vector3::new(0.0, 0.0, 0.1), Vector3::new(3.0, 0.0, 0.0)),
            jaw: Jaw::default(),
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

//! Constraint 8's collision half: the arms' bodies against the mold, the sheet and each other
//! (gaps checked against plane heights and hand-placed points), the planner's choice of another
//! inverse-kinematics solution where the first one's body does not clear, and the plans' arms.

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use common::ur10_pair;
use layup::constraints::{
    ArmBodyCapsules, Limits, Obstacle, Surroundings, arm_capsules, arm_clearance, with_clearance,
};
use layup::geometry::surface::height_field;
use layup::geometry::{MoldQuery, Point3};
use layup::planner::{choose_arms, plan};
use layup::robot::{
    BodyPart, IkParams, Pose, RobotSetup, body_parts, joint_frames, manipulability,
};
use nalgebra::Vector3;

/// A flat mold 6 m × 6 m at height `z` (m) around the origin.
fn plane_at(z: f64) -> MoldQuery {
    MoldQuery::new(&height_field(move |_, _| z, (-3.0, 3.0), (-3.0, 3.0), 4, 4).unwrap())
}

/// A TCP pose in reach of the first of `ur10_pair()` (base at (1.1, -0.35, 0)), pointing down.
fn reachable_tcp() -> Pose {
    Pose::from_vectors(Vector3::new(0.55, -0.2, 0.35), Vector3::zeros())
}

fn first_solution(robot: &RobotSetup, tcp: &Pose) -> Vec<f64> {
    robot
        .reach(tcp, &IkParams::default())
        .expect("the test pose is reachable")
        .q
}

#[test]
fn the_gap_to_a_flat_mold_is_the_lowest_capsule_height_above_it_less_the_radius() {
    let robot = &ur10_pair()[0];
    let q = first_solution(robot, &reachable_tcp());
    let z0 = -0.3;
    let mold = plane_at(z0);
    let around = Surroundings {
        mold: &mold,
        sheet: None,
        horizon_m: 2.0,
    };
    let body = arm_capsules(robot, &q);
    let c = arm_clearance(robot, &body, &reachable_tcp().translation, &around, &[]);
    // Independently: the parts by name, each piece's lower end above the plane less its radius.
    let parts = body_parts(
        robot,
        &q,
        robot.body.link_radius_m,
        robot.body.tool_radius_m,
    );
    let last = robot.arm.dof() - 1;
    let (mut links, mut wrist) = (f64::INFINITY, f64::INFINITY);
    for (k, (part, cap)) in parts.iter().enumerate() {
        let gap = cap.a.z.min(cap.b.z) - z0 - cap.radius_m;
        match part {
            BodyPart::Link(0) if k == 0 => {} // the base column: the cell's layout
            BodyPart::Link(i) if *i < last => links = links.min(gap),
            _ => wrist = wrist.min(gap),
        }
    }
    assert!(
        (c.links.gap_m - links).abs() < 1e-9,
        "{} vs {links}",
        c.links.gap_m
    );
    assert!(
        (c.wrist.gap_m - wrist).abs() < 1e-9,
        "{} vs {wrist}",
        c.wrist.gap_m
    );
    assert_eq!(
        (c.links.against, c.wrist.against),
        (Obstacle::Mold, Obstacle::Mold)
    );
    // Beyond the horizon the gap reads the horizon.
    let near = Surroundings {
        horizon_m: 0.05,
        ..around
    };
    let capped = arm_clearance(robot, &body, &reachable_tcp().translation, &near, &[]);
    assert_eq!(capped.links.gap_m, 0.05);
}

#[test]
fn sheet_points_count_beyond_the_jaw_and_bodies_count_against_each_other() {
    let robots = ur10_pair();
    let tcp = reachable_tcp();
    let q = first_solution(&robots[0], &tcp);
    let mold = plane_at(-5.0);
    let body = arm_capsules(&robots[0], &q);
    // A point 0.08 m off the middle of the upper arm (link 1, perpendicular to it): gap
    // 0.08 − r; a point right at the TCP (inside the jaw's exemption) is not counted.
    let upper = body.links[0];
    let axis = (upper.b - upper.a).normalize();
    let across = axis.cross(&Vector3::z()).normalize();
    let mid = (upper.a + upper.b) / 2.0;
    let sheet = vec![mid + across * 0.08, tcp.translation];
    let around = Surroundings {
        mold: &mold,
        sheet: Some(&sheet),
        horizon_m: 1.0,
    };
    let c = arm_clearance(&robots[0], &body, &tcp.translation, &around, &[]);
    assert_eq!(c.links.against, Obstacle::Sheet);
    assert!((c.links.gap_m - (0.08 - robots[0].body.link_radius_m)).abs() < 1e-9);
    // The wrist's gap is to the upper-arm point, not to the TCP's own sheet (that would be 0).
    let to_point = body
        .wrist
        .iter()
        .map(|w| w.axis_distance_m(&sheet[0]) - w.radius_m)
        .fold(f64::INFINITY, f64::min);
    assert!((c.wrist.gap_m - to_point).abs() < 1e-12, "{:?}", c.wrist);
    assert!(to_point > 0.1);

    // A second body: the same arm shifted by 0.3 m along y. Wrist against wrist is the wrist's
    // gap; every other pair the links'.
    let shifted = |v: &Vec<layup::robot::Capsule>| -> Vec<layup::robot::Capsule> {
        v.iter()
            .map(|c| layup::robot::Capsule {
                a: c.a + Vector3::y() * 0.3,
                b: c.b + Vector3::y() * 0.3,
                ..*c
            })
            .collect()
    };
    let other = ArmBodyCapsules {
        links: shifted(&body.links),
        wrist: shifted(&body.wrist),
    };
    let around = Surroundings {
        sheet: None,
        ..around
    };
    let c = arm_clearance(&robots[0], &body, &tcp.translation, &around, &[(1, &other)]);
    let pair_min = |mine: &[layup::robot::Capsule], theirs: &[layup::robot::Capsule]| {
        mine.iter()
            .flat_map(|a| theirs.iter().map(move |b| a.gap_to(b)))
            .fold(f64::INFINITY, f64::min)
    };
    let wrist = pair_min(&body.wrist, &other.wrist);
    let links = pair_min(&body.links, &other.links)
        .min(pair_min(&body.links, &other.wrist))
        .min(pair_min(&body.wrist, &other.links));
    assert_eq!(c.wrist.against, Obstacle::Robot(1));
    assert!((c.wrist.gap_m - wrist).abs() < 1e-12);
    assert!((c.links.gap_m - links.min(c.links.gap_m)).abs() < 1e-12);
    // Two equal parallel bodies 0.3 m apart: the wrists' gap is 0.3 − 2·r_tool at most.
    assert!(wrist <= 0.3 - 2.0 * robots[0].body.tool_radius_m + 1e-12);
}

#[test]
fn a_body_that_does_not_clear_is_traded_for_another_solution_of_the_same_pose() {
    let robots: Vec<RobotSetup> = ur10_pair().into_iter().take(1).collect();
    let tcp = reachable_tcp();
    let first = first_solution(&robots[0], &tcp);
    // Sheet points around the first solution's elbow (the end of the upper arm).
    let frames = joint_frames(&robots[0].arm, &first);
    let elbow = robots[0].base.transform_point(&frames[2].translation);
    let sheet: Vec<Point3> = (0..20)
        .map(|k| {
            let t = k as f64 * 0.314;
            elbow + Vector3::new(t.cos(), t.sin(), (k as f64 - 10.0) / 10.0) * 0.01
        })
        .collect();
    let mold = plane_at(-1.0);
    let around = Surroundings {
        mold: &mold,
        sheet: Some(&sheet),
        horizon_m: 0.5,
    };
    let limits = Limits::default();
    let grasp = common::grasp_at(&common::flat_part(0.1), 0.3, Vector3::zeros(), 0.0);
    let grasps = vec![layup::part::Grasp { pose: tcp, ..grasp }];
    let reach_ok =
        layup::constraints::reachability(&robots, &grasps, &limits, &IkParams::default(), None);
    assert_eq!(reach_ok.solutions[0].as_ref().unwrap().q, first);
    let choice = choose_arms(
        &robots,
        &grasps,
        &[Some(first.clone())],
        &around,
        &limits,
        &IkParams::default(),
    );
    let q = choice.joints[0].clone().unwrap();
    assert!(q.iter().zip(&first).any(|(a, b)| (a - b).abs() > 0.1));
    // The same TCP pose, within the joint limits and the manipulability limit.
    let (dp, dr) = robots[0].tcp_pose(&q).error_to(&tcp);
    assert!(dp < 1e-5 && dr < 1e-5, "{dp} {dr}");
    for (v, j) in q.iter().zip(&robots[0].arm.joints) {
        assert!((j.min_rad..=j.max_rad).contains(v));
    }
    assert!(manipulability(&robots[0].arm, &q) >= limits.min_manipulability);
    // Clear of the elbow points by the limit, by the points' own distances to the new capsules.
    let body = arm_capsules(&robots[0], &q);
    let nearest = sheet
        .iter()
        .flat_map(|p| {
            body.links
                .iter()
                .map(move |c| c.axis_distance_m(p) - c.radius_m)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(nearest >= limits.min_arm_clearance_m, "{nearest}");
    let value = with_clearance(&reach_ok.manipulability, &robots, &choice, &limits);
    assert!(value.satisfied, "{value:?}");

    // Points on the shoulder (where the upper arm starts whatever the angles): no solution
    // clears, and constraint 8 fails naming the robot and the sheet.
    let shoulder = robots[0].base.transform_point(&frames[1].translation);
    let sheet = [shoulder];
    let around = Surroundings {
        sheet: Some(&sheet),
        ..around
    };
    let choice = choose_arms(
        &robots,
        &grasps,
        &[Some(first)],
        &around,
        &limits,
        &IkParams::default(),
    );
    let value = with_clearance(&reach_ok.manipulability, &robots, &choice, &limits);
    assert!(!value.satisfied);
    let detail = value.detail.unwrap();
    assert!(
        detail.contains("robot 0") && detail.contains("the sheet"),
        "{detail}"
    );
    let c = choice.clearances[0].unwrap();
    assert!(c.links.gap_m < 0.0 && c.links.against == Obstacle::Sheet);
}

fn tcp_of(g: &layup::planner::PlannedGrasp) -> Pose {
    let r = nalgebra::Matrix3::from_fn(|i, j| g.rotation[i][j]);
    Pose::from_matrix(Vector3::from(g.position), r)
}

/// The table job (two UR10s reaching towards each other): the best-manipulability solutions of
/// its stage-0 grasps overlap (the check is not vacuous), the plan's joint angles clear by the
/// limit, reach the planned TCPs, and the reported link gaps are those of the plan's angles.
#[test]
fn the_table_job_plans_arms_that_clear_each_other() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    let doc = layup::input::JobDoc::from_json(&text).unwrap();
    let mold = layup::input::mold_inline(&doc.mold, &Default::default())
        .unwrap()
        .unwrap();
    let job = doc.build(mold).unwrap();
    let p = plan(&job, &|_| {}, &Arc::new(AtomicBool::new(false))).expect("a plan");
    let limit = job.limits.min_arm_clearance_m;
    // From stage to stage no joint turns by more than half a turn where a whole turn less (the
    // same arm pose) is within its limits.
    for w in p.stages.windows(2) {
        for (a, b) in w[0].grasps.iter().zip(&w[1].grasps) {
            for ((x, y), j) in a
                .joints
                .iter()
                .zip(&b.joints)
                .zip(&job.robots[a.robot].arm.joints)
            {
                let turn = std::f64::consts::TAU;
                let closer = y - (y - x).signum() * turn;
                let avoidable = (y - x).abs() > std::f64::consts::PI
                    && (j.min_rad..=j.max_rad).contains(&closer);
                assert!(!avoidable, "stage {}: {x} → {y}", w[1].stage);
            }
        }
    }
    let mut overlapping_first = 0;
    for stage in &p.stages {
        let mut bodies = Vec::new();
        for g in &stage.grasps {
            let robot = &job.robots[g.robot];
            let tcp = tcp_of(g);
            let (dp, dr) = robot.tcp_pose(&g.joints).error_to(&tcp);
            assert!(dp < 1e-5 && dr < 1e-5);
            assert!(g.arm_clearance_m.unwrap() >= limit, "{g:?}");
            assert!(g.wrist_clearance_m.unwrap() >= 0.0, "{g:?}");
            bodies.push(arm_capsules(robot, &g.joints));
        }
        // Robot against robot from the plan's angles, every pair that is not wrist–wrist.
        let pairs = |a: &ArmBodyCapsules, b: &ArmBodyCapsules| {
            let all = |x: &ArmBodyCapsules| {
                x.links
                    .iter()
                    .map(|c| (false, *c))
                    .chain(x.wrist.iter().map(|c| (true, *c)))
                    .collect::<Vec<_>>()
            };
            let mut links = f64::INFINITY;
            for (wa, ca) in all(a) {
                for (wb, cb) in all(b) {
                    if !(wa && wb) {
                        links = links.min(ca.gap_to(&cb));
                    }
                }
            }
            links
        };
        let between = pairs(&bodies[0], &bodies[1]);
        assert!(between >= limit, "stage {}: {between}", stage.stage);
        // The reported link gaps are the smallest over every obstacle, the other robot included.
        for g in &stage.grasps {
            let reported = g.arm_clearance_m.unwrap();
            assert!(reported <= between + 1e-9, "{reported} > {between}");
            if g.arm_clearance_to
                .as_deref()
                .is_some_and(|t| t.starts_with("robot"))
            {
                assert!((reported - between).abs() < 1e-9, "{reported} vs {between}");
            }
        }
        // The first (best-manipulability) solutions of the same grasps.
        let firsts: Vec<ArmBodyCapsules> = stage
            .grasps
            .iter()
            .map(|g| {
                let robot = &job.robots[g.robot];
                arm_capsules(robot, &first_solution(robot, &tcp_of(g)))
            })
            .collect();
        if pairs(&firsts[0], &firsts[1]) < 0.0 {
            overlapping_first += 1;
        }
    }
    assert!(
        overlapping_first > 0,
        "the first solutions never overlap: a vacuous check"
    );
}

//! The moves between stages (`planner::check_move`): a carried move (a straight TCP move
//! holding the sheet, joints following continuously) and a regrasp (joint by joint) checked
//! against a flat mold whose gaps are computed here independently, and a carried move that
//! keeps its arm configuration where the next state was judged on another one.

mod common;

use common::ur10_pair;
use layup::constraints::{ConstraintKind, ConstraintValue, Limits, Obstacle};
use layup::geometry::MoldQuery;
use layup::geometry::surface::height_field;
use layup::part::Grasp;
use layup::planner::{
    MoveCheck, MoveEnd, MoveKind, arrival, between_stages, check_move, turn_distance,
};
use layup::robot::{
    BodyPart, IkParams, Pose, RobotSetup, body_parts, manipulability, solve_ik_all,
};
use nalgebra::Vector3;

/// A flat mold 6 m × 6 m at height `z` (m) around the origin.
fn plane_at(z: f64) -> MoldQuery {
    MoldQuery::new(&height_field(move |_, _| z, (-3.0, 3.0), (-3.0, 3.0), 4, 4).unwrap())
}

/// The lowest point (m) of the surface of robot's links (less the base column) and of its wrist
/// at joint angles `q`.
fn lowest(robot: &RobotSetup, q: &[f64]) -> (f64, f64) {
    let parts = body_parts(robot, q, robot.body.link_radius_m, robot.body.tool_radius_m);
    let last = robot.arm.dof() - 1;
    let (mut links, mut wrist) = (f64::INFINITY, f64::INFINITY);
    for (k, (part, cap)) in parts.iter().enumerate() {
        let low = cap.a.z.min(cap.b.z) - cap.radius_m;
        match part {
            BodyPart::Link(0) if k == 0 => {}
            BodyPart::Link(i) if *i < last => links = links.min(low),
            _ => wrist = wrist.min(low),
        }
    }
    (links, wrist)
}

fn grasp(pose: Pose) -> Grasp {
    let g = common::grasp_at(&common::flat_part(0.1), 0.3, Vector3::zeros(), 0.0);
    Grasp { pose, ..g }
}

fn tcp_at(x: f64, y: f64, z: f64) -> Pose {
    Pose::from_vectors(Vector3::new(x, y, z), Vector3::zeros())
}

fn solution(robot: &RobotSetup, tcp: &Pose) -> Vec<f64> {
    robot
        .reach(tcp, &IkParams::default())
        .expect("the test pose is reachable")
        .q
}

fn limits() -> Limits {
    Limits::default()
}

/// One robot's move from grasp `a` at angles `qa` (leaving from the impedance position
/// `via`) to grasp `b` at angles `qb`, from stage `stage` to the next.
fn single_move(
    robots: &[RobotSetup],
    mold: &MoldQuery,
    stage: usize,
    (a, qa, via): (&Grasp, &[f64], Vector3<f64>),
    (b, qb): (&Grasp, &[f64]),
    regrasp: bool,
) -> MoveCheck {
    check_move(
        robots,
        mold,
        &limits(),
        &between_stages(stage),
        &MoveEnd {
            grasps: std::slice::from_ref(a),
            joints: &[Some(qa.to_vec())],
            impedance: &[via],
            sheet: None,
        },
        &MoveEnd {
            grasps: std::slice::from_ref(b),
            joints: &[Some(qb.to_vec())],
            impedance: &[b.pose.translation],
            sheet: None,
        },
        &[regrasp],
    )
}

/// A regrasp swings the shoulder lift from the horizontal by 3 rad (less than half a turn, so
/// the joint goes the direct way): on the way the arm points straight down. Against a plane 1.5 m under the base the move's
/// smallest link and wrist gaps are those of the joint-interpolated arm sampled finely here; a
/// plane 0.2 m under it (clear of both ends) blocks the move, naming the links and the mold.
#[test]
fn a_regrasp_moves_joint_by_joint_and_is_blocked_where_the_swing_meets_the_mold() {
    let robots: Vec<RobotSetup> = ur10_pair().into_iter().take(1).collect();
    let qa = vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let qb = vec![0.0, 3.0, 0.0, 0.0, 0.0, 0.0];
    let (ga, gb) = (
        grasp(robots[0].tcp_pose(&qa)),
        grasp(robots[0].tcp_pose(&qb)),
    );
    let run = |mold: &MoldQuery| {
        single_move(
            &robots,
            mold,
            0,
            (&ga, &qa, ga.pose.translation),
            (&gb, &qb),
            true,
        )
    };
    // Independently: the lowest link and wrist surface along the interpolation, 4,000 samples.
    let (mut links, mut wrist) = (f64::INFINITY, f64::INFINITY);
    for k in 0..=4000 {
        let t = k as f64 / 4000.0;
        let q: Vec<f64> = qa.iter().zip(&qb).map(|(a, b)| a + (b - a) * t).collect();
        let (l, w) = lowest(&robots[0], &q);
        links = links.min(l);
        wrist = wrist.min(w);
    }
    let ends = [lowest(&robots[0], &qa), lowest(&robots[0], &qb)];
    assert!(
        links < ends[0].0.min(ends[1].0) - 0.5,
        "the swing dips: {links}"
    );

    let z0 = -1.5;
    let m = run(&plane_at(z0));
    assert_eq!(m.kinds, vec![MoveKind::Regrasp]);
    assert_eq!(m.blocked, None);
    assert_eq!(m.links[0].against, Obstacle::Mold);
    assert!(
        (m.links[0].gap_m - (links - z0)).abs() < 1e-3,
        "{:?} vs {}",
        m.links,
        links - z0
    );
    assert!(
        (m.wrist[0].gap_m - (wrist - z0)).abs() < 1e-3,
        "{:?} vs {}",
        m.wrist,
        wrist - z0
    );
    // A regrasp arrives at the next state's own angles.
    assert!(turn_distance(&m.arrival[0], &qb) < 1e-12);

    let z0 = -0.2;
    assert!(ends.iter().all(|(l, w)| l - z0 > 0.1 && w - z0 > 0.1));
    let m = run(&plane_at(z0));
    let why = m.blocked.expect("the swing goes through the plane");
    assert!(
        why.contains("robot 0")
            && why.contains("regrasp")
            && why.contains("links")
            && why.contains("the mold")
            && why.contains("from stage 0 to stage 1"),
        "{why}"
    );
}

/// A carried move goes straight through the impedance pose: with the TCP pointing down and the
/// orientation held, the wrist's lowest point is the TCP, so its smallest gap to a flat mold is
/// the lowest TCP height above it; the links' is that of the arm at the inverse kinematics
/// followed along the line here. A dip through the plane blocks the move.
#[test]
fn a_carried_move_goes_straight_through_the_impedance_pose() {
    let robots: Vec<RobotSetup> = ur10_pair().into_iter().take(1).collect();
    let (a, b) = (tcp_at(0.55, -0.2, 0.35), tcp_at(0.65, -0.2, 0.35));
    let qa = solution(&robots[0], &a);
    let qb = solution(&robots[0], &b);
    let (ga, gb) = (grasp(a), grasp(b));
    assert!((lowest(&robots[0], &qa).1 - a.translation.z).abs() < 1e-9);
    let run = |mold: &MoldQuery, dip: f64| {
        let via = a.translation - Vector3::z() * dip;
        single_move(&robots, mold, 2, (&ga, &qa, via), (&gb, &qb), false)
    };
    let mold = plane_at(0.0);
    let m = run(&mold, 0.1);
    assert_eq!(m.kinds, vec![MoveKind::Carried]);
    assert_eq!(m.blocked, None);
    assert!((m.wrist[0].gap_m - 0.25).abs() < 1e-6, "{:?}", m.wrist);
    // The links along the same line, the inverse kinematics followed in 1 mm steps.
    let path = |t: f64| -> Vector3<f64> {
        let mid = a.translation - Vector3::z() * 0.1;
        if t < 0.5 {
            a.translation + (mid - a.translation) * (2.0 * t)
        } else {
            mid + (b.translation - mid) * (2.0 * t - 1.0)
        }
    };
    let mut q = qa.clone();
    let mut links = f64::INFINITY;
    for k in 0..=400 {
        let p = path(k as f64 / 400.0);
        let params = IkParams {
            seeds: 1,
            start: Some(q.clone()),
            ..IkParams::default()
        };
        q = robots[0].reach(&tcp_at(p.x, p.y, p.z), &params).unwrap().q;
        links = links.min(lowest(&robots[0], &q).0);
    }
    assert!(
        (m.links[0].gap_m - links).abs() < 1e-3,
        "{:?} vs {links}",
        m.links
    );
    let (dp, dr) = robots[0].tcp_pose(&m.arrival[0]).error_to(&b);
    assert!(dp < 1e-5 && dr < 1e-5, "{dp} {dr}");

    let m = run(&mold, 0.4);
    let why = m.blocked.expect("the TCP goes 5 cm into the plane");
    assert!(
        why.contains("robot 0")
            && why.contains("carried")
            && why.contains("the mold")
            && why.contains("from stage 2 to stage 3"),
        "{why}"
    );
}

/// The next state judged on another inverse-kinematics branch of its TCP pose: the carried
/// move arrives on the branch it left with (the nearest solution of that pose to the start),
/// and constraint 8 is judged again there.
#[test]
fn a_carried_move_keeps_the_arm_configuration_it_left_with() {
    let robots: Vec<RobotSetup> = ur10_pair().into_iter().take(1).collect();
    let (a, b) = (tcp_at(0.55, -0.2, 0.35), tcp_at(0.6, -0.25, 0.35));
    let qa = solution(&robots[0], &a);
    let params = IkParams {
        seeds: 48,
        ..IkParams::default()
    };
    let branches: Vec<Vec<f64>> =
        solve_ik_all(&robots[0].arm, &robots[0].flange_target(&b), &params)
            .into_iter()
            .map(|s| s.q)
            .collect();
    assert!(branches.len() >= 2, "{branches:?}");
    let by_distance = |x: &Vec<f64>| turn_distance(x, &qa);
    let nearest = branches
        .iter()
        .min_by(|x, y| by_distance(x).total_cmp(&by_distance(y)))
        .unwrap();
    let other = branches
        .iter()
        .max_by(|x, y| by_distance(x).total_cmp(&by_distance(y)))
        .unwrap();
    assert!(turn_distance(other, nearest) > 0.5);
    let (ga, gb) = (grasp(a), grasp(b));
    let mold = plane_at(-1.0);
    let m = single_move(
        &robots,
        &mold,
        0,
        (&ga, &qa, a.translation),
        (&gb, other),
        false,
    );
    assert_eq!(m.blocked, None);
    let q = &m.arrival[0];
    let (dp, dr) = robots[0].tcp_pose(q).error_to(&b);
    assert!(dp < 1e-5 && dr < 1e-5, "{dp} {dr}");
    assert!(turn_distance(q, nearest) < 1e-4, "{q:?} vs {nearest:?}");
    assert!(turn_distance(q, other) > 0.5);
    // Constraint 8 at the arrival: its manipulability, satisfied (the plane is 1 m down).
    let reach = ConstraintValue::judge(ConstraintKind::Manipulability, 1.0, 0.0);
    let (value, choice) = arrival(
        &robots,
        &mold,
        &limits(),
        std::slice::from_ref(&gb),
        None,
        &reach,
        &m.arrival,
    );
    assert!(value.satisfied, "{value:?}");
    assert!((value.value.unwrap() - manipulability(&robots[0].arm, q)).abs() < 1e-12);
    assert_eq!(choice.joints[0].as_ref(), Some(q));
    // A plane just under the arrival's lowest link fails it, naming the robot and the mold.
    let low = lowest(&robots[0], q).0;
    let (value, _) = arrival(
        &robots,
        &plane_at(low - 0.005),
        &limits(),
        std::slice::from_ref(&gb),
        None,
        &reach,
        &m.arrival,
    );
    assert!(!value.satisfied);
    let why = value.detail.unwrap();
    assert!(why.contains("robot 0") && why.contains("the mold"), "{why}");
}

/// A small patch of sheet points (1 cm across, in the y–z plane) centred at (x, −0.29, 0.542) m:
/// where the UR10's wrist-1 link passes, 9 cm beside its TCP line (this arm's base is at
/// x = 1.1 m, and the link sits ~11 cm from its TCP towards the base).
fn patch_at(x: f64) -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    for i in -1..=1 {
        for k in -1..=1 {
            out.push(Vector3::new(
                x,
                -0.29 + 0.005 * i as f64,
                0.542 + 0.005 * k as f64,
            ));
        }
    }
    out
}

/// Along a move the sheet moves linearly from the one end's predicted shape to the other's: a
/// carried move 20 cm along x whose wrist-1 link ends 10 cm from a patch of sheet on either side
/// is blocked on its way to the patch — one standing still at x = 0.54 m, or one moving from
/// x = 0.64 to 0.44 m (both meet the link half way); a patch moving along 10 cm ahead of the
/// link, or a sheet given at one end only (not checked), does not block it.
#[test]
fn a_move_is_checked_against_the_sheet_moving_between_its_two_shapes() {
    let robots: Vec<RobotSetup> = ur10_pair().into_iter().take(1).collect();
    let (a, b) = (tcp_at(0.55, -0.2, 0.35), tcp_at(0.75, -0.2, 0.35));
    let (qa, qb) = (solution(&robots[0], &a), solution(&robots[0], &b));
    let (ga, gb) = (grasp(a), grasp(b));
    let mold = plane_at(0.0);
    let run = |from: Option<&[Vector3<f64>]>, to: Option<&[Vector3<f64>]>| {
        check_move(
            &robots,
            &mold,
            &limits(),
            &between_stages(0),
            &MoveEnd {
                grasps: std::slice::from_ref(&ga),
                joints: &[Some(qa.clone())],
                impedance: &[a.translation],
                sheet: from,
            },
            &MoveEnd {
                grasps: std::slice::from_ref(&gb),
                joints: &[Some(qb.clone())],
                impedance: &[b.translation],
                sheet: to,
            },
            &[false],
        )
    };
    assert_eq!(run(None, None).blocked, None);
    let (still, start, end) = (patch_at(0.54), patch_at(0.64), patch_at(0.44));
    for (from, to) in [(&still, &still), (&start, &end)] {
        let why = run(Some(from), Some(to))
            .blocked
            .expect("the link meets the patch half way");
        let at: f64 = why
            .split(" % of the way")
            .next()
            .and_then(|h| h.rsplit(' ').next())
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| panic!("{why}"));
        assert!(
            why.contains("robot 0") && why.contains("links") && why.contains("the sheet"),
            "{why}"
        );
        // Found where the link first comes within the clearance, before it reaches the patch.
        assert!(at > 10.0 && at <= 50.0, "{why}");
    }
    let m = run(Some(&patch_at(0.34)), Some(&patch_at(0.54)));
    assert_eq!(m.blocked, None, "{:?}", m.links);
    assert!(
        m.links[0].gap_m > 0.01 && m.links[0].gap_m < 0.06,
        "{:?}",
        m.links
    );
    assert_eq!(run(Some(&still), None).blocked, None);
}

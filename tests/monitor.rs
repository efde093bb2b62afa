//! The monitoring core against constructed data: the cloud pipeline (frames, NaN, crop, voxels,
//! outliers, mold removal, limits), the observed shape from a cloud with a known offset, the
//! simulated depth sensor's noise model, and the paper's material-error experiment end to end.

use layup::geometry::{Mold, MoldLimits, MoldQuery, Point3};
use layup::monitor::cloud::{CloudError, CloudParams, SensorCloud, process};
use layup::monitor::sensor_sim::{DepthSensor, Rng, render, trimesh};
use layup::monitor::shape::{ShapeParams, estimate};
use layup::monitor::{decode_xyz_f32, encode_xyz_f32};
use layup::robot::Pose;
use nalgebra::Vector3;

fn table() -> MoldQuery {
    let v = vec![
        Point3::new(-1.0, -1.0, 0.0),
        Point3::new(1.0, -1.0, 0.0),
        Point3::new(1.0, 1.0, 0.0),
        Point3::new(-1.0, 1.0, 0.0),
    ];
    let m = Mold::new(v, vec![[0, 1, 2], [0, 2, 3]], &MoldLimits::default()).unwrap();
    MoldQuery::new(&m)
}

fn grid(z: f64, half: f64, step: f64) -> Vec<Point3> {
    let n = (2.0 * half / step).round() as i64;
    let mut out = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            out.push(Point3::new(
                -half + i as f64 * step,
                -half + j as f64 * step,
                z,
            ));
        }
    }
    out
}

#[test]
fn packed_float32_round_trip_and_ragged_input() {
    let pts = vec![[1.0f32, -2.5, 3.25], [0.0, 0.5, -0.125]];
    let bytes = encode_xyz_f32(&pts);
    assert_eq!(bytes.len(), 24);
    assert_eq!(decode_xyz_f32(0, &bytes).unwrap(), pts);
    assert_eq!(
        decode_xyz_f32(3, &bytes[..23]),
        Err(CloudError::Ragged {
            index: 3,
            bytes: 23
        })
    );
}

#[test]
fn pipeline_transforms_filters_and_keeps_the_sheet() {
    let mold = table();
    // The sensor frame: turned 90° about z and 1.2 m up, so cell points must be transformed.
    let sensor = Pose::from_vectors(
        Vector3::new(0.1, -0.2, 1.2),
        Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
    );
    let to_sensor = sensor.inverse();
    let sheet = grid(0.1, 0.2, 0.005); // 81 × 81 points on a plane 10 cm above the table
    let floor = grid(0.0005, 0.5, 0.01); // the bare mold
    let outliers: Vec<Point3> = (0..10)
        .map(|k| Point3::new(-0.6 + 0.12 * k as f64, 0.6, 0.6))
        .collect();
    let outside = vec![Point3::new(5.0, 0.0, 0.1), Point3::new(0.0, 0.0, -2.0)];
    let mut cell: Vec<Point3> = Vec::new();
    cell.extend(&sheet);
    cell.extend(&floor);
    cell.extend(&outliers);
    cell.extend(&outside);
    let mut pts: Vec<[f32; 3]> = cell
        .iter()
        .map(|p| {
            let q = to_sensor.transform_point(p);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    pts.push([f32::NAN, 0.0, 0.0]);
    pts.push([0.0, f32::INFINITY, 0.0]);
    let clouds = vec![SensorCloud {
        sensor_id: "s".into(),
        points: pts,
        sensor_to_cell: sensor,
    }];
    let params = CloudParams::default();
    let out = process(&clouds, &mold, &params).unwrap();
    let s = &out.stats;
    assert_eq!(s.input, cell.len() + 2);
    assert_eq!(s.non_finite, 2);
    assert_eq!(s.outside_workspace, 2);
    assert!(s.outliers >= outliers.len(), "{s}");
    assert!(s.on_mold > 0);
    // Every kept point is on the sheet plane, inside its square, and the sheet is all there
    // (5 mm voxels over a 0.4 m square: about 81² / 1 points, one per voxel).
    assert!(!out.points.is_empty());
    for p in &out.points {
        assert!((p.z - 0.1).abs() < 1e-4, "{p}");
        assert!(p.x.abs() <= 0.2 + 1e-6 && p.y.abs() <= 0.2 + 1e-6, "{p}");
    }
    assert!(out.points.len() > 80 * 80 / 2, "{}", out.points.len());
}

/// A cloud ten voxels apart (a low-resolution sensor, or a client sending the predicted sheet's
/// vertices): no point has a neighbour in the voxel shells around it, yet the sheet is there;
/// the stray points far above it are outliers. (Before, every point was one.)
#[test]
fn a_sparse_cloud_keeps_the_sheet_and_drops_only_its_strays() {
    let mold = table();
    let sheet = grid(0.1, 0.3, 0.05); // 13 × 13 points 5 cm apart, 10 cm above the table
    let strays = [Point3::new(0.0, 0.0, 0.8), Point3::new(0.25, -0.2, 1.1)];
    let mut cell = sheet.clone();
    cell.extend(strays);
    let clouds = vec![SensorCloud {
        sensor_id: "s".into(),
        points: cell
            .iter()
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect(),
        sensor_to_cell: Pose::identity(),
    }];
    let out = process(&clouds, &mold, &CloudParams::default()).unwrap();
    // The statistics also single out the grid's four corners (their 8 nearest neighbours lie
    // 9.2 cm away on average, the interior's 6.0 cm): all else of the sheet is kept.
    assert!(out.points.len() >= sheet.len() - 4, "{}", out.stats);
    for p in &out.points {
        assert!((p.z - 0.1).abs() < 1e-6, "{p}");
    }
}

#[test]
fn bad_clouds_are_refused() {
    let mold = table();
    let params = CloudParams::default();
    assert_eq!(process(&[], &mold, &params).unwrap_err(), CloudError::Empty);
    let few = SensorCloud {
        sensor_id: "s".into(),
        points: vec![[0.0, 0.0, 0.3]; 5],
        sensor_to_cell: Pose::identity(),
    };
    assert!(matches!(
        process(std::slice::from_ref(&few), &mold, &params),
        Err(CloudError::TooFewPoints { .. })
    ));
    let many = vec![few.clone(); 17];
    assert!(matches!(
        process(&many, &mold, &params),
        Err(CloudError::TooManyClouds { got: 17, max: 16 })
    ));
    let small = CloudParams {
        max_points: 4,
        ..CloudParams::default()
    };
    assert!(matches!(
        process(std::slice::from_ref(&few), &mold, &small),
        Err(CloudError::TooManyPoints { got: 5, max: 4 })
    ));
    let mut bad = few;
    bad.sensor_to_cell.translation.x = f64::NAN;
    assert_eq!(
        process(&[bad], &mold, &params).unwrap_err(),
        CloudError::BadPose { index: 0 }
    );
}

#[test]
fn observed_shape_follows_a_cloud_offset_along_the_normal() {
    let mold = table();
    // Predicted: a flat 0.3 m square sheet at z = 0.1 (2 cm mesh); seen: 15 mm higher.
    let n = 16;
    let h = 0.02;
    let mut predicted = Vec::new();
    for i in 0..n {
        for j in 0..n {
            predicted.push(Point3::new(i as f64 * h, j as f64 * h, 0.1));
        }
    }
    let mut tris = Vec::new();
    for i in 0..n - 1 {
        for j in 0..n - 1 {
            let a = i * n + j;
            tris.push([a, a + n, a + n + 1]);
            tris.push([a, a + n + 1, a + 1]);
        }
    }
    let seen: Vec<[f32; 3]> = grid(0.0, 0.15, 0.004)
        .iter()
        .map(|p| [(p.x + 0.15) as f32, (p.y + 0.15) as f32, 0.115f32])
        .collect();
    let sheet = process(
        &[SensorCloud {
            sensor_id: "s".into(),
            points: seen,
            sensor_to_cell: Pose::identity(),
        }],
        &mold,
        &CloudParams::default(),
    )
    .unwrap();
    let free = vec![true; predicted.len()];
    let o = estimate(&predicted, &tris, &free, h, &sheet, &ShapeParams::default());
    assert!(o.coverage > 0.95, "{}", o.coverage);
    for (p, q) in predicted.iter().zip(&o.positions) {
        assert!((q.z - 0.115).abs() < 1e-3, "{q}");
        assert!((q.x - p.x).abs() < 1e-9 && (q.y - p.y).abs() < 1e-9);
    }
    assert!(
        (o.deviation_p95_m - 0.015).abs() < 1e-3,
        "{}",
        o.deviation_p95_m
    );
}

#[test]
fn depth_sensor_noise_grows_with_the_square_of_the_range() {
    // A plane 1.5 m in front of the sensor (looking straight down at z = 0).
    let plane = trimesh(
        &[
            Point3::new(-3.0, -3.0, 0.0),
            Point3::new(3.0, -3.0, 0.0),
            Point3::new(3.0, 3.0, 0.0),
            Point3::new(-3.0, 3.0, 0.0),
        ],
        &[[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    let d = 1.5;
    let mut s = DepthSensor::look_at("down", Point3::new(0.0, 0.0, d), Point3::zeros(), 100, 100);
    s.fov_x_rad = 10f64.to_radians();
    let pts = render(&s, &[&plane], &mut Rng::new(3));
    let returned = pts.len() as f64 / 10_000.0;
    assert!((returned - 0.98).abs() < 0.01, "return rate {returned}");
    // Along each ray the range is d / cos θ; the z error in the sensor frame is the noise.
    let errs: Vec<f64> = pts
        .iter()
        .map(|p| {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let truth = d / (v.z / v.norm());
            v.norm() - truth
        })
        .collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let sd = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errs.len() as f64).sqrt();
    let expected = 0.002 * d * d;
    assert!(mean.abs() < 0.1 * expected, "bias {mean}");
    assert!((sd / expected - 1.0).abs() < 0.1, "σ {sd} vs {expected}");
}

#[test]
fn material_error_experiment_continues_corrects_and_halts() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_layup"))
        .args([
            "experiment",
            "material-error",
            concat!(env!("CARGO_MANIFEST_DIR"), "/examples/table_job.json"),
            "--pixels",
            "120x90",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let run = |level: f64, dir: &str| -> Vec<&serde_json::Value> {
        rows.iter()
            .filter(|r| r["error"].as_f64() == Some(level) && r["direction"] == dir)
            .collect()
    };
    // The sensors see the robots too: every observation had arm points, masked out.
    for r in &rows {
        assert!(r["on_robots"].as_u64().unwrap() > 100, "{r}");
    }
    // 0 %: case 1 at every stage.
    let exact = run(0.0, "exact");
    assert_eq!(exact.len(), 3);
    assert!(
        exact.iter().all(|r| r["decision"] == "continue"),
        "{exact:?}"
    );
    for dir in ["softer+heavier", "stiffer+lighter"] {
        // 10 %: corrections that validate; every stage ends in continue.
        let r = run(0.1, dir);
        assert!(r.iter().any(|r| r["decision"] == "correct"), "{r:?}");
        assert!(r.iter().all(|r| r["decision"] != "halt"), "{r:?}");
        for stage in 0..3 {
            let last = r.iter().rfind(|x| x["stage"] == stage).unwrap();
            assert_eq!(last["decision"], "continue", "{dir} stage {stage}: {r:?}");
        }
        // The force-implied material error is close to the true 10 %.
        let first = r[0]["material_error_estimate"].as_f64().unwrap().abs();
        assert!((first - 0.1).abs() < 0.02, "{dir}: estimate {first}");
        // Later stages start from the material the first correction estimated and still
        // judge against the plan's (nominal) reference: they read the same 10 %.
        for c in r.iter().filter(|x| x["decision"] == "correct") {
            let e = c["material_error_estimate"].as_f64().unwrap().abs();
            assert!(
                (e - 0.1).abs() < 0.025,
                "{dir} stage {}: estimate {e}",
                c["stage"]
            );
        }
        // 20 %: halt, with the estimate (refined by re-simulation beyond the tolerance) close
        // to the true 20 %.
        let r = run(0.2, dir);
        assert_eq!(r.last().unwrap()["decision"], "halt", "{r:?}");
        let est = r.last().unwrap()["material_error_estimate"]
            .as_f64()
            .unwrap()
            .abs();
        assert!((est - 0.2).abs() < 0.02, "{dir}: estimate {est}");
        assert!(
            r.last().unwrap()["reason"]
                .as_str()
                .unwrap()
                .contains("material_error")
        );
    }
}

/// The table job planned in-process, and a monitoring session over its plan.
fn table_session() -> layup::monitor::MonitorSession {
    table_session_and_plan().0
}

fn table_session_and_plan() -> (layup::monitor::MonitorSession, layup::planner::Plan) {
    use layup::input::{JobDoc, mold_inline};
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    let doc = JobDoc::from_json(&text).unwrap();
    let mold = mold_inline(&doc.mold, &MoldLimits::default())
        .unwrap()
        .unwrap();
    let job = doc.build(mold).unwrap();
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let plan = layup::planner::plan(&job, &|_| {}, &cancel).unwrap();
    let archive = layup::monitor::StageArchive::from_plan(&job.part, &plan);
    (
        layup::monitor::MonitorSession::new(std::sync::Arc::new(job), archive),
        plan,
    )
}

/// An observation of `stage` made of one cell-frame cloud, with the joint angles the cell
/// reports (if any).
fn cloud_observation(
    stage: usize,
    points: &[[f32; 3]],
    joints: Option<Vec<Vec<f64>>>,
) -> layup::monitor::ObservationInput {
    layup::monitor::ObservationInput {
        stage,
        clouds: vec![SensorCloud {
            sensor_id: "cell".into(),
            points: points.to_vec(),
            sensor_to_cell: Pose::identity(),
        }],
        joints,
        ..Default::default()
    }
}

/// Points on the predicted sheet of a stage: its vertices and, per triangle, a barycentric
/// grid of `k` steps per edge (m, cell frame).
fn sheet_points(vertices: &[[f64; 3]], triangles: &[[usize; 3]], k: usize) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    for t in triangles {
        let [a, b, c] = t.map(|i| Vector3::from(vertices[i]));
        for i in 0..=k {
            for j in 0..=(k - i) {
                let (u, v) = (i as f64 / k as f64, j as f64 / k as f64);
                let p = a + (b - a) * u + (c - a) * v;
                out.push([p.x as f32, p.y as f32, p.z as f32]);
            }
        }
    }
    out
}

/// A real cell's cloud has the robots in it: the arms reach over the sheet to the grippers.
/// Points on 5 cm tubes around each arm's links (the straight lines between its joint frames,
/// from `joint_frames` at the plan's joint angles) and on a 3 cm tube around each tool from
/// the flange to 6 cm short of the TCP, added to a dense sampling of the stage's predicted
/// sheet: without the mask (radii 0) their distance from the sheet puts the deviation beyond
/// its halt limit; with the default mask they are removed and the stage continues.
#[test]
fn the_robots_in_the_cloud_are_masked_out_and_the_stage_continues() {
    use layup::monitor::Case;
    let (mut s, plan) = table_session_and_plan();
    let stage = 1;
    let planned = &plan.stages[stage];
    let mut points = sheet_points(&planned.vertices, &s.job().part.model.mesh().triangles, 10);
    let sheet_count = points.len();
    let mut rng = Rng::new(7);
    for (r, setup) in s.job().robots.clone().iter().enumerate() {
        let q = &planned.grasps[r].joints;
        assert_eq!(q.len(), setup.arm.dof(), "the plan has joint angles");
        points.extend(arm_points(setup, q, &mut rng));
    }
    let robot_count = points.len() - sheet_count;
    assert!(robot_count > sheet_count / 5, "{robot_count} robot points");
    let observe = |points: &[[f32; 3]]| cloud_observation(stage, points, None);
    let observation = observe(&points);
    // The sheet alone: the mask takes (almost) none of it, the grasped edge included.
    let alone = s.observe(&observe(&points[..sheet_count])).unwrap();
    let alone_stats = alone.cloud.as_ref().unwrap();
    assert!(
        alone_stats.on_robots * 100 < alone_stats.after_voxel,
        "{alone_stats}"
    );
    assert_eq!(alone.intervention.case, Case::Continue);

    s.params.robot_mask_link_radius_m = 0.0;
    s.params.robot_mask_tool_radius_m = 0.0;
    let unmasked = s.observe(&observation).unwrap();
    assert_eq!(unmasked.cloud.as_ref().unwrap().on_robots, 0);
    let p95 = unmasked.deviation_p95_m.unwrap();
    assert!(p95 > s.params.deviation_halt_m, "unmasked p95 {p95} m");
    assert_eq!(unmasked.intervention.case, Case::Halt);

    let defaults = layup::monitor::MonitorParams::default();
    s.params.robot_mask_link_radius_m = defaults.robot_mask_link_radius_m;
    s.params.robot_mask_tool_radius_m = defaults.robot_mask_tool_radius_m;
    let masked = s.observe(&observation).unwrap();
    let stats = masked.cloud.as_ref().unwrap();
    let p95 = masked.deviation_p95_m.unwrap();
    assert!(p95 < 0.005, "masked p95 {p95} m ({stats})");
    assert!(stats.on_robots > 0, "{stats}");
    assert_eq!(masked.coverage, alone.coverage);
    assert_eq!(
        masked.intervention.case,
        Case::Continue,
        "{}",
        masked.intervention.reason
    );
}

/// Points a depth sensor sees of an arm at joint angles `q` (rad): 5 cm tubes around the
/// straight lines between its joint frames (`joint_frames`) and a 3 cm tube around its tool
/// from the flange to 6 cm short of the TCP (cell frame, m).
fn arm_points(setup: &layup::robot::RobotSetup, q: &[f64], rng: &mut Rng) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    let mut tube = |a: Vector3<f64>, b: Vector3<f64>, radius: f64| {
        let axis = b - a;
        let (n1, n2) = layup::robot::Capsule {
            a,
            b,
            radius_m: radius,
        }
        .axis_frame();
        for _ in 0..(axis.norm() * 4000.0) as usize {
            let t = rng.uniform();
            let phi = std::f64::consts::TAU * rng.uniform();
            let p = a + axis * t + (n1 * phi.cos() + n2 * phi.sin()) * radius;
            out.push([p.x as f32, p.y as f32, p.z as f32]);
        }
    };
    let frames: Vec<Vector3<f64>> = layup::robot::joint_frames(&setup.arm, q)
        .iter()
        .map(|f| setup.base.transform_point(&f.translation))
        .collect();
    for w in frames.windows(2) {
        if (w[1] - w[0]).norm() > 1e-6 {
            tube(w[0], w[1], 0.05);
        }
    }
    let flange = *frames.last().unwrap();
    let tcp = setup.tcp_pose(q).translation;
    tube(flange, tcp + (flange - tcp).normalize() * 0.06, 0.03);
    out
}

/// A cell that reports its joint angles gets its arms masked where they are: arms seen 0.4 rad
/// about their base joint from where the plan's angles put them (a redundant arm's elbow, or a
/// cell that went another way) are not masked at the plan's angles — their points read as
/// deviation and halt — and are masked at the reported ones, which must fit the arms.
#[test]
fn reported_joint_angles_place_the_robot_mask() {
    use layup::monitor::{Case, ObservationError};
    let (mut s, plan) = table_session_and_plan();
    let stage = 1;
    let planned = &plan.stages[stage];
    let mut points = sheet_points(&planned.vertices, &s.job().part.model.mesh().triangles, 10);
    let mut rng = Rng::new(9);
    let mut elsewhere = Vec::new();
    for (r, setup) in s.job().robots.clone().iter().enumerate() {
        let mut q = planned.grasps[r].joints.clone();
        q[0] += 0.4;
        points.extend(arm_points(setup, &q, &mut rng));
        elsewhere.push(q);
    }
    let observe = |joints: Option<Vec<Vec<f64>>>| cloud_observation(stage, &points, joints);
    let at_plan = s.observe(&observe(None)).unwrap();
    assert_eq!(at_plan.intervention.case, Case::Halt);
    assert!(at_plan.deviation_p95_m.unwrap() > s.params.deviation_halt_m);
    let reported = s.observe(&observe(Some(elsewhere.clone()))).unwrap();
    assert_eq!(
        reported.intervention.case,
        Case::Continue,
        "{}",
        reported.intervention.reason
    );
    assert!(reported.deviation_p95_m.unwrap() < 0.005);
    assert!(reported.cloud.unwrap().on_robots > at_plan.cloud.unwrap().on_robots);
    // Angles that do not fit the arms are refused naming the robot.
    let mut short = elsewhere.clone();
    short[1].pop();
    assert_eq!(
        s.observe(&observe(Some(short))).unwrap_err(),
        ObservationError::JointsDof {
            robot: 1,
            got: 5,
            dof: 6,
            model: "ur10".into()
        }
    );
    assert!(matches!(
        s.observe(&observe(Some(elsewhere[..1].to_vec()))),
        Err(ObservationError::JointsCount { got: 1, robots: 2 })
    ));
}

#[test]
fn forces_that_tell_the_grippers_position_more_than_the_material_do_not_correct() {
    use layup::monitor::{Case, ObservationInput};
    let stage = 0;
    let mut s = table_session();
    let grasps = s.grasps(stage).to_vec();
    // The "real" sheet 10 % softer and heavier, held exactly at the plan's grasps.
    let real = s.perturbed(-0.1, 0.1).unwrap();
    let forces = s.resimulate_with(&real, stage, &grasps).unwrap().forces;
    let obs = ObservationInput {
        stage,
        forces: forces.iter().copied().map(Some).collect(),
        ..ObservationInput::default()
    };
    // Commanded poses taken as exact (the default): a material error, corrected.
    let out = s.observe(&obs).unwrap();
    assert_eq!(
        out.intervention.case,
        Case::Correct,
        "{}",
        out.intervention.reason
    );
    // With the robots' repeatability set, the material band widens by twice the force change
    // 0.1 mm of gripper travel along the pulls makes, over the force change per unit material
    // error (both re-simulated here independently).
    let u = 1e-4;
    let mut s = table_session();
    s.params.grasp_position_uncertainty_m = u;
    let base = s.resimulate(stage, &grasps).unwrap().forces;
    let pulled: Vec<_> = grasps
        .iter()
        .zip(&base)
        .map(|(g, f)| {
            let mut g = *g;
            g.pose.translation += f.normalize() * u;
            g
        })
        .collect();
    let moved = s.resimulate(stage, &pulled).unwrap().forces;
    let soft = s
        .resimulate_with(&s.perturbed(-0.05, 0.05).unwrap(), stage, &grasps)
        .unwrap()
        .forces;
    let norm = |a: &[nalgebra::Vector3<f64>], b: &[nalgebra::Vector3<f64>]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm_squared())
            .sum::<f64>()
            .sqrt()
    };
    let sigma = norm(&moved, &base) / (norm(&soft, &base) / 0.05);
    // On the table job's near-taut chord the pulls change by far more than 10 % of material
    // would change them.
    assert!(sigma > 0.1, "σ {sigma}");
    let out = s.observe(&obs).unwrap();
    let i = &out.intervention;
    assert_eq!(i.case, Case::Continue, "{}", i.reason);
    let m = i
        .errors
        .iter()
        .find(|e| e.name == "material_error")
        .unwrap();
    assert!((m.observed - 0.1).abs() < 0.02, "{}", m.observed);
    let expected = s.params.material_tolerance_rel + 2.0 * sigma;
    assert!(
        (m.tolerance - expected).abs() < 1e-6 * expected,
        "{} vs {expected}",
        m.tolerance
    );
}

/// The decision on an observation of the gripper forces (N) alone at `stage`.
fn observe_forces(
    s: &mut layup::monitor::MonitorSession,
    stage: usize,
    forces: &[nalgebra::Vector3<f64>],
) -> layup::monitor::Intervention {
    s.observe(&layup::monitor::ObservationInput {
        stage,
        forces: forces.iter().copied().map(Some).collect(),
        ..Default::default()
    })
    .unwrap()
    .intervention
}

/// `delta` (a change of the gripper forces at `stage`, N) with whatever either material
/// direction (softer + heavier, stiffer + lighter: the re-simulated force changes of a ±5 %
/// error) would explain taken out (Gram-Schmidt): a change no material error explains.
fn without_material(
    s: &layup::monitor::MonitorSession,
    stage: usize,
    grasps: &[layup::part::Grasp],
    base: &[nalgebra::Vector3<f64>],
    mut delta: Vec<nalgebra::Vector3<f64>>,
) -> Vec<nalgebra::Vector3<f64>> {
    use nalgebra::Vector3;
    let dir = |bending: f64, density: f64| -> Vec<Vector3<f64>> {
        let f = s
            .resimulate_with(&s.perturbed(bending, density).unwrap(), stage, grasps)
            .unwrap()
            .forces;
        f.iter().zip(base).map(|(a, b)| a - b).collect()
    };
    let dot = |a: &[Vector3<f64>], b: &[Vector3<f64>]| -> f64 {
        a.iter().zip(b).map(|(x, y)| x.dot(y)).sum()
    };
    let soft = dir(-0.05, 0.05);
    let mut stiff = dir(0.05, -0.05);
    let k = dot(&stiff, &soft) / dot(&soft, &soft);
    for (x, y) in stiff.iter_mut().zip(&soft) {
        *x -= y * k;
    }
    for d in [&soft, &stiff] {
        let k = dot(&delta, d) / dot(d, d);
        for (x, y) in delta.iter_mut().zip(d.iter()) {
            *x -= y * k;
        }
    }
    delta
}

#[test]
fn forces_off_in_a_way_no_material_explains_move_the_grippers_along_their_pulls() {
    use layup::monitor::Case;
    use nalgebra::Vector3;
    let mut s = table_session();
    // Both grippers pulling harder along their own forces, with whatever either material
    // direction would explain taken out: a change no material error explains. Whether such a change is left depends on the state (where a material error changes both
    // pulls along themselves, little is): the first stage of the plan where the change left
    // still raises both pulls is used.
    let unexplained = |s: &layup::monitor::MonitorSession, stage: usize| {
        let grasps = s.grasps(stage).to_vec();
        let base = s.resimulate(stage, &grasps).unwrap().forces;
        let delta = without_material(s, stage, &grasps, &base, base.clone());
        // Scaled so that gripper 0's force is 30 % of its reaction off: beyond the 20 %
        // tolerance, within the 50 % halt.
        let scale = 0.3 * base[0].norm() / delta[0].norm();
        let observed: Vec<Vector3<f64>> = base
            .iter()
            .zip(&delta)
            .map(|(b, d)| b + d * scale)
            .collect();
        let raises_both = observed.iter().zip(&base).all(|(o, b)| o.norm() > b.norm());
        let within_halt = delta[1].norm() * scale < 0.5 * base[1].norm();
        (raises_both && within_halt).then_some((grasps, base, observed))
    };
    let (stage, (grasps, base, observed)) = (0..s.stages())
        .find_map(|t| unexplained(&s, t).map(|x| (t, x)))
        .expect("a stage where an unexplained change raises both pulls");
    let i = &observe_forces(&mut s, stage, &observed);
    assert_eq!(i.case, Case::Correct, "{}", i.reason);
    assert!(i.reason.contains("force[0]"), "{}", i.reason);
    let m = i
        .errors
        .iter()
        .find(|e| e.name == "material_error")
        .unwrap();
    assert!(m.error.abs() < 1e-6, "material {}", m.error);
    // Each gripper moved along its pull, both by the same distance.
    let after = i.corrected.as_ref().unwrap();
    let moves: Vec<Vector3<f64>> = grasps
        .iter()
        .zip(after)
        .map(|(b, a)| a.pose.translation - b.pose.translation)
        .collect();
    for (mv, f) in moves.iter().zip(&base) {
        assert!(mv.norm() > 0.0);
        assert!(mv.normalize().dot(&f.normalize()).abs() > 1.0 - 1e-9);
    }
    assert!((moves[0].norm() - moves[1].norm()).abs() < 1e-12);
    // The model at the corrected grasps pulls less by the observed bias (mean magnitudes).
    let mean = |f: &[Vector3<f64>]| f.iter().map(|f| f.norm()).sum::<f64>() / f.len() as f64;
    let target = 2.0 * mean(&base) - mean(&observed);
    let got = mean(&i.resim.as_ref().unwrap().forces);
    assert!((got - target).abs() < 0.02 * target, "{got} vs {target}");
}

#[test]
fn a_later_stage_reading_is_averaged_with_the_estimate_an_earlier_correction_made() {
    use layup::monitor::{Case, ObservationInput};
    let mut s = table_session();
    let material = |i: &layup::monitor::Intervention| -> (f64, f64) {
        let m = i
            .errors
            .iter()
            .find(|e| e.name == "material_error")
            .unwrap();
        (m.observed, m.tolerance)
    };
    let forces_of = |s: &layup::monitor::MonitorSession, stage: usize, err: f64| {
        let real = s.perturbed(-err, err).unwrap();
        s.resimulate_with(&real, stage, s.grasps(stage))
            .unwrap()
            .forces
            .into_iter()
            .map(Some)
            .collect::<Vec<_>>()
    };
    // Stage 0: the sheet 10 % softer and heavier, read and corrected.
    let forces = forces_of(&s, 0, 0.1);
    let out = s
        .observe(&ObservationInput {
            stage: 0,
            forces,
            ..ObservationInput::default()
        })
        .unwrap();
    assert_eq!(
        out.intervention.case,
        Case::Correct,
        "{}",
        out.intervention.reason
    );
    let (m0, tol0) = material(&out.intervention);
    assert!((m0 - 0.1).abs() < 0.02, "{m0}");
    // Stage 1: forces made with 16 % (a stage whose forces read more than the sheet has).
    let forces = forces_of(&s, 1, 0.16);
    let out = s
        .observe(&ObservationInput {
            stage: 1,
            forces,
            ..ObservationInput::default()
        })
        .unwrap();
    let i = &out.intervention;
    assert_ne!(i.case, Case::Halt, "{}", i.reason);
    let (m1, tol1) = material(i);
    // Each tolerance is the 5 % band plus twice the reading's standard uncertainty; the
    // stage-1 value is the inverse-variance mean of the stage-0 estimate and a stage-1 reading
    // r with uncertainty u: 1/u1² = 1/u0² + 1/u², m1 = u1² (m0/u0² + r/u²). Solved for r, it
    // must be the 16 % the forces were made with.
    let band = s.params.material_tolerance_rel;
    let (u0, u1) = ((tol0 - band) / 2.0, (tol1 - band) / 2.0);
    assert!(u1 < u0, "u1 {u1} not below u0 {u0}");
    let w = 1.0 / (u1 * u1) - 1.0 / (u0 * u0);
    let r = (m1 / (u1 * u1) - m0 / (u0 * u0)) / w;
    assert!((r - 0.16).abs() < 0.025, "reading {r} (m0 {m0}, m1 {m1})");
    assert!(m1 > m0 && m1 < r, "{m0} < {m1} < {r}");
}

#[test]
fn forces_off_in_opposite_senses_move_each_gripper_by_its_own_distance() {
    use layup::monitor::Case;
    use nalgebra::Vector3;
    let stage = 0;
    let mut s = table_session();
    let grasps = s.grasps(stage).to_vec();
    let base = s.resimulate(stage, &grasps).unwrap().forces;
    // Gripper 0 pulling harder along its force and gripper 1 less along its own, with whatever
    // either material direction would explain taken out.
    let delta = without_material(&s, stage, &grasps, &base, vec![base[0], -base[1]]);
    let observed: Vec<Vector3<f64>> = {
        // Scaled so that the larger force error is 30 % of its reaction: beyond the 20 %
        // tolerance, within the 50 % halt.
        let rel = (delta[0].norm() / base[0].norm()).max(delta[1].norm() / base[1].norm());
        base.iter()
            .zip(&delta)
            .map(|(b, d)| b + d * (0.3 / rel))
            .collect()
    };
    let sense: Vec<f64> = observed
        .iter()
        .zip(&base)
        .map(|(o, b)| o.norm() - b.norm())
        .collect();
    assert!(sense[0] > 0.0 && sense[1] < 0.0, "{sense:?}");
    let i = &observe_forces(&mut s, stage, &observed);
    assert_eq!(i.case, Case::Correct, "{}", i.reason);
    // Each gripper moved along its own pull: gripper 0 gives, gripper 1 pulls further.
    let after = i.corrected.as_ref().unwrap();
    for (k, ((b, a), f)) in grasps.iter().zip(after).zip(&base).enumerate() {
        let mv = a.pose.translation - b.pose.translation;
        assert!(mv.norm() > 0.0, "gripper {k} did not move");
        let along = mv.normalize().dot(&f.normalize());
        assert!(along.abs() > 1.0 - 1e-9, "gripper {k}: {along}");
        assert_eq!(along > 0.0, sense[k] < 0.0, "gripper {k}: {along}");
    }
    // Each gripper's target: the reference pull less what the real sheet pulls more than the
    // model did at the executed grasps. The table job holds its sheet as a chord between the
    // two grippers, whose pulls go up and down together (0.1 mm of either one changes both by
    // newtons), so the targets are not reachable there (the largest relative gap goes from
    // 0.34 to 0.30); the correction must bring that gap down, and the search's own convergence
    // to the exact answer of a coupled response is tested in `monitor::restore`.
    let got = &i.resim.as_ref().unwrap().forces;
    let target: Vec<f64> = (0..2)
        .map(|k| 2.0 * base[k].norm() - observed[k].norm())
        .collect();
    let gap = |f: &[Vector3<f64>]| -> f64 {
        (0..2)
            .map(|k| (f[k].norm() - target[k]).abs() / target[k])
            .fold(0.0, f64::max)
    };
    assert!(
        gap(got) < gap(&base),
        "gap {} at the correction vs {} at the executed grasps",
        gap(got),
        gap(&base)
    );
}

#[test]
fn a_robot_commanded_away_from_the_stage_grasp_halts_before_anything_is_judged() {
    use layup::monitor::{Case, ObservationInput};
    let mut s = table_session();
    let stage = 1;
    let planned: Vec<_> = s.grasps(stage).iter().map(|g| g.pose).collect();
    let forces = s.resimulate(stage, s.grasps(stage)).unwrap().forces;
    let observe = |s: &mut layup::monitor::MonitorSession, poses: Vec<layup::robot::Pose>| {
        s.observe(&ObservationInput {
            stage,
            forces: forces.iter().map(|f| Some(*f)).collect(),
            commanded: Some(poses),
            ..ObservationInput::default()
        })
        .unwrap()
        .intervention
    };
    // The plan's own poses and forces: continue.
    assert_eq!(observe(&mut s, planned.clone()).case, Case::Continue);
    // Robot 1 commanded 0.15 m above its grasp (the default limit is 0.1 m): halt, naming it,
    // with the offset as the error.
    let mut up = planned.clone();
    up[1].translation.z += 0.15;
    let i = observe(&mut s, up);
    assert_eq!(i.case, Case::Halt, "{}", i.reason);
    assert!(!i.uncorrectable);
    assert!(
        i.reason.contains("robot 1 was commanded 0.150 m"),
        "{}",
        i.reason
    );
    assert_eq!(i.errors.len(), 1, "{:?}", i.errors);
    assert_eq!(i.errors[0].name, "commanded_offset[1]");
    assert!((i.errors[0].error - 0.15).abs() < 1e-9);
    // Robot 0 turned by 0.5 rad about its tool axis (limit 0.35 rad): halt.
    let mut turned = planned.clone();
    turned[0].rotation *= nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.5);
    let i = observe(&mut s, turned);
    assert_eq!(i.case, Case::Halt, "{}", i.reason);
    assert_eq!(i.errors[0].name, "commanded_rotation[0]");
    assert!((i.errors[0].error - 0.5).abs() < 1e-9);
    // A pose no arithmetic compares (NaN) is no grasp of this stage either.
    let mut nan = planned.clone();
    nan[0].translation.x = f64::NAN;
    assert_eq!(observe(&mut s, nan).case, Case::Halt);
    // 5 cm off is within the limit: judged as usual (here: the plan's forces, continue).
    let mut near = planned.clone();
    near[0].translation.y += 0.05;
    let i = observe(&mut s, near);
    assert!(
        !i.errors.iter().any(|e| e.name.starts_with("commanded")),
        "{}",
        i.reason
    );
}

#[test]
fn a_stage_the_model_cannot_settle_halts_saying_so() {
    use layup::monitor::{Case, MonitorSession, ObservationInput};
    let stage = 0;
    let s = table_session();
    let reference = s.resimulate(stage, s.grasps(stage)).unwrap().forces;
    // The grippers commanded 5 cm apart along their pulls, and a solver budget of 3 Newton
    // iterations per solve (the job's `max_newton_iterations`, which re-simulations share with
    // the planner): held vertices move at most 5 mm per iteration, so the model cannot get
    // there — what a state the FEM does not settle looks like to the monitor.
    let commanded: Vec<_> = s
        .grasps(stage)
        .iter()
        .zip(&reference)
        .map(|(g, f)| {
            let mut pose = g.pose;
            pose.translation += f.normalize() * 0.05;
            pose
        })
        .collect();
    let mut job = (**s.job()).clone();
    job.search.max_newton_iterations = 3;
    let archive = (0..s.stages())
        .map(|t| layup::monitor::StageArchive {
            grasps: s.grasps(t).to_vec(),
            positions: s.resimulate(t, s.grasps(t)).unwrap().positions,
            report: Default::default(),
            forces: s.resimulate(t, s.grasps(t)).unwrap().forces,
            joints: Vec::new(),
        })
        .collect();
    let mut s = MonitorSession::new(std::sync::Arc::new(job), archive);
    let mut at = s.grasps(stage).to_vec();
    for (g, p) in at.iter_mut().zip(&commanded) {
        g.pose = *p;
    }
    assert!(s.resimulate(stage, &at).is_none());
    // Forces 30 % over the plan's: beyond the 20 % tolerance, within the 50 % halt.
    let out = s
        .observe(&ObservationInput {
            stage,
            forces: reference.iter().map(|f| Some(f * 1.3)).collect(),
            commanded: Some(commanded),
            ..ObservationInput::default()
        })
        .unwrap();
    let i = &out.intervention;
    assert_eq!(i.case, Case::Halt, "{}", i.reason);
    assert!(i.uncorrectable, "no rule could act: {}", i.reason);
    assert!(
        i.reason.starts_with("the model could not be re-simulated"),
        "{}",
        i.reason
    );
    assert!(i.reason.contains("force[0]"), "{}", i.reason);
}

#[test]
fn more_droop_than_predicted_spreads_the_grippers_along_the_edge() {
    use layup::monitor::{Case, ObservationInput};
    let mut s = table_session();
    let stage = 1;
    let before = s.grasps(stage).to_vec();
    let droop = s.resimulate(stage, &before).unwrap().report;
    let d0 = droop
        .get(layup::constraints::ConstraintKind::Droop)
        .unwrap()
        .value
        .unwrap();
    // 3 cm more droop than predicted: beyond the 2 cm tolerance, within the 6 cm halt limit.
    let out = s
        .observe(&ObservationInput {
            stage,
            measured: vec![("droop".into(), d0 + 0.03)],
            ..ObservationInput::default()
        })
        .unwrap();
    let i = &out.intervention;
    assert_eq!(i.case, Case::Correct, "{}", i.reason);
    let after = i.corrected.as_ref().unwrap();
    // Gain 1: each gripper moves 3 cm outward along the edge, away from the other.
    let mid = (before[0].at.s_m + before[1].at.s_m) / 2.0;
    for (b, a) in before.iter().zip(after) {
        let outward = (b.at.s_m - mid).signum();
        assert!(
            ((a.at.s_m - b.at.s_m) * outward - 0.03).abs() < 1e-9,
            "{} → {}",
            b.at.s_m,
            a.at.s_m
        );
        assert!(((a.pose.translation - b.pose.translation).norm() - 0.03).abs() < 1e-9);
        assert_eq!(a.pose.translation.z, b.pose.translation.z);
    }
    // The corrected grasps are the stage's grasps now; the same droop again continues (the
    // reference carries the observed bias).
    assert_eq!(s.grasps(stage), &after[..]);
    let again = s.resimulate(stage, after).unwrap().report;
    let expected = again
        .get(layup::constraints::ConstraintKind::Droop)
        .unwrap()
        .value
        .unwrap()
        + 0.03;
    let out = s
        .observe(&ObservationInput {
            stage,
            measured: vec![("droop".into(), expected)],
            ..ObservationInput::default()
        })
        .unwrap();
    assert_eq!(
        out.intervention.case,
        Case::Continue,
        "{}",
        out.intervention.reason
    );
}

#[test]
fn sheet_closer_to_the_mold_raises_the_grippers_and_far_off_halts() {
    use layup::constraints::ConstraintKind;
    use layup::monitor::{Case, ObservationInput};
    let mut s = table_session();
    let stage = 0;
    let before = s.grasps(stage).to_vec();
    let r = s.resimulate(stage, &before).unwrap().report;
    let d5 = r
        .get(ConstraintKind::UndrapedDistance)
        .unwrap()
        .value
        .unwrap();
    let out = s
        .observe(&ObservationInput {
            stage,
            measured: vec![("undraped_distance".into(), d5 - 0.015)],
            ..ObservationInput::default()
        })
        .unwrap();
    let i = &out.intervention;
    assert_eq!(i.case, Case::Correct, "{}", i.reason);
    for (b, a) in before.iter().zip(i.corrected.as_ref().unwrap()) {
        assert!((a.pose.translation.z - b.pose.translation.z - 0.015).abs() < 1e-9);
        assert_eq!(a.at.s_m, b.at.s_m);
    }
    // 10 cm more droop than predicted is beyond the halt limit (3 × 2 cm).
    let g2 = s.grasps(2).to_vec();
    let r2 = s.resimulate(2, &g2).unwrap().report;
    let d6 = r2.get(ConstraintKind::Droop).unwrap().value.unwrap();
    let out = s
        .observe(&ObservationInput {
            stage: 2,
            measured: vec![("droop".into(), d6 + 0.1)],
            ..ObservationInput::default()
        })
        .unwrap();
    assert_eq!(out.intervention.case, Case::Halt);
    assert!(!out.intervention.uncorrectable, "a halt-limit halt");
    assert!(
        out.intervention.reason.contains("droop"),
        "{}",
        out.intervention.reason
    );
    // Observations that cannot be judged.
    assert!(
        s.observe(&ObservationInput {
            stage: 5,
            ..ObservationInput::default()
        })
        .is_err()
    );
    assert!(
        s.observe(&ObservationInput {
            stage: 0,
            ..ObservationInput::default()
        })
        .is_err()
    );
}

#[test]
fn the_jobs_monitor_section_sets_tolerances_and_is_checked() {
    use layup::input::{JobDoc, mold_inline};
    use layup::monitor::{Case, ObservationInput};
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/table_job.json"
    ))
    .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["monitor"] = serde_json::json!({"tolerance_droop_m": 0.05});
    let doc = JobDoc::from_json(&v.to_string()).unwrap();
    let mold = mold_inline(&doc.mold, &MoldLimits::default())
        .unwrap()
        .unwrap();
    let job = doc.build(mold.clone()).unwrap();
    assert_eq!(job.monitor.tolerance_droop_m, 0.05);
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let plan = layup::planner::plan(&job, &|_| {}, &cancel).unwrap();
    let archive = layup::monitor::StageArchive::from_plan(&job.part, &plan);
    let d0 = archive[1]
        .report
        .get(layup::constraints::ConstraintKind::Droop)
        .unwrap()
        .value
        .unwrap();
    let mut s = layup::monitor::MonitorSession::new(std::sync::Arc::new(job), archive);
    // 3 cm more droop is within this job's 5 cm tolerance.
    let out = s
        .observe(&ObservationInput {
            stage: 1,
            measured: vec![("droop".into(), d0 + 0.03)],
            ..ObservationInput::default()
        })
        .unwrap();
    assert_eq!(
        out.intervention.case,
        Case::Continue,
        "{}",
        out.intervention.reason
    );
    // Out-of-range settings are refused naming the field.
    v["monitor"] = serde_json::json!({"halt_factor": 0.5});
    let e = JobDoc::from_json(&v.to_string())
        .unwrap()
        .build(mold.clone())
        .err()
        .unwrap();
    assert_eq!(e.field, "monitor.halt_factor");
    for (field, bad) in [
        ("material_halt_rel", serde_json::json!(0.01)),
        ("grasp_position_uncertainty_m", serde_json::json!(-1e-4)),
        ("grasp_position_uncertainty_m", serde_json::json!(0.5)),
        ("robot_mask_link_radius_m", serde_json::json!(-0.01)),
        ("robot_mask_tool_radius_m", serde_json::json!(0.8)),
        ("max_commanded_offset_m", serde_json::json!(0.0)),
        ("max_commanded_rotation_rad", serde_json::json!(-0.1)),
    ] {
        v["monitor"] = serde_json::json!({ field: bad });
        let e = JobDoc::from_json(&v.to_string())
            .unwrap()
            .build(mold.clone())
            .err()
            .unwrap();
        assert_eq!(e.field, format!("monitor.{field}"));
    }
    v["monitor"] = serde_json::json!({"tolerance_drop_m": 0.05});
    assert!(JobDoc::from_json(&v.to_string()).is_err());
}

/// The monitor judges the observed sheet with the supports the plan judged its prediction
/// with, the tacked sheet included (tacked vertices lie on the mold or up to the ply thickness
/// above it). Part B's plan tacks sheet 0.1–0.3 mm above the stringer's wall; counted free,
/// the prediction itself read a mold clearance of 4.4 mm at stage 1 against its archived
/// 12.0 mm, so the exact sheet, seen exactly, halted there. Seen exactly, every stage's
/// measured constraints now read their archived values within 2 mm (the sheet within the
/// 1 cm mold band is not seen and is interpolated: stage 4's draping distance reads +1.0 mm)
/// and every stage continues.
#[test]
fn the_predicted_sheet_seen_exactly_reads_its_archived_constraints_on_part_b() {
    use layup::input::{JobDoc, mold_from_bytes};
    use layup::monitor::{Case, MonitorSession, StageArchive};
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts");
    let text = std::fs::read_to_string(format!("{dir}/part_b.json")).unwrap();
    let stl = std::fs::read(format!("{dir}/part_b.stl")).unwrap();
    let mold = mold_from_bytes(&stl, "part_b.stl", None, None, &MoldLimits::default()).unwrap();
    let job = JobDoc::from_json(&text).unwrap().build(mold).unwrap();
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let plan = layup::planner::plan(&job, &|_| {}, &cancel).unwrap();
    let archive = StageArchive::from_plan(&job.part, &plan);
    let triangles = job.part.model.mesh().triangles.clone();
    let mut s = MonitorSession::new(std::sync::Arc::new(job), archive);
    for (stage, planned) in plan.stages.iter().enumerate() {
        let points = sheet_points(&planned.vertices, &triangles, 6);
        let out = s.observe(&cloud_observation(stage, &points, None)).unwrap();
        let i = &out.intervention;
        assert_eq!(i.case, Case::Continue, "stage {stage}: {}", i.reason);
        for e in &i.errors {
            if !e.name.starts_with("force") && e.name != "material_error" {
                assert!(e.error.abs() < 2e-3, "stage {stage}: {e:?}");
            }
        }
    }
}

/// A re-simulated state (what validates a correction) judges the arms' bodies at the angles the
/// cell takes: the plan's grasps clear; robot 1's grasp moved towards robot 0's by 1 cm more
/// than their wrists' gap in the plan puts the arms into each other, and constraint 8 fails
/// naming both robots.
#[test]
fn a_resimulated_state_with_the_arms_in_each_other_fails_constraint_8() {
    use layup::constraints::ConstraintKind;
    let (session, plan) = table_session_and_plan();
    let grasps = session.grasps(0).to_vec();
    let wrist_gap = plan.stages[0].grasps[1].wrist_clearance_m.unwrap();
    assert!(wrist_gap > 0.0 && wrist_gap < 0.06, "{wrist_gap}");
    let ok = session
        .resimulate(0, &grasps)
        .expect("the plan's state re-simulates");
    assert!(
        ok.report
            .get(ConstraintKind::Manipulability)
            .unwrap()
            .satisfied
    );
    let mut moved = grasps.clone();
    let towards = (grasps[0].pose.translation - grasps[1].pose.translation).normalize();
    moved[1].pose.translation += towards * (wrist_gap + 0.01);
    let r = session
        .resimulate(0, &moved)
        .expect("the moved state re-simulates");
    let m = r.report.get(ConstraintKind::Manipulability).unwrap();
    assert!(!m.satisfied, "{m:?}");
    let why = m.detail.as_deref().unwrap();
    assert!(
        why.starts_with("robot 1") && why.contains("from robot 0"),
        "{why}"
    );
}

/// Constraint 8 along the move a correction commands: with the arms where the plan has them,
/// 3 cm more droop than predicted is corrected (the grippers shifted along the edge); with the
/// cell reporting robot 0 on another inverse-kinematics branch of the same TCP pose (a
/// configuration from which its joint-by-joint move to the corrected grasp swings the arm into
/// the table or the other robot), the same correction is not validated and the halt names that
/// move. Both ends of the move are clear of the mold: only the way between them fails.
#[test]
fn a_correction_whose_move_drives_an_arm_into_the_cell_is_not_sent() {
    use layup::constraints::{ArmChoice, Surroundings};
    use layup::monitor::{Case, StageArchive};
    use layup::robot::{IkParams, solve_ik_all};
    let (session, plan) = table_session_and_plan();
    let job = std::sync::Arc::clone(session.job());
    let archive = StageArchive::from_plan(&job.part, &plan);
    let stage = 1;
    let grasps = session.grasps(stage).to_vec();
    let d0 = resimulated_droop(&session, stage);
    let observe = |joints: Option<Vec<Vec<f64>>>| {
        droop_decision(&job, archive.clone(), stage, d0 + 0.03, joints)
    };
    let planned: Vec<Vec<f64>> = archive[stage].joints.clone();
    let ok = observe(Some(planned.clone()));
    assert_eq!(ok.case, Case::Correct, "{}", ok.reason);
    // The angles sent with the correction put each TCP on its corrected pose.
    let joints = &ok.resim.as_ref().unwrap().joints;
    for ((setup, q), g) in job
        .robots
        .iter()
        .zip(joints)
        .zip(ok.corrected.as_ref().unwrap())
    {
        let (dp, dr) = setup.tcp_pose(q.as_ref().unwrap()).error_to(&g.pose);
        assert!(dp < 1e-6 && dr < 1e-6, "{dp} m, {dr} rad");
    }
    // Robot 0's other branches at its executed pose whose body is clear there.
    let setup = &job.robots[0];
    let target = setup.flange_target(&grasps[0].pose);
    let params = IkParams {
        seeds: 48,
        ..IkParams::default()
    };
    let around = Surroundings {
        mold: &job.part.mold_query,
        sheet: None,
        horizon_m: layup::constraints::ARM_HORIZON_M,
    };
    let mut blocked = 0;
    for b in solve_ik_all(&setup.arm, &target, &params) {
        let far =
            b.q.iter()
                .zip(&planned[0])
                .any(|(x, y)| (x - y).abs() > 0.5);
        let start = vec![Some(b.q.clone()), Some(planned[1].clone())];
        let clear = ArmChoice::at(&job.robots, &grasps, start, &around).clearances[0]
            .is_some_and(|c| c.holds(job.limits.min_arm_clearance_m));
        if !far || !clear {
            continue;
        }
        let i = observe(Some(vec![b.q.clone(), planned[1].clone()]));
        if i.case == Case::Halt {
            assert!(i.uncorrectable, "{}", i.reason);
            assert!(
                i.reason.contains("move to the corrected grasps at stage 1")
                    && i.reason.contains("robot 0"),
                "{}",
                i.reason
            );
            blocked += 1;
        }
    }
    assert!(
        blocked > 0,
        "no branch of robot 0 blocks its move to the correction"
    );
}

/// After a correction the cell goes on from the corrected grasps to the plan's next stage, and
/// that move is checked too. The table job's droop correction at stage 1 spreads the grippers
/// along the edge, so for stage 2 robot 0 lets go and regrasps, joint by joint from its
/// corrected angles to stage 2's. With the plan's stage 2 the correction is sent. With stage
/// 2's predicted sheet altered so that, moving linearly from the corrected sheet to it (as the
/// move check has the sheet move), some of the sheet's vertices pass through the middle of
/// robot 0's upper arm on that joint move — far from every jaw — the correction is not sent
/// and the halt names the onward move and the sheet.
#[test]
fn a_correction_after_which_the_move_to_the_next_stage_is_blocked_is_not_sent() {
    use layup::constraints::jaw_exemption_m;
    use layup::monitor::{Case, StageArchive};
    let (session, plan) = table_session_and_plan();
    let job = std::sync::Arc::clone(session.job());
    let archive = StageArchive::from_plan(&job.part, &plan);
    let stage = 1;
    assert!(archive.len() > stage + 1);
    let d0 = resimulated_droop(&session, stage);
    let observe = |archive: Vec<StageArchive>| {
        droop_decision(
            &job,
            archive,
            stage,
            d0 + 0.03,
            Some(archive_joints(&plan, stage)),
        )
    };
    let ok = observe(archive.clone());
    assert_eq!(ok.case, Case::Correct, "{}", ok.reason);
    let corrected = ok.corrected.as_ref().unwrap();
    let next = &archive[stage + 1];
    assert!(
        (corrected[0].at.s_m - next.grasps[0].at.s_m).abs() > 1e-6,
        "robot 0's corrected grasp point is stage 2's: no regrasp"
    );
    let resim = ok.resim.as_ref().unwrap();
    let setup = &job.robots[0];
    // Robot 0's joint move: each joint the shorter way from the corrected angles.
    let from = resim.joints[0].clone().unwrap();
    let to: Vec<f64> = next.joints[0]
        .iter()
        .zip(&from)
        .map(|(b, a)| b + ((a - b) / std::f64::consts::TAU).round() * std::f64::consts::TAU)
        .collect();
    let upper_arm = |t: f64| {
        let q: Vec<f64> = from.iter().zip(&to).map(|(a, b)| a + t * (b - a)).collect();
        let parts = layup::robot::body_parts(setup, &q, 0.05, 0.05);
        // The longest piece of DH link 1 (the UR10's 0.612 m upper arm).
        let c = parts
            .iter()
            .filter(|(p, _)| *p == layup::robot::BodyPart::Link(1))
            .map(|(_, c)| c)
            .max_by(|x, y| (x.b - x.a).norm().total_cmp(&(y.b - y.a).norm()))
            .expect("link 1");
        0.5 * (c.a + c.b)
    };
    // Vertices far from every jaw at both ends of the move, each sent so that it is on the
    // upper arm's axis at its own fraction t of the move.
    let tcps: Vec<_> = corrected
        .iter()
        .chain(&next.grasps)
        .map(|g| g.pose.translation)
        .collect();
    let reach = job.robots.iter().map(jaw_exemption_m).fold(0.0, f64::max);
    let far = |p: &nalgebra::Vector3<f64>| tcps.iter().all(|t| (p - t).norm() > reach + 0.05);
    let mut altered = archive.clone();
    let mut moved = 0;
    let mut vertices = (0..resim.positions.len()).filter(|&v| far(&resim.positions[v]));
    'fractions: for k in 0..=100 {
        let t = 0.25 + 0.005 * k as f64;
        let p = upper_arm(t);
        for v in vertices.by_ref() {
            let r = resim.positions[v];
            let target = r + (p - r) / t;
            if far(&target) {
                altered[stage + 1].positions[v] = target;
                moved += 1;
                continue 'fractions;
            }
        }
    }
    assert_eq!(moved, 101, "vertices placed");
    let i = observe(altered);
    assert_eq!(i.case, Case::Halt, "{}", i.reason);
    assert!(i.uncorrectable, "{}", i.reason);
    assert!(
        i.reason
            .contains("move from the corrected grasps at stage 1 to stage 2")
            && i.reason.contains("robot 0")
            && i.reason.contains("sheet"),
        "{}",
        i.reason
    );
}

/// After the last stage the cell goes home (with home angles in the job), so a correction there
/// is checked along the retreat from the corrected grasps too. The table job's droop
/// correction at its last stage is sent without home angles and with both UR10s upright at
/// home; with robot 0's home stretched out over the table and tilted down into it (its TCP
/// below the table top; set on the job directly — such a home is refused at submission), the
/// retreat's end runs its arm through the table, the correction is not sent and the halt names
/// the move back home.
#[test]
fn a_correction_at_the_last_stage_whose_retreat_home_is_blocked_is_not_sent() {
    use layup::monitor::{Case, StageArchive};
    use std::sync::Arc;
    let (session, plan) = table_session_and_plan();
    let job = Arc::clone(session.job());
    let archive = StageArchive::from_plan(&job.part, &plan);
    let stage = archive.len() - 1;
    let d0 = resimulated_droop(&session, stage);
    let decide = |homes: Option<Vec<Vec<f64>>>| {
        let mut j = (*job).clone();
        j.homes = homes;
        droop_decision(
            &Arc::new(j),
            archive.clone(),
            stage,
            d0 + 0.03,
            Some(archive_joints(&plan, stage)),
        )
    };
    let bare = decide(None);
    assert_eq!(bare.case, Case::Correct, "{}", bare.reason);
    let h = std::f64::consts::FRAC_PI_2;
    let upright = vec![0.0, -h, 0.0, -h, 0.0, 0.0];
    let clear = decide(Some(vec![upright.clone(), upright.clone()]));
    assert_eq!(clear.case, Case::Correct, "{}", clear.reason);
    let into_table = (-10..=10)
        .flat_map(|k| [0.3, -0.3].map(|t| vec![0.1 * k as f64, t, 0.0, 0.0, 0.0, 0.0]))
        .find(|q| {
            let p = job.robots[0].tcp_pose(q).translation;
            p.z < -0.05 && (-0.2..0.8).contains(&p.x) && (-0.2..0.5).contains(&p.y)
        })
        .expect("a turn and tilt of the stretched arm that puts its TCP under the table");
    let blocked = decide(Some(vec![into_table, upright]));
    assert_eq!(blocked.case, Case::Halt, "{}", blocked.reason);
    assert!(
        blocked.reason.contains("back to the home poses") && blocked.reason.contains("robot 0"),
        "{}",
        blocked.reason
    );
}

/// The plan's joint angles of a stage, per robot (rad).
fn archive_joints(plan: &layup::planner::Plan, stage: usize) -> Vec<Vec<f64>> {
    plan.stages[stage]
        .grasps
        .iter()
        .map(|g| g.joints.clone())
        .collect()
}

/// A session's state (`MonitorSession::state`) carries what it learnt beyond the plan, and a
/// fresh session over the same plan that takes it up (`restore`, through its JSON) decides the
/// next observation exactly as the session that learnt it: the table job's sheet 10 % softer and
/// heavier, read and corrected at stage 0 (the material believed from then on, stage 0's
/// reference the corrected state), then stage 1's forces made with the same error. The resumed
/// session gives the same decision, errors and corrected grasps; a session without the state
/// reads stage 1 alone (another material reading and tolerance). A state that does not fit the
/// plan is refused naming the field, and the session is left as it was.
#[test]
fn a_resumed_session_decides_as_the_session_whose_state_it_took_up() {
    use layup::monitor::{
        Case, Intervention, MonitorSession, ObservationInput, RestoreError, SessionState,
        StageArchive,
    };
    let (first, plan) = table_session_and_plan();
    let job = std::sync::Arc::clone(first.job());
    let archive = StageArchive::from_plan(&job.part, &plan);
    let fresh = || MonitorSession::new(std::sync::Arc::clone(&job), archive.clone());
    assert_eq!(fresh().state(), SessionState::default());
    let forces_of = |s: &MonitorSession, stage: usize| {
        let real = s.perturbed(-0.1, 0.1).unwrap();
        s.resimulate_with(&real, stage, s.grasps(stage))
            .unwrap()
            .forces
            .into_iter()
            .map(Some)
            .collect::<Vec<_>>()
    };
    let mut a = fresh();
    let stage0 = ObservationInput {
        stage: 0,
        forces: forces_of(&a, 0),
        ..ObservationInput::default()
    };
    let i0 = a.observe(&stage0).unwrap().intervention;
    assert_eq!(i0.case, Case::Correct, "{}", i0.reason);
    let state = a.state();
    assert_ne!(
        a.revision(),
        fresh().revision(),
        "a correction changes the state"
    );
    assert!(
        state
            .stages
            .iter()
            .any(|s| s.stage == 0 && s.corrected.is_some())
    );
    assert!(state.stages.iter().all(|s| s.belief.is_some()), "{state:?}");
    let text = serde_json::to_string(&state).unwrap();
    let back: SessionState = serde_json::from_str(&text).unwrap();
    assert_eq!(back, state);

    let stage1 = ObservationInput {
        stage: 1,
        forces: forces_of(&a, 1),
        ..ObservationInput::default()
    };
    let mut b = fresh();
    b.restore(&back).unwrap();
    assert_eq!(b.state(), state);
    let key = |i: &Intervention| {
        (
            i.case,
            i.reason.clone(),
            i.errors
                .iter()
                .map(|e| (e.name.clone(), e.observed, e.reference, e.tolerance))
                .collect::<Vec<_>>(),
            i.corrected
                .as_ref()
                .map(|g| g.iter().map(|g| (g.at.s_m, g.pose)).collect::<Vec<_>>()),
        )
    };
    let ia = a.observe(&stage1).unwrap().intervention;
    let ib = b.observe(&stage1).unwrap().intervention;
    assert_eq!(key(&ia), key(&ib));
    let ic = fresh().observe(&stage1).unwrap().intervention;
    let material = |i: &Intervention| {
        i.errors
            .iter()
            .find(|e| e.name == "material_error")
            .map(|e| (e.observed, e.tolerance))
    };
    assert_ne!(material(&ia), material(&ic), "stage 1 read the same alone");

    // States that do not fit.
    let mut c = fresh();
    c.restore(&back).unwrap();
    let before = c.state();
    let mut wrong = back.clone();
    wrong.stages[0].stage = 7;
    assert!(matches!(
        c.restore(&wrong),
        Err(RestoreError::NoSuchStage { got: 7, .. })
    ));
    let mut wrong = back.clone();
    let k = wrong
        .stages
        .iter()
        .position(|s| s.corrected.is_some())
        .unwrap();
    wrong.stages[k].corrected.as_mut().unwrap().vertices.pop();
    let e = c.restore(&wrong).unwrap_err();
    assert!(e.to_string().contains("corrected.vertices"), "{e}");
    let mut wrong = back.clone();
    wrong.stages.push(wrong.stages[0].clone());
    assert!(matches!(
        c.restore(&wrong),
        Err(RestoreError::Duplicate { .. })
    ));
    assert_eq!(c.state(), before);
    // Restoring replaces what a session held: the empty state is the plan's.
    c.restore(&SessionState::default()).unwrap();
    assert_eq!(c.state(), SessionState::default());
}

/// The droop (m) of `stage` re-simulated at the session's grasps.
fn resimulated_droop(session: &layup::monitor::MonitorSession, stage: usize) -> f64 {
    session
        .resimulate(stage, session.grasps(stage))
        .unwrap()
        .report
        .get(layup::constraints::ConstraintKind::Droop)
        .unwrap()
        .value
        .unwrap()
}

/// The decision of a fresh session over `archive` on a droop of `droop_m` (m) measured at
/// `stage`, with the joint angles the cell reports (if any).
fn droop_decision(
    job: &std::sync::Arc<layup::input::Job>,
    archive: Vec<layup::monitor::StageArchive>,
    stage: usize,
    droop_m: f64,
    joints: Option<Vec<Vec<f64>>>,
) -> layup::monitor::Intervention {
    let mut s = layup::monitor::MonitorSession::new(std::sync::Arc::clone(job), archive);
    s.observe(&layup::monitor::ObservationInput {
        stage,
        measured: vec![("droop".into(), droop_m)],
        joints,
        ..Default::default()
    })
    .unwrap()
    .intervention
}

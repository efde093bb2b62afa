//! The planner: the layered shortest path equals brute-force enumeration; a small job plans the
//! same with and without the bounding heuristic, identically twice, plausibly; an infeasible job
//! names the blocking stage and the constraints.

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use common::{flat_part, ur10_pair};
use layup::constraints::Limits;
use layup::input::Job;
use layup::planner::{
    GraphNode, PlanError, SearchParams, brute_force_shortest, layered_shortest_path, plan,
    transition_time_s,
};
use nalgebra::Vector3;

fn lcg(s: &mut u64) -> f64 {
    *s = s
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*s >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn layered_shortest_path_equals_brute_force_on_random_graphs() {
    let mut seed = 42u64;
    for trial in 0..200 {
        let layers = 1 + (lcg(&mut seed) * 5.0) as usize;
        let sizes: Vec<usize> = (0..layers)
            .map(|_| 1 + (lcg(&mut seed) * 4.0) as usize)
            .collect();
        let mut w = std::collections::HashMap::new();
        for l in 0..layers.saturating_sub(1) {
            for i in 0..sizes[l] {
                for j in 0..sizes[l + 1] {
                    w.insert((l, i, j), lcg(&mut seed) * 10.0);
                }
            }
        }
        let cost = |l: usize, i: usize, j: usize| w[&(l, i, j)];
        let (a, pa) = layered_shortest_path(&sizes, &cost).unwrap();
        let (b, pb) = brute_force_shortest(&sizes, &cost).unwrap();
        assert!((a - b).abs() < 1e-12, "trial {trial}: {a} vs {b}");
        // Random real weights: the optimum is unique, so the paths agree too.
        assert_eq!(pa, pb, "trial {trial}");
        let along: f64 = (1..layers).map(|l| cost(l - 1, pa[l - 1], pa[l])).sum();
        assert!((along - a).abs() < 1e-12);
    }
    assert!(layered_shortest_path(&[2, 0, 1], &|_, _, _| 1.0).is_none());
}

/// Edges that cannot be taken (a move between stages the robots cannot make) cost infinity: the
/// shortest path avoids them, as enumeration does, and a graph where every path has one has no
/// path (not one through an infinite edge).
#[test]
fn blocked_edges_are_never_taken_and_a_graph_blocked_everywhere_has_no_path() {
    let mut seed = 7u64;
    let mut some_blocked = 0;
    for trial in 0..200 {
        let layers = 2 + (lcg(&mut seed) * 4.0) as usize;
        let sizes: Vec<usize> = (0..layers)
            .map(|_| 1 + (lcg(&mut seed) * 3.0) as usize)
            .collect();
        let mut w = std::collections::HashMap::new();
        for l in 0..layers - 1 {
            for i in 0..sizes[l] {
                for j in 0..sizes[l + 1] {
                    let blocked = lcg(&mut seed) < 0.3;
                    w.insert(
                        (l, i, j),
                        if blocked {
                            f64::INFINITY
                        } else {
                            lcg(&mut seed)
                        },
                    );
                }
            }
        }
        let cost = |l: usize, i: usize, j: usize| w[&(l, i, j)];
        let (a, b) = (
            layered_shortest_path(&sizes, &cost),
            brute_force_shortest(&sizes, &cost),
        );
        match (a, b) {
            (Some((ca, pa)), Some((cb, pb))) => {
                assert!(ca.is_finite() && (ca - cb).abs() < 1e-12, "trial {trial}");
                assert_eq!(pa, pb, "trial {trial}");
                assert!((1..layers).all(|l| cost(l - 1, pa[l - 1], pa[l]).is_finite()));
            }
            (None, None) => some_blocked += 1,
            (a, b) => panic!("trial {trial}: {a:?} vs {b:?}"),
        }
    }
    assert!(some_blocked > 5, "{some_blocked} graphs blocked everywhere");
    let all = |_: usize, _: usize, _: usize| f64::INFINITY;
    assert!(layered_shortest_path(&[2, 3, 1], &all).is_none());
    assert!(
        layered_shortest_path(&[2], &all).is_some(),
        "one stage: no move at all"
    );
}

#[test]
fn transition_time_is_the_slowest_robot_edge_move_plus_regrasp_plus_straight_move() {
    let n = |s: [f64; 2], p: [[f64; 3]; 2], after: [[f64; 3]; 2]| GraphNode {
        s_m: s.to_vec(),
        tcp: p.iter().map(|q| Vector3::from(*q)).collect(),
        tcp_after: after.iter().map(|q| Vector3::from(*q)).collect(),
        edge_dir: vec![Vector3::y(), Vector3::y()],
    };
    let a = n(
        [0.1, 0.5],
        [[0.0; 3], [0.0, 0.4, 0.0]],
        [[0.0, 0.0, -0.01], [0.0, 0.4, -0.01]],
    );
    // Robot 0 keeps its grasp point and moves 0.3 m up from its impedance position: 0.31/0.25 s.
    // Robot 1 slides 0.1 m along the edge (0.4 s), re-grasps (3 s), then moves straight
    // from (0, 0.5, −0.01) to (0, 0.5, 0.3): 0.31/0.25 s.
    let b = n(
        [0.1, 0.6],
        [[0.0, 0.0, 0.3], [0.0, 0.5, 0.3]],
        [[0.0; 3], [0.0; 3]],
    );
    let t = transition_time_s(&a, &b, 0.25, 3.0, 10.0);
    assert!((t - (0.1 / 0.25 + 3.0 + 0.31 / 0.25)).abs() < 1e-12, "{t}");
}

fn small_job(exhaustive: bool) -> Job {
    let part = flat_part(0.05);
    let search = SearchParams {
        fraction: 0.15,
        lift_fractions: Some(vec![0.3, 0.5]),
        // One chord ratio: no widening (its own test below), so the no-plan tests stay quick.
        chord_ratios: vec![0.995],
        exhaustive,
        ..SearchParams::default()
    };
    Job {
        name: "small".into(),
        part,
        robots: ur10_pair(),
        limits: Limits::default(),
        search,
        monitor: Default::default(),
        gravity: Vector3::new(0.0, 0.0, -9.81),
        homes: None,
    }
}

fn run(job: &Job) -> Result<layup::planner::Plan, PlanError> {
    plan(job, &|_| {}, &Arc::new(AtomicBool::new(false)))
}

/// The plan of `job`; a job without one fails the test with the no-plan report.
fn planned(job: &Job) -> layup::planner::Plan {
    match run(job) {
        Ok(p) => p,
        Err(PlanError::NoPlan(np)) => {
            panic!("no plan: {}", serde_json::to_string_pretty(&np).unwrap())
        }
        Err(e) => panic!("{e:?}"),
    }
}

#[test]
fn small_job_bounded_equals_exhaustive_and_is_deterministic_and_plausible() {
    let job = small_job(false);
    let a = planned(&job);
    assert_eq!(a.stages.len(), 3);
    // Same job twice: the same plan (timings aside).
    let b = run(&job).ok().unwrap();
    let strip = |p: &layup::planner::Plan| {
        let mut v = serde_json::to_value(p).unwrap();
        v["planning_seconds"] = serde_json::json!(0);
        for s in v["counts"]["per_stage"].as_array_mut().unwrap() {
            s["seconds"] = serde_json::json!(0);
        }
        v
    };
    assert_eq!(strip(&a), strip(&b));
    // Plausible: every grasp on the far edge u = 0.6 (farthest from the zones being draped), the
    // grippers moving downstream with the draping front stage by stage.
    for s in &a.stages {
        for g in &s.grasps {
            assert!(
                (g.boundary_point[0] - 0.6).abs() < 1e-9,
                "stage {} grasp at {:?}",
                s.stage,
                g.boundary_point
            );
        }
        assert!(s.constraints.feasible());
    }
    // The grippers stay ahead of the draping front and close in on it stage by stage: the
    // drape line of stage i is at x = 0.2·i on the table.
    let ahead: Vec<f64> = a
        .stages
        .iter()
        .map(|s| {
            s.grasps
                .iter()
                .map(|g| g.position[0] - 0.2 * s.stage as f64)
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    assert!(ahead.iter().all(|&d| d > 0.0), "{ahead:?}");
    assert!(
        ahead.windows(2).all(|w| w[1] < w[0]),
        "grippers should follow the draping front: {ahead:?}"
    );
    // T is the sum of the stage transition times.
    let sum: f64 = a.stages.iter().map(|s| s.transition_time_s).sum();
    assert!((sum - a.total_time_s).abs() < 1e-9);
    // The exhaustive search (every edge, every pair, no symmetry) finds the same optimum.
    let ex = run(&small_job(true)).ok().unwrap();
    assert!(ex.counts.states_evaluated > a.counts.states_evaluated);
    assert!(
        (ex.total_time_s - a.total_time_s).abs() < 1e-9,
        "exhaustive {} vs bounded {}",
        ex.total_time_s,
        a.total_time_s
    );
}

#[test]
fn an_infeasible_job_names_the_blocking_stage_and_constraints() {
    let mut job = small_job(false);
    // Zone 2 cannot be held within 1 mm of its target while hanging from the grippers.
    job.limits.max_draping_distance_m = 0.001;
    match run(&job) {
        Err(PlanError::NoPlan(np)) => {
            assert!(!np.blocking.is_empty());
            for b in &np.blocking {
                assert!(
                    b.rejected_by.get("draping_distance").copied().unwrap_or(0) > 0,
                    "{:?}",
                    b.rejected_by
                );
                let c = b.closest.as_ref().expect("closest state");
                assert!(c.violated.iter().any(|v| v == "draping_distance"));
            }
        }
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    }
}

/// Arms too thick (0.3 m links) to reach their grasps without touching the table or each other:
/// every state fails constraint 8 before any FEM solve, and the report says which robot hits what.
#[test]
fn arms_too_thick_to_clear_block_every_stage_with_the_reason() {
    let mut job = small_job(false);
    for r in &mut job.robots {
        r.body.link_radius_m = 0.3;
    }
    match run(&job) {
        Err(PlanError::NoPlan(np)) => {
            assert_eq!(np.blocking.len(), 3);
            for b in &np.blocking {
                assert!(b.rejected_by.get("manipulability").copied().unwrap_or(0) > 0);
                let why = &b.reasons["manipulability"];
                assert!(
                    why.starts_with("robot")
                        && why.contains("reaches its grasp only with its links"),
                    "{why}"
                );
            }
            let c = &np.blocking[0];
            assert_eq!(c.rejected_by.get("fem_not_converged"), None);
        }
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    }
    // The same job with the usual arms plans (the check is not what blocks a job by default).
    assert!(run(&small_job(false)).is_ok());
}

#[test]
fn progress_is_reported_and_cancellation_stops_the_search() {
    let job = small_job(false);
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let p = plan(
        &job,
        &|p| {
            assert!(p.done <= p.total && p.stage < p.stages);
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        },
        &Arc::new(AtomicBool::new(false)),
    );
    assert!(p.is_ok());
    assert!(calls.load(std::sync::atomic::Ordering::Relaxed) >= 2);
    let cancelled = plan(&job, &|_| {}, &Arc::new(AtomicBool::new(true)));
    assert!(matches!(cancelled, Err(PlanError::Cancelled)));
}

#[test]
fn chord_ratio_sets_how_taut_the_candidate_grasps_hold_the_sheet() {
    // On the flat part the chord from the drape-line point behind a grasp to its TCP is the
    // chord ratio × the free rest length between them (SPEC §5: Ψ on the near-taut arc).
    let job = small_job(false);
    for ratio in [0.995, 0.9, 0.7] {
        let search = SearchParams {
            chord_ratios: vec![ratio],
            ..job.search.clone()
        };
        for stage in 0..job.part.zones.len() {
            let (_, candidates) =
                layup::planner::stage_candidates(&job.part, &job.robots, stage, &search, 0);
            assert!(!candidates.is_empty());
            let v = job.part.zones[stage].direction;
            let line = job.part.drape_line_position(stage);
            for c in &candidates {
                for (g, start) in c.grasps.iter().zip(&c.chord_start) {
                    let free = g.at.point.dot(&v) - line;
                    let chord = (g.pose.translation - start).norm();
                    assert!(
                        (chord - ratio * free).abs() < 1e-9,
                        "ratio {ratio}, stage {stage}: chord {chord} m, free {free} m"
                    );
                }
            }
        }
    }
}

/// The impedance layer i' (SPEC §5): each TCP displaced δ = F_drape / K_impedance towards the
/// drape line, i.e. back along its chord to the drape-line point behind its grasp.
/// `impedance_point` (which the monitor uses for corrected grasps) gives every candidate's own
/// layer-i' position.
#[test]
fn the_impedance_layer_is_the_compliance_back_along_the_chord() {
    let job = small_job(false);
    let delta = job.search.drape_force_n / job.search.impedance_n_m;
    for stage in 0..job.part.zones.len() {
        let (_, candidates) =
            layup::planner::stage_candidates(&job.part, &job.robots, stage, &job.search, 0);
        assert!(!candidates.is_empty());
        for c in &candidates {
            for ((g, after), start) in c.grasps.iter().zip(&c.after_impedance).zip(&c.chord_start) {
                let p = g.pose.translation;
                let expected = p + (start - p).normalize() * delta;
                assert!((after - expected).norm() < 1e-12, "stage {stage}");
                let point = layup::planner::impedance_point(&job.part, stage, &g.at, &p, delta);
                assert!((point - expected).norm() < 1e-12, "stage {stage}");
            }
        }
    }
}

/// Progressive widening over the chord ratios: a stage gets candidates at the next ratio only when
/// every state at the ratios before is infeasible. The stages `[0.65]` alone blocks (a slack sheet
/// sags onto the table at some stages; with the HHJ bending energy stage 2 of 3, where 0.6 blocks
/// all three) are exactly the ones `[0.65, 0.995]` widens, each widened
/// stage is planned at 0.995 and every other at 0.65; when the first ratio is feasible everywhere,
/// nothing widens and the plan is the single-ratio plan; when nothing is feasible, every ratio of
/// every stage is tried.
#[test]
fn a_stage_is_widened_to_the_next_chord_ratio_only_when_the_ones_before_fail() {
    let with = |ratios: Vec<f64>, max_draping_distance_m: Option<f64>| {
        let mut job = small_job(false);
        job.search.chord_ratios = ratios;
        if let Some(d) = max_draping_distance_m {
            job.limits.max_draping_distance_m = d;
        }
        run(&job)
    };
    let blocked: Vec<usize> = match with(vec![0.65], None) {
        Err(PlanError::NoPlan(np)) => np.blocking.iter().map(|b| b.stage).collect(),
        Ok(_) => vec![],
        Err(e) => panic!("{e:?}"),
    };
    assert!(
        !blocked.is_empty() && blocked.len() < 3,
        "the test needs some stages blocked at 0.65 and some not: {blocked:?}"
    );
    let widened =
        with(vec![0.65, 0.995], None).unwrap_or_else(|e| panic!("widened to 0.995: {e:?}"));
    // A stage is also widened when every pair of feasible states it has with a neighbour is
    // joined by no move the robots can make (here the arm's links come within the clearance of
    // the table on the way from stage 0 to stage 1): only stages next to a blocked move.
    let per_stage = &widened.counts.per_stage;
    let next_to_blocked_move =
        |l: usize| per_stage[l].moves_blocked > 0 || (l > 0 && per_stage[l - 1].moves_blocked > 0);
    for (s, c) in widened.stages.iter().zip(per_stage) {
        if blocked.contains(&s.stage) {
            assert_eq!(c.chord_ratios, vec![0.65, 0.995], "stage {}", s.stage);
            assert_eq!(s.chord_ratio, 0.995, "stage {}", s.stage);
        } else if !next_to_blocked_move(s.stage) {
            assert_eq!(c.chord_ratios, vec![0.65], "stage {}", s.stage);
            assert_eq!(s.chord_ratio, 0.65, "stage {}", s.stage);
        }
    }
    assert_eq!(
        widened.counts.moves_blocked,
        per_stage.iter().map(|c| c.moves_blocked).sum::<usize>()
    );
    assert!(widened.counts.moves_checked >= widened.stages.len() - 1);
    // Feasible at the first ratio everywhere: no widening, the single-ratio plan.
    let taut = with(vec![0.995], None).unwrap_or_else(|e| panic!("the near-taut job plans: {e:?}"));
    let first = with(vec![0.995, 0.65], None).unwrap_or_else(|e| panic!("plans at 0.995: {e:?}"));
    assert!((first.total_time_s - taut.total_time_s).abs() < 1e-9);
    assert!(
        first
            .counts
            .per_stage
            .iter()
            .all(|c| c.chord_ratios == [0.995])
    );
    assert_eq!(
        first.counts.states_solved, taut.counts.states_solved,
        "no state at 0.65 was solved"
    );
    // Nothing feasible (zones held within 1 mm of their targets): every ratio of every stage is
    // generated and every candidate that passed the cheap checks solved.
    match with(vec![0.995, 0.65], Some(0.001)) {
        Err(PlanError::NoPlan(np)) => {
            for c in &np.counts.per_stage {
                // … and the rung along the mold's normal, which on a flat table adds nothing.
                assert_eq!(
                    c.chord_ratios,
                    vec![0.995, 0.65, 0.995],
                    "stage {}",
                    c.stage
                );
                assert_eq!(c.lift_along_normal, vec![false, false, true]);
                assert_eq!(c.solved + c.pruned, c.candidates, "stage {}", c.stage);
            }
        }
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    }
}

/// A warm start is only a starting point: solving every state cold (`warm_start_within_m` = 0)
/// or warm from its nearest solved neighbour however far (10 m) judges every state alike — on a
/// job whose stages are all infeasible (so every state of every stage is solved) the same states
/// are solved, rejected by the same constraints, with the same closest states — while the Newton
/// iterations spent differ (the setting takes effect).
#[test]
fn warm_starts_change_the_work_but_not_the_judgement() {
    let with = |within: f64| {
        let mut job = small_job(false);
        job.limits.max_draping_distance_m = 0.001;
        job.search.warm_start_within_m = within;
        // Enough states per stage that a stage is solved over several batches (a batch takes
        // two states of each blocked stage), so later ones have solved neighbours to start from.
        job.search.lift_fractions = Some(vec![0.2, 0.3, 0.4, 0.5, 0.6]);
        match run(&job) {
            Err(PlanError::NoPlan(np)) => np,
            other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
        }
    };
    let cold = with(0.0);
    let warm = with(10.0);
    assert!(
        cold.counts.per_stage.iter().any(|c| c.solved > 2),
        "some stage must be solved over more than one batch for warm starts to happen"
    );
    assert_eq!(cold.counts.states_solved, warm.counts.states_solved);
    for (a, b) in cold.counts.per_stage.iter().zip(&warm.counts.per_stage) {
        assert_eq!(a.solved, b.solved, "stage {}", a.stage);
        assert_eq!(a.rejected_by, b.rejected_by, "stage {}", a.stage);
    }
    for (a, b) in cold.blocking.iter().zip(&warm.blocking) {
        let (ca, cb) = (a.closest.as_ref().unwrap(), b.closest.as_ref().unwrap());
        let kind = layup::constraints::ConstraintKind::DrapingDistance;
        let da = ca.constraints.get(kind).unwrap().value.unwrap();
        let db = cb.constraints.get(kind).unwrap().value.unwrap();
        // Within 0.5 mm (1 % of these ~5 cm distances): the tack passes from another start can
        // stick a vertex a little elsewhere (up to 0.15 mm on this job).
        assert!((da - db).abs() < 5e-4, "stage {}: {da} vs {db} m", a.stage);
    }
    assert_ne!(
        cold.counts.mean_newton_iterations,
        warm.counts.mean_newton_iterations
    );
}

/// The JSON of a plan or no-plan report without its wall-clock figures.
fn without_timings(mut v: serde_json::Value) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m.iter_mut() {
                    if k == "planning_seconds" || k == "seconds" {
                        *x = serde_json::json!(0);
                    } else {
                        strip(x);
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    // Threads left idle by a batch solve states ahead of need; what the search takes from them
    // must be what it would have solved itself: the same plan (counts included) on one thread,
    // where nothing is solved ahead, and on eight, where most threads start ahead at once. Also
    // with warm starts everywhere (no plan: the draping distance limit), where a state solved
    // ahead (cold) must not stand in for a warm-started one.
    let on = |threads: usize, job: &Job| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        match pool.install(|| run(job)) {
            Ok(p) => without_timings(serde_json::to_value(&p).unwrap()),
            Err(PlanError::NoPlan(np)) => without_timings(serde_json::to_value(&np).unwrap()),
            Err(e) => panic!("{e:?}"),
        }
    };
    let mut feasible = small_job(false);
    feasible.search.lift_fractions = Some(vec![0.2, 0.3, 0.4, 0.5, 0.6]);
    let mut warm = feasible.clone();
    warm.limits.max_draping_distance_m = 0.001;
    warm.search.warm_start_within_m = 10.0;
    for job in [&feasible, &warm] {
        let (one, eight) = (on(1, job), on(8, job));
        assert!(
            one == eight,
            "one thread: {}\neight threads: {}",
            one["counts"],
            eight["counts"]
        );
    }
    assert!(
        on(1, &feasible).get("stages").is_some(),
        "the first job plans"
    );
}

/// The shipped example part `name` (examples/parts/NAME.json with its STL), the job document
/// changed by `edit` first (e.g. a coarser mesh to keep a test quick).
fn example_job(name: &str, edit: impl FnOnce(&mut serde_json::Value)) -> Job {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts");
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/{name}.json")).unwrap())
            .unwrap();
    edit(&mut doc);
    let stl_name = format!("{name}.stl");
    let stl = std::fs::read(format!("{dir}/{stl_name}")).unwrap();
    let mold =
        layup::input::mold_from_bytes(&stl, &stl_name, None, None, &Default::default()).unwrap();
    layup::input::JobDoc::from_json(&doc.to_string())
        .unwrap()
        .build(mold)
        .unwrap()
}

/// Checks every stage of `p` is feasible and holds the ply on its edge where the (u, v)
/// coordinate `axis` equals `edge` (m), with each TCP above the mold and nearer the drape line
/// behind it (coordinate `axis` = `line(stage)`) than the sheet between them is long; returns
/// per stage and robot the TCP and that distance (m) for the caller's own checks.
fn grasps_on_the_far_edge(
    job: &Job,
    p: &layup::planner::Plan,
    axis: usize,
    edge: f64,
    line: impl Fn(usize) -> f64,
) -> Vec<Vec<(Vector3<f64>, f64)>> {
    let part = &job.part;
    p.stages
        .iter()
        .map(|s| {
            assert!(s.constraints.feasible(), "stage {}", s.stage);
            let line_at = line(s.stage);
            s.grasps
                .iter()
                .enumerate()
                .map(|(k, g)| {
                    assert_eq!(g.robot, k, "grasps in robot order");
                    assert!(
                        (g.boundary_point[axis] - edge).abs() < 1e-9,
                        "stage {} grasp at {:?}",
                        s.stage,
                        g.boundary_point
                    );
                    let mut behind = g.boundary_point;
                    behind[axis] = line_at;
                    let behind =
                        part.target_of(&layup::geometry::Point2::new(behind[0], behind[1]));
                    let tcp = Vector3::from(g.position);
                    let d = (tcp - behind).norm();
                    assert!(
                        d < edge - line_at,
                        "stage {}: {d} m from the drape line",
                        s.stage
                    );
                    let below = part.mold_query.closest(&tcp);
                    assert!(below.signed_distance_m > 0.0, "stage {}", s.stage);
                    (tcp, d)
                })
                .collect()
        })
        .collect()
}

/// Each gripper of `held` ([`grasps_on_the_far_edge`]) nearer the drape line behind it at every
/// stage than at the one before.
fn each_gripper_closes_in_on_the_drape_line(held: &[Vec<(Vector3<f64>, f64)>]) {
    for k in 1..held.len() {
        for (robot, (now, before)) in held[k].iter().zip(&held[k - 1]).enumerate() {
            assert!(now.1 < before.1, "stage {k}, robot {robot}: {} m", now.1);
        }
    }
}

/// The shipped part B (a hat stringer laid across its profile in strips along it) plans: every
/// grasp on the ply's long edge v = 0.36 m (the edge orthogonal to the draping direction +v,
/// farthest downstream), each gripper closer to the drape line behind it stage by stage and never
/// farther from it than the sheet between them is long, above the mold.
#[test]
fn the_hat_stringer_example_plans_with_the_grippers_on_its_far_long_edge() {
    let job = example_job("part_b", |_| {});
    let p = planned(&job);
    assert_eq!(p.stages.len(), 6);
    let held = grasps_on_the_far_edge(&job, &p, 1, 0.36, |stage| 0.06 * stage as f64);
    each_gripper_closes_in_on_the_drape_line(&held);
    carried_moves_keep_the_arm_configuration(&job, &p);
}

/// Every move of `p` carries the sheet (the grasp points stay: parts A, B and C hold one edge
/// throughout) and arrives on the arm configuration it left with: of all the inverse-kinematics
/// solutions of a stage's TCP pose, the plan's angles are the nearest (up to whole turns) to the
/// previous stage's — the best-manipulability branch of a pose can be a wrist flip away (part
/// B's last stage was, before the moves were checked) — and the moves clear the mold.
fn carried_moves_keep_the_arm_configuration(job: &Job, p: &layup::planner::Plan) {
    let params = layup::robot::IkParams {
        seeds: 48,
        ..Default::default()
    };
    for w in p.stages.windows(2) {
        for (before, now) in w[0].grasps.iter().zip(&w[1].grasps) {
            let robot = &job.robots[now.robot];
            assert_eq!(
                now.move_kind.as_deref(),
                Some("carried"),
                "stage {}",
                w[1].stage
            );
            assert!(now.move_arm_clearance_m.unwrap() >= job.limits.min_arm_clearance_m);
            assert!(now.move_wrist_clearance_m.unwrap() >= 0.0);
            let tcp = layup::robot::Pose::from_matrix(
                Vector3::from(now.position),
                nalgebra::Matrix3::from_fn(|i, j| now.rotation[i][j]),
            );
            let mine = layup::planner::turn_distance(&now.joints, &before.joints);
            let target = robot.flange_target(&tcp);
            for s in layup::robot::solve_ik_all(&robot.arm, &target, &params) {
                let other = layup::planner::turn_distance(&s.q, &before.joints);
                assert!(
                    other >= mine - 1e-4,
                    "stage {}, robot {}: the plan's angles {:?} are {mine} rad from the previous \
                     stage's, another solution {:?} {other} rad",
                    w[1].stage,
                    now.robot,
                    now.joints,
                    s.q
                );
            }
        }
    }
}

/// The shipped part C (a dome's flank, draped from the top downhill), on a coarser mesh to keep
/// the test quick: every grasp on the ply's far end u = 0.5 m (orthogonal to the draping
/// direction +u, farthest downstream), every gripper above the mold, lower stage by stage as the
/// front comes down the flank, and never farther from the drape line behind it than the sheet
/// between them is long.
#[test]
fn the_dome_flank_example_plans_with_the_grippers_on_its_far_end_coming_down_with_the_front() {
    let job = example_job("part_c", |doc| {
        doc["ply"]["edge_length"] = serde_json::json!(0.03);
        doc["draping"]["cell"] = serde_json::json!(0.02);
    });
    let p = planned(&job);
    assert_eq!(p.stages.len(), 8);
    assert!(p.optimal);
    let held = grasps_on_the_far_edge(&job, &p, 0, 0.5, |stage| 0.5 * stage as f64 / 8.0);
    for robot in 0..2 {
        for k in 1..held.len() {
            let (z, z_before) = (held[k][robot].0.z, held[k - 1][robot].0.z);
            assert!(z < z_before, "stage {k}: TCP at z = {z} m");
        }
    }
    carried_moves_keep_the_arm_configuration(&job, &p);
}

/// The shipped part A (a ramp tool, 9 zones across a 1.2 m × 0.5 m ply draped along +u), on a
/// coarser mesh to keep the test quick: every grasp on the ply's far end u = 1.2 m (orthogonal to
/// the draping direction, farthest downstream), every gripper above the mold, closer to the drape
/// line behind it stage by stage and never farther from it than the sheet between them is long.
#[test]
fn the_ramp_tool_example_plans_with_the_grippers_on_its_far_end_closing_in_on_the_front() {
    let job = example_job("part_a", |doc| {
        doc["ply"]["edge_length"] = serde_json::json!(0.035);
        // The grasps' geometry without the material-branch check: with it this plan takes ~4×
        // as long in a debug build (BENCHMARKS.md, session 34); the check has its own tests.
        doc["search"]["material_branch"] = serde_json::json!(0);
    });
    let p = planned(&job);
    assert_eq!(p.stages.len(), 9);
    assert!(p.optimal);
    // The drape line of stage i: the upstream edge of zone i.
    let held = grasps_on_the_far_edge(&job, &p, 0, 1.2, |stage| 1.2 * stage as f64 / 9.0);
    each_gripper_closes_in_on_the_drape_line(&held);
    carried_moves_keep_the_arm_configuration(&job, &p);
}

/// A half cylinder (radius R = 0.35 m, axis along y, wound downwards as some exporters do) with
/// a 0.45 m ply fishnet-draped from its crown down one flank in three 0.15 m zones: the last
/// zone lies 0.86–1.29 rad from the crown, where the flank falls away at 49–74°. Every hold
/// above its drape line (z ≥ R·cos 0.857 = 0.229 m) keeps that zone more than the draping
/// distance from its target, so the last stage plans only on the ladder's last rung, its grippers
/// lifted off the flank along the mold's normal — below the drape line — while the first two
/// stages plan on the first rung.
#[test]
fn a_zone_on_a_flank_that_falls_away_is_held_along_the_mold_normal() {
    let (r, n) = (0.35f64, 40);
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for i in 0..=n {
        let th = std::f64::consts::PI * i as f64 / n as f64;
        for y in [-0.2, 0.8] {
            vertices.push(serde_json::json!([r * th.cos(), y, r * th.sin()]));
        }
    }
    for i in 0..n {
        let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
        triangles.push(serde_json::json!([a, c, b]));
        triangles.push(serde_json::json!([b, c, d]));
    }
    let zones: Vec<_> = [0.0, 0.15, 0.3]
        .iter()
        .map(|u| {
            serde_json::json!({"region": [[u, 0.0], [u + 0.15, 0.0], [u + 0.15, 0.3], [u, 0.3]],
                               "direction": [1.0, 0.0]})
        })
        .collect();
    let robot = |y: f64| {
        serde_json::json!({"model": "ur10", "base": {"position": [0.9, y, 0.0]},
                           "tcp": {"position": [0.0, 0.0, 0.1], "rotation": [std::f64::consts::PI, 0.0, 0.0]}})
    };
    let doc = serde_json::json!({
        "name": "half cylinder",
        "mold": {"vertices": vertices, "triangles": triangles},
        "ply": {"outline": [[0.0, 0.0], [0.45, 0.0], [0.45, 0.3], [0.0, 0.3]], "edge_length": 0.04},
        "material": {"areal_density": 0.3, "thickness": 0.0003,
                     "membrane": {"young": 3.3e9, "poisson": 0.3}, "bending_rigidity": 0.001},
        "draping": {"seed_ply": [0.0, 0.15], "seed_mold": [0.0, 0.15, r],
                    "warp_direction": [1.0, 0.0, 0.0], "cell": 0.03},
        "zones": zones,
        "robots": [robot(-0.4), robot(0.7)],
        "search": {"fraction": 0.15, "lift_fractions": [0.3, 0.5]}
    });
    let jd = layup::input::JobDoc::from_json(&doc.to_string()).unwrap();
    let mold = layup::input::job::mold_inline(&jd.mold, &Default::default())
        .unwrap()
        .unwrap();
    assert_eq!(
        mold.reoriented_triangles(),
        2 * n,
        "wound downwards, turned up"
    );
    let job = jd.build(mold).unwrap();
    let p = planned(&job);
    assert_eq!(p.stages.len(), 3);
    let line_z = r * (0.3 / r).cos();
    for s in &p.stages {
        assert!(
            s.constraints.feasible(),
            "stage {}: {:?}",
            s.stage,
            s.constraints
        );
        let last = s.stage == 2;
        assert_eq!(s.lift_along_normal, last, "stage {}", s.stage);
        let ladder = &p.counts.per_stage[s.stage].lift_along_normal;
        assert_eq!(
            ladder.last() == Some(&true),
            last,
            "stage {}: {ladder:?}",
            s.stage
        );
        if last {
            for g in &s.grasps {
                assert!(
                    g.position[2] < line_z - 0.02,
                    "grasp at z = {} m, the drape line at {line_z} m",
                    g.position[2]
                );
            }
        }
    }
}

/// Draped from the middle outwards, the table job's first two stages hold only the edge
/// downstream of their zones: the upstream third of the ply (u < 0.2 m) hangs free from the
/// first zone's edge, and with λ = q·L³/B = 2.9 N/m² · (0.2 m)³ / 1e-3 N·m ≈ 24 it hangs far
/// below the table's plane — through the (thin, open) table, which no triangle beyond the
/// contact band crosses. Those stages are infeasible by the mold collision, named as such; the
/// last stage (that third, draped towards −u) is not blocked.
#[test]
fn a_flap_hanging_through_a_thin_mold_is_a_collision() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/table_job.json");
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    doc["draping"]["seed_ply"] = serde_json::json!([0.3, 0.15]);
    doc["draping"]["seed_mold"] = serde_json::json!([0.3, 0.15, 0.0]);
    let zone = |u0: f64, u1: f64, d: f64| serde_json::json!({"region": [[u0, 0.0], [u1, 0.0], [u1, 0.3], [u0, 0.3]], "direction": [d, 0.0]});
    doc["zones"] = serde_json::json!([
        zone(0.2, 0.4, 1.0),
        zone(0.4, 0.6, 1.0),
        zone(0.0, 0.2, -1.0)
    ]);
    let jd = layup::input::JobDoc::from_json(&doc.to_string()).unwrap();
    let mold = layup::input::job::mold_inline(&jd.mold, &Default::default())
        .unwrap()
        .unwrap();
    let job = jd.build(mold).unwrap();
    match run(&job) {
        Err(PlanError::NoPlan(np)) => {
            let stages: Vec<usize> = np.blocking.iter().map(|b| b.stage).collect();
            assert_eq!(
                stages,
                vec![0, 1],
                "{}",
                serde_json::to_string(&np).unwrap()
            );
            for b in &np.blocking {
                let why = b
                    .reasons
                    .get("mold_collision")
                    .map(String::as_str)
                    .unwrap_or("");
                assert!(
                    why.contains("behind the mold"),
                    "stage {}: {:?}",
                    b.stage,
                    b.reasons
                );
            }
        }
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    }
}

/// With the default heights the widening ladder ends with a steep rung: the first chord ratio at
/// heights 0.65 … 0.9 of the free length (as many as the default rung has), tried only after
/// every ratio at the default heights 0.2 … 0.6; heights the job gives add no steep rung. The
/// ladder ends with the rung along the mold's normal (at the default, not steep, heights).
#[test]
fn default_heights_end_the_widening_ladder_with_steep_holds() {
    let mut job = small_job(false);
    job.search.lift_fractions = None;
    job.search.chord_ratios = vec![0.995];
    // Nothing feasible (zones held within 1 mm of their targets): every rung is tried.
    job.limits.max_draping_distance_m = 0.001;
    match run(&job) {
        Err(PlanError::NoPlan(np)) => {
            for c in &np.counts.per_stage {
                assert_eq!(c.chord_ratios, vec![0.995; 3], "stage {}", c.stage);
                assert_eq!(c.lift_along_normal, vec![false, false, true]);
                let [low, steep, normal] = &c.lift_fractions[..] else {
                    panic!("stage {}: {:?}", c.stage, c.lift_fractions)
                };
                assert_eq!(low.len(), steep.len(), "stage {}", c.stage);
                assert!(low.iter().all(|f| (0.2..=0.6).contains(f)), "{low:?}");
                assert!(steep.iter().all(|f| (0.65..=0.9).contains(f)), "{steep:?}");
                assert_eq!(normal, low, "stage {}", c.stage);
                assert_eq!(c.solved + c.pruned, c.candidates, "stage {}", c.stage);
            }
        }
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    }
    job.search.lift_fractions = Some(vec![0.3, 0.5]);
    match run(&job) {
        Err(PlanError::NoPlan(np)) => {
            for c in &np.counts.per_stage {
                assert_eq!(
                    c.lift_fractions,
                    vec![vec![0.3, 0.5]; 2],
                    "stage {}",
                    c.stage
                );
            }
        }
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    }
}

/// The planning time budget. Already spent: the search stops before solving any state and says
/// so (every stage listed, none exhausted, the budget named). Generous: the plan without a
/// budget, marked optimal. In between (the progress callback sleeps past the deadline after the
/// m-th solved state, for every m up to the whole search): either a time-limit report whose
/// stages really have no feasible state among those solved, or a plan through feasible states
/// only that is never cheaper than the optimum and is marked optimal only when the search had
/// finished.
#[test]
fn a_planning_time_budget_bounds_the_search_and_reports_what_it_knows() {
    let mut job = small_job(false);
    let optimum = planned(&job);
    assert!(optimum.optimal);
    let n = job.part.zones.len();

    job.search.time_limit_s = Some(0.0);
    match run(&job) {
        Err(e @ PlanError::TimeLimit(_)) => {
            assert_eq!(e.kind(), "time_limit");
            assert!(e.message().contains("time limit"), "{}", e.message());
            let np = e.report().unwrap();
            assert_eq!(np.counts.states_solved, 0);
            assert_eq!(np.time_limit_s, Some(0.0));
            assert_eq!(
                np.blocking.iter().map(|b| b.stage).collect::<Vec<_>>(),
                (0..n).collect::<Vec<_>>()
            );
            assert!(np.blocking.iter().all(|b| !b.exhausted));
        }
        other => panic!(
            "expected the time limit, got {:?}",
            other.map(|p| p.total_time_s)
        ),
    }

    job.search.time_limit_s = Some(1e6);
    let generous = planned(&job);
    assert!(generous.optimal);
    assert!((generous.total_time_s - optimum.total_time_s).abs() < 1e-9);

    // A job whose search needs several paths (the high holds keep zones more than 0.1 m from
    // their targets, so the first paths run through infeasible states).
    job.search.fraction = 0.1;
    job.search.lift_fractions = Some(vec![0.2, 0.3, 0.4, 0.5, 0.6]);
    job.limits.max_draping_distance_m = 0.1;
    job.limits.max_droop_m = 1.0;
    job.search.time_limit_s = None;
    // Without the material-branch check: the sleep below counts solved states, and the checks
    // of the final path (which report no progress) would always come after the last of them.
    job.search.material_branch_rel = Some(0.0);
    // One thread: the sleep below holds up the whole search, so at most m states are solved.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let t0 = std::time::Instant::now();
    let optimum = one.install(|| planned(&job));
    // The budget must cover the whole one-thread search without the sleep (else the last m
    // could not reach the optimum): measured, so a loaded machine gets a longer budget.
    let budget_s = (3.0 * t0.elapsed().as_secs_f64()).max(2.0);
    assert!(
        optimum.counts.states_solved > n,
        "the test needs more than one path"
    );
    job.search.time_limit_s = Some(budget_s);
    let mut seen_report = false;
    let mut seen_optimum = false;
    for m in 1..=optimum.counts.states_solved {
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let t0 = std::time::Instant::now();
        let progress = |p: &layup::planner::Progress| {
            // The first report (done = 0) is not a solved state. Sleep past the deadline.
            if p.done > 0 && calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1 == m {
                let until = std::time::Duration::from_secs_f64(budget_s + 0.05);
                std::thread::sleep(until.saturating_sub(t0.elapsed()));
            }
        };
        let result = one.install(|| plan(&job, &progress, &Arc::new(AtomicBool::new(false))));
        match result {
            Ok(p) => {
                assert!(p.stages.iter().all(|s| s.constraints.feasible()), "m = {m}");
                assert!(p.total_time_s >= optimum.total_time_s - 1e-9, "m = {m}");
                if p.optimal {
                    seen_optimum = true;
                    assert!(
                        (p.total_time_s - optimum.total_time_s).abs() < 1e-9,
                        "m = {m}"
                    );
                } else {
                    assert!(
                        p.counts.states_solved < optimum.counts.states_solved,
                        "m = {m}"
                    );
                }
            }
            Err(PlanError::TimeLimit(np)) => {
                seen_report = true;
                assert!((1..=m).contains(&np.counts.states_solved), "m = {m}");
                for b in &np.blocking {
                    assert_eq!(np.counts.per_stage[b.stage].feasible, 0, "m = {m}");
                }
                for c in &np.counts.per_stage {
                    if c.feasible == 0 {
                        assert!(np.blocking.iter().any(|b| b.stage == c.stage), "m = {m}");
                    }
                }
            }
            Err(e) => panic!("m = {m}: {e:?}"),
        }
    }
    assert!(
        seen_report,
        "stopping after the first solved state leaves the other stages unsolved"
    );
    assert!(
        seen_optimum,
        "stopping after the last state the search needs loses nothing"
    );
}

/// The impedance layer 0.8 m towards the drape line (F_drape / K = 0.8 m) puts each robot's
/// TCP under the table on its way to the next stage: every stage keeps feasible states (the
/// states themselves are unchanged), but no move between them can be made, and the report says
/// so per pair of stages, naming the robot and what it meets.
#[test]
fn moves_that_no_robot_can_make_leave_no_plan_and_are_named() {
    let mut job = small_job(false);
    job.search.chord_ratios = vec![0.995];
    let plans = run(&job).expect("the job plans with the default impedance");
    assert_eq!(plans.counts.moves_blocked, 0);
    job.search.drape_force_n = 0.8 * job.search.impedance_n_m;
    let np = match run(&job) {
        Err(PlanError::NoPlan(np)) => np,
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    };
    assert!(np.blocking.is_empty(), "{:?}", np.blocking);
    assert!(!np.moves.is_empty());
    for m in &np.moves {
        assert_eq!(m.to_stage, m.from_stage + 1);
        assert!(m.blocked >= 1);
        assert!(
            m.reason.contains("robot")
                && m.reason.contains(&format!("from stage {}", m.from_stage)),
            "{}",
            m.reason
        );
    }
    assert_eq!(
        np.counts.moves_blocked,
        np.moves.iter().map(|m| m.blocked).sum::<usize>()
    );
    let message = PlanError::NoPlan(np).message();
    assert!(message.contains("move"), "{message}");
}

/// A dome 9.4 cm high (radius 0.36 m) under a 0.90 m × 0.27 m ply draped in 5 strips by the
/// ramp example's cell: the cheapest path's first state is judged on robot 0's elbow-flipped
/// branch, from which the straight move to stage 1 cannot reach stage 1's configuration (an
/// elbow flip while holding the sheet). The walk of the moves starts robot 0 on the other branch
/// of its first pose instead, so the plan keeps its grasp points (no regrasp, every move
/// carried) and its joints continuous.
#[test]
fn a_plan_starts_on_the_branch_its_carried_moves_keep() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/parts");
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/part_a.json")).unwrap())
            .unwrap();
    let (w, h, zones) = (0.8984642164754257, 0.2679219815116302, 5);
    let dome = |x: f64, y: f64| {
        0.09423539692972016 * (-(x * x + y * y) / 0.3636966547308733f64.powi(2)).exp()
    };
    doc["ply"]["outline"] = serde_json::json!([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]);
    doc["ply"]["edge_length"] = serde_json::json!(0.03);
    doc["draping"]["seed_ply"] = serde_json::json!([0.0, h / 2.0]);
    doc["draping"]["seed_mold"] = serde_json::json!([-w / 2.0, 0.0, dome(-w / 2.0, 0.0)]);
    doc["zones"] = (0..zones)
        .map(|k| {
            let (a, b) = (w * k as f64 / zones as f64, w * (k + 1) as f64 / zones as f64);
            serde_json::json!({"region": [[a, 0.0], [b, 0.0], [b, h], [a, h]], "direction": [1.0, 0.0]})
        })
        .collect();
    let mold =
        layup::geometry::surface::height_field(dome, (-0.9, 0.9), (-0.6, 0.6), 60, 40).unwrap();
    let job = layup::input::JobDoc::from_json(&doc.to_string())
        .unwrap()
        .build(mold)
        .unwrap();
    let p = planned(&job);
    assert_eq!(p.stages.len(), zones);
    assert_eq!(p.counts.moves_blocked, 0);
    carried_moves_keep_the_arm_configuration(&job, &p);
}

/// The material-branch check is on by default at the monitor's halt limit: every stage of the
/// small job's plan carries it, its sheet keeps its equilibrium (a flat table: no second one
/// near), the forces respond to a 15 % error, and since every state holds, the plan is the one
/// the search gives without the check (`search.material_branch = 0`: no stage carries it).
#[test]
fn every_stage_of_a_plan_keeps_its_equilibrium_with_the_material_off_by_the_halt_limit() {
    let job = small_job(false);
    let halt = job.monitor.material_halt_rel;
    let p = planned(&job);
    assert!(p.off_branch_stages.is_empty());
    for s in &p.stages {
        let b = s.material_branch.as_ref().expect("checked");
        assert_eq!(b.material_rel, halt);
        assert!(b.holds, "stage {}: {}", s.stage, b.detail);
        for change in [b.softer_force_change_n, b.stiffer_force_change_n] {
            let c = change.expect("settled");
            assert!(
                c > 1e-4,
                "stage {}: a 15 % heavier sheet pulls more: {b:?}",
                s.stage
            );
        }
        assert!(b.force_second_difference_n.unwrap() <= b.force_limit_n);
        assert!(b.shape_second_difference_m.unwrap() <= b.shape_limit_m);
    }
    for c in &p.counts.per_stage {
        assert!(c.branch_checked >= 1, "stage {}", c.stage);
        assert!(!c.rejected_by.contains_key("material_branch"), "{c:?}");
    }
    let mut off = job.clone();
    off.search.material_branch_rel = Some(0.0);
    let q = planned(&off);
    assert!(q.stages.iter().all(|s| s.material_branch.is_none()));
    assert_eq!(q.total_time_s, p.total_time_s);
    for (a, b) in p.stages.iter().zip(&q.stages) {
        for (ga, gb) in a.grasps.iter().zip(&b.grasps) {
            assert_eq!(ga.position, gb.position, "stage {}", a.stage);
        }
    }
    let mut ten = job.clone();
    ten.search.material_branch_rel = Some(0.1);
    let r = planned(&ten);
    assert!(
        r.stages
            .iter()
            .all(|s| s.material_branch.as_ref().unwrap().material_rel == 0.1)
    );
}

/// When every state fails the check (here: a monitor that tolerates no force or shape change
/// at all, so any response's curvature is too much), the search still returns the cheapest plan
/// through the states that fail only it — the optimum without the check, since every cheaper
/// path fails the same way — and says so: `off_branch_stages` lists every stage, `optimal` is
/// false, and the counts name the check as the reason.
#[test]
fn a_plan_only_through_states_off_their_branch_is_returned_flagged() {
    let mut job = small_job(false);
    let optimum = {
        let mut off = job.clone();
        off.search.material_branch_rel = Some(0.0);
        planned(&off)
    };
    job.monitor.force_tolerance_rel = 1e-12;
    job.monitor.force_floor_n = 1e-12;
    job.monitor.deviation_tolerance_m = 1e-15;
    let p = planned(&job);
    assert!(!p.optimal);
    assert_eq!(p.off_branch_stages, (0..p.stages.len()).collect::<Vec<_>>());
    assert!((p.total_time_s - optimum.total_time_s).abs() < 1e-12);
    for s in &p.stages {
        let b = s.material_branch.as_ref().unwrap();
        assert!(!b.holds);
        assert!(
            b.detail.contains("another equilibrium is near"),
            "{}",
            b.detail
        );
    }
    for c in &p.counts.per_stage {
        assert_eq!(c.feasible, 0, "{c:?}");
        assert!(c.rejected_by["material_branch"] >= 1, "{c:?}");
    }
}

/// The table example (`examples/table_job.json`, inline mold), edited by `edit` first.
fn table_job(edit: impl FnOnce(&mut serde_json::Value)) -> Job {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/table_job.json");
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut doc);
    let jd = layup::input::JobDoc::from_json(&doc.to_string()).unwrap();
    let mold = layup::input::job::mold_inline(&jd.mold, &Default::default())
        .unwrap()
        .unwrap();
    jd.build(mold).unwrap()
}

/// Every robot of the table example gets `home` as its home angles (rad).
fn with_home(doc: &mut serde_json::Value, home: &[f64]) {
    for r in doc["robots"].as_array_mut().unwrap() {
        r["home_joints"] = serde_json::json!(home);
    }
}

/// A square post 0.1 m wide standing from z = −1 m to 2 m around (x, y) (m) added to the
/// table's mold.
fn with_post(doc: &mut serde_json::Value, x: f64, y: f64) {
    let h = 0.05;
    let corners = [
        [x - h, y - h],
        [x + h, y - h],
        [x + h, y + h],
        [x - h, y + h],
    ];
    let mold = &mut doc["mold"];
    for k in 0..4 {
        let (a, b) = (corners[k], corners[(k + 1) % 4]);
        let i = mold["vertices"].as_array().unwrap().len();
        for v in [
            [a[0], a[1], -1.0],
            [b[0], b[1], -1.0],
            [b[0], b[1], 2.0],
            [a[0], a[1], 2.0],
        ] {
            mold["vertices"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!(v));
        }
        for t in [[i, i + 1, i + 2], [i, i + 2, i + 3]] {
            mold["triangles"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!(t));
        }
    }
}

/// Each joint of `q` differs from `reference`'s by whole turns only (rad).
fn same_pose_up_to_turns(q: &[f64], reference: &[f64]) -> bool {
    q.len() == reference.len() && layup::planner::turn_distance(q, reference) < 1e-6
}

/// With home angles (the UR10s upright, clear of the table and each other) the plan has the
/// same grasps and T as without them (the moves to and from home are not part of T; an arm may
/// reach a grasp on another branch, one it can swing to from home) — with the approach recorded as stage 0's moves (`home`, clear by
/// at least `min_arm_clearance_m`) and a retreat per robot that ends on its home angles up to
/// whole turns. Each joint at stage 0 is turned towards home: within half a turn of it.
#[test]
fn home_angles_add_the_approach_and_the_retreat_to_the_plan() {
    let upright = [
        0.0,
        -std::f64::consts::FRAC_PI_2,
        0.0,
        -std::f64::consts::FRAC_PI_2,
        0.0,
        0.0,
    ];
    let bare = planned(&table_job(|_| {}));
    let job = table_job(|d| with_home(d, &upright));
    let p = planned(&job);
    assert!(bare.retreat.is_empty());
    assert!(bare.stages[0].grasps.iter().all(|g| g.move_kind.is_none()));
    assert_eq!(p.total_time_s, bare.total_time_s);
    assert_eq!(p.stages.len(), bare.stages.len());
    let limit = job.limits.min_arm_clearance_m;
    for (s, b) in p.stages.iter().zip(&bare.stages) {
        for (g, h) in s.grasps.iter().zip(&b.grasps) {
            assert_eq!(g.boundary_s_m, h.boundary_s_m, "stage {}", s.stage);
            assert_eq!(g.position, h.position, "stage {}", s.stage);
            // The arm may take another branch of the same TCP pose (one it can swing to from
            // home): its angles put the TCP on the grasp.
            let tcp = job.robots[g.robot].tcp_pose(&g.joints).translation;
            assert!(
                (tcp - Vector3::from(g.position)).norm() < 1e-6,
                "stage {}",
                s.stage
            );
            if s.stage == 0 {
                assert_eq!(g.move_kind.as_deref(), Some("home"));
                assert!(g.move_arm_clearance_m.unwrap() >= limit, "{g:?}");
                assert!(g.move_wrist_clearance_m.unwrap() >= 0.0, "{g:?}");
                for (q, h) in g.joints.iter().zip(&upright) {
                    assert!(
                        (q - h).abs() <= std::f64::consts::PI + 1e-9,
                        "{:?}",
                        g.joints
                    );
                }
            } else {
                assert_eq!(g.move_kind, h.move_kind, "stage {}", s.stage);
            }
        }
    }
    assert_eq!(p.retreat.len(), job.robots.len());
    let last = p.stages.last().unwrap();
    for (r, g) in p.retreat.iter().zip(&last.grasps) {
        assert_eq!(r.robot, g.robot);
        assert!(same_pose_up_to_turns(&r.joints, &upright), "{r:?}");
        for (q, l) in r.joints.iter().zip(&g.joints) {
            assert!((q - l).abs() <= std::f64::consts::PI + 1e-9, "{r:?}");
        }
        assert!(r.arm_clearance_m.unwrap() >= limit, "{r:?}");
    }
    assert!(p.counts.moves_checked >= bare.counts.moves_checked + 2);
    // The moves' times from the UR10's published joint speeds (120 °/s base and shoulder,
    // 180 °/s elbow and wrists), the slowest joint of the slowest robot; the cycle from home
    // to home adds T. Without home angles there are none.
    let speeds = [120.0f64, 120.0, 180.0, 180.0, 180.0, 180.0].map(f64::to_radians);
    let ptp = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .zip(speeds)
            .map(|((x, y), w)| (x - y).abs() / w)
            .fold(0.0, f64::max)
    };
    let approach = p.stages[0]
        .grasps
        .iter()
        .map(|g| ptp(&upright, &g.joints))
        .fold(0.0, f64::max);
    let retreat = p
        .retreat
        .iter()
        .zip(&last.grasps)
        .map(|(r, g)| {
            let t = ptp(&g.joints, &r.joints);
            assert!((r.time_s - t).abs() < 1e-12, "{r:?}: {t}");
            t
        })
        .fold(0.0, f64::max);
    assert!(approach > 0.1 && retreat > 0.1, "{approach} {retreat}");
    assert!((p.approach_time_s.unwrap() - approach).abs() < 1e-12);
    assert!((p.retreat_time_s.unwrap() - retreat).abs() < 1e-12);
    let cycle = approach + p.total_time_s + retreat;
    assert!((p.cycle_time_s.unwrap() - cycle).abs() < 1e-12);
    assert!(bare.approach_time_s.is_none() && bare.cycle_time_s.is_none());
    // At half the joint speeds the same plan's moves take twice as long.
    let half = planned(&table_job(|d| {
        with_home(d, &upright);
        d["search"]["joint_speed_fraction"] = serde_json::json!(0.5);
    }));
    assert_eq!(half.total_time_s, p.total_time_s);
    assert!((half.approach_time_s.unwrap() - 2.0 * approach).abs() < 1e-9);
    assert!((half.retreat_time_s.unwrap() - 2.0 * retreat).abs() < 1e-9);
}

/// A post beside the robots, 0.5 m from each base, and both arms at home stretched out
/// horizontally away from the table (+x). The plan without home angles reaches stage 0 with
/// each arm leaning out towards the table; swinging there joint by joint from home turns the
/// base joint through the post's side, where — computed here from the arm's capsules against
/// the circle inscribed in the post — some link comes within `min_arm_clearance_m`. With the
/// home angles the plan keeps the same grasps and T but starts on another branch of the same
/// TCP poses, whose approach clears.
#[test]
fn an_approach_blocked_by_a_post_starts_the_plan_on_another_branch() {
    let away = [std::f64::consts::PI, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (px, py) = (1.1, 0.15);
    let bare_job = table_job(|d| with_post(d, px, py));
    let bare = planned(&bare_job);
    let job = table_job(|d| {
        with_post(d, px, py);
        with_home(d, &away);
    });
    let limit = job.limits.min_arm_clearance_m;
    // Independently: the joint-interpolated swing from home to the bare plan's stage-0 angles
    // (each joint the short way round), 2,000 samples, against the post's inscribed circle.
    let swing_gap = |r: usize, target: &[f64]| {
        let robot = &job.robots[r];
        let to: Vec<f64> = target
            .iter()
            .zip(&away)
            .map(|(t, h)| {
                let tau = std::f64::consts::TAU;
                h + (t - h + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI
            })
            .collect();
        let mut gap = f64::INFINITY;
        for k in 0..=2000 {
            let s = k as f64 / 2000.0;
            let q: Vec<f64> = away.iter().zip(&to).map(|(a, b)| a + (b - a) * s).collect();
            let parts = layup::robot::body_parts(
                robot,
                &q,
                robot.body.link_radius_m,
                robot.body.tool_radius_m,
            );
            for (i, (_, c)) in parts.iter().enumerate() {
                if i == 0 {
                    continue; // the base column
                }
                // Distance in the xy plane from the post's axis to the capsule's axis.
                let (a, b) = ((c.a.x - px, c.a.y - py), (c.b.x - px, c.b.y - py));
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let len2 = dx * dx + dy * dy;
                let t = if len2 > 0.0 {
                    (-(a.0 * dx + a.1 * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = ((a.0 + t * dx).powi(2) + (a.1 + t * dy).powi(2)).sqrt();
                gap = gap.min(d - c.radius_m - 0.05);
            }
        }
        gap
    };
    let blocked: Vec<usize> = (0..job.robots.len())
        .filter(|&r| swing_gap(r, &bare.stages[0].grasps[r].joints) < limit)
        .collect();
    assert!(
        !blocked.is_empty(),
        "the bare plan's first poses swing clear of the post"
    );
    let p = planned(&job);
    assert_eq!(p.total_time_s, bare.total_time_s);
    for (g, h) in p.stages[0].grasps.iter().zip(&bare.stages[0].grasps) {
        assert_eq!(g.position, h.position);
        assert_eq!(g.move_kind.as_deref(), Some("home"));
        assert!(g.move_arm_clearance_m.unwrap() >= limit, "{g:?}");
    }
    for &r in &blocked {
        let (g, h) = (&p.stages[0].grasps[r], &bare.stages[0].grasps[r]);
        assert!(
            layup::planner::turn_distance(&g.joints, &h.joints) > 0.1,
            "robot {r} kept the branch whose swing meets the post: {:?}",
            g.joints
        );
    }
    assert_eq!(p.retreat.len(), 2);
}

/// Robot 1 at home stretched out along +y with a post just beside its arm, on the table's side
/// (the home angles themselves keep the limit): every approach from there to a stage-0 grasp
/// over the table turns the arm towards the post first. The job plans without home angles; with
/// them, stage 0 has no feasible state, every candidate rejected by constraint 8 with the
/// approach named as the reason.
#[test]
fn a_first_stage_no_branch_approaches_from_home_leaves_no_plan_and_says_why() {
    let (px, py) = (0.95, 1.2);
    planned(&table_job(|d| with_post(d, px, py)));
    let job = table_job(|d| {
        with_post(d, px, py);
        d["robots"][0]["home_joints"] =
            serde_json::json!([std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0]);
        d["robots"][1]["home_joints"] =
            serde_json::json!([-std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0]);
    });
    let np = match run(&job) {
        Err(PlanError::NoPlan(np)) => np,
        other => panic!("expected no plan, got {:?}", other.map(|p| p.total_time_s)),
    };
    assert_eq!(np.blocking.len(), 1, "{:?}", np.blocking);
    let b = &np.blocking[0];
    assert_eq!(b.stage, 0);
    assert_eq!(b.rejected_by.get("manipulability"), Some(&b.candidates));
    let why = &b.reasons["manipulability"];
    assert!(
        why.contains("robot 1") && why.contains("from the home poses") && why.contains("mold"),
        "{why}"
    );
}

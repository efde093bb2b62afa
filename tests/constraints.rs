//! Each of the eight constraints holds in one real solved state and fails in another.

mod common;

use common::{flat_part, grasp_at, ur10_pair};
use layup::constraints::{
    ConstraintKind as K, ConstraintReport, Limits, SolvedState, evaluate, reachability,
};
use layup::part::{Grasp, Part, SettleParams, settle, stage_supports};
use layup::robot::IkParams;
use layup::shell::Workspace;
use nalgebra::Vector3;

/// Solves stage `stage` held by `grasps` and evaluates every constraint.
fn judge(part: &Part, stage: usize, grasps: &[Grasp], limits: &Limits) -> ConstraintReport {
    let robots = ur10_pair();
    let jaws: Vec<_> = robots.iter().map(|r| r.jaw).collect();
    let sup = stage_supports(part, stage, grasps, &jaws).unwrap();
    let mut ws = Workspace::new(&part.model);
    let settled = settle(part, &mut ws, sup, None, &SettleParams::default());
    let report = settled.report;
    let sup = settled.supports;
    assert!(
        report.converged(),
        "solve did not converge: {:?}",
        report.status
    );
    let reach = reachability(&robots, grasps, limits, &IkParams::default(), None);
    let state = SolvedState {
        part,
        stage,
        supports: &sup,
        grasps,
        positions: &report.positions,
        energies: report.energies,
    };
    let r = evaluate(&state, limits, &reach.manipulability);
    eprintln!(
        "tacked {} solves {}: {}",
        settled.tacked.len(),
        settled.solves,
        serde_json::to_string(&r).unwrap()
    );
    r
}

fn holds(r: &ConstraintReport, k: K) -> bool {
    r.get(k).unwrap().satisfied
}

/// Two grasps on the far edge u = 0.6 (arc length 0.6 … 0.9 m along the outline), centred at
/// s = 0.75 ± `spread`, moved by (dx, dy, z) and tilted about the edge by `tilt_deg`.
fn far_edge_tilted(
    part: &Part,
    z: f64,
    dx: f64,
    spread: f64,
    dy: f64,
    tilt_deg: f64,
) -> Vec<Grasp> {
    [0.75 - spread, 0.75 + spread]
        .into_iter()
        .map(|s| grasp_at(part, s, Vector3::new(dx, dy, z), tilt_deg.to_radians()))
        .collect()
}

#[test]
fn each_constraint_holds_in_one_solved_state_and_fails_in_another() {
    let part = flat_part(0.04);
    let lim = Limits::default();
    // Nominal: zone 0 draped; the far edge held so the 0.4 m of free sheet runs up from the drape
    // line at about 30° with a little slack, the jaws tilted to match.
    let nominal_grasps = far_edge_tilted(&part, 0.19, -0.075, 0.075, 0.0, -30.0);
    let nominal = judge(&part, 1, &nominal_grasps, &lim);
    for k in K::ALL {
        assert!(
            holds(&nominal, k),
            "{} fails in the nominal state: {:?}",
            k.name(),
            nominal.get(k)
        );
    }
    assert!(nominal.feasible());

    // Grippers near table height: the later zones sag onto and through the table (2 and 5).
    let low = judge(
        &part,
        1,
        &far_edge_tilted(&part, 0.02, -0.05, 0.075, 0.0, 0.0),
        &lim,
    );
    assert!(
        !holds(&low, K::MoldCollision),
        "{:?}",
        low.get(K::MoldCollision)
    );
    assert!(
        !holds(&low, K::UndrapedDistance),
        "{:?}",
        low.get(K::UndrapedDistance)
    );

    // Jaws pulled 2 cm further apart than the sheet allows: stretched (1).
    let mut stretched = nominal_grasps.clone();
    stretched[0].pose.translation.y -= 0.02;
    stretched[1].pose.translation.y += 0.02;
    let stretched = judge(&part, 1, &stretched, &lim);
    assert!(
        !holds(&stretched, K::ElasticEnergy),
        "{:?}",
        stretched.get(K::ElasticEnergy)
    );

    // Grippers right above the drape line: the sheet hangs straight down and the zone being draped
    // is far from its target (4).
    let high = judge(
        &part,
        1,
        &far_edge_tilted(&part, 0.38, -0.4, 0.075, 0.0, -90.0),
        &lim,
    );
    assert!(
        !holds(&high, K::DrapingDistance),
        "{:?}",
        high.get(K::DrapingDistance)
    );

    // Grippers shifted sideways: the zone's edges miss the demarcation (7).
    let shifted = judge(
        &part,
        1,
        &far_edge_tilted(&part, 0.19, -0.075, 0.075, 0.1, -30.0),
        &lim,
    );
    assert!(
        !holds(&shifted, K::Alignment),
        "{:?}",
        shifted.get(K::Alignment)
    );

    // Droop (6): the grippers pulled 12 cm back towards the drape line leave the sheet slack,
    // so the free edges of the later zones sag further below the grippers; with a limit between
    // the two droop factors, the nominal state holds and the slack one fails.
    let slack_grasps = far_edge_tilted(&part, 0.19, -0.195, 0.075, 0.0, -30.0);
    let f_nominal = nominal.get(K::Droop).unwrap().value.unwrap();
    let f_slack = judge(&part, 1, &slack_grasps, &lim)
        .get(K::Droop)
        .unwrap()
        .value
        .unwrap();
    assert!(
        f_slack > f_nominal + 0.01,
        "droop {f_slack} vs nominal {f_nominal}"
    );
    let droop_lim = Limits {
        max_droop_m: 0.5 * (f_nominal + f_slack),
        ..Limits::default()
    };
    assert!(
        judge(&part, 1, &nominal_grasps, &droop_lim)
            .get(K::Droop)
            .unwrap()
            .satisfied
    );
    assert!(
        !judge(&part, 1, &slack_grasps, &droop_lim)
            .get(K::Droop)
            .unwrap()
            .satisfied
    );

    // Far out of the UR10s' reach (8): IK fails for both.
    let robots = ur10_pair();
    let mut away = nominal_grasps.clone();
    for g in &mut away {
        g.pose.translation.x -= 2.0;
    }
    let reach = reachability(&robots, &away, &lim, &IkParams::default(), None);
    assert!(!reach.manipulability.satisfied && reach.solutions.iter().all(Option::is_none));

    // Self-collision (3): the grippers turn the far edge over and lay it back 3 mm above the
    // sheet lying on the table, so the free sheet folds onto itself. With a 5 mm margin (well
    // below the 4 cm mesh edges, so a smooth sheet never trips it) the fold fails, nominal holds.
    let folded_grasps: Vec<Grasp> = far_edge_tilted(&part, 0.003, -0.3, 0.075, 0.0, -180.0);
    let margin = Limits {
        self_margin_m: Some(0.005),
        ..Limits::default()
    };
    let folded = judge(&part, 1, &folded_grasps, &margin);
    assert!(
        !folded.get(K::SelfCollision).unwrap().satisfied,
        "{:?}",
        folded.get(K::SelfCollision)
    );
    let flat = judge(&part, 1, &nominal_grasps, &margin);
    assert!(
        flat.get(K::SelfCollision).unwrap().satisfied,
        "{:?}",
        flat.get(K::SelfCollision)
    );
    assert!(holds(&nominal, K::SelfCollision));
}

use layup::constraints::{SolvedState, evaluate, reachability};
use layup::input::{JobDoc, mold_from_bytes};
use layup::part::{SettleParams, settle, stage_supports};
use layup::planner::stage_candidates;
use layup::shell::Workspace;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let name = &a[1];
    let stage: usize = a[2].parse().unwrap();
    let text = std::fs::read_to_string(format!("examples/parts/{name}.json")).unwrap();
    let stl = std::fs::read(format!("examples/parts/{name}.stl")).unwrap();
    let mold = mold_from_bytes(&stl, "x.stl", None, None, &Default::default()).unwrap();
    let job = JobDoc::from_json(&text).unwrap().build(mold).unwrap();
    let part = &job.part;
    let (frame, cands) = stage_candidates(part, &job.robots, stage, &job.search);
    println!("{frame:?} {}", cands.len());
    let jaws: Vec<_> = job.robots.iter().map(|r| r.jaw).collect();
    let mut ws = Workspace::new(&part.model);
    for (ci, c) in cands.iter().enumerate() {
        let reach = reachability(&job.robots, &c.grasps, &job.limits, &job.search.ik, None);
        let sup = stage_supports(part, stage, &c.grasps, &jaws).unwrap();
        let t = std::time::Instant::now();
        let s = settle(part, &mut ws, sup, None, &SettleParams::default());
        let st = SolvedState {
            part,
            stage,
            supports: &s.supports,
            grasps: &c.grasps,
            positions: &s.report.positions,
            energies: s.report.energies,
        };
        let r = evaluate(&st, &job.limits, &reach.manipulability);
        let g: Vec<_> = c
            .grasps
            .iter()
            .map(|g| (g.at.s_m, g.pose.translation))
            .collect();
        println!(
            "cand {ci} lift {} {:?} conv {} solves {} it {} tacked {} {:.2}s viol {:?}",
            c.lift_index,
            g.iter()
                .map(|x| format!("s={:.3} p=({:.3},{:.3},{:.3})", x.0, x.1.x, x.1.y, x.1.z))
                .collect::<Vec<_>>(),
            s.report.converged(),
            s.solves,
            s.iterations,
            s.tacked.len(),
            t.elapsed().as_secs_f64(),
            r.violated()
        );
        println!("   {}", serde_json::to_string(&r).unwrap());
        if a.len() > 3 && a[3] == "line" && ci == a[4].parse::<usize>().unwrap() {
            let mesh = part.model.mesh();
            let x = &s.report.positions;
            let mut rows: Vec<(f64, usize)> = (0..mesh.rest.len())
                .filter(|&v| (mesh.rest[v].y - 0.18).abs() < 0.012)
                .map(|v| (mesh.rest[v].x, v))
                .collect();
            rows.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (u, v) in rows {
                println!(
                    "  u {:.3} zone {} draped {} x ({:.3},{:.3},{:.3}) sd {:.4}",
                    u,
                    part.assignment.zone_of_vertex[v],
                    s.supports.draped[v],
                    x[v].x,
                    x[v].y,
                    x[v].z,
                    part.mold_query.closest(&x[v]).signed_distance_m
                );
            }
        }
        if a.len() > 3 && a[3] == "x" {
            // where does it touch
            let mesh = part.model.mesh();
            let x = &s.report.positions;
            let mut worst: Vec<(f64, usize)> = (0..mesh.rest.len())
                .filter(|&v| !s.supports.draped[v])
                .map(|v| (part.mold_query.closest(&x[v]).signed_distance_m, v))
                .collect();
            worst.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (d, v) in worst.iter().take(8) {
                println!(
                    "     v{v} rest {:?} zone {} sd {:.4} x {:?}",
                    mesh.rest[*v].as_slice(),
                    part.assignment.zone_of_vertex[*v],
                    d,
                    x[*v].as_slice()
                );
            }
        }
    }
}

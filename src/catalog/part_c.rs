//! Part C: a dome (Gaussian bump 0.13 m high, σ = 0.35 m: doubly curved everywhere, 0.47 m
//! radius of curvature at the top) on a 1.6 m × 1.4 m base; the 0.5 m × 0.4 m ply covers one
//! flank of it (a fairing quarter), fishnet-draped from the top downhill (the fibres shear by up
//! to ~4°) and laid in 8 zones from the top outwards. A ply centred on the dome would need
//! draping outwards in two directions with a gripper on each free side, which the planner's
//! model (one grasped edge per stage) does not cover: see BENCHMARKS.md.

use super::ExamplePart;
use super::common::{StripJob, ZoneAxis, prepreg, robot, strip_job};
use crate::geometry::surface::height_field;

/// Tool surface height (m) at (x, y) (m).
pub fn height(x: f64, y: f64) -> f64 {
    0.13 * (-(x * x + y * y) / (0.35 * 0.35)).exp()
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.7, 0.9), (-0.7, 0.7), 80, 70).expect("valid generated mold");
    let job = strip_job(StripJob {
        name: "part-c: dome flank, 8 zones",
        mold_file: "part_c.stl",
        length_m: 0.5,
        width_m: 0.4,
        edge_length_m: 0.018,
        zones: 8,
        zone_axis: ZoneAxis::AlongU,
        seed_u_m: 0.0,
        seed_mold: [0.0, 0.0, height(0.0, 0.0)],
        cell_m: 0.015,
        material: prepreg(),
        robots: vec![
            robot("ur10", 0.95, -0.45, 0.0),
            robot("ur10", 0.95, 0.45, 0.0),
        ],
    });
    ExamplePart {
        name: "part_c",
        mold,
        job,
    }
}

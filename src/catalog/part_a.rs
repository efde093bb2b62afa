//! Part A: a long tool, 1.6 m × 0.8 m, with a 0.08 m ramp and gentle double curvature; the
//! 1.2 m × 0.5 m ply is draped from the low end up the ramp in 9 zones.

use super::ExamplePart;
use super::common::{StripJob, ZoneAxis, prepreg, robot, smoothstep, strip_job};
use crate::geometry::surface::height_field;

/// Tool surface height (m) at (x, y) (m).
pub fn height(x: f64, y: f64) -> f64 {
    0.08 * smoothstep((x + 0.1) / 0.3)
        + 0.025 * (1.0 - (y / 0.4).powi(2))
        + 0.015 * (1.0 - (x / 0.8).powi(2))
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.8, 0.8), (-0.4, 0.4), 64, 32).expect("valid generated mold");
    let job = strip_job(StripJob {
        name: "part-a: ramp tool, 9 zones",
        mold_file: "part_a.stl",
        length_m: 1.2,
        width_m: 0.5,
        edge_length_m: 0.018,
        zones: 9,
        zone_axis: ZoneAxis::AlongU,
        seed_u_m: 0.0,
        seed_mold: [-0.6, 0.0, height(-0.6, 0.0)],
        cell_m: 0.02,
        material: prepreg(),
        robots: vec![
            robot("ur10", 1.05, -0.6, 0.0),
            robot("ur10", 1.05, 0.6, 0.0),
        ],
    });
    ExamplePart {
        name: "part_a",
        mold,
        job,
    }
}

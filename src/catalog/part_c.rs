//! Part C: a dome (Gaussian bump 0.13 m high on a 1.0 m × 1.0 m base, doubly curved everywhere);
//! the 0.6 m × 0.6 m ply is draped from the dome's top outwards by fishnet and laid in 8 zones
//! across it.

use super::ExamplePart;
use super::common::{StripJob, ZoneAxis, prepreg, robot, strip_job};
use crate::geometry::surface::height_field;

/// Tool surface height (m) at (x, y) (m).
pub fn height(x: f64, y: f64) -> f64 {
    0.13 * (-(x * x + y * y) / (0.22 * 0.22)).exp()
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.5, 0.5), (-0.5, 0.5), 50, 50).expect("valid generated mold");
    let s = 0.6;
    let job = strip_job(StripJob {
        name: "part-c: dome, 8 zones",
        mold_file: "part_c.stl",
        length_m: s,
        width_m: s,
        edge_length_m: 0.018,
        zones: 8,
        zone_axis: ZoneAxis::AlongU,
        seed_u_m: 0.5 * s,
        seed_mold: [0.0, 0.0, height(0.0, 0.0)],
        cell_m: 0.015,
        material: prepreg(),
        robots: vec![
            robot("ur10", 0.85, -0.55, 0.0),
            robot("kuka-iiwa7", 0.6, 0.5, 0.0),
        ],
    });
    ExamplePart {
        name: "part_c",
        mold,
        job,
    }
}

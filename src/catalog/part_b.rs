//! Part B: a hat-section stringer tool, 1.2 m long; crown 0.06 m high and 0.1 m wide, walls of
//! up to ~52°, flanges; the 1.0 m × 0.36 m ply wraps crown, walls and flanges and is draped along
//! the stringer in 6 zones.

use super::ExamplePart;
use super::common::{StripJob, prepreg, robot, smoothstep, strip_job};
use crate::geometry::surface::height_field;
use crate::input::scenario::MembraneDoc;

/// Tool surface height (m) at (x, y) (m): the hat profile across y.
pub fn height(_x: f64, y: f64) -> f64 {
    0.06 * smoothstep((0.12 - y.abs()) / 0.07)
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.6, 0.6), (-0.3, 0.3), 48, 60).expect("valid generated mold");
    let mut material = prepreg();
    // A mildly orthotropic prepreg: stiffer along the stringer.
    material.membrane = MembraneDoc::Orthotropic {
        e1: 4.0e9,
        e2: 3.0e9,
        nu12: 0.25,
        g12: 1.2e9,
        angle: 0.0,
    };
    let job = strip_job(StripJob {
        name: "part-b: hat-section stringer, 6 zones",
        mold_file: "part_b.stl",
        length_m: 1.0,
        width_m: 0.36,
        edge_length_m: 0.02,
        zones: 6,
        seed_u_m: 0.0,
        seed_mold: [-0.5, 0.0, height(-0.5, 0.0)],
        cell_m: 0.015,
        material,
        robots: vec![
            robot("kuka-iiwa7", 0.7, -0.45, 0.0),
            robot("kuka-iiwa7", 0.7, 0.45, 0.0),
        ],
    });
    ExamplePart {
        name: "part_b",
        mold,
        job,
    }
}

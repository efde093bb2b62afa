//! Part B: a hat-section stringer tool, 1.2 m long; crown 0.06 m high and 0.1 m wide, walls of
//! up to ~52°, flanges; the 1.0 m × 0.36 m ply (u along the stringer) wraps crown, walls and
//! flanges and is laid across the profile in 6 strips along the stringer: from the −y flange up
//! the wall, over the crown and down to the +y flange, the grippers on the ply's +y edge.
//!
//! Laid along the stringer instead (strips across it, the grippers on the far end), the held
//! sheet keeps the hat's section at the drape line and cannot be lifted without flattening it
//! (tens of joules of membrane energy); see `BENCHMARKS.md`.

use super::ExamplePart;
use super::common::{StripJob, ZoneAxis, prepreg, robot, smoothstep, strip_job};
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
    let mut job = strip_job(StripJob {
        name: "part-b: hat-section stringer, 6 zones",
        mold_file: "part_b.stl",
        length_m: 1.0,
        width_m: 0.36,
        edge_length_m: 0.02,
        zones: 6,
        zone_axis: ZoneAxis::AlongV,
        seed_u_m: 0.0,
        seed_mold: [-0.5, 0.0, height(-0.5, 0.0)],
        cell_m: 0.015,
        material,
        robots: vec![
            robot("ur10", -0.45, 0.8, 0.0),
            robot("ur10", 0.45, 0.8, 0.0),
        ],
    });
    // The first zones lie on the −y wall, which faces the crown: the held sheet has to climb
    // over the crown from there, so the heights reach 0.9 of the free length. With the default
    // heights (0.2–0.6) every stage-0 and stage-1 chord runs through the crown, and the search
    // only gets there through its last, steep rung after every chord ratio: the same kind of
    // plan in ~2 minutes instead of ~7 s (BENCHMARKS.md).
    job.search.lift_fractions = Some(vec![0.3, 0.45, 0.6, 0.75, 0.9]);
    ExamplePart {
        name: "part_b",
        mold,
        job,
    }
}

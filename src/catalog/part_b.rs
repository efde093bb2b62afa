//! Part B: a hat-section stringer tool, 1.2 m long; crown 0.06 m high and 0.1 m wide, walls of
//! up to ~52°, flanges; the 1.0 m × 0.36 m ply wraps crown, walls and flanges and is draped along
//! the stringer in 6 zones.

use super::ExamplePart;
use super::common::{prepreg, robot, smoothstep, strip_zones};
use crate::geometry::surface::height_field;
use crate::input::job::{DrapingDoc, JobDoc, MoldDoc, PlyDoc, SearchDoc};
use crate::input::scenario::MembraneDoc;

/// Tool surface height (m) at (x, y) (m): the hat profile across y.
pub fn height(_x: f64, y: f64) -> f64 {
    0.06 * smoothstep((0.12 - y.abs()) / 0.07)
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.6, 0.6), (-0.3, 0.3), 48, 60).expect("valid generated mold");
    let (l, w) = (1.0, 0.36);
    let mut material = prepreg();
    // A mildly orthotropic prepreg: stiffer along the stringer.
    material.membrane = MembraneDoc::Orthotropic {
        e1: 4.0e9,
        e2: 3.0e9,
        nu12: 0.25,
        g12: 1.2e9,
        angle: 0.0,
    };
    let job = JobDoc {
        name: Some("part-b: hat-section stringer, 6 zones".into()),
        mold: MoldDoc::File {
            file: "part_b.stl".into(),
            format: None,
            unit: None,
        },
        ply: PlyDoc {
            outline: vec![[0.0, 0.0], [l, 0.0], [l, w], [0.0, w]],
            edge_length: 0.02,
            min_angle_deg: None,
        },
        material,
        draping: DrapingDoc::Fishnet {
            seed_ply: [0.0, 0.5 * w],
            seed_mold: [-0.5, 0.0, height(-0.5, 0.0)],
            warp_direction: [1.0, 0.0, 0.0],
            warp_angle: 0.0,
            cell: Some(0.015),
            locking_angle_deg: None,
        },
        zones: strip_zones(l, w, 6),
        robots: vec![
            robot("kuka-iiwa7", 0.7, -0.45, 0.0),
            robot("kuka-iiwa7", 0.7, 0.45, 0.0),
        ],
        limits: Default::default(),
        search: SearchDoc::default(),
        gravity: [0.0, 0.0, -9.81],
    };
    ExamplePart {
        name: "part_b",
        mold,
        job,
    }
}

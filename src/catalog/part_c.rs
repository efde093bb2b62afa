//! Part C: a dome (Gaussian bump 0.13 m high on a 1.0 m × 1.0 m base, doubly curved everywhere);
//! the 0.6 m × 0.6 m ply is draped from the dome's top outwards by fishnet and laid in 8 zones
//! across it.

use super::ExamplePart;
use super::common::{prepreg, robot, strip_zones};
use crate::geometry::surface::height_field;
use crate::input::job::{DrapingDoc, JobDoc, MoldDoc, PlyDoc, SearchDoc};

/// Tool surface height (m) at (x, y) (m).
pub fn height(x: f64, y: f64) -> f64 {
    0.13 * (-(x * x + y * y) / (0.22 * 0.22)).exp()
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.5, 0.5), (-0.5, 0.5), 50, 50).expect("valid generated mold");
    let s = 0.6;
    let job = JobDoc {
        name: Some("part-c: dome, 8 zones".into()),
        mold: MoldDoc::File {
            file: "part_c.stl".into(),
            format: None,
            unit: None,
        },
        ply: PlyDoc {
            outline: vec![[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]],
            edge_length: 0.018,
            min_angle_deg: None,
        },
        material: prepreg(),
        draping: DrapingDoc::Fishnet {
            seed_ply: [0.5 * s, 0.5 * s],
            seed_mold: [0.0, 0.0, height(0.0, 0.0)],
            warp_direction: [1.0, 0.0, 0.0],
            warp_angle: 0.0,
            cell: Some(0.015),
            locking_angle_deg: None,
        },
        zones: strip_zones(s, s, 8),
        robots: vec![
            robot("ur10", 0.85, -0.55, 0.0),
            robot("kuka-iiwa7", 0.6, 0.5, 0.0),
        ],
        limits: Default::default(),
        search: SearchDoc::default(),
        gravity: [0.0, 0.0, -9.81],
    };
    ExamplePart {
        name: "part_c",
        mold,
        job,
    }
}

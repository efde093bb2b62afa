//! Part A: a long tool, 1.6 m × 0.8 m, with a 0.08 m ramp and gentle double curvature; the
//! 1.2 m × 0.5 m ply is draped from the low end up the ramp in 9 zones.

use super::ExamplePart;
use super::common::{prepreg, robot, smoothstep, strip_zones};
use crate::geometry::surface::height_field;
use crate::input::job::{DrapingDoc, JobDoc, MoldDoc, PlyDoc, SearchDoc};

/// Tool surface height (m) at (x, y) (m).
pub fn height(x: f64, y: f64) -> f64 {
    0.08 * smoothstep((x + 0.1) / 0.3)
        + 0.025 * (1.0 - (y / 0.4).powi(2))
        + 0.015 * (1.0 - (x / 0.8).powi(2))
}

pub fn part() -> ExamplePart {
    let mold =
        height_field(height, (-0.8, 0.8), (-0.4, 0.4), 64, 32).expect("valid generated mold");
    let (l, w) = (1.2, 0.5);
    let job = JobDoc {
        name: Some("part-a: ramp tool, 9 zones".into()),
        mold: MoldDoc::File {
            file: "part_a.stl".into(),
            format: None,
            unit: None,
        },
        ply: PlyDoc {
            outline: vec![[0.0, 0.0], [l, 0.0], [l, w], [0.0, w]],
            edge_length: 0.018,
            min_angle_deg: None,
        },
        material: prepreg(),
        draping: DrapingDoc::Fishnet {
            seed_ply: [0.0, 0.5 * w],
            seed_mold: [-0.6, 0.0, height(-0.6, 0.0)],
            warp_direction: [1.0, 0.0, 0.0],
            warp_angle: 0.0,
            cell: Some(0.02),
            locking_angle_deg: None,
        },
        zones: strip_zones(l, w, 9),
        robots: vec![
            robot("ur10", 1.05, -0.6, 0.0),
            robot("ur10", 1.05, 0.6, 0.0),
        ],
        limits: Default::default(),
        search: SearchDoc::default(),
        gravity: [0.0, 0.0, -9.81],
    };
    ExamplePart {
        name: "part_a",
        mold,
        job,
    }
}

//! Pieces the example parts share: prepreg material, strip zones, robot setups.

use crate::input::job::{
    DrapingDoc, JobDoc, MoldDoc, PlyDoc, PoseDoc, RobotDoc, SearchDoc, ZoneDoc,
};
use crate::input::scenario::{MaterialDoc, MembraneDoc};

/// Smoothstep 3t² − 2t³ of t clamped to [0, 1].
pub fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Prepreg-like: 0.3 kg/m², h = 0.3 mm, E = 3.3 GPa (E·h ≈ 1e6 N/m), B = 1e-3 N·m (the benchmark
/// material).
pub fn prepreg() -> MaterialDoc {
    MaterialDoc {
        areal_density: Some(0.3),
        density: None,
        thickness: 3e-4,
        membrane: MembraneDoc::Isotropic {
            young: 3.3e9,
            poisson: 0.3,
        },
        bending_rigidity: 1e-3,
    }
}

/// Which way the strip zones of a [`StripJob`] run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZoneAxis {
    /// Strips across the ply's length, laid one after another in +u.
    AlongU,
    /// Strips along the ply's length, laid one after another across it in +v (e.g. across a
    /// profile that is extruded along u).
    AlongV,
}

/// `n` strips of equal size over [0, length] × [0, width], draped in +u or +v.
pub fn strip_zones(length: f64, width: f64, n: usize, axis: ZoneAxis) -> Vec<ZoneDoc> {
    (0..n)
        .map(|k| {
            let (a, b) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
            match axis {
                ZoneAxis::AlongU => {
                    let (u0, u1) = (length * a, length * b);
                    ZoneDoc {
                        region: vec![[u0, 0.0], [u1, 0.0], [u1, width], [u0, width]],
                        direction: Some([1.0, 0.0]),
                    }
                }
                ZoneAxis::AlongV => {
                    let (v0, v1) = (width * a, width * b);
                    ZoneDoc {
                        region: vec![[0.0, v0], [length, v0], [length, v1], [0.0, v1]],
                        direction: Some([0.0, 1.0]),
                    }
                }
            }
        })
        .collect()
}

/// A robot with its base at (x, y, 0) turned by `yaw` (rad) about z, flange pointing down onto a
/// TCP 0.12 m below it whose z axis points up (the sheet normal of a flat-held ply).
pub fn robot(model: &str, x: f64, y: f64, yaw: f64) -> RobotDoc {
    RobotDoc {
        model: model.into(),
        base: PoseDoc {
            position: [x, y, 0.0],
            rotation: [0.0, 0.0, yaw],
        },
        tcp: Some(PoseDoc {
            position: [0.0, 0.0, 0.12],
            rotation: [std::f64::consts::PI, 0.0, 0.0],
        }),
        jaw: None,
        link_radius: None,
        tool_radius: None,
        home_joints: None,
    }
}

/// What differs between the example jobs: a rectangular `length` × `width` ply (m) in `zones`
/// strips (laid in +u or +v, `zone_axis`), fishnet-draped with its u axis along +x from the
/// middle of its u = `seed_u` line onto `seed_mold`.
pub struct StripJob {
    pub name: &'static str,
    pub mold_file: &'static str,
    pub length_m: f64,
    pub width_m: f64,
    pub edge_length_m: f64,
    pub zones: usize,
    pub zone_axis: ZoneAxis,
    pub seed_u_m: f64,
    pub seed_mold: [f64; 3],
    pub cell_m: f64,
    pub material: MaterialDoc,
    pub robots: Vec<RobotDoc>,
}

/// The JOB document of a [`StripJob`], every other setting at its default.
pub fn strip_job(s: StripJob) -> JobDoc {
    let (l, w) = (s.length_m, s.width_m);
    JobDoc {
        name: Some(s.name.into()),
        mold: MoldDoc::File {
            file: s.mold_file.into(),
            format: None,
            unit: None,
        },
        ply: PlyDoc {
            outline: vec![[0.0, 0.0], [l, 0.0], [l, w], [0.0, w]],
            edge_length: s.edge_length_m,
            min_angle_deg: None,
        },
        material: s.material,
        draping: DrapingDoc::Fishnet {
            seed_ply: [s.seed_u_m, 0.5 * w],
            seed_mold: s.seed_mold,
            warp_direction: [1.0, 0.0, 0.0],
            warp_angle: 0.0,
            cell: Some(s.cell_m),
            locking_angle_deg: None,
        },
        zones: strip_zones(l, w, s.zones, s.zone_axis),
        robots: s.robots,
        limits: Default::default(),
        search: SearchDoc::default(),
        gravity: [0.0, 0.0, -9.81],
        monitor: Default::default(),
    }
}

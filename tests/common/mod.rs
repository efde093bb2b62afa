//! Shared fixtures: a small flat-mold part with three zones and two UR10s.
#![allow(dead_code)]

use layup::geometry::surface::height_field;
use layup::geometry::{
    DrapingSource, FishnetParams, MeshOptions, PlyMesh, Point2, Point3, Polygon, Zone, mesh_ply,
};
use layup::part::{Grasp, Part, PartOptions, grasp_frame_pose};
use layup::robot::{ArmBody, ArmModel, Jaw, Pose, RobotSetup};
use layup::shell::{Material, Membrane};
use nalgebra::Vector3;

/// Prepreg-like: 0.3 kg/m², h = 0.3 mm, E·h = 1e6 N/m, B = 1e-3 N·m.
pub fn prepreg() -> Material {
    Material::new(
        0.3,
        3e-4,
        Membrane::Isotropic {
            young_pa: 1e6 / 3e-4,
            poisson: 0.3,
        },
        1e-3,
    )
    .unwrap()
}

/// A 0.6 m × 0.3 m ply on a flat table z = 0, three zones along u draped in +u.
pub fn flat_part(edge_m: f64) -> Part {
    let mold = height_field(|_, _| 0.0, (-0.3, 0.9), (-0.3, 0.6), 6, 5).unwrap();
    let outline = Polygon::rectangle(0.0, 0.0, 0.6, 0.3).unwrap();
    let zones = (0..3)
        .map(|k| Zone {
            region: Polygon::rectangle(0.2 * k as f64, 0.0, 0.2 * (k + 1) as f64, 0.3).unwrap(),
            direction: Point2::new(1.0, 0.0),
        })
        .collect();
    let draping = DrapingSource::Fishnet(FishnetParams {
        seed_ply: Point2::new(0.0, 0.15),
        seed_mold: Point3::new(0.0, 0.15, 0.0),
        warp_direction: Point3::x(),
        warp_angle_rad: 0.0,
        cell_m: edge_m,
        locking_angle_rad: 50f64.to_radians(),
    });
    let options = PartOptions {
        mesh: MeshOptions {
            edge_length_m: edge_m,
            ..MeshOptions::default()
        },
        ..PartOptions::default()
    };
    Part::new(mold, outline, zones, prepreg(), &draping, &options).unwrap()
}

/// Two UR10s beyond the far edge (u = 0.6), flange pointing down onto the TCP.
pub fn ur10_pair() -> Vec<RobotSetup> {
    let tcp = Pose::from_vectors(
        Vector3::new(0.0, 0.0, 0.1),
        Vector3::new(std::f64::consts::PI, 0.0, 0.0),
    );
    [-0.35, 0.65]
        .into_iter()
        .map(|y| RobotSetup {
            arm: ArmModel::ur10(),
            base: Pose::from_vectors(Vector3::new(1.1, y, 0.0), Vector3::zeros()),
            tcp,
            jaw: Jaw::default(),
            body: ArmBody::for_arm(&ArmModel::ur10()),
        })
        .collect()
}

/// Grasps at arc length `s` (m) with the flat grasp frame lifted/moved by `offset` (m) and rotated
/// about the edge tangent by `tilt` (rad).
pub fn grasp_at(part: &Part, s: f64, offset: Vector3<f64>, tilt: f64) -> Grasp {
    let at = part.boundary.at(s);
    let flat = grasp_frame_pose(&at);
    let tilt = Pose::from_vectors(Vector3::zeros(), Vector3::new(tilt, 0.0, 0.0));
    let mut pose = flat.compose(&tilt);
    pose.translation += offset;
    Grasp { at, pose }
}

/// A strip u ∈ [−c, l] × [0, w] (m) meshed at `h` (m), conforming to the clamp region u ≤ 0
/// (the overhang the cantilevers are held by).
pub fn overhang_strip_mesh(l: f64, w: f64, c: f64, h: f64) -> PlyMesh {
    let rect = |u0, v0, u1, v1| Polygon::rectangle(u0, v0, u1, v1).expect("valid rectangle");
    mesh_ply(
        &rect(-c, 0.0, l, w),
        &[rect(-2.0 * c, -0.01, 0.0, w + 0.01)],
        &MeshOptions {
            edge_length_m: h,
            ..Default::default()
        },
    )
    .expect("strip mesh")
}

/// The cantilever strips' material: E = 5e8 Pa, h = 0.3 mm, ν = 0.3, areal density `rho_a`
/// (kg/m²), bending rigidity `b` (N·m).
pub fn strip_material(rho_a: f64, b: f64) -> Material {
    Material::new(
        rho_a,
        3e-4,
        Membrane::Isotropic {
            young_pa: 5e8,
            poisson: 0.3,
        },
        b,
    )
    .expect("strip material")
}

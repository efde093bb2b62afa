//! Simulated depth sensors for the paper's experiment and for tests: a pinhole camera casting one
//! ray per pixel at the scene (parry BVH ray casts), with depth noise growing with the square of
//! the range (σ = `noise_at_1m_m` · d², d in m), random dropouts and no return at grazing
//! incidence. Deterministic for a seed.

use nalgebra::{Matrix3, Vector3};
use parry3d_f64::math::Vector as PVec;
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::TriMesh;

use crate::geometry::Point3;
use crate::robot::{Capsule, Pose};

/// A depth camera: looks along +z of its frame (x right, y down in the image).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthSensor {
    pub id: String,
    /// Sensor frame → cell frame.
    pub pose: Pose,
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view (rad).
    pub fov_x_rad: f64,
    /// Depth noise at 1 m (m, default 0.002).
    pub noise_at_1m_m: f64,
    /// Fraction of pixels with no return (default 0.02).
    pub dropout: f64,
    /// Longest range (m, default 4).
    pub max_range_m: f64,
    /// No return when the ray meets the surface more obliquely than this (rad from the normal,
    /// default 80°).
    pub grazing_limit_rad: f64,
}

impl DepthSensor {
    /// A sensor at `eye` looking at `target` (cell frame, m), image x roughly horizontal.
    pub fn look_at(id: &str, eye: Point3, target: Point3, width: usize, height: usize) -> Self {
        let z = (target - eye).normalize();
        let up = if z.z.abs() > 0.95 {
            Vector3::y()
        } else {
            Vector3::z()
        };
        let x = z.cross(&up).normalize();
        let y = z.cross(&x);
        Self {
            id: id.into(),
            pose: Pose::from_matrix(eye, Matrix3::from_columns(&[x, y, z])),
            width,
            height,
            fov_x_rad: 70f64.to_radians(),
            noise_at_1m_m: 0.002,
            dropout: 0.02,
            max_range_m: 4.0,
            grazing_limit_rad: 80f64.to_radians(),
        }
    }
}

/// SplitMix64: a small deterministic generator.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A triangle mesh as a parry shape (None when parry refuses it).
pub fn trimesh(vertices: &[Point3], triangles: &[[usize; 3]]) -> Option<TriMesh> {
    TriMesh::new(
        vertices.iter().map(|p| PVec::new(p.x, p.y, p.z)).collect(),
        triangles
            .iter()
            .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
            .collect(),
    )
    .ok()
}

/// A capsule drawn as a closed tube (`sides` facets around, flat ends) of its radius, for the
/// scene: a robot's link or tool. Every surface point is within the capsule.
pub fn tube_mesh(c: &Capsule, sides: usize) -> (Vec<Point3>, Vec<[usize; 3]>) {
    let (n1, n2) = c.axis_frame();
    let sides = sides.max(3);
    let mut v = vec![c.a, c.b];
    for k in 0..sides {
        let phi = std::f64::consts::TAU * k as f64 / sides as f64;
        let off = (n1 * phi.cos() + n2 * phi.sin()) * c.radius_m;
        v.push(c.a + off);
        v.push(c.b + off);
    }
    let mut t = Vec::with_capacity(4 * sides);
    for k in 0..sides {
        let (a0, b0) = (2 + 2 * k, 3 + 2 * k);
        let (a1, b1) = (2 + 2 * ((k + 1) % sides), 3 + 2 * ((k + 1) % sides));
        t.push([a0, a1, b1]);
        t.push([a0, b1, b0]);
        t.push([0, a1, a0]);
        t.push([1, b0, b1]);
    }
    (v, t)
}

/// Renders the scene (meshes in the cell frame) into points in the sensor frame (m).
pub fn render(sensor: &DepthSensor, scene: &[&TriMesh], rng: &mut Rng) -> Vec<[f32; 3]> {
    let f = 0.5 * sensor.width as f64 / (0.5 * sensor.fov_x_rad).tan();
    let (cx, cy) = (0.5 * sensor.width as f64, 0.5 * sensor.height as f64);
    let r = sensor.pose.rotation;
    let eye = sensor.pose.translation;
    let origin = PVec::new(eye.x, eye.y, eye.z);
    let cos_limit = sensor.grazing_limit_rad.cos();
    let mut out = Vec::with_capacity(sensor.width * sensor.height);
    for j in 0..sensor.height {
        for i in 0..sensor.width {
            if rng.uniform() < sensor.dropout {
                continue;
            }
            let local =
                Vector3::new((i as f64 + 0.5 - cx) / f, (j as f64 + 0.5 - cy) / f, 1.0).normalize();
            let d = r * local;
            let ray = Ray::new(origin, PVec::new(d.x, d.y, d.z));
            let mut best: Option<(f64, Vector3<f64>)> = None;
            for m in scene {
                if let Some(hit) = m.cast_local_ray_and_get_normal(&ray, sensor.max_range_m, true)
                    && best.is_none_or(|b| hit.time_of_impact < b.0)
                {
                    let n = hit.normal;
                    best = Some((hit.time_of_impact, Vector3::new(n.x, n.y, n.z)));
                }
            }
            let Some((t, n)) = best else { continue };
            if n.norm() > 0.0 && n.normalize().dot(&d).abs() < cos_limit {
                continue;
            }
            let sigma = sensor.noise_at_1m_m * t * t;
            let depth = t + sigma * rng.normal();
            let p = local * depth;
            out.push([p.x as f32, p.y as f32, p.z as f32]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tube seen by a noiseless sensor: every point lies on its surface (at its radius from
    /// the axis, or on an end disc), and the front half of the tube is seen.
    #[test]
    fn a_rendered_tube_lies_on_its_capsule() {
        let c = Capsule {
            a: Point3::new(-0.3, 0.0, 0.5),
            b: Point3::new(0.3, 0.1, 0.7),
            radius_m: 0.05,
        };
        let (v, t) = tube_mesh(&c, 32);
        let mesh = trimesh(&v, &t).unwrap();
        let mut s = DepthSensor::look_at(
            "s",
            Point3::new(0.0, -1.0, 1.0),
            Point3::new(0.0, 0.05, 0.6),
            160,
            120,
        );
        s.noise_at_1m_m = 0.0;
        s.dropout = 0.0;
        let pts = render(&s, &[&mesh], &mut Rng::new(1));
        assert!(pts.len() > 200, "{} points", pts.len());
        for p in &pts {
            let q = s
                .pose
                .transform_point(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let d = c.axis_distance_m(&q);
            let along = (q - c.a).dot(&(c.b - c.a).normalize());
            // f32 points 1 m away: 0.1 mm. On the side, the facets of a 32-gon lie between
            // r·cos(π/32) and r from the axis; an end disc anywhere within r.
            let on_side = d >= c.radius_m * (std::f64::consts::PI / 32.0).cos() - 1e-4;
            let on_end = along.abs() < 1e-4 || (along - (c.b - c.a).norm()).abs() < 1e-4;
            assert!(d <= c.radius_m + 1e-4, "{d} m from the axis");
            assert!(on_side || on_end, "{d} m from the axis, {along} m along it");
        }
    }
}

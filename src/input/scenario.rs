//! The `layup simulate` scenario (SPEC §8): a flat ply, a material, rigid clamps and gravity.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::error::{InputError, from_value_nested, parse_json};
use crate::geometry::{MeshOptions, PlyMesh, Point2, Polygon, mesh_ply};
use crate::shell::{BendingModel, FixedSet, Material, Membrane, NewtonParams};

/// The JSON document as written by users.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioDoc {
    pub ply: PlyDoc,
    pub material: MaterialDoc,
    #[serde(default)]
    pub clamps: Vec<ClampDoc>,
    /// m/s², default (0, 0, −9.81).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    #[serde(default)]
    pub solver: SolverDoc,
}

fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlyDoc {
    /// Outline polygon in (u, v), m.
    pub outline: Vec<[f64; 2]>,
    /// Target mesh edge length, m.
    pub edge_length: f64,
    /// Smallest triangle angle the mesher aims for, degrees (default 25).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_angle_deg: Option<f64>,
}

impl PlyDoc {
    /// The validated outline and mesh options (edge length, smallest angle).
    pub fn checked(&self) -> Result<(Polygon, MeshOptions), InputError> {
        let outline = polygon("ply.outline", &self.outline)?;
        let h = self.edge_length;
        if !(h.is_finite() && h > 0.0) {
            return Err(InputError::new(
                "ply.edge_length",
                format!("must be a positive length in metres, got {h}"),
            ));
        }
        let min_angle = self.min_angle_deg.unwrap_or(25.0);
        if !(min_angle.is_finite() && (0.0..=33.0).contains(&min_angle)) {
            return Err(InputError::new(
                "ply.min_angle_deg",
                format!("must be in [0, 33] degrees, got {min_angle}"),
            ));
        }
        Ok((
            outline,
            MeshOptions {
                edge_length_m: h,
                min_angle_deg: min_angle,
                ..MeshOptions::default()
            },
        ))
    }
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialDoc {
    /// kg/m²; alternatively `density` (kg/m³) × `thickness`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub areal_density: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f64>,
    /// m.
    pub thickness: f64,
    pub membrane: MembraneDoc,
    /// Bending rigidity per unit width B, N·m.
    pub bending_rigidity: f64,
}

impl MaterialDoc {
    /// Validates into a [`Material`]; errors name fields under `prefix` (e.g. `material`).
    pub fn to_material(&self, prefix: &str) -> Result<Material, InputError> {
        let m = self;
        let thickness = m.thickness;
        let areal = match (m.areal_density, m.density) {
            (Some(a), None) => a,
            (None, Some(rho)) => {
                finite(&format!("{prefix}.density"), rho)?;
                rho * thickness
            }
            (Some(_), Some(_)) => {
                return Err(InputError::new(
                    format!("{prefix}.areal_density"),
                    "give areal_density or density, not both",
                ));
            }
            (None, None) => {
                return Err(InputError::new(
                    format!("{prefix}.areal_density"),
                    "missing (kg/m²; or give density in kg/m³)",
                ));
            }
        };
        let membrane = match m.membrane {
            MembraneDoc::Isotropic { young, poisson } => Membrane::Isotropic {
                young_pa: young,
                poisson,
            },
            MembraneDoc::Orthotropic {
                e1,
                e2,
                nu12,
                g12,
                angle,
            } => Membrane::Orthotropic {
                e1_pa: e1,
                e2_pa: e2,
                nu12,
                g12_pa: g12,
                angle_rad: angle,
            },
        };
        let material = Material::new(areal, thickness, membrane, m.bending_rigidity)
            .map_err(|e| InputError::new(format!("{prefix}.{}", e.field), e.reason))?;
        self.plausible(prefix, areal)?;
        Ok(material)
    }

    /// Values no sheet has — a unit error rather than a material — refused naming the field
    /// (after [`Material::new`]'s own checks of sign and finiteness).
    fn plausible(&self, prefix: &str, areal_kg_m2: f64) -> Result<(), InputError> {
        let above = |field: &str, v: f64, max: f64, unit: &str, what: &str| {
            if v > max {
                Err(InputError::new(
                    format!("{prefix}.{field}"),
                    format!(
                        "{v:.3e} {unit} is more than any sheet's ({what}: at most {max:.0e} {unit}; SI units)"
                    ),
                ))
            } else {
                Ok(())
            }
        };
        let field = if self.areal_density.is_some() {
            "areal_density"
        } else {
            "density"
        };
        above(
            field,
            areal_kg_m2,
            MAX_AREAL_DENSITY_KG_M2,
            "kg/m²",
            "areal density, a metre of steel is 7.8e3",
        )?;
        above(
            "thickness",
            self.thickness,
            MAX_THICKNESS_M,
            "m",
            "thickness",
        )?;
        if self.thickness < MIN_THICKNESS_M {
            return Err(InputError::new(
                format!("{prefix}.thickness"),
                format!(
                    "{:.3e} m is thinner than any sheet (at least {MIN_THICKNESS_M:.0e} m; thickness is in metres)",
                    self.thickness
                ),
            ));
        }
        above(
            "bending_rigidity",
            self.bending_rigidity,
            MAX_BENDING_RIGIDITY_NM,
            "N·m",
            "bending rigidity per unit width",
        )?;
        let moduli: &[(&str, f64)] = match self.membrane {
            MembraneDoc::Isotropic { young, .. } => &[("young", young)],
            MembraneDoc::Orthotropic { e1, e2, g12, .. } => &[("e1", e1), ("e2", e2), ("g12", g12)],
        };
        for &(name, v) in moduli {
            above(
                &format!("membrane.{name}"),
                v,
                MAX_MODULUS_PA,
                "Pa",
                "modulus, diamond's is 1.2e12",
            )?;
        }
        Ok(())
    }
}

/// Largest areal density a sheet may have, kg/m² (a 1.3 m steel plate; prepreg is ~0.3).
pub const MAX_AREAL_DENSITY_KG_M2: f64 = 1e4;
/// Thickness bounds, m (0.1 µm … 1 m; a prepreg ply is ~0.25 mm).
pub const MIN_THICKNESS_M: f64 = 1e-7;
pub const MAX_THICKNESS_M: f64 = 1.0;
/// Largest membrane modulus, Pa (ten times diamond's).
pub const MAX_MODULUS_PA: f64 = 1e13;
/// Largest bending rigidity per unit width, N·m (an 18 cm steel plate's; prepreg's is ~1e-3).
pub const MAX_BENDING_RIGIDITY_NM: f64 = 1e8;

/// Told apart by its keys: `young` / `poisson`, or `e1`, `e2`, `nu12`, `g12` (and `angle`).
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum MembraneDoc {
    Isotropic {
        young: f64,
        poisson: f64,
    },
    /// Fibre `angle` in radians from the u axis.
    Orthotropic {
        e1: f64,
        e2: f64,
        nu12: f64,
        g12: f64,
        #[serde(default)]
        angle: f64,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IsotropicDoc {
    young: f64,
    poisson: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OrthotropicDoc {
    e1: f64,
    e2: f64,
    nu12: f64,
    g12: f64,
    #[serde(default)]
    angle: f64,
}

impl<'de> Deserialize<'de> for MembraneDoc {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        const EXPECTED: &str = "give {\"young\", \"poisson\"} (isotropic) or {\"e1\", \"e2\", \
                                \"nu12\", \"g12\", \"angle\"} (orthotropic)";
        let v = serde_json::Value::deserialize(d)?;
        let Some(o) = v.as_object() else {
            return Err(D::Error::custom(format!("expected an object: {EXPECTED}")));
        };
        let isotropic = o.contains_key("young") || o.contains_key("poisson");
        let orthotropic = ["e1", "e2", "nu12", "g12", "angle"]
            .iter()
            .any(|k| o.contains_key(*k));
        if isotropic && orthotropic {
            Err(D::Error::custom(format!(
                "isotropic and orthotropic keys at once: {EXPECTED}, not both"
            )))
        } else if isotropic {
            from_value_nested::<IsotropicDoc, _>(v).map(|m| MembraneDoc::Isotropic {
                young: m.young,
                poisson: m.poisson,
            })
        } else if orthotropic {
            from_value_nested::<OrthotropicDoc, _>(v).map(|m| MembraneDoc::Orthotropic {
                e1: m.e1,
                e2: m.e2,
                nu12: m.nu12,
                g12: m.g12,
                angle: m.angle,
            })
        } else {
            Err(D::Error::custom(EXPECTED))
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClampDoc {
    /// Polygon in (u, v), m; every vertex inside or on it is held.
    pub region: Vec<[f64; 2]>,
    /// m.
    #[serde(default)]
    pub translation: [f64; 3],
    /// Rotation vector (axis × angle), rad.
    #[serde(default)]
    pub rotation: [f64; 3],
}

/// A scenario's Newton budget when `solver.max_iterations` is not given. `simulate` answers
/// one question and may take its time; a planner's states have their own budget
/// (`search.max_newton_iterations`). A 1 m × 1 m sheet hanging from a 2 cm clamp at one corner
/// (E·h = 1.5e5 N/m, B = 1e-3 N·m) needs 426 / 431 / 481 iterations at 0.05 / 0.03 / 0.02 m
/// edges (`BENCHMARKS.md`, session 30).
pub const SIMULATE_MAX_ITERATIONS: usize = 2000;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverDoc {
    /// Newton budget (any number without a fraction: `400` or `400.0`; default
    /// [`SIMULATE_MAX_ITERATIONS`]).
    pub max_iterations: Option<super::integral::Integral<usize>>,
    pub tolerance_rel: Option<f64>,
    /// The bending discretisation: `hhj` (default) or `edge`.
    pub bending: Option<String>,
    /// Follow gravity from 0 on a cold solve from a stress-free start (default true; see
    /// `NewtonParams::gravity_path`).
    pub gravity_path: Option<bool>,
}

/// A validated scenario: meshed ply, material, clamps as fixed sets.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub mesh: PlyMesh,
    pub material: Material,
    pub clamps: Vec<FixedSet>,
    /// m/s².
    pub gravity: Vector3<f64>,
    pub solver: NewtonParams,
    /// The bending discretisation (`solver.bending`).
    pub bending: BendingModel,
}

/// The largest translation component of a pose (m; clamps, robot bases and tools): beyond it
/// the forces' round-off exceeds any sheet's weight, and it is a unit error rather than a pose.
pub const MAX_TRANSLATION_M: f64 = 1e4;
/// The largest rotation-vector component (rad): an angle this large has lost its digits mod 2π.
pub const MAX_ROTATION_RAD: f64 = 1e6;

/// A translation (m): each component finite and within [`MAX_TRANSLATION_M`], else an error
/// naming `field[k]`.
pub(crate) fn translation(field: &str, t: &[f64; 3]) -> Result<Vector3<f64>, InputError> {
    bounded_components(field, t, MAX_TRANSLATION_M, |v| {
        format!(
            "{v:.3e} m is not a position in a robot cell (at most {MAX_TRANSLATION_M:.0e} m; positions are in metres)"
        )
    })
}

/// A rotation vector (axis × angle, rad): each component finite and within
/// [`MAX_ROTATION_RAD`], else an error naming `field[k]`.
pub(crate) fn rotation(field: &str, r: &[f64; 3]) -> Result<Vector3<f64>, InputError> {
    bounded_components(field, r, MAX_ROTATION_RAD, |v| {
        format!(
            "{v:.3e} rad is not a rotation (axis × angle, at most {MAX_ROTATION_RAD:.0e} rad a component)"
        )
    })
}

/// A 3-vector whose components are finite and at most `max` in magnitude; the error names
/// `field[k]` with the reason `why(value)`.
fn bounded_components(
    field: &str,
    c: &[f64; 3],
    max: f64,
    why: impl Fn(f64) -> String,
) -> Result<Vector3<f64>, InputError> {
    for (k, v) in c.iter().enumerate() {
        let f = format!("{field}[{k}]");
        if finite(&f, *v)?.abs() > max {
            return Err(InputError::new(f, why(*v)));
        }
    }
    Ok(Vector3::from(*c))
}

/// The largest ply-frame coordinate of an outline or region point (m).
const MAX_PLY_COORDINATE_M: f64 = 1e3;
/// The largest gravity (m/s²): a hundred times the Earth's.
const MAX_GRAVITY_M_S2: f64 = 1e3;

/// The `gravity` field (m/s²): finite, at most [`MAX_GRAVITY_M_S2`] in magnitude.
pub(crate) fn gravity_vector(g: &[f64; 3]) -> Result<Vector3<f64>, InputError> {
    for (k, v) in g.iter().enumerate() {
        finite(&format!("gravity[{k}]"), *v)?;
    }
    let g = Vector3::from(*g);
    // (The largest component where the norm itself overflows.)
    let size = if g.norm().is_finite() {
        g.norm()
    } else {
        g.amax()
    };
    if size > MAX_GRAVITY_M_S2 {
        return Err(InputError::new(
            "gravity",
            format!(
                "{size:.3e} m/s² is beyond any cell (at most {MAX_GRAVITY_M_S2:.0e} m/s²; the Earth's is 9.81)"
            ),
        ));
    }
    Ok(g)
}

pub(crate) fn finite(field: &str, v: f64) -> Result<f64, InputError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(InputError::new(field, format!("must be finite, got {v}")))
    }
}

pub(crate) fn polygon(field: &str, pts: &[[f64; 2]]) -> Result<Polygon, InputError> {
    if pts.is_empty() {
        return Err(InputError::new(
            field,
            "is empty; a polygon needs at least 3 points",
        ));
    }
    if let Some(k) = pts
        .iter()
        .position(|p| p.iter().any(|c| c.abs() > MAX_PLY_COORDINATE_M))
    {
        return Err(InputError::new(
            field,
            format!(
                "point {k} ({:.3e}, {:.3e}) is beyond {MAX_PLY_COORDINATE_M:.0e} m of the ply frame's origin (coordinates are in metres)",
                pts[k][0], pts[k][1]
            ),
        ));
    }
    Polygon::new(pts.iter().map(|p| Point2::new(p[0], p[1])).collect())
        .map_err(|e| InputError::new(field, e.to_string()))
}

impl Scenario {
    /// Parses and validates scenario JSON.
    pub fn from_json(text: &str) -> Result<Self, InputError> {
        let doc: ScenarioDoc = parse_json(text)?;
        Self::from_doc(&doc)
    }

    pub fn from_doc(doc: &ScenarioDoc) -> Result<Self, InputError> {
        let (outline, ply_options) = doc.ply.checked()?;
        let mut regions = Vec::new();
        for (i, c) in doc.clamps.iter().enumerate() {
            regions.push(polygon(&format!("clamps[{i}].region"), &c.region)?);
            translation(&format!("clamps[{i}].translation"), &c.translation)?;
            rotation(&format!("clamps[{i}].rotation"), &c.rotation)?;
        }
        let options = ply_options;
        let mesh = mesh_ply(&outline, &regions, &options).map_err(|e| {
            let field = match e {
                crate::geometry::MeshError::RegionOutside(i) => format!("clamps[{i}].region"),
                _ => "ply.edge_length".to_string(),
            };
            InputError::new(field, e.to_string())
        })?;

        let material = doc.material.to_material("material")?;

        let tol = 1e-9 * outline.size();
        let mut clamps = Vec::new();
        let mut owner: Vec<Option<usize>> = vec![None; mesh.vertex_count()];
        for (i, (c, region)) in doc.clamps.iter().zip(&regions).enumerate() {
            let vertices = mesh.vertices_in(region, tol);
            if vertices.is_empty() {
                return Err(InputError::new(
                    format!("clamps[{i}].region"),
                    "contains no vertex of the ply mesh",
                ));
            }
            for &v in &vertices {
                if let Some(j) = owner[v] {
                    return Err(InputError::new(
                        format!("clamps[{i}].region"),
                        format!(
                            "overlaps clamps[{j}].region (shared vertex at u = {:.4}, v = {:.4})",
                            mesh.rest[v].x, mesh.rest[v].y
                        ),
                    ));
                }
                owner[v] = Some(i);
            }
            let r = Rotation3::from_scaled_axis(Vector3::from(c.rotation));
            clamps.push(FixedSet::rigid(
                &mesh,
                vertices,
                &r,
                &Vector3::from(c.translation),
            ));
        }
        gravity_vector(&doc.gravity)?;
        if clamps.is_empty() && doc.gravity.iter().any(|&g| g != 0.0) {
            return Err(InputError::new(
                "clamps",
                "is empty: a sheet held by nothing has no static equilibrium under gravity",
            ));
        }
        let mut solver = NewtonParams {
            max_iterations: SIMULATE_MAX_ITERATIONS,
            ..NewtonParams::default()
        };
        if let Some(super::integral::Integral(n)) = doc.solver.max_iterations {
            if n == 0 || n > 100_000 {
                return Err(InputError::new(
                    "solver.max_iterations",
                    format!("must be in 1..=100000, got {n}"),
                ));
            }
            solver.max_iterations = n;
            solver.direct_iterations = solver.direct_iterations.min(n);
        }
        if let Some(t) = doc.solver.tolerance_rel {
            if !(t.is_finite() && t > 0.0 && t < 1.0) {
                return Err(InputError::new(
                    "solver.tolerance_rel",
                    format!("must be in (0, 1), got {t}"),
                ));
            }
            solver.tolerance_rel = t;
        }
        if let Some(on) = doc.solver.gravity_path {
            solver.gravity_path = on;
        }
        let bending = BendingModel::parse(doc.solver.bending.as_deref())
            .map_err(|e| InputError::new("solver.bending", e))?;
        Ok(Self {
            mesh,
            material,
            clamps,
            gravity: Vector3::from(doc.gravity),
            solver,
            bending,
        })
    }
}

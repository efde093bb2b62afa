//! The JOB document (`layup plan JOB.json`, `POST /v1/jobs`): mold, ply, material, draping, zones,
//! robots, limits and search settings. Parsed here, validated into a [`Job`] once the mold bytes
//! are at hand (the caller resolves `mold.file` or an uploaded mold id); errors name the field.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::error::{InputError, from_value_nested, parse_json};
pub use super::scenario::PlyDoc;
use super::scenario::{MaterialDoc, finite, gravity_vector, polygon, rotation, translation};
use crate::constraints::Limits;
use crate::geometry::{
    DrapeError, DrapingSource, FishnetParams, LengthUnit, MeshError, MeshFormat, Mold, MoldLimits,
    Point2, Point3, Zone, ZoneError, read_mold,
};
use crate::monitor::MonitorParams;
use crate::part::{Part, PartError, PartOptions};
use crate::planner::SearchParams;
use crate::robot::{ArmBody, ArmModel, Jaw, Pose, RobotSetup};
use crate::shell::{
    BendingModel, ROUND_OFF_LOAD_SHARE, round_off_from_bending, unresolvable_round_off,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct JobDoc {
    /// A name for people (part number, ply id). Optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub mold: MoldDoc,
    pub ply: PlyDoc,
    pub material: MaterialDoc,
    pub draping: DrapingDoc,
    pub zones: Vec<ZoneDoc>,
    pub robots: Vec<RobotDoc>,
    #[serde(default)]
    pub limits: Limits,
    #[serde(default)]
    pub search: SearchDoc,
    /// Execution-monitoring tolerances, halt limits and correction gains.
    #[serde(default, skip_serializing_if = "is_default_monitor")]
    pub monitor: MonitorParams,
    /// m/s², default (0, 0, −9.81).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
}

fn is_default_monitor(m: &MonitorParams) -> bool {
    *m == MonitorParams::default()
}

fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

/// Where the mold comes from (told apart by its keys: `id`, `file`, or `vertices` + `triangles`).
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum MoldDoc {
    /// A mesh file (STL, OBJ, PLY), path relative to the job file. `format` defaults from the
    /// extension, `unit` to metres.
    File {
        file: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        format: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        unit: Option<String>,
    },
    /// An uploaded mold (service: `POST /v1/molds`).
    Id { id: String },
    /// Inline vertices (in `unit`, default m) and triangles (vertex indices).
    Inline {
        vertices: Vec<[f64; 3]>,
        #[serde(deserialize_with = "super::integral::integral_triples")]
        triangles: Vec<[usize; 3]>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        unit: Option<String>,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MoldFileDoc {
    file: String,
    #[serde(default)]
    format: Option<String>,
    #[serde(default)]
    unit: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MoldIdDoc {
    id: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MoldInlineDoc {
    vertices: Vec<[f64; 3]>,
    #[serde(deserialize_with = "super::integral::integral_triples")]
    triangles: Vec<[usize; 3]>,
    #[serde(default)]
    unit: Option<String>,
}

impl<'de> Deserialize<'de> for MoldDoc {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        const EXPECTED: &str = "give {\"id\": …} (an uploaded mold), {\"file\": …} or inline \
                                {\"vertices\": …, \"triangles\": …}";
        let v = serde_json::Value::deserialize(d)?;
        let Some(o) = v.as_object() else {
            return Err(D::Error::custom(format!("expected an object: {EXPECTED}")));
        };
        if o.contains_key("id") {
            from_value_nested::<MoldIdDoc, _>(v).map(|m| MoldDoc::Id { id: m.id })
        } else if o.contains_key("file") {
            from_value_nested::<MoldFileDoc, _>(v).map(|m| MoldDoc::File {
                file: m.file,
                format: m.format,
                unit: m.unit,
            })
        } else if o.contains_key("vertices") || o.contains_key("triangles") {
            from_value_nested::<MoldInlineDoc, _>(v).map(|m| MoldDoc::Inline {
                vertices: m.vertices,
                triangles: m.triangles,
                unit: m.unit,
            })
        } else {
            Err(D::Error::custom(EXPECTED))
        }
    }
}

/// The draping map: fishnet from a seed, or supplied samples (told apart by the key `samples`).
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum DrapingDoc {
    Fishnet {
        /// Ply point (u, v), m, that lands on the seed.
        seed_ply: [f64; 2],
        /// Point on (or just above) the mold, m.
        seed_mold: [f64; 3],
        /// Warp direction at the seed, cell frame.
        warp_direction: [f64; 3],
        /// Warp angle in the ply from the u axis, rad (default 0).
        #[serde(default)]
        warp_angle: f64,
        /// Net spacing, m (default: the ply edge length).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        cell: Option<f64>,
        /// Locking shear angle, degrees (default 50).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        locking_angle_deg: Option<f64>,
    },
    Samples {
        samples: SamplesDoc,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FishnetDoc {
    seed_ply: [f64; 2],
    seed_mold: [f64; 3],
    warp_direction: [f64; 3],
    #[serde(default)]
    warp_angle: f64,
    #[serde(default)]
    cell: Option<f64>,
    #[serde(default)]
    locking_angle_deg: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SamplesWrapDoc {
    samples: SamplesDoc,
}

impl<'de> Deserialize<'de> for DrapingDoc {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = serde_json::Value::deserialize(d)?;
        let Some(o) = v.as_object() else {
            return Err(D::Error::custom(
                "expected an object: a fishnet {\"seed_ply\", \"seed_mold\", \"warp_direction\", …} \
                 or {\"samples\": {\"uv\": …, \"xyz\": …}}",
            ));
        };
        if o.contains_key("samples") {
            from_value_nested::<SamplesWrapDoc, _>(v)
                .map(|s| DrapingDoc::Samples { samples: s.samples })
        } else {
            from_value_nested::<FishnetDoc, _>(v).map(|f| DrapingDoc::Fishnet {
                seed_ply: f.seed_ply,
                seed_mold: f.seed_mold,
                warp_direction: f.warp_direction,
                warp_angle: f.warp_angle,
                cell: f.cell,
                locking_angle_deg: f.locking_angle_deg,
            })
        }
    }
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SamplesDoc {
    /// Ply points (u, v), m.
    pub uv: Vec<[f64; 2]>,
    /// Where each lands on the mold (x, y, z), m.
    pub xyz: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ZoneDoc {
    /// Polygon in (u, v), m.
    pub region: Vec<[f64; 2]>,
    /// Draping direction (u, v); default: towards the next zone's centroid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PoseDoc {
    /// m.
    #[serde(default)]
    pub position: [f64; 3],
    /// Rotation vector (axis × angle), rad.
    #[serde(default)]
    pub rotation: [f64; 3],
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct JawDoc {
    /// Along the grasped edge, m.
    pub width: f64,
    /// Into the sheet, m.
    pub depth: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDoc {
    /// `kuka-iiwa7` or `ur10`.
    pub model: String,
    /// Base frame in the cell frame.
    pub base: PoseDoc,
    /// TCP frame in the flange frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tcp: Option<PoseDoc>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jaw: Option<JawDoc>,
    /// Radius of the arm's links for the collision check of constraint 8, m in [0, 0.5]
    /// (default 0.06; 0 leaves the links out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_radius: Option<f64>,
    /// Radius of the tool (flange to TCP) for the same check, m in [0, 0.5] (default 0.04;
    /// 0 leaves it out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool_radius: Option<f64>,
    /// Joint angles (rad, one per joint, within the joint limits) where the robot stands before
    /// stage 0 and goes back to after the last stage. Given for every robot or for none: the
    /// planner then checks the joint-by-joint moves from there to the first stage's grasps and
    /// from the last stage's back (`approach`, `retreat` of the plan).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub home_joints: Option<Vec<f64>>,
}

/// Planner settings (SPEC §5). Every field optional.
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SearchDoc {
    /// Discretisation as a fraction of the ply size (default 0.04).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction: Option<f64>,
    /// TCP speed during transitions, m/s (default 0.25).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tcp_speed: Option<f64>,
    /// Time to release and re-grasp when the grasp point changes, s (default 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regrasp_time: Option<f64>,
    /// Fraction of the joints' published largest speeds for the moves from and to home, in
    /// [0.001, 1] (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_speed_fraction: Option<f64>,
    /// Draping force, N (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drape_force: Option<f64>,
    /// Impedance stiffness of the arms, N/m (default 1000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impedance: Option<f64>,
    /// Grasp heights above the drape line tried, as fractions of the free sheet length in (0, 1)
    /// (default: 0.2 to 0.6 at the discretisation step, at most 5 values).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_fractions: Option<Vec<f64>>,
    /// Straight-line distance from the drape line to each grasp as a fraction of the free sheet
    /// length between them, in [0.5, 1]: shorthand for `chord_ratios: [chord_ratio]` (one
    /// ratio, no widening).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chord_ratio: Option<f64>,
    /// Chord ratios tried in order, each in [0.5, 1] (default 0.995, 0.98, 0.95): a stage gets
    /// candidates at the next ratio only when every state at the ratios before is infeasible.
    /// Lower ratios matter on molds curved across the draping direction (hat stringers, domes):
    /// the sheet between the grippers keeps the drape line's curved section, and a near-taut
    /// grasp stretches it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chord_ratios: Option<Vec<f64>>,
    /// Warm-start a state from the nearest solved state of its stage only when every robot's TCP
    /// is within this distance of its position there, m (default 0.02; 0: always cold).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_start_within: Option<f64>,
    /// Planning time budget, s, in [1, 1e6] (default none): when it runs out the job ends with the
    /// cheapest plan through the states shown feasible so far (`optimal: false`), or, when some
    /// stage has none yet, fails with `time_limit` and what the search learned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit: Option<f64>,
    /// The material-branch check: every state of the plan must keep its equilibrium with the
    /// bending rigidity and areal density off by this relative error both ways, in [0, 0.5]
    /// (default: `monitor.material_halt_rel`, 0.15; 0: no check).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material_branch: Option<f64>,
    /// Drop the bounding heuristic (all boundary edges, no symmetry).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exhaustive: Option<bool>,
    /// The FEM's bending discretisation: `hhj` (default: the Hellan–Herrmann–Johnson element,
    /// which converges on any mesh) or `edge` (the edge energy: planning ~1.5–3× faster, but a
    /// few per cent off — up to ~12 % on narrow strips — depending on the mesh).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending: Option<String>,
}

/// A validated job: the prepared part, the robots and the limits.
#[derive(Clone)]
pub struct Job {
    pub name: String,
    pub part: Part,
    pub robots: Vec<RobotSetup>,
    pub limits: Limits,
    pub search: SearchParams,
    /// How the intervention controller judges this job's execution.
    pub monitor: MonitorParams,
    /// m/s².
    pub gravity: Vector3<f64>,
    /// Per robot, the joint angles (rad) it starts from and returns to (`robots[k].home_joints`);
    /// `None`: the job gives none, and the moves to and from the plan are not checked.
    pub homes: Option<Vec<Vec<f64>>>,
}

/// The mold mesh read from bytes the caller fetched, with its format and unit from the document.
pub fn mold_from_bytes(
    bytes: &[u8],
    path: &str,
    format: Option<&str>,
    unit: Option<&str>,
    limits: &MoldLimits,
) -> Result<Mold, InputError> {
    let fmt = match format {
        Some(f) => MeshFormat::parse(f).ok_or_else(|| {
            InputError::new(
                "mold.format",
                format!("unknown format `{f}` (stl, obj, ply)"),
            )
        })?,
        None => {
            let ext = std::path::Path::new(path)
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("");
            MeshFormat::from_extension(ext).ok_or_else(|| {
                InputError::new(
                    "mold.file",
                    format!("cannot tell the format of `{path}`; give mold.format (stl, obj, ply)"),
                )
            })?
        }
    };
    let unit = parse_unit(unit)?;
    read_mold(bytes, fmt, unit, limits)
        .map_err(|e| InputError::new("mold.file", format!("{path}: {e}")))
}

fn parse_unit(unit: Option<&str>) -> Result<LengthUnit, InputError> {
    match unit {
        None => Ok(LengthUnit::Metre),
        Some(u) => LengthUnit::parse(u).ok_or_else(|| {
            InputError::new("mold.unit", format!("unknown unit `{u}` (m, cm, mm, in)"))
        }),
    }
}

/// An inline mold.
pub fn mold_inline(doc: &MoldDoc, limits: &MoldLimits) -> Result<Option<Mold>, InputError> {
    let MoldDoc::Inline {
        vertices,
        triangles,
        unit,
    } = doc
    else {
        return Ok(None);
    };
    let s = parse_unit(unit.as_deref())?.metres();
    let v = vertices
        .iter()
        .map(|p| Point3::new(p[0], p[1], p[2]) * s)
        .collect();
    Mold::new(v, triangles.clone(), limits)
        .map(Some)
        .map_err(|e| InputError::new("mold", e.to_string()))
}

fn v3(field: &str, p: &[f64; 3]) -> Result<Vector3<f64>, InputError> {
    for (k, v) in p.iter().enumerate() {
        finite(&format!("{field}[{k}]"), *v)?;
    }
    Ok(Vector3::new(p[0], p[1], p[2]))
}

fn pose(field: &str, p: &PoseDoc) -> Result<Pose, InputError> {
    Ok(Pose::from_vectors(
        translation(&format!("{field}.position"), &p.position)?,
        rotation(&format!("{field}.rotation"), &p.rotation)?,
    ))
}

impl JobDoc {
    pub fn from_json(text: &str) -> Result<Self, InputError> {
        parse_json(text)
    }

    /// Validates the document into a job on the resolved mold.
    pub fn build(&self, mold: Mold) -> Result<Job, InputError> {
        let (outline, mesh_options) = self.ply.checked()?;
        let h = mesh_options.edge_length_m;
        let material = self.material.to_material("material")?;
        if self.zones.is_empty() {
            return Err(InputError::new(
                "zones",
                "is empty: at least one draping zone is needed",
            ));
        }
        let mut regions = Vec::with_capacity(self.zones.len());
        for (i, z) in self.zones.iter().enumerate() {
            regions.push(polygon(&format!("zones[{i}].region"), &z.region)?);
        }
        let centroid =
            |p: &crate::geometry::Polygon| p.points().iter().sum::<Point2>() / p.len() as f64;
        let mut zones = Vec::with_capacity(regions.len());
        for (i, (z, region)) in self.zones.iter().zip(&regions).enumerate() {
            let direction = match z.direction {
                Some(d) => {
                    let d = Point2::new(d[0], d[1]);
                    if !(d.x.is_finite() && d.y.is_finite() && d.norm() > 0.0) {
                        return Err(InputError::new(
                            format!("zones[{i}].direction"),
                            "must be a non-zero finite (u, v) vector",
                        ));
                    }
                    d.normalize()
                }
                None => {
                    let d = if i + 1 < regions.len() {
                        centroid(&regions[i + 1]) - centroid(region)
                    } else if i > 0 {
                        centroid(region) - centroid(&regions[i - 1])
                    } else {
                        Point2::new(1.0, 0.0)
                    };
                    if d.norm() > 0.0 {
                        d.normalize()
                    } else {
                        Point2::new(1.0, 0.0)
                    }
                }
            };
            zones.push(Zone {
                region: region.clone(),
                direction,
            });
        }
        let draping = match &self.draping {
            DrapingDoc::Fishnet {
                seed_ply,
                seed_mold,
                warp_direction,
                warp_angle,
                cell,
                locking_angle_deg,
            } => {
                let cell = cell.unwrap_or(h);
                if !(cell.is_finite() && cell > 0.0) {
                    return Err(InputError::new(
                        "draping.cell",
                        format!("must be a positive length in metres, got {cell}"),
                    ));
                }
                let lock = locking_angle_deg.unwrap_or(50.0);
                if !(lock.is_finite() && lock > 0.0 && lock < 90.0) {
                    return Err(InputError::new(
                        "draping.locking_angle_deg",
                        format!("must be in (0, 90) degrees, got {lock}"),
                    ));
                }
                finite("draping.warp_angle", *warp_angle)?;
                for (k, v) in seed_ply.iter().enumerate() {
                    finite(&format!("draping.seed_ply[{k}]"), *v)?;
                }
                let seed = Point2::new(seed_ply[0], seed_ply[1]);
                if !outline.contains(seed, 1e-6) {
                    return Err(InputError::new(
                        "draping.seed_ply",
                        "lies outside the ply outline",
                    ));
                }
                let w = v3("draping.warp_direction", warp_direction)?;
                if w.norm() == 0.0 {
                    return Err(InputError::new(
                        "draping.warp_direction",
                        "must be non-zero",
                    ));
                }
                DrapingSource::Fishnet(FishnetParams {
                    seed_ply: seed,
                    seed_mold: v3("draping.seed_mold", seed_mold)?,
                    warp_direction: w,
                    warp_angle_rad: *warp_angle,
                    cell_m: cell,
                    locking_angle_rad: lock.to_radians(),
                })
            }
            DrapingDoc::Samples { samples } => {
                if samples.uv.len() != samples.xyz.len() {
                    return Err(InputError::new(
                        "draping.samples",
                        format!(
                            "uv has {} points but xyz has {}",
                            samples.uv.len(),
                            samples.xyz.len()
                        ),
                    ));
                }
                if samples.uv.len() < 3 {
                    return Err(InputError::new(
                        "draping.samples",
                        "needs at least 3 samples",
                    ));
                }
                let mut uv = Vec::new();
                for (k, p) in samples.uv.iter().enumerate() {
                    finite(&format!("draping.samples.uv[{k}][0]"), p[0])?;
                    finite(&format!("draping.samples.uv[{k}][1]"), p[1])?;
                    uv.push(Point2::new(p[0], p[1]));
                }
                let mut xyz = Vec::new();
                for (k, p) in samples.xyz.iter().enumerate() {
                    xyz.push(v3(&format!("draping.samples.xyz[{k}]"), p)?);
                }
                DrapingSource::Samples { uv, xyz }
            }
        };
        let bending = BendingModel::parse(self.search.bending.as_deref())
            .map_err(|e| InputError::new("search.bending", e))?;
        let options = PartOptions {
            mesh: mesh_options,
            bending,
            ..PartOptions::default()
        };
        let part =
            Part::new(mold, outline, zones, material, &draping, &options).map_err(part_error)?;

        if self.robots.len() < 2 {
            return Err(InputError::new(
                "robots",
                format!("needs at least 2 robots, got {}", self.robots.len()),
            ));
        }
        let mut robots = Vec::with_capacity(self.robots.len());
        for (i, r) in self.robots.iter().enumerate() {
            let arm = ArmModel::by_name(&r.model)
                .map_err(|e| InputError::new(format!("robots[{i}].model"), e.to_string()))?;
            let base = pose(&format!("robots[{i}].base"), &r.base)?;
            let tcp = match &r.tcp {
                Some(t) => pose(&format!("robots[{i}].tcp"), t)?,
                None => Pose::identity(),
            };
            let jaw = match &r.jaw {
                Some(j) => {
                    for (name, v) in [("width", j.width), ("depth", j.depth)] {
                        if !(v.is_finite() && v > 0.0) {
                            return Err(InputError::new(
                                format!("robots[{i}].jaw.{name}"),
                                format!("must be a positive length in metres, got {v}"),
                            ));
                        }
                    }
                    Jaw {
                        width_m: j.width,
                        depth_m: j.depth,
                    }
                }
                None => Jaw::default(),
            };
            let mut body = ArmBody::for_arm(&arm);
            for (name, given, slot) in [
                ("link_radius", r.link_radius, &mut body.link_radius_m),
                ("tool_radius", r.tool_radius, &mut body.tool_radius_m),
            ] {
                if let Some(v) = given {
                    if !(v.is_finite() && (0.0..=0.5).contains(&v)) {
                        return Err(InputError::new(
                            format!("robots[{i}].{name}"),
                            format!("must be a length in metres in [0, 0.5], got {v}"),
                        ));
                    }
                    *slot = v;
                }
            }
            robots.push(RobotSetup {
                arm,
                base,
                tcp,
                jaw,
                body,
            });
        }
        let homes = home_joints(&self.robots, &robots)?;
        if let Some((field, v)) = self.limits.invalid() {
            return Err(InputError::new(
                format!("limits.{field}"),
                format!("must be a finite non-negative number, got {v}"),
            ));
        }
        if let Some(homes) = &homes {
            homes_clear(&robots, homes, &part, &self.limits)?;
        }
        if let Some((field, why)) = self.monitor.invalid() {
            return Err(InputError::new(format!("monitor.{field}"), why));
        }
        let gravity = gravity_vector(&self.gravity)?;
        stiffness_resolvable(&part, &gravity)?;
        Ok(Job {
            name: self.name.clone().unwrap_or_else(|| "job".into()),
            part,
            robots,
            limits: self.limits.clone(),
            search: search_params(&self.search)?,
            monitor: self.monitor.clone(),
            gravity,
            homes,
        })
    }
}

/// The robots standing at their home angles `homes` (rad) keep their links
/// `limits.min_arm_clearance_m` from the mold and each other, their wrists touching nothing (as
/// everywhere along the plan's moves): else the field of the first that does not.
fn homes_clear(
    robots: &[RobotSetup],
    homes: &[Vec<f64>],
    part: &Part,
    limits: &Limits,
) -> Result<(), InputError> {
    use crate::constraints::{ARM_HORIZON_M, Surroundings, arm_capsules, arm_clearance};
    let bodies: Vec<_> = robots
        .iter()
        .zip(homes)
        .map(|(r, q)| arm_capsules(r, q))
        .collect();
    let around = Surroundings {
        mold: &part.mold_query,
        sheet: None,
        horizon_m: ARM_HORIZON_M,
    };
    let limit = limits.min_arm_clearance_m;
    for (i, (robot, q)) in robots.iter().zip(homes).enumerate() {
        let others: Vec<_> = bodies
            .iter()
            .enumerate()
            .filter(|&(k, b)| k != i && !b.is_empty())
            .collect();
        let tcp = robot.tcp_pose(q).translation;
        let c = arm_clearance(robot, &bodies[i], &tcp, &around, &others);
        let (part, gap, need) = if c.links.gap_m < limit {
            (
                "links come",
                c.links,
                format!("at least {limit} m, limits.min_arm_clearance_m"),
            )
        } else if c.wrist.gap_m < 0.0 {
            ("wrist comes", c.wrist, "no contact".to_string())
        } else {
            continue;
        };
        return Err(InputError::new(
            format!("robots[{i}].home_joints"),
            format!(
                "at these angles the {}'s {part} {:.3} m from {} (needs {need}): a robot must stand clear at home",
                robot.arm.name,
                // Touching or through: 0 (not "-0.000").
                gap.gap_m.max(0.0),
                gap.against.describe()
            ),
        ));
    }
    Ok(())
}

/// The robots' home joint angles (rad), checked against their arms: for every robot or none,
/// one finite angle per joint within its limits.
fn home_joints(
    docs: &[RobotDoc],
    robots: &[RobotSetup],
) -> Result<Option<Vec<Vec<f64>>>, InputError> {
    let given: Vec<usize> = (0..docs.len())
        .filter(|&i| docs[i].home_joints.is_some())
        .collect();
    if given.is_empty() {
        return Ok(None);
    }
    if let Some(i) = (0..docs.len()).find(|i| !given.contains(i)) {
        return Err(InputError::new(
            format!("robots[{i}].home_joints"),
            format!(
                "missing: robots[{}] has home joints, so every robot needs them (the moves from and to home are checked for all robots together)",
                given[0]
            ),
        ));
    }
    let mut homes = Vec::with_capacity(docs.len());
    for (i, (doc, robot)) in docs.iter().zip(robots).enumerate() {
        let q = doc.home_joints.clone().unwrap_or_default();
        let field = format!("robots[{i}].home_joints");
        let joints = &robot.arm.joints;
        if q.len() != joints.len() {
            return Err(InputError::new(
                field,
                format!(
                    "needs {} joint angles (rad) for the {}, got {}",
                    joints.len(),
                    robot.arm.name,
                    q.len()
                ),
            ));
        }
        for (k, (v, j)) in q.iter().zip(joints).enumerate() {
            if !v.is_finite() {
                return Err(InputError::new(
                    format!("{field}[{k}]"),
                    format!("must be a finite angle in radians, got {v}"),
                ));
            }
            if *v < j.min_rad - 1e-9 || *v > j.max_rad + 1e-9 {
                return Err(InputError::new(
                    format!("{field}[{k}]"),
                    format!(
                        "{v} rad is outside joint {}'s limits [{:.4}, {:.4}] rad of the {}",
                        k + 1,
                        j.min_rad,
                        j.max_rad,
                        robot.arm.name
                    ),
                ));
            }
        }
        homes.push(q);
    }
    Ok(Some(homes))
}

/// Refuses a material whose membrane is far too stiff for the ply's weight to be balanced in
/// double precision: the round-off of its forces over the cell's coordinates (the ply's size or
/// the mold's farthest point from the origin, whichever is larger) above
/// [`ROUND_OFF_LOAD_SHARE`] of the weight ([`unresolvable_round_off`]), where every solve of the
/// plan would fail.
fn stiffness_resolvable(part: &Part, gravity: &Vector3<f64>) -> Result<(), InputError> {
    let model = &part.model;
    let (lo, hi) = part.mold.bounds();
    let reach_m = lo.amax().max(hi.amax()).max(model.extent_m());
    if let Some((floor_n, weight_n)) = unresolvable_round_off(model, reach_m, gravity) {
        if round_off_from_bending(model) {
            let b = model.material().bending_rigidity_nm();
            return Err(InputError::new(
                "material.bending_rigidity",
                format!(
                    "a bending rigidity of {b:.3e} N·m on this mesh over coordinates of up to {reach_m:.3e} m gives bending forces whose double-precision round-off (about {floor_n:.3e} N) is above {ROUND_OFF_LOAD_SHARE} of the ply's weight ({weight_n:.3e} N): no solve could balance them (check material.bending_rigidity, in N·m)"
                ),
            ));
        }
        let stiffness = model.material().membrane_scale_n_m();
        return Err(InputError::new(
            "material.membrane",
            format!(
                "an in-plane stiffness of {stiffness:.3e} N/m (the largest plane-stress modulus times the thickness) over coordinates of up to {reach_m:.3e} m gives forces whose double-precision round-off (about {floor_n:.3e} N) is above {ROUND_OFF_LOAD_SHARE} of the ply's weight ({weight_n:.3e} N): no solve could balance them (check material.membrane and material.thickness)"
            ),
        ));
    }
    Ok(())
}

/// Planner settings from the JOB's `search` section, naming a bad field.
pub fn search_params(doc: &SearchDoc) -> Result<SearchParams, InputError> {
    let mut p = SearchParams::default();
    let positive =
        |name: &str, v: Option<f64>, lo: f64, hi: f64| -> Result<Option<f64>, InputError> {
            match v {
                Some(x) if !(x.is_finite() && x >= lo && x <= hi) => Err(InputError::new(
                    format!("search.{name}"),
                    format!("must be in [{lo}, {hi}], got {x}"),
                )),
                other => Ok(other),
            }
        };
    if let Some(f) = positive("fraction", doc.fraction, 0.005, 0.25)? {
        p.fraction = f;
    }
    if let Some(v) = positive("tcp_speed", doc.tcp_speed, 1e-3, 10.0)? {
        p.tcp_speed_m_s = v;
    }
    if let Some(v) = positive("regrasp_time", doc.regrasp_time, 0.0, 3600.0)? {
        p.regrasp_time_s = v;
    }
    if let Some(v) = positive("joint_speed_fraction", doc.joint_speed_fraction, 1e-3, 1.0)? {
        p.joint_speed_fraction = v;
    }
    if let Some(v) = positive("drape_force", doc.drape_force, 0.0, 1e4)? {
        p.drape_force_n = v;
    }
    if let Some(v) = positive("impedance", doc.impedance, 1.0, 1e9)? {
        p.impedance_n_m = v;
    }
    if doc.chord_ratio.is_some() && doc.chord_ratios.is_some() {
        return Err(InputError::new(
            "search.chord_ratio",
            "give either chord_ratio or chord_ratios, not both",
        ));
    }
    if let Some(v) = positive("chord_ratio", doc.chord_ratio, 0.5, 1.0)? {
        p.chord_ratios = vec![v];
    }
    if let Some(l) = &doc.chord_ratios {
        if l.is_empty()
            || l.len() > 10
            || l.iter()
                .any(|x| !(x.is_finite() && (0.5..=1.0).contains(x)))
        {
            return Err(InputError::new(
                "search.chord_ratios",
                "must be 1 to 10 numbers in [0.5, 1]",
            ));
        }
        p.chord_ratios = l.clone();
    }
    if let Some(v) = positive("warm_start_within", doc.warm_start_within, 0.0, 10.0)? {
        p.warm_start_within_m = v;
    }
    if let Some(v) = positive("time_limit", doc.time_limit, 1.0, 1e6)? {
        p.time_limit_s = Some(v);
    }
    if let Some(l) = &doc.lift_fractions {
        if l.is_empty()
            || l.len() > 50
            || l.iter().any(|x| !(x.is_finite() && *x > 0.0 && *x < 1.0))
        {
            return Err(InputError::new(
                "search.lift_fractions",
                "must be 1 to 50 numbers in (0, 1)",
            ));
        }
        p.lift_fractions = Some(l.clone());
    }
    p.material_branch_rel = positive("material_branch", doc.material_branch, 0.0, 0.5)?;
    p.exhaustive = doc.exhaustive.unwrap_or(false);
    Ok(p)
}

/// Maps a part failure to the job field at fault.
fn part_error(e: PartError) -> InputError {
    match e {
        PartError::Zones(z) => {
            let field = match &z {
                ZoneError::None | ZoneError::Uncovered { .. } => "zones".to_string(),
                ZoneError::Outside { zone, .. } | ZoneError::Crosses { zone, .. } => {
                    format!("zones[{zone}].region")
                }
                ZoneError::BadDirection { zone } => format!("zones[{zone}].direction"),
                ZoneError::Overlap { b, .. } => format!("zones[{b}].region"),
            };
            {
                let msg = z.to_string();
                let reason = msg
                    .strip_prefix(&format!("{field}: "))
                    .unwrap_or(&msg)
                    .to_string();
                InputError::new(field, reason)
            }
        }
        PartError::Mesh(m) => {
            let field = match m {
                MeshError::RegionOutside(i) => format!("zones[{i}].region"),
                _ => "ply.edge_length".into(),
            };
            InputError::new(field, m.to_string())
        }
        PartError::Drape(d) => {
            let field = match d {
                DrapeError::SeedOffMold { .. } => "draping.seed_mold",
                DrapeError::WarpAlongNormal => "draping.warp_direction",
                DrapeError::BadCell | DrapeError::TooLarge { .. } => "draping.cell",
                _ => "draping",
            };
            InputError::new(field, d.to_string())
        }
        PartError::Model(m) => InputError::new("ply", m.to_string()),
    }
}

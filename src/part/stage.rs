//! The supports of a state S(α¹, α², i) (SPEC §2): zones before stage i pressed on their draped
//! targets, each gripper's jaw patch moved rigidly with its TCP pose; the rest hangs. At the first
//! stage nothing is draped yet: the ply's leading edge (the upstream boundary of zone 0 against
//! its draping direction) is laid on its target first, as a technician starts a layup.

use super::{Grasp, Part, jaw_vertices};
use crate::robot::Jaw;
use crate::shell::FixedSet;

/// The Dirichlet sets of a stage state and which vertices they hold.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSupports {
    /// The 0-based stage.
    pub stage: usize,
    /// The draped set first (if stage > 0), then one set per grasp in robot order.
    pub sets: Vec<FixedSet>,
    /// Index in `sets` of the first grasp set.
    pub first_grasp_set: usize,
    /// Whether each vertex is draped (on the mold).
    pub draped: Vec<bool>,
    /// Whether each vertex is in a jaw.
    pub held: Vec<bool>,
}

/// Why a stage state cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StageError {
    #[error("stage {stage} does not exist (the part has {zones} zones)")]
    NoSuchStage { stage: usize, zones: usize },
    #[error("grasp {grasp}: {got} grasps for {robots} jaws")]
    Count {
        grasp: usize,
        got: usize,
        robots: usize,
    },
    #[error("grasp {grasp}: the jaw at s = {s_m:.4} m holds no undraped vertex")]
    EmptyJaw { grasp: usize, s_m: f64 },
    #[error("grasps {a} and {b}: the jaws overlap")]
    OverlappingJaws { a: usize, b: usize },
}

/// Sets up stage `stage` (0-based) held by `grasps` with the matching `jaws`.
pub fn stage_supports(
    part: &Part,
    stage: usize,
    grasps: &[Grasp],
    jaws: &[Jaw],
) -> Result<StageSupports, StageError> {
    if stage >= part.zone_count() {
        return Err(StageError::NoSuchStage {
            stage,
            zones: part.zone_count(),
        });
    }
    if grasps.len() != jaws.len() {
        return Err(StageError::Count {
            grasp: 0,
            got: grasps.len(),
            robots: jaws.len(),
        });
    }
    let mesh = part.model.mesh();
    let n = mesh.rest.len();
    let mut draped = part.draped_mask(stage);
    if stage == 0 {
        for v in part.leading_edge(0) {
            draped[v] = true;
        }
    }
    let mut sets = Vec::new();
    let draped_vertices: Vec<usize> = (0..n).filter(|&v| draped[v]).collect();
    if !draped_vertices.is_empty() {
        let targets = draped_vertices
            .iter()
            .map(|&v| part.draping.targets[v])
            .collect();
        sets.push(FixedSet::at(draped_vertices, targets).laid_on_targets());
    }
    let first_grasp_set = sets.len();
    let mut held_by = vec![usize::MAX; n];
    let tol = 1e-6 * part.outline.size();
    for (k, (g, jaw)) in grasps.iter().zip(jaws).enumerate() {
        let vs: Vec<usize> = jaw_vertices(mesh, &g.at, jaw, tol)
            .into_iter()
            .filter(|&v| !draped[v])
            .collect();
        if vs.is_empty() {
            return Err(StageError::EmptyJaw {
                grasp: k,
                s_m: g.at.s_m,
            });
        }
        for &v in &vs {
            if held_by[v] != usize::MAX {
                return Err(StageError::OverlappingJaws {
                    a: held_by[v],
                    b: k,
                });
            }
            held_by[v] = k;
        }
        sets.push(g.fixed_set(mesh, vs));
    }
    let held = held_by.iter().map(|&h| h != usize::MAX).collect();
    Ok(StageSupports {
        stage,
        sets,
        first_grasp_set,
        draped,
        held,
    })
}

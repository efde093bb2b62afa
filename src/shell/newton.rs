//! Static equilibrium by Newton's method on the total potential (SPEC §3): PSD-projected membrane
//! Hessian, constant bending Hessian, a line search on the energy (backtracking, and extrapolating
//! where the energy falls faster than the model predicts), adaptive diagonal regularisation when
//! the factorisation fails, and gravity load stepping as the fallback.
//!
//! Fixed vertices stay in the assembled system as identity rows (one pattern per mesh); the
//! factorisation is of the free–free block only ([`FreeSystem`]), whose symbolic analysis is kept
//! while the set of fixed vertices repeats — a sheet mostly draped onto the mold factorises only
//! what still hangs. A warm start may have its fixed vertices away from their
//! targets: the first Newton step then carries the prescribed increment δ and its coupling H_fc·δ,
//! which moves the free sheet along with a moved gripper (a tangent predictor).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use nalgebra::Vector3;

use super::boundary::FixedSet;
use super::free_system::FreeSystem;
use super::model::{ShellModel, Supports};
use super::report::{Energies, Reaction, SolveReport, SolveStatus};
use crate::geometry::Point3;

/// Solver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct NewtonParams {
    /// Newton iterations allowed over all load steps (default 400).
    pub max_iterations: usize,
    /// Iterations allowed per intermediate continuation stage (default 60).
    pub direct_iterations: usize,
    /// Residual tolerance relative to the largest lumped vertex weight (default 1e-6); never below
    /// the round-off floor of the forces (ε · (32 E·h + the bending stencils' summed weights) ·
    /// the larger of the sheet size and the farthest held target from the origin).
    pub tolerance_rel: f64,
    /// Where the exact Hessian is not positive definite, retry with the compressive stress clamped
    /// in the geometric stiffness (PSD) plus damping (default true; false: regularise only).
    pub project_hessian: bool,
    /// Fall back to gravity load stepping when the full-load solve fails (default true).
    pub load_stepping: bool,
    /// Largest move of a held vertex towards its target in one Newton iteration, m (default
    /// 0.005); larger prescribed moves (a warm start after a gripper moved) are taken in steps.
    pub max_prescribed_step_m: f64,
    /// The residual tolerance multiplied by this (default 1): a solve whose result only decides
    /// what to do next (the tack loop's intermediate passes) need not settle to round-off.
    pub tolerance_factor: f64,
    /// Carry the membrane stress as an iterate of its own in the geometric stiffness (default
    /// true): each accepted step moves it to the stress the step's linearisation predicts
    /// instead of recomputing it from the new strain, which holds the second-order stretch of
    /// every rotation the linear step made (the "mixed integration point" Newton of Magisano,
    /// Leonetti & Garcea 2017). The gradient, the energy and so the equilibrium are unchanged;
    /// only the Newton matrix differs away from it.
    pub mixed_stress: bool,
    /// A cold solve from a start that stores no stretch (a flat sheet held by rigidly placed
    /// clamps: a cantilever) follows gravity from 0 to its full value, each load level's
    /// Newton started from the quadratic extrapolation of the last three equilibria (default
    /// true). At full load at once, such a sheet must swing far from its start, and linear
    /// steps along rotations of a nearly inextensible sheet stretch it: the line search holds
    /// them at ~1 mm (Peirce's cantilever with E·h = 1e6 N/m: 153 iterations at full load, 45
    /// along the path). Same equilibrium; taken up to a gravity number q·ℓ³/B of 100
    /// (`PATH_GRAVITY_NUMBER`); solves from stretched starts are not affected.
    pub gravity_path: bool,
}

impl Default for NewtonParams {
    fn default() -> Self {
        Self {
            max_iterations: 400,
            direct_iterations: 60,
            tolerance_rel: 1e-6,
            project_hessian: true,
            load_stepping: true,
            max_prescribed_step_m: 0.005,
            tolerance_factor: 1.0,
            mixed_stress: true,
            gravity_path: true,
        }
    }
}

/// Reusable buffers for solves on one model (one per thread).
pub struct Workspace {
    /// H_ff of the last set of fixed vertices solved for (rebuilt when the set changes).
    system: FreeSystem,
    values: Vec<f64>,
    base: Vec<f64>,
    grad: Vec<Vector3<f64>>,
    coupling: Vec<Vector3<f64>>,
    delta: Vec<Vector3<f64>>,
    rhs: Vec<f64>,
    trial: Vec<Point3>,
    trial_far: Vec<Point3>,
    trial_grad: Vec<Vector3<f64>>,
    /// The membrane stress carried as its own iterate (Voigt, N/m, per element).
    stress: Vec<Vector3<f64>>,
    step: Vec<Vector3<f64>>,
    /// Numeric factorisations performed so far (for benchmarks).
    pub factorisations: usize,
    /// Newton steps lengthened by the line search's extrapolation so far (for benchmarks).
    pub extrapolations: usize,
    /// When any of these is true, a running solve stops at its next Newton iteration with
    /// [`SolveStatus::Interrupted`] (cooperative cancellation of long solves).
    pub interrupts: Vec<Arc<AtomicBool>>,
    /// When set, a running solve stops with [`SolveStatus::Interrupted`] at its first Newton
    /// iteration after this instant (a planning time budget).
    pub deadline: Option<Instant>,
}

impl Workspace {
    pub fn new(model: &ShellModel) -> Self {
        let n = model.vertex_count();
        Self {
            system: FreeSystem::unbuilt(),
            values: vec![0.0; model.pattern().nnz()],
            base: vec![0.0; model.pattern().nnz()],
            grad: vec![Vector3::zeros(); n],
            coupling: vec![Vector3::zeros(); n],
            delta: vec![Vector3::zeros(); n],
            rhs: vec![0.0; 3 * n],
            trial: vec![Point3::zeros(); n],
            trial_far: vec![Point3::zeros(); n],
            trial_grad: vec![Vector3::zeros(); n],
            stress: Vec::new(),
            step: vec![Vector3::zeros(); n],
            factorisations: 0,
            extrapolations: 0,
            interrupts: Vec::new(),
            deadline: None,
        }
    }
}

#[derive(Clone)]
struct Bc {
    fixed: Vec<bool>,
    target: Vec<Point3>,
    sup: Supports,
}

impl Bc {
    fn new(model: &ShellModel, sets: &[FixedSet]) -> Self {
        let n = model.vertex_count();
        let mut fixed = vec![false; n];
        let mut target = vec![Point3::zeros(); n];
        for s in sets {
            for (&v, t) in s.vertices.iter().zip(&s.targets) {
                fixed[v] = true;
                target[v] = *t;
            }
        }
        let sup = model.supports_for(sets);
        Self { fixed, target, sup }
    }
}

/// The largest residual tolerance a solve under gravity applies, as a share of the sheet's whole
/// weight: the round-off floor ([`round_off_floor_n`]) of a membrane far too stiff for its load
/// can exceed the weight itself (E = 1e15 Pa on a prepreg-weight strip: a floor of 2e-3 N against
/// a 0.08 N strip), and a tolerance there would accept the flat start as an equilibrium.
pub const ROUND_OFF_LOAD_SHARE: f64 = 1e-3;

/// The round-off floor of the residual force (N) of `model` at coordinates of magnitude
/// `reach_m` (m; [`coordinate_reach_m`] for a solve): positions of
/// magnitude |x| carry absolute errors of ε·|x|, which the membrane stiffness turns into forces
/// of ~ ε·E·h·|x| and the bending stencils into at most ε·|x| times their summed weights (which
/// dominate for a stiff plate on a fine mesh: B = 25 N·m at 1 cm edges, 8e7 N/m against
/// E·h = 1.6e5 N/m); |x| is the larger of the sheet size and the farthest held target from the
/// origin (a sheet held 1 m from the frame's origin has 1 m coordinates whatever its size).
pub fn round_off_floor_n(model: &ShellModel, reach_m: f64) -> f64 {
    f64::EPSILON
        * reach_m
        * (32.0 * model.material().membrane_scale_n_m() + model.bending_round_off_n_m())
}

/// Whether the bending term of [`round_off_floor_n`] outweighs the membrane's (a plate too
/// stiff in bending for its mesh and load, rather than a membrane too stiff in-plane): which
/// material field an unresolvable round-off is to be blamed on.
pub fn round_off_from_bending(model: &ShellModel) -> bool {
    model.bending_round_off_n_m() > 32.0 * model.material().membrane_scale_n_m()
}

/// The round-off floor (N) and the weight (N) of `model` under `gravity` at coordinates of
/// magnitude `reach_m` when the floor is above [`ROUND_OFF_LOAD_SHARE`] of the weight: no
/// solve can balance such a sheet (its membrane is far too stiff for its load). None otherwise,
/// and without gravity.
pub fn unresolvable_round_off(
    model: &ShellModel,
    reach_m: f64,
    gravity: &Vector3<f64>,
) -> Option<(f64, f64)> {
    let weight_n = model.weight_n(gravity);
    let floor_n = round_off_floor_n(model, reach_m);
    (weight_n > 0.0 && floor_n > ROUND_OFF_LOAD_SHARE * weight_n).then_some((floor_n, weight_n))
}

/// The magnitude of the coordinates a solve of `model` held by `sets` works with, m: the larger
/// of the sheet size and the farthest held target from the origin.
pub fn coordinate_reach_m(model: &ShellModel, sets: &[FixedSet]) -> f64 {
    sets.iter()
        .flat_map(|s| s.targets.iter())
        .map(|t| t.amax())
        .filter(|m| m.is_finite())
        .fold(model.extent_m(), f64::max)
}

/// Solves for static equilibrium with a fresh workspace. See [`solve_with`].
pub fn solve(
    model: &ShellModel,
    sets: &[FixedSet],
    gravity: &Vector3<f64>,
    initial: Option<&[Point3]>,
    params: &NewtonParams,
) -> SolveReport {
    let mut ws = Workspace::new(model);
    solve_with(model, &mut ws, sets, gravity, initial, params)
}

/// Solves for static equilibrium under `gravity` (m/s²) with the vertices of every set in `sets`
/// held at their targets. `initial` is a warm start (positions of all vertices, m, e.g. the solution
/// of a neighbouring state); without it the start is the smoothest (bending-energy minimising)
/// surface through the fixed vertices. Every vertex index in `sets` must be < the vertex count.
pub fn solve_with(
    model: &ShellModel,
    ws: &mut Workspace,
    sets: &[FixedSet],
    gravity: &Vector3<f64>,
    initial: Option<&[Point3]>,
    params: &NewtonParams,
) -> SolveReport {
    let start = Instant::now();
    let n = model.vertex_count();
    let bc = Bc::new(model, sets);
    let max_weight = model.masses_kg().iter().fold(0.0f64, |m, &w| m.max(w)) * gravity.norm();
    let floor = round_off_floor_n(model, coordinate_reach_m(model, sets));
    let mut own_tol = (params.tolerance_rel * max_weight).max(floor);
    // Never looser than a small share of the sheet's weight: where the round-off floor is above
    // it (a membrane far too stiff for its load), the solve fails instead of stopping at once
    // at whatever state it started from.
    let weight_n = model.weight_n(gravity);
    if weight_n > 0.0 {
        own_tol = own_tol.min(ROUND_OFF_LOAD_SHARE * weight_n);
    }
    let tol = own_tol * params.tolerance_factor.max(1.0);

    // Interrupted before it began (a cancelled job): nothing is solved, not even the smooth start.
    let stopped = interrupted(ws);
    // The smooth start, computed once (a factorisation) and shared by the paths that need it.
    let mut smooth: Option<Vec<Point3>> = None;
    let mut x = match initial {
        Some(x0) if x0.len() == n && x0.iter().all(|p| p.iter().all(|c| c.is_finite())) => {
            x0.to_vec()
        }
        _ if stopped => carried_along(model, &bc),
        _ => smooth_start(&mut smooth, model, ws, &bc),
    };
    let budget = params.max_iterations;
    let mut iterations = 0;
    let mut load_steps = 0;
    let mut status = if stopped {
        SolveStatus::Interrupted
    } else {
        SolveStatus::MaxIterations
    };
    if initial.is_some() && !stopped {
        // Warm start from a neighbouring solution: Newton, the held vertices moving towards
        // their new targets in steps of at most `max_prescribed_step_m`.
        let mut xw = x.clone();
        let cap = (params.direct_iterations + (params.max_iterations / 4)).min(budget);
        let (st, it) = newton(model, ws, &bc, gravity, &mut xw, cap, tol, params, false);
        iterations += it;
        load_steps += 1;
        status = st;
        if st == SolveStatus::Converged {
            x = xw;
        }
    }
    // An interrupted solve stops there: the cold start and the load stepping would each begin
    // with a factorisation (the smooth start) only to be interrupted again.
    let go_on = |st: SolveStatus| st != SolveStatus::Converged && st != SolveStatus::Interrupted;
    if go_on(status) && iterations < budget {
        // Cold start: a very soft membrane lets Newton take large rotations cheaply; the
        // stiffness is raised in steps, each solve warm-started from the previous one.
        let mut xc = smooth_start(&mut smooth, model, ws, &bc);
        // The continuation pays where the start is far from isometric (a smooth surface
        // through targets the flat sheet cannot reach without stretching); a start that stores
        // little stretch is better solved at full stiffness directly (the soft stages let the
        // sheet stretch away from it and the last stage then crawls back).
        let weight_scale_j = model.weight_n(gravity) * model.extent_m();
        let start_stretch_j = model.energies(&xc, gravity, &bc.sup).membrane_j;
        let factors: &[f64] = if start_stretch_j < CONTINUATION_STRETCH * weight_scale_j {
            &[1.0]
        } else {
            &CONTINUATION
        };
        let stress_free = start_stretch_j <= STRESS_FREE_START * weight_scale_j;
        let (st, it, steps) = if params.gravity_path
            && stress_free
            && gravity_number(model, &bc, gravity) <= PATH_GRAVITY_NUMBER
        {
            gravity_path(
                model,
                ws,
                &bc,
                gravity,
                &mut xc,
                budget - iterations,
                tol,
                params,
            )
        } else {
            continuation(
                model,
                ws,
                &bc,
                gravity,
                &mut xc,
                factors,
                budget - iterations,
                (tol, INTERMEDIATE_TOLERANCE * own_tol),
                params,
            )
        };
        iterations += it;
        load_steps += steps;
        status = st;
        if st == SolveStatus::Converged {
            x = xc;
        }
    }
    if go_on(status) && params.load_stepping && iterations < budget {
        let mut x_ok = smooth_start(&mut smooth, model, ws, &bc);
        let (mut s, mut ds) = (0.0f64, 0.25f64);
        while s < 1.0 && iterations < budget {
            let s_try = (s + ds).min(1.0);
            let mut x_try = x_ok.clone();
            let (st, it) = newton(
                model,
                ws,
                &bc,
                &(gravity * s_try),
                &mut x_try,
                40.min(budget - iterations),
                tol,
                params,
                false,
            );
            iterations += it;
            load_steps += 1;
            status = st;
            if st == SolveStatus::Interrupted {
                break;
            }
            if st == SolveStatus::Converged {
                x_ok = x_try;
                s = s_try;
                ds = (ds * 2.0).min(1.0);
            } else {
                ds *= 0.5;
                if ds < 1.0 / 1024.0 {
                    break;
                }
            }
        }
        x = x_ok;
        if s < 1.0 && status == SolveStatus::Converged {
            status = SolveStatus::MaxIterations;
        }
    }

    let energies = model.gradient(&x, gravity, &bc.sup, &mut ws.grad);
    let residual_n = free_residual(&ws.grad, &bc.fixed);
    let reactions = sets
        .iter()
        .map(|s| {
            let mut force = Vector3::zeros();
            let mut moment = Vector3::zeros();
            for &v in &s.vertices {
                force += ws.grad[v];
                moment += (x[v] - s.reference_point).cross(&ws.grad[v]);
            }
            Reaction {
                force_n: force,
                moment_nm: moment,
                point_m: s.reference_point,
            }
        })
        .collect();
    SolveReport {
        status,
        iterations,
        load_steps,
        residual_n,
        tolerance_n: tol,
        energies,
        reactions,
        positions: x,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// Makes `ws.system` the free–free system of `fixed` (kept when it already is).
fn ensure_system(model: &ShellModel, ws: &mut Workspace, fixed: &[bool]) -> Result<(), String> {
    if !ws.system.is_for(fixed) {
        ws.system = if fixed.iter().any(|&f| f) {
            let (col_ptr, row_idx) = model.pattern_arrays();
            FreeSystem::restricted(fixed, col_ptr, row_idx)?
        } else {
            FreeSystem::all_free(fixed.len(), model.symbolic())
        };
    }
    Ok(())
}

/// The share of its first residual at which the conjugate-gradient refinement of a Newton step
/// stops (an inexact Newton step). On the FEM bench 1e-10 takes 63 / 48 Newton iterations cold /
/// warm (~15 CG iterations a step), 1e-2 61 / 48 in half the time, 1e-1 61 / 47 in 12–18 % less
/// again (1,150 / 770 ms against 1,300 / 940 ms, alternating runs); no refinement at all takes
/// 70 / 62, and a stop at 1e-2 or 1e-4 of the Newton system's right-hand side 62 / 68 or 58 / 57.
const REFINE_TOLERANCE: f64 = 1e-1;
/// Most conjugate-gradient iterations of one refinement.
const REFINE_ITERATIONS: usize = 200;

/// With an HHJ bending energy ([`super::hhj`]), refines the Newton step in `ws.rhs` — solved with
/// the assembled matrix P, whose bending part is the edge energy's — into the step of the exact
/// damped matrix P + B·(Q_hhj − Q_edge), by conjugate gradients preconditioned with P's
/// factorisation, until the residual has fallen to `REFINE_TOLERANCE` of the first one (the
/// bending mismatch of the assembled step). The held vertices' entries (their prescribed moves)
/// stay as they are.
fn refine_step(model: &ShellModel, ws: &mut Workspace, bc: &Bc) {
    let n = model.vertex_count();
    let to_v3 = |a: &[f64]| -> Vec<Vector3<f64>> {
        (0..n)
            .map(|v| Vector3::new(a[3 * v], a[3 * v + 1], a[3 * v + 2]))
            .collect()
    };
    let mut corr = vec![Vector3::zeros(); n];
    if !model.add_bending_correction(&bc.sup, &to_v3(&ws.rhs), &mut corr) {
        return;
    }
    let free = |v: usize| !bc.fixed[v];
    // r = −(Q_hhj − Q_edge)·d on the free rows (the step already solves P·d = b there).
    let mut r = vec![0.0; 3 * n];
    for v in (0..n).filter(|&v| free(v)) {
        for p in 0..3 {
            r[3 * v + p] = -corr[v][p];
        }
    }
    let norm = |a: &[f64]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let first = norm(&r);
    let (col_ptr, row_idx) = model.pattern_arrays();
    let precondition = |ws: &mut Workspace, r: &[f64]| -> Vec<f64> {
        let mut z = r.to_vec();
        ws.system.solve_in_place(&mut z);
        z
    };
    let apply = |ws: &Workspace, p: &[f64]| -> Vec<f64> {
        let mut y = vec![0.0; 3 * n];
        for c in 0..3 * n {
            for k in col_ptr[c]..col_ptr[c + 1] {
                let (row, a) = (row_idx[k], ws.values[k]);
                y[row] += a * p[c];
                if row != c {
                    y[c] += a * p[row];
                }
            }
        }
        let mut corr = vec![Vector3::zeros(); n];
        model.add_bending_correction(&bc.sup, &to_v3(p), &mut corr);
        for v in 0..n {
            for q in 0..3 {
                y[3 * v + q] = if free(v) {
                    y[3 * v + q] + corr[v][q]
                } else {
                    0.0
                };
            }
        }
        y
    };
    let mut e = vec![0.0; 3 * n];
    let mut z = precondition(ws, &r);
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut used = 0;
    while used < REFINE_ITERATIONS && norm(&r) > REFINE_TOLERANCE * first {
        used += 1;
        let ap = apply(ws, &p);
        let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
        if pap.is_nan() || pap <= 0.0 {
            break;
        }
        let alpha = rz / pap;
        for k in 0..3 * n {
            e[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        if used == REFINE_ITERATIONS || norm(&r) <= REFINE_TOLERANCE * first {
            // Converged: the next direction (a preconditioner solve) is not needed.
            break;
        }
        z = precondition(ws, &r);
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        for k in 0..3 * n {
            p[k] = z[k] + beta * p[k];
        }
    }
    if std::env::var_os("LAYUP_DEBUG_NEWTON").is_some() {
        eprintln!("refine: {used} conjugate-gradient iterations");
    }
    for v in (0..n).filter(|&v| free(v)) {
        for q in 0..3 {
            ws.rhs[3 * v + q] += e[3 * v + q];
        }
    }
}

/// True once an interrupt flag of `ws` is set or its deadline has passed.
fn interrupted(ws: &Workspace) -> bool {
    ws.interrupts.iter().any(|c| c.load(Ordering::Relaxed))
        || ws.deadline.is_some_and(|d| Instant::now() >= d)
}

/// The largest free-vertex force (N); infinite when any is not finite (`f64::max` alone would
/// skip a NaN and call a state whose forces cannot be computed an equilibrium).
fn free_residual(grad: &[Vector3<f64>], fixed: &[bool]) -> f64 {
    grad.iter()
        .zip(fixed)
        .filter(|(_, f)| !**f)
        .map(|(g, _)| g.norm())
        .fold(0.0, |m, r| {
            if r.is_finite() {
                m.max(r)
            } else {
                f64::INFINITY
            }
        })
}

/// Residual tolerance of an intermediate continuation stage, as a multiple of the solve's: such
/// a stage only hands the next one its start, and its last quadratic steps buy nothing.
const INTERMEDIATE_TOLERANCE: f64 = 1e6;
/// The membrane-stiffness factors of the cold continuation (the last is the material's own).
/// Three stages with the 1e6× intermediate tolerance instead of (1e-4, 1e-2, 0.1, 1) with 1e3×:
/// the FEM bench's cold solve in 40 instead of 59 Newton iterations, part A planned with 51
/// instead of 60 per solve (`BENCHMARKS.md`).
const CONTINUATION: [f64; 3] = [1e-4, 1e-2, 1.0];
/// A cold start runs the continuation only when its membrane energy is at least this multiple
/// of the sheet's weight × its size (J); below it the solve runs at full stiffness directly.
/// Measured starts: the FEM bench's 1,380× (continuation: 40 instead of 137 Newton iterations);
/// the planner's states 4–61× on part A, 42–470× on part C (direct: part C planned in 38 s
/// instead of 65 s), 4–14,000× on part B (`BENCHMARKS.md`, session 13).
const CONTINUATION_STRETCH: f64 = 1e3;

/// A cold start follows the gravity path ([`gravity_path`]) when its membrane energy is at
/// most this multiple of the sheet's weight × its size (J): a start that stores no stretch
/// (round-off only). The planner's starts store 4–14,000× (`CONTINUATION_STRETCH`), so it
/// never applies to them.
const STRESS_FREE_START: f64 = 1e-9;
/// The gravity path is taken only up to this gravity number q·ℓ³/B ([`gravity_number`]): on
/// cantilevers up to λ = 50 it halves the iterations, beyond a few hundred it costs more (the
/// sheet hangs nearly straight down, which a full-load solve finds directly: λ = 368 106 → 117,
/// λ = 635 546 → 675 iterations), and sheets hanging from one edge (10³–10⁵) took 20 % more and
/// two of 25 no longer settled within the budget (`BENCHMARKS.md`, session 25).
const PATH_GRAVITY_NUMBER: f64 = 100.0;
/// The gravity path's first load level (a fraction of full gravity).
const PATH_FIRST_LOAD: f64 = 1e-4;
/// Newton iterations allowed at one load level of the gravity path before the level is
/// abandoned and a step a quarter as long tried.
const PATH_LEVEL_ITERATIONS: usize = 25;

/// Follows gravity from 0 (where the stress-free start `x` is the equilibrium) to `gravity`:
/// at each load level s Newton starts from the quadratic (Lagrange) extrapolation in s of the
/// last three equilibria, whose error is third order in the step, so a level settles in 2–5
/// iterations where a full-load solve from the start takes hundreds of line-search-limited ones
/// (the sheet swinging down along rotations that a linear step turns into stretch). The step in
/// s grows ×4 after a level settled in ≤ 3 iterations and ×2 in ≤ 5, halves after more than
/// 10 and is quartered when a level does not settle in `PATH_LEVEL_ITERATIONS`. The path may use
/// half of `budget`; if it stalls before full load (steps below `PATH_FIRST_LOAD`, or out of its
/// share), Newton at full load goes on from the last equilibrium reached with the rest.
/// Intermediate levels are solved to the full tolerance `tol` (looser ones spoil the
/// extrapolation: on 30 random cantilevers 3 then failed). Returns the status, the iterations
/// and the load levels run. On 90 random cantilevers (L 0.1–1 m, B 1e-4–1e-1 N·m, λ 0.1–50,
/// E·h 1e4–3e6 N/m, tilted clamps): 4,101 iterations against 8,234 at full load for the 87
/// both settle, two that do not settle at full load within 400 settled (323 and 328), one
/// settled by neither, the same equilibria within 6e-8 m; easy ones (< 30 iterations at full
/// load) take ~10 more (`BENCHMARKS.md`, session 25). Taken only up to the gravity number
/// `PATH_GRAVITY_NUMBER`.
#[allow(clippy::too_many_arguments)]
fn gravity_path(
    model: &ShellModel,
    ws: &mut Workspace,
    bc: &Bc,
    gravity: &Vector3<f64>,
    x: &mut [Point3],
    budget: usize,
    tol: f64,
    params: &NewtonParams,
) -> (SolveStatus, usize, usize) {
    let n = x.len();
    // (load level, equilibrium) of the last three levels settled; the start is level 0's.
    let mut settled: Vec<(f64, Vec<Point3>)> = vec![(0.0, x.to_vec())];
    let (mut iterations, mut levels) = (0, 0);
    let (mut s, mut ds) = (0.0f64, PATH_FIRST_LOAD);
    let share = budget / 2;
    while s < 1.0 && ds >= PATH_FIRST_LOAD && iterations < share {
        let s_try = (s + ds).min(1.0);
        let mut xp = extrapolate(&settled, s_try);
        for v in (0..n).filter(|&v| bc.fixed[v]) {
            xp[v] = x[v];
        }
        let cap = PATH_LEVEL_ITERATIONS.min(budget - iterations);
        let (st, it) = newton(
            model,
            ws,
            bc,
            &(gravity * s_try),
            &mut xp,
            cap,
            tol,
            params,
            false,
        );
        iterations += it;
        levels += 1;
        if std::env::var_os("LAYUP_DEBUG_NEWTON").is_some() {
            eprintln!("gravity path: load {s_try:.5} (step {ds:.5}) {st:?} after {it}");
        }
        match st {
            SolveStatus::Converged => {
                settled.push((s_try, xp));
                if settled.len() > 3 {
                    settled.remove(0);
                }
                s = s_try;
                ds *= match it {
                    0..=3 => 4.0,
                    4..=5 => 2.0,
                    6..=10 => 1.0,
                    _ => 0.5,
                };
            }
            SolveStatus::Interrupted => return (st, iterations, levels),
            _ => ds *= 0.25,
        }
    }
    let (_, last) = settled.pop().expect("the start is always there");
    x.copy_from_slice(&last);
    if s >= 1.0 {
        return (SolveStatus::Converged, iterations, levels);
    }
    let (st, it) = newton(
        model,
        ws,
        bc,
        gravity,
        x,
        budget.saturating_sub(iterations),
        tol,
        params,
        false,
    );
    (st, iterations + it, levels + 1)
}

/// The sheet's gravity number q·ℓ³/B (λ of a cantilever): q its weight per area (N/m²), B its
/// bending rigidity (N·m), ℓ the largest distance in the flat ply from a free vertex to the
/// nearest held one (m; a cantilever's overhang). Infinite without held vertices or bending.
fn gravity_number(model: &ShellModel, bc: &Bc, gravity: &Vector3<f64>) -> f64 {
    let rest = &model.mesh().rest;
    let held: Vec<usize> = (0..rest.len()).filter(|&v| bc.fixed[v]).collect();
    let reach_m = (0..rest.len())
        .filter(|&v| !bc.fixed[v])
        .map(|v| {
            held.iter()
                .map(|&h| (rest[v] - rest[h]).norm_squared())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0f64, f64::max)
        .sqrt();
    let material = model.material();
    let q = material.areal_density_kg_m2() * gravity.norm();
    let b = material.bending_rigidity_nm();
    if held.is_empty() || b <= 0.0 {
        f64::INFINITY
    } else {
        q * reach_m.powi(3) / b
    }
}

/// The Lagrange polynomial through `points` (load level, positions) evaluated at `s`.
fn extrapolate(points: &[(f64, Vec<Point3>)], s: f64) -> Vec<Point3> {
    let mut out = vec![Point3::zeros(); points[0].1.len()];
    for (i, (si, xi)) in points.iter().enumerate() {
        let weight: f64 = points
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, (sj, _))| (s - sj) / (si - sj))
            .product();
        for (o, p) in out.iter_mut().zip(xi) {
            *o += p * weight;
        }
    }
    out
}

/// Newton solves with the membrane stiffness scaled by each of `factors` in turn (the last should
/// be 1), each from the previous stage's last iterate (converged or not); the last stage gets the
/// rest of `budget`. `(tol, stage_tol)`: the residual tolerances (N) of the last stage and of the
/// intermediate ones. Returns the status of the last stage run, the iterations and the stages.
#[allow(clippy::too_many_arguments)]
fn continuation(
    model: &ShellModel,
    ws: &mut Workspace,
    bc: &Bc,
    gravity: &Vector3<f64>,
    x: &mut [Point3],
    factors: &[f64],
    budget: usize,
    (tol, stage_tol): (f64, f64),
    params: &NewtonParams,
) -> (SolveStatus, usize, usize) {
    let mut soft = bc.clone();
    let (mut iterations, mut stages) = (0, 0);
    for (k, &factor) in factors.iter().enumerate() {
        soft.sup.membrane_factor = factor;
        let left = budget.saturating_sub(iterations);
        let cap = if k + 1 == factors.len() {
            left
        } else {
            params.direct_iterations.min(left)
        };
        let last = k + 1 == factors.len();
        // An intermediate stage only provides the next one's start: a looser tolerance, and
        // its last accepted iterate is used even when it did not settle within its cap.
        let this_tol = if last { tol } else { stage_tol };
        // A later stage starts from the stress the previous one balanced the load with, not
        // from its strain times the stiffer membrane (100× too much tension).
        let carry_stress = k > 0;
        let (st, it) = newton(
            model,
            ws,
            &soft,
            gravity,
            x,
            cap,
            this_tol,
            params,
            carry_stress,
        );
        iterations += it;
        stages += 1;
        if std::env::var_os("LAYUP_DEBUG_NEWTON").is_some() {
            eprintln!("continuation factor {factor}: {st:?} after {it}");
        }
        let usable = matches!(
            st,
            SolveStatus::Converged | SolveStatus::MaxIterations | SolveStatus::LineSearchFailed
        ) && x.iter().all(|p| p.iter().all(|c| c.is_finite()));
        if last || !usable {
            return (st, iterations, stages);
        }
    }
    (SolveStatus::Converged, iterations, stages)
}

/// [`initial_guess`], computed on the first call and copied from `cache` after it.
fn smooth_start(
    cache: &mut Option<Vec<Point3>>,
    model: &ShellModel,
    ws: &mut Workspace,
    bc: &Bc,
) -> Vec<Point3> {
    cache
        .get_or_insert_with(|| initial_guess(model, ws, bc))
        .clone()
}

/// The flat sheet with fixed vertices at their targets and free vertices where the bending energy
/// B·Q alone would put them (a smooth interpolation; exact for rigid clamps).
fn initial_guess(model: &ShellModel, ws: &mut Workspace, bc: &Bc) -> Vec<Point3> {
    let n = model.vertex_count();
    let mut x = carried_along(model, bc);
    if !bc.fixed.iter().any(|&f| f) {
        return x;
    }
    model.bending_system(&x, &bc.fixed, &mut ws.values, &mut ws.coupling);
    let max_diag = ws
        .values
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-300);
    let eps = 1e-9 * max_diag;
    for v in 0..n {
        for p in 0..3 {
            if !bc.fixed[v] {
                ws.values[model.diagonal_slot(v, p)] += eps;
                ws.rhs[3 * v + p] = -ws.coupling[v][p] + eps * x[v][p];
            } else {
                ws.rhs[3 * v + p] = x[v][p];
            }
        }
    }
    ws.factorisations += 1;
    if ensure_system(model, ws, &bc.fixed).is_err() || ws.system.factorize(&ws.values).is_err() {
        return x;
    }
    ws.system.solve_in_place(&mut ws.rhs);
    for v in 0..n {
        if !bc.fixed[v] {
            let p = Point3::new(ws.rhs[3 * v], ws.rhs[3 * v + 1], ws.rhs[3 * v + 2]);
            if p.iter().all(|c| c.is_finite()) {
                x[v] = p;
            }
        }
    }
    x
}

/// Every free vertex carried along rigidly with its nearest fixed vertex's set: the best-fit rigid
/// motion (Kabsch) of that set's vertices from (u, v, 0) to their targets.
fn carried_along(model: &ShellModel, bc: &Bc) -> Vec<Point3> {
    use nalgebra::{Matrix3, Rotation3};
    let mesh = model.mesh();
    let n = model.vertex_count();
    let flat = model.flat();
    // One best-fit rigid transform per connected component of fixed vertices in the mesh graph.
    let mut comp = vec![usize::MAX; n];
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            adj[t[k]].push(t[(k + 1) % 3]);
            adj[t[(k + 1) % 3]].push(t[k]);
        }
    }
    let mut transforms: Vec<(Rotation3<f64>, Vector3<f64>)> = Vec::new();
    for s in 0..n {
        if !bc.fixed[s] || comp[s] != usize::MAX {
            continue;
        }
        let id = transforms.len();
        let mut stack = vec![s];
        let mut members = Vec::new();
        comp[s] = id;
        while let Some(v) = stack.pop() {
            members.push(v);
            for &w in &adj[v] {
                if bc.fixed[w] && comp[w] == usize::MAX {
                    comp[w] = id;
                    stack.push(w);
                }
            }
        }
        let k = members.len() as f64;
        let pc = members.iter().map(|&v| flat[v]).sum::<Point3>() / k;
        let qc = members.iter().map(|&v| bc.target[v]).sum::<Point3>() / k;
        let mut h = Matrix3::zeros();
        for &v in &members {
            h += (flat[v] - pc) * (bc.target[v] - qc).transpose();
        }
        let svd = h.svd(true, true);
        let mut sv = [
            svd.singular_values[0],
            svd.singular_values[1],
            svd.singular_values[2],
        ];
        sv.sort_by(|a, b| b.total_cmp(a));
        let degenerate = sv[1] <= 1e-9 * sv[0].max(1e-300); // collinear or single vertex
        let rot = match (svd.u, svd.v_t) {
            _ if degenerate => Rotation3::identity(),
            (Some(u), Some(vt)) => {
                let mut r = vt.transpose() * u.transpose();
                if r.determinant() < 0.0 {
                    let mut vt2 = vt;
                    vt2.row_mut(2).neg_mut();
                    r = vt2.transpose() * u.transpose();
                }
                // V·Uᵀ is orthogonal by construction (from_matrix would iterate, unbounded on NaN).
                if r.iter().all(|c| c.is_finite()) {
                    Rotation3::from_matrix_unchecked(r)
                } else {
                    Rotation3::identity()
                }
            }
            _ => Rotation3::identity(),
        };
        transforms.push((rot, qc - rot * pc));
    }
    let mut x = flat.clone();
    if transforms.is_empty() {
        return x;
    }
    // Nearest fixed vertex in rest coordinates (breadth-first over the mesh graph).
    let mut owner = comp.clone();
    let mut queue: std::collections::VecDeque<usize> = (0..n).filter(|&v| bc.fixed[v]).collect();
    while let Some(v) = queue.pop_front() {
        for &w in &adj[v] {
            if owner[w] == usize::MAX {
                owner[w] = owner[v];
                queue.push_back(w);
            }
        }
    }
    for v in 0..n {
        x[v] = if bc.fixed[v] {
            bc.target[v]
        } else if owner[v] != usize::MAX {
            let (r, t) = &transforms[owner[v]];
            r * flat[v] + t
        } else {
            flat[v]
        };
    }
    x
}

fn magnitude(e: &Energies) -> f64 {
    e.membrane_j.abs() + e.bending_j.abs() + e.gravity_j.abs()
}

/// Most Newton iterations that skip the exact Hessian (straight to the PSD-projected one) after
/// it was last found indefinite; the skips double from 1 with each failure. Part A planned in
/// 82 s instead of 95–98 s (more iterations, fewer factorisations; `BENCHMARKS.md`, session 14).
const EXACT_SKIPS_MAX: usize = 32;
/// While the exact Hessian is being skipped, it is tried again as soon as the free residual has
/// fallen below this fraction of the one it last failed at. The FEM bench's warm solve: 47
/// instead of 71 Newton iterations (its last 24 were linear convergence on the projected
/// Hessian at a residual of 1e-4 … 1e-8 N with the exact one positive definite);
/// the planner's solves unchanged (`BENCHMARKS.md`, session 17).
const EXACT_RETRY_FALL: f64 = 1e-2;
/// Step halvings along a rejected Newton direction before the damping is raised.
const BACKTRACK_STEPS: usize = 3;
/// A full step whose energy decrease exceeds the quadratic model's by this factor is followed
/// by doubled steps along the same direction while the energy keeps falling.
const EXTRAPOLATE_GAIN: f64 = 1.5;
/// Most step doublings after such a step (up to 2^6 = 64 × the Newton step).
const EXTRAPOLATE_STEPS: usize = 6;

/// Damped Newton (Levenberg–Marquardt on the potential) at fixed load: each step solves
/// (H + μM)·d = −g with M the lumped masses, so a large μ gives a short, safe, gradient-like step
/// (a pseudo-time step of a heavily damped dynamics) and μ → 0 gives pure Newton with quadratic
/// convergence. μ follows Nielsen's gain-ratio rule after an accepted step and grows when a step
/// fails to lower the energy — after up to `BACKTRACK_STEPS` halvings of the step along the same
/// direction; a Hessian that is not positive definite is first replaced by its PSD projection,
/// then damped. With `params.mixed_stress`, the stress iterate starts from the stress at `x`,
/// or with `carry_stress` from the one the previous call on `ws` ended with (same mesh).
/// Returns the status and the iterations used.
#[allow(clippy::too_many_arguments)]
fn newton(
    model: &ShellModel,
    ws: &mut Workspace,
    bc: &Bc,
    g: &Vector3<f64>,
    x: &mut [Point3],
    max_iterations: usize,
    tol: f64,
    params: &NewtonParams,
    carry_stress: bool,
) -> (SolveStatus, usize) {
    let n = model.vertex_count();
    let masses = model.masses_kg();
    let slots: Vec<[usize; 3]> = (0..n)
        .map(|v| [0, 1, 2].map(|p| model.diagonal_slot(v, p)))
        .collect();
    if let Err(e) = ensure_system(model, ws, &bc.fixed) {
        if std::env::var_os("LAYUP_DEBUG_NEWTON").is_some() {
            eprintln!("free system: {e}");
        }
        return (SolveStatus::Diverged, 0);
    }
    let mut mu = 0.0f64;
    let mut nu = 2.0f64;
    let mut mu_scale = 0.0f64;
    let mut exact_skips = 0usize;
    let mut skip_interval = 1usize;
    // The free residual (N) where the exact Hessian last failed to factorise, and at the
    // previous iterate (the current one's is known only once its Hessian is assembled).
    let mut failed_exact_residual = f64::INFINITY;
    let mut previous_residual = f64::INFINITY;
    let mixed = params.mixed_stress;
    if mixed && (!carry_stress || ws.stress.len() != model.mesh().triangles.len()) {
        model.membrane_stresses(x, &bc.sup, &mut ws.stress);
    }
    for it in 0..max_iterations {
        if interrupted(ws) {
            return (SolveStatus::Interrupted, it);
        }
        let mut moving = false;
        let mut dmax = 0.0f64;
        for v in 0..n {
            ws.delta[v] = if bc.fixed[v] {
                bc.target[v] - x[v]
            } else {
                Vector3::zeros()
            };
            moving |= ws.delta[v] != Vector3::zeros();
            dmax = dmax.max(ws.delta[v].norm());
        }
        // Held vertices move at most `max_prescribed_step_m` per iteration: the linearised
        // response to a large prescribed move (stretching) is far from the real one (bending).
        let step_scale = if dmax > params.max_prescribed_step_m {
            params.max_prescribed_step_m / dmax
        } else {
            1.0
        };
        if step_scale < 1.0 {
            for d in ws.delta.iter_mut() {
                *d *= step_scale;
            }
        }
        if !moving {
            model.gradient(x, g, &bc.sup, &mut ws.grad);
            if free_residual(&ws.grad, &bc.fixed) <= tol {
                return (SolveStatus::Converged, it);
            }
        }
        // After the exact Hessian was found indefinite, the next iterations go straight to the
        // projected one (a failed attempt costs a second assembly and a factorisation that stops
        // at its first bad pivot, ~1.6 ms against ~7 ms for a successful one on the FEM bench):
        // 1, 2, 4, … up to `EXACT_SKIPS_MAX` of them after successive failures of the exact one,
        // back to the exact Hessian every iteration once it factorises, and early once the
        // residual has fallen well below where it failed (the sheet has moved on; near the
        // equilibrium the exact Hessian is positive definite and converges quadratically, the
        // projected one only linearly).
        if exact_skips > 0 && previous_residual < EXACT_RETRY_FALL * failed_exact_residual {
            exact_skips = 0;
        }
        let start_projected = params.project_hessian && exact_skips > 0;
        exact_skips = exact_skips.saturating_sub(1);
        let e0 = model.hessian(
            x,
            g,
            &bc.sup,
            start_projected,
            &mut ws.grad,
            &mut ws.base,
            Some((&ws.delta, &mut ws.coupling)),
            mixed.then_some(&ws.stress[..]),
        );
        if mu_scale == 0.0 {
            // μ·m has the units of a stiffness; scale it by the mean free diagonal per unit mass.
            let (mut dsum, mut msum) = (0.0, 0.0);
            for v in (0..n).filter(|&v| !bc.fixed[v]) {
                dsum += slots[v].iter().map(|&s| ws.base[s].abs()).sum::<f64>() / 3.0;
                msum += masses[v];
            }
            mu_scale = if msum > 0.0 { dsum / msum } else { 1.0 };
        }
        let residual = free_residual(&ws.grad, &bc.fixed);
        if !residual.is_finite() {
            // Forces that cannot be computed (positions or loads beyond floating point).
            return (SolveStatus::Diverged, it);
        }
        previous_residual = residual;
        if std::env::var_os("LAYUP_DEBUG_NEWTON").is_some() {
            eprintln!(
                "it {it} residual {residual:.3e} tol {tol:.3e} mu {:.1e} E {:?}",
                mu / mu_scale.max(1e-300),
                e0
            );
        }
        let phi0 = e0.total_j();
        let slack = 1e-13 * magnitude(&e0);
        let mut accepted = false;
        let mut projected = start_projected;
        let mut gain = 1.0;
        for attempt in 0..16 {
            // A rejected attempt costs a factorisation: a cancellation need not wait for all 16.
            if attempt > 0 && interrupted(ws) {
                return (SolveStatus::Interrupted, it);
            }
            ws.values.copy_from_slice(&ws.base);
            for v in (0..n).filter(|&v| !bc.fixed[v]) {
                for &s in &slots[v] {
                    ws.values[s] += mu * masses[v].max(1e-30);
                }
            }
            ws.factorisations += 1;
            if ws.system.factorize(&ws.values).is_err() {
                if !projected && params.project_hessian {
                    failed_exact_residual = residual;
                    exact_skips = skip_interval;
                    skip_interval = (2 * skip_interval).min(EXACT_SKIPS_MAX);
                    // Not positive definite: compressive stress in the geometric stiffness. Use the
                    // PSD-projected Hessian (same gradient) before resorting to more damping.
                    model.hessian(
                        x,
                        g,
                        &bc.sup,
                        true,
                        &mut ws.grad,
                        &mut ws.base,
                        Some((&ws.delta, &mut ws.coupling)),
                        mixed.then_some(&ws.stress[..]),
                    );
                    projected = true;
                    continue;
                }
                mu = (mu * 10.0).max(1e-6 * mu_scale);
                continue;
            }
            if !projected {
                skip_interval = 1;
            }
            for v in 0..n {
                for p in 0..3 {
                    ws.rhs[3 * v + p] = if bc.fixed[v] {
                        ws.delta[v][p]
                    } else {
                        -(ws.grad[v][p] + ws.coupling[v][p])
                    };
                }
            }
            ws.system.solve_in_place(&mut ws.rhs);
            refine_step(model, ws, bc);
            let d = |v: usize| Vector3::new(ws.rhs[3 * v], ws.rhs[3 * v + 1], ws.rhs[3 * v + 2]);
            for v in 0..n {
                ws.trial[v] = if !bc.fixed[v] {
                    x[v] + d(v)
                } else if step_scale < 1.0 {
                    x[v] + ws.delta[v]
                } else {
                    bc.target[v]
                };
            }
            // With the HHJ energy, its bending part along d in closed form (one moment solve
            // for every trial point below); the held vertices stay where they are.
            let line = if moving {
                None
            } else {
                for v in 0..n {
                    ws.step[v] = if bc.fixed[v] { Vector3::zeros() } else { d(v) };
                }
                model.bending_line(&bc.sup, x, &ws.step)
            };
            let energy_at = |trial: &[Point3], alpha: f64| -> f64 {
                match line {
                    Some((e1, e2)) => {
                        model.membrane_gravity_j(trial, g, &bc.sup)
                            + (e0.bending_j + alpha * e1 + alpha * alpha * e2)
                    }
                    None => model.energies(trial, g, &bc.sup).total_j(),
                }
            };
            if moving {
                if ws.trial.iter().all(|p| p.iter().all(|c| c.is_finite())) {
                    accepted = true;
                    break;
                }
                return (SolveStatus::Diverged, it + 1);
            }
            let slope: f64 = (0..n)
                .filter(|&v| !bc.fixed[v])
                .map(|v| ws.grad[v].dot(&d(v)))
                .sum();
            let dmd: f64 = (0..n)
                .filter(|&v| !bc.fixed[v])
                .map(|v| masses[v] * d(v).norm_squared())
                .sum();
            // Armijo at the step α·d; then the gain ratio against the quadratic model's
            // decrease −α gᵀd − ½α² dᵀHd with dᵀHd = −gᵀd − μ dᵀMd (Nielsen's damping update).
            let armijo_gain = |alpha: f64, e: f64| -> Option<f64> {
                if !(e.is_finite() && e <= phi0 + 1e-4 * alpha * slope.min(0.0) + slack) {
                    return None;
                }
                let predicted = -alpha * slope + 0.5 * alpha * alpha * (slope + mu * dmd);
                Some(if predicted > 0.0 {
                    (phi0 - e) / predicted
                } else {
                    1.0
                })
            };
            let e = energy_at(&ws.trial, 1.0);
            if let Some(r) = armijo_gain(1.0, e) {
                gain = r;
                accepted = true;
                if r > EXTRAPOLATE_GAIN {
                    let mut e_best = e;
                    // The energy fell by more than the model predicted: the model is too stiff
                    // along d (the PSD projection adds curvature where the sheet is flat or
                    // concave; a gain of 2 means no curvature at all). Longer steps along d
                    // while the energy keeps falling.
                    let mut best_alpha = 1.0;
                    let mut alpha = 1.0;
                    ws.trial_far.copy_from_slice(&ws.trial);
                    for _ in 0..EXTRAPOLATE_STEPS {
                        alpha *= 2.0;
                        for v in (0..n).filter(|&v| !bc.fixed[v]) {
                            ws.trial_far[v] = x[v] + d(v) * alpha;
                        }
                        let e = energy_at(&ws.trial_far, alpha);
                        let armijo = e <= phi0 + 1e-4 * alpha * slope.min(0.0);
                        if !(e.is_finite() && armijo && e < e_best - slack) {
                            break;
                        }
                        (e_best, best_alpha) = (e, alpha);
                    }
                    if best_alpha > 1.0 {
                        ws.extrapolations += 1;
                        for v in (0..n).filter(|&v| !bc.fixed[v]) {
                            ws.trial[v] = x[v] + d(v) * best_alpha;
                        }
                    }
                }
                break;
            }
            if e.is_finite() && (e - phi0).abs() <= 1e3 * slack {
                // Energy change at round-off level: accept if the residual force drops.
                // Into its own buffer: `ws.coupling` still holds H_fc·δ for a retry with more
                // damping.
                model.gradient(&ws.trial, g, &bc.sup, &mut ws.trial_grad);
                if free_residual(&ws.trial_grad, &bc.fixed) < residual {
                    gain = 1.0;
                    accepted = true;
                    break;
                }
            }
            if e.is_finite() {
                // Backtracking along the same direction before more damping: the quadratic
                // model is good but a full step overshoots along the soft (bending) modes, and
                // more damping means a refactorisation and shorter steps for several
                // iterations after.
                let mut alpha = 1.0;
                for _ in 0..BACKTRACK_STEPS {
                    alpha *= 0.5;
                    for v in (0..n).filter(|&v| !bc.fixed[v]) {
                        ws.trial[v] = x[v] + d(v) * alpha;
                    }
                    let e = energy_at(&ws.trial, alpha);
                    if let Some(r) = armijo_gain(alpha, e) {
                        gain = r;
                        accepted = true;
                        break;
                    }
                }
                if accepted {
                    break;
                }
            }
            mu = (mu * nu).max(1e-6 * mu_scale);
            nu *= 2.0;
        }
        if !accepted {
            return (SolveStatus::LineSearchFailed, it + 1);
        }
        if std::env::var_os("LAYUP_DEBUG_NEWTON").is_some() {
            let step = (0..n)
                .map(|v| (ws.trial[v] - x[v]).norm())
                .fold(0.0f64, f64::max);
            eprintln!(
                "  accepted: gain {gain:.3} projected {projected} mu {mu:.2e} step {step:.2e} m"
            );
        }
        if mixed {
            // The stress iterate moves to what the step's linearisation predicts, not to the
            // stress at the new point (whose second-order stretch from a rotation the
            // linearised step cannot see).
            for v in 0..n {
                ws.step[v] = ws.trial[v] - x[v];
            }
            model.linearised_stresses(x, &ws.step, &bc.sup, &mut ws.stress);
        }
        x.copy_from_slice(&ws.trial);
        mu *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
        nu = 2.0;
        if mu < 1e-12 * mu_scale {
            mu = 0.0;
        }
    }
    model.gradient(x, g, &bc.sup, &mut ws.grad);
    let moving = (0..n).any(|v| bc.fixed[v] && x[v] != bc.target[v]);
    if !moving && free_residual(&ws.grad, &bc.fixed) <= tol {
        (SolveStatus::Converged, max_iterations)
    } else {
        (SolveStatus::MaxIterations, max_iterations)
    }
}

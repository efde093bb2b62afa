//! What a static solve reports (SPEC §3): status, iterations, residual, energies, reactions, shape.

use crate::geometry::Point3;

/// Energies of a sheet state, J. Gravity is the potential −Σ m g·x (its zero is the frame origin).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Energies {
    pub membrane_j: f64,
    pub bending_j: f64,
    pub gravity_j: f64,
}

impl Energies {
    /// Elastic energy (membrane + bending), J: the SPEC §4 constraint 1 quantity.
    pub fn elastic_j(&self) -> f64 {
        self.membrane_j + self.bending_j
    }
    pub fn total_j(&self) -> f64 {
        self.elastic_j() + self.gravity_j
    }
}

/// The wrench a fixed set exerts on the sheet at equilibrium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reaction {
    /// Force on the sheet, N.
    pub force_n: Point3,
    /// Moment on the sheet about `point_m`, N·m.
    pub moment_nm: Point3,
    /// Reference point of the moment, m.
    pub point_m: Point3,
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Residual force below tolerance: a valid equilibrium.
    Converged,
    /// Ran out of Newton iterations.
    MaxIterations,
    /// The line search could not reduce the energy (stagnation).
    LineSearchFailed,
    /// The (regularised) Hessian could not be factorised.
    FactorisationFailed,
    /// Positions became non-finite.
    Diverged,
    /// Stopped by the workspace's interrupt flag (cancellation) or deadline; not an equilibrium.
    Interrupted,
}

impl SolveStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Converged => "converged",
            Self::MaxIterations => "max_iterations",
            Self::LineSearchFailed => "line_search_failed",
            Self::FactorisationFailed => "factorisation_failed",
            Self::Diverged => "diverged",
            Self::Interrupted => "interrupted",
        }
    }
}

/// Result of one static solve. When `status` is not `Converged`, `positions` is the last iterate
/// and must not be used as a sheet shape.
#[derive(Debug, Clone)]
pub struct SolveReport {
    pub status: SolveStatus,
    /// Newton iterations over all load steps.
    pub iterations: usize,
    /// Solver stages run: membrane-continuation stages, the warm-start Newton run and any gravity
    /// load steps.
    pub load_steps: usize,
    /// Largest residual force on a free vertex, N.
    pub residual_n: f64,
    /// The residual tolerance that was applied, N.
    pub tolerance_n: f64,
    pub energies: Energies,
    /// One per fixed set, in input order.
    pub reactions: Vec<Reaction>,
    /// Vertex positions, m.
    pub positions: Vec<Point3>,
    /// Wall time of the solve, s.
    pub seconds: f64,
}

impl SolveReport {
    pub fn converged(&self) -> bool {
        self.status == SolveStatus::Converged
    }
}

//! layup-planner: a simulation-based grasp planner for robotic composite sheet layup.
//!
//! Map of the crate (see ARCHITECTURE.md for the long form):
//! - [`geometry`]: ply outlines and meshes in flat (u, v) coordinates, the constrained-Delaunay mesher.
//! - [`shell`]: the thin-shell FEM (membrane, bending, gravity, Newton solver) — pure numerics.
//! - [`input`]: wire formats (JSON scenarios) parsed and validated into domain types; errors name fields.
//! - [`cli`]: the `layup` subcommands, thin wrappers that read files and print JSON.
//!
//! Data flows one way: input → domain types → numerical core → report → output. The core
//! (`geometry`, `shell`) does no I/O.

// Index loops over vertices and DOFs read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

pub mod catalog;
pub mod cli;
pub mod constraints;
pub mod geometry;
pub mod input;
pub mod monitor;
pub mod part;
pub mod planner;
pub mod robot;
pub mod service;
pub mod shell;

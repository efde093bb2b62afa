//! Sheet geometry in ply coordinates (u, v) in metres: polygons, the ply triangle mesh and its mesher.

pub mod mesh;
pub mod obj;
pub mod ply_mesher;
pub mod polygon;

pub use mesh::{EdgeTopology, PlyMesh};
pub use ply_mesher::{MeshError, MeshOptions, mesh_ply};
pub use polygon::{Polygon, PolygonError};

/// A point in the flat ply's (u, v) coordinates, metres.
pub type Point2 = nalgebra::Vector2<f64>;
/// A point or vector in the cell frame (x, y, z), metres, z up.
pub type Point3 = nalgebra::Vector3<f64>;

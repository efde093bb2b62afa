//! Geometry: the flat ply in (u, v) metres (polygons, mesh, mesher), the mold in the cell frame
//! (import, validation), the draping map, zones and the spatial queries between sheet and mold.

pub mod draping_map;
pub mod fishnet;
pub mod mesh;
pub mod mold;
pub mod mold_import;
pub mod mold_orient;
pub mod mold_query;
pub mod obj;
pub mod ply_mesher;
pub mod polygon;
pub mod self_collision;
pub mod simplify;
pub mod surface;
pub mod zones;

pub use draping_map::{DrapingMap, DrapingSource, drape_ply};
pub use fishnet::{DrapeError, Fishnet, FishnetParams};
pub use mesh::{EdgeTopology, PlyMesh};
pub use mold::{Mold, MoldError, MoldLimits};
pub use mold_import::{
    LengthUnit, MeshFileError, MeshFormat, read_mold, read_ply_points, to_stl_binary,
};
pub use mold_query::{Closest, MoldContact, MoldQuery};
pub use ply_mesher::{MeshError, MeshOptions, mesh_ply};
pub use polygon::{Polygon, PolygonError};
pub use self_collision::{SelfContact, self_contact};
pub use zones::{Zone, ZoneAssignment, ZoneError, assign_vertices, validate_zones};

/// A point in the flat ply's (u, v) coordinates, metres.
pub type Point2 = nalgebra::Vector2<f64>;
/// A point or vector in the cell frame (x, y, z), metres, z up.
pub type Point3 = nalgebra::Vector3<f64>;

//! A part to lay up, assembled from validated pieces: mold, ply mesh, material, zones, draping
//! map; the grasp of a sheet boundary point; the supports of a stage state S(α¹, α², i).

mod boundary;
mod grasp;
mod layup_part;
mod settle;
mod stage;

pub use boundary::{BoundaryLoop, BoundaryPoint};
pub use grasp::{Grasp, grasp_frame_pose, jaw_vertices};
pub use layup_part::{Part, PartError, PartOptions};
pub use settle::{SettleParams, Settled, settle, with_tack_of};
pub use stage::{StageError, StageSupports, stage_supports};

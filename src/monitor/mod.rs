//! Execution monitoring (SPEC §6, paper §V): the point-cloud pipeline, the observed sheet, its
//! constraint values, and the intervention decision — continue, correct (validated by
//! re-simulation), or halt. Pure: plain data in, a decision out.

pub mod cloud;
pub mod cloud_file;
pub mod correction_move;
pub mod decision;
pub mod experiment;
pub mod held;
pub mod material_fit;
pub mod measure;
pub mod mold_band;
pub mod restore;
pub mod sensor_sim;
pub mod session;
pub mod session_state;
pub mod shape;
pub mod voxel;

pub use cloud::{CloudError, CloudParams, CloudStats, SensorCloud, decode_xyz_f32, encode_xyz_f32};
pub use decision::{
    Band, Case, Intervention, MonitorParams, Observed, QuantityError, Reference, Resim,
};
pub use session::{MonitorSession, ObservationError, ObservationInput, Outcome, StageArchive};
pub use session_state::{RestoreError, SessionState};
pub use shape::{ObservedShape, ShapeParams};

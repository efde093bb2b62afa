//! Wire formats: JSON documents parsed and validated into domain types at the boundary. Every
//! error names the offending field with its JSON path.

pub mod error;
pub mod integral;
pub mod job;
pub mod scenario;

pub use error::InputError;
pub use job::{Job, JobDoc, MoldDoc, SearchDoc, mold_from_bytes, mold_inline};
pub use scenario::{Scenario, ScenarioDoc};

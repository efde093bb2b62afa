//! Wire formats: JSON documents parsed and validated into domain types at the boundary. Every
//! error names the offending field with its JSON path.

pub mod error;
pub mod scenario;

pub use error::InputError;
pub use scenario::{Scenario, ScenarioDoc};

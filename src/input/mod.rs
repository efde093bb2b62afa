//! Wire formats: JSON documents parsed and validated into domain types at the boundary.

//! The shipped example parts (in the spirit of the paper's Fig. 8), generated here so that their
//! STL molds and JOB files in `examples/parts/` can be rebuilt and checked:
//! (A) a long tool with a ramp and double curvature, 1.2 m × 0.5 m ply, 9 zones;
//! (B) a hat-section stringer, 1.0 m × 0.36 m ply, 6 zones laid across the profile;
//! (C) a dome 0.13 m high, 0.5 m × 0.4 m ply on one flank, 8 zones from the top downhill.

mod common;
mod part_a;
mod part_b;
mod part_c;

use crate::geometry::Mold;
use crate::input::JobDoc;

/// One example part: its mold and its job (which names the mold file `<name>.stl`).
pub struct ExamplePart {
    pub name: &'static str,
    pub mold: Mold,
    pub job: JobDoc,
}

/// All example parts, A, B, C.
pub fn example_parts() -> Vec<ExamplePart> {
    vec![part_a::part(), part_b::part(), part_c::part()]
}

//! Wavefront OBJ text for a deformed sheet: `v x y z` lines then 1-based `f a b c` lines.

use std::fmt::Write;

use super::Point3;

/// OBJ text for `vertices` (m) and `triangles`.
pub fn to_obj(vertices: &[Point3], triangles: &[[usize; 3]]) -> String {
    let mut s = String::with_capacity(vertices.len() * 40 + triangles.len() * 20);
    s.push_str("# layup-planner sheet, metres, cell frame (z up)\n");
    for v in vertices {
        let _ = writeln!(s, "v {:.9} {:.9} {:.9}", v.x, v.y, v.z);
    }
    for t in triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

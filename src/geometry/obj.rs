//! Wavefront OBJ text for a deformed sheet or a mold: `v x y z` lines then 1-based `f a b c`
//! lines.

use std::fmt::Write;

use super::Point3;

/// OBJ text for a sheet's `vertices` (m) and `triangles`.
pub fn to_obj(vertices: &[Point3], triangles: &[[usize; 3]]) -> String {
    to_obj_named("sheet", vertices, triangles)
}

/// OBJ text for `vertices` (m) and `triangles`, its comment line naming `what` it shows.
pub fn to_obj_named(what: &str, vertices: &[Point3], triangles: &[[usize; 3]]) -> String {
    let mut s = String::with_capacity(vertices.len() * 40 + triangles.len() * 20);
    let _ = writeln!(s, "# layup-planner {what}, metres, cell frame (z up)");
    for v in vertices {
        let _ = writeln!(s, "v {:.9} {:.9} {:.9}", v.x, v.y, v.z);
    }
    for t in triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

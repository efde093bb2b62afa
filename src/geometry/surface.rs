//! Generated tool surfaces: height fields z = f(x, y) on a rectangle, triangulated on a regular
//! grid with upward normals. The example molds and the tests build on these.

use super::Point3;
use super::mold::{Mold, MoldError, MoldLimits};

/// A height-field mold z = f(x, y) (m) over [x0, x1] × [y0, y1] (m) with nx × ny grid cells, each
/// split into two triangles along alternating diagonals; normals point up (+z).
pub fn height_field(
    f: impl Fn(f64, f64) -> f64,
    x: (f64, f64),
    y: (f64, f64),
    nx: usize,
    ny: usize,
) -> Result<Mold, MoldError> {
    let mut v = Vec::with_capacity((nx + 1) * (ny + 1));
    for j in 0..=ny {
        for i in 0..=nx {
            let xi = x.0 + (x.1 - x.0) * i as f64 / nx as f64;
            let yj = y.0 + (y.1 - y.0) * j as f64 / ny as f64;
            v.push(Point3::new(xi, yj, f(xi, yj)));
        }
    }
    let id = |i: usize, j: usize| j * (nx + 1) + i;
    let mut t = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            if (i + j) % 2 == 0 {
                t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            } else {
                t.push([id(i, j), id(i + 1, j), id(i, j + 1)]);
                t.push([id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
    }
    Mold::new(v, t, &MoldLimits::default())
}

//! The mold: a validated triangle mesh in the cell frame (metres, z up). It may be open (a tool
//! surface). A `Mold` that exists has finite coordinates, in-range indices, no degenerate and no
//! duplicate triangles, a plausible size and at most the configured number of triangles, and its
//! triangles are wound so that it faces out or up (`mold_orient`), whatever the file's winding.

use std::collections::HashMap;

use super::Point3;
use super::mold_orient::orient_outward;

/// Limits applied when a mold is built; every one is a setting.
#[derive(Clone, Debug, PartialEq)]
pub struct MoldLimits {
    /// Most triangles accepted. Default 2,000,000.
    pub max_triangles: usize,
    /// Largest bounding-box diagonal accepted (m). Default 50 m (a mold in mm read as m is caught).
    pub max_extent_m: f64,
    /// Smallest bounding-box diagonal accepted (m). Default 1 mm (a mold in m read as mm is caught).
    pub min_extent_m: f64,
    /// A triangle is degenerate when 2·area / (longest edge)² is below this. Default 1e-9.
    pub degenerate_ratio: f64,
}

impl Default for MoldLimits {
    fn default() -> Self {
        Self {
            max_triangles: 2_000_000,
            max_extent_m: 50.0,
            min_extent_m: 1e-3,
            degenerate_ratio: 1e-9,
        }
    }
}

/// A mold size for a message: four decimals in the range a mold has, else scientific.
fn size_text(extent_m: f64) -> String {
    if (1e-3..1e5).contains(&extent_m) {
        format!("{extent_m:.4}")
    } else {
        format!("{extent_m:.3e}")
    }
}

/// Why a mesh is not an acceptable mold.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MoldError {
    #[error("mold has no triangles")]
    Empty,
    #[error("mold has {count} triangles, more than the limit of {limit} (setting max_triangles)")]
    TooManyTriangles { count: usize, limit: usize },
    #[error("vertex {index}: coordinate is not finite")]
    NonFiniteVertex { index: usize },
    #[error("triangle {index}: vertex index {vertex} out of range (mold has {count} vertices)")]
    IndexOutOfRange {
        index: usize,
        vertex: usize,
        count: usize,
    },
    #[error("triangle {index}: degenerate (repeated vertex or zero area)")]
    Degenerate { index: usize },
    #[error("triangle {index}: duplicate of triangle {first}")]
    Duplicate { index: usize, first: usize },
    #[error(
        "mold size {} m is outside [{min_m} m, {max_m} m]; is the unit right (mm vs m)?",
        size_text(*extent_m)
    )]
    AbsurdSize {
        extent_m: f64,
        min_m: f64,
        max_m: f64,
    },
}

/// A validated mold surface.
#[derive(Clone, Debug, PartialEq)]
pub struct Mold {
    vertices: Vec<Point3>,
    triangles: Vec<[usize; 3]>,
    /// How many of the given triangles were flipped to orient the mold (`mold_orient`).
    reoriented: usize,
}

impl Mold {
    /// Validates and builds a mold. Vertices are welded first (bitwise-equal coordinates become one
    /// vertex), so triangle soups such as STL get shared topology; then the triangles are wound
    /// consistently, facing out (closed pieces) or up (open ones).
    pub fn new(
        vertices: Vec<Point3>,
        triangles: Vec<[usize; 3]>,
        limits: &MoldLimits,
    ) -> Result<Self, MoldError> {
        if triangles.is_empty() {
            return Err(MoldError::Empty);
        }
        if triangles.len() > limits.max_triangles {
            return Err(MoldError::TooManyTriangles {
                count: triangles.len(),
                limit: limits.max_triangles,
            });
        }
        if let Some(index) = vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(MoldError::NonFiniteVertex { index });
        }
        for (index, t) in triangles.iter().enumerate() {
            if let Some(&vertex) = t.iter().find(|&&v| v >= vertices.len()) {
                return Err(MoldError::IndexOutOfRange {
                    index,
                    vertex,
                    count: vertices.len(),
                });
            }
        }
        // Weld bitwise-equal vertices (−0.0 and 0.0 are the same point).
        let key = |p: &Point3| p.map(|c| if c == 0.0 { 0u64 } else { c.to_bits() });
        let mut first_of: HashMap<[u64; 3], usize> = HashMap::with_capacity(vertices.len());
        let mut remap = Vec::with_capacity(vertices.len());
        let mut welded: Vec<Point3> = Vec::with_capacity(vertices.len());
        for v in &vertices {
            let k = key(v);
            let k = [k.x, k.y, k.z];
            let id = *first_of.entry(k).or_insert_with(|| {
                welded.push(*v);
                welded.len() - 1
            });
            remap.push(id);
        }
        // Keep only vertices that triangles use, in first-use order.
        let mut used = vec![usize::MAX; welded.len()];
        let mut out_vertices = Vec::new();
        let mut out_triangles = Vec::with_capacity(triangles.len());
        for t in &triangles {
            let mut nt = [0; 3];
            for (k, &v) in t.iter().enumerate() {
                let w = remap[v];
                if used[w] == usize::MAX {
                    used[w] = out_vertices.len();
                    out_vertices.push(welded[w]);
                }
                nt[k] = used[w];
            }
            out_triangles.push(nt);
        }
        let (lo, hi) = bounds(&out_vertices);
        let span = hi - lo;
        // The diagonal overflows for coordinates near f64::MAX; the largest span still says how
        // big the mold is (and is itself infinite only when the span is).
        let extent_m = Some(span.norm())
            .filter(|e| e.is_finite())
            .unwrap_or_else(|| span.amax());
        if !(extent_m >= limits.min_extent_m && extent_m <= limits.max_extent_m) {
            return Err(MoldError::AbsurdSize {
                extent_m,
                min_m: limits.min_extent_m,
                max_m: limits.max_extent_m,
            });
        }
        let mut seen: HashMap<[usize; 3], usize> = HashMap::with_capacity(out_triangles.len());
        for (index, t) in out_triangles.iter().enumerate() {
            let [a, b, c] = t.map(|i| out_vertices[i]);
            let longest = (b - a)
                .norm_squared()
                .max((c - b).norm_squared())
                .max((a - c).norm_squared());
            let twice_area = (b - a).cross(&(c - a)).norm();
            if t[0] == t[1]
                || t[1] == t[2]
                || t[0] == t[2]
                || twice_area <= limits.degenerate_ratio * longest
            {
                return Err(MoldError::Degenerate { index });
            }
            let mut s = *t;
            s.sort_unstable();
            if let Some(&first) = seen.get(&s) {
                return Err(MoldError::Duplicate { index, first });
            }
            seen.insert(s, index);
        }
        let reoriented = orient_outward(&out_vertices, &mut out_triangles);
        Ok(Self {
            vertices: out_vertices,
            triangles: out_triangles,
            reoriented,
        })
    }

    pub fn vertices(&self) -> &[Point3] {
        &self.vertices
    }

    pub fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }

    /// How many triangles [`Mold::new`] flipped so that every piece of the mold is consistently
    /// wound and faces out (closed pieces) or up (open ones): the sheet lies on that side.
    pub fn reoriented_triangles(&self) -> usize {
        self.reoriented
    }

    /// Axis-aligned bounds (min, max) in metres.
    pub fn bounds(&self) -> (Point3, Point3) {
        bounds(&self.vertices)
    }

    /// Total surface area (m²).
    pub fn area_m2(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i]);
                0.5 * (b - a).cross(&(c - a)).norm()
            })
            .sum()
    }
}

fn bounds(points: &[Point3]) -> (Point3, Point3) {
    let mut lo = Point3::repeat(f64::INFINITY);
    let mut hi = Point3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

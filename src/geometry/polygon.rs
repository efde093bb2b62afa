//! Simple polygons in the ply's (u, v) plane (metres): validation, orientation, point location.

use super::Point2;

/// Why a list of points is not a usable polygon.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolygonError {
    #[error("needs at least 3 points, got {0}")]
    TooFewPoints(usize),
    #[error("point {0} is not finite")]
    NonFinite(usize),
    #[error("points {0} and {1} coincide")]
    DuplicatePoint(usize, usize),
    #[error("the polygon has zero area (degenerate)")]
    ZeroArea,
    #[error("edge {0} crosses edge {1} (self-intersecting outline)")]
    SelfIntersecting(usize, usize),
    #[error("too many points ({0}, limit {1})")]
    TooManyPoints(usize, usize),
}

/// A simple (non-self-intersecting) polygon with positive area, stored counter-clockwise.
/// Coordinates are metres in the ply plane.
#[derive(Debug, Clone, PartialEq)]
pub struct Polygon {
    points: Vec<Point2>,
}

/// Upper bound on polygon vertices; the simplicity check is quadratic in this.
pub const MAX_POLYGON_POINTS: usize = 20_000;

impl Polygon {
    /// Validates `points` (finite, ≥ 3, no repeated point, non-zero area, not self-intersecting) and
    /// orients them counter-clockwise. A closing point equal to the first is dropped.
    pub fn new(mut points: Vec<Point2>) -> Result<Self, PolygonError> {
        if points.len() > 3 && points.first() == points.last() {
            points.pop();
        }
        if points.len() < 3 {
            return Err(PolygonError::TooFewPoints(points.len()));
        }
        if points.len() > MAX_POLYGON_POINTS {
            return Err(PolygonError::TooManyPoints(
                points.len(),
                MAX_POLYGON_POINTS,
            ));
        }
        if let Some(i) = points
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(PolygonError::NonFinite(i));
        }
        let scale = bbox_diagonal(&points);
        let tol = 1e-12 * scale.max(f64::MIN_POSITIVE);
        for i in 0..points.len() {
            let j = (i + 1) % points.len();
            if (points[i] - points[j]).norm() <= tol {
                return Err(PolygonError::DuplicatePoint(i, j));
            }
        }
        check_simple(&points)?;
        let area = signed_area(&points);
        if area.abs() <= 1e-12 * scale * scale {
            return Err(PolygonError::ZeroArea);
        }
        if area < 0.0 {
            points.reverse();
        }
        Ok(Self { points })
    }

    /// The axis-aligned rectangle [u0, u1] × [v0, v1], m (u0 < u1, v0 < v1).
    pub fn rectangle(u0: f64, v0: f64, u1: f64, v1: f64) -> Result<Self, PolygonError> {
        Self::new(vec![
            Point2::new(u0, v0),
            Point2::new(u1, v0),
            Point2::new(u1, v1),
            Point2::new(u0, v1),
        ])
    }

    /// The vertices, counter-clockwise.
    pub fn points(&self) -> &[Point2] {
        &self.points
    }

    /// Edge `i` from point `i` to point `i + 1` (wrapping).
    pub fn edge(&self, i: usize) -> (Point2, Point2) {
        let n = self.points.len();
        (self.points[i], self.points[(i + 1) % n])
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Area, m².
    pub fn area(&self) -> f64 {
        signed_area(&self.points)
    }

    /// Perimeter, m.
    pub fn perimeter(&self) -> f64 {
        (0..self.len())
            .map(|i| {
                let (a, b) = self.edge(i);
                (b - a).norm()
            })
            .sum()
    }

    /// Axis-aligned bounds `(min, max)`, m.
    pub fn bounds(&self) -> (Point2, Point2) {
        bounds(&self.points)
    }

    /// Length of the bounding-box diagonal, m: the length scale for tolerances.
    pub fn size(&self) -> f64 {
        bbox_diagonal(&self.points)
    }

    /// Distance from `p` to the polygon's boundary, m.
    pub fn boundary_distance(&self, p: Point2) -> f64 {
        (0..self.len())
            .map(|i| {
                let (a, b) = self.edge(i);
                segment_distance(p, a, b)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether `p` lies inside, or within `tol` metres of the boundary.
    pub fn contains(&self, p: Point2, tol: f64) -> bool {
        self.winding_inside(p) || self.boundary_distance(p) <= tol
    }

    /// Strict inside test (crossing rule); points exactly on the boundary may go either way.
    pub fn winding_inside(&self, p: Point2) -> bool {
        let mut inside = false;
        let n = self.points.len();
        let mut j = n - 1;
        for i in 0..n {
            let (a, b) = (self.points[i], self.points[j]);
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
                if p.x < x {
                    inside = !inside;
                }
            }
            j = i;
        }
        inside
    }
}

/// Signed area (positive when counter-clockwise), m².
pub fn signed_area(points: &[Point2]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        * 0.5
}

fn bounds(points: &[Point2]) -> (Point2, Point2) {
    let mut lo = Point2::repeat(f64::INFINITY);
    let mut hi = Point2::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

fn bbox_diagonal(points: &[Point2]) -> f64 {
    let (lo, hi) = bounds(points);
    (hi - lo).norm()
}

/// Distance from `p` to the segment `a`–`b`, m.
pub fn segment_distance(p: Point2, a: Point2, b: Point2) -> f64 {
    let d = b - a;
    let len2 = d.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm()
}

fn orient(a: Point2, b: Point2, c: Point2) -> f64 {
    (b - a).perp(&(c - a))
}

/// Whether closed segments `p1p2` and `q1q2` share any point.
pub fn segments_intersect(p1: Point2, p2: Point2, q1: Point2, q2: Point2) -> bool {
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |a: Point2, b: Point2, p: Point2, d: f64| {
        d == 0.0
            && p.x >= a.x.min(b.x)
            && p.x <= a.x.max(b.x)
            && p.y >= a.y.min(b.y)
            && p.y <= a.y.max(b.y)
    };
    on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4)
}

/// Intersection parameters `(t, s)` of segments `a + t(b-a)` and `c + s(d-c)` when they cross at a
/// single point, both in [0, 1].
pub fn segment_intersection(a: Point2, b: Point2, c: Point2, d: Point2) -> Option<(f64, f64)> {
    let r = b - a;
    let s = d - c;
    let denom = r.perp(&s);
    if denom.abs() <= 1e-300 {
        return None;
    }
    let t = (c - a).perp(&s) / denom;
    let u = (c - a).perp(&r) / denom;
    if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
        Some((t, u))
    } else {
        None
    }
}

fn check_simple(points: &[Point2]) -> Result<(), PolygonError> {
    let n = points.len();
    // Sort edges by min x so that only overlapping x-ranges are compared (sweep).
    let mut order: Vec<usize> = (0..n).collect();
    let lo = |i: usize| points[i].x.min(points[(i + 1) % n].x);
    let hi = |i: usize| points[i].x.max(points[(i + 1) % n].x);
    order.sort_by(|&a, &b| lo(a).total_cmp(&lo(b)));
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            if lo(j) > hi(i) {
                break;
            }
            let adjacent = (i + 1) % n == j || (j + 1) % n == i;
            let (p1, p2) = (points[i], points[(i + 1) % n]);
            let (q1, q2) = (points[j], points[(j + 1) % n]);
            if adjacent {
                // Adjacent edges share one endpoint; they must not fold back onto each other.
                let (shared, a, b) = if (i + 1) % n == j {
                    (p2, p1, q2)
                } else {
                    (p1, p2, q1)
                };
                let (u, w) = (a - shared, b - shared);
                if u.perp(&w).abs() <= 1e-14 * u.norm() * w.norm() && u.dot(&w) > 0.0 {
                    return Err(PolygonError::SelfIntersecting(i.min(j), i.max(j)));
                }
                continue;
            }
            if segments_intersect(p1, p2, q1, q2) {
                return Err(PolygonError::SelfIntersecting(i.min(j), i.max(j)));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point2 {
        Point2::new(x, y)
    }

    #[test]
    fn square_is_valid_and_oriented_ccw() {
        let poly = Polygon::new(vec![p(0., 0.), p(0., 1.), p(1., 1.), p(1., 0.)]).unwrap();
        assert!((poly.area() - 1.0).abs() < 1e-15);
        assert!(poly.contains(p(0.5, 0.5), 0.0));
        assert!(poly.contains(p(1.0, 0.5), 1e-12));
        assert!(!poly.contains(p(1.1, 0.5), 1e-12));
        assert!((poly.perimeter() - 4.0).abs() < 1e-15);
    }

    #[test]
    fn bow_tie_is_rejected() {
        let e = Polygon::new(vec![p(0., 0.), p(1., 1.), p(1., 0.), p(0., 1.)]).unwrap_err();
        assert!(matches!(e, PolygonError::SelfIntersecting(_, _)), "{e:?}");
    }

    #[test]
    fn degenerate_inputs_are_rejected() {
        assert_eq!(
            Polygon::new(vec![]).unwrap_err(),
            PolygonError::TooFewPoints(0)
        );
        assert!(matches!(
            Polygon::new(vec![p(0., 0.), p(1., 0.), p(2., 0.)]).unwrap_err(),
            PolygonError::ZeroArea | PolygonError::SelfIntersecting(..)
        ));
        assert_eq!(
            Polygon::new(vec![p(0., 0.), p(1., 0.), p(0.5, 1e-13)]).unwrap_err(),
            PolygonError::ZeroArea
        );
        assert_eq!(
            Polygon::new(vec![p(0., 0.), p(f64::NAN, 0.), p(0., 1.)]).unwrap_err(),
            PolygonError::NonFinite(1)
        );
        assert!(matches!(
            Polygon::new(vec![p(0., 0.), p(1., 0.), p(1., 0.), p(0., 1.)]).unwrap_err(),
            PolygonError::DuplicatePoint(1, 2)
        ));
    }
}

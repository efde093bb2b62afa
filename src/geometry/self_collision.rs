//! Sheet self-collision (constraint 3): the smallest distance between two sheet triangles that
//! share no vertex, found through a bounding-volume hierarchy over the sheet's triangles.

use parry3d_f64::math::Pose as PPose;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query;
use parry3d_f64::shape::Triangle;

use super::Point3;
use super::mold_query::{aabb_of, pv};

/// The closest pair of non-adjacent sheet triangles within the search radius.
#[derive(Clone, Debug, PartialEq)]
pub struct SelfContact {
    /// Smallest distance (m) between two triangles that share no vertex, or `search_radius_m` when
    /// no pair comes that close (the value is then a lower bound). 0 when two intersect.
    pub min_distance_m: f64,
    /// The pair at that distance.
    pub pair: Option<(usize, usize)>,
}

/// Smallest distance between non-adjacent triangles of the sheet at `positions`, looking only at
/// pairs whose bounding boxes come within `search_radius_m` (m) of each other.
pub fn self_contact(
    positions: &[Point3],
    triangles: &[[usize; 3]],
    search_radius_m: f64,
) -> SelfContact {
    let half = 0.5 * search_radius_m;
    let boxes: Vec<_> = triangles
        .iter()
        .map(|t| aabb_of(&t.map(|i| positions[i]), half))
        .collect();
    let mut out = SelfContact {
        min_distance_m: search_radius_m,
        pair: None,
    };
    if boxes.len() < 2 {
        return out;
    }
    let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes);
    for (a, b) in bvh.leaf_pairs(&bvh, |x, y| x.intersects(y)) {
        let (a, b) = (a as usize, b as usize);
        if a >= b || triangles[a].iter().any(|v| triangles[b].contains(v)) {
            continue;
        }
        let ta = triangles[a].map(|i| pv(&positions[i]));
        let tb = triangles[b].map(|i| pv(&positions[i]));
        let d = query::distance(
            &PPose::IDENTITY,
            &Triangle::new(ta[0], ta[1], ta[2]),
            &PPose::IDENTITY,
            &Triangle::new(tb[0], tb[1], tb[2]),
        )
        .map(|r| r.distance)
        .unwrap_or(f64::INFINITY);
        if d < out.min_distance_m {
            out.min_distance_m = d;
            out.pair = Some((a, b));
        }
    }
    out
}

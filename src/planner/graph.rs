//! The layered time graph (paper §IV-C): one layer per stage, each node followed by its impedance
//! node i' (the TCPs displaced by δ towards the drape line); edges only between adjacent layers,
//! costing the transition time; a pseudo source and sink at zero cost. The shortest path over this
//! DAG is found exactly by dynamic programming in layer order (equivalent to Dijkstra here), ties
//! broken towards the lowest node index so the same job always gives the same plan.

use crate::geometry::Point3;

/// What the edge costs need of a node.
#[derive(Clone, Debug, PartialEq)]
pub struct GraphNode {
    /// Grasp arc length per robot (m).
    pub s_m: Vec<f64>,
    /// TCP position per robot at the node (m).
    pub tcp: Vec<Point3>,
    /// TCP position per robot in the impedance layer i' (m).
    pub tcp_after: Vec<Point3>,
    /// Unit TCP x axis (along the grasped edge) per robot.
    pub edge_dir: Vec<Point3>,
}

/// Time (s) to go from node `a` (leaving from its impedance layer) to node `b`: each robot moves
/// along the ply edge when its grasp point changes (plus `regrasp_s`), then straight to the next
/// pose, at `speed` (m/s); robots move together, so the edge costs the slowest robot's time.
/// `perimeter` (m) wraps arc-length differences around the closed outline.
pub fn transition_time_s(
    a: &GraphNode,
    b: &GraphNode,
    speed: f64,
    regrasp_s: f64,
    perimeter: f64,
) -> f64 {
    let mut worst: f64 = 0.0;
    for r in 0..a.tcp.len() {
        let ds = arc_step_m(a.s_m[r], b.s_m[r], perimeter);
        let (mut t, mut from) = (0.0, a.tcp_after[r]);
        if ds.abs() > 1e-9 {
            t += ds.abs() / speed + regrasp_s;
            from += a.edge_dir[r] * ds;
        }
        t += (b.tcp[r] - from).norm() / speed;
        worst = worst.max(t);
    }
    worst
}

/// The arc length (m) a grasp point moves along the outline from `a_m` to `b_m`, the shorter
/// way round a closed outline of `perimeter` m (0: an open one), signed counter-clockwise.
pub fn arc_step_m(a_m: f64, b_m: f64, perimeter: f64) -> f64 {
    let mut ds = b_m - a_m;
    if perimeter > 0.0 {
        ds = ds.rem_euclid(perimeter);
        if ds > 0.5 * perimeter {
            ds -= perimeter;
        }
    }
    ds
}

/// Exact shortest source→sink path through `layers` (every layer non-empty) with edge costs
/// `cost(layer, i, j)` from node i of `layer` to node j of `layer + 1`. Returns the total cost and
/// the chosen node index per layer; `None` when a layer is empty or every path has an infinite
/// cost (an edge that cannot be taken costs `f64::INFINITY`).
pub fn layered_shortest_path(
    sizes: &[usize],
    cost: &dyn Fn(usize, usize, usize) -> f64,
) -> Option<(f64, Vec<usize>)> {
    if sizes.is_empty() || sizes.contains(&0) {
        return None;
    }
    let n = sizes.len();
    let mut dist: Vec<Vec<f64>> = vec![vec![0.0; sizes[0]]];
    let mut pred: Vec<Vec<usize>> = vec![vec![usize::MAX; sizes[0]]];
    for l in 1..n {
        let mut d = vec![f64::INFINITY; sizes[l]];
        let mut p = vec![usize::MAX; sizes[l]];
        for j in 0..sizes[l] {
            for i in 0..sizes[l - 1] {
                let c = dist[l - 1][i] + cost(l - 1, i, j);
                if c < d[j] {
                    d[j] = c;
                    p[j] = i;
                }
            }
        }
        dist.push(d);
        pred.push(p);
    }
    let (mut best, mut end) = (f64::INFINITY, 0);
    for (j, &d) in dist[n - 1].iter().enumerate() {
        if d < best {
            best = d;
            end = j;
        }
    }
    if !best.is_finite() {
        return None;
    }
    let mut path = vec![end; n];
    for l in (1..n).rev() {
        path[l - 1] = pred[l][path[l]];
    }
    Some((best, path))
}

/// Reference: enumerate every path (for tests on small graphs). Ties go to the lexicographically
/// smallest index sequence, as in [`layered_shortest_path`]; `None` as there too.
pub fn brute_force_shortest(
    sizes: &[usize],
    cost: &dyn Fn(usize, usize, usize) -> f64,
) -> Option<(f64, Vec<usize>)> {
    if sizes.is_empty() || sizes.contains(&0) {
        return None;
    }
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut idx = vec![0usize; sizes.len()];
    loop {
        let c: f64 = (1..sizes.len())
            .map(|l| cost(l - 1, idx[l - 1], idx[l]))
            .sum();
        if best.as_ref().is_none_or(|(b, _)| c < *b) {
            best = Some((c, idx.clone()));
        }
        // Next index tuple (lexicographic).
        let mut l = sizes.len();
        loop {
            if l == 0 {
                return best.filter(|(c, _)| c.is_finite());
            }
            l -= 1;
            idx[l] += 1;
            if idx[l] < sizes[l] {
                break;
            }
            idx[l] = 0;
        }
    }
}

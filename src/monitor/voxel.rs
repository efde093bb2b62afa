//! Voxel downsampling of large clouds (SPEC §6): the centroid of the points in each cubic voxel.
//!
//! A hash map keyed by voxel touches a random cache line per point, which for ~10⁶ points and
//! ~10⁵ voxels costs more than everything else the monitor does. Instead the points are bucketed
//! into blocks of B³ voxels (B = 16 or 32) by a counting sort over a dense block grid of the
//! workspace, then each block's voxels are summed in a small dense array that stays in cache.
//! The order of the output is fixed by the input (blocks in grid order, voxels in first-touch
//! order), so the same clouds give the same centroids to the last bit.
//!
//! Workspaces too large for a dense block grid (more than 2²⁰ blocks of 32³ voxels: over ~16 m a
//! side at 5 mm) fall back to a hash map per thread.

use std::collections::HashMap;

use rayon::prelude::*;

use super::cloud::SensorCloud;
use crate::geometry::Point3;

/// Most blocks in the dense grid.
const MAX_BLOCKS: u64 = 1 << 20;
/// Points per parallel chunk.
const CHUNK: usize = 65_536;

/// Voxel centroids and the counts of points dropped on the way.
#[derive(Debug, Default)]
pub struct Voxels {
    /// (packed voxel key, centroid in the cell frame, m).
    pub cells: Vec<(u64, Point3)>,
    /// Points with a NaN or infinite coordinate.
    pub non_finite: usize,
    /// Points outside the workspace box.
    pub outside: usize,
}

/// The integer voxel of `p` for voxels of edge `cell` (m).
pub fn voxel_of(p: &Point3, cell: f64) -> (i64, i64, i64) {
    (floor(p.x / cell), floor(p.y / cell), floor(p.z / cell))
}

/// ⌊x⌋ for finite x within ±2⁶³ (saturating beyond), without the libm call that `f64::floor`
/// is on baseline x86-64.
#[inline]
fn floor(x: f64) -> i64 {
    let t = x as i64;
    t - i64::from((t as f64) > x)
}

/// A voxel packed into 21 bits per axis (±1 million cells: ±5 km at 5 mm).
pub fn pack(k: (i64, i64, i64)) -> u64 {
    let b = |c: i64| (c.clamp(-(1 << 20), (1 << 20) - 1) + (1 << 20)) as u64;
    (b(k.0) << 42) | (b(k.1) << 21) | b(k.2)
}

/// Every cloud's points taken to the cell frame, cropped to the box `lo`–`hi` (m) and reduced
/// to the centroids of voxels of edge `voxel_m`.
pub fn voxel_centroids(clouds: &[SensorCloud], lo: &Point3, hi: &Point3, voxel_m: f64) -> Voxels {
    let vlo = voxel_of(lo, voxel_m);
    let vhi = voxel_of(hi, voxel_m);
    let span = [vhi.0 - vlo.0 + 1, vhi.1 - vlo.1 + 1, vhi.2 - vlo.2 + 1];
    let grid = |shift: u32| -> Option<[u64; 3]> {
        let n = span.map(|s| ((s.max(1) as u64) + (1 << shift) - 1) >> shift);
        (n[0].saturating_mul(n[1]).saturating_mul(n[2]) <= MAX_BLOCKS).then_some(n)
    };
    match grid(4).map(|n| (4, n)).or_else(|| grid(5).map(|n| (5, n))) {
        Some((shift, n)) => blocked(clouds, lo, hi, voxel_m, vlo, shift, n),
        None => hashed(clouds, lo, hi, voxel_m),
    }
}

/// A point that survived the crop: its block, its voxel inside the block, and its coordinates
/// relative to the box corner (f32 keeps 0.2 µm over 3 m).
#[derive(Clone, Copy)]
struct Rec {
    block: u32,
    local: u16,
    p: [f32; 3],
}

/// Transforms, drops non-finite points and crops, chunk by chunk in parallel; `f` maps a
/// surviving cell-frame point to what is kept of it and `finish` a chunk's kept points to its
/// result (while they are still in cache).
fn survivors<T, U: Send>(
    clouds: &[SensorCloud],
    lo: &Point3,
    hi: &Point3,
    f: impl Fn(&Point3) -> T + Sync,
    finish: impl Fn(Vec<T>) -> U + Sync,
) -> (Vec<U>, usize, usize) {
    let chunks: Vec<(U, usize, usize)> = clouds
        .par_iter()
        .flat_map(|c| {
            c.points
                .par_chunks(CHUNK)
                .map(move |chunk| (c.sensor_to_cell, chunk))
        })
        .map(|(pose, chunk)| {
            let r = pose.rotation.matrix();
            let t = pose.translation;
            let mut out = Vec::with_capacity(chunk.len());
            let (mut non_finite, mut outside) = (0, 0);
            for q in chunk {
                if !q.iter().all(|x| x.is_finite()) {
                    non_finite += 1;
                    continue;
                }
                let p = r * Point3::new(q[0] as f64, q[1] as f64, q[2] as f64) + t;
                if (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k]) {
                    outside += 1;
                    continue;
                }
                out.push(f(&p));
            }
            (finish(out), non_finite, outside)
        })
        .collect();
    let non_finite = chunks.iter().map(|c| c.1).sum();
    let outside = chunks.iter().map(|c| c.2).sum();
    (
        chunks.into_iter().map(|c| c.0).collect(),
        non_finite,
        outside,
    )
}

/// One chunk's surviving points sorted by block: `(local voxel, point)` and the run of each
/// block in it.
struct Sorted {
    points: Vec<(u16, [f32; 3])>,
    runs: Vec<(u32, u32, u32)>,
}

/// Sorts one chunk's records by block (counting sort over the few blocks a chunk touches).
fn sort_chunk(recs: Vec<Rec>) -> Sorted {
    let mut slot: FastMap<u32, u32> = FastMap::default();
    let mut counts: Vec<(u32, u32)> = Vec::new();
    // Neighbouring points of a depth image mostly share a block: look the map up on a change.
    let mut last = (u32::MAX, 0u32);
    let slots: Vec<u32> = recs
        .iter()
        .map(|r| {
            if r.block != last.0 {
                let i = *slot.entry(r.block).or_insert_with(|| {
                    counts.push((r.block, 0));
                    counts.len() as u32 - 1
                });
                last = (r.block, i);
            }
            counts[last.1 as usize].1 += 1;
            last.1
        })
        .collect();
    // Runs in block order, each run in input order.
    let mut order: Vec<usize> = (0..counts.len()).collect();
    order.sort_unstable_by_key(|&i| counts[i].0);
    let mut start = vec![0u32; counts.len()];
    let mut runs = Vec::with_capacity(counts.len());
    let mut at = 0u32;
    for &i in &order {
        start[i] = at;
        runs.push((counts[i].0, at, at + counts[i].1));
        at += counts[i].1;
    }
    let mut points = vec![(0u16, [0f32; 3]); recs.len()];
    for (r, &i) in recs.iter().zip(&slots) {
        let at = &mut start[i as usize];
        points[*at as usize] = (r.local, r.p);
        *at += 1;
    }
    Sorted { points, runs }
}

fn blocked(
    clouds: &[SensorCloud],
    lo: &Point3,
    hi: &Point3,
    voxel_m: f64,
    vlo: (i64, i64, i64),
    shift: u32,
    n: [u64; 3],
) -> Voxels {
    let side = 1usize << shift;
    let mask = (side - 1) as i64;
    let to_rec = |p: &Point3| {
        let k = voxel_of(p, voxel_m);
        // Inside the box every offset is ≥ 0 and within the grid (clamped against round-off).
        let o = [
            (k.0 - vlo.0).max(0),
            (k.1 - vlo.1).max(0),
            (k.2 - vlo.2).max(0),
        ];
        let b = o.map(|c| (c >> shift) as u64);
        let block =
            ((b[0].min(n[0] - 1) * n[1] + b[1].min(n[1] - 1)) * n[2] + b[2].min(n[2] - 1)) as u32;
        let local =
            (((o[0] & mask) << (2 * shift)) | ((o[1] & mask) << shift) | (o[2] & mask)) as u16;
        Rec {
            block,
            local,
            p: [
                (p.x - lo.x) as f32,
                (p.y - lo.y) as f32,
                (p.z - lo.z) as f32,
            ],
        }
    };
    let (sorted, non_finite, outside) = survivors(clouds, lo, hi, to_rec, sort_chunk);
    // Every block's runs, in chunk order (the input order).
    let mut runs: Vec<(u32, usize, u32, u32)> = sorted
        .iter()
        .enumerate()
        .flat_map(|(c, s)| s.runs.iter().map(move |&(b, from, to)| (b, c, from, to)))
        .collect();
    runs.sort_unstable_by_key(|r| (r.0, r.1));
    let mut blocks: Vec<&[(u32, usize, u32, u32)]> = Vec::new();
    let mut i = 0;
    while i < runs.len() {
        let j = i + runs[i..].iter().take_while(|r| r.0 == runs[i].0).count();
        blocks.push(&runs[i..j]);
        i = j;
    }
    let origin = [vlo.0, vlo.1, vlo.2];
    let cells: Vec<(u64, Point3)> = blocks
        .par_iter()
        .map_init(
            || (vec![([0f64; 3], 0u32); side * side * side], Vec::new()),
            |(acc, touched): &mut (Vec<([f64; 3], u32)>, Vec<u16>), block| {
                let b = block[0].0 as u64;
                let b3 = [b / (n[1] * n[2]), (b / n[2]) % n[1], b % n[2]];
                for &(_, c, from, to) in block.iter() {
                    for (local, p) in &sorted[c].points[from as usize..to as usize] {
                        let e = &mut acc[*local as usize];
                        if e.1 == 0 {
                            touched.push(*local);
                        }
                        for k in 0..3 {
                            e.0[k] += p[k] as f64;
                        }
                        e.1 += 1;
                    }
                }
                let out: Vec<(u64, Point3)> = touched
                    .iter()
                    .map(|&l| {
                        let e = &mut acc[l as usize];
                        let m = e.1 as f64;
                        let c =
                            Point3::new(e.0[0] / m + lo.x, e.0[1] / m + lo.y, e.0[2] / m + lo.z);
                        *e = ([0.0; 3], 0);
                        let l = l as i64;
                        let v = [l >> (2 * shift), (l >> shift) & mask, l & mask];
                        let key = pack((
                            origin[0] + ((b3[0] as i64) << shift) + v[0],
                            origin[1] + ((b3[1] as i64) << shift) + v[1],
                            origin[2] + ((b3[2] as i64) << shift) + v[2],
                        ));
                        (key, c)
                    })
                    .collect();
                touched.clear();
                out
            },
        )
        .flatten_iter()
        .collect();
    Voxels {
        cells,
        non_finite,
        outside,
    }
}

type FastMap<K, V> = HashMap<K, V, foldhash::fast::FixedState>;

/// The fallback for huge workspaces: a voxel map per chunk, merged, sorted by key.
fn hashed(clouds: &[SensorCloud], lo: &Point3, hi: &Point3, voxel_m: f64) -> Voxels {
    let (chunks, non_finite, outside) = survivors(clouds, lo, hi, |p| *p, |c| c);
    let mut map: FastMap<u64, (Point3, usize)> = FastMap::default();
    for p in chunks.iter().flatten() {
        let e = map
            .entry(pack(voxel_of(p, voxel_m)))
            .or_insert((Point3::zeros(), 0));
        e.0 += p;
        e.1 += 1;
    }
    let mut cells: Vec<(u64, Point3)> = map
        .into_iter()
        .map(|(k, (s, n))| (k, s / n as f64))
        .collect();
    cells.sort_unstable_by_key(|c| c.0);
    Voxels {
        cells,
        non_finite,
        outside,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Pose;

    fn lcg(s: &mut u64) -> f64 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The reference: a plain map from voxel to (sum, count) over the cell-frame points.
    fn brute(points: &[Point3], lo: &Point3, hi: &Point3, v: f64) -> Vec<(u64, Point3, usize)> {
        let mut m: std::collections::BTreeMap<u64, (Point3, usize)> = Default::default();
        for p in points {
            if (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k]) {
                continue;
            }
            let e = m
                .entry(pack(voxel_of(p, v)))
                .or_insert((Point3::zeros(), 0));
            e.0 += p;
            e.1 += 1;
        }
        m.into_iter()
            .map(|(k, (s, n))| (k, s / n as f64, n))
            .collect()
    }

    fn check(lo: Point3, hi: Point3, spread: f64) {
        let mut s = 5u64;
        let pose = Pose::from_matrix(
            nalgebra::Vector3::new(0.3, -0.2, 1.1),
            *nalgebra::Rotation3::from_euler_angles(0.3, -0.5, 1.2).matrix(),
        );
        let raw: Vec<[f32; 3]> = (0..200_000)
            .map(|i| {
                if i % 997 == 0 {
                    [f32::NAN, 0.0, 0.0]
                } else {
                    [
                        ((lcg(&mut s) - 0.5) * spread) as f32,
                        ((lcg(&mut s) - 0.5) * spread) as f32,
                        ((lcg(&mut s) - 0.5) * spread * 0.2) as f32,
                    ]
                }
            })
            .collect();
        let cell: Vec<Point3> = raw
            .iter()
            .filter(|q| q[0].is_finite())
            .map(|q| pose.transform_point(&Point3::new(q[0] as f64, q[1] as f64, q[2] as f64)))
            .collect();
        let clouds = [SensorCloud {
            sensor_id: "a".into(),
            points: raw,
            sensor_to_cell: pose,
        }];
        let v = 0.005;
        let got = voxel_centroids(&clouds, &lo, &hi, v);
        let want = brute(&cell, &lo, &hi, v);
        assert_eq!(got.non_finite, 200_000usize.div_ceil(997));
        let inside: usize = want.iter().map(|w| w.2).sum();
        assert_eq!(got.outside, cell.len() - inside);
        let mut cells = got.cells.clone();
        cells.sort_by_key(|c| c.0);
        assert_eq!(cells.len(), want.len());
        for ((k, c), (wk, wc, _)) in cells.iter().zip(&want) {
            assert_eq!(k, wk);
            assert!((c - wc).norm() < 1e-6, "{c:?} vs {wc:?}");
        }
        // The same input gives the same output, order and bits.
        let again = voxel_centroids(&clouds, &lo, &hi, v);
        assert_eq!(again.cells, got.cells);
    }

    #[test]
    fn blocked_centroids_match_a_plain_voxel_map() {
        check(
            Point3::new(-1.0, -1.5, 0.0),
            Point3::new(1.5, 1.0, 2.0),
            3.0,
        );
    }

    #[test]
    fn a_huge_workspace_falls_back_to_the_map_and_agrees() {
        check(
            Point3::new(-400.0, -400.0, -400.0),
            Point3::new(400.0, 400.0, 400.0),
            3.0,
        );
    }
}

//! The point-cloud pipeline (SPEC §6): decode each sensor's packed float32 xyz, transform it to
//! the cell frame by the sensor's extrinsics, merge, drop non-finite points, crop to the
//! workspace, voxel-downsample, remove the points on the mold surface and on the robots, and
//! remove statistical outliers of what is left. What is left is the sheet off the mold. Limits
//! are parameters; bad clouds are errors.

use std::collections::HashMap;

use rayon::prelude::*;

use super::mold_band::MoldBandCache;
use super::voxel::{voxel_centroids, voxel_of};
use crate::geometry::{MoldQuery, Point3};
use crate::robot::{Capsule, Pose};

/// One sensor's cloud as received.
#[derive(Clone, Debug)]
pub struct SensorCloud {
    pub sensor_id: String,
    /// Points in the sensor frame (m).
    pub points: Vec<[f32; 3]>,
    /// Sensor frame → cell frame.
    pub sensor_to_cell: Pose,
}

/// Pipeline settings (lengths in m).
#[derive(Clone, Debug, PartialEq)]
pub struct CloudParams {
    /// Workspace box in the cell frame; points outside are dropped. Default: the mold's
    /// bounding box grown by `workspace_margin_m` sideways and `workspace_height_m` upwards.
    pub workspace: Option<(Point3, Point3)>,
    /// Default 0.5 m.
    pub workspace_margin_m: f64,
    /// Default 1.5 m.
    pub workspace_height_m: f64,
    /// Voxel edge of the downsampling grid (default 0.005 m).
    pub voxel_m: f64,
    /// Statistical outlier removal: neighbours per point (default 8) and the threshold in
    /// standard deviations of the mean neighbour distance (default 2.5).
    pub outlier_neighbours: usize,
    pub outlier_std: f64,
    /// Points within this distance of the mold surface are the mold (or sheet lying on it) and
    /// removed (default 0.01 m: about three noise σ of a depth sensor at 1.5 m).
    pub mold_band_m: f64,
    /// Most points accepted over all clouds of an observation (default 5,000,000).
    pub max_points: usize,
    /// Most sensors per observation (default 16).
    pub max_clouds: usize,
    /// Fewest points that must remain for the sheet to count as seen (default 30).
    pub min_points: usize,
}

impl Default for CloudParams {
    fn default() -> Self {
        Self {
            workspace: None,
            workspace_margin_m: 0.5,
            workspace_height_m: 1.5,
            voxel_m: 0.005,
            outlier_neighbours: 8,
            outlier_std: 2.5,
            mold_band_m: 0.01,
            max_points: 5_000_000,
            max_clouds: 16,
            min_points: 30,
        }
    }
}

/// Why a cloud was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CloudError {
    #[error("clouds: no point cloud given")]
    Empty,
    #[error("clouds: {got} clouds, at most {max}")]
    TooManyClouds { got: usize, max: usize },
    #[error(
        "clouds[{index}].xyz_f32: {bytes} bytes is not a whole number of xyz float32 points (12 bytes each)"
    )]
    Ragged { index: usize, bytes: usize },
    #[error("clouds: {got} points in all, at most {max}")]
    TooManyPoints { got: usize, max: usize },
    #[error(
        "clouds: only {kept} points of the sheet remain after filtering ({stats}); at least {min} are needed"
    )]
    TooFewPoints {
        kept: usize,
        min: usize,
        stats: String,
    },
    #[error("clouds[{index}].sensor_to_cell: not a finite rigid pose")]
    BadPose { index: usize },
}

/// Decodes packed little-endian float32 x, y, z (in parallel on the current rayon pool).
pub fn decode_xyz_f32(index: usize, bytes: &[u8]) -> Result<Vec<[f32; 3]>, CloudError> {
    if bytes.len() % 12 != 0 {
        return Err(CloudError::Ragged {
            index,
            bytes: bytes.len(),
        });
    }
    Ok(bytes
        .par_chunks_exact(12)
        .with_min_len(16_384)
        .map(|c| {
            let f = |k: usize| f32::from_le_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect())
}

/// Encodes points as packed little-endian float32 x, y, z.
pub fn encode_xyz_f32(points: &[[f32; 3]]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes()))
        .collect()
}

/// Counts through the pipeline.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CloudStats {
    pub input: usize,
    pub non_finite: usize,
    pub outside_workspace: usize,
    pub after_voxel: usize,
    pub outliers: usize,
    pub on_mold: usize,
    /// Points inside the robots' body capsules.
    pub on_robots: usize,
    pub kept: usize,
}

impl std::fmt::Display for CloudStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} in, {} non-finite, {} outside the workspace, {} after voxels, {} outliers, {} on the mold, {} on the robots",
            self.input,
            self.non_finite,
            self.outside_workspace,
            self.after_voxel,
            self.outliers,
            self.on_mold,
            self.on_robots
        )
    }
}

/// The sheet points (cell frame, m) that survived the pipeline.
#[derive(Clone, Debug)]
pub struct SheetCloud {
    pub points: Vec<Point3>,
    pub stats: CloudStats,
}

/// Most points off the mold for which a cloud sparser than the voxels is searched on coarser
/// grids (see [`process_with`]).
const SPARSE_SEARCH_MAX_POINTS: usize = 200_000;

/// The points outside every capsule (order kept).
fn off_robots(points: Vec<Point3>, robots: &[Capsule]) -> Vec<Point3> {
    if robots.is_empty() {
        return points;
    }
    let bounds: Vec<(Point3, Point3)> = robots.iter().map(Capsule::bounds).collect();
    let inside = |p: &Point3| {
        robots.iter().zip(&bounds).any(|(c, (lo, hi))| {
            p.iter().zip(lo.iter()).all(|(x, l)| x >= l)
                && p.iter().zip(hi.iter()).all(|(x, h)| x <= h)
                && c.contains(p)
        })
    };
    points
        .into_par_iter()
        .with_min_len(4096)
        .filter(|p| !inside(p))
        .collect()
}

/// A uniform hash grid over points for neighbour queries.
type FastMap<K, V> = HashMap<K, V, foldhash::fast::RandomState>;

pub struct PointGrid {
    cell: f64,
    map: FastMap<(i64, i64, i64), Vec<usize>>,
}

impl PointGrid {
    pub fn new(points: &[Point3], cell_m: f64) -> Self {
        let mut map: FastMap<(i64, i64, i64), Vec<usize>> = FastMap::default();
        for (i, p) in points.iter().enumerate() {
            map.entry(key(p, cell_m)).or_default().push(i);
        }
        Self { cell: cell_m, map }
    }

    /// Indices of the points within `r` (m) of `p` — candidates from the cells the ball touches.
    pub fn near(&self, points: &[Point3], p: &Point3, r: f64, out: &mut Vec<usize>) {
        out.clear();
        let k = (r / self.cell).ceil() as i64;
        let c = key(p, self.cell);
        for dx in -k..=k {
            for dy in -k..=k {
                for dz in -k..=k {
                    if let Some(v) = self.map.get(&(c.0 + dx, c.1 + dy, c.2 + dz)) {
                        out.extend(v.iter().copied().filter(|&i| (points[i] - p).norm() <= r));
                    }
                }
            }
        }
    }
}

fn key(p: &Point3, cell: f64) -> (i64, i64, i64) {
    voxel_of(p, cell)
}

fn finite_pose(p: &Pose) -> bool {
    let r = p.rotation.matrix();
    p.translation.iter().all(|v| v.is_finite())
        && r.iter().all(|v| v.is_finite())
        && ((r.transpose() * r) - nalgebra::Matrix3::identity()).norm() < 1e-6
}

/// Runs the pipeline over the clouds of one observation (no robots in view).
pub fn process(
    clouds: &[SensorCloud],
    mold: &MoldQuery,
    params: &CloudParams,
) -> Result<SheetCloud, CloudError> {
    process_with(clouds, mold, &[], params, &mut MoldBandCache::new())
}

/// [`process`] with the robots' bodies (their points are removed after the mold's) and the
/// mold-band answers of earlier observations of the same mold.
pub fn process_with(
    clouds: &[SensorCloud],
    mold: &MoldQuery,
    robots: &[Capsule],
    params: &CloudParams,
    cache: &mut MoldBandCache,
) -> Result<SheetCloud, CloudError> {
    if clouds.is_empty() {
        return Err(CloudError::Empty);
    }
    if clouds.len() > params.max_clouds {
        return Err(CloudError::TooManyClouds {
            got: clouds.len(),
            max: params.max_clouds,
        });
    }
    let total: usize = clouds.iter().map(|c| c.points.len()).sum();
    if total > params.max_points {
        return Err(CloudError::TooManyPoints {
            got: total,
            max: params.max_points,
        });
    }
    for (index, c) in clouds.iter().enumerate() {
        if !finite_pose(&c.sensor_to_cell) {
            return Err(CloudError::BadPose { index });
        }
    }
    let mut stats = CloudStats {
        input: total,
        ..CloudStats::default()
    };
    let (lo, hi) = params.workspace.unwrap_or_else(|| {
        let aabb = mold.trimesh().local_aabb();
        let m = params.workspace_margin_m;
        (
            Point3::new(aabb.mins.x - m, aabb.mins.y - m, aabb.mins.z - m),
            Point3::new(
                aabb.maxs.x + m,
                aabb.maxs.y + m,
                aabb.maxs.z + params.workspace_height_m,
            ),
        )
    });

    // Transform, drop non-finite, crop, and voxel-downsample (voxel centroids).
    let debug = std::env::var_os("LAYUP_DEBUG_MONITOR").is_some();
    let t0 = std::time::Instant::now();
    let v = params.voxel_m;
    let voxels = voxel_centroids(clouds, &lo, &hi, v);
    stats.non_finite = voxels.non_finite;
    stats.outside_workspace = voxels.outside;
    stats.after_voxel = voxels.cells.len();
    let cells = voxels.cells;
    let t_acc = t0.elapsed();

    // The mold (and sheet lying on it) first: it is most of what the sensors see, and the
    // neighbour statistics below then run on the sheet alone. The search for the closest mold
    // point stops at the band, so voxels far from the mold cost little.
    let on = cache.on_mold(mold, &cells, v, params.mold_band_m);
    let mut off: Vec<(u64, Point3)> = cells
        .into_iter()
        .zip(on)
        .filter_map(|(c, on)| (!on).then_some(c))
        .collect();
    // Voxel order (the map's is arbitrary): the same clouds give the same points in the same
    // order, hence the same statistics to the last bit.
    off.sort_unstable_by_key(|c| c.0);
    let points: Vec<Point3> = off.into_iter().map(|(_, p)| p).collect();
    stats.on_mold = stats.after_voxel - points.len();
    let points = off_robots(points, robots);
    stats.on_robots = stats.after_voxel - stats.on_mold - points.len();
    let t_mold = t0.elapsed();

    // Statistical outliers: mean distance to the k nearest neighbours far above the average.
    let k = params.outlier_neighbours.max(1);
    // Each point is the centroid of its own voxel: the neighbours are in the surrounding
    // voxels (3³, then 5³ when that holds fewer than k points).
    let index: FastMap<(i64, i64, i64), usize> = points
        .iter()
        .enumerate()
        .map(|(i, p)| (key(p, v), i))
        .collect();
    let nearest = |d: &mut Vec<f64>| -> (f64, usize) {
        let found = d.len();
        if d.is_empty() {
            return (f64::INFINITY, 0);
        }
        if d.len() > k {
            d.select_nth_unstable_by(k - 1, f64::total_cmp);
            d.truncate(k);
        }
        (d.iter().sum::<f64>() / d.len() as f64, found)
    };
    let mut mean_d: Vec<(f64, usize)> = points
        .par_iter()
        .map_init(Vec::new, |d: &mut Vec<f64>, p| {
            let c = key(p, v);
            for reach in [1i64, 2] {
                d.clear();
                for dx in -reach..=reach {
                    for dy in -reach..=reach {
                        for dz in -reach..=reach {
                            if (dx, dy, dz) == (0, 0, 0) {
                                continue;
                            }
                            if let Some(&j) = index.get(&(c.0 + dx, c.1 + dy, c.2 + dz)) {
                                d.push((points[j] - p).norm());
                            }
                        }
                    }
                }
                if d.len() >= k {
                    break;
                }
            }
            nearest(d)
        })
        .collect();
    // A cloud sparser than the voxels (a low-resolution sensor, a few sampled points: 5 cm
    // apart, none has a neighbour within the two voxel shells) would all count as outliers:
    // while most points find fewer than k neighbours, those points search again on a grid of
    // twice the cell (one shell of cells, then two), up to 256 voxels. A search stops taking
    // candidates at 64·k, so a crowd next to sparse points costs a bounded amount per point.
    // Only clouds of at most `SPARSE_SEARCH_MAX_POINTS` off the mold: a sheet seen at 1 cm or
    // coarser gives at most 10,000 points per square metre, so a larger cloud that sparse is
    // scattered noise, and its points stay outliers.
    let mut cell = v;
    let short = |m: &[(f64, usize)]| 2 * m.iter().filter(|(_, n)| *n < k).count() > m.len();
    let cap = 64 * k;
    while short(&mean_d)
        && cell < 256.0 * v
        && points.len() > k
        && points.len() <= SPARSE_SEARCH_MAX_POINTS
    {
        cell *= 2.0;
        let grid = PointGrid::new(&points, cell);
        mean_d
            .par_iter_mut()
            .enumerate()
            .filter(|(_, m)| m.1 < k)
            .for_each_init(Vec::new, |d: &mut Vec<f64>, (i, m)| {
                let p = points[i];
                let c = key(&p, cell);
                for reach in [1i64, 2] {
                    d.clear();
                    'cells: for dx in -reach..=reach {
                        for dy in -reach..=reach {
                            for dz in -reach..=reach {
                                let Some(js) = grid.map.get(&(c.0 + dx, c.1 + dy, c.2 + dz)) else {
                                    continue;
                                };
                                for &j in js.iter().filter(|&&j| j != i) {
                                    d.push((points[j] - p).norm());
                                    if d.len() >= cap {
                                        break 'cells;
                                    }
                                }
                            }
                        }
                    }
                    if d.len() >= k {
                        break;
                    }
                }
                *m = nearest(d);
            });
    }
    if debug && cell > v {
        eprintln!("cloud: sparse, neighbours searched on a {cell} m grid");
    }
    let mean_d: Vec<f64> = mean_d.into_iter().map(|(m, _)| m).collect();
    let finite: Vec<f64> = mean_d.iter().copied().filter(|d| d.is_finite()).collect();
    let (mu, sigma) = if finite.is_empty() {
        (0.0, 0.0)
    } else {
        let mu = finite.iter().sum::<f64>() / finite.len() as f64;
        let var = finite.iter().map(|d| (d - mu).powi(2)).sum::<f64>() / finite.len() as f64;
        (mu, var.sqrt())
    };
    let threshold = mu + params.outlier_std * sigma;
    let mut kept = Vec::with_capacity(points.len());
    for (p, d) in points.iter().zip(&mean_d) {
        if d.is_finite() && *d <= threshold {
            kept.push(*p);
        } else {
            stats.outliers += 1;
        }
    }
    stats.kept = kept.len();
    if debug {
        eprintln!(
            "cloud: voxels {t_acc:?} ({} of {}), mold + robots + sort {:?}, outliers {:?}",
            stats.after_voxel,
            stats.input,
            t_mold - t_acc,
            t0.elapsed() - t_mold
        );
    }
    if kept.len() < params.min_points {
        return Err(CloudError::TooFewPoints {
            kept: kept.len(),
            min: params.min_points,
            stats: stats.to_string(),
        });
    }
    Ok(SheetCloud {
        points: kept,
        stats,
    })
}

//! The point-cloud pipeline (SPEC §6): decode each sensor's packed float32 xyz, transform it to
//! the cell frame by the sensor's extrinsics, merge, drop non-finite points, crop to the
//! workspace, voxel-downsample, remove statistical outliers, and remove the points on the mold
//! surface. What is left is the sheet off the mold. Limits are parameters; bad clouds are errors.

use std::collections::HashMap;

use crate::geometry::{MoldQuery, Point3};
use crate::robot::Pose;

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

/// Decodes packed little-endian float32 x, y, z.
pub fn decode_xyz_f32(index: usize, bytes: &[u8]) -> Result<Vec<[f32; 3]>, CloudError> {
    if bytes.len() % 12 != 0 {
        return Err(CloudError::Ragged {
            index,
            bytes: bytes.len(),
        });
    }
    Ok(bytes
        .chunks_exact(12)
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
    pub kept: usize,
}

impl std::fmt::Display for CloudStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} in, {} non-finite, {} outside the workspace, {} after voxels, {} outliers, {} on the mold",
            self.input,
            self.non_finite,
            self.outside_workspace,
            self.after_voxel,
            self.outliers,
            self.on_mold
        )
    }
}

/// The sheet points (cell frame, m) that survived the pipeline.
#[derive(Clone, Debug)]
pub struct SheetCloud {
    pub points: Vec<Point3>,
    pub stats: CloudStats,
}

/// A uniform hash grid over points for neighbour queries.
pub struct PointGrid {
    cell: f64,
    map: HashMap<(i64, i64, i64), Vec<usize>>,
}

impl PointGrid {
    pub fn new(points: &[Point3], cell_m: f64) -> Self {
        let mut map: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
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
    (
        (p.x / cell).floor() as i64,
        (p.y / cell).floor() as i64,
        (p.z / cell).floor() as i64,
    )
}

fn finite_pose(p: &Pose) -> bool {
    let r = p.rotation.matrix();
    p.translation.iter().all(|v| v.is_finite())
        && r.iter().all(|v| v.is_finite())
        && ((r.transpose() * r) - nalgebra::Matrix3::identity()).norm() < 1e-6
}

/// Runs the pipeline over the clouds of one observation.
pub fn process(
    clouds: &[SensorCloud],
    mold: &MoldQuery,
    params: &CloudParams,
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

    // Transform, drop non-finite, crop, and voxel-downsample in one pass (voxel centroids).
    let v = params.voxel_m;
    let mut voxels: HashMap<(i64, i64, i64), (Point3, usize)> = HashMap::new();
    for c in clouds {
        for q in &c.points {
            if !q.iter().all(|x| x.is_finite()) {
                stats.non_finite += 1;
                continue;
            }
            let p = c.sensor_to_cell.transform_point(&Point3::new(
                q[0] as f64,
                q[1] as f64,
                q[2] as f64,
            ));
            if (0..3).any(|k| p[k] < lo[k] || p[k] > hi[k]) {
                stats.outside_workspace += 1;
                continue;
            }
            let e = voxels.entry(key(&p, v)).or_insert((Point3::zeros(), 0));
            e.0 += p;
            e.1 += 1;
        }
    }
    let mut keys: Vec<_> = voxels.keys().copied().collect();
    keys.sort_unstable();
    let points: Vec<Point3> = keys
        .iter()
        .map(|k| {
            let (s, n) = voxels[k];
            s / n as f64
        })
        .collect();
    stats.after_voxel = points.len();

    // Statistical outliers: mean distance to the k nearest neighbours far above the average.
    let k = params.outlier_neighbours.max(1);
    let grid = PointGrid::new(&points, 2.0 * v);
    let mut near = Vec::new();
    let mean_d: Vec<f64> = points
        .iter()
        .map(|p| {
            let mut r = 3.0 * v;
            loop {
                grid.near(&points, p, r, &mut near);
                if near.len() > k || r > 40.0 * v {
                    break;
                }
                r *= 2.0;
            }
            let mut d: Vec<f64> = near
                .iter()
                .map(|&j| (points[j] - p).norm())
                .filter(|&d| d > 0.0)
                .collect();
            if d.is_empty() {
                return f64::INFINITY;
            }
            d.sort_by(f64::total_cmp);
            d.truncate(k);
            d.iter().sum::<f64>() / d.len() as f64
        })
        .collect();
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
        if !(d.is_finite() && *d <= threshold) {
            stats.outliers += 1;
            continue;
        }
        if mold.closest(p).distance_m <= params.mold_band_m {
            stats.on_mold += 1;
            continue;
        }
        kept.push(*p);
    }
    stats.kept = kept.len();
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

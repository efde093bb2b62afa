//! Which voxel centroids lie on the mold (within the mold band), with the answer for each voxel
//! region cached across the observations of a session: the mold does not move, and a cell's
//! sensors see the same voxels observation after observation.
//!
//! A centroid lies inside its voxel, within r = half the voxel diagonal of the voxel centre, and
//! the distance to the mold is 1-Lipschitz; so a centre within band − r of the mold puts every
//! centroid of that voxel on it, a centre farther than band + r puts every centroid off it, and
//! only voxels in between need the exact test of their centroid.

use std::collections::HashMap;

use rayon::prelude::*;

use crate::geometry::{MoldQuery, Point3};

/// Most voxels remembered; beyond this the cache starts afresh.
const MAX_ENTRIES: usize = 8 << 20;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Region {
    On,
    Off,
    Near,
}

/// The per-voxel answers of one session (one mold, one voxel size and band).
#[derive(Debug, Default)]
pub struct MoldBandCache {
    /// (voxel edge, band), both m, the entries were made for.
    made_for: Option<(f64, f64)>,
    regions: HashMap<u64, Region, foldhash::fast::FixedState>,
}

/// The voxel packed by [`super::voxel::pack`], unpacked.
fn unpack(k: u64) -> (i64, i64, i64) {
    let c = |s: u32| ((k >> s) & ((1 << 21) - 1)) as i64 - (1 << 20);
    (c(42), c(21), c(0))
}

impl MoldBandCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// Voxels remembered.
    pub fn len(&self) -> usize {
        self.regions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.regions.is_empty()
    }

    /// For each (packed voxel key, centroid) of voxels of edge `voxel_m`: whether the centroid
    /// lies within `band_m` of the mold (m).
    pub fn on_mold(
        &mut self,
        mold: &MoldQuery,
        cells: &[(u64, Point3)],
        voxel_m: f64,
        band_m: f64,
    ) -> Vec<bool> {
        if self.made_for != Some((voxel_m, band_m)) || self.regions.len() > MAX_ENTRIES {
            self.regions.clear();
            self.made_for = Some((voxel_m, band_m));
        }
        let r = 0.5 * voxel_m * 3f64.sqrt() * (1.0 + 1e-9);
        let regions = &self.regions;
        let new: Vec<(u64, Region)> = cells
            .par_iter()
            .filter(|(k, _)| !regions.contains_key(k))
            .map(|&(k, _)| {
                let (x, y, z) = unpack(k);
                let centre = Point3::new(
                    (x as f64 + 0.5) * voxel_m,
                    (y as f64 + 0.5) * voxel_m,
                    (z as f64 + 0.5) * voxel_m,
                );
                let region = if !mold.is_within(&centre, band_m + r) {
                    Region::Off
                } else if band_m > r && mold.is_within(&centre, band_m - r) {
                    Region::On
                } else {
                    Region::Near
                };
                (k, region)
            })
            .collect();
        self.regions.extend(new);
        let regions = &self.regions;
        cells
            .par_iter()
            .map(|(k, p)| match regions[k] {
                Region::On => true,
                Region::Off => false,
                Region::Near => mold.is_within(p, band_m),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Mold, MoldLimits};
    use crate::monitor::voxel::{pack, voxel_of};

    #[test]
    fn cached_answers_equal_the_exact_test() {
        // A tilted plate: the band crosses voxels at every angle.
        let v = vec![
            Point3::new(-0.5, -0.5, 0.0),
            Point3::new(0.5, -0.5, 0.1),
            Point3::new(0.5, 0.5, 0.2),
            Point3::new(-0.5, 0.5, 0.1),
        ];
        let m = Mold::new(v, vec![[0, 1, 2], [0, 2, 3]], &MoldLimits::default()).unwrap();
        let q = MoldQuery::new(&m);
        let (voxel, band) = (0.005, 0.01);
        let mut s = 9u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut cache = MoldBandCache::new();
        for round in 0..3 {
            let cells: Vec<(u64, Point3)> = (0..20_000)
                .map(|_| {
                    let x = next() - 0.5;
                    let y = next() - 0.5;
                    let p = Point3::new(x, y, 0.1 + 0.1 * x + 0.1 * y + (next() - 0.5) * 0.06);
                    (pack(voxel_of(&p, voxel)), p)
                })
                .collect();
            let got = cache.on_mold(&q, &cells, voxel, band);
            for (c, g) in cells.iter().zip(&got) {
                assert_eq!(*g, q.distance(&c.1) <= band, "round {round}: {:?}", c.1);
            }
            assert!(!cache.is_empty());
        }
        // Another band: the cache starts afresh and still agrees.
        let cells = vec![(
            pack(voxel_of(&Point3::new(0.0, 0.0, 0.13), voxel)),
            Point3::new(0.0, 0.0, 0.13),
        )];
        assert_eq!(cache.on_mold(&q, &cells, voxel, 0.05), vec![true]);
        assert_eq!(cache.len(), 1);
    }
}

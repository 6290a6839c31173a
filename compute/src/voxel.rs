//! Voxel-grid downsampling with PCL semantics. The per-point voxel
//! coordinates are a kernel (`voxel_keys.wgsl` and its CPU twin); grouping
//! and centroids are shared so both backends order and average identically.

use crate::error::{ComputeError, Result};
use crate::types::{CloudPoint, is_finite};

/// Sentinel voxel coordinate of a non-finite point.
pub const INVALID_VOXEL: [i32; 3] = [i32::MIN; 3];

pub fn validate_leaf(leaf_m: f32) -> Result<()> {
    if !(leaf_m.is_finite() && (1e-4..=100.0).contains(&leaf_m)) {
        return Err(ComputeError::invalid("leaf_size_m", format!("{leaf_m} must be in [0.0001, 100] m")));
    }
    Ok(())
}

/// PCL: `floor(p * (1 / leaf))` in single precision, per axis. The CPU twin
/// of `voxel_keys.wgsl`.
#[inline]
pub fn voxel_of(p: &CloudPoint, inv_leaf: f32) -> [i32; 3] {
    if !is_finite(p) {
        return INVALID_VOXEL;
    }
    [floor_i32(p[0] * inv_leaf), floor_i32(p[1] * inv_leaf), floor_i32(p[2] * inv_leaf)]
}

/// `x.floor() as i32` without a libm call: baseline x86-64 has no SSE4.1
/// `roundss`, and the call would cost more than the hashing that follows.
/// Exact for |x| < 2^31, which validated inputs guarantee (coordinates
/// <= 1e4 m, leaf >= 1e-4 m).
#[inline]
fn floor_i32(x: f32) -> i32 {
    let t = x as i32;
    if (t as f32) > x { t - 1 } else { t }
}

/// Group points by voxel and return the centroids ordered by PCL's linear
/// index (x fastest, then y, then z, relative to the minimum voxel), from
/// voxel coordinates computed elsewhere (the GPU kernel).
pub fn centroids(points: &[CloudPoint], voxels: &[[i32; 3]]) -> Result<Vec<CloudPoint>> {
    if points.len() != voxels.len() {
        return Err(ComputeError::Gpu(format!("{} voxel coordinates for {} points", voxels.len(), points.len())));
    }
    centroids_by(points, |i| voxels[i])
}

/// Per-voxel sums in f64; `n` counts points.
#[derive(Clone, Copy, Default)]
struct Acc {
    sum: [f64; 3],
    n: u32,
}

/// A voxel as a hash key: equality on all three coordinates, hashed as one
/// mixed `u64` (hashing the array would feed 12 bytes through the hasher).
#[derive(Clone, Copy, PartialEq, Eq)]
struct VoxelKey([i32; 3]);

impl std::hash::Hash for VoxelKey {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        let [x, y, z] = self.0;
        state.write_u64(
            (x as u32 as u64) ^ ((y as u32 as u64) << 21) ^ ((z as u32 as u64) << 42) ^ ((z as u32 as u64) >> 22),
        );
    }
}

/// Points per work item of the accumulation: fixed, so how points are split
/// (and hence the order partial sums are added in) does not depend on the
/// number of threads.
const VOXEL_CHUNK: usize = 1 << 16;

/// The grouping both backends share: `voxel_at(i)` gives point i's voxel.
///
/// Each fixed chunk of points fills its own hash map of per-voxel sums; the
/// maps are merged in chunk order, and only the occupied voxels are sorted
/// into PCL's order. (Sorting all points, or a separate min/max pass, each
/// cost more than the hashing.)
pub fn centroids_by(points: &[CloudPoint], voxel_at: impl Fn(usize) -> [i32; 3] + Sync) -> Result<Vec<CloudPoint>> {
    use rayon::prelude::*;
    use std::collections::HashMap;
    type FxMap = HashMap<VoxelKey, Acc, std::hash::BuildHasherDefault<rustc_hash::FxHasher>>;

    let maps: Vec<FxMap> = (0..points.len().div_ceil(VOXEL_CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut map = FxMap::default();
            for i in c * VOXEL_CHUNK..((c + 1) * VOXEL_CHUNK).min(points.len()) {
                let v = voxel_at(i);
                // Only the sentinel has i32::MIN: validated inputs keep
                // voxel coordinates far inside the i32 range.
                if v[0] == INVALID_VOXEL[0] {
                    continue;
                }
                let p = points[i];
                let e = map.entry(VoxelKey(v)).or_default();
                e.sum[0] += p[0] as f64;
                e.sum[1] += p[1] as f64;
                e.sum[2] += p[2] as f64;
                e.n += 1;
            }
            map
        })
        .collect();
    let mut maps = maps.into_iter();
    let Some(mut all) = maps.next() else {
        return Ok(Vec::new());
    };
    for m in maps {
        for (k, a) in m {
            let e = all.entry(k).or_default();
            for ax in 0..3 {
                e.sum[ax] += a.sum[ax];
            }
            e.n += a.n;
        }
    }
    if all.is_empty() {
        return Ok(Vec::new());
    }
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for VoxelKey(v) in all.keys() {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let extent = |a: usize| (hi[a] as i64 - lo[a] as i64 + 1) as u128;
    let (dx, dy, dz) = (extent(0), extent(1), extent(2));
    if dx * dy * dz > u64::MAX as u128 / 2 {
        return Err(ComputeError::invalid(
            "leaf_size_m",
            "leaf size is too small for the extent of the cloud: voxel indices would overflow",
        ));
    }
    let (dx, dxy) = (dx as u64, (dx * dy) as u64);
    let mut keyed: Vec<(u64, CloudPoint)> = all
        .iter()
        .map(|(VoxelKey(v), a)| {
            let key = (v[0] as i64 - lo[0] as i64) as u64
                + (v[1] as i64 - lo[1] as i64) as u64 * dx
                + (v[2] as i64 - lo[2] as i64) as u64 * dxy;
            let n = a.n as f64;
            (key, [(a.sum[0] / n) as f32, (a.sum[1] / n) as f32, (a.sum[2] / n) as f32])
        })
        .collect();
    keyed.par_sort_unstable_by_key(|(k, _)| *k);
    Ok(keyed.into_iter().map(|(_, p)| p).collect())
}

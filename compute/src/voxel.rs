//! Voxel-grid downsampling with PCL semantics. The per-point voxel
//! coordinates are a kernel (`voxel_keys.wgsl` and its CPU twin); grouping
//! and centroids are shared so both backends order and average identically.

use crate::error::{ComputeError, Result};
use crate::types::{is_finite, Point3};

/// Sentinel voxel coordinate of a non-finite point.
pub const INVALID_VOXEL: [i32; 3] = [i32::MIN; 3];

pub fn validate_leaf(leaf_m: f32) -> Result<()> {
    if !(leaf_m.is_finite() && leaf_m >= 1e-4 && leaf_m <= 100.0) {
        return Err(ComputeError::invalid(
            "leaf_size_m",
            format!("{leaf_m} must be in [0.0001, 100] m"),
        ));
    }
    Ok(())
}

/// PCL: `floor(p * (1 / leaf))` in single precision, per axis. The CPU twin
/// of `voxel_keys.wgsl`.
#[inline]
pub fn voxel_of(p: &Point3, inv_leaf: f32) -> [i32; 3] {
    if !is_finite(p) {
        return INVALID_VOXEL;
    }
    [
        (p[0] * inv_leaf).floor() as i32,
        (p[1] * inv_leaf).floor() as i32,
        (p[2] * inv_leaf).floor() as i32,
    ]
}

/// Group points by voxel and return the centroids ordered by PCL's linear
/// index (x fastest, then y, then z, relative to the minimum voxel).
pub fn centroids(points: &[Point3], voxels: &[[i32; 3]]) -> Result<Vec<Point3>> {
    use rayon::prelude::*;
    let valid = voxels.iter().filter(|v| **v != INVALID_VOXEL);
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    let mut any = false;
    for v in valid {
        any = true;
        for a in 0..3 {
            lo[a] = lo[a].min(v[a] as i64);
            hi[a] = hi[a].max(v[a] as i64);
        }
    }
    if !any {
        return Ok(Vec::new());
    }
    let dx = (hi[0] - lo[0] + 1) as u128;
    let dy = (hi[1] - lo[1] + 1) as u128;
    let dz = (hi[2] - lo[2] + 1) as u128;
    if dx * dy * dz > u64::MAX as u128 / 2 {
        return Err(ComputeError::invalid(
            "leaf_size_m",
            "leaf size is too small for the extent of the cloud: voxel indices would overflow",
        ));
    }
    let (dx, dy) = (dx as u64, dy as u64);
    let mut keyed: Vec<(u64, u32)> = voxels
        .par_iter()
        .enumerate()
        .filter(|(_, v)| **v != INVALID_VOXEL)
        .map(|(i, v)| {
            let key = (v[0] as i64 - lo[0]) as u64 + (v[1] as i64 - lo[1]) as u64 * dx + (v[2] as i64 - lo[2]) as u64 * dx * dy;
            (key, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    // Segment boundaries, then one centroid per segment in parallel.
    let mut starts: Vec<usize> = Vec::with_capacity(keyed.len() / 4 + 1);
    for i in 0..keyed.len() {
        if i == 0 || keyed[i].0 != keyed[i - 1].0 {
            starts.push(i);
        }
    }
    starts.push(keyed.len());
    Ok(starts
        .par_windows(2)
        .map(|w| {
            let mut s = [0f64; 3];
            for &(_, i) in &keyed[w[0]..w[1]] {
                let p = points[i as usize];
                s[0] += p[0] as f64;
                s[1] += p[1] as f64;
                s[2] += p[2] as f64;
            }
            let n = (w[1] - w[0]) as f64;
            [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
        })
        .collect())
}

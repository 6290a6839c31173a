//! One plane of the extraction: the best tangent-plane hypothesis on a subsample, and its
//! inliers among what the earlier planes left.

use rand::Rng;
use rand_pcg::Pcg64;
use surrogate_compute::types::is_finite;
use surrogate_compute::{CloudPoint, Kernels, Plane};

use super::colour::Colour;
use super::{Grid, SuggestParams, dist2, normal_cos};
use crate::segmentation::SegmentationError;

/// The tangent-plane hypothesis with the most normal-consistent inliers on a subsample.
pub(super) fn best_plane(
    k: &dyn Kernels,
    points: &[CloudPoint],
    normals: &[CloudPoint],
    pool: &[u32],
    params: &SuggestParams,
    cos_max: f64,
    rng: &mut Pcg64,
) -> Result<Option<Plane>, SegmentationError> {
    // Normals are unit where known; the length test also keeps a corrupt zero normal from
    // becoming a NaN hypothesis.
    let with_normal: Vec<u32> = pool
        .iter()
        .copied()
        .filter(|&i| {
            let n = &normals[i as usize];
            is_finite(n) && n[0] * n[0] + n[1] * n[1] + n[2] * n[2] > 0.25
        })
        .collect();
    if with_normal.len() < 3 {
        return Ok(None);
    }
    // Strided in row-major order: spatially uniform and deterministic.
    let m = (params.max_scored_points as usize).min(pool.len());
    let sample: Vec<CloudPoint> = (0..m).map(|j| points[pool[j * pool.len() / m] as usize]).collect();
    let sample_normals: Vec<CloudPoint> = (0..m).map(|j| normals[pool[j * pool.len() / m] as usize]).collect();
    let hyps: Vec<[f32; 4]> = (0..params.hypotheses)
        .map(|_| {
            let i = with_normal[rng.random_range(0..with_normal.len())] as usize;
            let (p, n) = (points[i], normals[i]);
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let n = [n[0] / len, n[1] / len, n[2] / len];
            [n[0], n[1], n[2], -(n[0] * p[0] + n[1] * p[1] + n[2] * p[2])]
        })
        .collect();
    let counts = k.score_planes(&sample, &hyps, params.distance_threshold_m)?;
    // The kernel counts by distance only; of its best few, keep the one whose inliers also
    // agree in normal, so a plane grazing two faces of a box loses to either face.
    let mut order: Vec<usize> = (0..hyps.len()).collect();
    order.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then(a.cmp(&b)));
    let thr = params.distance_threshold_m as f64;
    let mut best: Option<(usize, Plane)> = None;
    for &h in order.iter().take(8) {
        let hp = hyps[h];
        let plane = Plane { normal: [hp[0] as f64, hp[1] as f64, hp[2] as f64], d: hp[3] as f64 };
        let n = sample
            .iter()
            .zip(&sample_normals)
            .filter(|(p, nr)| plane.distance(p).abs() <= thr && is_finite(nr) && normal_cos(nr, &plane) >= cos_max)
            .count();
        if best.as_ref().is_none_or(|b| n > b.0) {
            best = Some((n, plane));
        }
    }
    Ok(best.filter(|b| b.0 >= 3).map(|b| b.1))
}

/// Free pool points on `plane`: within the distance threshold with a consistent normal, plus
/// the edge band (within the distance threshold, next to a consistent one in the grid and
/// in 3D).
#[expect(clippy::too_many_arguments, reason = "one pass over the grid, the pool and the plane's tests together")]
pub(super) fn gather_inliers(
    grid: &Grid,
    points: &[CloudPoint],
    normals: &[CloudPoint],
    colour: &Colour,
    pool: &[u32],
    plane: &Plane,
    thr: f64,
    cos_max: f64,
    params: &SuggestParams,
    state: &[u8],
    core: &mut [bool],
) -> Vec<u32> {
    let mut near: Vec<u32> = Vec::new();
    let mut out = Vec::new();
    for &i in pool {
        let p = &points[i as usize];
        if state[i as usize] != 0 || plane.distance(p).abs() > thr {
            continue;
        }
        let n = &normals[i as usize];
        if is_finite(n) && normal_cos(n, plane) >= cos_max {
            core[i as usize] = true;
            out.push(i);
        } else {
            near.push(i);
        }
    }
    let band = params.edge_band_px as usize;
    if band > 0 {
        let d2 = params.cluster_distance_m * params.cluster_distance_m;
        for i in near {
            let p = &points[i as usize];
            if grid
                .window(i, band)
                .any(|j| core[j as usize] && dist2(p, &points[j as usize]) <= d2 && colour.near(i, j))
            {
                out.push(i);
            }
        }
    }
    // The scratch goes back all false.
    for &i in &out {
        core[i as usize] = false;
    }
    out.sort_unstable();
    out
}

//! What a cluster is worth as a suggestion: its plane and figures, and the score that ranks it
//! against the selection.

use surrogate_compute::CloudPoint;
use surrogate_compute::ransac::refit_plane;
use surrogate_compute::types::is_finite;

use super::{Grid, Suggestion, normal_cos};
use crate::segmentation::{Selection, approx_diameter_m};

/// What the score needs of the selection: its border and its pixel centre and spread.
#[derive(Debug)]
pub(super) struct SelectionStats {
    /// Selected pixels next to a pixel with depth that is not selected, or to the image edge.
    border: Vec<bool>,
    center_px: (f64, f64),
    rms_radius_px: f64,
    count: usize,
}

impl SelectionStats {
    pub(super) fn new(grid: &Grid, points: &[CloudPoint], selection: &Selection, selected: &[u32]) -> Self {
        let mask = selection.mask();
        let mut border = vec![false; grid.len()];
        let (mut su, mut sv) = (0.0, 0.0);
        for &i in selected {
            let (u, v) = grid.uv(i);
            su += u as f64;
            sv += v as f64;
            // A neighbour without depth says nothing about where the rectangle ends.
            border[i as usize] = grid
                .neighbours4(i)
                .iter()
                .any(|n| n.is_none_or(|j| !mask[j as usize] && is_finite(&points[j as usize])));
        }
        let n = selected.len() as f64;
        let center_px = (su / n, sv / n);
        let var = selected
            .iter()
            .map(|&i| {
                let (u, v) = grid.uv(i);
                (u as f64 - center_px.0).powi(2) + (v as f64 - center_px.1).powi(2)
            })
            .sum::<f64>()
            / n;
        Self { border, center_px, rms_radius_px: var.sqrt().max(1.0), count: selected.len() }
    }
}

pub(super) fn describe(
    grid: &Grid,
    points: &[CloudPoint],
    normals: &[CloudPoint],
    selection: &Selection,
    stats: &SelectionStats,
    indices: Vec<u32>,
    in_cluster: &mut [bool],
) -> Option<Suggestion> {
    let plane = refit_plane(points, &indices)?;
    let n = indices.len() as f64;
    for &i in &indices {
        in_cluster[i as usize] = true;
    }
    let (mut centroid, mut su, mut sv, mut ss, mut cos_sum, mut cos_n) = ([0.0f64; 3], 0.0, 0.0, 0.0, 0.0, 0usize);
    let (mut outline, mut cut) = (0usize, 0usize);
    for &i in &indices {
        let p = &points[i as usize];
        for c in 0..3 {
            centroid[c] += p[c] as f64;
        }
        let (u, v) = grid.uv(i);
        su += u as f64;
        sv += v as f64;
        ss += plane.distance(p).powi(2);
        let nr = &normals[i as usize];
        if is_finite(nr) {
            cos_sum += normal_cos(nr, &plane);
            cos_n += 1;
        }
        // The outline: cluster pixels next to a pixel with depth outside the cluster (or the
        // image edge). Of those, the ones on the selection's border are where the rectangle
        // cuts the cluster.
        let on_outline = grid
            .neighbours4(i)
            .iter()
            .any(|nb| nb.is_none_or(|j| !in_cluster[j as usize] && is_finite(&points[j as usize])));
        if on_outline {
            outline += 1;
            if stats.border[i as usize] && selection.contains(i) {
                cut += 1;
            }
        }
    }
    for &i in &indices {
        in_cluster[i as usize] = false;
    }
    let centroid_m = centroid.map(|c| c / n);
    let border_fraction = if outline == 0 { 0.0 } else { cut as f64 / outline as f64 };
    let (du, dv) = (su / n - stats.center_px.0, sv / n - stats.center_px.1);
    let center_offset = (du * du + dv * dv).sqrt() / stats.rms_radius_px;
    let share = n / stats.count as f64;
    let score = share * (1.0 - border_fraction).powi(2) * (-0.5 * center_offset * center_offset).exp();
    Some(Suggestion {
        rank: 0,
        diameter_m: approx_diameter_m(points, indices.iter().copied()),
        indices,
        plane,
        score,
        centroid_m,
        rms_m: (ss / n).sqrt(),
        normal_consistency: if cos_n == 0 { 0.0 } else { cos_sum / cos_n as f64 },
        border_fraction,
        center_offset,
    })
}

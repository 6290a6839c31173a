//! Ranked segment suggestions inside a selection: planes by RANSAC, split into clusters.

mod clusters;
mod colour;
mod merge;
mod params;
mod planes;
mod score;
mod suggestion;

pub use params::SuggestParams;
pub use suggestion::{Suggestion, SuggestionCursor};

use rand::SeedableRng;
use rand_pcg::Pcg64;
use surrogate_compute::ransac::refit_plane;
use surrogate_compute::types::is_finite;
use surrogate_compute::{Cloud, CloudPoint, Kernels, Plane};

use super::{SegmentationError, Selection};
use clusters::{FaceGeometry, connected_clusters};
use colour::Colour;
use merge::{absorb_leftovers, merge_coplanar_neighbours, merge_enclosed};
use planes::{best_plane, gather_inliers};
use score::{SelectionStats, describe};

/// Segment suggestions inside `selection`, best first.
///
/// `cloud` is the frozen organised frame in its sensor's optical frame and `normals` its
/// window normals (`Kernels::normals_organized`), NaN where unknown.
///
/// 1. Up to `max_planes` planes are extracted one after another from the selected points
///    the earlier planes left. Each hypothesis is the tangent plane at a random point (its
///    window normal): it hits a face with the probability of the face's share, not the cube
///    of it as three-point draws do, so small parts are found among large backgrounds. The
///    engine scores all hypotheses on a subsample; the best few are re-scored with the
///    normal test, the winner is refit by least squares and its inliers gathered from all
///    remaining points (distance and normal tests, plus the edge band).
/// 2. Each plane's inliers are split into connected clusters on the pixel grid, and each
///    cluster into its flat faces of one colour ([`super::regions::split_by_colour`]): an
///    open flap standing in the plane of the box wall below it, in a slightly different
///    colour or facing a little differently, is one connected cluster until then. Then
///    neighbouring pieces merge and take in leftovers (curved and thin parts), and a piece
///    that a larger one encloses in the image and touches only in places joins it whatever
///    its colour (a wheel's spokes and hub inside its rim: [`SuggestParams::merge_enclosed`]).
/// 3. Each cluster scores `share * (1 - border_fraction)^2 * exp(-center_offset^2 / 2)`:
///    `share` is its fraction of the selected points (the supervisor framed the part, so it
///    fills much of the rectangle), `border_fraction` penalises what the rectangle cuts
///    (the table or the panel behind the part runs on beyond it) and `center_offset` favours
///    what the rectangle is centred on.
///
/// An empty selection is an error naming `selection`; a selection with no plane of
/// `min_cluster_points` points gives an empty list.
pub fn suggest_segments(
    k: &dyn Kernels,
    cloud: &Cloud,
    normals: &[CloudPoint],
    rgb: Option<&[u8]>,
    selection: &Selection,
    params: &SuggestParams,
) -> Result<Vec<Suggestion>, SegmentationError> {
    params.validate()?;
    selection.check_cloud(cloud)?;
    if normals.len() != cloud.len() {
        return Err(SegmentationError::invalid(
            "normals",
            format!("{} normals for {} points", normals.len(), cloud.len()),
        ));
    }
    if let Some(rgb) = rgb
        && rgb.len() != 3 * cloud.len()
    {
        return Err(SegmentationError::invalid("rgb", format!("{} bytes for {} pixels", rgb.len(), cloud.len())));
    }
    let colour = Colour::new(rgb, params.colour_max_angle_rad);
    if selection.is_empty() {
        return Err(SegmentationError::invalid("selection", "nothing is selected"));
    }
    let grid = Grid { width: cloud.width as usize, height: cloud.height as usize };
    let points = &cloud.points;
    let indices = selection.indices();
    // Only selected points are read, so only they are checked (NaN stands for no depth).
    let selected_points: Vec<CloudPoint> = indices.iter().map(|&i| points[i as usize]).collect();
    surrogate_compute::types::validate_points(&selected_points, "cloud", true)?;
    let selected: Vec<u32> = indices.into_iter().filter(|&i| is_finite(&points[i as usize])).collect();
    if selected.is_empty() {
        return Err(SegmentationError::invalid("selection", "no selected point has depth"));
    }
    let sel_stats = SelectionStats::new(&grid, points, selection, &selected);

    let cos_max = params.normal_max_angle_rad.cos();
    let thr = params.distance_threshold_m as f64;
    // Per pixel: 0 free, 1 taken by an earlier plane, 2 taken by the current plane.
    let mut state = vec![0u8; grid.len()];
    // Per-pixel scratch, handed back all false / all `u32::MAX` by each user: one
    // allocation per call instead of one per plane and per cluster.
    let mut mark = vec![false; grid.len()];
    let mut label = vec![u32::MAX; grid.len()];
    let mut clusters: Vec<Vec<u32>> = Vec::new();
    // The plane cluster each region came from: regions split from one by colour never merge
    // again.
    let mut origin: Vec<u32> = Vec::new();
    let mut plane_clusters = 0u32;
    for plane_i in 0..params.max_planes {
        let pool: Vec<u32> = selected.iter().copied().filter(|&i| state[i as usize] == 0).collect();
        if pool.len() < params.min_cluster_points as usize {
            break;
        }
        let mut rng = Pcg64::seed_from_u64(params.seed.wrapping_add(plane_i as u64));
        let Some(plane) = best_plane(k, points, normals, &pool, params, cos_max, &mut rng)? else {
            break;
        };
        let inliers =
            gather_inliers(&grid, points, normals, &colour, &pool, &plane, thr, cos_max, params, &state, &mut mark);
        let Some(refit) = refit_plane(points, &inliers) else {
            break;
        };
        let inliers =
            gather_inliers(&grid, points, normals, &colour, &pool, &refit, thr, cos_max, params, &state, &mut mark);
        if inliers.len() < params.min_cluster_points as usize {
            break;
        }
        for &i in &inliers {
            state[i as usize] = 2;
        }
        let plane_clusters_found = connected_clusters(&grid, points, &colour, &inliers, &state, params, &mut label);
        for c in plane_clusters_found {
            if c.len() < params.min_cluster_points as usize {
                continue;
            }
            let regions = match colour.rgb {
                Some(rgb) if params.split_by_colour => {
                    // `label` is all `u32::MAX` again once the clusters are out.
                    super::regions::split_by_colour(
                        grid.width,
                        rgb,
                        &c,
                        params.min_cluster_points as usize,
                        params.cluster_gap_px as usize,
                        &mut label,
                        &FaceGeometry { points, normals },
                    )
                }
                _ => vec![c],
            };
            for r in regions {
                clusters.push(r);
                origin.push(plane_clusters);
            }
            plane_clusters += 1;
        }
        for &i in &inliers {
            state[i as usize] = 1;
        }
    }

    if params.absorb_slab_m > 0.0 {
        clusters = merge_coplanar_neighbours(&grid, points, &colour, clusters, &origin, params);
        absorb_leftovers(&grid, points, &colour, selection, &mut clusters, params);
        if params.merge_enclosed {
            clusters = merge_enclosed(&grid, points, clusters, params);
        }
    }

    let mut out: Vec<Suggestion> = clusters
        .into_iter()
        .filter_map(|c| describe(&grid, points, normals, selection, &sel_stats, c, &mut mark))
        .collect();
    out.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.indices[0].cmp(&b.indices[0])));
    out.truncate(params.max_suggestions as usize);
    for (rank, s) in out.iter_mut().enumerate() {
        s.rank = rank;
    }
    Ok(out)
}

#[derive(Debug, Clone, Copy)]
struct Grid {
    width: usize,
    height: usize,
}

impl Grid {
    fn len(&self) -> usize {
        self.width * self.height
    }

    fn uv(&self, i: u32) -> (usize, usize) {
        (i as usize % self.width, i as usize / self.width)
    }

    /// Indices of the pixels within `r` of pixel `i` (Chebyshev distance), itself excluded.
    fn window(&self, i: u32, r: usize) -> impl Iterator<Item = u32> + '_ {
        let (u, v) = self.uv(i);
        let (u0, u1) = (u.saturating_sub(r), (u + r).min(self.width - 1));
        let (v0, v1) = (v.saturating_sub(r), (v + r).min(self.height - 1));
        (v0..=v1).flat_map(move |vv| (u0..=u1).map(move |uu| (vv * self.width + uu) as u32)).filter(move |&j| j != i)
    }

    /// The 4-neighbours of pixel `i`; `None` stands for "off the image".
    fn neighbours4(&self, i: u32) -> [Option<u32>; 4] {
        let (u, v) = self.uv(i);
        let w = self.width as u32;
        [
            (u > 0).then(|| i - 1),
            (u + 1 < self.width).then(|| i + 1),
            (v > 0).then(|| i - w),
            (v + 1 < self.height).then(|| i + w),
        ]
    }
}

fn dist2(a: &CloudPoint, b: &CloudPoint) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

fn normal_cos(n: &CloudPoint, plane: &Plane) -> f64 {
    (n[0] as f64 * plane.normal[0] + n[1] as f64 * plane.normal[1] + n[2] as f64 * plane.normal[2]).abs()
}

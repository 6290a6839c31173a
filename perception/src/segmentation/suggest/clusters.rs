//! A plane's inliers split into connected clusters on the pixel grid, and the flat-face tests
//! the colour split asks of the frame's geometry.

use surrogate_compute::CloudPoint;
use surrogate_compute::ransac::refit_plane;
use surrogate_compute::types::is_finite;

use super::colour::Colour;
use super::merge::convex;
use super::{Grid, SuggestParams, dist2, normal_cos};

/// Mean |cos| between a region's window normals and its own plane above which it is a flat
/// face: a curved part's shading band or a plate's thin edge strip stays below.
pub const FACE_MIN_NORMAL_CONSISTENCY: f64 = 0.97;

/// Two flat faces with normals this far apart across a concave seam are two parts.
pub const FACE_MIN_TURN_RAD: f64 = 8.0 * std::f64::consts::PI / 180.0;

/// [`FaceTests`](crate::segmentation::regions::FaceTests) on the frame's points and window normals.
pub(super) struct FaceGeometry<'a> {
    pub(super) points: &'a [CloudPoint],
    pub(super) normals: &'a [CloudPoint],
}

impl crate::segmentation::regions::FaceTests for FaceGeometry<'_> {
    fn is_face(&self, region: &[u32]) -> bool {
        let Some(plane) = refit_plane(self.points, region) else { return false };
        let (mut sum, mut n) = (0.0, 0usize);
        for &i in region {
            let nr = &self.normals[i as usize];
            if is_finite(nr) {
                sum += normal_cos(nr, &plane);
                n += 1;
            }
        }
        n > 0 && sum / n as f64 >= FACE_MIN_NORMAL_CONSISTENCY
    }

    fn turned_apart(&self, a: &[u32], b: &[u32]) -> bool {
        let (Some(pa), Some(pb)) = (refit_plane(self.points, a), refit_plane(self.points, b)) else { return false };
        let (na, nb) = (pa.normal, pb.normal);
        na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2] < FACE_MIN_TURN_RAD.cos() && !convex(self.points, &na, &nb, a, b)
    }
}

/// Connected components of the current plane's inliers (`state == 2`) on the pixel grid.
pub(super) fn connected_clusters(
    grid: &Grid,
    points: &[CloudPoint],
    colour: &Colour,
    inliers: &[u32],
    state: &[u8],
    params: &SuggestParams,
    label: &mut [u32],
) -> Vec<Vec<u32>> {
    let d2 = params.cluster_distance_m * params.cluster_distance_m;
    let r = params.cluster_gap_px as usize;
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for &seed in inliers {
        if label[seed as usize] != u32::MAX {
            continue;
        }
        let id = out.len() as u32;
        label[seed as usize] = id;
        stack.push(seed);
        let mut members = Vec::new();
        while let Some(i) = stack.pop() {
            members.push(i);
            let p = &points[i as usize];
            let link = |j: u32| state[j as usize] == 2 && dist2(p, &points[j as usize]) <= d2 && colour.near(i, j);
            // Inside a face every 4-neighbour links and the window adds nothing the
            // neighbours do not reach; the window bridges gaps where one does not.
            let n4 = grid.neighbours4(i);
            if n4.iter().all(|j| j.is_some_and(link)) {
                for j in n4.into_iter().flatten() {
                    if label[j as usize] == u32::MAX {
                        label[j as usize] = id;
                        stack.push(j);
                    }
                }
                continue;
            }
            for j in grid.window(i, r) {
                if label[j as usize] == u32::MAX && link(j) {
                    label[j as usize] = id;
                    stack.push(j);
                }
            }
        }
        members.sort_unstable();
        out.push(members);
    }
    for &i in inliers {
        label[i as usize] = u32::MAX;
    }
    out
}

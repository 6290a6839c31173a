//! After the planes: neighbouring clusters merged where they meet flat or convex or are of one
//! material, leftovers absorbed, and enclosed pieces joined to what encloses them.

use surrogate_compute::CloudPoint;
use surrogate_compute::ransac::refit_plane;
use surrogate_compute::types::is_finite;

use super::colour::Colour;
use super::{Grid, SuggestParams, dist2};
use crate::segmentation::Selection;

/// Merges neighbouring clusters (touching in the grid, depth- and colour-continuous) whose
/// union still lies within `absorb_slab_m` of one plane (95% of its points), when they meet
/// flat or at a convex edge, or are of one material (see [`Colour::same_material`]): the
/// pieces that separate planes found on one curved band (a wheel rim's tube) become one part
/// again, with spokes of the rim's colour, and a plate's face joins its thin edge faces. Two
/// faces of a box never qualify (their union leaves any thin slab), nor does an open flap
/// with the box wall below it: they meet in a concave crease (after Stein et al.'s local
/// convexity criterion, LCCP, CVPR 2014, concave seams separate parts) and differ in hue by
/// 3 degrees. Pieces that the colour split parted (`origin`, the plane cluster each came
/// from) never merge again.
pub(super) fn merge_coplanar_neighbours(
    grid: &Grid,
    points: &[CloudPoint],
    colour: &Colour,
    clusters: Vec<Vec<u32>>,
    origin: &[u32],
    params: &SuggestParams,
) -> Vec<Vec<u32>> {
    let mut origins: Vec<Vec<u32>> = origin.iter().map(|&o| vec![o]).collect();
    let mut owner = vec![u32::MAX; grid.len()];
    for (ci, c) in clusters.iter().enumerate() {
        for &i in c {
            owner[i as usize] = ci as u32;
        }
    }
    let d2 = params.cluster_distance_m * params.cluster_distance_m;
    let r = params.cluster_gap_px as usize;
    let mut pairs = std::collections::BTreeSet::new();
    for (ci, c) in clusters.iter().enumerate() {
        // Only the outline touches another cluster.
        for &i in c.iter().filter(|&&i| on_outline(grid, &owner, i)) {
            for j in grid.window(i, r) {
                let o = owner[j as usize];
                if o != u32::MAX
                    && o as usize > ci
                    && dist2(&points[i as usize], &points[j as usize]) <= d2
                    && colour.near(i, j)
                {
                    pairs.insert((ci, o as usize));
                }
            }
        }
    }
    // Greedy, largest pairs first, so the big pieces of a rim join before the crumbs.
    let mut pairs: Vec<(usize, usize)> = pairs.into_iter().collect();
    pairs.sort_by_key(|&(a, b)| (std::cmp::Reverse(clusters[a].len() + clusters[b].len()), a, b));
    let mut group: Vec<usize> = (0..clusters.len()).collect();
    let mut members: Vec<Vec<u32>> = clusters;
    fn root(group: &mut [usize], mut g: usize) -> usize {
        while group[g] != g {
            group[g] = group[group[g]];
            g = group[g];
        }
        g
    }
    let slab = params.absorb_slab_m as f64;
    for (a, b) in pairs {
        let (ra, rb) = (root(&mut group, a), root(&mut group, b));
        if ra == rb {
            continue;
        }
        if origins[ra].iter().any(|o| origins[rb].contains(o)) {
            continue;
        }
        let joins = match seam(points, &members[ra], &members[rb]) {
            Seam::Flat | Seam::Convex => true,
            Seam::Concave => colour.same_material(&members[ra], &members[rb]),
        };
        if !joins {
            continue;
        }
        let mut union: Vec<u32> = members[ra].iter().chain(&members[rb]).copied().collect();
        if in_one_slab(points, &union, slab) {
            union.sort_unstable();
            members[ra] = union;
            members[rb] = Vec::new();
            let taken = std::mem::take(&mut origins[rb]);
            origins[ra].extend(taken);
            group[rb] = ra;
        }
    }
    members.into_iter().filter(|m| !m.is_empty()).collect()
}

/// Whether 95% of `idx` lie within `slab_m` of their least-squares plane (false when they
/// have none): the test both merges put a union to.
fn in_one_slab(points: &[CloudPoint], idx: &[u32], slab_m: f64) -> bool {
    let Some(plane) = refit_plane(points, idx) else { return false };
    let mut dist: Vec<f64> = idx.iter().map(|&i| plane.distance(&points[i as usize]).abs()).collect();
    let k = (dist.len() * 95 / 100).min(dist.len() - 1);
    *dist.select_nth_unstable_by(k, f64::total_cmp).1 <= slab_m
}

/// At most this fraction of an enclosed piece's outline may touch its encloser for
/// [`merge_enclosed`] to join them. Spokes meet their rim only at their ends and show the
/// background around the rest; a valve's hub, ringed by spokes of the rim's colour, touches
/// it along most of its outline but not all (the gaps between spokes). An insert flush with its
/// frame (a drawer front in its cabinet, a panel of another colour) borders it all round and
/// stays a part of its own.
pub const MAX_ENCLOSED_CONTACT: f64 = 0.8;

/// An enclosed piece may reach this far behind its encloser's back (the 5th percentile of
/// each one's signed distance from the encloser's plane), metres. On the busy box a valve's
/// hub and spoke roots reach up to 1.9 cm behind its rim's back, the stem it turns on 10 cm.
const BEHIND_TOLERANCE_M: f64 = 0.025;

/// The share of a piece's pixels that must lie between its encloser's pixels in their image
/// row or column: the rim of a wheel may be cut off by what stands in front of it (the spoke
/// that runs down to a hidden part of the rim has rim beside it, not below it).
const ENCLOSED_MIN_FRACTION: f64 = 0.9;

/// Joins each cluster into a larger neighbour that encloses it (see [`encloses`]), touches it,
/// depth-continuously, along at most [`MAX_ENCLOSED_CONTACT`] of its outline, and whose
/// union with it lies within `absorb_slab_m` of one plane (95% of its points). Colour is not
/// asked: this is how a wheel's spokes and hub of another colour rejoin the rim that the
/// colour split parted them from.
pub(super) fn merge_enclosed(
    grid: &Grid,
    points: &[CloudPoint],
    mut clusters: Vec<Vec<u32>>,
    params: &SuggestParams,
) -> Vec<Vec<u32>> {
    let d2 = params.cluster_distance_m * params.cluster_distance_m;
    let r = params.cluster_gap_px as usize;
    let slab = params.absorb_slab_m as f64;
    let mut owner = vec![u32::MAX; grid.len()];
    for (ci, c) in clusters.iter().enumerate() {
        for &i in c {
            owner[i as usize] = ci as u32;
        }
    }
    // Image bounding boxes (u0, v0, u1, v1). An enclosed pixel lies in its encloser's box, so
    // a piece with too few pixels in a larger cluster's box cannot be enclosed by it: a cheap
    // test that spares most pieces the outline walk below.
    let bbox = |c: &[u32]| {
        c.iter().fold((usize::MAX, usize::MAX, 0, 0), |(u0, v0, u1, v1), &i| {
            let (u, v) = grid.uv(i);
            (u0.min(u), v0.min(v), u1.max(u), v1.max(v))
        })
    };
    let mut boxes: Vec<(usize, usize, usize, usize)> = clusters.iter().map(|c| bbox(c)).collect();
    let holds = |a: (usize, usize, usize, usize), b: &[u32]| {
        let inside = b
            .iter()
            .filter(|&&i| {
                let (u, v) = grid.uv(i);
                (a.0..=a.2).contains(&u) && (a.1..=a.3).contains(&v)
            })
            .count();
        inside as f64 >= ENCLOSED_MIN_FRACTION * b.len() as f64
    };
    // Smallest pieces first: each looks for its encloser among the clusters it touches.
    let mut order: Vec<usize> = (0..clusters.len()).collect();
    order.sort_by_key(|&c| (clusters[c].len(), c));
    for b in order {
        let n = clusters[b].len();
        if n == 0 || !(0..clusters.len()).any(|a| clusters[a].len() > n && holds(boxes[a], &clusters[b])) {
            continue;
        }
        // Per touching cluster: outline pixels of b that touch it.
        let mut touching: std::collections::BTreeMap<u32, usize> = std::collections::BTreeMap::new();
        let mut outline = 0usize;
        for &i in clusters[b].iter().filter(|&&i| on_outline(grid, &owner, i)) {
            outline += 1;
            let mut seen: Vec<u32> = Vec::new();
            for j in grid.window(i, r) {
                let o = owner[j as usize];
                if o != u32::MAX
                    && o as usize != b
                    && !seen.contains(&o)
                    && dist2(&points[i as usize], &points[j as usize]) <= d2
                {
                    seen.push(o);
                }
            }
            for o in seen {
                *touching.entry(o).or_default() += 1;
            }
        }
        let mut candidates: Vec<(u32, usize)> = touching
            .into_iter()
            .filter(|&(a, _)| clusters[a as usize].len() > n && holds(boxes[a as usize], &clusters[b]))
            .collect();
        candidates.sort_by_key(|&(a, _)| std::cmp::Reverse(clusters[a as usize].len()));
        for (a, contact) in candidates {
            let a = a as usize;
            let contact_fraction = contact as f64 / outline.max(1) as f64;
            let enclosed = encloses(grid, &clusters[a], &clusters[b]);
            if contact_fraction > MAX_ENCLOSED_CONTACT || !enclosed {
                continue;
            }
            let mut union: Vec<u32> = clusters[a].iter().chain(&clusters[b]).copied().collect();
            if !in_one_slab(points, &union, slab) {
                continue;
            }
            // Nothing from far behind the encloser: the stem a valve turns on shows through
            // its rim, and the union's 95th percentile does not see a piece that small.
            if let Some(outer) = refit_plane(points, &clusters[a]) {
                let back = |c: &[u32]| {
                    let mut d: Vec<f64> = c.iter().map(|&i| outer.distance(&points[i as usize])).collect();
                    let k = d.len() / 20;
                    *d.select_nth_unstable_by(k, f64::total_cmp).1
                };
                if back(&clusters[b]) < back(&clusters[a]) - BEHIND_TOLERANCE_M {
                    continue;
                }
            }
            union.sort_unstable();
            for &i in &clusters[b] {
                owner[i as usize] = a as u32;
            }
            clusters[a] = union;
            clusters[b] = Vec::new();
            let (x, y) = (boxes[a], boxes[b]);
            boxes[a] = (x.0.min(y.0), x.1.min(y.1), x.2.max(y.2), x.3.max(y.3));
            break;
        }
    }
    clusters.into_iter().filter(|c| !c.is_empty()).collect()
}

/// Whether at least [`ENCLOSED_MIN_FRACTION`] of the pixels of `inner` lie between pixels of
/// `outer` in their image row or in their image column.
fn encloses(grid: &Grid, outer: &[u32], inner: &[u32]) -> bool {
    let (mut rows, mut cols) = (vec![(usize::MAX, 0usize); grid.height], vec![(usize::MAX, 0usize); grid.width]);
    for &i in outer {
        let (u, v) = grid.uv(i);
        rows[v] = (rows[v].0.min(u), rows[v].1.max(u));
        cols[u] = (cols[u].0.min(v), cols[u].1.max(v));
    }
    let inside = inner
        .iter()
        .filter(|&&i| {
            let (u, v) = grid.uv(i);
            (rows[v].0..=rows[v].1).contains(&u) || (cols[u].0..=cols[u].1).contains(&v)
        })
        .count();
    inside as f64 >= ENCLOSED_MIN_FRACTION * inner.len() as f64
}

/// How two plane clusters meet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Seam {
    /// Normals within 15 degrees.
    Flat,
    Convex,
    Concave,
}

/// How two clusters meet: flat within 15 degrees, else by [`convex`].
fn seam(points: &[CloudPoint], a: &[u32], b: &[u32]) -> Seam {
    let (Some(pa), Some(pb)) = (refit_plane(points, a), refit_plane(points, b)) else { return Seam::Concave };
    let (na, nb) = (pa.normal, pb.normal);
    let cos = na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2];
    if cos >= 15f64.to_radians().cos() {
        Seam::Flat
    } else if convex(points, &na, &nb, a, b) {
        Seam::Convex
    } else {
        Seam::Concave
    }
}

/// Whether clusters `a` and `b` with plane normals `na`, `nb` (towards the sensor) meet in
/// a convex edge: `(n_a - n_b) . (c_a - c_b) > 0` for their centroids `c` (the sign is the
/// same for any points of two half-planes meeting along a line).
pub(super) fn convex(points: &[CloudPoint], na: &[f64; 3], nb: &[f64; 3], a: &[u32], b: &[u32]) -> bool {
    let centroid = |c: &[u32]| {
        let mut m = [0.0f64; 3];
        for &i in c {
            for k in 0..3 {
                m[k] += points[i as usize][k] as f64;
            }
        }
        m.map(|x| x / c.len() as f64)
    };
    let (ca, cb) = (centroid(a), centroid(b));
    (0..3).map(|k| (na[k] - nb[k]) * (ca[k] - cb[k])).sum::<f64>() > 0.0
}

/// Grows every cluster into the selected points that no cluster holds (curved or thin parts
/// next to a face: a wheel's rim tube, spokes and hub around the band its plane found, a
/// plate's edge faces), through depth- and colour-continuous steps, within
/// `absorb_slab_m` of the cluster's plane. Larger clusters grow first; each point joins at
/// most one cluster. A box's neighbouring face never joins: its points form their own cluster.
pub(super) fn absorb_leftovers(
    grid: &Grid,
    points: &[CloudPoint],
    colour: &Colour,
    selection: &Selection,
    clusters: &mut [Vec<u32>],
    params: &SuggestParams,
) {
    let mask = selection.mask();
    let mut owner = vec![u32::MAX; grid.len()];
    for (ci, c) in clusters.iter().enumerate() {
        for &i in c {
            owner[i as usize] = ci as u32;
        }
    }
    let mut order: Vec<usize> = (0..clusters.len()).collect();
    order.sort_by(|&a, &b| clusters[b].len().cmp(&clusters[a].len()).then(a.cmp(&b)));
    let d2 = params.cluster_distance_m * params.cluster_distance_m;
    let r = params.cluster_gap_px as usize;
    let slab = params.absorb_slab_m as f64;
    let mut stack = Vec::new();
    for ci in order {
        let Some(plane) = refit_plane(points, &clusters[ci]) else { continue };
        stack.clear();
        // Growth starts from the outline: inside, every neighbour is taken.
        stack.extend(clusters[ci].iter().copied().filter(|&i| on_outline(grid, &owner, i)));
        let mut grown = Vec::new();
        while let Some(i) = stack.pop() {
            let p = &points[i as usize];
            for j in grid.window(i, r) {
                let ju = j as usize;
                let q = &points[ju];
                if owner[ju] == u32::MAX
                    && mask[ju]
                    && is_finite(q)
                    && dist2(p, q) <= d2
                    && plane.distance(q).abs() <= slab
                    && colour.near(i, j)
                {
                    owner[ju] = ci as u32;
                    grown.push(j);
                    stack.push(j);
                }
            }
        }
        let c = &mut clusters[ci];
        c.extend(grown);
        c.sort_unstable();
    }
}

/// Whether pixel `i` has a 4-neighbour (or the image edge) that `owner` does not give to
/// its own cluster.
fn on_outline(grid: &Grid, owner: &[u32], i: u32) -> bool {
    let o = owner[i as usize];
    grid.neighbours4(i).iter().any(|j| j.is_none_or(|j| owner[j as usize] != o))
}

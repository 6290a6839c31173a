//! Ranked segment suggestions inside a selection: planes by RANSAC, split into clusters.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use surrogate_compute::ransac::refit_plane;
use surrogate_compute::types::is_finite;
use surrogate_compute::{Cloud, Kernels, Plane, Point3};

use super::{SegmentationError, Selection, approx_diameter_m};

/// Settings of [`suggest_segments`]. Distances in metres, angles in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuggestParams {
    /// A point belongs to a plane within this distance (the Kinect's noise at 1-1.5 m is a
    /// few millimetres, so 1 cm keeps a face whole without swallowing what stands on it).
    pub distance_threshold_m: f32,
    /// Plane hypotheses scored per extracted plane.
    pub hypotheses: u32,
    /// Seed of the hypothesis draws; plane `i` uses `seed + i`, so runs are reproducible.
    pub seed: u64,
    /// Planes extracted one after another, each from the points the earlier ones left.
    pub max_planes: u32,
    /// A point whose normal is farther than this from the plane's is not an inlier: a plane
    /// through one face of a box then cannot take the neighbouring face (design note 3).
    pub normal_max_angle_rad: f64,
    /// Points within the distance threshold but failing the normal test are added back when
    /// they lie within this many pixels of a normal-consistent inlier: window normals blur
    /// over a few pixels at every silhouette (and all around a wheel's round rim), and those
    /// pixels belong to the face. A box's other face stays out beyond this band.
    pub edge_band_px: u32,
    /// Two inliers are in one cluster when they are within `cluster_gap_px` in the pixel grid
    /// (so a dropped pixel does not split a face) and within this 3D distance.
    pub cluster_distance_m: f32,
    pub cluster_gap_px: u32,
    /// Clusters with fewer points are not suggested (and a plane with fewer inliers ends
    /// the extraction).
    pub min_cluster_points: u32,
    /// Hypotheses are scored on at most this many points of what remains (a spatially
    /// uniform subsample); inliers are then taken from all of them. Scoring is the heavy
    /// part and the fraction of inliers is what ranks hypotheses, so a few thousand points
    /// rank them as well as all of them.
    pub max_scored_points: u32,
    /// At most this many suggestions are returned.
    pub max_suggestions: u32,
    /// Two neighbouring points are in one cluster only when their colours point within this
    /// angle of each other in RGB (where the frame has colour): parts that lie in one plane
    /// (a drawer front flush with its cabinet, a knob on a bar) are told apart by colour,
    /// while shading, which scales a colour, does not split a part's lit and shaded faces.
    /// Raw pixels are compared, not smoothed ones, so a chain of blurred pixels cannot bridge
    /// an edge. Near-black pixels, whose direction noise swamps the angle, are compared by
    /// distance instead ([`DARK_MAX_STEP`]). 0 turns the test off.
    pub colour_max_angle_rad: f64,
    /// After all planes are extracted, each cluster takes in the depth-continuous,
    /// colour-continuous points that no plane took and that lie within this distance of its
    /// plane: the curved parts of a wheel (rim tube, spokes, hub) around the planar band a
    /// plane finds, and a plate's thin edge faces. 0 turns it off.
    pub absorb_slab_m: f32,
    /// Each plane's cluster is split into regions of one colour by their mean colours
    /// ([`super::regions::split_by_colour`]): parts in one plane that the pixel test cannot
    /// part along a long seam.
    pub split_by_colour: bool,
    /// A piece that a larger neighbour encloses in the image and touches along a small part
    /// of its outline joins it whatever their colours (a wheel's spokes and hub, painted
    /// unlike its rim and parted from it by colour); see [`MAX_ENCLOSED_CONTACT`]. Needs
    /// `absorb_slab_m` > 0.
    pub merge_enclosed: bool,
}

impl Default for SuggestParams {
    fn default() -> Self {
        Self {
            distance_threshold_m: 0.01,
            hypotheses: 256,
            seed: 0,
            max_planes: 8,
            normal_max_angle_rad: 30f64.to_radians(),
            edge_band_px: 2,
            cluster_distance_m: 0.02,
            cluster_gap_px: 2,
            min_cluster_points: 50,
            max_scored_points: 4096,
            max_suggestions: 16,
            colour_max_angle_rad: 6f64.to_radians(),
            absorb_slab_m: 0.02,
            split_by_colour: true,
            merge_enclosed: true,
        }
    }
}

impl SuggestParams {
    pub fn validate(&self) -> Result<(), SegmentationError> {
        let t = self.distance_threshold_m;
        if !(t.is_finite() && t > 0.0 && t <= 1.0) {
            return Err(SegmentationError::invalid("distance_threshold_m", format!("{t} must be in (0, 1] m")));
        }
        if !(1..=surrogate_compute::ransac::MAX_HYPOTHESES).contains(&self.hypotheses) {
            return Err(SegmentationError::invalid("hypotheses", format!("{} is outside 1..=100000", self.hypotheses)));
        }
        if !(1..=64).contains(&self.max_planes) {
            return Err(SegmentationError::invalid("max_planes", format!("{} is outside 1..=64", self.max_planes)));
        }
        let a = self.normal_max_angle_rad;
        if !(a.is_finite() && a > 0.0 && a <= std::f64::consts::FRAC_PI_2) {
            return Err(SegmentationError::invalid("normal_max_angle_rad", format!("{a} must be in (0, pi/2]")));
        }
        if self.edge_band_px > 8 {
            return Err(SegmentationError::invalid("edge_band_px", format!("{} is outside 0..=8", self.edge_band_px)));
        }
        let c = self.cluster_distance_m;
        if !(c.is_finite() && c > 0.0 && c <= 1.0) {
            return Err(SegmentationError::invalid("cluster_distance_m", format!("{c} must be in (0, 1] m")));
        }
        if !(1..=8).contains(&self.cluster_gap_px) {
            return Err(SegmentationError::invalid(
                "cluster_gap_px",
                format!("{} is outside 1..=8", self.cluster_gap_px),
            ));
        }
        if self.min_cluster_points < 3 {
            return Err(SegmentationError::invalid("min_cluster_points", "needs at least 3"));
        }
        if self.max_scored_points < 64 {
            return Err(SegmentationError::invalid("max_scored_points", "needs at least 64"));
        }
        if self.max_suggestions == 0 {
            return Err(SegmentationError::invalid("max_suggestions", "needs at least 1"));
        }
        let c = self.colour_max_angle_rad;
        if !(c.is_finite() && (0.0..=std::f64::consts::PI).contains(&c)) {
            return Err(SegmentationError::invalid("colour_max_angle_rad", format!("{c} must be in [0, pi]")));
        }
        let a = self.absorb_slab_m;
        if !(a.is_finite() && (0.0..=0.5).contains(&a)) {
            return Err(SegmentationError::invalid("absorb_slab_m", format!("{a} must be in [0, 0.5] m")));
        }
        Ok(())
    }
}

/// One suggested segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Suggestion {
    /// 0 for the best.
    pub rank: usize,
    /// Indices into the frame's organised cloud, ascending.
    pub indices: Vec<u32>,
    /// Least-squares plane of the cluster, normal towards the sensor (`d >= 0`).
    pub plane: Plane,
    /// Ranking score in [0, 1]; see [`suggest_segments`].
    pub score: f64,
    /// Mean of the cluster's points, sensor optical frame.
    pub centroid_m: [f64; 3],
    /// Largest distance between two of its points (approximate, see [`Selection::diameter_m`]).
    pub diameter_m: f64,
    /// RMS distance of its points to `plane`.
    pub rms_m: f64,
    /// Mean |cos| of the angle between its points' normals and the plane's normal (1 = flat).
    pub normal_consistency: f64,
    /// Fraction of the cluster's outline that is the selection's border: near 1 for a
    /// background plane cut by the rectangle, 0 for a part wholly inside it.
    pub border_fraction: f64,
    /// Distance of its pixel centroid from the selection's, over the selection's RMS pixel
    /// radius.
    pub center_offset: f64,
}

/// Steps through suggestions; `next` and `previous` wrap around (the supervisor toggles
/// with one key and comes back to the best).
#[derive(Debug, Clone, PartialEq)]
pub struct SuggestionCursor {
    suggestions: Vec<Suggestion>,
    current: usize,
}

impl SuggestionCursor {
    /// Starts at the best suggestion.
    pub fn new(suggestions: Vec<Suggestion>) -> Self {
        Self { suggestions, current: 0 }
    }

    pub fn current(&self) -> Option<&Suggestion> {
        self.suggestions.get(self.current)
    }

    pub fn index(&self) -> usize {
        self.current
    }

    #[allow(clippy::should_implement_trait, reason = "a cursor that wraps around, not an iterator")]
    pub fn next(&mut self) -> Option<&Suggestion> {
        if !self.suggestions.is_empty() {
            self.current = (self.current + 1) % self.suggestions.len();
        }
        self.current()
    }

    pub fn previous(&mut self) -> Option<&Suggestion> {
        if !self.suggestions.is_empty() {
            self.current = (self.current + self.suggestions.len() - 1) % self.suggestions.len();
        }
        self.current()
    }

    pub fn suggestions(&self) -> &[Suggestion] {
        &self.suggestions
    }

    pub fn len(&self) -> usize {
        self.suggestions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.suggestions.is_empty()
    }
}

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
    normals: &[Point3],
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
    let selected_points: Vec<Point3> = indices.iter().map(|&i| points[i as usize]).collect();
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

fn dist2(a: &Point3, b: &Point3) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

fn normal_cos(n: &Point3, plane: &Plane) -> f64 {
    (n[0] as f64 * plane.normal[0] + n[1] as f64 * plane.normal[1] + n[2] as f64 * plane.normal[2]).abs()
}

/// The tangent-plane hypothesis with the most normal-consistent inliers on a subsample.
fn best_plane(
    k: &dyn Kernels,
    points: &[Point3],
    normals: &[Point3],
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
    let sample: Vec<Point3> = (0..m).map(|j| points[pool[j * pool.len() / m] as usize]).collect();
    let sample_normals: Vec<Point3> = (0..m).map(|j| normals[pool[j * pool.len() / m] as usize]).collect();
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
#[allow(clippy::too_many_arguments)]
fn gather_inliers(
    grid: &Grid,
    points: &[Point3],
    normals: &[Point3],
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

/// Mean |cos| between a region's window normals and its own plane above which it is a flat
/// face: a curved part's shading band or a plate's thin edge strip stays below.
pub const FACE_MIN_NORMAL_CONSISTENCY: f64 = 0.97;

/// Two flat faces with normals this far apart across a concave seam are two parts.
pub const FACE_MIN_TURN_RAD: f64 = 8.0 * std::f64::consts::PI / 180.0;

/// [`super::regions::FaceTests`] on the frame's points and window normals.
struct FaceGeometry<'a> {
    points: &'a [Point3],
    normals: &'a [Point3],
}

impl super::regions::FaceTests for FaceGeometry<'_> {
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
fn connected_clusters(
    grid: &Grid,
    points: &[Point3],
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

/// Pixels whose RGB vector is shorter than this are "dark": their colour direction is
/// mostly noise, so they are compared by distance.
pub const DARK_NORM: f32 = 50.0;
/// The largest RGB distance between two neighbouring pixels of one part when either is dark.
pub const DARK_MAX_STEP: f32 = 40.0;

/// The colour-continuity test between two pixels; always true without colour.
#[derive(Debug)]
struct Colour<'a> {
    rgb: Option<&'a [u8]>,
    cos_min: f32,
}

impl<'a> Colour<'a> {
    fn new(rgb: Option<&'a [u8]>, max_angle_rad: f64) -> Self {
        Self { rgb: rgb.filter(|_| max_angle_rad > 0.0), cos_min: max_angle_rad.cos() as f32 }
    }

    fn near(&self, i: u32, j: u32) -> bool {
        let Some(rgb) = self.rgb else { return true };
        let px = |k: u32| {
            let o = 3 * k as usize;
            [f32::from(rgb[o]), f32::from(rgb[o + 1]), f32::from(rgb[o + 2])]
        };
        let (a, b) = (px(i), px(j));
        let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let (na, nb) =
            ((a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt(), (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt());
        if na.min(nb) < DARK_NORM {
            let d2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
            return d2 <= DARK_MAX_STEP * DARK_MAX_STEP;
        }
        dot >= self.cos_min * na * nb
    }
}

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
fn merge_coplanar_neighbours(
    grid: &Grid,
    points: &[Point3],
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
fn in_one_slab(points: &[Point3], idx: &[u32], slab_m: f64) -> bool {
    let Some(plane) = refit_plane(points, idx) else { return false };
    let mut dist: Vec<f64> = idx.iter().map(|&i| plane.distance(&points[i as usize]).abs()).collect();
    let k = (dist.len() * 95 / 100).min(dist.len() - 1);
    *dist.select_nth_unstable_by(k, f64::total_cmp).1 <= slab_m
}

/// At most this fraction of an enclosed piece's outline may touch its encloser for
/// [`merge_enclosed`] to join them. Spokes meet their rim only at their ends and show the
/// background around the rest; a valve's hub, ringed by spokes of the rim's colour, touches
/// it along up to 0.73 of its outline (measured on the busy box). An insert flush with its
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
fn merge_enclosed(
    grid: &Grid,
    points: &[Point3],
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

impl Colour<'_> {
    /// Whether two clusters have the same hue: the angle between their mean RGB vectors is
    /// at most [`MATERIAL_MAX_ANGLE_RAD`]. Shading scales a colour, so one material's lit and
    /// shaded faces agree; the means of thousands of pixels carry almost no noise, so far
    /// smaller differences count here than between two pixels. Without colour: true.
    fn same_material(&self, a: &[u32], b: &[u32]) -> bool {
        let Some(rgb) = self.rgb else { return true };
        let mean = |c: &[u32]| {
            let mut m = [0.0f64; 3];
            for &i in c {
                for k in 0..3 {
                    m[k] += f64::from(rgb[3 * i as usize + k]);
                }
            }
            m
        };
        let (ma, mb) = (mean(a), mean(b));
        let dot: f64 = (0..3).map(|k| ma[k] * mb[k]).sum();
        let norm = |m: &[f64; 3]| (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        let (na, nb) = (norm(&ma), norm(&mb));
        na > 0.0 && nb > 0.0 && dot >= MATERIAL_MAX_ANGLE_RAD.cos() * na * nb
    }
}

/// Hue difference below which two clusters count as one material (see `same_material`).
pub const MATERIAL_MAX_ANGLE_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// How two plane clusters meet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Seam {
    /// Normals within 15 degrees.
    Flat,
    Convex,
    Concave,
}

/// How two clusters meet: flat within 15 degrees, else by [`convex`].
fn seam(points: &[Point3], a: &[u32], b: &[u32]) -> Seam {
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
fn convex(points: &[Point3], na: &[f64; 3], nb: &[f64; 3], a: &[u32], b: &[u32]) -> bool {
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
fn absorb_leftovers(
    grid: &Grid,
    points: &[Point3],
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

/// What the score needs of the selection: its border and its pixel centre and spread.
#[derive(Debug)]
struct SelectionStats {
    /// Selected pixels next to a pixel with depth that is not selected, or to the image edge.
    border: Vec<bool>,
    center_px: (f64, f64),
    rms_radius_px: f64,
    count: usize,
}

impl SelectionStats {
    fn new(grid: &Grid, points: &[Point3], selection: &Selection, selected: &[u32]) -> Self {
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

fn describe(
    grid: &Grid,
    points: &[Point3],
    normals: &[Point3],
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

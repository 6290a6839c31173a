//! Grasps on a segment in the style of the PR2 cluster grasp planner (Hsiao et al., IROS 2010).
//!
//! Points standing apart from the rest (a depth pixel that noise carried into the segment) are
//! dropped first: the part's extents come from its extreme points.
//!
//! The segment's principal axes (PCA) and its surface normal give approach directions: along
//! the normal (face-on, closing across the part's narrow in-plane width) and along the in-plane
//! axes (edge grasps, closing across the part's thickness). For each approach the gripper is
//! rolled about it, slid along the part, and placed so the finger pads wrap `grasp_depth_m` of
//! the part. Each candidate is checked against the segment's points (fingers outside the part at
//! the required opening, palm clear of it, opening at most the gripper's maximum) and against
//! the segment's plane (the palm may not pass behind the part's face) and an optional support
//! plane; it is scored in [0, 1] from antipodality, normal alignment, width margin and pad
//! coverage, with the reason spelled out.
//!
//! Gripper frame (PR2 `*_gripper_tool_frame`): x = approach (palm to fingertips), y = closing
//! direction (fingers at +-y), z = x cross y; the origin is the centre between the finger pads.

use std::collections::BTreeMap;
use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::error::{PlannerError, Result};

/// A parallel-jaw gripper's geometry in its tool frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GripperGeometry {
    /// Largest opening between the pads, metres (PR2: 0.09).
    pub max_opening_m: f64,
    /// Pad length along x, ending at `pad_front_m`.
    pub pad_length_m: f64,
    /// x of the fingertips' front (relative to the tool frame origin).
    pub pad_front_m: f64,
    /// Finger length from the palm face to the front, metres (objects may enter this deep).
    pub finger_length_m: f64,
    /// Finger thickness along y and half height along z.
    pub finger_thickness_m: f64,
    pub finger_half_height_m: f64,
    /// Palm box behind the palm face: depth along x, half width (y), half height (z).
    pub palm_depth_m: f64,
    pub palm_half_width_m: f64,
    pub palm_half_height_m: f64,
    /// Clearance added on each side when opening around the part.
    pub clearance_m: f64,
}

impl GripperGeometry {
    /// The PR2 gripper (docs/pr2.md, Gripper: 0.09 m opening; fingertips 0.168-0.18 m ahead of
    /// the wrist, palm face about 0.08 m ahead of it).
    pub fn pr2() -> Self {
        GripperGeometry {
            max_opening_m: 0.09,
            pad_length_m: 0.03,
            pad_front_m: 0.012,
            finger_length_m: 0.1,
            finger_thickness_m: 0.012,
            finger_half_height_m: 0.011,
            palm_depth_m: 0.1,
            palm_half_width_m: 0.045,
            palm_half_height_m: 0.03,
            clearance_m: 0.004,
        }
    }
}

/// Grasp-planning settings.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspOptions {
    pub gripper: GripperGeometry,
    /// How deep the pads wrap the part from its near edge along the approach, metres.
    pub grasp_depth_m: f64,
    /// Rolls tried about each approach.
    pub rolls: usize,
    /// Lateral positions tried along the part (per approach).
    pub slides: usize,
    /// Most grasps returned.
    pub max_grasps: usize,
    /// Candidate evaluation uses at most this many points (a deterministic stride subsample).
    pub max_points: usize,
    /// Thickness a part is assumed to have behind its visible surface, metres.
    pub min_thickness_m: f64,
}

impl Default for GraspOptions {
    fn default() -> Self {
        GraspOptions {
            gripper: GripperGeometry::pr2(),
            grasp_depth_m: 0.02,
            rolls: 4,
            slides: 5,
            max_grasps: 20,
            max_points: 2000,
            min_thickness_m: 0.012,
        }
    }
}

/// A plane `normal . p + d = 0` (unit normal into free space).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: Unit<Vector3<f64>>,
    pub d: f64,
}

impl Plane {
    pub fn height(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.d
    }
}

/// A ranked grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct Grasp {
    /// Tool frame at the grasp, base frame.
    pub base_from_tool: Isometry3<f64>,
    /// Pre-grasp: backed off along -x by `standoff_m`.
    pub base_from_pregrasp: Isometry3<f64>,
    /// Opening to command before closing, metres.
    pub opening_m: f64,
    pub quality: f64,
    pub reason: String,
    /// Which family: "face" (approach along the normal) or "edge" (along an in-plane axis).
    pub family: &'static str,
}

/// Pre-grasp stand-off along the approach, metres.
pub const PREGRASP_STANDOFF_M: f64 = 0.1;

/// Centroid, unit axes by decreasing variance, and the variances.
pub type PrincipalAxes = (Point3<f64>, [Vector3<f64>; 3], [f64; 3]);

/// Principal axes of a point set: centroid and axes sorted by decreasing variance.
pub fn principal_axes(points: &[Point3<f64>]) -> Option<PrincipalAxes> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = cov.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let axes = idx.map(|i| eig.eigenvectors.column(i).into_owned().normalize());
    Some((Point3::from(c), axes, idx.map(|i| eig.eigenvalues[i])))
}

/// Neighbours a point's spacing is measured to, and how far past the typical spacing a point
/// may lie before it counts as isolated; isolated points are dropped only beyond
/// [`ISOLATED_MIN_M`] from their neighbours, so a sparse part keeps all of its points.
const ISOLATED_NEIGHBOURS: usize = 3;
const ISOLATED_SPACING_FACTOR: f64 = 5.0;
const ISOLATED_MIN_M: f64 = 0.01;

/// The points less those standing apart from the rest (statistical outlier removal, as PCL's
/// filter of that name): a point whose [`ISOLATED_NEIGHBOURS`]-th nearest neighbour is
/// farther than [`ISOLATED_SPACING_FACTOR`] times the median such distance, and farther than
/// [`ISOLATED_MIN_M`]. Extents (the part's box, the footprint, the slides) are taken from
/// the extreme points, so one depth pixel of the face behind a drawer's handle that noise
/// lifts into the handle's region would grow the handle's box and reject every grasp across
/// the bar, leaving only edge grasps.
fn without_isolated_points(pts: Vec<Point3<f64>>) -> Vec<Point3<f64>> {
    if pts.len() <= 2 * ISOLATED_NEIGHBOURS {
        return pts;
    }
    let coords: Vec<[f64; 3]> = pts.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&coords);
    let k = NonZeroUsize::new(ISOLATED_NEIGHBOURS + 1).unwrap_or(NonZeroUsize::MIN);
    // Squared distance to the k-th neighbour (the first found is the point itself).
    let spacing_sq: Vec<f64> = coords
        .par_iter()
        .map(|q| tree.nearest_n::<SquaredEuclidean>(q, k).iter().map(|m| m.distance).fold(0.0, f64::max))
        .collect();
    // The median by selection: the same element a full sort puts there, in linear time.
    let mut scratch = spacing_sq.clone();
    let mid = scratch.len() / 2;
    let (_, median_sq, _) = scratch.select_nth_unstable_by(mid, f64::total_cmp);
    let limit_sq = (*median_sq * ISOLATED_SPACING_FACTOR.powi(2)).max(ISOLATED_MIN_M.powi(2));
    let n = pts.len();
    let kept: Vec<Point3<f64>> =
        pts.into_iter().zip(spacing_sq).filter(|(_, d)| *d <= limit_sq).map(|(p, _)| p).collect();
    if kept.len() < n {
        tracing::debug!(dropped = n - kept.len(), of = n, limit_m = limit_sq.sqrt(), "isolated points dropped");
    }
    kept
}

/// Sensor noise allowance of the part's bounding box, metres.
const OBB_NOISE_M: f64 = 0.003;

/// An oriented box: centre, axes as columns, half extents.
#[derive(Debug, Clone, Copy)]
struct Obb {
    centre: Point3<f64>,
    axes: Matrix3<f64>,
    half: Vector3<f64>,
}

/// Cell size of the fill test, metres.
const FILL_CELL_M: f64 = 0.01;
/// A thin strip whose midline bows out by more than this share of its box's width is curved
/// (a stretch of a wheel's rim): its box holds the seen-empty inside of the curve.
const CURVED_STRIP_SAGITTA: f64 = 0.1;

/// The part's box: its smallest footprint rectangle (3 degree search) in the support plane,
/// from the plane up to the top; without a support, the smallest rectangle in the plane of the
/// two largest principal axes, kept only when the points fill most of it (a solid part, not a
/// ring) and, for a `thin` part, do not bow out across it (not a curved strip).
fn bounding_box(
    pts: &[Point3<f64>],
    c: &Point3<f64>,
    axes: &[Vector3<f64>; 3],
    support: Option<&Plane>,
    thin: bool,
) -> Option<Obb> {
    // The support box only for parts that stand on the support (a wheel on a panel above the
    // table does not reach down to it).
    let support = support.filter(|s| {
        let mut h: Vec<f64> = pts.iter().map(|p| s.height(p)).collect();
        h.sort_by(f64::total_cmp);
        h[h.len() / 50] < 0.03
    });
    let up = support.map_or(axes[2], |s| s.normal.into_inner());
    let u0 =
        (axes[0] - up * axes[0].dot(&up)).try_normalize(1e-6).unwrap_or_else(|| up.cross(&Vector3::x()).normalize());
    let v0 = up.cross(&u0);
    // (area, u, v, [u_min, u_max, v_min, v_max])
    type Rect = (f64, Vector3<f64>, Vector3<f64>, [f64; 4]);
    let mut best: Option<Rect> = None;
    for k in 0..30 {
        let th = (k as f64 * 3.0).to_radians();
        let (u, v) = (u0 * th.cos() + v0 * th.sin(), -u0 * th.sin() + v0 * th.cos());
        let (mut a0, mut a1, mut b0, mut b1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in pts {
            let d = p - c;
            let (x, y) = (d.dot(&u), d.dot(&v));
            a0 = a0.min(x);
            a1 = a1.max(x);
            b0 = b0.min(y);
            b1 = b1.max(y);
        }
        let area = (a1 - a0) * (b1 - b0);
        if best.as_ref().is_none_or(|b| area < b.0) {
            best = Some((area, u, v, [a0, a1, b0, b1]));
        }
    }
    let (_, u, v, [a0, a1, b0, b1]) = best?;
    let mid = c + u * (0.5 * (a0 + a1)) + v * (0.5 * (b0 + b1));
    let (centre, half_up) = match support {
        Some(s) => {
            let top = pts.iter().map(|p| s.height(p)).fold(f64::MIN, f64::max);
            if top <= 0.0 {
                return None;
            }
            (mid + up * (0.5 * top - s.height(&mid)), 0.5 * top)
        }
        None => {
            let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                let h = (p - c).dot(&up);
                (lo.min(h), hi.max(h))
            });
            // Solid only if the points fill most of the rectangle.
            let nx = (((a1 - a0) / FILL_CELL_M).ceil() as usize).clamp(1, 400);
            let ny = (((b1 - b0) / FILL_CELL_M).ceil() as usize).clamp(1, 400);
            let mut filled = vec![false; nx * ny];
            for p in pts {
                let d = p - c;
                let i = (((d.dot(&u) - a0) / FILL_CELL_M) as usize).min(nx - 1);
                let j = (((d.dot(&v) - b0) / FILL_CELL_M) as usize).min(ny - 1);
                filled[j * nx + i] = true;
            }
            let fill = filled.iter().filter(|f| **f).count() as f64 / filled.len() as f64;
            if fill < 0.6 || (thin && curved_strip(pts, c, &u, &v, a1 - a0, b1 - b0)) {
                return None;
            }
            (mid + up * (0.5 * (lo + hi) - (mid - c).dot(&up)), 0.5 * (hi - lo))
        }
    };
    let half = Vector3::new(0.5 * (a1 - a0), 0.5 * (b1 - b0), half_up).map(|x| (x - OBB_NOISE_M).max(5e-4));
    Some(Obb { centre, axes: Matrix3::from_columns(&[u, v, up]), half })
}

/// Whether the points' midline along the rectangle's longer side (`u` or `v`, of lengths
/// `len_u`, `len_v`) bows out by more than [`CURVED_STRIP_SAGITTA`] of its width: a least-squares
/// parabola across the strip, its sagitta over the strip's length.
fn curved_strip(
    pts: &[Point3<f64>],
    c: &Point3<f64>,
    u: &Vector3<f64>,
    v: &Vector3<f64>,
    len_u: f64,
    len_v: f64,
) -> bool {
    let (along, across, length, width) = if len_u >= len_v { (u, v, len_u, len_v) } else { (v, u, len_v, len_u) };
    // Normal equations of w = a s^2 + b s + k.
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for p in pts {
        let d = p - c;
        let (s, w) = (d.dot(along), d.dot(across));
        let basis = Vector3::new(s * s, s, 1.0);
        m += basis * basis.transpose();
        r += basis * w;
    }
    let Some(coef) = m.lu().solve(&r) else { return false };
    coef.x.abs() * (0.5 * length).powi(2) > CURVED_STRIP_SAGITTA * width
}

/// Separating-axis test of two oriented boxes.
fn obb_overlap(a: &Obb, b: &Obb) -> bool {
    let t = b.centre - a.centre;
    let mut candidates: Vec<Vector3<f64>> = Vec::with_capacity(15);
    for i in 0..3 {
        candidates.push(a.axes.column(i).into_owned());
        candidates.push(b.axes.column(i).into_owned());
    }
    for i in 0..3 {
        for j in 0..3 {
            if let Some(v) = a.axes.column(i).cross(&b.axes.column(j)).try_normalize(1e-9) {
                candidates.push(v);
            }
        }
    }
    let radius = |o: &Obb, l: &Vector3<f64>| (0..3).map(|k| o.half[k] * o.axes.column(k).dot(l).abs()).sum::<f64>();
    candidates.iter().all(|l| t.dot(l).abs() <= radius(a, l) + radius(b, l))
}

/// True if a finger or the palm of the gripper at `base_from_tool`, opened to `opening`,
/// overlaps the box.
fn gripper_hits_box(base_from_tool: &Isometry3<f64>, opening: f64, g: &GripperGeometry, part: &Obb) -> bool {
    let x_back = g.pad_front_m - g.finger_length_m;
    let r = *base_from_tool.rotation.to_rotation_matrix().matrix();
    let mk = |cx: f64, cy: f64, hx: f64, hy: f64, hz: f64| Obb {
        centre: base_from_tool * Point3::new(cx, cy, 0.0),
        axes: r,
        half: Vector3::new(hx, hy, hz),
    };
    let fx = 0.5 * (x_back + g.pad_front_m);
    let fhx = 0.5 * (g.pad_front_m - x_back);
    let fy = 0.5 * opening + 0.5 * g.finger_thickness_m;
    let boxes = [
        mk(fx, fy, fhx, 0.5 * g.finger_thickness_m, g.finger_half_height_m),
        mk(fx, -fy, fhx, 0.5 * g.finger_thickness_m, g.finger_half_height_m),
        mk(x_back - 0.5 * g.palm_depth_m, 0.0, 0.5 * g.palm_depth_m, g.palm_half_width_m, g.palm_half_height_m),
    ];
    boxes.iter().any(|b| obb_overlap(b, part))
}

fn rotation_from_xy(x: &Vector3<f64>, y: &Vector3<f64>) -> UnitQuaternion<f64> {
    let z = x.cross(y);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[*x, *y, z])))
}

struct Eval {
    opening: f64,
    /// Shift along y that centres the fingers on the part (a parallel gripper self-centres).
    y_mid: f64,
    q_antipodal: f64,
    q_coverage: f64,
}

/// Checks one candidate against the points (in the tool frame). None = rejected.
fn evaluate(local: &[Point3<f64>], g: &GripperGeometry) -> std::result::Result<Eval, &'static str> {
    let x_back = g.pad_front_m - g.finger_length_m;
    let pad_back = g.pad_front_m - g.pad_length_m;
    let (mut y_lo, mut y_hi) = (f64::MAX, f64::MIN);
    let mut in_pad = 0usize;
    for p in local {
        if p.x < x_back
            && p.x > x_back - g.palm_depth_m
            && p.y.abs() < g.palm_half_width_m
            && p.z.abs() < g.palm_half_height_m
        {
            return Err("palm hits the part");
        }
        if p.x > g.pad_front_m + g.clearance_m || p.x < x_back || p.z.abs() > g.finger_half_height_m + g.clearance_m {
            continue;
        }
        y_lo = y_lo.min(p.y);
        y_hi = y_hi.max(p.y);
        if p.x >= pad_back {
            in_pad += 1;
        }
    }
    if in_pad < 5 {
        return Err("pads miss the part");
    }
    let y_mid = 0.5 * (y_lo + y_hi);
    let half_open = 0.5 * (y_hi - y_lo);
    let opening = 2.0 * (half_open + g.clearance_m);
    if opening > g.max_opening_m {
        return Err("part wider than the gripper opens");
    }
    // Contact bands: points near each pad's inner face, inside the pad's extent.
    let band = 0.008;
    let (mut nl, mut nr) = (0usize, 0usize);
    let (mut cl, mut cr) = (Vector3::zeros(), Vector3::zeros());
    for p in local {
        if p.x < pad_back || p.x > g.pad_front_m || p.z.abs() > g.finger_half_height_m {
            continue;
        }
        let y = p.y - y_mid;
        if y > half_open - band {
            nl += 1;
            cl += Vector3::new(p.x, y, p.z);
        }
        if y < -half_open + band {
            nr += 1;
            cr += Vector3::new(p.x, y, p.z);
        }
    }
    if nl == 0 || nr == 0 {
        return Err("one finger has no contact");
    }
    let (cl, cr) = (cl / nl as f64, cr / nr as f64);
    // Antipodal: contact centroids face each other along y; balance of the two contacts.
    let lateral = ((cl.x - cr.x).powi(2) + (cl.z - cr.z).powi(2)).sqrt();
    let align = (1.0 - lateral / g.pad_length_m).clamp(0.0, 1.0);
    let balance = nl.min(nr) as f64 / nl.max(nr) as f64;
    let q_antipodal = align * (0.5 + 0.5 * balance);
    let q_coverage = (in_pad as f64 / 20.0).min(1.0);
    Ok(Eval { opening, y_mid, q_antipodal, q_coverage })
}

/// Grasps on `segment` (base frame), best first. `normal` is the segment's surface normal
/// pointing towards the robot; `support` is the plane the part stands on, if any.
pub fn plan_grasps(
    segment: &[Point3<f64>],
    normal: &Vector3<f64>,
    support: Option<&Plane>,
    options: &GraspOptions,
) -> Result<Vec<Grasp>> {
    if segment.len() < 10 {
        return Err(PlannerError::invalid("segment", format!("has {} points, need at least 10", segment.len())));
    }
    if let Some(i) = segment.iter().position(|p| !p.coords.iter().all(|v| v.is_finite())) {
        return Err(PlannerError::invalid(format!("segment[{i}]"), "is not finite"));
    }
    let n = Unit::try_new(*normal, 1e-9)
        .filter(|_| normal.iter().all(|v| v.is_finite()))
        .ok_or_else(|| PlannerError::invalid("plane_normal", "must be a finite non-zero vector"))?;
    let stride = segment.len().div_ceil(options.max_points.max(10));
    let pts: Vec<Point3<f64>> = segment.iter().step_by(stride).copied().collect();
    let pts = without_isolated_points(pts);
    let Some((c, axes, _)) = principal_axes(&pts) else {
        return Err(PlannerError::invalid("segment", "degenerate"));
    };
    // A single view sees only the front of a thin part: it is taken to extend at least
    // `min_thickness_m` behind its visible surface, so no finger is placed inside its back.
    // Only parts that look thin along the normal get it; a box's visible faces already span
    // its depth (and its bounding box stands in for the back).
    let seen_thickness = {
        let mut h: Vec<f64> = pts.iter().map(|p| (p - c).dot(&n)).collect();
        h.sort_by(f64::total_cmp);
        h[h.len() * 49 / 50] - h[h.len() / 50]
    };
    let thin = options.min_thickness_m > 0.0 && seen_thickness < 2.0 * options.min_thickness_m;
    let pts: Vec<Point3<f64>> =
        if thin { pts.iter().flat_map(|p| [*p, p - n.into_inner() * options.min_thickness_m]).collect() } else { pts };
    // In-plane axes: principal axes with the normal component removed.
    let mut in_plane: Vec<Vector3<f64>> = Vec::new();
    for a in &axes {
        let v = a - n.into_inner() * a.dot(&n);
        if v.norm() > 0.3 && in_plane.iter().all(|u| u.dot(&v.normalize()).abs() < 0.9) {
            in_plane.push(v.normalize());
        }
        if in_plane.len() == 2 {
            break;
        }
    }
    if in_plane.len() < 2 {
        let u = n.cross(&axes[0]).try_normalize(1e-9).unwrap_or_else(|| n.cross(&Vector3::z()).normalize());
        in_plane = vec![u, n.cross(&u)];
    }
    let (e1, e2) = (in_plane[0], in_plane[1]);
    // Segment footprint in its plane, for the plane check.
    let coords = |p: &Point3<f64>| {
        let d = p - c;
        (d.dot(&e1), d.dot(&e2), d.dot(&n))
    };
    let (mut u_lo, mut u_hi, mut v_lo, mut v_hi) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &pts {
        let (u, v, _) = coords(p);
        u_lo = u_lo.min(u);
        u_hi = u_hi.max(u);
        v_lo = v_lo.min(v);
        v_hi = v_hi.max(v);
    }
    let g = &options.gripper;
    // The part's bounding box, shrunk by the sensor noise: a single view sees only the near
    // faces, and the box stands in for the unseen rest (as the cluster planner's bounding box
    // does). Fingers and palm must stay outside it. Hollow parts (wheels: the box would cover
    // the hole the fingers reach through) keep the points-only check.
    // A thin curved strip (a stretch of a wheel's rim) gets no box: the box would span the
    // inside of its curve, which the camera sees empty, and a finger there is no collision.
    let obb = bounding_box(&pts, &c, &axes, support, thin);
    // Approaches: against the normal (face), and along each principal axis unless it comes
    // from behind the part or duplicates the face approach.
    let nn = n.into_inner();
    let mut approaches: Vec<(Vector3<f64>, &'static str)> = vec![(-nn, "face")];
    // The bounding box's axes too: on a support plane they are the part's faces.
    let mut dirs: Vec<Vector3<f64>> = axes.to_vec();
    if let Some(b) = &obb {
        for k in 0..3 {
            let d = b.axes.column(k).into_owned();
            if dirs.iter().all(|u| u.dot(&d).abs() < 0.97) {
                dirs.push(d);
            }
        }
    }
    for ax in &dirs {
        for a in [*ax, -*ax] {
            let an = a.dot(&nn);
            if !(-0.9..=0.5).contains(&an) {
                continue;
            }
            approaches.push((a, if an < -0.5 { "face" } else { "edge" }));
        }
    }
    // Approaches are independent: evaluated in parallel, merged in their fixed order (the
    // stable sort below keeps the ranking deterministic).
    let per_approach: Vec<(Vec<Grasp>, BTreeMap<&'static str, usize>)> = approaches
        .par_iter()
        .map(|&(a, family)| {
    let mut out = Vec::new();
    let mut local = Vec::with_capacity(pts.len());
    let mut local_along: Vec<f64> = Vec::with_capacity(pts.len());
    let mut rejected: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut reject = |why: &'static str| *rejected.entry(why).or_default() += 1;
    {
        // Roll reference: the normal (closing across the thickness) for edge approaches, the
        // widest in-plane axis for face approaches.
        let b1 = if family == "face" { e1 } else { nn };
        let b1 = (b1 - a * b1.dot(&a)).try_normalize(1e-6).unwrap_or_else(|| (e2 - a * e2.dot(&a)).normalize());
        let b2 = a.cross(&b1).normalize();
        // The near side as a low percentile, not the minimum: noise would pull the minimum
        // several sigma towards the gripper and leave the pads short of the part.
        let mut along: Vec<f64> = pts.iter().map(|p| (p - c).dot(&a)).collect();
        along.sort_by(f64::total_cmp);
        let s_min = along[along.len() / 50];
        let (w_lo, w_hi) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            let w = (p - c).dot(&b2);
            (lo.min(w), hi.max(w))
        });
        // Closing directions: uniform rolls plus the principal axes seen across the approach.
        let mut closings: Vec<Vector3<f64>> = (0..options.rolls.max(1))
            .map(|ri| {
                let ang = std::f64::consts::PI * ri as f64 / options.rolls.max(1) as f64;
                b1 * ang.cos() + b2 * ang.sin()
            })
            .collect();
        for ax in &dirs {
            if let Some(y) = (ax - a * ax.dot(&a)).try_normalize(0.3)
                && closings.iter().all(|u| u.dot(&y).abs() < 0.99)
            {
                closings.push(y);
            }
        }
        for si in 0..options.slides.max(1) {
            let f = if options.slides <= 1 { 0.5 } else { 0.15 + 0.7 * si as f64 / (options.slides - 1) as f64 };
            let slide = w_lo + (w_hi - w_lo) * f;
            for y in &closings {
                let y = *y;
                // Fingertips pass the part's near side by `grasp_depth_m`, measured where the
                // fingers are (the finger slab at this slide), not over the whole part: an edge
                // at an angle to the approach is nearer at one end.
                let zdir = a.cross(&y);
                let lateral = b2 * slide;
                local_along.clear();
                local_along.extend(
                    pts.iter()
                        .filter(|p| ((*p - c) - lateral).dot(&zdir).abs() <= g.finger_half_height_m + 0.005)
                        .map(|p| (p - c).dot(&a)),
                );
                if local_along.len() < 5 {
                    reject("pads miss the part");
                    continue;
                }
                let k = local_along.len() / 50;
                let s_near = *local_along.select_nth_unstable_by(k, f64::total_cmp).1;
                let k_far = local_along.len() - 1 - local_along.len() / 50;
                let s_far = *local_along.select_nth_unstable_by(k_far, f64::total_cmp).1;
                let _ = s_min;
                // A part thinner than twice the depth is wrapped to its middle, so the pads stay
                // on it rather than closing behind it.
                let depth = if thin {
                    options.grasp_depth_m.min(0.5 * (s_far - s_near)).max(0.004)
                } else {
                    options.grasp_depth_m
                };
                let origin = c + a * (s_near + depth - g.pad_front_m) + lateral;
                let rot = rotation_from_xy(&a, &y);
                let base_from_tool = Isometry3::from_parts(Translation3::from(origin.coords), rot);
                let tool_from_base = base_from_tool.inverse();
                local.clear();
                local.extend(pts.iter().map(|p| tool_from_base * p));
                let eval = match evaluate(&local, g) {
                    Ok(e) => e,
                    Err(why) => {
                        reject(why);
                        continue;
                    }
                };
                let base_from_tool = base_from_tool * Translation3::new(0.0, eval.y_mid, 0.0);
                if let Some(obb) = &obb
                    && gripper_hits_box(&base_from_tool, eval.opening, g, obb)
                {
                    reject("gripper inside the part's bounding box");
                    continue;
                }
                // Palm corners against the segment's plane and the support plane.
                let x_back = g.pad_front_m - g.finger_length_m;
                let mut plane_ok = true;
                for &dx in &[x_back, x_back - g.palm_depth_m] {
                    for &dy in &[-g.palm_half_width_m, g.palm_half_width_m] {
                        for &dz in &[-g.palm_half_height_m, g.palm_half_height_m] {
                            let corner = base_from_tool * Point3::new(dx, dy, dz);
                            let (u, v, h) = coords(&corner);
                            if h < -0.005 && u > u_lo - 0.01 && u < u_hi + 0.01 && v > v_lo - 0.01 && v < v_hi + 0.01 {
                                plane_ok = false;
                            }
                        }
                    }
                }
                let mut support_ok = true;
                if let Some(s) = support {
                    for &dx in &[g.pad_front_m, x_back - g.palm_depth_m] {
                        for &dy in
                            &[-(eval.opening * 0.5 + g.finger_thickness_m), eval.opening * 0.5 + g.finger_thickness_m]
                        {
                            for &dz in &[-g.palm_half_height_m, g.palm_half_height_m] {
                                if s.height(&(base_from_tool * Point3::new(dx, dy, dz))) < 0.005 {
                                    support_ok = false;
                                }
                            }
                        }
                    }
                }
                if !plane_ok || !support_ok {
                    reject(if plane_ok { "support plane" } else { "segment plane" });
                    continue;
                }
                let q_normal = a.dot(&n).abs().max(y.dot(&n).abs());
                let q_width = ((g.max_opening_m - eval.opening) / (0.5 * g.max_opening_m)).clamp(0.0, 1.0);
                let centred = 1.0 - (f - 0.5).abs();
                // Squared to the part's box: closing and approach along its axes (its faces).
                let q_box = obb.as_ref().map_or(0.5, |b| {
                    let best = |v: &Vector3<f64>| (0..3).map(|k| b.axes.column(k).dot(v).abs()).fold(0.0, f64::max);
                    best(&y) * best(&a)
                });
                let quality = (0.3 * eval.q_antipodal
                    + 0.2 * q_normal
                    + 0.2 * q_width
                    + 0.2 * q_box
                    + 0.05 * eval.q_coverage
                    + 0.05 * centred)
                    .clamp(0.0, 1.0);
                let reason = format!(
                    "{family} grasp: opening {:.3} m of {:.3} (width score {q_width:.2}), antipodal {:.2}, \
                     normal alignment {q_normal:.2}, squared to the part {q_box:.2}, pad coverage {:.2}, centred {centred:.2}",
                    eval.opening, g.max_opening_m, eval.q_antipodal, eval.q_coverage
                );
                let base_from_pregrasp = base_from_tool * Translation3::new(-PREGRASP_STANDOFF_M, 0.0, 0.0);
                out.push(Grasp {
                    base_from_tool,
                    base_from_pregrasp,
                    opening_m: eval.opening,
                    quality,
                    reason,
                    family,
                });
            }
        }
    }
    (out, rejected)
        })
        .collect();
    let mut out = Vec::new();
    let mut rejected: BTreeMap<&'static str, usize> = BTreeMap::new();
    for (g, r) in per_approach {
        out.extend(g);
        for (k, v) in r {
            *rejected.entry(k).or_default() += v;
        }
    }
    tracing::debug!(?rejected, kept = out.len(), "grasp candidates");
    out.sort_by(|a, b| b.quality.total_cmp(&a.quality));
    out.truncate(options.max_grasps);
    Ok(out)
}

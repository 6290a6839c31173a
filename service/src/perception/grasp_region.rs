//! The grasp region's geometry, pure: what the fingers close on at the affordance's grasp point
//! (the segment there, or a handle standing out of it towards the camera) and what they may
//! touch doing so, in the robot's base frame.

use nalgebra::{Isometry3, Matrix3, Point3 as NPoint3, Vector3 as NVector3};

/// The grasp region: points this close to the affordance's grasp point, on the segment
/// or standing out of its plane towards the camera by this much (handles, knobs).
const GRASP_REGION_RADIUS_M: f64 = 0.06;
const PROTRUSION_MIN_M: f64 = 0.005;
const PROTRUSION_MAX_M: f64 = 0.06;
const MIN_REGION_POINTS: usize = 30;
/// A handle: its long axis at least this many times its width (principal spreads).
const HANDLE_ASPECT: f64 = 2.0;

/// Where the affordance wants the hand: its grasp point and, for a revolute joint, the axis
/// (a point on it and its direction), base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspTarget {
    pub grasp_point: NPoint3<f64>,
    pub revolute_axis: Option<(NPoint3<f64>, NVector3<f64>)>,
}

/// A segment's plane, from one principal-axes decomposition of its points.
struct SegmentPlane {
    centroid: NVector3<f64>,
    /// Unit, the smallest principal direction, pointing at the eye.
    normal: NVector3<f64>,
    /// Whether the points lie about that plane ([`FACE_FLATNESS_MAX`]).
    face: bool,
}

/// The plane of a point set seen from `eye`; None with fewer than three points.
fn segment_plane(points: &[NPoint3<f64>], eye: &NPoint3<f64>) -> Option<SegmentPlane> {
    if points.len() < 3 {
        return None;
    }
    let (c, eig) = spread(points);
    let i = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(i).into_owned();
    let n = if n.dot(&(eye.coords - c)) < 0.0 { -n } else { n };
    let v = sorted_variances(&eig);
    (n.norm() > 0.5).then(|| SegmentPlane {
        centroid: c,
        normal: n.normalize(),
        face: v[0] <= FACE_FLATNESS_MAX * v[1],
    })
}

/// What the hand closes on (grasp candidates come from `points`, whose plane has `normal`)
/// and what its fingers may touch doing so.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspRegion {
    pub points: Vec<NPoint3<f64>>,
    pub normal: NVector3<f64>,
    pub touchable: Vec<NPoint3<f64>>,
}

/// The centroid of a point set and the eigen decomposition of its scatter matrix.
fn spread(points: &[NPoint3<f64>]) -> (NVector3<f64>, nalgebra::SymmetricEigen<f64, nalgebra::U3>) {
    let c = points.iter().fold(NVector3::zeros(), |a, p| a + p.coords) / points.len().max(1) as f64;
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p.coords - c;
        a + d * d.transpose()
    });
    (c, cov.symmetric_eigen())
}

/// A segment is a face, that a handle can stand out of, when its spread along its normal is
/// at most this share of its spread along its second axis (variances). Flat faces lie far
/// below it and the tiles a manual supervisor paints over a valve's rim far above: two
/// directions fit those about equally well, so their least spread can swing from one frame
/// to the next and is no normal to grasp along.
const FACE_FLATNESS_MAX: f64 = 0.25;

/// The variances along the principal axes, least first.
fn sorted_variances(eig: &nalgebra::SymmetricEigen<f64, nalgebra::U3>) -> [f64; 3] {
    let mut v = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
    v.sort_by(f64::total_cmp);
    v
}

/// For a segment that is no face, the surface the hand meets at a revolute part's grasp point:
/// the rim's outside, away from the axis (the direction a rim's least spread points along
/// where it is well defined). None when the point is on the axis or the joint is not revolute.
fn radial_normal(t: &GraspTarget) -> Option<NVector3<f64>> {
    let (axis_point, axis_direction) = t.revolute_axis?;
    let axis = axis_direction.try_normalize(1e-9)?;
    let out = t.grasp_point - axis_point;
    (out - axis * out.dot(&axis)).try_normalize(0.01)
}

/// A point set much longer than it is wide (a bar, not a knob).
fn elongated(points: &[NPoint3<f64>]) -> bool {
    let v = sorted_variances(&spread(points).1);
    v[1] > 0.0 && (v[2] / v[1]).sqrt() >= HANDLE_ASPECT
}

/// A camera-frame cloud point in the base frame; None where the pixel has no depth.
pub fn point_in_base(base_from_camera: &Isometry3<f64>, p: &[f32; 3]) -> Option<NPoint3<f64>> {
    p.iter()
        .all(|c| c.is_finite())
        .then(|| base_from_camera * NPoint3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
}

/// The points of a frame's cloud at `indices` that have depth, in the base frame.
pub fn points_in_base(base_from_camera: &Isometry3<f64>, cloud: &[[f32; 3]], indices: &[u32]) -> Vec<NPoint3<f64>> {
    indices.iter().filter_map(|&i| point_in_base(base_from_camera, &cloud[i as usize])).collect()
}

/// What the fingers should close on: the frame's points within [`GRASP_REGION_RADIUS_M`] of
/// the target's grasp point that are on the segment (`segment`, indices into the camera-frame
/// `cloud`) or stand out of its plane towards the camera (a drawer's handle, a knob); with too
/// few, the whole segment; without a target, the whole segment. Also the segment plane's normal
/// (towards the camera); for a segment that is no face, grasped on a revolute part, the
/// direction from the axis to the point. None when the segment has fewer than three points.
pub fn grasp_region(
    cloud: &[[f32; 3]],
    segment: &[u32],
    base_from_camera: &Isometry3<f64>,
    target: Option<&GraspTarget>,
) -> Option<GraspRegion> {
    let segment_points = points_in_base(base_from_camera, cloud, segment);
    let eye = NPoint3::from(base_from_camera.translation.vector);
    let SegmentPlane { centroid, normal, face } = segment_plane(&segment_points, &eye)?;
    let Some(target) = target else {
        return Some(GraspRegion { touchable: segment_points.clone(), points: segment_points, normal });
    };
    let normal = if face { normal } else { radial_normal(target).unwrap_or(normal) };
    let on_segment: std::collections::HashSet<u32> = segment.iter().copied().collect();
    let camera_from_base = base_from_camera.inverse();
    let g_cam = camera_from_base * target.grasp_point;
    let r2 = GRASP_REGION_RADIUS_M * GRASP_REGION_RADIUS_M;
    let (mut region, mut protruding, mut ball) = (Vec::new(), Vec::new(), Vec::new());
    for (i, p) in cloud.iter().enumerate() {
        let p = NPoint3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if !p.coords.iter().all(|c| c.is_finite()) || (p - g_cam).norm_squared() > r2 {
            continue;
        }
        let p = base_from_camera * p;
        ball.push(p);
        let height = (p.coords - centroid).dot(&normal);
        if (PROTRUSION_MIN_M..PROTRUSION_MAX_M).contains(&height) {
            protruding.push(p);
        } else if on_segment.contains(&(i as u32)) {
            region.push(p);
        }
    }
    // A bar standing out of the face at the grasp point (a handle) is what the hand takes;
    // else the face around the point; else the whole segment. The fingers may touch the
    // segment and whatever is within reach of the grasp point (a box's sides as the fingers
    // straddle its top); the other links may not.
    let mut touchable = segment_points.clone();
    touchable.extend(ball);
    let points = if face && protruding.len() >= MIN_REGION_POINTS && elongated(&protruding) {
        protruding
    } else {
        region.extend(protruding);
        if region.len() < MIN_REGION_POINTS { segment_points } else { region }
    };
    Some(GraspRegion { points, normal, touchable })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The camera side (-x) of a wheel's rim: a torus of major radius `major_m` and tube
    /// `tube_m` about the axis x, on a regular grid of angles.
    fn wheel_front(major_m: f64, tube_m: f64) -> Vec<NPoint3<f64>> {
        let mut out = Vec::new();
        for i in 0..360 {
            let a = std::f64::consts::TAU * f64::from(i) / 360.0;
            for j in 0..=12 {
                let b = std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * f64::from(j) / 12.0;
                let radial = NVector3::new(0.0, a.cos(), a.sin());
                let normal = radial * b.cos() + NVector3::new(-1.0, 0.0, 0.0) * b.sin().abs();
                out.push(NPoint3::from(radial * major_m + normal * tube_m));
            }
        }
        out
    }

    fn face(points: &[NPoint3<f64>]) -> bool {
        segment_plane(points, &NPoint3::new(-1.0, 0.0, 1.5)).expect("enough points").face
    }

    #[test]
    fn a_face_is_flat_and_the_manual_selection_on_a_valve_rim_is_not() {
        // A drawer's front, 25 x 37 cm, with 2 mm of depth ripple.
        let front: Vec<NPoint3<f64>> = (0..50)
            .flat_map(|i| (0..74).map(move |j| (i, j)))
            .map(|(i, j)| {
                NPoint3::new(0.002 * f64::from((i * 7 + j * 3) % 5) / 4.0, 0.005 * f64::from(i), 0.005 * f64::from(j))
            })
            .collect();
        assert!(face(&front));
        // The whole wheel, as the approve level's segment has it.
        assert!(face(&wheel_front(0.12, 0.01)));
        // The tiles the manual supervisor painted over the valve's rim, recorded from a run.
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/valve_manual_segment.txt"))
            .unwrap_or_else(|e| panic!("valve_manual_segment.txt: {e}"));
        let rim: Vec<NPoint3<f64>> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                NPoint3::new(v[0], v[1], v[2])
            })
            .collect();
        assert_eq!(rim.len(), 1393);
        assert!(!face(&rim));
    }

    #[test]
    fn the_normal_of_a_rim_is_away_from_the_axis() {
        let valve = GraspTarget {
            grasp_point: NPoint3::new(0.765, 0.052, 1.119),
            revolute_axis: Some((NPoint3::new(0.77, 0.17, 1.12), NVector3::new(1.0, 0.0, 0.0))),
        };
        let n = radial_normal(&valve).expect("a grasp point off the axis has an outside");
        assert!((n - NVector3::new(0.0, -1.0, 0.0)).norm() < 0.01, "{n:?}");
        // On the axis there is no outside; a drawer has none either.
        assert!(radial_normal(&GraspTarget { grasp_point: NPoint3::new(0.7, 0.17, 1.12), ..valve }).is_none());
        assert!(radial_normal(&GraspTarget { revolute_axis: None, ..valve }).is_none());
    }
}

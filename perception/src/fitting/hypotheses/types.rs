//! What [`fit_joint_models`](super::fit_joint_models) takes and gives: the segment, the hypotheses, and
//! why a chain or the whole fit gave none.

use nalgebra::Vector3;

use crate::fitting::circle2d::CircleMethod;
use crate::fitting::geometry::PlaneSource;
use crate::fitting::{FitError, check_point, check_positive, unit_direction};

/// The selected segment, as segmentation reports it (camera frame).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentInfo {
    /// Normal of the segment's best-fit plane (any sign; oriented towards the camera internally).
    pub plane_normal: Vector3<f64>,
    pub plane_point_m: Vector3<f64>,
    pub centroid_m: Vector3<f64>,
    /// The thesis's selection diameter: the largest distance between two selected points.
    pub diameter_m: f64,
    /// One-sigma uncertainty of `plane_normal`.
    pub plane_normal_std_rad: f64,
    /// The segment's points, when available: they locate grasp points and test whether an edge
    /// runs along the segment's boundary. Without them the centroid and diameter stand in.
    pub points_m: Option<Vec<Vector3<f64>>>,
    /// Unit vector against gravity, camera frame, when the camera's pose is known: a panel
    /// tilted from level is hinged along its one level line (`off_level_hinge_factor`).
    pub up_in_camera: Option<Vector3<f64>>,
}

impl SegmentInfo {
    /// Builds the segment description from its points: PCA plane, centroid and the exact
    /// diameter (O(n^2); segments are a few thousand points after downsampling).
    pub fn from_points(points_m: Vec<Vector3<f64>>) -> Result<Self, FitError> {
        let plane = crate::fitting::geometry::fit_plane_pca(&points_m)?;
        let mut d2_max = 0.0_f64;
        for (i, a) in points_m.iter().enumerate() {
            for b in &points_m[i + 1..] {
                d2_max = d2_max.max((a - b).norm_squared());
            }
        }
        Ok(Self {
            plane_normal: plane.normal(),
            plane_point_m: plane.centroid_m,
            centroid_m: plane.centroid_m,
            diameter_m: d2_max.sqrt(),
            // A plane over a whole segment is far better determined than along its weakest
            // direction alone; the PCA estimate is the honest figure either way.
            plane_normal_std_rad: plane.normal_std_rad,
            points_m: Some(points_m),
            up_in_camera: None,
        })
    }

    /// Angle between the unit plane normal `n` and the line of sight to the centroid (the
    /// camera is at the origin): 0 face-on, pi/2 edge-on.
    pub fn incidence_rad(&self, n: Vector3<f64>) -> f64 {
        let range = self.centroid_m.norm();
        if range > 0.0 { (n.dot(&self.centroid_m).abs() / range).min(1.0).acos() } else { 0.0 }
    }

    /// How much worse an edge-on plane fits the segment's points than its own plane: the RMS
    /// distance from the plane through the camera and the points' principal line, over the
    /// RMS from the segment's plane. Near 1, the points are a strip whose plane the data do
    /// not fix (a sliver of a part seen edge-on: its own plane fitted to a line of points
    /// with the sensor's noise across it can come out tens of degrees off). `None` without
    /// points, or when the principal line runs through the camera.
    pub fn edge_on_rms_ratio(&self) -> Option<f64> {
        let points = self.points_m.as_deref().filter(|p| p.len() >= 3)?;
        let line = crate::fitting::geometry::fit_line_3d(points).ok()?;
        let edge_on_normal = line.point_m.cross(&line.direction).try_normalize(1e-9)?;
        let own_normal = self.plane_normal.try_normalize(1e-12)?;
        let rms = |n: &Vector3<f64>, origin: &Vector3<f64>| {
            (points.iter().map(|p| (p - origin).dot(n).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
        };
        let own = rms(&own_normal, &self.plane_point_m);
        Some(rms(&edge_on_normal, &Vector3::zeros()) / own.max(1e-6))
    }

    pub(super) fn validate(&self) -> Result<Vector3<f64>, FitError> {
        let n = unit_direction("segment.plane_normal", self.plane_normal)?;
        check_point("segment.plane_point_m", &self.plane_point_m)?;
        check_point("segment.centroid_m", &self.centroid_m)?;
        check_positive("segment.diameter_m", self.diameter_m)?;
        if !(self.plane_normal_std_rad.is_finite() && self.plane_normal_std_rad >= 0.0) {
            return Err(FitError::invalid(
                "segment.plane_normal_std_rad",
                format!("{} must be finite and >= 0", self.plane_normal_std_rad),
            ));
        }
        if let Some(points) = &self.points_m
            && let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(FitError::invalid("segment.points_m", format!("segment.points_m[{i}] is not finite")));
        }
        if let Some(up) = self.up_in_camera {
            unit_direction("segment.up_in_camera", up)?;
        }
        // Towards the camera at the origin, so that pulls and axes have a reproducible sign.
        Ok(if n.dot(&self.centroid_m) > 0.0 { -n } else { n })
    }
}

/// The joint a hypothesis proposes (camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    Revolute { axis_point_m: Vector3<f64>, axis_direction: Vector3<f64> },
    Prismatic { direction: Vector3<f64> },
}

/// One-sigma uncertainties of a hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandardError {
    /// Axis (revolute) or motion (prismatic) direction.
    pub direction_rad: f64,
    /// Axis position perpendicular to the axis (0 for prismatic joints, which have none).
    pub position_m: f64,
    /// Circle radius, for hypotheses from circles.
    pub radius_m: Option<f64>,
}

/// What a hypothesis was derived from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EvidenceKind {
    /// A circle (wheel or valve rim).
    Circle { method: CircleMethod, plane_source: PlaneSource },
    /// A straight boundary edge taken as a hinge (flap).
    HingeLine,
    /// The segment's far side from a straight boundary edge, taken as the hinge: the edge seen
    /// is then the free edge (a flap's hinge often shows no edge: lid and box meet in one
    /// colour). Its place comes from the segment's extent, not from an edge of its own.
    HingeOppositeEdge,
    /// A straight edge across the segment with the smaller part of it beyond: the hinge
    /// between the part and a coplanar neighbour the segment took in with it (a lid opened
    /// flush with the box's back wall). The part is the larger side.
    HingeAcross,
    /// A straight edge along an elongated segment (lever bar).
    LeverLine,
    /// Straight in-plane edges of a front face (drawer).
    FrontFace,
}

/// The evidence behind a hypothesis.
#[derive(Debug, Clone, PartialEq)]
pub struct Evidence {
    pub kind: EvidenceKind,
    /// Indices into the `chains` given to [`fit_joint_models`].
    ///
    /// [`fit_joint_models`]: super::fit_joint_models
    pub chain_indices: Vec<usize>,
    pub n_points: usize,
    /// RMS residual of the fit (in-plane for circles, perpendicular for lines).
    pub rms_m: f64,
    pub arc_span_rad: Option<f64>,
    pub radius_m: Option<f64>,
    pub line_length_m: Option<f64>,
    /// Angle between the proposed axis or direction and the segment normal, in [0, pi/2].
    pub axis_to_segment_normal_rad: f64,
}

/// A ranked joint hypothesis: the affordance the supervisor adjusts (thesis 3.5).
#[derive(Debug, Clone, PartialEq)]
pub struct JointHypothesis {
    pub kind: JointKind,
    pub grasp_point_m: Vector3<f64>,
    /// Unit initial force direction at the grasp point.
    pub force_direction: Vector3<f64>,
    pub standard_error: StandardError,
    /// In [0, 1]; higher is better supported.
    pub score: f64,
    pub evidence: Evidence,
    pub description: String,
}

/// Why one chain yielded nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum RejectReason {
    TooShort { n_points: usize, min_points: usize },
    CircleFitFailed(FitError),
    CircleRmsTooLarge { rms_m: f64, max_m: f64 },
    ArcTooShort { arc_span_rad: f64, min_rad: f64 },
    DiameterTooSmall { diameter_m: f64, min_m: f64 },
    DiameterTooLarge { diameter_m: f64, max_m: f64 },
    AxisFarFromNormal { angle_rad: f64, max_rad: f64 },
    LineFitFailed(FitError),
    NotStraight { rms_m: f64, max_m: f64 },
    LineTooShort { length_m: f64, min_m: f64 },
    LineOutOfPlane { angle_rad: f64, distance_m: f64 },
}

/// A chain that produced no circle and no line candidate, with every reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub chain_index: usize,
    pub reasons: Vec<RejectReason>,
}

/// Why there is no model at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NoModelReason {
    /// No edge chains were given.
    NoChains,
    /// Every chain was shorter than `min_chain_points`.
    AllChainsTooShort,
    /// Chains were fitted but every circle and line failed the filters (see `rejections`).
    AllRejected,
    /// Straight edges passed but none lies on the segment boundary or along the segment.
    NoBoundaryLine,
    /// The segment's plane is seen more obliquely than `max_incidence_rad`: the sensor
    /// returns depth for a sliver of it, so its plane, extent and boundary, on which every
    /// hypothesis rests, are not known. The supervisor views it more face-on.
    SeenEdgeOn,
}

/// The result of [`fit_joint_models`]: ranked hypotheses, or the reason there are none.
///
/// [`fit_joint_models`]: super::fit_joint_models
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFitResult {
    /// Best first; empty exactly when `no_model` is set.
    pub hypotheses: Vec<JointHypothesis>,
    pub no_model: Option<NoModelReason>,
    /// Chains that produced no candidate, in chain order.
    pub rejections: Vec<Rejection>,
}

impl ModelFitResult {
    pub fn best(&self) -> Option<&JointHypothesis> {
        self.hypotheses.first()
    }
}

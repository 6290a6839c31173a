//! Ranked joint hypotheses from fitted edge chains (thesis section 3.4, steps 5 and 6).
//!
//! Circles (wheels, valves): the thesis's filter keeps circles whose diameter is at least
//! `min_diameter_fraction` (50%) of the selection diameter; circles larger than
//! `max_diameter_fraction` of it are rejected too (they cannot belong to the selection). Among
//! the survivors the axis closest to the segment's plane normal is preferred through a score
//! term. Chains that agree on one circle (a rim broken into pieces) are refitted together.
//!
//! Straight edges (flaps, levers, drawers) are a chain's straight runs (a lid's outline walked
//! round as one chain is cut at its corners), collinear pieces joined (an edge broken where
//! the sensor lost it). A long straight edge lying in the segment's plane
//! along its boundary suggests a hinge there, or on the segment's far side from it (the edge
//! seen is often the free edge: a hinge where lid and box meet in one colour shows none); the
//! farther of the two from the camera ranks first, as for a flap opened towards the viewer.
//! A straight edge across the segment with a minority of it beyond (a lid opened flush with
//! the wall behind it, taken in with it) is a hinge too, and a far side near and parallel to
//! such an edge moves onto it. Where the edges leave the hinge open (a closed lid shows four),
//! two priors rank it: a hinge across the line of sight over one along it, and, with gravity
//! known, the level line of a panel tilted from level. A segment seen nearly edge-on, or a
//! strip of points that a plane through the camera fits as well as its own, gets no model.
//! Along an elongated segment a straight edge suggests a lever bar
//! rotating about the segment normal at one end; any such edge also supports a drawer pull
//! along the segment normal. A single frame cannot tell these apart, so all are offered, ranked,
//! for the supervisor to toggle through (thesis 3.5).

use std::f64::consts::{PI, TAU};

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::chains::EdgeChain;
use super::circle2d::CircleMethod;
use super::geometry::{
    Circle3Fit, DEFAULT_LM_MAX_ITERATIONS, GivenPlane, LineFit, PlaneChoice, PlaneSource, TorusFit,
    angle_between_lines, fit_circle_3d_with, fit_line_3d, fit_rim_torus,
};
use super::{FitError, check_point, check_positive, unit_direction};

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
        let plane = super::geometry::fit_plane_pca(&points_m)?;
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
    /// with the sensor's noise across it can come out 60 degrees off). `None` without points,
    /// or when the principal line runs through the camera.
    pub fn edge_on_rms_ratio(&self) -> Option<f64> {
        let points = self.points_m.as_deref().filter(|p| p.len() >= 3)?;
        let line = super::geometry::fit_line_3d(points).ok()?;
        let edge_on_normal = line.point_m.cross(&line.direction).try_normalize(1e-9)?;
        let own_normal = self.plane_normal.try_normalize(1e-12)?;
        let rms = |n: &Vector3<f64>, origin: &Vector3<f64>| {
            (points.iter().map(|p| (p - origin).dot(n).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
        };
        let own = rms(&own_normal, &self.plane_point_m);
        Some(rms(&edge_on_normal, &Vector3::zeros()) / own.max(1e-6))
    }

    fn validate(&self) -> Result<Vector3<f64>, FitError> {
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

/// Which plane chains are projected onto for circle fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum PlaneStrategy {
    /// Each chain's own PCA plane (the thesis).
    Own,
    /// The segment's plane.
    Segment,
    /// The better supported of the two ([`PlaneChoice::Best`]).
    #[default]
    Best,
}

/// Parameters of [`fit_joint_models`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelFitParams {
    pub circle_method: CircleMethod,
    pub plane: PlaneStrategy,
    /// [`GivenPlane::tolerance_m`] for the segment plane.
    pub plane_tolerance_m: f64,
    /// [`GivenPlane::tilt_tolerance_rad`] for the segment plane.
    pub plane_tilt_tolerance_rad: f64,
    pub lm_max_iterations: usize,
    /// Chains with fewer points are not fitted.
    pub min_chain_points: usize,
    /// The thesis's filter: circle diameter at least this fraction of the selection diameter.
    pub min_diameter_fraction: f64,
    /// Circles larger than this fraction of the selection diameter are rejected.
    pub max_diameter_fraction: f64,
    /// Arcs covering less are rejected: their radius is unreliable (design note, 30 degrees).
    pub min_arc_span_rad: f64,
    /// Circles with a larger in-plane RMS residual are rejected.
    pub max_circle_rms_m: f64,
    /// Circles whose axis is farther from the segment normal are rejected.
    pub max_axis_to_normal_rad: f64,
    /// Scale of the axis preference term `exp(-(angle / scale)^2)`.
    pub axis_score_scale_rad: f64,
    /// Straightness test of lines (RMS about the line).
    pub line_max_rms_m: f64,
    /// Lines shorter than this fraction of the selection diameter are ignored.
    pub min_line_length_fraction: f64,
    /// Lines tilted more than this out of the segment plane are ignored.
    pub max_line_out_of_plane_rad: f64,
    /// Lines whose centroid lies farther from the segment plane are ignored.
    pub max_line_to_plane_distance_m: f64,
    /// Segment points within this distance of a line count as on it (boundary test).
    pub boundary_margin_m: f64,
    /// A line is on the boundary when at most this fraction of segment points lie beyond it.
    pub max_boundary_outside_fraction: f64,
    /// A line with more beyond it, up to this fraction, that spans at least
    /// `min_across_span_fraction` of the segment's extent along it, is a hinge between the
    /// part (the larger side) and a coplanar neighbour ([`EvidenceKind::HingeAcross`]).
    pub max_across_outside_fraction: f64,
    pub min_across_span_fraction: f64,
    /// Without segment points: a boundary line lies at least this fraction of the diameter
    /// from the centroid.
    pub min_boundary_distance_fraction: f64,
    /// Segments at least this elongated along a line (length / width) are lever bars.
    pub lever_min_aspect: f64,
    /// Score multipliers of the straight-edge hypotheses relative to circles (1.0).
    pub hinge_prior: f64,
    /// Further multiplier of a hinge on the segment's far side from a boundary edge (its
    /// place comes from the segment's extent, not from an edge).
    pub opposite_edge_prior: f64,
    /// Multiplier of the hinge hypothesis on the nearer (to the camera) of a segment's two
    /// opposite edges: a flap that opens towards the viewer brings its free edge nearer, so
    /// the farther edge is the likelier hinge (a lid hinged at the back, a door hinged at the
    /// bottom). Applied when the two differ in range by more than `boundary_margin_m`.
    pub near_hinge_factor: f64,
    /// Multiplier of a hinge within 45 degrees of the line of sight as it runs in the
    /// segment's plane, when the segment is seen at least 30 degrees from face-on (nearer
    /// face-on that direction is not defined): a flap's free edge swings towards the viewer
    /// more often than sideways. It is the prior behind `near_hinge_factor`, for the pair of
    /// edges that range does not order: a lid's sides, seen from in front, against its back
    /// edge (a box off to one side has its sides at different ranges too).
    pub along_sight_hinge_factor: f64,
    /// Multiplier of a hinge more than 45 degrees from the segment's level line (the line in
    /// its plane square to gravity), when `up_in_camera` is given and the segment's plane is
    /// tilted from level by `min_hinge_tilt_rad` up to its complement: a lid or flap opened
    /// part way is tilted about its hinge, and a panel on a vertical hinge stays vertical.
    pub off_level_hinge_factor: f64,
    pub min_hinge_tilt_rad: f64,
    pub lever_prior: f64,
    pub prismatic_prior: f64,
    /// Multiplier of a [`EvidenceKind::HingeAcross`] hypothesis: below a boundary edge's, since
    /// any straight edge inside a part (a seam, a print) could be taken for one.
    pub across_prior: f64,
    /// Circles or lines closer than these are one feature and are refitted together.
    pub merge_angle_rad: f64,
    pub merge_distance_m: f64,
    pub merge_radius_fraction: f64,
    pub max_hypotheses: usize,
    /// No model for a segment whose plane normal is farther than this from the line of sight
    /// to its centroid (0 is face-on).
    pub max_incidence_rad: f64,
    /// No model either when an edge-on plane fits the segment's points less than this many
    /// times worse than its own ([`SegmentInfo::edge_on_rms_ratio`]): its own plane, and so
    /// its incidence, is not known.
    pub min_edge_on_rms_ratio: f64,
}

impl Default for ModelFitParams {
    fn default() -> Self {
        Self {
            circle_method: CircleMethod::HyperLm,
            plane: PlaneStrategy::Best,
            plane_tolerance_m: 0.002,
            plane_tilt_tolerance_rad: 6_f64.to_radians(),
            lm_max_iterations: DEFAULT_LM_MAX_ITERATIONS,
            min_chain_points: 12,
            min_diameter_fraction: 0.5,
            max_diameter_fraction: 1.5,
            min_arc_span_rad: 45_f64.to_radians(),
            max_circle_rms_m: 0.004,
            max_axis_to_normal_rad: 60_f64.to_radians(),
            axis_score_scale_rad: 15_f64.to_radians(),
            line_max_rms_m: 0.003,
            min_line_length_fraction: 0.3,
            max_line_out_of_plane_rad: 20_f64.to_radians(),
            max_line_to_plane_distance_m: 0.03,
            boundary_margin_m: 0.01,
            max_boundary_outside_fraction: 0.1,
            // On the busy box: a lid opened 1.54 rad takes in the back wall's top, 19% of
            // the segment, beyond the edge where the two meet.
            max_across_outside_fraction: 0.35,
            min_across_span_fraction: 0.6,
            min_boundary_distance_fraction: 0.2,
            lever_min_aspect: 2.5,
            hinge_prior: 0.9,
            opposite_edge_prior: 0.9,
            near_hinge_factor: 0.8,
            // On the busy box: lids seen closed or nearly so had a side edge taken for the
            // hinge, 90 degrees off, at 1.0 (3 of 24 layouts); at 0.8 the back edge ranked
            // first by 0.03-0.12.
            along_sight_hinge_factor: 0.7,
            off_level_hinge_factor: 0.6,
            // Above the tilt a level lid's plane comes out at (about 1 degree on the busy
            // box), below the tasks' lid opened 0.1 rad.
            min_hinge_tilt_rad: 4_f64.to_radians(),
            lever_prior: 0.9,
            prismatic_prior: 0.7,
            across_prior: 0.6,
            merge_angle_rad: 5_f64.to_radians(),
            merge_distance_m: 0.01,
            merge_radius_fraction: 0.1,
            max_hypotheses: 12,
            // The Kinect drops pixels from 70 degrees and all of them by 82 (sim NoiseModel).
            // On the busy box, every flap beyond this was fitted 90 degrees off or not at all
            // (78-89 degrees; segments 0.16-0.48 IoU), every part fitted well was within 62.
            max_incidence_rad: 75_f64.to_radians(),
            // On the busy box: slivers of lids seen edge-on 1.00-1.05 (one of them had its
            // plane 62 degrees off and was taken for a lever bar), lever bars 2.8-8.3, lids
            // seen 28-77 degrees from face-on 9.5-26.
            min_edge_on_rms_ratio: 2.0,
        }
    }
}

impl ModelFitParams {
    pub fn validate(&self) -> Result<(), FitError> {
        let positive: [(&'static str, f64); 17] = [
            ("plane_tolerance_m", self.plane_tolerance_m),
            ("min_diameter_fraction", self.min_diameter_fraction),
            ("max_diameter_fraction", self.max_diameter_fraction),
            ("max_circle_rms_m", self.max_circle_rms_m),
            ("max_axis_to_normal_rad", self.max_axis_to_normal_rad),
            ("axis_score_scale_rad", self.axis_score_scale_rad),
            ("line_max_rms_m", self.line_max_rms_m),
            ("min_line_length_fraction", self.min_line_length_fraction),
            ("max_line_out_of_plane_rad", self.max_line_out_of_plane_rad),
            ("max_line_to_plane_distance_m", self.max_line_to_plane_distance_m),
            ("boundary_margin_m", self.boundary_margin_m),
            ("min_boundary_distance_fraction", self.min_boundary_distance_fraction),
            ("lever_min_aspect", self.lever_min_aspect),
            ("min_edge_on_rms_ratio", self.min_edge_on_rms_ratio),
            ("merge_angle_rad", self.merge_angle_rad),
            ("merge_distance_m", self.merge_distance_m),
            ("merge_radius_fraction", self.merge_radius_fraction),
        ];
        for (name, value) in positive {
            check_positive(name, value)?;
        }
        for (name, value) in [
            ("hinge_prior", self.hinge_prior),
            ("opposite_edge_prior", self.opposite_edge_prior),
            ("near_hinge_factor", self.near_hinge_factor),
            ("along_sight_hinge_factor", self.along_sight_hinge_factor),
            ("off_level_hinge_factor", self.off_level_hinge_factor),
            ("lever_prior", self.lever_prior),
            ("prismatic_prior", self.prismatic_prior),
            ("across_prior", self.across_prior),
            ("max_boundary_outside_fraction", self.max_boundary_outside_fraction),
            ("max_across_outside_fraction", self.max_across_outside_fraction),
            ("min_across_span_fraction", self.min_across_span_fraction),
        ] {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return Err(FitError::invalid(name, format!("{value} must lie in [0, 1]")));
            }
        }
        if !(self.max_incidence_rad.is_finite() && self.max_incidence_rad > 0.0 && self.max_incidence_rad <= 0.5 * PI) {
            return Err(FitError::invalid(
                "max_incidence_rad",
                format!("{} must lie in (0, pi/2] (pi/2 fits whatever the view)", self.max_incidence_rad),
            ));
        }
        if !(self.min_hinge_tilt_rad.is_finite() && (0.0..0.25 * PI).contains(&self.min_hinge_tilt_rad)) {
            return Err(FitError::invalid(
                "min_hinge_tilt_rad",
                format!("{} must lie in [0, pi/4)", self.min_hinge_tilt_rad),
            ));
        }
        if !(self.plane_tilt_tolerance_rad.is_finite() && (0.0..=0.5 * PI).contains(&self.plane_tilt_tolerance_rad)) {
            return Err(FitError::invalid(
                "plane_tilt_tolerance_rad",
                format!("{} must lie in [0, pi/2]", self.plane_tilt_tolerance_rad),
            ));
        }
        if !(self.min_arc_span_rad.is_finite() && (0.0..=2.0 * PI).contains(&self.min_arc_span_rad)) {
            return Err(FitError::invalid(
                "min_arc_span_rad",
                format!("{} must lie in [0, 2 pi]", self.min_arc_span_rad),
            ));
        }
        if self.max_diameter_fraction < self.min_diameter_fraction {
            return Err(FitError::invalid("max_diameter_fraction", "must be >= min_diameter_fraction"));
        }
        if self.min_chain_points < 3 {
            return Err(FitError::invalid("min_chain_points", format!("{} must be at least 3", self.min_chain_points)));
        }
        if self.lm_max_iterations == 0 {
            return Err(FitError::invalid("lm_max_iterations", "must be at least 1"));
        }
        if self.max_hypotheses == 0 {
            return Err(FitError::invalid("max_hypotheses", "must be at least 1"));
        }
        Ok(())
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

struct CircleCandidate {
    chains: Vec<usize>,
    fit: Circle3Fit,
    score: f64,
}

struct LineCandidate {
    chains: Vec<usize>,
    /// The points fitted: a whole chain, a straight run of one, or the union of merged ones.
    points: Vec<Vector3<f64>>,
    fit: LineFit,
}

struct Context<'a> {
    params: &'a ModelFitParams,
    segment: &'a SegmentInfo,
    normal: Vector3<f64>,
    plane: PlaneChoice,
}

impl Context<'_> {
    fn fit_circle(&self, points: &[Vector3<f64>]) -> Result<Circle3Fit, RejectReason> {
        let p = self.params;
        let fit = fit_circle_3d_with(points, &self.plane, p.circle_method, p.lm_max_iterations)
            .map_err(RejectReason::CircleFitFailed)?;
        if fit.rms_m > p.max_circle_rms_m {
            return Err(RejectReason::CircleRmsTooLarge { rms_m: fit.rms_m, max_m: p.max_circle_rms_m });
        }
        if fit.arc_span_rad < p.min_arc_span_rad {
            return Err(RejectReason::ArcTooShort { arc_span_rad: fit.arc_span_rad, min_rad: p.min_arc_span_rad });
        }
        let diameter_m = 2.0 * fit.radius_m;
        let (min_m, max_m) =
            (p.min_diameter_fraction * self.segment.diameter_m, p.max_diameter_fraction * self.segment.diameter_m);
        if diameter_m < min_m {
            return Err(RejectReason::DiameterTooSmall { diameter_m, min_m });
        }
        if diameter_m > max_m {
            return Err(RejectReason::DiameterTooLarge { diameter_m, max_m });
        }
        let angle_rad = angle_between_lines(&fit.normal, &self.normal);
        if angle_rad > p.max_axis_to_normal_rad {
            return Err(RejectReason::AxisFarFromNormal { angle_rad, max_rad: p.max_axis_to_normal_rad });
        }
        Ok(fit)
    }

    /// Axis preference (the thesis's tie-break made a score), arc coverage and fit quality.
    fn circle_score(&self, fit: &Circle3Fit) -> f64 {
        let p = self.params;
        let angle = angle_between_lines(&fit.normal, &self.normal);
        let alignment = (-(angle / p.axis_score_scale_rad).powi(2)).exp();
        let coverage = 0.5 + 0.5 * (fit.arc_span_rad / PI).min(1.0);
        let quality = (-(fit.rms_m / p.max_circle_rms_m).powi(2)).exp();
        alignment * coverage * quality
    }

    /// A straight edge in the segment's plane, of any length.
    fn fit_line_piece(&self, points: &[Vector3<f64>]) -> Result<LineFit, RejectReason> {
        let p = self.params;
        let fit = fit_line_3d(points).map_err(RejectReason::LineFitFailed)?;
        if !fit.is_straight(p.line_max_rms_m) {
            return Err(RejectReason::NotStraight { rms_m: fit.rms_m, max_m: p.line_max_rms_m });
        }
        let angle_rad = (fit.direction.dot(&self.normal).abs().min(1.0)).asin();
        let distance_m = (fit.point_m - self.segment.plane_point_m).dot(&self.normal).abs();
        if angle_rad > p.max_line_out_of_plane_rad || distance_m > p.max_line_to_plane_distance_m {
            return Err(RejectReason::LineOutOfPlane { angle_rad, distance_m });
        }
        Ok(fit)
    }

    fn long_enough(&self, fit: &LineFit) -> Result<(), RejectReason> {
        let min_m = self.params.min_line_length_fraction * self.segment.diameter_m;
        if fit.length_m < min_m {
            return Err(RejectReason::LineTooShort { length_m: fit.length_m, min_m });
        }
        Ok(())
    }

    /// The priors on where a hinge runs that no edge tells (`along_sight_hinge_factor`,
    /// `off_level_hinge_factor`), for a hinge along `direction`.
    fn hinge_direction_factor(&self, direction: &Vector3<f64>) -> f64 {
        let p = self.params;
        let direction = direction.normalize();
        let sight = self.segment.centroid_m.try_normalize(1e-12).unwrap_or_else(Vector3::z);
        // Its length is the sine of the incidence.
        let in_plane = sight - self.normal * sight.dot(&self.normal);
        let oblique = in_plane.norm() >= 30_f64.to_radians().sin();
        let along_sight = direction.dot(&in_plane.normalize()).abs() > 45_f64.to_radians().cos();
        let sight_factor = if oblique && along_sight { p.along_sight_hinge_factor } else { 1.0 };
        // A level or upright panel has no level line to go by.
        let tilted = |up: &Vector3<f64>| {
            let tilt_rad = angle_between_lines(up, &self.normal);
            tilt_rad >= p.min_hinge_tilt_rad && tilt_rad <= 0.5 * PI - p.min_hinge_tilt_rad
        };
        let level_factor = match self.segment.up_in_camera.map(|up| up.normalize()).filter(tilted) {
            Some(up) => {
                let level = up.cross(&self.normal).normalize();
                let off_level = direction.dot(&level).abs() < 45_f64.to_radians().cos();
                if off_level { p.off_level_hinge_factor } else { 1.0 }
            }
            None => 1.0,
        };
        sight_factor * level_factor
    }

    fn line_quality(&self, fit: &LineFit) -> f64 {
        let p = self.params;
        let length = (fit.length_m / (0.7 * self.segment.diameter_m)).min(1.0);
        let straightness = (-(fit.rms_m / p.line_max_rms_m).powi(2)).exp();
        let in_plane = 1.0 - fit.direction.dot(&self.normal).abs();
        length * straightness * in_plane
    }
}

/// A chain point farther than this from the chord of its run splits the run there.
const CORNER_SPLIT_M: f64 = 0.008;

/// The runs of `points` that keep within `tol_m` of their chords (Ramer-Douglas-Peucker
/// splitting at the farthest point), in walking order; neighbouring runs share their corner
/// point. A loop is first opened at the point farthest from its centroid (a corner of a
/// rectangle, where a split belongs anyway) and closed again at its end.
fn straight_runs(points: &[Vector3<f64>], closed: bool, tol_m: f64) -> Vec<Vec<Vector3<f64>>> {
    if points.len() < 3 {
        return vec![points.to_vec()];
    }
    let walk: Vec<Vector3<f64>> = if closed {
        let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        let start = (0..points.len())
            .max_by(|&a, &b| (points[a] - centroid).norm_squared().total_cmp(&(points[b] - centroid).norm_squared()))
            .unwrap_or(0);
        points[start..].iter().chain(&points[..=start]).copied().collect()
    } else {
        points.to_vec()
    };
    let mut runs = Vec::new();
    let mut stack = vec![(0, walk.len() - 1)];
    while let Some((a, b)) = stack.pop() {
        let chord = walk[b] - walk[a];
        let off_chord = |p: &Vector3<f64>| {
            let d = p - walk[a];
            match chord.try_normalize(1e-12) {
                Some(u) => (d - u * d.dot(&u)).norm(),
                None => d.norm(),
            }
        };
        let farthest = (a + 1..b).map(|k| (k, off_chord(&walk[k]))).max_by(|x, y| x.1.total_cmp(&y.1));
        match farthest {
            Some((k, d)) if d > tol_m => {
                // Second half pushed first, so runs come off the stack in walking order.
                stack.push((k, b));
                stack.push((a, k));
            }
            _ => runs.push(walk[a..=b].to_vec()),
        }
    }
    runs
}

/// A run bowing more than this (and more than twice the scatter about the bow) is an arc.
const MIN_BOW_M: f64 = 0.002;

/// Whether a run is a piece of a curve rather than a noisy straight edge: the sagitta of the
/// parabola fitted to its offsets from `fit` (along their main direction) against the
/// scatter about that parabola. The straightness test alone passes a circle cut into runs
/// of `CORNER_SPLIT_M` (an arc of that sagitta has a third of it as RMS).
fn bowed(points: &[Vector3<f64>], fit: &LineFit) -> bool {
    let offsets: Vec<(f64, Vector3<f64>)> = points
        .iter()
        .map(|p| {
            let d = p - fit.point_m;
            let t = d.dot(&fit.direction);
            (t, d - fit.direction * t)
        })
        .collect();
    let spread: Matrix3<f64> = offsets.iter().map(|(_, r)| r * r.transpose()).sum();
    let eigen = SymmetricEigen::new(spread);
    let k = (0..3).max_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j])).unwrap_or(0);
    let across: Vector3<f64> = eigen.eigenvectors.column(k).into_owned();
    // y = a + b t + c t^2 by least squares.
    let (mut normal, mut rhs) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for (t, r) in &offsets {
        let basis = Vector3::new(1.0, *t, t * t);
        normal += basis * basis.transpose();
        rhs += basis * r.dot(&across);
    }
    let Some(coef) = normal.lu().solve(&rhs) else { return false };
    let scatter = (offsets
        .iter()
        .map(|(t, r)| (r.dot(&across) - (coef[0] + coef[1] * t + coef[2] * t * t)).powi(2))
        .sum::<f64>()
        / offsets.len() as f64)
        .sqrt();
    let bow = coef[2].abs() * (0.5 * fit.length_m).powi(2);
    bow > MIN_BOW_M.max(2.0 * scatter)
}

fn union_points(chains: &[EdgeChain], indices: &[usize]) -> Vec<Vector3<f64>> {
    indices.iter().flat_map(|&i| chains[i].points_m.iter().copied()).collect()
}

/// Fits ranked joint hypotheses to edge chains of the selected segment.
///
/// The chains are those of edges inside the supervisor's selection. See the module
/// documentation for the rules; grasp points and force directions:
/// - circle: the grasp point is the point of the observed arc (on the fitted circle) nearest
///   the camera, the most reachable and least occluded rim point; the force is the rim tangent
///   there, right-handed about the axis (the supervisor flips the sense);
/// - hinge: the grasp point is the segment point farthest from the hinge line (middle of the far
///   edge); without segment points, the centroid mirrored away from the hinge. The force is
///   the tangent of the opening arc there, pointing towards the camera (pulling the flap open);
/// - lever: the pivot is one end of the bar (the end lower in the image ranks first: levers
///   rise from their pivot), the grasp the other end, the force the tangent about the normal;
/// - drawer: pull along the segment normal towards the camera, grasped at the centroid.
pub fn fit_joint_models(
    chains: &[EdgeChain],
    segment: &SegmentInfo,
    params: &ModelFitParams,
) -> Result<ModelFitResult, FitError> {
    params.validate()?;
    let normal = segment.validate()?;
    let no_model = |reason, rejections| ModelFitResult { hypotheses: Vec::new(), no_model: Some(reason), rejections };
    if chains.is_empty() {
        return Ok(no_model(NoModelReason::NoChains, Vec::new()));
    }
    if segment.incidence_rad(normal) > params.max_incidence_rad
        || segment.edge_on_rms_ratio().is_some_and(|r| r < params.min_edge_on_rms_ratio)
    {
        return Ok(no_model(NoModelReason::SeenEdgeOn, Vec::new()));
    }
    let given = GivenPlane {
        normal,
        point_m: segment.plane_point_m,
        normal_std_rad: segment.plane_normal_std_rad,
        tolerance_m: params.plane_tolerance_m,
        tilt_tolerance_rad: params.plane_tilt_tolerance_rad,
    };
    let plane = match params.plane {
        PlaneStrategy::Own => PlaneChoice::Own,
        PlaneStrategy::Segment => PlaneChoice::Given(given),
        PlaneStrategy::Best => PlaneChoice::Best(given),
    };
    let ctx = Context { params, segment, normal, plane };

    let mut circles = Vec::new();
    let mut lines = Vec::new();
    let mut rejections = Vec::new();
    let mut any_long = false;
    for (i, chain) in chains.iter().enumerate() {
        if chain.len() < params.min_chain_points {
            let reason = RejectReason::TooShort { n_points: chain.len(), min_points: params.min_chain_points };
            rejections.push(Rejection { chain_index: i, reasons: vec![reason] });
            continue;
        }
        any_long = true;
        let circle = ctx.fit_circle(&chain.points_m);
        let line = ctx.fit_line_piece(&chain.points_m);
        let mut reasons = Vec::new();
        match circle {
            Ok(fit) => circles.push(CircleCandidate { chains: vec![i], score: ctx.circle_score(&fit), fit }),
            Err(r) => reasons.push(r),
        }
        // Straight pieces: the whole chain, or, where it turns a corner of a rectangular part
        // (a lid's outline walked round as one chain), its straight runs.
        let mut pieces = Vec::new();
        match line {
            Ok(fit) => pieces.push((chain.points_m.clone(), fit)),
            Err(r) => {
                if matches!(r, RejectReason::NotStraight { .. }) {
                    for run in straight_runs(&chain.points_m, chain.closed, CORNER_SPLIT_M) {
                        if run.len() >= params.min_chain_points
                            && let Ok(fit) = ctx.fit_line_piece(&run)
                            && !bowed(&run, &fit)
                        {
                            pieces.push((run, fit));
                        }
                    }
                }
                if pieces.is_empty() {
                    reasons.push(r);
                }
            }
        }
        // Too short alone, a piece may still be part of an edge broken into several (merged
        // below); the chain is reported rejected when no piece is long enough by itself.
        let longest = pieces.iter().map(|(_, fit)| *fit).max_by(|a, b| a.length_m.total_cmp(&b.length_m));
        if let Some(fit) = longest
            && let Err(r) = ctx.long_enough(&fit)
        {
            reasons.push(r);
        }
        lines.extend(pieces.into_iter().map(|(points, fit)| LineCandidate { chains: vec![i], points, fit }));
        if reasons.len() == 2 {
            rejections.push(Rejection { chain_index: i, reasons });
        }
    }
    if !any_long {
        return Ok(no_model(NoModelReason::AllChainsTooShort, rejections));
    }
    // Pieces too short alone may join into an edge long enough.
    let lines = merge_lines(&ctx, lines);
    if circles.is_empty() && lines.is_empty() {
        return Ok(no_model(NoModelReason::AllRejected, rejections));
    }

    let circles = merge_circles(&ctx, chains, circles);
    let rims: Vec<Option<Rim>> = circles.iter().map(|c| rim_centre(&ctx, &c.fit)).collect();
    let rims = best_rims(&circles, &rims);
    let mut hypotheses: Vec<JointHypothesis> =
        circles.iter().zip(rims).map(|(c, rim)| circle_hypothesis(&ctx, c, rim)).collect();
    hypotheses.extend(line_hypotheses(&ctx, &lines));
    if hypotheses.is_empty() {
        return Ok(no_model(NoModelReason::NoBoundaryLine, rejections));
    }
    // Best first; ties broken by evidence kind, then by the first chain, so runs are reproducible.
    let kind_rank = |h: &JointHypothesis| match h.evidence.kind {
        EvidenceKind::Circle { .. } => 0,
        EvidenceKind::HingeLine => 1,
        EvidenceKind::HingeOppositeEdge => 2,
        EvidenceKind::HingeAcross => 3,
        EvidenceKind::LeverLine => 4,
        EvidenceKind::FrontFace => 5,
    };
    hypotheses.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(kind_rank(a).cmp(&kind_rank(b)))
            .then(a.evidence.chain_indices.cmp(&b.evidence.chain_indices))
    });
    hypotheses.truncate(params.max_hypotheses);
    Ok(ModelFitResult { hypotheses, no_model: None, rejections })
}

/// Greedy clustering, best score first: circles with the same axis line, centre and radius are
/// one rim broken into several chains; their union is refitted and kept when it still passes
/// the filters (a longer arc fits better), else the members stay separate.
fn merge_circles(ctx: &Context, chains: &[EdgeChain], mut circles: Vec<CircleCandidate>) -> Vec<CircleCandidate> {
    let p = ctx.params;
    circles.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.chains.cmp(&b.chains)));
    let mut used = vec![false; circles.len()];
    let mut out = Vec::new();
    for i in 0..circles.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let seed = &circles[i].fit;
        let members: Vec<usize> = (i + 1..circles.len())
            .filter(|&j| {
                let f = &circles[j].fit;
                let d = f.center_m - seed.center_m;
                !used[j]
                    && angle_between_lines(&f.normal, &seed.normal) <= p.merge_angle_rad
                    && d.norm() <= p.merge_distance_m.max(0.1 * seed.radius_m)
                    && (f.radius_m - seed.radius_m).abs() <= p.merge_radius_fraction * seed.radius_m
            })
            .collect();
        if members.is_empty() {
            out.push(CircleCandidate { chains: circles[i].chains.clone(), fit: *seed, score: circles[i].score });
            continue;
        }
        let mut indices: Vec<usize> = circles[i].chains.clone();
        for &j in &members {
            indices.extend(circles[j].chains.iter().copied());
        }
        indices.sort_unstable();
        match ctx.fit_circle(&union_points(chains, &indices)) {
            Ok(fit) if fit.rms_m <= 1.5 * members.iter().map(|&j| circles[j].fit.rms_m).fold(seed.rms_m, f64::max) => {
                for &j in &members {
                    used[j] = true;
                }
                out.push(CircleCandidate { chains: indices, score: ctx.circle_score(&fit), fit });
            }
            _ => out.push(CircleCandidate { chains: circles[i].chains.clone(), fit: *seed, score: circles[i].score }),
        }
    }
    out
}

/// Largest angle between a piece and the line it joins: the direction of a piece a few
/// centimetres long wanders by several degrees where the sensor's depth steps along it (10
/// degrees between two pieces of one lid edge on the busy box); the union's straightness
/// decides.
const MERGE_PIECE_ANGLE_RAD: f64 = 15.0 * PI / 180.0;
/// Farthest a piece's centroid may lie from the line it joins, before the union is tried.
const MERGE_PIECE_DISTANCE_M: f64 = 0.025;
/// A union's RMS about its line may exceed the grown line's by this factor (or this floor's:
/// a line much cleaner than the sensor's noise may still take in noisier pieces).
const MERGE_RMS_GROWTH: f64 = 1.3;
const MERGE_RMS_FLOOR_M: f64 = 0.001;

/// Collinear pieces (one edge broken into several chains, or into straight runs of them)
/// are joined, longest first: a piece joins the line grown so far when the union still fits
/// one straight edge and keeps its direction within `merge_angle_rad`. Pieces too short by
/// themselves that joined nothing are dropped.
fn merge_lines(ctx: &Context, mut lines: Vec<LineCandidate>) -> Vec<LineCandidate> {
    let p = ctx.params;
    lines.sort_by(|a, b| b.fit.length_m.total_cmp(&a.fit.length_m).then(a.chains.cmp(&b.chains)));
    let mut used = vec![false; lines.len()];
    let mut out = Vec::new();
    for i in 0..lines.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let mut grown =
            LineCandidate { chains: lines[i].chains.clone(), points: lines[i].points.clone(), fit: lines[i].fit };
        for j in i + 1..lines.len() {
            let piece = &lines[j];
            if used[j]
                || angle_between_lines(&piece.fit.direction, &grown.fit.direction) > MERGE_PIECE_ANGLE_RAD
                || grown.fit.distance_to(&piece.fit.point_m) > MERGE_PIECE_DISTANCE_M.max(p.merge_distance_m)
            {
                continue;
            }
            let points: Vec<Vector3<f64>> = grown.points.iter().chain(&piece.points).copied().collect();
            let Ok(fit) = ctx.fit_line_piece(&points) else { continue };
            let along = angle_between_lines(&fit.direction, &grown.fit.direction) <= p.merge_angle_rad;
            // Nearly as straight as the line before: a piece of another edge a few millimetres
            // off, or at an angle, makes it worse.
            let straight = fit.rms_m <= MERGE_RMS_GROWTH * grown.fit.rms_m.max(MERGE_RMS_FLOOR_M);
            // Every point of the piece on the union's line, not only on average.
            let on_line = piece.points.iter().all(|q| fit.distance_to(q) <= p.merge_distance_m);
            if along && straight && on_line {
                used[j] = true;
                grown.chains.extend(piece.chains.iter().copied());
                grown.points = points;
                grown.fit = fit;
            }
        }
        grown.chains.sort_unstable();
        grown.chains.dedup();
        if ctx.long_enough(&grown.fit).is_ok() {
            out.push(grown);
        }
    }
    out
}

/// Which of `bins` equal sectors of the full turn `angle_rad` falls in.
fn angle_bin(angle_rad: f64, bins: usize) -> usize {
    ((angle_rad.rem_euclid(TAU) / TAU * bins as f64) as usize).min(bins - 1)
}

/// In-plane coordinates of `p` about `centre` (on the fitted circle's axes) when it lies
/// within `band_m` of a circle of the fit's radius there, radially and out of its plane.
fn on_ring(fit: &Circle3Fit, centre: &Vector3<f64>, p: &Vector3<f64>, band_m: f64) -> Option<(f64, f64)> {
    let d = p - centre;
    let (x, y) = (d.dot(&fit.in_plane_axes[0]), d.dot(&fit.in_plane_axes[1]));
    let near = ((x * x + y * y).sqrt() - fit.radius_m).abs() <= band_m && d.dot(&fit.normal).abs() <= band_m;
    near.then_some((x, y))
}

/// Angular bins of the rim-support test in [`rim_grasp_angle`].
const RIM_BINS: usize = 128;
/// Segment points this close to the circle (radially and out of its plane) show the rim there.
const RIM_SUPPORT_M: f64 = 0.015;
/// Points a bin needs to count as rim (one could be noise).
const RIM_MIN_POINTS: usize = 2;

/// The grasp on a wheel: the rim point nearest the camera (the camera is at the origin).
/// The rim is taken where the segment's points show it, all the way round, not only along
/// the edge chains the circle was fitted to: a rim whose edges broke up leaves a short arc
/// (a stretch of the far side, say) while the segment holds the whole ring. Without segment
/// points, or where none lie on the circle, the fitted arc stands in.
fn rim_grasp_angle(ctx: &Context, fit: &Circle3Fit) -> f64 {
    let mut support = [0usize; RIM_BINS];
    for p in ctx.segment.points_m.as_deref().unwrap_or_default() {
        if let Some((x, y)) = on_ring(fit, &fit.center_m, p, RIM_SUPPORT_M) {
            support[angle_bin(y.atan2(x), RIM_BINS)] += 1;
        }
    }
    let nearest = |angles: &mut dyn Iterator<Item = f64>| {
        angles.map(|a| (a, fit.point_at(a).norm())).min_by(|a, b| a.1.total_cmp(&b.1)).map(|(a, _)| a)
    };
    let on_rim = nearest(
        &mut (0..RIM_BINS).filter(|&k| support[k] >= RIM_MIN_POINTS).map(|k| (k as f64 + 0.5) / RIM_BINS as f64 * TAU),
    );
    const SAMPLES: usize = 64;
    on_rim
        .or_else(|| {
            nearest(&mut (0..=SAMPLES).map(|k| fit.arc_start_rad + fit.arc_span_rad * k as f64 / SAMPLES as f64))
        })
        .unwrap_or(fit.arc_start_rad)
}

/// Half width of the band about the fitted circle whose segment points locate the rim's centre.
const RIM_CENTRE_BAND_M: f64 = 0.025;
/// Angular sectors the band's points must cover (three quarters of them) to locate the centre.
const RIM_CENTRE_SECTORS: usize = 32;

/// The rim's centre from the segment's points about the fitted circle, when they go nearly
/// all round it, and the axis when a tube fits them. An outline's points sit where the view
/// grazes the rim's tube, higher on one side than the other when seen from above, which moves
/// a circle fitted to them by several millimetres (and a wheel turned about a wrong centre
/// falls short of its goal). The seen surface all round is no better as a ring: it is the
/// tube's near, upper side everywhere (8 mm off on the tasks layout's valve). A torus fitted
/// to it has its centre and axis where the wheel's are; where the points are no tube, the
/// ring's centre stands in and the outline's axis stays. The radius stays the edge's.
fn rim_centre(ctx: &Context, fit: &Circle3Fit) -> Option<Rim> {
    let points = ctx.segment.points_m.as_deref()?;
    let [e0, e1] = fit.in_plane_axes;
    let (mut centre, mut tube) = (fit.center_m, None);
    // Twice: the band follows the centre it moved.
    for _ in 0..2 {
        let mut sectors = [false; RIM_CENTRE_SECTORS];
        let (mut band, mut surface) = (Vec::new(), Vec::new());
        for p in points {
            if let Some((x, y)) = on_ring(fit, &centre, p, RIM_CENTRE_BAND_M) {
                sectors[angle_bin(y.atan2(x), RIM_CENTRE_SECTORS)] = true;
                band.push(nalgebra::Vector2::new(x, y));
                surface.push(*p);
            }
        }
        if sectors.iter().filter(|s| **s).count() * 4 < RIM_CENTRE_SECTORS * 3 {
            return None;
        }
        (centre, tube) = match fit_rim_torus(&surface, centre, fit.normal, fit.radius_m) {
            Some(torus) => (torus.center_m, Some(torus)),
            None => {
                let ring =
                    super::circle2d::fit_circle(&band, ctx.params.circle_method, ctx.params.lm_max_iterations).ok()?;
                (centre + ring.center_m.x * e0 + ring.center_m.y * e1, None)
            }
        };
    }
    // A large move means the band held something else (a hub, a face): keep the edge's.
    ((centre - fit.center_m).norm() <= 0.2 * fit.radius_m).then_some(Rim { centre, tube })
}

/// Where [`rim_centre`] put a circle's axis: the centre, and the tube when one fitted.
#[derive(Debug, Clone, Copy)]
struct Rim {
    centre: Vector3<f64>,
    tube: Option<TorusFit>,
}

/// Circles of one wheel from different outlines (outer, inner, a spoke's end) fit tubes of
/// differing quality: a circle whose band held more spoke than rim settled on a tube 2.9 mm
/// RMS and 13 mm off (the wheel turned 0.90 of its goal about it) where the rim's own fitted
/// to 1.1 mm. Each circle takes the best-fitting tube that lies about its own axis.
fn best_rims(circles: &[CircleCandidate], rims: &[Option<Rim>]) -> Vec<Option<Rim>> {
    circles
        .iter()
        .zip(rims)
        .map(|(c, own)| {
            // A circle whose own band found no rim (a short arc of the inner outline, its
            // centre 12-19 mm off on the tasks' valve, which then turned 0.89 of its goal)
            // still takes the tube of another circle of the same wheel.
            let reference = own.map_or(c.fit.center_m, |r| r.centre);
            let near = |t: &TorusFit| {
                (t.center_m - reference).norm() <= 0.25 * c.fit.radius_m
                    && angle_between_lines(&t.axis, &c.fit.normal) <= SAME_RIM_MAX_TILT_RAD
            };
            let best =
                rims.iter().flatten().filter_map(|r| r.tube).filter(near).min_by(|a, b| a.rms_m.total_cmp(&b.rms_m));
            best.map(|t| Rim { centre: t.center_m, tube: Some(t) }).or(*own)
        })
        .collect()
}

/// Two circles' tubes belong to one rim when their axes are this close (and their centres
/// within a quarter of the radius).
const SAME_RIM_MAX_TILT_RAD: f64 = 0.2;

fn circle_hypothesis(ctx: &Context, c: &CircleCandidate, rim: Option<Rim>) -> JointHypothesis {
    // Where the centre came from, for the supervisor (and for a wheel turned about a wrong one).
    let centre_from = match rim {
        Some(Rim { tube: Some(_), .. }) => "centre and axis of a torus fitted to the rim's seen surface",
        Some(Rim { tube: None, .. }) => "centre of the rim's seen surface",
        None => "centre of the outline",
    };
    let mut refined = c.fit;
    if let Some(Rim { centre, tube }) = rim {
        refined.center_m = centre;
        if let Some(n) = tube.map(|t| t.axis) {
            let e0 = refined.in_plane_axes[0];
            let e0 = (e0 - n * e0.dot(&n)).normalize();
            refined.normal = n;
            refined.in_plane_axes = [e0, n.cross(&e0)];
        }
    }
    let fit = &refined;
    let grasp_angle = rim_grasp_angle(ctx, fit);
    let grasp = fit.point_at(grasp_angle);
    let angle_to_normal = angle_between_lines(&fit.normal, &ctx.normal);
    let plane = match fit.plane_source {
        PlaneSource::Own => "own plane",
        PlaneSource::Given => "segment plane",
    };
    JointHypothesis {
        kind: JointKind::Revolute { axis_point_m: fit.center_m, axis_direction: fit.normal },
        grasp_point_m: grasp,
        force_direction: fit.tangent_at(grasp_angle),
        standard_error: StandardError {
            direction_rad: fit.std_error.axis_rad,
            position_m: fit.std_error.center_m,
            radius_m: Some(fit.std_error.radius_m),
        },
        score: c.score,
        evidence: Evidence {
            kind: EvidenceKind::Circle { method: fit.method, plane_source: fit.plane_source },
            chain_indices: c.chains.clone(),
            n_points: fit.n_points,
            rms_m: fit.rms_m,
            arc_span_rad: Some(fit.arc_span_rad),
            radius_m: Some(fit.radius_m),
            line_length_m: None,
            axis_to_segment_normal_rad: angle_to_normal,
        },
        description: format!(
            "revolute (wheel/valve): circle r = {:.3} m over {:.0} deg, axis {:.1} deg from segment normal ({}, {}); {}",
            fit.radius_m,
            fit.arc_span_rad.to_degrees(),
            angle_to_normal.to_degrees(),
            fit.method.name(),
            plane,
            centre_from
        ),
    }
}

/// Where the segment lies relative to a line, in the segment plane.
struct Layout {
    /// Unit in-plane direction perpendicular to the line, towards the segment's bulk.
    side: Vector3<f64>,
    /// Boundary test passed.
    on_boundary: bool,
    /// Farthest extent of the segment from the line, towards `side`.
    far_offset_m: f64,
    /// Along-line coordinate of the middle of the segment and its extent, relative to the line's
    /// centroid.
    along_mid_m: f64,
    along_extent_m: f64,
    across_extent_m: f64,
    /// Across coordinate of the middle of the segment.
    across_mid_m: f64,
    /// Grasp point for a hinge: the middle of the far edge.
    hinge_grasp_m: Vector3<f64>,
    /// The middle of the near edge (along the line): the grasp when the far edge is the hinge.
    near_edge_m: Vector3<f64>,
    /// `Some` when segment points measured it.
    aspect: Option<f64>,
    /// Share of the segment's points beyond the line (on the smaller side), when measured.
    outside_fraction: Option<f64>,
}

fn layout(ctx: &Context, line: &LineFit) -> Layout {
    let p = ctx.params;
    let d = line.direction;
    let w0 = ctx.normal.cross(&d).normalize();
    let offset = |q: &Vector3<f64>| ((q - line.point_m).dot(&d), (q - line.point_m).dot(&w0));
    match &ctx.segment.points_m {
        Some(points) if !points.is_empty() => {
            let coords: Vec<(f64, f64)> = points.iter().map(offset).collect();
            let pos = coords.iter().filter(|c| c.1 > p.boundary_margin_m).count();
            let neg = coords.iter().filter(|c| c.1 < -p.boundary_margin_m).count();
            let sign = if pos >= neg { 1.0 } else { -1.0 };
            let outside = pos.min(neg) as f64 / coords.len() as f64;
            let (mut t_min, mut t_max, mut s_min, mut s_max) =
                (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
            for &(t, s) in &coords {
                t_min = t_min.min(t);
                t_max = t_max.max(t);
                s_min = s_min.min(s * sign);
                s_max = s_max.max(s * sign);
            }
            let along_mid_m = 0.5 * (t_min + t_max);
            // Middle of the far edge: among the points within a margin of the farthest extent,
            // the one nearest the middle along the line.
            let mut grasp = (line.point_m, f64::INFINITY);
            let mut near = (line.point_m, f64::INFINITY);
            for (q, &(t, s)) in points.iter().zip(&coords) {
                if s * sign >= s_max - p.boundary_margin_m && (t - along_mid_m).abs() < grasp.1 {
                    grasp = (*q, (t - along_mid_m).abs());
                }
                if s * sign <= s_min + p.boundary_margin_m && (t - along_mid_m).abs() < near.1 {
                    near = (*q, (t - along_mid_m).abs());
                }
            }
            let across = (s_max - s_min).max(1e-9);
            Layout {
                side: w0 * sign,
                on_boundary: outside <= p.max_boundary_outside_fraction && s_max > p.boundary_margin_m,
                far_offset_m: s_max,
                along_mid_m,
                along_extent_m: t_max - t_min,
                across_extent_m: across,
                across_mid_m: 0.5 * (s_min + s_max),
                hinge_grasp_m: grasp.0,
                near_edge_m: near.0,
                aspect: Some((t_max - t_min) / across),
                outside_fraction: Some(outside),
            }
        }
        _ => {
            let (t_c, s_c) = offset(&ctx.segment.centroid_m);
            let sign = if s_c >= 0.0 { 1.0 } else { -1.0 };
            let side = w0 * sign;
            Layout {
                side,
                on_boundary: s_c.abs() >= p.min_boundary_distance_fraction * ctx.segment.diameter_m,
                far_offset_m: 2.0 * s_c.abs(),
                along_mid_m: t_c,
                along_extent_m: line.length_m,
                across_extent_m: 2.0 * s_c.abs(),
                across_mid_m: s_c.abs(),
                // The centroid mirrored away from the hinge: the middle of the far edge of a
                // rectangle hinged along one side.
                hinge_grasp_m: ctx.segment.centroid_m + side * s_c.abs(),
                near_edge_m: line.point_m + line.direction * t_c,
                aspect: None,
                outside_fraction: None,
            }
        }
    }
}

fn line_hypotheses(ctx: &Context, lines: &[LineCandidate]) -> Vec<JointHypothesis> {
    let p = ctx.params;
    let mut out = Vec::new();
    let mut front_chains = Vec::new();
    let mut front_best: Option<(f64, &LineCandidate)> = None;
    // Indices in `out` of far-side hinges with the segment's extent across their edge, and of
    // hinges across the segment.
    let mut far_sides: Vec<(HingeAt, f64)> = Vec::new();
    let mut acrosses: Vec<HingeAt> = Vec::new();
    for cand in lines {
        let line = &cand.fit;
        let quality = ctx.line_quality(line);
        let lay = layout(ctx, line);
        let hinge_quality = quality * ctx.hinge_direction_factor(&line.direction);
        let evidence = |kind, angle| Evidence {
            kind,
            chain_indices: cand.chains.clone(),
            n_points: line.n_points,
            rms_m: line.rms_m,
            arc_span_rad: None,
            radius_m: None,
            line_length_m: Some(line.length_m),
            axis_to_segment_normal_rad: angle,
        };
        // Lever: with points, an elongated segment along this line; without, an edge spanning
        // most of the selection diameter.
        let is_lever = match lay.aspect {
            Some(aspect) => aspect >= p.lever_min_aspect,
            None => line.length_m >= 0.8 * ctx.segment.diameter_m,
        };
        let mut supports_front = false;
        let hinge = |axis_point: Vector3<f64>, grasp: Vector3<f64>| {
            let force = line.direction.cross(&(grasp - axis_point)).try_normalize(1e-12).unwrap_or(ctx.normal);
            // Towards the camera: the flap is opened towards the viewer.
            if force.dot(&grasp) > 0.0 { -force } else { force }
        };
        let axis_point = 0.5 * (line.start_m + line.end_m);
        let far_side = lay.hinge_grasp_m;
        // A hinge on the edge seen, grasped at the segment's far side from it.
        let on_the_edge = |kind, score, description| JointHypothesis {
            kind: JointKind::Revolute { axis_point_m: axis_point, axis_direction: line.direction },
            grasp_point_m: far_side,
            force_direction: hinge(axis_point, far_side),
            standard_error: StandardError {
                direction_rad: line.direction_std_rad,
                position_m: line.rms_m / (line.n_points as f64).sqrt(),
                radius_m: None,
            },
            score,
            evidence: evidence(kind, angle_between_lines(&line.direction, &ctx.normal)),
            description,
        };
        if lay.on_boundary && lay.aspect.is_none_or(|a| a < p.lever_min_aspect) {
            supports_front = true;
            // The edge seen and the segment's far side are the two places for the hinge.
            let (near_factor, far_factor) = match axis_point.norm() - far_side.norm() {
                d if d < -p.boundary_margin_m => (p.near_hinge_factor, 1.0),
                d if d > p.boundary_margin_m => (1.0, p.near_hinge_factor),
                _ => (1.0, 1.0),
            };
            out.push(on_the_edge(
                EvidenceKind::HingeLine,
                hinge_quality * p.hinge_prior * near_factor,
                format!(
                    "revolute (flap hinge): straight boundary edge {:.3} m long, grasp {:.3} m from the hinge",
                    line.length_m, lay.far_offset_m
                ),
            ));
            far_sides.push((
                HingeAt { index: out.len(), point_m: far_side, direction: line.direction },
                lay.across_extent_m,
            ));
            out.push(JointHypothesis {
                kind: JointKind::Revolute { axis_point_m: far_side, axis_direction: line.direction },
                grasp_point_m: lay.near_edge_m,
                force_direction: hinge(far_side, lay.near_edge_m),
                standard_error: StandardError {
                    direction_rad: line.direction_std_rad,
                    // Where the segment ends, within the boundary margin.
                    position_m: p.boundary_margin_m,
                    radius_m: None,
                },
                score: hinge_quality * p.hinge_prior * p.opposite_edge_prior * far_factor,
                evidence: evidence(
                    EvidenceKind::HingeOppositeEdge,
                    angle_between_lines(&line.direction, &ctx.normal),
                ),
                description: format!(
                    "revolute (flap hinge): the segment's far side from a straight edge {:.3} m long (the free edge), grasp {:.3} m from the hinge",
                    line.length_m, lay.far_offset_m
                ),
            });
        }
        let across = !lay.on_boundary
            && !is_lever
            && lay.outside_fraction.is_some_and(|f| f <= p.max_across_outside_fraction)
            && line.length_m >= p.min_across_span_fraction * lay.along_extent_m;
        if across {
            acrosses.push(HingeAt { index: out.len(), point_m: axis_point, direction: line.direction });
            out.push(on_the_edge(
                EvidenceKind::HingeAcross,
                hinge_quality * p.hinge_prior * p.across_prior,
                format!(
                    "revolute (flap hinge): straight edge {:.3} m long across the segment, {:.0}% of it beyond (a coplanar neighbour), grasp {:.3} m from the hinge",
                    line.length_m,
                    lay.outside_fraction.unwrap_or(0.0) * 100.0,
                    lay.far_offset_m
                ),
            ));
        }
        if is_lever {
            supports_front = true;
            let mid = line.point_m + lay.side * lay.across_mid_m;
            let ends = [
                mid + line.direction * (lay.along_mid_m - 0.5 * lay.along_extent_m),
                mid + line.direction * (lay.along_mid_m + 0.5 * lay.along_extent_m),
            ];
            // Camera y points down the image: the lower end is the likelier pivot.
            let lower = if ends[0].y >= ends[1].y { 0 } else { 1 };
            for (k, factor) in [(lower, 1.0), (1 - lower, 0.8)] {
                let (pivot, grasp) = (ends[k], ends[1 - k]);
                let force = ctx.normal.cross(&(grasp - pivot)).try_normalize(1e-12).unwrap_or(line.direction);
                out.push(JointHypothesis {
                    kind: JointKind::Revolute { axis_point_m: pivot, axis_direction: ctx.normal },
                    grasp_point_m: grasp,
                    force_direction: force,
                    standard_error: StandardError {
                        direction_rad: ctx.segment.plane_normal_std_rad,
                        // The pivot is placed at the bar's end; across the bar it is unknown
                        // within half the bar's width.
                        position_m: 0.5 * lay.across_extent_m,
                        radius_m: None,
                    },
                    score: quality * p.lever_prior * factor,
                    evidence: evidence(EvidenceKind::LeverLine, 0.0),
                    description: format!(
                        "revolute (lever): bar {:.3} m long about the segment normal at its {} end",
                        lay.along_extent_m,
                        if k == lower { "lower" } else { "upper" }
                    ),
                });
            }
        }
        if supports_front {
            front_chains.extend(cand.chains.iter().copied());
            if front_best.is_none_or(|(q, _)| quality > q) {
                front_best = Some((quality, cand));
            }
        }
    }
    if let Some((quality, best)) = front_best {
        front_chains.sort_unstable();
        front_chains.dedup();
        out.push(JointHypothesis {
            kind: JointKind::Prismatic { direction: ctx.normal },
            grasp_point_m: ctx.segment.centroid_m,
            force_direction: ctx.normal,
            standard_error: StandardError {
                direction_rad: ctx.segment.plane_normal_std_rad,
                position_m: 0.0,
                radius_m: None,
            },
            score: quality * p.prismatic_prior,
            evidence: Evidence {
                kind: EvidenceKind::FrontFace,
                chain_indices: front_chains,
                n_points: best.fit.n_points,
                rms_m: best.fit.rms_m,
                arc_span_rad: None,
                radius_m: None,
                line_length_m: Some(best.fit.length_m),
                axis_to_segment_normal_rad: 0.0,
            },
            description: "prismatic (drawer): pull along the segment normal, grasped at the centroid".into(),
        });
    }
    snap_far_sides_to_edges_across(ctx, &mut out, &far_sides, &acrosses);
    out
}

/// A hinge hypothesis pushed to the list, with its axis, for the pass that moves far sides.
#[derive(Debug, Clone, Copy)]
struct HingeAt {
    index: usize,
    point_m: Vector3<f64>,
    direction: Vector3<f64>,
}

/// A far-side hinge lies where the segment ends. When the segment took in a coplanar
/// neighbour beyond the hinge (a lid opened flush with the wall behind it), that is the
/// neighbour's far end, and a straight edge across the segment, parallel and near it, is the
/// hinge itself: the far-side hypothesis moves onto that edge, which then goes as a hypothesis
/// of its own (it would repeat the moved one).
fn snap_far_sides_to_edges_across(
    ctx: &Context,
    out: &mut Vec<JointHypothesis>,
    far_sides: &[(HingeAt, f64)],
    acrosses: &[HingeAt],
) {
    let p = ctx.params;
    let mut used = Vec::new();
    for (far, across_extent_m) in far_sides {
        let nearest = acrosses
            .iter()
            .filter(|a| angle_between_lines(&a.direction, &far.direction) <= p.merge_angle_rad)
            .map(|a| {
                let r = a.point_m - far.point_m;
                (a, (r - far.direction * r.dot(&far.direction)).norm())
            })
            .filter(|&(_, d)| d <= p.max_across_outside_fraction * across_extent_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((a, d)) = nearest else { continue };
        let position_m = out[a.index].standard_error.position_m;
        let h = &mut out[far.index];
        h.kind = JointKind::Revolute { axis_point_m: a.point_m, axis_direction: a.direction };
        h.standard_error.position_m = position_m;
        h.description.push_str(&format!(
            "; at the straight edge across the segment {d:.3} m inside its far side (a coplanar neighbour beyond)"
        ));
        used.push(a.index);
    }
    used.sort_unstable();
    used.dedup();
    for j in used.into_iter().rev() {
        out.remove(j);
    }
}

//! The settings of [`fit_joint_models`](super::fit_joint_models): thresholds, priors and their defaults.

use std::f64::consts::PI;

use crate::fitting::circle2d::CircleMethod;
use crate::fitting::geometry::DEFAULT_LM_MAX_ITERATIONS;
use crate::fitting::{FitError, check_positive};

/// Which plane chains are projected onto for circle fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum PlaneStrategy {
    /// Each chain's own PCA plane (the thesis).
    Own,
    /// The segment's plane.
    Segment,
    /// The better supported of the two ([`PlaneChoice::Best`]).
    ///
    /// [`PlaneChoice::Best`]: crate::fitting::PlaneChoice::Best
    #[default]
    Best,
}

/// Parameters of [`fit_joint_models`].
///
/// [`fit_joint_models`]: super::fit_joint_models
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelFitParams {
    pub circle_method: CircleMethod,
    pub plane: PlaneStrategy,
    /// [`GivenPlane::tolerance_m`] for the segment plane.
    ///
    /// [`GivenPlane::tolerance_m`]: crate::fitting::GivenPlane::tolerance_m
    pub plane_tolerance_m: f64,
    /// [`GivenPlane::tilt_tolerance_rad`] for the segment plane.
    ///
    /// [`GivenPlane::tilt_tolerance_rad`]: crate::fitting::GivenPlane::tilt_tolerance_rad
    pub plane_tilt_tolerance_rad: f64,
    pub lm_max_iterations: usize,
    /// Chains with fewer points are not fitted.
    pub min_chain_points: usize,
    /// The thesis's filter: circle diameter at least this fraction of the selection diameter.
    pub min_diameter_fraction: f64,
    /// Circles larger than this fraction of the selection diameter are rejected.
    pub max_diameter_fraction: f64,
    /// Arcs covering less are rejected: their radius is unreliable (about 89 mm off on a 30
    /// degree arc: docs/design.md, Circle fits).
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
    ///
    /// [`EvidenceKind::HingeAcross`]: super::EvidenceKind::HingeAcross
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
    ///
    /// [`EvidenceKind::HingeAcross`]: super::EvidenceKind::HingeAcross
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
    ///
    /// [`SegmentInfo::edge_on_rms_ratio`]: super::SegmentInfo::edge_on_rms_ratio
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
            // Low enough that a lid seen closed or nearly so, whose sides run along the line
            // of sight, ranks its back edge clearly above a side edge (90 degrees off) for the
            // hinge.
            along_sight_hinge_factor: 0.7,
            off_level_hinge_factor: 0.6,
            // Above the tilt that noise gives a level lid's fitted plane, below the tasks' lid
            // opened 0.1 rad.
            min_hinge_tilt_rad: 4_f64.to_radians(),
            lever_prior: 0.9,
            prismatic_prior: 0.7,
            across_prior: 0.6,
            merge_angle_rad: 5_f64.to_radians(),
            merge_distance_m: 0.01,
            merge_radius_fraction: 0.1,
            max_hypotheses: 12,
            // The Kinect drops pixels from 70 degrees and all of them by 82 (sim NoiseModel):
            // beyond this a flap's segment is a sliver whose plane, extent and hinge the
            // sensor hardly saw, so any axis fitted to it is a guess.
            max_incidence_rad: 75_f64.to_radians(),
            // A sliver seen edge-on fits a plane through the camera about as well as its own
            // (a ratio near 1, its own plane then decided by noise and it may pass for a lever
            // bar); parts whose plane the sensor saw fit the edge-on plane several times worse.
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

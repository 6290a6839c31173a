//! The settings of [`suggest_segments`](super::suggest_segments), with their defaults and checks.

use crate::segmentation::SegmentationError;

/// Settings of [`suggest_segments`]. Distances in metres, angles in radians.
///
/// [`suggest_segments`]: super::suggest_segments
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
    /// through one face of a box then cannot take the neighbouring face (docs/design.md, RANSAC
    /// planes).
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
    ///
    /// [`DARK_MAX_STEP`]: super::colour::DARK_MAX_STEP
    pub colour_max_angle_rad: f64,
    /// After all planes are extracted, each cluster takes in the depth-continuous,
    /// colour-continuous points that no plane took and that lie within this distance of its
    /// plane: the curved parts of a wheel (rim tube, spokes, hub) around the planar band a
    /// plane finds, and a plate's thin edge faces. 0 turns it off.
    pub absorb_slab_m: f32,
    /// Each plane's cluster is split into regions of one colour by their mean colours
    /// ([`split_by_colour`]): parts in one plane that the pixel test cannot
    /// part along a long seam.
    ///
    /// [`split_by_colour`]: crate::segmentation::regions::split_by_colour
    pub split_by_colour: bool,
    /// A piece that a larger neighbour encloses in the image and touches along a small part
    /// of its outline joins it whatever their colours (a wheel's spokes and hub, painted
    /// unlike its rim and parted from it by colour); see [`MAX_ENCLOSED_CONTACT`]. Needs
    /// `absorb_slab_m` > 0.
    ///
    /// [`MAX_ENCLOSED_CONTACT`]: super::merge::MAX_ENCLOSED_CONTACT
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

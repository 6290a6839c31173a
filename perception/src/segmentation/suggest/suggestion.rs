//! What [`suggest_segments`](super::suggest_segments) gives: the suggestions, and the cursor the
//! supervisor steps through them with.

use surrogate_compute::Plane;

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
    ///
    /// [`suggest_segments`]: super::suggest_segments
    pub score: f64,
    /// Mean of the cluster's points, sensor optical frame.
    pub centroid_m: [f64; 3],
    /// Largest distance between two of its points (approximate, see [`Selection::diameter_m`]).
    ///
    /// [`Selection::diameter_m`]: crate::segmentation::Selection::diameter_m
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

    #[expect(clippy::should_implement_trait, reason = "a cursor that wraps around, not an iterator")]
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

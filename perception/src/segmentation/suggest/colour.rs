//! The colour tests: continuity between two pixels, and one material between two clusters.

/// Pixels whose RGB vector is shorter than this are "dark": their colour direction is
/// mostly noise, so they are compared by distance.
pub const DARK_NORM: f32 = 50.0;
/// The largest RGB distance between two neighbouring pixels of one part when either is dark.
pub const DARK_MAX_STEP: f32 = 40.0;

/// The colour-continuity test between two pixels; always true without colour.
#[derive(Debug)]
pub(super) struct Colour<'a> {
    pub(super) rgb: Option<&'a [u8]>,
    cos_min: f32,
}

impl<'a> Colour<'a> {
    pub(super) fn new(rgb: Option<&'a [u8]>, max_angle_rad: f64) -> Self {
        Self { rgb: rgb.filter(|_| max_angle_rad > 0.0), cos_min: max_angle_rad.cos() as f32 }
    }

    pub(super) fn near(&self, i: u32, j: u32) -> bool {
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

impl Colour<'_> {
    /// Whether two clusters have the same hue: the angle between their mean RGB vectors is
    /// at most [`MATERIAL_MAX_ANGLE_RAD`]. Shading scales a colour, so one material's lit and
    /// shaded faces agree; the means of thousands of pixels carry almost no noise, so far
    /// smaller differences count here than between two pixels. Without colour: true.
    pub(super) fn same_material(&self, a: &[u32], b: &[u32]) -> bool {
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

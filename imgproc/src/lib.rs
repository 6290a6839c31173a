//! Image-space operations for model fitting, through OpenCV: Canny edges on
//! the registered colour image, as the edge mask the compute engine lifts
//! into 3D (`Kernels::project_edges`).

use opencv::core::{CV_8UC1, CV_8UC3, Mat};
use opencv::prelude::*;
use surrogate_compute::EdgeMask;

/// What can go wrong; names the parameter at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImgprocError {
    #[error("invalid {field}: {reason}")]
    InvalidInput { field: &'static str, reason: String },
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Canny settings. Thresholds are on the gradient magnitude of the 8-bit
/// grey image (OpenCV's L2 gradient, Sobel aperture `aperture`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CannyParams {
    pub low_threshold: f64,
    pub high_threshold: f64,
    /// Sobel aperture: 3, 5 or 7.
    pub aperture: i32,
    /// Gaussian blur sigma before Canny, in pixels (0 = none): the Kinect's
    /// colour noise otherwise breaks edges into fragments.
    pub blur_sigma_px: f64,
}

impl Default for CannyParams {
    fn default() -> Self {
        Self { low_threshold: 30.0, high_threshold: 90.0, aperture: 3, blur_sigma_px: 1.0 }
    }
}

impl CannyParams {
    pub fn validate(&self) -> Result<(), ImgprocError> {
        let bad = |field, reason: String| Err(ImgprocError::InvalidInput { field, reason });
        if !(self.low_threshold.is_finite() && self.low_threshold >= 0.0) {
            return bad("low_threshold", format!("{} must be finite and >= 0", self.low_threshold));
        }
        if !(self.high_threshold.is_finite() && self.high_threshold >= self.low_threshold) {
            return bad("high_threshold", format!("{} must be finite and >= low_threshold", self.high_threshold));
        }
        if ![3, 5, 7].contains(&self.aperture) {
            return bad("aperture", format!("{} must be 3, 5 or 7", self.aperture));
        }
        if !(self.blur_sigma_px.is_finite() && (0.0..=10.0).contains(&self.blur_sigma_px)) {
            return bad("blur_sigma_px", format!("{} must be in [0, 10]", self.blur_sigma_px));
        }
        Ok(())
    }
}

/// Canny edges of an rgb8 image (row-major, 3 bytes per pixel): non-zero =
/// edge pixel.
pub fn canny_rgb8(rgb: &[u8], width: u32, height: u32, params: &CannyParams) -> Result<EdgeMask, ImgprocError> {
    params.validate()?;
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(ImgprocError::InvalidInput { field: "width", reason: format!("image size {width}x{height}") });
    }
    if rgb.len() != w * h * 3 {
        return Err(ImgprocError::InvalidInput {
            field: "rgb",
            reason: format!("{} bytes for {width}x{height} rgb8 ({} expected)", rgb.len(), w * h * 3),
        });
    }
    let mut colour = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, 0.into())?;
    colour.data_bytes_mut()?.copy_from_slice(rgb);
    let mut grey = Mat::default();
    // The bindings follow the system OpenCV (Debian 12: 4.6, before 4.11's
    // AlgorithmHint arguments).
    opencv::imgproc::cvt_color(&colour, &mut grey, opencv::imgproc::COLOR_RGB2GRAY, 0)?;
    let smoothed = if params.blur_sigma_px > 0.0 {
        let mut out = Mat::default();
        opencv::imgproc::gaussian_blur(
            &grey,
            &mut out,
            opencv::core::Size::new(0, 0),
            params.blur_sigma_px,
            params.blur_sigma_px,
            opencv::core::BORDER_REPLICATE,
        )?;
        out
    } else {
        grey
    };
    let mut edges = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC1, 0.into())?;
    opencv::imgproc::canny(&smoothed, &mut edges, params.low_threshold, params.high_threshold, params.aperture, true)?;
    Ok(EdgeMask { width, height, data: edges.data_bytes()?.to_vec() })
}

#[cfg(test)]
#[expect(clippy::unwrap_used, reason = "tests")]
mod tests {
    use super::*;

    /// A dark square on a light background: edges lie on its border only.
    #[test]
    fn canny_finds_the_border_of_a_square() {
        let (w, h) = (64u32, 48u32);
        let mut rgb = vec![220u8; (w * h * 3) as usize];
        for v in 12..36 {
            for u in 20..44 {
                let i = 3 * (v * w as usize + u);
                rgb[i..i + 3].copy_from_slice(&[30, 40, 50]);
            }
        }
        let m = canny_rgb8(&rgb, w, h, &CannyParams::default()).unwrap();
        let on = |u: usize, v: usize| m.data[v * w as usize + u] != 0;
        let count = m.data.iter().filter(|&&e| e != 0).count();
        assert!(count > 4 * 20 && count < 4 * 24 * 3, "{count} edge pixels");
        // Near the left border (u 19 or 20) at mid height, none in the middle or far outside.
        assert!(on(19, 24) || on(20, 24));
        assert!(!on(32, 24));
        assert!(!on(5, 5));
    }

    #[test]
    fn bad_input_names_the_field() {
        let e = canny_rgb8(&[0; 10], 4, 4, &CannyParams::default()).unwrap_err();
        assert!(e.to_string().contains("rgb"), "{e}");
        let p = CannyParams { aperture: 4, ..CannyParams::default() };
        assert!(canny_rgb8(&[0; 48], 4, 4, &p).unwrap_err().to_string().contains("aperture"));
    }
}

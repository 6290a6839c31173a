//! Removing the depth sensor's quantisation terraces from flat surfaces before ICP.
//!
//! A Kinect reports disparity in steps of 1/8 pixel: about 3 mm of depth at 1 m, more than
//! its noise there (1.4 mm). An oblique flat face therefore comes back as a staircase of
//! terraces along its depth gradient, and the terraces move across the face as the part
//! moves. Point-to-plane ICP between two staircases has its minimum where their terraces
//! line up, not where the faces do: a face tracked as it moves slides sideways with the
//! terraces, and the joint axis estimated from its poses tilts.
//!
//! Each point whose neighbourhood is flat is moved along its normal onto the plane through
//! its neighbourhood's mean (the first-order moving-least-squares projection). The move is
//! along the normal only, so the face's outline, which pins its in-plane position, stays
//! where the sensor saw it. Where the neighbours' normals disagree with the centre's (edges,
//! creases, a knob's curve) the point is left as measured: projecting there would round the
//! shape, and the rounding changes with the view.

use rayon::prelude::*;
use surrogate_compute::types::is_finite;
use surrogate_compute::{Cloud, CloudPoint};

use crate::window_normals::PixelBox;

/// Settings of the projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceSmoothing {
    /// Half width of the neighbourhood (2 means 5x5); 0 leaves every point as measured.
    pub radius_px: u32,
    /// A point is projected only when the normal of every neighbour on its surface is within
    /// this angle of its own.
    pub max_normal_angle_rad: f32,
    /// Neighbours whose depth differs from the centre's by more than this fraction of it lie
    /// on another surface and are ignored.
    pub max_depth_step_ratio: f32,
}

impl Default for SurfaceSmoothing {
    fn default() -> Self {
        // 5x5 spans two to three terraces of an oblique face at 1 m; 20 degrees passes the
        // window normals' noise on a flat face but not the turn of a 20 mm knob or a crease.
        Self { radius_px: 2, max_normal_angle_rad: 20f32.to_radians(), max_depth_step_ratio: 0.01 }
    }
}

impl SurfaceSmoothing {
    /// Every setting in range; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.radius_px > 7 {
            return Err(("surface_smoothing.radius_px", format!("{} exceeds 7", self.radius_px)));
        }
        let a = self.max_normal_angle_rad;
        if !(a.is_finite() && a > 0.0 && a <= std::f32::consts::FRAC_PI_2) {
            return Err(("surface_smoothing.max_normal_angle_rad", format!("{a} must be in (0, pi/2]")));
        }
        let r = self.max_depth_step_ratio;
        if !(r.is_finite() && r > 0.0 && r <= 1.0) {
            return Err(("surface_smoothing.max_depth_step_ratio", format!("{r} must be in (0, 1]")));
        }
        Ok(())
    }
}

/// Writes, for each pixel of `b`, the point of the organised `cloud` projected onto its local
/// plane where its neighbourhood is flat, else the point as measured (NaN stays NaN); `out`
/// holds one point per pixel of the frame and nothing outside `b` changes. `normals` are the
/// window normals of `cloud` (NaN where unknown); a neighbour without one makes its centre
/// count as not flat, so pixels within `radius_px` of where normals stop keep their points.
pub(crate) fn project_onto_local_planes(
    cloud: &Cloud,
    normals: &[CloudPoint],
    b: PixelBox,
    s: &SurfaceSmoothing,
    out: &mut [CloudPoint],
) {
    let w = cloud.width as usize;
    let (u0, u1) = (b.u0 as usize, (b.u0 + b.width) as usize);
    let min_cos = s.max_normal_angle_rad.cos();
    let r = s.radius_px as i64;
    out.par_chunks_mut(w).enumerate().skip(b.v0 as usize).take(b.height as usize).for_each(|(v, row)| {
        for (u, out) in row.iter_mut().enumerate().take(u1).skip(u0) {
            *out = if r == 0 {
                cloud.points[v * w + u]
            } else {
                project_one(cloud, normals, u as i64, v as i64, r, min_cos, s)
            };
        }
    });
}

fn project_one(
    cloud: &Cloud,
    normals: &[CloudPoint],
    u: i64,
    v: i64,
    r: i64,
    min_cos: f32,
    s: &SurfaceSmoothing,
) -> CloudPoint {
    let (w, h) = (cloud.width as i64, cloud.height as i64);
    let i = (v * w + u) as usize;
    let p = cloud.points[i];
    let n = normals[i];
    if !is_finite(&p) || !is_finite(&n) {
        return p;
    }
    let gate = s.max_depth_step_ratio * p[2];
    let mut sum = [0.0f64; 3];
    let mut count = 0u32;
    for vv in (v - r).max(0)..=(v + r).min(h - 1) {
        for uu in (u - r).max(0)..=(u + r).min(w - 1) {
            let j = (vv * w + uu) as usize;
            let q = cloud.points[j];
            // NaN compares false: pixels without depth are not neighbours.
            if !((q[2] - p[2]).abs() <= gate) {
                continue;
            }
            let m = normals[j];
            // A neighbour without a normal, or turned away, means the surface is not flat here.
            if !(m[0] * n[0] + m[1] * n[1] + m[2] * n[2] >= min_cos) {
                return p;
            }
            for (a, qa) in sum.iter_mut().zip(q) {
                *a += qa as f64;
            }
            count += 1;
        }
    }
    let c = count as f64;
    let offset: f64 = (0..3).map(|a| n[a] as f64 * (p[a] as f64 - sum[a] / c)).sum();
    [
        (p[0] as f64 - n[0] as f64 * offset) as f32,
        (p[1] as f64 - n[1] as f64 * offset) as f32,
        (p[2] as f64 - n[2] as f64 * offset) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use surrogate_compute::Intrinsics;
    use surrogate_compute::cpu::CpuBackend;
    use surrogate_compute::normals::NormalParams;
    use surrogate_compute::{DepthImage, Kernels};

    const K: Intrinsics = Intrinsics::KINECT_640X480;

    /// A Kinect-like disparity quantisation: 1/8 px of disparity over a 7.5 cm baseline.
    fn quantise(z: f64) -> f64 {
        let d = K.fx * 0.075 / z;
        K.fx * 0.075 / ((d * 8.0).round() / 8.0)
    }

    /// A frame of an oblique plane through (0, 0, 1 m) with normal `n`, depth quantised, and
    /// a 12 cm-wide block standing 5 cm in front of it in the middle columns.
    fn frame(n: [f64; 3]) -> Cloud {
        let mut depth = vec![f32::NAN; K.pixel_count()];
        for v in 0..K.height {
            for u in 0..K.width {
                let ray = [(u as f64 - K.cx) / K.fx, (v as f64 - K.cy) / K.fy, 1.0];
                // n . (z ray - (0, 0, 1)) = 0
                let z = n[2] / (n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2]);
                let z = if (300..340).contains(&u) { z - 0.05 } else { z };
                depth[(v * K.width + u) as usize] = quantise(z) as f32;
            }
        }
        CpuBackend::new()
            .unproject(&DepthImage { width: K.width, height: K.height, depth_m: depth }, &K)
            .expect("unproject")
    }

    fn smoothed(cloud: &Cloud, s: &SurfaceSmoothing) -> Vec<CloudPoint> {
        let normals = CpuBackend::new().normals_organized(cloud, &NormalParams::default()).expect("normals");
        let mut out = vec![[f32::NAN; 3]; cloud.points.len()];
        let b = PixelBox { u0: 0, v0: 0, width: cloud.width, height: cloud.height };
        project_onto_local_planes(cloud, &normals, b, s, &mut out);
        out
    }

    fn plane_rms_mm(points: &[CloudPoint], pixels: impl Iterator<Item = usize>, n: [f64; 3]) -> f64 {
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let (mut sum, mut count) = (0.0, 0);
        for i in pixels {
            let p = points[i];
            let d = (n[0] * p[0] as f64 + n[1] * p[1] as f64 + n[2] * (p[2] as f64 - 1.0)) / l;
            sum += d * d;
            count += 1;
        }
        (sum / count as f64).sqrt() * 1e3
    }

    #[test]
    fn terraces_of_an_oblique_plane_flatten_and_points_stay_on_their_side_of_an_edge() {
        let n = [0.0, -0.6, 0.8];
        let cloud = frame(n);
        let out = smoothed(&cloud, &SurfaceSmoothing::default());
        // Away from the block and the image border.
        let interior = || (20..460).flat_map(|v| (20..280).map(move |u| v * 640 + u));
        let before = plane_rms_mm(&cloud.points, interior(), n);
        let after = plane_rms_mm(&out, interior(), n);
        assert!(before > 0.6, "the quantised plane is terraced: {before:.2} mm RMS");
        assert!(after < 0.5 * before, "terraces remain: {before:.2} -> {after:.2} mm RMS");
        // The move is along the (estimated) normal: the in-plane position is kept.
        let mut largest_m = 0.0f64;
        for i in interior() {
            let d: Vec<f64> = (0..3).map(|a| (out[i][a] - cloud.points[i][a]) as f64).collect();
            let normal_part: f64 = (0..3).map(|a| d[a] * n[a]).sum();
            let sideways = (0..3).map(|a| (d[a] - normal_part * n[a]).powi(2)).sum::<f64>().sqrt();
            largest_m = largest_m.max(sideways);
        }
        assert!(largest_m < 2e-4, "a point moved {:.3} mm within the plane", largest_m * 1e3);
        // The block's front is 5 cm nearer: nothing of the wall is averaged into its edge
        // columns, and the edges themselves (normals turn there) keep their measured points.
        for v in 100..380 {
            for u in [299usize, 300, 339, 340] {
                let i = v * 640 + u;
                let moved = (0..3).map(|a| (out[i][a] - cloud.points[i][a]).abs()).fold(0.0, f32::max);
                assert!(moved < 0.004, "pixel ({u}, {v}) moved {moved} m across the block's edge");
            }
        }
    }

    /// A V-shaped fold facing the camera (faces at +-27 degrees, so 53 degrees apart): the
    /// fold's pixels keep their measured points, which an ungated projection would move.
    #[test]
    fn a_crease_keeps_its_measured_points() {
        let mut depth = vec![f32::NAN; K.pixel_count()];
        for v in 0..K.height {
            for u in 0..K.width {
                let x = (u as f64 - K.cx) / K.fx;
                // z = 1 + 0.5 |X| with X = x z.
                let z = 1.0 / (1.0 - 0.5 * x.abs());
                depth[(v * K.width + u) as usize] = quantise(z) as f32;
            }
        }
        let cloud = CpuBackend::new()
            .unproject(&DepthImage { width: K.width, height: K.height, depth_m: depth }, &K)
            .expect("unproject");
        let fold = K.cx.round() as usize;
        let moved = |out: &[CloudPoint]| {
            let mut largest = 0.0f32;
            for v in 50..430 {
                for u in fold - 1..=fold + 1 {
                    let i = v * 640 + u;
                    largest = largest.max((0..3).map(|a| (out[i][a] - cloud.points[i][a]).abs()).fold(0.0, f32::max));
                }
            }
            largest
        };
        let gated = moved(&smoothed(&cloud, &SurfaceSmoothing::default()));
        let ungated = moved(&smoothed(
            &cloud,
            &SurfaceSmoothing { max_normal_angle_rad: std::f32::consts::FRAC_PI_2, ..SurfaceSmoothing::default() },
        ));
        assert_eq!(gated, 0.0, "the fold's points moved");
        assert!(ungated > 5e-4, "an ungated projection would move them too ({ungated} m): the case tests nothing");
    }

    #[test]
    fn radius_zero_and_missing_depth_leave_points_as_measured() {
        let mut cloud = frame([0.0, -0.6, 0.8]);
        for i in (0..cloud.points.len()).step_by(7) {
            cloud.points[i] = [f32::NAN; 3];
        }
        let off = smoothed(&cloud, &SurfaceSmoothing { radius_px: 0, ..SurfaceSmoothing::default() });
        assert!(off.iter().zip(&cloud.points).all(|(a, b)| a == b || (a[2].is_nan() && b[2].is_nan())));
        let on = smoothed(&cloud, &SurfaceSmoothing::default());
        for i in (0..cloud.points.len()).step_by(7) {
            assert!(on[i].iter().all(|c| c.is_nan()), "pixel {i} gained a point");
        }
    }

    #[test]
    fn only_the_box_is_written() {
        let cloud = frame([0.0, -0.6, 0.8]);
        let normals = CpuBackend::new().normals_organized(&cloud, &NormalParams::default()).expect("normals");
        let mut out = vec![[7.0f32; 3]; cloud.points.len()];
        let b = PixelBox { u0: 100, v0: 50, width: 60, height: 40 };
        project_onto_local_planes(&cloud, &normals, b, &SurfaceSmoothing::default(), &mut out);
        for v in 0..480u32 {
            for u in 0..640u32 {
                let inside = (100..160).contains(&u) && (50..90).contains(&v);
                let p = out[(v * 640 + u) as usize];
                assert_eq!(p == [7.0; 3], !inside, "pixel ({u}, {v})");
            }
        }
    }

    #[test]
    fn settings_out_of_range_name_the_field() {
        let bad = [
            (SurfaceSmoothing { radius_px: 8, ..SurfaceSmoothing::default() }, "surface_smoothing.radius_px"),
            (
                SurfaceSmoothing { max_normal_angle_rad: 0.0, ..SurfaceSmoothing::default() },
                "surface_smoothing.max_normal_angle_rad",
            ),
            (
                SurfaceSmoothing { max_depth_step_ratio: f32::NAN, ..SurfaceSmoothing::default() },
                "surface_smoothing.max_depth_step_ratio",
            ),
        ];
        for (s, field) in bad {
            assert_eq!(s.validate().map_err(|e| e.0), Err(field));
        }
        assert!(SurfaceSmoothing::default().validate().is_ok());
    }
}

//! Helpers shared by the integration tests.
#![allow(dead_code, reason = "shared by test binaries that each use a part of it")]

use nalgebra::{Point3, Vector3};
use surrogate_sim::{NoiseModel, RenderedFrame, Renderer, Scene, VirtualKinect};

/// The default camera with another noise model.
pub fn camera(noise: NoiseModel) -> VirtualKinect {
    VirtualKinect { noise, ..VirtualKinect::default_pr2() }
}

pub fn render(scene: &Scene, noise: NoiseModel, seed: u64) -> RenderedFrame {
    Renderer::new(camera(noise)).render(scene, 0, 0.0, seed)
}

/// Camera centre and the ray through pixel (u, v) in base_link, scaled so that the ray
/// parameter is the depth z; written independently of the renderer's ray table.
pub fn pixel_ray(cam: &VirtualKinect, u: u32, v: u32) -> (Point3<f64>, Vector3<f64>) {
    let k = cam.intrinsics;
    let d_cam = Vector3::new((f64::from(u) - k.cx) / k.fx, (f64::from(v) - k.cy) / k.fy, 1.0);
    (cam.base_from_camera * Point3::origin(), cam.base_from_camera.rotation * d_cam)
}

/// Number of pixels carrying any of `ids`.
pub fn count_labels(frame: &RenderedFrame, ids: &[u16]) -> usize {
    frame.labels.iter().filter(|l| ids.contains(l)).count()
}

pub fn label(scene: &Scene, mechanism: Option<&str>, part: &str) -> u16 {
    scene.label_id(mechanism, part).unwrap_or_else(|| panic!("no label {mechanism:?}/{part}"))
}

/// JSON values equal up to float parsing: serde_json without its `float_roundtrip` feature may
/// read a printed f64 back one ulp off.
pub fn json_close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => match (x.as_f64(), y.as_f64()) {
            (Some(x), Some(y)) => (x - y).abs() <= 1e-15 * x.abs().max(1.0),
            _ => x == y,
        },
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(x, y)| json_close(x, y)),
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| json_close(v, w)))
        }
        _ => a == b,
    }
}

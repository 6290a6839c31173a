//! The registration oracles the self-check and the end-to-end tests share: PCL's bunny scans
//! registered as PCL's own test registers them, and PCL's milk carton, moved by a known motion
//! and registered back onto its scene, which must come back as the motion's inverse.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use surrogate_compute::CloudPoint;
use surrogate_proto::v1::{IcpAssociation, IcpMethod, PointCloud2, RegisterCloudsRequest};

/// PCL's result for `bun0.pcd` registered onto `bun4.pcd` (its ICP test): the top three rows of
/// `target_from_source`.
pub const BUN0_TO_BUN4_PCL: [[f64; 4]; 3] =
    [[0.8806, 0.03648, -0.4724, 0.03453], [-0.02354, 0.9992, 0.03326, -0.001519], [0.4732, -0.01817, 0.8808, 0.04116]];

/// PCL's ICP test as a request: point-to-point, nearest neighbours, PCL's settings.
pub fn bun0_to_bun4_request(bun0: PointCloud2, bun4: PointCloud2) -> RegisterCloudsRequest {
    RegisterCloudsRequest {
        source: Some(bun0),
        target: Some(bun4),
        method: IcpMethod::PointToPoint as i32,
        association: IcpAssociation::NearestNeighbor as i32,
        max_iterations: 50,
        max_correspondence_distance_m: 0.05,
        translation_epsilon_m: 1e-4,
        ..Default::default()
    }
}

/// The motion applied to `milk.pcd` before it is registered onto
/// `milk_cartoon_all_small_clorox.pcd`: 3 cm along x and 10 deg about z.
pub fn milk_moved_from_model() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.03, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 10f64.to_radians()),
    )
}

/// `points` moved by `moved_from_model`, in `f32` as clouds carry them.
pub fn moved(points: &[CloudPoint], moved_from_model: &Isometry3<f64>) -> Vec<CloudPoint> {
    points
        .iter()
        .map(|p| {
            let q = moved_from_model * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

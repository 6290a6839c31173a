//! Plain conversions between the wire's geometry and nalgebra's, for code inside the process:
//! vectors and points as `From` both ways, and an isometry onto the wire. Decoding a
//! `Transform` from a request checks it and names the field, so that stays
//! [`crate::convert::decode_transform`].

use nalgebra::{Isometry3, Point3, Quaternion, UnitQuaternion, Vector3};

use crate::v1;

impl From<Vector3<f64>> for v1::Vector3 {
    fn from(v: Vector3<f64>) -> Self {
        Self { x: v.x, y: v.y, z: v.z }
    }
}

impl From<&Vector3<f64>> for v1::Vector3 {
    fn from(v: &Vector3<f64>) -> Self {
        (*v).into()
    }
}

impl From<Point3<f64>> for v1::Vector3 {
    fn from(p: Point3<f64>) -> Self {
        p.coords.into()
    }
}

impl From<[f64; 3]> for v1::Vector3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Self { x, y, z }
    }
}

impl From<v1::Vector3> for Vector3<f64> {
    fn from(v: v1::Vector3) -> Self {
        Vector3::new(v.x, v.y, v.z)
    }
}

impl From<v1::Vector3> for Point3<f64> {
    fn from(v: v1::Vector3) -> Self {
        Point3::new(v.x, v.y, v.z)
    }
}

impl From<v1::Vector3> for [f64; 3] {
    fn from(v: v1::Vector3) -> Self {
        [v.x, v.y, v.z]
    }
}

impl From<&Isometry3<f64>> for v1::Transform {
    fn from(iso: &Isometry3<f64>) -> Self {
        crate::convert::encode_transform(iso)
    }
}

/// An isometry from plain numbers: a translation, metres, and a quaternion (x, y, z, w),
/// normalised here.
pub fn isometry_from_xyzw(translation: [f64; 3], rotation_xyzw: [f64; 4]) -> Isometry3<f64> {
    let [x, y, z, w] = rotation_xyzw;
    Isometry3::from_parts(Vector3::from(translation).into(), UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)))
}

/// A pose a peer of ours sent (well formed by construction); absent or invalid: the identity.
/// Requests from outside are decoded with [`crate::convert::decode_transform`] instead, which
/// refuses a bad one and names its field.
pub fn isometry_or_identity(t: Option<&v1::Transform>) -> Isometry3<f64> {
    t.and_then(|t| crate::convert::decode_transform(t, "pose").ok()).unwrap_or_else(Isometry3::identity)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_and_points_round_trip_exactly() {
        let v = Vector3::new(0.1, -2.5, 1e-9);
        let w: v1::Vector3 = v.into();
        assert_eq!((w.x, w.y, w.z), (0.1, -2.5, 1e-9));
        assert_eq!(Vector3::from(w), v);
        assert_eq!(Point3::from(w), Point3::from(v));
        assert_eq!(<[f64; 3]>::from(w), [0.1, -2.5, 1e-9]);
        assert_eq!(v1::Vector3::from([0.1, -2.5, 1e-9]), w);
        assert_eq!(v1::Vector3::from(Point3::from(v)), w);
    }

    #[test]
    fn an_isometry_goes_on_the_wire_as_encode_transform_puts_it() {
        let iso = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, 0.2, -0.3));
        assert_eq!(v1::Transform::from(&iso), crate::convert::encode_transform(&iso));
    }
}

//! Analytic primitives and exact ray intersections in a primitive's local frame.
//!
//! Rays are `o + t * d` with `d` not necessarily unit: the renderer passes camera rays scaled so
//! that their optical-axis component is 1, which makes `t` the depth `z` directly. Solids are seen
//! from outside only (a ray starting inside a solid does not hit it).

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};

/// A primitive's shape in its own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Shape {
    /// Infinite two-sided plane z = 0 (normal +z).
    Plane,
    /// Box centred at the origin.
    Cuboid { half_m: Vector3<f64> },
    /// Capped cylinder about the z axis, centred at the origin.
    Cylinder { radius_m: f64, half_length_m: f64 },
    /// Torus about the z axis: tube of radius `minor_m` around a circle of radius `major_m` in z = 0.
    Torus { major_m: f64, minor_m: f64 },
    /// Sphere centred at the origin.
    Sphere { radius_m: f64 },
}

/// Sphere-tracing stops once the torus distance is below this (metres); Newton steps refine it.
const TORUS_EPS_M: f64 = 1e-6;
const TORUS_MAX_STEPS: usize = 96;

impl Shape {
    /// Half extents of the local bounding box; `None` for unbounded shapes.
    pub(crate) fn local_half_extents(&self) -> Option<Vector3<f64>> {
        match *self {
            Shape::Plane => None,
            Shape::Cuboid { half_m } => Some(half_m),
            Shape::Cylinder { radius_m, half_length_m } => Some(Vector3::new(radius_m, radius_m, half_length_m)),
            Shape::Torus { major_m, minor_m } => Some(Vector3::new(major_m + minor_m, major_m + minor_m, minor_m)),
            Shape::Sphere { radius_m } => Some(Vector3::repeat(radius_m)),
        }
    }

    /// Smallest `t` in `(t_min, t_max)` where the ray enters the shape, if any.
    #[inline]
    pub(crate) fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_min: f64, t_max: f64) -> Option<f64> {
        match *self {
            Shape::Plane => plane_hit(o, d, t_min, t_max),
            Shape::Cuboid { half_m } => cuboid_hit(o, d, &half_m, t_min, t_max),
            Shape::Sphere { radius_m } => sphere_hit(o, d, radius_m, t_min, t_max),
            Shape::Cylinder { radius_m, half_length_m } => cylinder_hit(o, d, radius_m, half_length_m, t_min, t_max),
            Shape::Torus { major_m, minor_m } => torus_hit(o, d, major_m, minor_m, t_min, t_max),
        }
    }

    /// Outward unit normal at a surface point (local frame).
    #[inline]
    pub(crate) fn normal(&self, p: &Vector3<f64>) -> Vector3<f64> {
        match *self {
            Shape::Plane => Vector3::z(),
            Shape::Cuboid { half_m } => {
                // The face is the axis where the point is relatively closest to the boundary.
                let r = p.component_div(&half_m).abs();
                if r.x >= r.y && r.x >= r.z {
                    Vector3::new(p.x.signum(), 0.0, 0.0)
                } else if r.y >= r.z {
                    Vector3::new(0.0, p.y.signum(), 0.0)
                } else {
                    Vector3::new(0.0, 0.0, p.z.signum())
                }
            }
            Shape::Sphere { .. } => p.normalize(),
            Shape::Cylinder { radius_m, half_length_m } => {
                let rho = (p.x * p.x + p.y * p.y).sqrt();
                if (p.z.abs() - half_length_m).abs() < (rho - radius_m).abs() || rho == 0.0 {
                    Vector3::new(0.0, 0.0, p.z.signum())
                } else {
                    Vector3::new(p.x / rho, p.y / rho, 0.0)
                }
            }
            Shape::Torus { major_m, .. } => torus_normal(p, major_m),
        }
    }
}

#[inline(always)]
pub(crate) fn plane_hit(o: &Vector3<f64>, d: &Vector3<f64>, t_min: f64, t_max: f64) -> Option<f64> {
    if d.z == 0.0 {
        return None;
    }
    let t = -o.z / d.z;
    (t > t_min && t < t_max).then_some(t)
}

#[inline(always)]
pub(crate) fn cuboid_hit(o: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>, t_min: f64, t_max: f64) -> Option<f64> {
    let (t_near, t_far) = slab_interval(o, d, h)?;
    (t_near <= t_far && t_near > t_min && t_near < t_max).then_some(t_near)
}

#[inline(always)]
pub(crate) fn sphere_hit(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, t_min: f64, t_max: f64) -> Option<f64> {
    let a = d.norm_squared();
    let b = o.dot(d);
    let c = o.norm_squared() - r * r;
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    (t > t_min && t < t_max).then_some(t)
}

#[inline(always)]
pub(crate) fn cylinder_hit(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    r: f64,
    half: f64,
    t_min: f64,
    t_max: f64,
) -> Option<f64> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let a = d.x * d.x + d.y * d.y;
    let b = o.x * d.x + o.y * d.y;
    let c = o.x * o.x + o.y * o.y - r * r;
    if a > 0.0 {
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        t0 = (-b - s) / a;
        t1 = (-b + s) / a;
    } else if c > 0.0 {
        return None;
    }
    let (z0, z1) = axis_interval(o.z, d.z, half)?;
    t0 = t0.max(z0);
    t1 = t1.min(z1);
    (t0 <= t1 && t0 > t_min && t0 < t_max).then_some(t0)
}

/// Ray parameter interval inside an axis-aligned box of half extents `h`.
#[inline]
fn slab_interval(o: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>) -> Option<(f64, f64)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    for i in 0..3 {
        let (a, b) = axis_interval(o[i], d[i], h[i])?;
        t_near = t_near.max(a);
        t_far = t_far.min(b);
    }
    Some((t_near, t_far))
}

/// Ray parameter interval where `|o + t d| <= h` along one axis; `None` if never.
#[inline]
fn axis_interval(o: f64, d: f64, h: f64) -> Option<(f64, f64)> {
    if d == 0.0 {
        return if o.abs() <= h { Some((f64::NEG_INFINITY, f64::INFINITY)) } else { None };
    }
    let inv = 1.0 / d;
    let t1 = (-h - o) * inv;
    let t2 = (h - o) * inv;
    Some((t1.min(t2), t1.max(t2)))
}

#[inline]
fn torus_sdf(p: &Vector3<f64>, major_m: f64, minor_m: f64) -> f64 {
    let q = (p.x * p.x + p.y * p.y).sqrt() - major_m;
    (q * q + p.z * p.z).sqrt() - minor_m
}

#[inline]
fn torus_normal(p: &Vector3<f64>, major_m: f64) -> Vector3<f64> {
    let rho = (p.x * p.x + p.y * p.y).sqrt();
    let centre = if rho > 0.0 { Vector3::new(p.x / rho, p.y / rho, 0.0) * major_m } else { Vector3::zeros() };
    (p - centre).normalize()
}

/// First torus hit by sphere tracing its exact distance function inside the bounding volume,
/// refined by Newton steps: exact to well below a micrometre, with bounded work per ray.
pub(crate) fn torus_hit(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    major_m: f64,
    minor_m: f64,
    t_min: f64,
    t_max: f64,
) -> Option<f64> {
    let len = d.norm();
    let dn = d / len;
    // Bounding sphere of radius R + r and slab |z| <= r, in arc length s = t * len.
    let rb = major_m + minor_m;
    let b = o.dot(&dn);
    let c = o.norm_squared() - rb * rb;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let (z0, z1) = axis_interval(o.z, dn.z, minor_m)?;
    let mut s = (-b - sq).max(z0).max(t_min * len);
    let s_end = (-b + sq).min(z1).min(t_max * len);
    if s > s_end {
        return None;
    }
    // Inside the slab the torus lies between radii R - r and R + r from its axis; the squared
    // radius along the ray is a convex quadratic, so a ray that stays inside R - r over the
    // interval (through the hole) misses.
    let rho2 = |s: f64| {
        let (x, y) = (o.x + dn.x * s, o.y + dn.y * s);
        x * x + y * y
    };
    let inner = (major_m - minor_m).max(0.0);
    if rho2(s).max(rho2(s_end)) < inner * inner {
        return None;
    }
    for _ in 0..TORUS_MAX_STEPS {
        let p = o + dn * s;
        let f = torus_sdf(&p, major_m, minor_m);
        if f < TORUS_EPS_M {
            for _ in 0..3 {
                let p = o + dn * s;
                let f = torus_sdf(&p, major_m, minor_m);
                let g = torus_normal(&p, major_m).dot(&dn);
                if g > -1e-3 {
                    break;
                }
                s -= f / g;
            }
            let t = s / len;
            return (t > t_min && t < t_max).then_some(t);
        }
        s += f;
        if s > s_end {
            return None;
        }
    }
    None
}

/// A primitive placed in some frame `F`: the shape plus `local_from_f` and its inverse rotation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placed {
    pub shape: Shape,
    /// Rotation taking F directions into the local frame.
    pub local_from_f_rot: Matrix3<f64>,
    /// Rotation taking local directions into F (the transpose).
    pub f_from_local_rot: Matrix3<f64>,
    /// Translation of `local_from_f`.
    pub local_from_f_trans: Vector3<f64>,
    pub label: u16,
    /// Linear base colour in [0, 1].
    pub color: [f32; 3],
}

impl Placed {
    pub(crate) fn new(shape: Shape, f_from_local: &Isometry3<f64>, label: u16, color: [f32; 3]) -> Self {
        let local_from_f = f_from_local.inverse();
        let local_from_f_rot = *local_from_f.rotation.to_rotation_matrix().matrix();
        Placed {
            shape,
            local_from_f_rot,
            f_from_local_rot: local_from_f_rot.transpose(),
            local_from_f_trans: local_from_f.translation.vector,
            label,
            color,
        }
    }

    /// Intersects a ray given in frame F.
    #[inline]
    pub(crate) fn intersect(&self, o_f: &Vector3<f64>, d_f: &Vector3<f64>, t_min: f64, t_max: f64) -> Option<f64> {
        let o = self.local_from_f_rot * o_f + self.local_from_f_trans;
        let d = self.local_from_f_rot * d_f;
        self.shape.intersect(&o, &d, t_min, t_max)
    }

    /// Outward unit normal in F at a surface point given in F.
    #[inline]
    pub(crate) fn normal(&self, p_f: &Vector3<f64>) -> Vector3<f64> {
        let p = self.local_from_f_rot * p_f + self.local_from_f_trans;
        self.f_from_local_rot * self.shape.normal(&p)
    }

    /// Tight axis-aligned bounds in F (exact for every bounded shape); `None` for planes.
    pub(crate) fn aabb(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let centre = -(self.f_from_local_rot * self.local_from_f_trans);
        let r = &self.f_from_local_rot;
        // Local axis directions in F: the columns of f_from_local.
        let axis_z: Vector3<f64> = r.column(2).into();
        let ortho = |k: usize| (1.0 - axis_z[k] * axis_z[k]).max(0.0).sqrt();
        let ext = match self.shape {
            Shape::Plane => return None,
            Shape::Cuboid { half_m } => r.abs() * half_m,
            Shape::Sphere { radius_m } => Vector3::repeat(radius_m),
            Shape::Cylinder { radius_m, half_length_m } => {
                Vector3::from_fn(|k, _| half_length_m * axis_z[k].abs() + radius_m * ortho(k))
            }
            Shape::Torus { major_m, minor_m } => Vector3::from_fn(|k, _| major_m * ortho(k) + minor_m),
        };
        Some((Point3::from(centre - ext), Point3::from(centre + ext)))
    }

    /// The 8 corners of the local (oriented) bounding box in F; `None` for unbounded shapes.
    /// For a cuboid they are its own corners.
    pub(crate) fn oriented_corners(&self) -> Option<[Point3<f64>; 8]> {
        let h = self.shape.local_half_extents()?;
        let mut out = [Point3::origin(); 8];
        for (i, c) in out.iter_mut().enumerate() {
            let local = Vector3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            );
            *c = Point3::from(self.f_from_local_rot * (local - self.local_from_f_trans));
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torus_hit_matches_closed_form_on_axis_plane() {
        // A ray along -z through the tube centre at x = R hits the top of the tube at z = r.
        let s = Shape::Torus { major_m: 0.15, minor_m: 0.015 };
        let o = Vector3::new(0.15, 0.0, 1.0);
        let d = Vector3::new(0.0, 0.0, -2.0);
        let t = s.intersect(&o, &d, 0.0, f64::INFINITY).expect("hit");
        assert!((t - (1.0 - 0.015) / 2.0).abs() < 1e-12, "t = {t}");
        // Through the hole: a miss.
        assert!(s.intersect(&Vector3::new(0.0, 0.0, 1.0), &d, 0.0, f64::INFINITY).is_none());
    }

    #[test]
    fn torus_grazing_hit_is_on_surface() {
        let (major_m, minor_m) = (0.12, 0.01);
        let s = Shape::Torus { major_m, minor_m };
        let o = Vector3::new(-1.0, 0.0, 0.3);
        for k in 0..200 {
            let target = Vector3::new(0.0, 0.11 + 0.0002 * k as f64, 0.0);
            let d = target - o;
            if let Some(t) = s.intersect(&o, &d, 0.0, f64::INFINITY) {
                let p = o + d * t;
                assert!(torus_sdf(&p, major_m, minor_m).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn cylinder_cap_and_side() {
        let s = Shape::Cylinder { radius_m: 0.1, half_length_m: 0.2 };
        let t = s.intersect(&Vector3::new(0.0, 0.0, 1.0), &Vector3::new(0.0, 0.0, -1.0), 0.0, 10.0);
        assert_eq!(t, Some(0.8));
        assert_eq!(s.normal(&Vector3::new(0.0, 0.0, 0.2)), Vector3::z());
        let t = s.intersect(&Vector3::new(1.0, 0.0, 0.0), &Vector3::new(-1.0, 0.0, 0.0), 0.0, 10.0).expect("hit");
        assert!((t - 0.9).abs() < 1e-12);
        assert_eq!(s.normal(&Vector3::new(0.1, 0.0, 0.0)), Vector3::x());
    }

    #[test]
    fn cuboid_and_sphere() {
        let b = Shape::Cuboid { half_m: Vector3::new(0.1, 0.2, 0.3) };
        let t = b.intersect(&Vector3::new(0.0, 1.0, 0.0), &Vector3::new(0.0, -0.5, 0.0), 0.0, 10.0);
        assert_eq!(t, Some(1.6));
        assert!(b.intersect(&Vector3::zeros(), &Vector3::x(), 0.0, 10.0).is_none(), "no hit from inside");
        let s = Shape::Sphere { radius_m: 0.5 };
        assert_eq!(s.intersect(&Vector3::new(0.0, 0.0, -2.0), &Vector3::z(), 0.0, 10.0), Some(1.5));
    }
}

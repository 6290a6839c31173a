//! The collision world from perception's output: the scene cloud (base frame), the grasped
//! segment and the table, each kept apart (see [`crate::collision`]).

use std::collections::HashSet;

use nalgebra::Point3;

use crate::collision::{CollisionWorld, DistanceField, TablePlane};

/// How the world is built.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldOptions {
    /// Voxel size of the scene's distance field, metres.
    pub leaf_m: f64,
    /// Voxel size of the segment's distance field, metres.
    pub segment_leaf_m: f64,
    /// Voxel size of the scene's fine field around the segment, metres.
    pub near_leaf_m: f64,
    /// The box (base frame) the robot can reach; scene points outside are dropped.
    pub workspace_lo: Point3<f64>,
    pub workspace_hi: Point3<f64>,
    /// Scene points this close to the table plane, above its footprint, belong to the table.
    pub table_band_m: f64,
    /// Scene points this close to the segment belong to the segment.
    pub segment_band_m: f64,
}

impl Default for WorldOptions {
    fn default() -> Self {
        WorldOptions {
            leaf_m: 0.02,
            segment_leaf_m: 0.01,
            near_leaf_m: 0.005,
            workspace_lo: Point3::new(-0.6, -1.3, -0.1),
            workspace_hi: Point3::new(1.7, 1.3, 2.1),
            table_band_m: 0.02,
            segment_band_m: 0.03,
        }
    }
}

/// Builds the world: the cloud minus table and segment points as one field, the segment as
/// another (padded so its field covers every sphere that can reach it), the table as a plane.
pub fn build_world(
    cloud: &[Point3<f64>],
    segment: Option<&[Point3<f64>]>,
    table: Option<TablePlane>,
    options: &WorldOptions,
) -> CollisionWorld {
    let cell = options.segment_band_m.max(1e-3);
    let key = |p: &Point3<f64>| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64);
    let seg_cells: HashSet<(i64, i64, i64)> = segment.unwrap_or(&[]).iter().map(key).collect();
    let near_segment = |p: &Point3<f64>| {
        if seg_cells.is_empty() {
            return false;
        }
        let (i, j, k) = key(p);
        (-1..=1).any(|a| (-1..=1).any(|b| (-1..=1).any(|c| seg_cells.contains(&(i + a, j + b, k + c)))))
    };
    let on_table = |p: &Point3<f64>| {
        table.as_ref().is_some_and(|t| {
            p.x >= t.xy_min[0] && p.x <= t.xy_max[0] && p.y >= t.xy_min[1] && p.y <= t.xy_max[1] && {
                let h = t.height(p);
                h.abs() <= options.table_band_m || (h < 0.0 && h > -t.thickness_m)
            }
        })
    };
    let lo = options.workspace_lo;
    let hi = options.workspace_hi;
    let scene_points: Vec<Point3<f64>> = cloud
        .iter()
        .filter(|p| p.coords.iter().all(|v| v.is_finite()))
        .filter(|p| p.x >= lo.x && p.y >= lo.y && p.z >= lo.z && p.x < hi.x && p.y < hi.y && p.z < hi.z)
        .filter(|p| !on_table(p) && !near_segment(p))
        .copied()
        .collect();
    let scene =
        if scene_points.is_empty() { None } else { Some(DistanceField::new(&scene_points, lo, hi, options.leaf_m)) };
    let bounds = segment.filter(|s| !s.is_empty()).map(|s| {
        let (mut a, mut b) = (Point3::from([f64::MAX; 3]), Point3::from([f64::MIN; 3]));
        for p in s {
            a = a.inf(p);
            b = b.sup(p);
        }
        (a, b)
    });
    // Padding: the largest robot sphere plus margin is well under 0.3 m.
    let pad = nalgebra::Vector3::repeat(0.3);
    let segment =
        segment.zip(bounds).map(|(s, (a, b))| DistanceField::new(s, a - pad, b + pad, options.segment_leaf_m));
    // Fine scene field where the fingers go: the segment's box plus the finger length.
    let near_pad = nalgebra::Vector3::repeat(0.12);
    let scene_near_segment = bounds
        .filter(|_| !scene_points.is_empty())
        .map(|(a, b)| DistanceField::new(&scene_points, a - near_pad, b + near_pad, options.near_leaf_m));
    CollisionWorld { scene, scene_near_segment, segment, table }
}

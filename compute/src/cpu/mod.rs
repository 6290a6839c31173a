//! The CPU backend: the CPU twins of the WGSL kernels, parallel with rayon.
//! Each function computes what its shader computes, in the same `f32`
//! operation order where results are compared bit for bit (pixel lookups,
//! voxel indices), so the GPU and CPU agree within the stated tolerances.

use kiddo::SquaredEuclidean;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use rayon::prelude::*;

use crate::backend::{BackendInfo, BackendKind, Kernels};
use crate::error::{ComputeError, Result};
use crate::icp::{self, Association, IcpParams, IcpResult, IcpSums, IcpTarget};
use crate::normals::{self, NAN3, NormalParams};
use crate::ransac;
use crate::types::{Circle3, Cloud, CloudPoint, DepthImage, EdgeMask, EdgePoint, Intrinsics, is_finite};
use crate::voxel;

/// The k-d tree for nearest-neighbour ICP. Leaves smaller than kiddo's default of
/// 32: a query then scans fewer points, and the queries are most of the ICP time.
type NnTree = ImmutableKdTree<f32, u32, 3, BUCKET>;
const BUCKET: usize = 16;

/// Points per parallel work item: big enough to amortise scheduling, small
/// enough that a chunk of coordinates stays in L1 while all hypotheses sweep it.
const CHUNK: usize = 2048;

/// Source points per ICP work item: small, so a 10k-point segment still
/// splits evenly over the workers.
const ICP_CHUNK: usize = 256;

#[derive(Debug, Default)]
pub struct CpuBackend {
    _private: (),
}

impl CpuBackend {
    pub fn new() -> Self {
        Self::default()
    }
}

/// The CPU twin of `unproject.wgsl` for one pixel.
#[inline]
pub fn unproject_pixel(u: u32, v: u32, z: f32, k: &KF32) -> CloudPoint {
    if !(z > 0.0 && z.is_finite()) {
        return NAN3;
    }
    [(u as f32 - k.cx) * z / k.fx, (v as f32 - k.cy) * z / k.fy, z]
}

/// Intrinsics in the precision the kernels use.
#[derive(Debug, Clone, Copy)]
pub struct KF32 {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl From<&Intrinsics> for KF32 {
    fn from(k: &Intrinsics) -> Self {
        Self { width: k.width, height: k.height, fx: k.fx as f32, fy: k.fy as f32, cx: k.cx as f32, cy: k.cy as f32 }
    }
}

/// Projective lookup (twin of `icp_reduce.wgsl`'s association): the pixel
/// index a point in the optical frame falls on.
#[inline]
pub fn project_to_index(m: CloudPoint, k: &KF32) -> Option<usize> {
    if !(m[2] > 0.0) {
        return None;
    }
    let u = (k.fx * m[0] / m[2] + k.cx + 0.5).floor();
    let v = (k.fy * m[1] / m[2] + k.cy + 0.5).floor();
    if !(u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32) {
        return None;
    }
    Some(v as usize * k.width as usize + u as usize)
}

/// Apply a row-major 3x4 pose in `f32` (twin of the shaders' `transform`).
#[inline]
pub fn transform(r: &[[f32; 4]; 3], p: &CloudPoint) -> CloudPoint {
    [
        r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + r[0][3],
        r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + r[1][3],
        r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + r[2][3],
    ]
}

/// Shared argument checks for the scoring kernels.
pub fn validate_scoring(points: &[CloudPoint], n_models: usize, models_finite: bool, threshold_m: f32) -> Result<()> {
    crate::types::validate_points(points, "points", true)?;
    if !(threshold_m.is_finite() && threshold_m > 0.0) {
        return Err(ComputeError::invalid("distance_threshold_m", format!("{threshold_m} must be finite and > 0")));
    }
    if n_models > ransac::MAX_HYPOTHESES as usize {
        return Err(ComputeError::invalid("hypotheses", format!("{n_models} exceeds {}", ransac::MAX_HYPOTHESES)));
    }
    if !models_finite {
        return Err(ComputeError::invalid("hypotheses", "a model has a non-finite value"));
    }
    Ok(())
}

pub fn validate_stride(cloud: &Cloud, factor: u32) -> Result<()> {
    cloud.validate("cloud")?;
    if !(1..=64).contains(&factor) {
        return Err(ComputeError::invalid("factor", format!("{factor} is outside 1..=64")));
    }
    Ok(())
}

pub fn validate_edges(edges: &EdgeMask, depth: &DepthImage, k: &Intrinsics) -> Result<()> {
    depth.validate_against(k)?;
    if edges.width != k.width || edges.height != k.height || edges.data.len() != k.pixel_count() {
        return Err(ComputeError::invalid(
            "edges",
            format!(
                "edge mask {}x{} with {} bytes does not match the {}x{} depth image",
                edges.width,
                edges.height,
                edges.data.len(),
                k.width,
                k.height
            ),
        ));
    }
    Ok(())
}

pub fn validate_normals_input(cloud: &Cloud, params: &NormalParams) -> Result<()> {
    params.validate()?;
    cloud.validate("cloud")?;
    if !cloud.is_organized() {
        return Err(ComputeError::invalid(
            "cloud",
            "window normals need an organised cloud (height > 1); use k-nearest-neighbour normals",
        ));
    }
    crate::types::validate_points(&cloud.points, "cloud", true)
}

/// Output size of a stride downsample: every `factor`-th column and row
/// starting at 0.
pub fn stride_shape(cloud: &Cloud, factor: u32) -> (u32, u32) {
    if cloud.is_organized() {
        (cloud.width.div_ceil(factor), cloud.height.div_ceil(factor))
    } else {
        ((cloud.points.len() as u32).div_ceil(factor), 1)
    }
}

impl Kernels for CpuBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            kind: BackendKind::Cpu,
            adapter_name: "cpu".into(),
            driver: format!("rayon, {} threads", rayon::current_num_threads()),
            device_type: "Cpu".into(),
        }
    }

    fn unproject(&self, depth: &DepthImage, k: &Intrinsics) -> Result<Cloud> {
        depth.validate_against(k)?;
        let kf = KF32::from(k);
        let w = k.width as usize;
        let points = depth
            .depth_m
            .par_iter()
            .enumerate()
            .map(|(i, &z)| unproject_pixel((i % w) as u32, (i / w) as u32, z, &kf))
            .collect();
        Ok(Cloud { width: k.width, height: k.height, points })
    }

    fn project_edges(&self, edges: &EdgeMask, depth: &DepthImage, k: &Intrinsics) -> Result<Vec<EdgePoint>> {
        validate_edges(edges, depth, k)?;
        let kf = KF32::from(k);
        let w = k.width as usize;
        Ok(edges
            .data
            .par_iter()
            .zip(depth.depth_m.par_iter())
            .enumerate()
            .filter_map(|(i, (&e, &z))| {
                if e == 0 {
                    return None;
                }
                let (u, v) = ((i % w) as u32, (i / w) as u32);
                let p = unproject_pixel(u, v, z, &kf);
                is_finite(&p).then_some(EdgePoint { point: p, u, v })
            })
            .collect())
    }

    fn stride_downsample(&self, cloud: &Cloud, factor: u32) -> Result<Cloud> {
        validate_stride(cloud, factor)?;
        let (ow, oh) = stride_shape(cloud, factor);
        let f = factor as usize;
        let points = if cloud.is_organized() {
            let w = cloud.width as usize;
            (0..(ow * oh) as usize)
                .into_par_iter()
                .map(|o| {
                    let (ou, ov) = (o % ow as usize, o / ow as usize);
                    cloud.points[ov * f * w + ou * f]
                })
                .collect()
        } else {
            cloud.points.iter().step_by(f).copied().collect()
        };
        Ok(Cloud { width: ow, height: oh, points })
    }

    fn voxel_downsample(&self, points: &[CloudPoint], leaf_m: f32) -> Result<Vec<CloudPoint>> {
        voxel::validate_leaf(leaf_m)?;
        crate::types::validate_points(points, "points", true)?;
        let inv = 1.0 / leaf_m;
        voxel::centroids_by(points, |i| voxel::voxel_of(&points[i], inv))
    }

    fn normals_organized(&self, cloud: &Cloud, params: &NormalParams) -> Result<Vec<CloudPoint>> {
        validate_normals_input(cloud, params)?;
        let planes = normals::CloudPlanes::new(cloud);
        let mut out = vec![NAN3; cloud.points.len()];
        out.par_chunks_mut(cloud.width as usize)
            .enumerate()
            .for_each(|(v, row)| normals::window_normals_row(cloud, &planes, v as u32, params, row));
        Ok(out)
    }

    fn icp(&self, source: &[CloudPoint], target: &IcpTarget<'_>, params: &IcpParams) -> Result<IcpResult> {
        icp::validate(source, target, params)?;
        let tpts = &target.cloud.points;
        let tn = target.normals;
        let method = params.method;
        let max_d2 = params.max_correspondence_distance_m * params.max_correspondence_distance_m;
        // The spatial index is built once per registration, not per iteration.
        let nn = match target.association {
            Association::NearestNeighbor => {
                let idx: Vec<u32> = (0..tpts.len() as u32).filter(|&i| is_finite(&tpts[i as usize])).collect();
                let pts: Vec<CloudPoint> = idx.iter().map(|&i| tpts[i as usize]).collect();
                Some((NnTree::new_from_slice(&pts), idx))
            }
            Association::Projective(_) => None,
        };
        let proj = match target.association {
            Association::Projective(k) => Some(KF32::from(&k)),
            Association::NearestNeighbor => None,
        };
        icp::run(source, params, |t, centre| {
            let rows = icp::pose_rows_f32(t);
            let c = [centre.x as f32, centre.y as f32, centre.z as f32];
            let sums = source
                .par_chunks(ICP_CHUNK)
                .map(|chunk| {
                    let mut s = IcpSums::default();
                    for p in chunk {
                        if !is_finite(p) {
                            continue;
                        }
                        let m = transform(&rows, p);
                        let j = match (&nn, &proj) {
                            (Some((tree, idx)), _) => {
                                let r = tree.nearest_one::<SquaredEuclidean>(&m);
                                idx[r.item as usize] as usize
                            }
                            (None, Some(k)) => match project_to_index(m, k) {
                                Some(j) => j,
                                None => continue,
                            },
                            (None, None) => continue,
                        };
                        let q = tpts[j];
                        if !is_finite(&q) {
                            continue;
                        }
                        let d = [m[0] - q[0], m[1] - q[1], m[2] - q[2]];
                        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > max_d2 {
                            continue;
                        }
                        let n = match (method, tn) {
                            (icp::IcpMethod::PointToPlane, Some(ns)) => {
                                let n = ns[j];
                                if !is_finite(&n) {
                                    continue;
                                }
                                [n[0] as f64, n[1] as f64, n[2] as f64]
                            }
                            _ => [0.0; 3],
                        };
                        s.add_pair(
                            method,
                            [(m[0] - c[0]) as f64, (m[1] - c[1]) as f64, (m[2] - c[2]) as f64],
                            [(q[0] - c[0]) as f64, (q[1] - c[1]) as f64, (q[2] - c[2]) as f64],
                            n,
                        );
                    }
                    s
                })
                .reduce(IcpSums::default, |mut a, b| {
                    a.merge(&b);
                    a
                });
            Ok(sums)
        })
    }

    fn score_planes(&self, points: &[CloudPoint], planes: &[[f32; 4]], threshold_m: f32) -> Result<Vec<u32>> {
        validate_scoring(points, planes.len(), planes.iter().flatten().all(|v| v.is_finite()), threshold_m)?;
        let soa = Soa::new(points);
        Ok(soa.count_per_model(planes.len(), |chunk, counts| {
            for (h, cnt) in planes.iter().zip(counts.iter_mut()) {
                let [a, b, c, d] = *h;
                let mut n = 0u32;
                for i in 0..chunk.x.len() {
                    let dist = a * chunk.x[i] + b * chunk.y[i] + c * chunk.z[i] + d;
                    n += (dist.abs() <= threshold_m) as u32;
                }
                *cnt += n;
            }
        }))
    }

    fn score_circles(&self, points: &[CloudPoint], circles: &[Circle3], threshold_m: f32) -> Result<Vec<u32>> {
        let finite =
            circles.iter().all(|c| c.center.iter().chain(&c.normal).all(|v| v.is_finite()) && c.radius_m.is_finite());
        validate_scoring(points, circles.len(), finite, threshold_m)?;
        let soa = Soa::new(points);
        Ok(soa.count_per_model(circles.len(), |chunk, counts| {
            for (c, cnt) in circles.iter().zip(counts.iter_mut()) {
                let mut n = 0u32;
                for i in 0..chunk.x.len() {
                    let p = [chunk.x[i], chunk.y[i], chunk.z[i]];
                    n += (ransac::circle_distance(&p, c) <= threshold_m) as u32;
                }
                *cnt += n;
            }
        }))
    }
}

/// Coordinates as separate arrays so the scoring loops vectorise.
struct Soa {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

struct SoaChunk<'a> {
    x: &'a [f32],
    y: &'a [f32],
    z: &'a [f32],
}

impl Soa {
    fn new(points: &[CloudPoint]) -> Self {
        // Non-finite points become NaN in every coordinate: every comparison
        // with NaN is false, so they never count.
        let mut s = Soa {
            x: Vec::with_capacity(points.len()),
            y: Vec::with_capacity(points.len()),
            z: Vec::with_capacity(points.len()),
        };
        for p in points {
            let (x, y, z) = if is_finite(p) { (p[0], p[1], p[2]) } else { (f32::NAN, f32::NAN, f32::NAN) };
            s.x.push(x);
            s.y.push(y);
            s.z.push(z);
        }
        s
    }

    /// Split the points into cache-sized chunks in parallel; each worker
    /// sweeps all models over its chunk; counts are summed at the end.
    fn count_per_model(&self, n_models: usize, f: impl Fn(&SoaChunk<'_>, &mut [u32]) + Sync) -> Vec<u32> {
        (0..self.x.len().div_ceil(CHUNK))
            .into_par_iter()
            .fold(
                || vec![0u32; n_models],
                |mut counts, ci| {
                    let r = ci * CHUNK..((ci + 1) * CHUNK).min(self.x.len());
                    let chunk = SoaChunk { x: &self.x[r.clone()], y: &self.y[r.clone()], z: &self.z[r] };
                    f(&chunk, &mut counts);
                    counts
                },
            )
            .reduce(
                || vec![0u32; n_models],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(b) {
                        *x += y;
                    }
                    a
                },
            )
    }
}

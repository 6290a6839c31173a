//! Where the CPU backend's time goes: the voxel, ICP and RANSAC kernels
//! re-run stage by stage with the same public building blocks the CPU
//! backend uses (`voxel::voxel_of`, kiddo, `ransac::plane_hypotheses`, ...),
//! each stage timed on its own, plus prototypes of cheaper alternatives so a
//! suggestion comes with a number. Measurement only: nothing here is used by
//! the engine.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::time::Instant;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::{Map, Value, json};
use surrogate_compute::cpu::CpuBackend;
use surrogate_compute::icp::{IcpMethod, IcpSums};
use surrogate_compute::ransac::{self, RansacParams};
use surrogate_compute::types::{is_finite, validate_points};
use surrogate_compute::voxel::{self, INVALID_VOXEL};
use surrogate_compute::{CloudPoint, Kernels};

use crate::inputs::Inputs;
use crate::params::BenchParams;
use crate::stats::Stats;

/// Median and minimum of a stage's timings in ms: the machine is shared, so
/// the minimum is the better estimate of the undisturbed cost.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Ms {
    pub median: f64,
    pub min: f64,
}

impl std::ops::Sub for Ms {
    type Output = Ms;
    fn sub(self, o: Ms) -> Ms {
        Ms { median: self.median - o.median, min: self.min - o.min }
    }
}

/// Time `f` `repeats` times after one warm-up.
fn med<T>(repeats: usize, mut f: impl FnMut() -> T) -> Ms {
    std::hint::black_box(f());
    let ms: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let t0 = Instant::now();
            std::hint::black_box(f());
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    Stats::from_ms(&ms).map_or(Ms { median: f64::NAN, min: f64::NAN }, |s| Ms { median: s.median_ms, min: s.min_ms })
}

/// The kernel's hasher (rustc-hash's FxHasher), so prototypes compare like
/// for like.
type FxMap<K, V> = HashMap<K, V, BuildHasherDefault<rustc_hash::FxHasher>>;

/// A voxel as a hash key, mixed into one u64.
#[derive(Clone, Copy, PartialEq, Eq)]
struct VKey([i32; 3]);

impl std::hash::Hash for VKey {
    fn hash<H: Hasher>(&self, h: &mut H) {
        let [x, y, z] = self.0;
        h.write_u64(
            (x as u32 as u64) ^ ((y as u32 as u64) << 21) ^ ((z as u32 as u64) << 42) ^ ((z as u32 as u64) >> 22),
        );
    }
}

/// The CPU kernel's work-item size (`voxel::VOXEL_CHUNK`, private there).
const KERNEL_CHUNK: usize = 1 << 16;

#[derive(Clone, Copy, Default)]
struct Acc {
    sum: [f64; 3],
    n: u32,
}

/// Prototype on top of the kernel's per-chunk hashing: points of a scan come
/// in pixel order, so consecutive points mostly share a voxel (the breakdown
/// reports how often they change). Look the voxel up only when
/// it changes and add the point into the cached accumulator; same chunks,
/// same per-voxel summation order, same merge order, so the output matches
/// the kernel bit for bit.
pub fn voxel_run_cached(points: &[CloudPoint], leaf: f32) -> Vec<CloudPoint> {
    let inv = 1.0 / leaf;
    let maps: Vec<(FxMap<VKey, u32>, Vec<Acc>)> = (0..points.len().div_ceil(KERNEL_CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut map: FxMap<VKey, u32> = FxMap::default();
            let mut accs: Vec<Acc> = Vec::new();
            let mut prev = INVALID_VOXEL;
            let mut cur = 0usize;
            for p in &points[c * KERNEL_CHUNK..((c + 1) * KERNEL_CHUNK).min(points.len())] {
                let v = voxel::voxel_of(p, inv);
                if v == INVALID_VOXEL {
                    continue;
                }
                if v != prev {
                    cur = *map.entry(VKey(v)).or_insert_with(|| {
                        accs.push(Acc::default());
                        (accs.len() - 1) as u32
                    }) as usize;
                    prev = v;
                }
                let a = &mut accs[cur];
                a.sum[0] += p[0] as f64;
                a.sum[1] += p[1] as f64;
                a.sum[2] += p[2] as f64;
                a.n += 1;
            }
            (map, accs)
        })
        .collect();
    let mut all: FxMap<VKey, Acc> = FxMap::default();
    for (map, accs) in maps {
        for (k, i) in map {
            let a = accs[i as usize];
            let e = all.entry(k).or_default();
            for ax in 0..3 {
                e.sum[ax] += a.sum[ax];
            }
            e.n += a.n;
        }
    }
    let mut lo = [i64::MAX; 3];
    for VKey(v) in all.keys() {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a] as i64);
        }
    }
    let mut hi = [i64::MIN; 3];
    for VKey(v) in all.keys() {
        for a in 0..3 {
            hi[a] = hi[a].max(v[a] as i64);
        }
    }
    let dx = (hi[0] - lo[0] + 1).max(1) as u64;
    let dxy = dx * (hi[1] - lo[1] + 1).max(1) as u64;
    let mut keyed: Vec<(u64, CloudPoint)> = all
        .iter()
        .map(|(VKey(v), a)| {
            let key =
                (v[0] as i64 - lo[0]) as u64 + (v[1] as i64 - lo[1]) as u64 * dx + (v[2] as i64 - lo[2]) as u64 * dxy;
            let n = a.n as f64;
            (key, [(a.sum[0] / n) as f32, (a.sum[1] / n) as f32, (a.sum[2] / n) as f32])
        })
        .collect();
    keyed.par_sort_unstable_by_key(|(k, _)| *k);
    keyed.into_iter().map(|(_, p)| p).collect()
}

/// How many times consecutive points change voxel (what the cache saves).
fn voxel_changes(points: &[CloudPoint], leaf: f32) -> usize {
    let inv = 1.0 / leaf;
    let mut prev = INVALID_VOXEL;
    let mut n = 0;
    for p in points {
        let v = voxel::voxel_of(p, inv);
        if v != prev {
            n += 1;
            prev = v;
        }
    }
    n
}

fn voxel_profile(points: &[CloudPoint], leaf: f32, r: usize) -> Value {
    let cpu = CpuBackend::new();
    let inv = 1.0 / leaf;
    let voxels: Vec<[i32; 3]> = points.par_iter().map(|p| voxel::voxel_of(p, inv)).collect();
    let reference = cpu.voxel_downsample(points, leaf).unwrap_or_default();
    let cached = voxel_run_cached(points, leaf);
    let bit_identical = cached.len() == reference.len()
        && cached.iter().flatten().zip(reference.iter().flatten()).all(|(a, b)| a.to_bits() == b.to_bits());
    json!({
        "in_points": points.len(),
        "leaf_m": leaf,
        "occupied_voxels": reference.len(),
        "voxel_changes_between_consecutive_points": voxel_changes(points, leaf),
        "kernel_total_ms": med(r, || cpu.voxel_downsample(points, leaf)),
        "stages_ms": {
            "validate_points": med(r, || validate_points(points, "points", true)),
            "voxel_of for every point (par collect; the kernel computes it inside the grouping)":
                med(r, || points.par_iter().map(|p| voxel::voxel_of(p, inv)).collect::<Vec<_>>()),
            "voxel::centroids on precomputed voxels (per-chunk hash maps, merge, sort of occupied voxels)":
                med(r, || voxel::centroids(points, &voxels)),
        },
        "prototype_ms": {
            "kernel grouping + last-voxel cache (whole kernel, no validation)": med(r, || voxel_run_cached(points, leaf)),
        },
        "prototype_matches_kernel_bit_for_bit": bit_identical,
    })
}

fn icp_profile(inputs: &Inputs, p: &BenchParams, r: usize) -> Value {
    let icp = &inputs.icp;
    let tpts = &icp.target;
    let build = || {
        let idx: Vec<u32> = (0..tpts.len() as u32).filter(|&i| is_finite(&tpts[i as usize])).collect();
        let pts: Vec<CloudPoint> = idx.iter().map(|&i| tpts[i as usize]).collect();
        (ImmutableKdTree::<f32, 3>::new_from_slice(&pts), idx)
    };
    let validate = med(r, || (validate_points(&icp.source, "source", true), validate_points(tpts, "target", true)));
    let tree_build = med(r, build);
    let (tree, _) = build();
    let src = &icp.source;
    let nn_par = med(r, || {
        src.par_chunks(2048)
            .map(|c| c.iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).item).sum::<u64>())
            .sum::<u64>()
    });
    let nn_seq = med(r, || src.iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).item).sum::<u64>());
    let nn_par_small_chunks = med(r, || {
        src.par_chunks(256)
            .map(|c| c.iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).item).sum::<u64>())
            .sum::<u64>()
    });
    fn nn_bucket<const B: usize>(tpts: &[CloudPoint], src: &[CloudPoint], r: usize) -> (Ms, Ms) {
        let tree = kiddo::immutable::float::kdtree::ImmutableKdTree::<f32, u32, 3, B>::new_from_slice(tpts);
        let query = med(r, || {
            src.par_chunks(2048)
                .map(|c| c.iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).item as u64).sum::<u64>())
                .sum::<u64>()
        });
        let build = med(r, || kiddo::immutable::float::kdtree::ImmutableKdTree::<f32, u32, 3, B>::new_from_slice(tpts));
        (build, query)
    }
    let buckets = json!({
        "8": nn_bucket::<8>(tpts, src, r),
        "16": nn_bucket::<16>(tpts, src, r),
        "32 (kiddo default)": nn_bucket::<32>(tpts, src, r),
        "64": nn_bucket::<64>(tpts, src, r),
    });
    let normals = &icp.target_normals;
    let sums_only = med(r, || {
        let mut s = IcpSums::default();
        for (i, q) in src.iter().enumerate() {
            let t = tpts[i];
            let n = normals[i];
            s.add_pair(
                IcpMethod::PointToPlane,
                [q[0] as f64, q[1] as f64, q[2] as f64],
                [t[0] as f64, t[1] as f64, t[2] as f64],
                [n[0] as f64, n[1] as f64, n[2] as f64],
            );
        }
        s
    });
    json!({
        "source_points": src.len(),
        "target_points": tpts.len(),
        "stages_ms": {
            "validate source + target": validate,
            "k-d tree build (once per registration)": tree_build,
            "10k nearest_one, rayon chunks of 2048 (per iteration)": nn_par,
            "10k nearest_one, one thread (per iteration)": nn_seq,
            "10k nearest_one, rayon chunks of 256 (per iteration)": nn_par_small_chunks,
            "normal-equation sums of 10k pairs, one thread (per iteration)": sums_only,
        },
        "kdtree_bucket_size_build_ms_and_10k_query_ms": buckets,
        "iterations_note": format!(
            "a converging run does iterations + 1 reductions (the last one scores the final pose); \
             ours stops on step < {} m and < {} rad or relative RMSE change < {}",
            p.icp.surrogate_translation_epsilon_m, p.icp.surrogate_rotation_epsilon_rad, p.icp.relative_rmse
        ),
    })
}

fn ransac_profile(points: &[CloudPoint], p: &BenchParams, r: usize) -> Value {
    let cpu = CpuBackend::new();
    let rp = RansacParams {
        distance_threshold_m: p.ransac.distance_threshold_m,
        hypotheses: p.ransac.hypotheses,
        seed: p.ransac.seed,
    };
    let total = med(r, || ransac::fit_plane(&cpu, points, &rp));
    let validate = med(r, || validate_points(points, "points", true));
    let hyps_t = med(r, || ransac::plane_hypotheses(points, &rp));
    let hyps = ransac::plane_hypotheses(points, &rp);
    let score = med(r, || cpu.score_planes(points, &hyps, rp.distance_threshold_m));
    let thr = rp.distance_threshold_m as f64;
    let h = hyps.first().copied().unwrap_or([0.0, 0.0, 1.0, 0.0]);
    let inliers = |pl: &[f64; 4]| -> Vec<u32> {
        (0..points.len() as u32)
            .into_par_iter()
            .filter(|&i| {
                let q = &points[i as usize];
                is_finite(q) && (pl[0] * q[0] as f64 + pl[1] * q[1] as f64 + pl[2] * q[2] as f64 + pl[3]).abs() <= thr
            })
            .collect()
    };
    let hp = [h[0] as f64, h[1] as f64, h[2] as f64, h[3] as f64];
    let inlier_pass = med(r, || inliers(&hp));
    let idx = inliers(&hp);
    let refit = med(r, || ransac::refit_plane(points, &idx));
    json!({
        "in_points": points.len(),
        "hypotheses": hyps.len(),
        "kernel_total_ms (fit_plane)": total,
        "stages_ms": {
            "validate_points (fit_plane; score_planes validates again)": validate,
            "plane_hypotheses (finite index list + 1000 draws)": hyps_t,
            "score_planes (SoA build + 1000 x N sweep, validation included)": score,
            "one inlier pass (done twice: hypothesis, then refit plane)": inlier_pass,
            "refit_plane (PCA of the inliers)": refit,
        },
        "scoring_ns_per_point_hypothesis (min)": score.min * 1e6 / (points.len() as f64 * hyps.len().max(1) as f64),
    })
}

/// The whole breakdown as JSON.
pub fn profile(inputs: &Inputs, p: &BenchParams, repeats: usize) -> Value {
    let mut voxel = Map::new();
    for &leaf in &p.voxel_leaves_m {
        voxel.insert(format!("synthetic/{leaf:.3}"), voxel_profile(&inputs.synthetic_points, leaf, repeats));
    }
    json!({
        "threads": rayon::current_num_threads(),
        "repeats": repeats,
        "voxel": voxel,
        "icp": icp_profile(inputs, p, repeats),
        "ransac": ransac_profile(&inputs.synthetic_points, p, repeats),
    })
}

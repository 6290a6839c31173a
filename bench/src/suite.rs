//! The timed suite: every kernel on one engine, warm-up then `repeats` timed
//! calls measured with `Instant`, results as JSON with the same keys the
//! Open3D script writes.

use std::time::Instant;

use nalgebra::Isometry3;
use serde_json::{Map, Value, json};
use surrogate_compute::icp::{Association, IcpMethod, IcpParams, IcpResult, IcpTarget};
use surrogate_compute::ransac::{self, RansacParams};
use surrogate_compute::{BackendKind, Cloud, CloudPoint, ComputeError, Engine, Kernels};

use crate::inputs::{Inputs, pose_error};
use crate::params::{BenchParams, leaf_key};
use crate::stats::{Stats, process_cpu_ms};

/// How many calls and on what.
#[derive(Debug, Clone, Default)]
pub struct RunConfig {
    pub warmup: usize,
    pub repeats: usize,
    /// Run only kernels whose name starts with one of these (all if empty).
    pub only: Vec<String>,
}

impl RunConfig {
    pub fn wants(&self, name: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|p| name.starts_with(p.as_str()))
    }
}

/// Time `f(i)` for the timed repeats `i = 0..repeats` after `warmup` untimed
/// calls (given indices past the timed ones, so per-repeat seeds never
/// coincide with a timed call's). Only the call itself is inside the clock.
pub fn time_calls<T>(
    cfg: &RunConfig,
    mut f: impl FnMut(usize) -> Result<T, ComputeError>,
) -> Result<(Stats, Vec<T>), ComputeError> {
    for w in 0..cfg.warmup {
        f(cfg.repeats + w)?;
    }
    let mut ms = Vec::with_capacity(cfg.repeats);
    let mut cpu = Vec::with_capacity(cfg.repeats);
    let mut out = Vec::with_capacity(cfg.repeats);
    for i in 0..cfg.repeats.max(1) {
        let c0 = process_cpu_ms();
        let t0 = Instant::now();
        let r = f(i)?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        if let (Some(a), Some(b)) = (c0, process_cpu_ms()) {
            cpu.push(b - a);
        }
        out.push(r);
    }
    let stats = Stats::with_cpu(&ms, &cpu).ok_or_else(|| ComputeError::Gpu("no timed repeats".into()))?;
    Ok((stats, out))
}

fn stats_map(s: &Stats) -> Map<String, Value> {
    match serde_json::to_value(s) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    }
}

/// A kernel entry: timing plus kernel-specific fields, or the error.
fn entry(r: Result<(Stats, Map<String, Value>), ComputeError>) -> Value {
    match r {
        Ok((s, extra)) => {
            let mut m = stats_map(&s);
            m.extend(extra);
            Value::Object(m)
        }
        Err(e) => json!({ "error": e.to_string() }),
    }
}

fn obj(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}

/// Our ICP parameters for the converging run (see `BenchParams`).
pub fn icp_params_converge(p: &BenchParams) -> IcpParams {
    IcpParams {
        method: IcpMethod::PointToPlane,
        max_iterations: p.icp.max_iterations,
        max_correspondence_distance_m: p.icp.max_correspondence_distance_m,
        translation_epsilon_m: p.icp.surrogate_translation_epsilon_m,
        rotation_epsilon_rad: p.icp.surrogate_rotation_epsilon_rad,
        relative_rmse_epsilon: p.icp.relative_rmse,
        min_correspondences: 6,
        initial_target_from_source: Isometry3::identity(),
    }
}

/// Every convergence test off: exactly `fixed_iterations` iterations.
pub fn icp_params_fixed(p: &BenchParams) -> IcpParams {
    IcpParams {
        max_iterations: p.icp.fixed_iterations,
        translation_epsilon_m: 0.0,
        rotation_epsilon_rad: 0.0,
        relative_rmse_epsilon: 0.0,
        ..icp_params_converge(p)
    }
}

fn icp_fields(results: &[IcpResult], truth: &Isometry3<f64>) -> Map<String, Value> {
    let Some(last) = results.last() else {
        return Map::new();
    };
    let (rot_deg, trans_m) = pose_error(&last.target_from_source, truth);
    let its: Vec<u32> = results.iter().map(|r| r.iterations).collect();
    let t = last.target_from_source.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4).map(|r| (0..4).map(|c| t[(r, c)]).collect()).collect();
    obj(json!({
        "iterations": last.iterations,
        "iterations_min": its.iter().min(),
        "iterations_max": its.iter().max(),
        "stop_reason": format!("{:?}", last.stop_reason),
        "converged": last.converged(),
        "rotation_error_deg": rot_deg,
        "translation_error_mm": trans_m * 1e3,
        "fitness": last.fitness,
        "inlier_rmse_mm": last.inlier_rmse_m * 1e3,
        "correspondences": last.correspondences,
        "transformation": rows,
    }))
}

/// Run the whole suite on `engine`. Per-kernel failures are recorded in the
/// kernel's entry; the run goes on.
pub fn run_suite(engine: &Engine, inputs: &Inputs, p: &BenchParams, cfg: &RunConfig) -> Value {
    let wanted = engine.active_kind();
    let mut kernels = Map::new();
    // The engine silently falls back to the CPU when the GPU is lost: flag any
    // entry that did not run where it claims to.
    let mut put = |name: String, v: Value, engine: &Engine| {
        let mut v = v;
        if wanted == BackendKind::Gpu
            && engine.active_kind() != BackendKind::Gpu
            && let Value::Object(m) = &mut v
        {
            m.insert(
                "ran_on".into(),
                json!(format!("cpu (GPU lost: {})", engine.status().gpu_lost_reason.unwrap_or_default())),
            );
        }
        eprintln!("  {name}: {}", summary_line(&v));
        kernels.insert(name, v);
    };

    let k = &inputs.intrinsics;
    if cfg.wants("unproject") {
        let r = time_calls(cfg, |_| engine.unproject(&inputs.depth, k)).map(|(s, out)| {
            let finite = out.last().map_or(0, |c| c.finite_points().len());
            (s, obj(json!({"width": k.width, "height": k.height, "finite_points": finite})))
        });
        put("unproject".into(), entry(r), engine);
    }

    let f = p.stride_factor;
    if cfg.wants("stride") {
        let r = time_calls(cfg, |_| engine.stride_downsample(&inputs.organized, f)).map(|(s, out)| {
            let (w, h) = out.last().map_or((0, 0), |c: &Cloud| (c.width, c.height));
            (s, obj(json!({"factor": f, "in_points": inputs.organized.len(), "out_width": w, "out_height": h})))
        });
        put(format!("stride/{f}"), entry(r), engine);
    }

    let mut clouds: Vec<(&str, &[CloudPoint])> = vec![("synthetic", &inputs.synthetic_points)];
    if let Some(t) = &inputs.table_scene {
        clouds.push(("table_scene", &t.points));
    }
    for &(name, pts) in &clouds {
        for &leaf in &p.voxel_leaves_m {
            let key = format!("voxel/{name}/{}", leaf_key(leaf));
            if !cfg.wants(&key) {
                continue;
            }
            let r = time_calls(cfg, |_| engine.voxel_downsample(pts, leaf)).map(|(s, out)| {
                let n = out.last().map_or(0, Vec::len);
                (s, obj(json!({"leaf_m": leaf, "in_points": pts.len(), "out_points": n})))
            });
            put(key, entry(r), engine);
        }
    }

    let icp = &inputs.icp;
    let target_cloud = Cloud::unorganized(icp.target.clone());
    let target = IcpTarget {
        cloud: &target_cloud,
        normals: Some(&icp.target_normals),
        association: Association::NearestNeighbor,
    };
    for (name, params) in [
        ("icp/converge".to_string(), icp_params_converge(p)),
        (format!("icp/fixed_{}", p.icp.fixed_iterations), icp_params_fixed(p)),
    ] {
        if !cfg.wants(&name) {
            continue;
        }
        let r = time_calls(cfg, |_| engine.icp(&icp.source, &target, &params)).map(|(s, out)| {
            let mut m = icp_fields(&out, &icp.ground_truth);
            m.insert("source_points".into(), json!(icp.source.len()));
            m.insert("target_points".into(), json!(icp.target.len()));
            m.insert("max_correspondence_distance_m".into(), json!(params.max_correspondence_distance_m));
            // Setup (validation, k-d tree) included: a cost per step applied.
            let its = out.last().map_or(1, |r| r.iterations.max(1));
            m.insert("ms_per_iteration".into(), json!(s.median_ms / f64::from(its)));
            (s, m)
        });
        put(name, entry(r), engine);
    }

    for &(name, pts) in &clouds {
        let key = format!("ransac/{name}");
        if !cfg.wants(&key) {
            continue;
        }
        let rp = |i: usize| RansacParams {
            distance_threshold_m: p.ransac.distance_threshold_m,
            hypotheses: p.ransac.hypotheses,
            seed: p.ransac.seed.wrapping_add(i as u64),
        };
        let r = time_calls(cfg, |i| ransac::fit_plane(engine, pts, &rp(i))).map(|(s, out)| {
            let counts: Vec<usize> = out.iter().map(|f| f.as_ref().map_or(0, |f| f.inliers.len())).collect();
            let first = out.first().and_then(|f| f.as_ref());
            let plane = first.map(|f| [f.plane.normal[0], f.plane.normal[1], f.plane.normal[2], f.plane.d]);
            (
                s,
                obj(json!({
                    "in_points": pts.len(),
                    "hypotheses": p.ransac.hypotheses,
                    "hypotheses_scored": first.map(|f| f.hypotheses_scored),
                    "distance_threshold_m": p.ransac.distance_threshold_m,
                    "inliers": median_usize(&counts),
                    "inliers_min": counts.iter().min(),
                    "inliers_max": counts.iter().max(),
                    "inliers_per_repeat": counts,
                    "hypothesis_inliers_first": first.map(|f| f.hypothesis_inliers),
                    "plane_first": plane,
                })),
            )
        });
        put(key, entry(r), engine);
    }

    let info = engine.active_info();
    json!({
        "backend": info.kind.to_string(),
        "adapter": info.adapter_name,
        "driver": info.driver,
        "device_type": info.device_type,
        "gpu_lost_reason": engine.status().gpu_lost_reason,
        "warmup": cfg.warmup,
        "repeats": cfg.repeats,
        "kernels": kernels,
    })
}

fn median_usize(v: &[usize]) -> f64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    match s.len() {
        0 => 0.0,
        n if n % 2 == 1 => s[n / 2] as f64,
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]) as f64,
    }
}

fn summary_line(v: &Value) -> String {
    if let Some(e) = v.get("error") {
        return format!("error: {e}");
    }
    let ms = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    format!("median {:.3} ms, p95 {:.3} ms", ms("median_ms"), ms("p95_ms"))
}

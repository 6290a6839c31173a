#!/usr/bin/env python3
"""The Open3D side of the Surrogate benchmark, and the side-by-side report.

  open3d_compare.py run --inputs DIR [--repeats N] [--warmup W] [--json OUT]
      Load the inputs `surrogate-bench export` wrote (raw little-endian f32 +
      meta.json), run Open3D 0.20 on them with the parameters in meta.json,
      and print JSON with the same kernel keys as `surrogate-bench run`.

  open3d_compare.py compare --ours OURS.json --open3d O3D.json [--json OUT]
      Ratios (open3d_time / our_time), accuracy comparisons and whether each
      target of the issue is met; prints JSON and a table.

Only the Open3D call itself is inside the clock: numpy -> Open3D conversion
and the target normals (computed once by Surrogate and exported) are not.
"""

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time

import numpy as np


# --- shared helpers -----------------------------------------------------------


def median(values):
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 == 1 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def stats(ms, cpu=()):
    """Median, nearest-rank p95, min, mean, max: the same as bench/src/stats.rs.
    `cpu`: CPU time of all threads of the process for the same calls."""
    s = sorted(ms)
    n = len(s)
    rank = min(max(int(math.ceil(0.95 * n)), 1), n)
    return {
        "repeats": n,
        "median_ms": median(s),
        "p95_ms": s[rank - 1],
        "min_ms": s[0],
        "mean_ms": sum(s) / n,
        "max_ms": s[-1],
        "samples_ms": list(ms),
        "cpu_median_ms": median(cpu) if cpu else None,
        "cpu_samples_ms": list(cpu),
    }


def time_calls(warmup, repeats, f):
    """Warm-up calls get indices past the timed ones (as in suite.rs)."""
    for w in range(warmup):
        f(repeats + w)
    ms, cpu, out = [], [], []
    for i in range(max(repeats, 1)):
        c0 = time.process_time()
        t0 = time.perf_counter()
        r = f(i)
        ms.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
        out.append(r)
    return stats(ms, cpu), out


def leaf_key(leaf):
    return f"{leaf:.3f}"


def load_points(inputs, entry):
    rows, cols = entry["shape"]
    a = np.fromfile(os.path.join(inputs, entry["file"]), dtype="<f4")
    if a.size != rows * cols:
        raise SystemExit(f"{entry['file']}: {a.size} values, metadata says {rows} x {cols}")
    return a.reshape(rows, cols)


def pose_error(estimate, truth):
    """Rotation error (deg) and translation error (m), as inputs.rs computes them."""
    d = estimate[:3, :3] @ truth[:3, :3].T
    c = max(-1.0, min(1.0, (np.trace(d) - 1.0) / 2.0))
    return math.degrees(math.acos(c)), float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]))


# --- run ------------------------------------------------------------------------


def _flush_c_stdio():
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except OSError:
        pass


def count_icp_iterations(o3d, reg, src, tgt, dist, criteria):
    """Open3D 0.20's RegistrationResult has no iteration count; its C++ loop
    logs one 'ICP Iteration #i' line per step at Debug level. Run once more
    (untimed) with the C++ stdout captured at the file-descriptor level."""
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+b") as cap:
        os.dup2(cap.fileno(), 1)
        try:
            o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Debug)
            reg.registration_icp(src, tgt, dist, np.eye(4), reg.TransformationEstimationPointToPlane(), criteria)
        finally:
            o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Warning)
            sys.stdout.flush()
            _flush_c_stdio()
            os.dup2(saved, 1)
            os.close(saved)
        cap.seek(0)
        text = cap.read().decode("utf-8", "replace")
    n = text.count("ICP Iteration #")
    return n if n > 0 else None


def loadavg():
    try:
        with open("/proc/loadavg") as f:
            return f.read().strip()
    except OSError:
        return None


def run(args):
    try:
        import open3d as o3d
    except ImportError as e:
        raise SystemExit(f"open3d is not installed ({e}); pip install open3d-cpu==0.20.0")
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Warning)
    reg = o3d.pipelines.registration
    inputs = args.inputs
    with open(os.path.join(inputs, "meta.json")) as f:
        meta = json.load(f)
    p = meta["params"]
    warmup, repeats = args.warmup, args.repeats
    kernels = {}
    load_start = loadavg()

    only = [o for o in (args.only or "").split(",") if o]

    def wants(name):
        return not only or any(name.startswith(o) for o in only)

    def put(name, v):
        print(f"  {name}: median {v['median_ms']:.3f} ms, p95 {v['p95_ms']:.3f} ms", file=sys.stderr)
        kernels[name] = v

    # Unprojection (information only: there is no target for it).
    k = meta["intrinsics"]
    h, w = meta["depth"]["shape"]
    depth = load_points(inputs, meta["depth"]).reshape(h, w)
    depth = np.ascontiguousarray(np.where(np.isfinite(depth), depth, 0.0).astype(np.float32))
    depth_img = o3d.geometry.Image(depth)
    intr = o3d.camera.PinholeCameraIntrinsic(w, h, k["fx"], k["fy"], k["cx"], k["cy"])
    if wants("unproject"):
        s, out = time_calls(
            warmup,
            repeats,
            lambda i: o3d.geometry.PointCloud.create_from_depth_image(
                depth_img, intr, depth_scale=1.0, depth_trunc=1.0e9, stride=1, project_valid_depth_only=False
            ),
        )
        # Organised output with NaN holes, like ours.
        finite = int(np.isfinite(np.asarray(out[-1].points)).all(axis=1).sum())
        put("unproject", {**s, "width": w, "height": h, "finite_points": finite,
                          "call": "PointCloud.create_from_depth_image(project_valid_depth_only=False)"})

    clouds = [("synthetic", meta["synthetic_points"])]
    if meta.get("table_scene_points"):
        clouds.append(("table_scene", meta["table_scene_points"]))
    pcds = {}
    for name, entry in clouds:
        pc = o3d.geometry.PointCloud()
        pc.points = o3d.utility.Vector3dVector(load_points(inputs, entry).astype(np.float64))
        pcds[name] = pc

    for name, _ in clouds:
        pc = pcds[name]
        for leaf in p["voxel_leaves_m"]:
            if not wants(f"voxel/{name}/{leaf_key(leaf)}"):
                continue
            s, out = time_calls(warmup, repeats, lambda i: pc.voxel_down_sample(leaf))
            put(f"voxel/{name}/{leaf_key(leaf)}",
                {**s, "leaf_m": leaf, "in_points": len(pc.points), "out_points": len(out[-1].points)})

    ip = p["icp"]
    src = o3d.geometry.PointCloud()
    src.points = o3d.utility.Vector3dVector(load_points(inputs, meta["icp_source"]).astype(np.float64))
    tgt = o3d.geometry.PointCloud()
    tgt.points = o3d.utility.Vector3dVector(load_points(inputs, meta["icp_target"]).astype(np.float64))
    tgt.normals = o3d.utility.Vector3dVector(load_points(inputs, meta["icp_target_normals"]).astype(np.float64))
    truth = np.array(meta["icp"]["ground_truth_target_from_source"], dtype=np.float64)
    dist = ip["max_correspondence_distance_m"]
    runs = [
        ("icp/converge", reg.ICPConvergenceCriteria(
            relative_fitness=ip["relative_fitness"], relative_rmse=ip["relative_rmse"],
            max_iteration=ip["max_iterations"])),
        (f"icp/fixed_{ip['fixed_iterations']}", reg.ICPConvergenceCriteria(
            relative_fitness=0.0, relative_rmse=0.0, max_iteration=ip["fixed_iterations"])),
    ]
    for name, criteria in runs:
        if not wants(name):
            continue
        s, out = time_calls(
            warmup,
            repeats,
            lambda i: reg.registration_icp(src, tgt, dist, np.eye(4),
                                           reg.TransformationEstimationPointToPlane(), criteria),
        )
        r = out[-1]
        t = np.asarray(r.transformation)
        rot, trans = pose_error(t, truth)
        its = count_icp_iterations(o3d, reg, src, tgt, dist, criteria)
        put(name, {
            **s,
            "iterations": its,
            "converged": None if its is None else its < criteria.max_iteration,
            "rotation_error_deg": rot,
            "translation_error_mm": trans * 1e3,
            "fitness": r.fitness,
            "inlier_rmse_mm": r.inlier_rmse * 1e3,
            "correspondences": len(r.correspondence_set),
            "transformation": t.tolist(),
            "source_points": len(src.points),
            "target_points": len(tgt.points),
            "max_correspondence_distance_m": dist,
            "ms_per_iteration": s["median_ms"] / its if its else None,
        })

    rp = p["ransac"]
    for name, _ in clouds:
        if not wants(f"ransac/{name}"):
            continue
        pc = pcds[name]

        def fit(i, pc=pc):
            # Repeat i uses seed + i, as ours does; probability 1.0 disables
            # Open3D's early exit so it scores exactly `hypotheses` planes.
            o3d.utility.random.seed(rp["seed"] + i)
            return pc.segment_plane(distance_threshold=rp["distance_threshold_m"], ransac_n=rp["ransac_n"],
                                    num_iterations=rp["hypotheses"], probability=rp["open3d_probability"])

        s, out = time_calls(warmup, repeats, fit)
        counts = [len(inl) for _, inl in out]
        plane = [float(v) for v in out[0][0]]
        if plane[3] < 0:  # orient like ours: normal towards the sensor, d >= 0
            plane = [-v for v in plane]
        put(f"ransac/{name}", {
            **s,
            "in_points": len(pc.points),
            "hypotheses": rp["hypotheses"],
            "probability": rp["open3d_probability"],
            "distance_threshold_m": rp["distance_threshold_m"],
            "inliers": float(np.median(counts)),
            "inliers_min": min(counts),
            "inliers_max": max(counts),
            "inliers_per_repeat": counts,
            "plane_first": plane,
        })

    result = {
        "tool": "open3d",
        "version": o3d.__version__,
        "python": platform.python_version(),
        "threads": os.environ.get("OMP_NUM_THREADS") or f"default (OpenMP, {os.cpu_count()} cpus)",
        "cpus": os.cpu_count(),
        "warmup": warmup,
        "repeats": repeats,
        "loadavg_start": load_start,
        "loadavg_end": loadavg(),
        "kernels": kernels,
    }
    text = json.dumps(result, indent=2)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    print(text)


# --- compare --------------------------------------------------------------------

# "Equal accuracy" needs a tolerance: both sides settle at a noise-limited
# optimum that differs in the last digits. Ours may be worse by at most this.
ROT_TOL_DEG = 0.005
TRANS_TOL_MM = 0.05
RMSE_TOL_REL = 0.01
FITNESS_TOL = 0.001


def plane_angle_deg(a, b):
    if not a or not b:
        return None
    na, nb = np.array(a[:3]), np.array(b[:3])
    c = abs(float(na @ nb) / (np.linalg.norm(na) * np.linalg.norm(nb)))
    return math.degrees(math.acos(min(1.0, c)))


def pooled(docs, pick):
    """Merge the kernel entries of several runs (rounds): timing samples are
    pooled and the statistics recomputed; other fields come from the first."""
    merged = {}
    for d in docs:
        for name, v in pick(d).items():
            if name not in merged:
                merged[name] = dict(v)
            elif "samples_ms" in v and "samples_ms" in merged[name]:
                merged[name]["samples_ms"] = merged[name]["samples_ms"] + v["samples_ms"]
                merged[name]["cpu_samples_ms"] = merged[name].get("cpu_samples_ms", []) + v.get("cpu_samples_ms", [])
    for v in merged.values():
        if v.get("samples_ms"):
            v.update(stats(v["samples_ms"], v.get("cpu_samples_ms") or ()))
            if v.get("iterations"):
                v["ms_per_iteration"] = v["median_ms"] / v["iterations"]
    return merged


def load_json(path):
    with open(path) as f:
        return json.load(f)


def compare(args):
    ours_docs = [load_json(p) for p in args.ours]
    o3d_docs = [load_json(p) for p in args.open3d]
    ours_all, o3d = ours_docs[0], o3d_docs[0]
    ours = pooled(ours_docs, lambda d: d.get("cpu", {}).get("kernels", {}))
    theirs = pooled(o3d_docs, lambda d: d.get("kernels", {}))
    gpu = load_json(args.gpu).get("gpu", {}) if args.gpu else ours_all.get("gpu", {})
    gpu_k = gpu.get("kernels", {}) if isinstance(gpu, dict) else {}
    rows, targets = [], []

    def ratio(name, stat="median_ms"):
        a, b = ours.get(name, {}), theirs.get(name, {})
        if stat not in a or stat not in b:
            return None
        return b[stat] / a[stat]

    for name in sorted(set(ours) | set(theirs), key=lambda n: (n.split("/")[0], n)):
        a, b, g = ours.get(name, {}), theirs.get(name, {}), gpu_k.get(name, {})
        rows.append({
            "kernel": name,
            "ours_cpu_median_ms": a.get("median_ms"),
            "ours_cpu_p95_ms": a.get("p95_ms"),
            "ours_gpu_median_ms": g.get("median_ms"),
            "open3d_median_ms": b.get("median_ms"),
            "open3d_p95_ms": b.get("p95_ms"),
            "ratio_open3d_over_ours": ratio(name),
            # Less sensitive to a busy machine than the ratio of medians.
            "ratio_of_min_times": ratio(name, "min_ms"),
            "ours_cpu_time_median_ms": a.get("cpu_median_ms"),
            "open3d_cpu_time_median_ms": b.get("cpu_median_ms"),
            "error": a.get("error") or g.get("error"),
        })

    for name in [n for n in ours if n.startswith("voxel/")]:
        r = ratio(name)
        a, b = ours[name], theirs.get(name, {})
        targets.append({
            "target": f"{name}: >= 2x faster than voxel_down_sample",
            "ratio": r,
            "ours_out_points": a.get("out_points"),
            "open3d_out_points": b.get("out_points"),
            "note": "grid origins differ (ours floor(p/leaf), PCL; Open3D from min_bound - leaf/2), so counts differ slightly",
            "met": r is not None and r >= 2.0,
        })

    a, b = ours.get("icp/converge", {}), theirs.get("icp/converge", {})
    r = ratio("icp/converge")
    acc = {}
    if "rotation_error_deg" in a and "rotation_error_deg" in b:
        acc = {
            "rotation_error_deg": [a["rotation_error_deg"], b["rotation_error_deg"]],
            "translation_error_mm": [a["translation_error_mm"], b["translation_error_mm"]],
            "inlier_rmse_mm": [a["inlier_rmse_mm"], b["inlier_rmse_mm"]],
            "fitness": [a["fitness"], b["fitness"]],
            "iterations": [a.get("iterations"), b.get("iterations")],
        }
        acc_ok = (
            a["rotation_error_deg"] <= b["rotation_error_deg"] + ROT_TOL_DEG
            and a["translation_error_mm"] <= b["translation_error_mm"] + TRANS_TOL_MM
            and a["inlier_rmse_mm"] <= b["inlier_rmse_mm"] * (1 + RMSE_TOL_REL)
            and a["fitness"] >= b["fitness"] - FITNESS_TOL
        )
    else:
        acc_ok = False
    targets.append({
        "target": "icp/converge: point-to-plane >= 2x faster than registration_icp at equal or better accuracy",
        "ratio": r,
        "accuracy_ours_vs_open3d": acc,
        "accuracy_tolerance": {"rotation_deg": ROT_TOL_DEG, "translation_mm": TRANS_TOL_MM,
                               "rmse_rel": RMSE_TOL_REL, "fitness": FITNESS_TOL},
        "accuracy_ok": acc_ok,
        "met": r is not None and r >= 2.0 and acc_ok,
    })
    fixed = [n for n in ours if n.startswith("icp/fixed_")]
    for name in fixed:
        targets.append({
            "target": f"{name} (information: same iteration count on both sides)",
            "ratio": ratio(name),
            "met": None,
        })

    for name in [n for n in ours if n.startswith("ransac/")]:
        r = ratio(name)
        a, b = ours[name], theirs.get(name, {})
        ia, ib = a.get("inliers"), b.get("inliers")
        rel = None if not ia or not ib else abs(ia - ib) / ib
        targets.append({
            "target": f"{name}: >= 3x faster than segment_plane, same iterations, inlier count within 1%",
            "ratio": r,
            "inliers_ours_vs_open3d": [ia, ib],
            "inliers_relative_difference": rel,
            "plane_angle_deg": plane_angle_deg(a.get("plane_first"), b.get("plane_first")),
            # Open3D returns the inliers of the best hypothesis; ours refits the
            # plane by least squares and returns the refit plane's inliers.
            "note": "ours: inliers of the least-squares refit plane; open3d: inliers of the best hypothesis",
            "ours_best_hypothesis_inliers_first_repeat": a.get("hypothesis_inliers_first"),
            "open3d_inliers_first_repeat": (b.get("inliers_per_repeat") or [None])[0],
            "hypotheses": [a.get("hypotheses_scored"), b.get("hypotheses")],
            "met": r is not None and r >= 3.0 and rel is not None and rel <= 0.01,
        })

    result = {
        "revision": args.revision,
        "ours": {"threads": ours_all.get("threads"), "runs": len(ours_docs),
                 "repeats_per_run": ours_all.get("cpu", {}).get("repeats"),
                 "loadavg_1min": [float(x.split()[0]) for d in ours_docs
                                  for x in (d.get("loadavg_start"), d.get("loadavg_end")) if x]},
        "open3d": {"version": o3d.get("version"), "threads": o3d.get("threads"), "runs": len(o3d_docs),
                   "repeats_per_run": o3d.get("repeats"),
                   "loadavg_1min": [float(x.split()[0]) for d in o3d_docs
                                    for x in (d.get("loadavg_start"), d.get("loadavg_end")) if x]},
        "gpu": gpu if "skipped" in gpu or "error" in gpu else {
            "adapter": gpu.get("adapter"), "driver": gpu.get("driver"), "gpu_lost_reason": gpu.get("gpu_lost_reason")},
        "kernels": rows,
        "targets": targets,
        "all_targets_met": all(t["met"] for t in targets if t["met"] is not None),
    }
    text = json.dumps(result, indent=2)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    print(text)

    def fmt(v, spec=".2f"):
        return "-" if v is None else format(v, spec)

    print()
    print("wall ms, median over the repeats; o3d/ours = ratio of medians (of minimum times in brackets);")
    print("CPU ms = CPU time of all threads per call (ours / open3d)")
    print(f"{'kernel':24} {'ours cpu':>9} {'ours gpu':>9} {'open3d':>9} {'o3d/ours':>15} {'CPU ms ours/o3d':>18}")
    for row in rows:
        print(f"{row['kernel']:24} {fmt(row['ours_cpu_median_ms'], '.2f'):>9} "
              f"{fmt(row['ours_gpu_median_ms'], '.2f'):>9} {fmt(row['open3d_median_ms'], '.2f'):>9} "
              f"{fmt(row['ratio_open3d_over_ours']):>6} ({fmt(row['ratio_of_min_times'])}) "
              f"{fmt(row['ours_cpu_time_median_ms'], '.1f'):>9}/{fmt(row['open3d_cpu_time_median_ms'], '.1f')}")
    if "skipped" in gpu:
        print(f"gpu: skipped: {gpu['skipped']}")
    print()
    for t in targets:
        met = {True: "MET", False: "NOT MET", None: "info"}[t["met"]]
        print(f"[{met:7}] {t['target']}: {fmt(t['ratio'])}x")
        if "accuracy_ours_vs_open3d" in t:
            for key, (x, y) in t["accuracy_ours_vs_open3d"].items():
                print(f"            {key}: ours {fmt(x, '.4f')}  open3d {fmt(y, '.4f')}")
            tol = t["accuracy_tolerance"]
            print(f"            accuracy equal or better: {t['accuracy_ok']} (ours may be worse by at most "
                  f"{tol['rotation_deg']} deg, {tol['translation_mm']} mm, {100 * tol['rmse_rel']:.0f}% rmse, "
                  f"{tol['fitness']} fitness)")
        if "inliers_ours_vs_open3d" in t:
            x, y = t["inliers_ours_vs_open3d"]
            print(f"            inliers: ours {fmt(x, '.0f')}  open3d {fmt(y, '.0f')}  "
                  f"diff {fmt(None if t['inliers_relative_difference'] is None else 100 * t['inliers_relative_difference'], '.3f')}%  "
                  f"plane angle {fmt(t['plane_angle_deg'], '.3f')} deg")
            print(f"            before the refit (first repeat): ours best hypothesis "
                  f"{t['ours_best_hypothesis_inliers_first_repeat']}  open3d {t['open3d_inliers_first_repeat']}")
        if "ours_out_points" in t:
            print(f"            out points: ours {t['ours_out_points']}  open3d {t['open3d_out_points']}")
    print(f"\n1-min load average at the start/end of each run: ours {result['ours']['loadavg_1min']}, "
          f"open3d {result['open3d']['loadavg_1min']} (2 cores)")
    print(f"all targets met: {result['all_targets_met']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run Open3D on exported inputs")
    r.add_argument("--inputs", required=True)
    r.add_argument("--repeats", type=int, default=15)
    r.add_argument("--warmup", type=int, default=1)
    r.add_argument("--only", help="comma-separated kernel name prefixes (e.g. voxel,icp)")
    r.add_argument("--json")
    c = sub.add_parser("compare", help="ratios and targets from two result files")
    c.add_argument("--ours", required=True, nargs="+", help="one or more `surrogate-bench run` results")
    c.add_argument("--open3d", required=True, nargs="+", help="one or more `open3d_compare.py run` results")
    c.add_argument("--revision", help="what was measured (commit), recorded in the output")
    c.add_argument("--gpu", help="a `surrogate-bench run --backend gpu` result (else the gpu section of --ours)")
    c.add_argument("--json")
    args = ap.parse_args()
    run(args) if args.cmd == "run" else compare(args)


if __name__ == "__main__":
    main()

#!/usr/bin/env bash
# Surrogate's CPU backend against Open3D 0.20 on identical inputs, in one
# run, plus our GPU backend when one starts: installs open3d-cpu if missing,
# builds surrogate-bench in release, exports the inputs, times both sides and
# prints JSON plus a table of ratios and targets.
#
# The two sides never run at the same time (they share the cores). Because the
# machine may be busy with other work, they alternate kernel group by kernel
# group over ROUNDS rounds and each side's samples are pooled, so slow spells
# hit both sides alike instead of whichever happened to run then.
#
#   bash bench/run_vs_open3d.sh
#   ROUNDS=3 REPEATS=5 GPU_REPEATS=3 GPU=1 OUT_DIR=target/bench-vs-open3d STRICT=0
#
# REPEATS is per round (so 15 timed calls per kernel and side by default).
# STRICT=1 exits 1 when a target is not met.
set -euo pipefail

cd "$(dirname "$0")/.."
ROUNDS="${ROUNDS:-3}"
REPEATS="${REPEATS:-5}"
GPU_REPEATS="${GPU_REPEATS:-3}"
WARMUP="${WARMUP:-1}"
GPU="${GPU:-1}"
OUT_DIR="${OUT_DIR:-target/bench-vs-open3d}"
STRICT="${STRICT:-0}"
GROUPS_="unproject voxel icp ransac"
O3D_VERSION="0.20.0"

have_o3d() {
    python3 -c "import open3d, sys; sys.exit(0 if open3d.__version__ == '$O3D_VERSION' else 1)" 2>/dev/null
}
if ! have_o3d; then
    echo "installing open3d-cpu==$O3D_VERSION" >&2
    # Debian marks the system Python as externally managed; fall back to
    # --break-system-packages there (a benchmark machine, not a dev venv).
    python3 -m pip install --quiet "open3d-cpu==$O3D_VERSION" \
        || python3 -m pip install --quiet --break-system-packages "open3d-cpu==$O3D_VERSION"
    have_o3d || { echo "open3d $O3D_VERSION still not importable" >&2; exit 1; }
fi

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
inputs="$work/inputs"

echo "building surrogate-bench (release)" >&2
built="$(cargo build --release -q -p surrogate-bench --message-format=json | python3 -c '
import json, sys
exe = [m["executable"] for m in map(json.loads, sys.stdin)
       if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "surrogate-bench"]
print(exe[-1])')"
# A private copy: a rebuild in the shared target dir cannot swap the binary mid-run.
cp "$built" "$work/surrogate-bench"
bench() { "$work/surrogate-bench" "$@"; }

mkdir -p "$OUT_DIR"
rm -f "$OUT_DIR"/ours-*.json "$OUT_DIR"/open3d-*.json "$OUT_DIR"/gpu.json

echo "exporting inputs to $inputs" >&2
bench export --out "$inputs" > /dev/null
cp "$inputs/meta.json" "$OUT_DIR/meta.json"

for round in $(seq 1 "$ROUNDS"); do
    for group in $GROUPS_; do
        echo "round $round/$ROUNDS, $group: surrogate cpu" >&2
        bench run --backend cpu --inputs "$inputs" --only "$group" --repeats "$REPEATS" --warmup "$WARMUP" \
            --json "$OUT_DIR/ours-$round-$group.json" > /dev/null
        echo "round $round/$ROUNDS, $group: open3d" >&2
        python3 bench/open3d_compare.py run --inputs "$inputs" --only "$group" --repeats "$REPEATS" \
            --warmup "$WARMUP" --json "$OUT_DIR/open3d-$round-$group.json" > /dev/null
    done
done
# Stride downsampling has no Open3D counterpart: ours only.
bench run --backend cpu --inputs "$inputs" --only stride --repeats "$((REPEATS * ROUNDS))" --warmup "$WARMUP" \
    --json "$OUT_DIR/ours-stride.json" > /dev/null

gpu_arg=()
if [ "$GPU" = 1 ]; then
    echo "surrogate gpu ($GPU_REPEATS repeats; lavapipe where there is no GPU)" >&2
    bench run --backend gpu --inputs "$inputs" --repeats "$GPU_REPEATS" --warmup "$WARMUP" \
        --json "$OUT_DIR/gpu.json" > /dev/null
    gpu_arg=(--gpu "$OUT_DIR/gpu.json")
fi

# What was measured: the commit plus any uncommitted changes to the kernels.
revision="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
if [ -n "$(git status --porcelain -- compute shaders 2>/dev/null)" ]; then
    revision="$revision + uncommitted changes in compute/shaders"
fi

python3 bench/open3d_compare.py compare --revision "$revision" --ours "$OUT_DIR"/ours-*.json --open3d "$OUT_DIR"/open3d-*.json \
    "${gpu_arg[@]}" --json "$OUT_DIR/compare.json"
echo "results in $OUT_DIR/" >&2

if [ "$STRICT" = 1 ]; then
    python3 -c "import json,sys; sys.exit(0 if json.load(open('$OUT_DIR/compare.json'))['all_targets_met'] else 1)"
fi

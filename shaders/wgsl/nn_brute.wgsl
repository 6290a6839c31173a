// Exact nearest neighbour of each moved source point among the valid target
// points, by brute force: the target streams through workgroup memory one
// tile at a time. Ties go to the lowest target index (a k-d tree returns one
// of the tied points, so the CPU and GPU may pick different ones at exact
// ties; both are nearest). Distances are the k-d tree's: squared Euclidean,
// summed x, y, z in f32. Output: the index, or 0xffffffff when the source
// point is not finite or no target point is valid. Feeds icp_reduce.
//
// For small targets only: every invocation loops over the whole target, and
// lavapipe (llvmpipe) cuts shader loops after 65535 iterations in total. The
// host switches to nn_grid.wgsl above MAX_TARGETS.

struct Params {
    pose0: vec4<f32>,
    pose1: vec4<f32>,
    pose2: vec4<f32>,
    n_source: u32,
    n_target: u32,
    _pad0: u32,
    _pad1: u32,
}

// Largest target the host sends here (read by the host, not the shader).
const MAX_TARGETS: u32 = 16384u;

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz as f32 bits, chunk-local.
@group(0) @binding(1) var<storage, read> source: array<u32>;
// Two vec4 per target point: (position, valid), (normal, valid); same buffer as icp_reduce.
@group(0) @binding(2) var<storage, read> targets: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> partner: array<u32>;

var<workgroup> tile: array<vec4<f32>, WG>;

// #include "common.wgsl"
// #include "icp.wgsl"

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = (wid.y * nwg.x + wid.x) * WG + lid;
    // Out-of-range and invalid sources still help load tiles: no early return
    // before the barriers.
    var live = i < params.n_source;
    var m = vec3<f32>(0.0);
    if live {
        let bx = source[i * 3u];
        let by = source[i * 3u + 1u];
        let bz = source[i * 3u + 2u];
        live = finite_bits(bx) && finite_bits(by) && finite_bits(bz);
        if live {
            m = transform(vec3<f32>(bitcast<f32>(bx), bitcast<f32>(by), bitcast<f32>(bz)));
        }
    }
    var best = NO_MATCH;
    var best_d2 = 0.0;
    for (var t0 = 0u; t0 < params.n_target; t0 += WG) {
        let j = t0 + lid;
        var q = vec4<f32>(0.0);
        if j < params.n_target {
            q = targets[j * 2u];
        }
        workgroupBarrier();
        tile[lid] = q;
        workgroupBarrier();
        if live {
            let n = min(WG, params.n_target - t0);
            for (var k = 0u; k < n; k++) {
                let c = tile[k];
                if c.w == 0.0 {
                    continue;
                }
                let dx = m.x - c.x;
                let dy = m.y - c.y;
                let dz = m.z - c.z;
                let d2 = dx * dx + dy * dy + dz * dz;
                // Strict: the first (lowest index) of equal distances wins.
                if best == NO_MATCH || d2 < best_d2 {
                    best = t0 + k;
                    best_d2 = d2;
                }
            }
        }
    }
    if i < params.n_source {
        partner[i] = best;
    }
}

// Nearest target point within a radius r of each moved source point, through
// a uniform grid the host builds once per registration (targets sorted by
// cell, CSR cell starts). ICP rejects pairs farther than r, so for ICP this
// is the same partner a k-d tree gives; beyond r it reports none. Cells are
// visited own cell first, then the rest of the cube around the point that can
// hold a point within r, skipping cells farther than the best so far. Ties go
// to the lowest original target index. Distances as in nn_brute.wgsl.
//
// Work per invocation is bounded by the cells in that cube and their points,
// not by the target size: lavapipe (llvmpipe) cuts every shader loop after
// 65535 iterations in total, and real GPUs reset long dispatches.

struct Params {
    pose0: vec4<f32>,
    pose1: vec4<f32>,
    pose2: vec4<f32>,
    // xyz: grid origin (minimum corner); w: cell edge.
    origin_cell: vec4<f32>,
    // Cells per axis.
    nx: u32,
    ny: u32,
    nz: u32,
    n_source: u32,
    // Search radius and its square, and the slack added to cell boxes so
    // rounding never culls a cell that holds a point within the radius.
    radius: f32,
    max_d2: f32,
    pad: f32,
    _pad0: u32,
}

override WG: u32 = 64u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz as f32 bits, chunk-local.
@group(0) @binding(1) var<storage, read> source: array<u32>;
// Per target point, sorted by cell: xyz f32 bits, original index.
@group(0) @binding(2) var<storage, read> sorted_targets: array<vec4<u32>>;
// cell_start[c] .. cell_start[c + 1] index sorted_targets; linear cell id x fastest.
@group(0) @binding(3) var<storage, read> cell_start: array<u32>;
@group(0) @binding(4) var<storage, read_write> partner: array<u32>;

// #include "common.wgsl"
// #include "icp.wgsl"

// Squared distance from m to cell (x, y, z), its box grown by the slack.
fn box_d2(m: vec3<f32>, x: i32, y: i32, z: i32) -> f32 {
    let c = params.origin_cell.w;
    let lo = params.origin_cell.xyz + vec3<f32>(f32(x), f32(y), f32(z)) * c - vec3<f32>(params.pad);
    let hi = lo + vec3<f32>(c + 2.0 * params.pad);
    let d = max(max(lo - m, vec3<f32>(0.0)), m - hi);
    return d.x * d.x + d.y * d.y + d.z * d.z;
}

struct Best {
    index: u32,
    d2: f32,
}

fn visit(m: vec3<f32>, cell: u32, best: ptr<function, Best>) {
    let end = cell_start[cell + 1u];
    for (var k = cell_start[cell]; k < end; k++) {
        let t = sorted_targets[k];
        let dx = m.x - bitcast<f32>(t.x);
        let dy = m.y - bitcast<f32>(t.y);
        let dz = m.z - bitcast<f32>(t.z);
        let d2 = dx * dx + dy * dy + dz * dz;
        if d2 < (*best).d2 || (d2 == (*best).d2 && t.w < (*best).index) {
            (*best).index = t.w;
            (*best).d2 = d2;
        }
    }
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = (wid.y * nwg.x + wid.x) * WG + lid;
    if i >= params.n_source {
        return;
    }
    let bx = source[i * 3u];
    let by = source[i * 3u + 1u];
    let bz = source[i * 3u + 2u];
    if !(finite_bits(bx) && finite_bits(by) && finite_bits(bz)) {
        partner[i] = NO_MATCH;
        return;
    }
    let m = transform(vec3<f32>(bitcast<f32>(bx), bitcast<f32>(by), bitcast<f32>(bz)));
    // Candidates must be within the radius: start there.
    var best = Best(NO_MATCH, params.max_d2);
    let n = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
    let rel = (m - params.origin_cell.xyz) / params.origin_cell.w;
    let own = vec3<i32>(floor(rel));
    let own_inside = all(own >= vec3<i32>(0)) && all(own < n);
    if own_inside {
        visit(m, u32((own.z * n.y + own.y) * n.x + own.x), &best);
    }
    // The cube that can still hold something nearer: the radius, or less
    // once the own cell gave a candidate.
    let reach = (min(params.radius, sqrt(best.d2)) + params.pad) / params.origin_cell.w;
    // f32 -> i32 saturates, so far-away points give an empty range.
    let lo = max(vec3<i32>(floor(rel - vec3<f32>(reach))), vec3<i32>(0));
    let hi = min(vec3<i32>(floor(rel + vec3<f32>(reach))), n - vec3<i32>(1));
    for (var z = lo.z; z <= hi.z; z++) {
        for (var y = lo.y; y <= hi.y; y++) {
            for (var x = lo.x; x <= hi.x; x++) {
                if own_inside && x == own.x && y == own.y && z == own.z {
                    continue;
                }
                if box_d2(m, x, y, z) > best.d2 {
                    continue;
                }
                visit(m, u32((z * n.y + y) * n.x + x), &best);
            }
        }
    }
    partner[i] = best.index;
}

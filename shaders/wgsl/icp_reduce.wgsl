// One ICP iteration's normal-equation sums. Per source point: move it by the
// 3x4 pose, find its partner (projective lookup into an organised target, or
// the index an nn_brute pass wrote), reject by distance, and form the terms
// of IcpSums::add_pair relative to the centre. Each workgroup tree-reduces its
// terms in workgroup memory to one 44-float partial in the flat layout
// [count, sse, ata(21), atb(6), sum_src(3), sum_tgt(3), cross(9)]; the host
// sums partials in f64 (IcpSums::from_flat). CPU twin: the reduce closure in
// CpuBackend::icp with cpu::transform and cpu::project_to_index.

struct Params {
    // Rows of target_from_source.
    pose0: vec4<f32>,
    pose1: vec4<f32>,
    pose2: vec4<f32>,
    // xyz: centre the sums are taken relative to.
    centre: vec4<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    // Source points in this chunk.
    n_source: u32,
    // 0: point-to-point, 1: point-to-plane.
    method: u32,
    // 0: projective lookup, 1: index buffer.
    association: u32,
    max_d2: f32,
    _pad0: u32,
    _pad1: u32,
}

const N_SUMS: u32 = 44u;

// The tree reduction needs a power of two.
override WG: u32 = 64u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz as f32 bits, chunk-local.
@group(0) @binding(1) var<storage, read> source: array<u32>;
// Two vec4 per target point: (position, valid), (normal, valid).
@group(0) @binding(2) var<storage, read> targets: array<vec4<f32>>;
// Partner index per source point (association 1), chunk-local.
@group(0) @binding(3) var<storage, read> partner: array<u32>;
@group(0) @binding(4) var<storage, read_write> partials: array<f32>;

// Term k of thread t lives at k * WG + t.
var<workgroup> sums: array<f32, N_SUMS * WG>;

// #include "common.wgsl"
// #include "icp.wgsl"

// Twin of cpu::project_to_index.
fn project_to_index(m: vec3<f32>) -> u32 {
    if !(m.z > 0.0) {
        return NO_MATCH;
    }
    let u = floor(params.fx * m.x / m.z + params.cx + 0.5);
    let v = floor(params.fy * m.y / m.z + params.cy + 0.5);
    if !(u >= 0.0 && v >= 0.0 && u < f32(params.width) && v < f32(params.height)) {
        return NO_MATCH;
    }
    return u32(v) * params.width + u32(u);
}

// The terms of one inlier pair; all zero (and count 0) otherwise.
fn pair_terms(i: u32) -> array<f32, N_SUMS> {
    var t: array<f32, N_SUMS>;
    if i >= params.n_source {
        return t;
    }
    let bx = source[i * 3u];
    let by = source[i * 3u + 1u];
    let bz = source[i * 3u + 2u];
    if !(finite_bits(bx) && finite_bits(by) && finite_bits(bz)) {
        return t;
    }
    let m = transform(vec3<f32>(bitcast<f32>(bx), bitcast<f32>(by), bitcast<f32>(bz)));
    var j = NO_MATCH;
    if params.association == 0u {
        j = project_to_index(m);
    } else {
        j = partner[i];
    }
    if j == NO_MATCH {
        return t;
    }
    let q4 = targets[j * 2u];
    if q4.w == 0.0 {
        return t;
    }
    let q = q4.xyz;
    let dm = vec3<f32>(m.x - q.x, m.y - q.y, m.z - q.z);
    if dm.x * dm.x + dm.y * dm.y + dm.z * dm.z > params.max_d2 {
        return t;
    }
    var n = vec3<f32>(0.0);
    if params.method == 1u {
        let n4 = targets[j * 2u + 1u];
        if n4.w == 0.0 {
            return t;
        }
        n = n4.xyz;
    }
    let c = params.centre.xyz;
    let p = vec3<f32>(m.x - c.x, m.y - c.y, m.z - c.z);
    let qc = vec3<f32>(q.x - c.x, q.y - c.y, q.z - c.z);
    let d = vec3<f32>(p.x - qc.x, p.y - qc.y, p.z - qc.z);
    t[0] = 1.0;
    t[1] = d.x * d.x + d.y * d.y + d.z * d.z;
    if params.method == 1u {
        let r = d.x * n.x + d.y * n.y + d.z * n.z;
        var jac: array<f32, 6>;
        jac[0] = p.y * n.z - p.z * n.y;
        jac[1] = p.z * n.x - p.x * n.z;
        jac[2] = p.x * n.y - p.y * n.x;
        jac[3] = n.x;
        jac[4] = n.y;
        jac[5] = n.z;
        var k = 2u;
        for (var a = 0u; a < 6u; a++) {
            for (var b = a; b < 6u; b++) {
                t[k] = jac[a] * jac[b];
                k++;
            }
            t[23u + a] = -(jac[a] * r);
        }
    } else {
        let pa = array<f32, 3>(p.x, p.y, p.z);
        let qa = array<f32, 3>(qc.x, qc.y, qc.z);
        for (var a = 0u; a < 3u; a++) {
            t[29u + a] = pa[a];
            t[32u + a] = qa[a];
            for (var b = 0u; b < 3u; b++) {
                t[35u + a * 3u + b] = pa[a] * qa[b];
            }
        }
    }
    return t;
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let group = wid.y * nwg.x + wid.x;
    // No early return: every invocation must reach the barriers.
    let t = pair_terms(group * WG + lid);
    for (var k = 0u; k < N_SUMS; k++) {
        sums[k * WG + lid] = t[k];
    }
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride = stride / 2u) {
        if lid < stride {
            for (var k = 0u; k < N_SUMS; k++) {
                sums[k * WG + lid] += sums[k * WG + lid + stride];
            }
        }
        workgroupBarrier();
    }
    for (var k = lid; k < N_SUMS; k += WG) {
        partials[group * N_SUMS + k] = sums[k * WG];
    }
}

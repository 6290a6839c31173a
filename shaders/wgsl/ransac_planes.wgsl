// Inlier counts of many plane hypotheses over all points in one pass.
// 2D dispatch: x walks point chunks (PPT points per invocation), y walks
// blocks of HB hypotheses held in workgroup memory. Each workgroup counts in
// workgroup atomics, then adds its counts to the per-hypothesis totals once.
// CPU twin: CpuBackend::score_planes (|a x + b y + c z + d| <= threshold,
// non-finite points never count).

// Params and load().
// #include "ransac.wgsl"

// Hypotheses per workgroup.
const HB: u32 = 64u;
// Points per invocation.
const PPT: u32 = 4u;

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz as f32 bits.
@group(0) @binding(1) var<storage, read> points: array<u32>;
// [a, b, c, d] per hypothesis.
@group(0) @binding(2) var<storage, read> planes: array<vec4<f32>>;
// Zeroed by the host before the first chunk; chunks accumulate.
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;

var<workgroup> hyp: array<vec4<f32>, HB>;
var<workgroup> local_counts: array<atomic<u32>, HB>;

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let h0 = wid.y * HB;
    let hn = min(HB, params.n_hyps - h0);
    for (var k = lid; k < HB; k += WG) {
        if k < hn {
            hyp[k] = planes[h0 + k];
        }
        atomicStore(&local_counts[k], 0u);
    }
    workgroupBarrier();
    let base = wid.x * WG * PPT + lid;
    var p: array<vec4<f32>, PPT>;
    for (var k = 0u; k < PPT; k++) {
        p[k] = load(base + k * WG);
    }
    let thr = params.threshold;
    for (var h = 0u; h < hn; h++) {
        let pl = hyp[h];
        var c = 0u;
        for (var k = 0u; k < PPT; k++) {
            let q = p[k];
            let dist = pl.x * q.x + pl.y * q.y + pl.z * q.z + pl.w;
            if q.w != 0.0 && abs(dist) <= thr {
                c += 1u;
            }
        }
        if c != 0u {
            atomicAdd(&local_counts[h], c);
        }
    }
    workgroupBarrier();
    for (var k = lid; k < hn; k += WG) {
        let c = atomicLoad(&local_counts[k]);
        if c != 0u {
            atomicAdd(&counts[h0 + k], c);
        }
    }
}

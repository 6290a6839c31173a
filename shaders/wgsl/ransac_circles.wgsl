// Inlier counts of many 3D circle hypotheses over all points in one pass;
// the same 2D scheme as ransac_planes.wgsl. Distance from a point to the
// circle curve, CPU twin surrogate_compute::ransac::circle_distance in the
// same f32 operation order; non-finite points never count.

// Params and load().
// #include "ransac.wgsl"

struct Circle {
    // xyz centre, w radius.
    centre_radius: vec4<f32>,
    // xyz unit normal of the circle's plane.
    normal: vec4<f32>,
}

const HB: u32 = 64u;
const PPT: u32 = 4u;

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> points: array<u32>;
@group(0) @binding(2) var<storage, read> circles: array<Circle>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;

var<workgroup> hyp: array<Circle, HB>;
var<workgroup> local_counts: array<atomic<u32>, HB>;

fn circle_distance(p: vec3<f32>, c: Circle) -> f32 {
    let ctr = c.centre_radius.xyz;
    let n = c.normal.xyz;
    let d = vec3<f32>(p.x - ctr.x, p.y - ctr.y, p.z - ctr.z);
    let h = d.x * n.x + d.y * n.y + d.z * n.z;
    let r = vec3<f32>(d.x - h * n.x, d.y - h * n.y, d.z - h * n.z);
    let rho = sqrt(r.x * r.x + r.y * r.y + r.z * r.z);
    let e = rho - c.centre_radius.w;
    return sqrt(e * e + h * h);
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let h0 = wid.y * HB;
    let hn = min(HB, params.n_hyps - h0);
    for (var k = lid; k < HB; k += WG) {
        if k < hn {
            hyp[k] = circles[h0 + k];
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
        let c = hyp[h];
        var n = 0u;
        for (var k = 0u; k < PPT; k++) {
            let q = p[k];
            if q.w != 0.0 && circle_distance(q.xyz, c) <= thr {
                n += 1u;
            }
        }
        if n != 0u {
            atomicAdd(&local_counts[h], n);
        }
    }
    workgroupBarrier();
    for (var k = lid; k < hn; k += WG) {
        let n = atomicLoad(&local_counts[k]);
        if n != 0u {
            atomicAdd(&counts[h0 + k], n);
        }
    }
}

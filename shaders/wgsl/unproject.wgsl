// Depth image -> points on the pixel grid (and, with a mask, edge pixels).
// CPU twin: surrogate_compute::cpu::unproject_pixel, same f32 operation order.
// Output per pixel: vec4(x, y, z, valid) with valid 1.0 or 0.0; the host turns
// invalid pixels into NaN points or compacts edge points in row-major order.
// Validity is decided on raw bits, so no NaN/Inf or denormal-flush assumptions
// of the shader compiler change which pixels count.

struct Params {
    // Full image width (for u, v of a pixel index).
    width: u32,
    // First pixel index of this chunk.
    base: u32,
    // Pixels in this chunk.
    count: u32,
    // 1: drop pixels whose mask byte is 0 (edge projection).
    use_mask: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
// Depth in metres as f32 bits, chunk-local.
@group(0) @binding(1) var<storage, read> depth: array<u32>;
// Edge mask bytes packed four to a word, chunk-local; unused without use_mask.
@group(0) @binding(2) var<storage, read> mask: array<u32>;
@group(0) @binding(3) var<storage, read_write> out_points: array<vec4<f32>>;

// Finite and > 0, judged on the bits: sign clear, not zero, exponent not all ones.
fn positive_finite(bits: u32) -> bool {
    return (bits & 0x80000000u) == 0u && bits != 0u && (bits & 0x7f800000u) != 0x7f800000u;
}

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    // Dispatches past 65535 groups are folded into y.
    let i = (wid.y * nwg.x + wid.x) * WG + lid;
    if i >= params.count {
        return;
    }
    let pixel = params.base + i;
    let u = pixel % params.width;
    let v = pixel / params.width;
    let bits = depth[i];
    var ok = positive_finite(bits);
    if params.use_mask != 0u {
        let byte = (mask[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu;
        ok = ok && byte != 0u;
    }
    var out = vec4<f32>(0.0, 0.0, 0.0, 0.0);
    if ok {
        let z = bitcast<f32>(bits);
        out = vec4<f32>((f32(u) - params.cx) * z / params.fx, (f32(v) - params.cy) * z / params.fy, z, 1.0);
    }
    out_points[i] = out;
}

// Shared by the RANSAC scoring kernels (ransac_planes, ransac_circles): one
// host uniform (gpu::uniforms::Score) and one way to read a point. The
// includer declares the `params: Params` uniform and the `points` buffer
// (packed xyz as f32 bits).

// #include "common.wgsl"

struct Params {
    n_points: u32,
    n_hyps: u32,
    threshold: f32,
    _pad0: u32,
}

// xyz, w = 1 when all three coordinates are finite.
fn load(i: u32) -> vec4<f32> {
    if i >= params.n_points {
        return vec4<f32>(0.0);
    }
    let bx = points[i * 3u];
    let by = points[i * 3u + 1u];
    let bz = points[i * 3u + 2u];
    if finite_bits(bx) && finite_bits(by) && finite_bits(bz) {
        return vec4<f32>(bitcast<f32>(bx), bitcast<f32>(by), bitcast<f32>(bz), 1.0);
    }
    return vec4<f32>(0.0);
}

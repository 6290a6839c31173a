// Per point voxel coordinate floor(p * inv_leaf) per axis (PCL VoxelGrid),
// i32::MIN on every axis for a non-finite point. CPU twin:
// surrogate_compute::voxel::voxel_of; grouping and centroids are shared host code.

struct Params {
    count: u32,
    inv_leaf: f32,
    _pad0: u32,
    _pad1: u32,
}

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz as f32 bits.
@group(0) @binding(1) var<storage, read> points: array<u32>;
@group(0) @binding(2) var<storage, read_write> keys: array<i32>;

// #include "common.wgsl"

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = (wid.y * nwg.x + wid.x) * WG + lid;
    if i >= params.count {
        return;
    }
    let bx = points[i * 3u];
    let by = points[i * 3u + 1u];
    let bz = points[i * 3u + 2u];
    var key = vec3<i32>(bitcast<i32>(0x80000000u));
    if finite_bits(bx) && finite_bits(by) && finite_bits(bz) {
        // f32 -> i32 saturates like Rust's `as`; validated clouds stay in range.
        key = vec3<i32>(
            i32(floor(bitcast<f32>(bx) * params.inv_leaf)),
            i32(floor(bitcast<f32>(by) * params.inv_leaf)),
            i32(floor(bitcast<f32>(bz) * params.inv_leaf)),
        );
    }
    keys[i * 3u] = key.x;
    keys[i * 3u + 1u] = key.y;
    keys[i * 3u + 2u] = key.z;
}

// Keep every factor-th pixel of an organised cloud in both directions (or
// every factor-th point of an unorganised one). A bit-exact copy: points
// travel as raw u32 words so NaN payloads survive.
// CPU twin: CpuBackend::stride_downsample.
//
// Output point (ou, ov) of the chunk reads input point ov * row_step + ou * factor
// of the chunk's input band. Organised: row_step = factor * width. Unorganised:
// the host treats each kept point as a row (out_width 1, row_step factor).

struct Params {
    // Input points between the starts of two kept rows.
    row_step: u32,
    out_width: u32,
    factor: u32,
    // Output points in this chunk.
    count: u32,
}

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz words, chunk-local: index 0 is the chunk's first kept point.
@group(0) @binding(1) var<storage, read> src: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;

@compute @workgroup_size(WG)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let o = (wid.y * nwg.x + wid.x) * WG + lid;
    if o >= params.count {
        return;
    }
    let ou = o % params.out_width;
    let ov = o / params.out_width;
    let s = (ov * params.row_step + ou * params.factor) * 3u;
    dst[o * 3u] = src[s];
    dst[o * 3u + 1u] = src[s + 1u];
    dst[o * 3u + 2u] = src[s + 2u];
}

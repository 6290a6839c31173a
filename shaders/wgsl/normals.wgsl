// Window PCA normals of an organised cloud, one invocation per pixel.
// CPU twin: surrogate_compute::normals::window_normal and
// smallest_eigenvector, in the same f32 operation order (plus a Newton
// polish of the eigenvalue for the GPU's coarse trigonometry).
// Output per pixel: vec4(n, valid) with valid 1.0 or 0.0 (host writes NaN).

struct Params {
    width: u32,
    // Rows held in `cloud`: the output rows of this chunk plus the window halo,
    // clipped at the image border, so band bounds are image bounds.
    band_height: u32,
    // Band row of the first output row.
    out_row0: u32,
    // Output pixels in this chunk.
    count: u32,
    radius: i32,
    min_neighbors: u32,
    max_d2: f32,
    _pad0: u32,
}

override WG: u32 = 64u;

@group(0) @binding(0) var<uniform> params: Params;
// Packed xyz as f32 bits.
@group(0) @binding(1) var<storage, read> cloud: array<u32>;
@group(0) @binding(2) var<storage, read_write> normals: array<vec4<f32>>;

const FRAC_PI_3: f32 = 1.0471975511965979;

// #include "common.wgsl"

// xyz, w = 1 when all three coordinates are finite.
fn load(i: u32) -> vec4<f32> {
    let bx = cloud[i * 3u];
    let by = cloud[i * 3u + 1u];
    let bz = cloud[i * 3u + 2u];
    if finite_bits(bx) && finite_bits(by) && finite_bits(bz) {
        return vec4<f32>(bitcast<f32>(bx), bitcast<f32>(by), bitcast<f32>(bz), 1.0);
    }
    return vec4<f32>(0.0, 0.0, 0.0, 0.0);
}

// Written out instead of cross()/dot() to keep the twin's operation order.
fn cross3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

// Unit eigenvector of the smallest eigenvalue; w = 0 when there is none.
fn smallest_eigenvector(c0: f32, c1: f32, c2: f32, c3: f32, c4: f32, c5: f32) -> vec4<f32> {
    let scale = max(max(max(abs(c0), abs(c1)), max(abs(c2), abs(c3))), max(abs(c4), abs(c5)));
    if !(scale > 0.0) || !finite_bits(bitcast<u32>(scale)) {
        return vec4<f32>(0.0);
    }
    let a00 = c0 / scale;
    let a01 = c1 / scale;
    let a02 = c2 / scale;
    let a11 = c3 / scale;
    let a12 = c4 / scale;
    let a22 = c5 / scale;
    let q = (a00 + a11 + a22) / 3.0;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let b00 = a00 - q;
    let b11 = a11 - q;
    let b22 = a22 - q;
    let p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1;
    let p = sqrt(p2 / 6.0);
    if !(p > 1e-12) {
        return vec4<f32>(0.0);
    }
    let det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02);
    let r = clamp(det / (p * p * p) / 2.0, -1.0, 1.0);
    let phi = acos(r) / 3.0;
    var lambda = q + 2.0 * p * cos(phi + 2.0 * FRAC_PI_3);
    // Vulkan lets acos/cos be off by about 2^-11 (lavapipe is), which tilts
    // the normal by up to ~1e-3 rad. Newton steps on det(A - lambda I) bring
    // lambda back to the root that the twin's libm values already sit on.
    for (var it = 0; it < 2; it++) {
        let c00 = a00 - lambda;
        let c11 = a11 - lambda;
        let c22 = a22 - lambda;
        let f = c00 * (c11 * c22 - a12 * a12) - a01 * (a01 * c22 - a12 * a02) + a02 * (a01 * a12 - c11 * a02);
        // Minus the derivative: the sum of the principal 2x2 minors.
        let df = (c11 * c22 - a12 * a12) + (c00 * c22 - a02 * a02) + (c00 * c11 - a01 * a01);
        let step = f / df;
        // Only a small correction: never jump to another root.
        if df != 0.0 && abs(step) < 0.01 * p {
            lambda += step;
        }
    }
    let r0 = vec3<f32>(a00 - lambda, a01, a02);
    let r1 = vec3<f32>(a01, a11 - lambda, a12);
    let r2 = vec3<f32>(a02, a12, a22 - lambda);
    var best = cross3(r0, r1);
    var best_n = dot3(best, best);
    let k1 = cross3(r0, r2);
    let n1 = dot3(k1, k1);
    if n1 > best_n {
        best = k1;
        best_n = n1;
    }
    let k2 = cross3(r1, r2);
    let n2 = dot3(k2, k2);
    if n2 > best_n {
        best = k2;
        best_n = n2;
    }
    if !(best_n > 1e-30) {
        return vec4<f32>(0.0);
    }
    let inv = 1.0 / sqrt(best_n);
    return vec4<f32>(best.x * inv, best.y * inv, best.z * inv, 1.0);
}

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
    let w = i32(params.width);
    let h = i32(params.band_height);
    let u = i32(o % params.width);
    let v = i32(params.out_row0 + o / params.width);
    let centre = load(u32(v * w + u));
    if centre.w == 0.0 {
        normals[o] = vec4<f32>(0.0);
        return;
    }
    let pc = centre.xyz;
    let r = params.radius;
    var n = 0u;
    var s = vec3<f32>(0.0);
    var ss0 = 0.0;
    var ss1 = 0.0;
    var ss2 = 0.0;
    var ss3 = 0.0;
    var ss4 = 0.0;
    var ss5 = 0.0;
    for (var dv = -r; dv <= r; dv++) {
        let vv = v + dv;
        if vv < 0 || vv >= h {
            continue;
        }
        for (var du = -r; du <= r; du++) {
            let uu = u + du;
            if uu < 0 || uu >= w {
                continue;
            }
            let q = load(u32(vv * w + uu));
            if q.w == 0.0 {
                continue;
            }
            // Relative to the centre point, like the twin.
            let d = q.xyz - pc;
            if dot3(d, d) > params.max_d2 {
                continue;
            }
            n += 1u;
            s = s + d;
            ss0 += d.x * d.x;
            ss1 += d.x * d.y;
            ss2 += d.x * d.z;
            ss3 += d.y * d.y;
            ss4 += d.y * d.z;
            ss5 += d.z * d.z;
        }
    }
    if n < params.min_neighbors {
        normals[o] = vec4<f32>(0.0);
        return;
    }
    let inv = 1.0 / f32(n);
    let m = vec3<f32>(s.x * inv, s.y * inv, s.z * inv);
    let e = smallest_eigenvector(
        ss0 * inv - m.x * m.x,
        ss1 * inv - m.x * m.y,
        ss2 * inv - m.x * m.z,
        ss3 * inv - m.y * m.y,
        ss4 * inv - m.y * m.z,
        ss5 * inv - m.z * m.z,
    );
    if e.w == 0.0 {
        normals[o] = vec4<f32>(0.0);
        return;
    }
    // Face the sensor at the origin (twin: orient_towards_origin).
    var nrm = e.xyz;
    if dot3(nrm, pc) > 0.0 {
        nrm = -nrm;
    }
    normals[o] = vec4<f32>(nrm, 1.0);
}

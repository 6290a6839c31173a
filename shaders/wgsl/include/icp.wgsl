// Shared by the ICP kernels (nn_brute and nn_grid write partners that
// icp_reduce reads), so the sentinel and the pose are applied the same way.
// The includer's `params` must have the rows of target_from_source as
// `pose0`, `pose1`, `pose2`.

// No partner.
const NO_MATCH: u32 = 0xffffffffu;

fn transform(p: vec3<f32>) -> vec3<f32> {
    let r0 = params.pose0;
    let r1 = params.pose1;
    let r2 = params.pose2;
    return vec3<f32>(
        r0.x * p.x + r0.y * p.y + r0.z * p.z + r0.w,
        r1.x * p.x + r1.y * p.y + r1.z * p.z + r1.w,
        r2.x * p.x + r2.y * p.y + r2.z * p.z + r2.w,
    );
}

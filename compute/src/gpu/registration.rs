//! ICP on the GPU: the shared solver (`icp::run`) with a reduction closure
//! that dispatches the association and `icp_reduce.wgsl`. The target, its
//! grid and the source are uploaded once per registration; per iteration
//! only the pose uniforms change and 44 floats per workgroup come back.

use bytemuck::Zeroable;

use crate::cpu::KF32;
use crate::error::{ComputeError, Result};
use crate::icp::{self, Association, ICP_SUMS_LEN, IcpMethod, IcpParams, IcpResult, IcpSums, IcpTarget};
use crate::types::{CloudPoint, is_finite};

use super::pool::PooledBuffer;
use super::{GpuBackend, POINT_BYTES, Pipeline, dispatch, uniforms};

/// Grid cells at most; a bigger extent gets coarser cells.
const MAX_GRID_CELLS: u64 = 1 << 22;
/// Cells per search radius: smaller cells hold fewer points to scan.
const CELLS_PER_RADIUS: f64 = 4.0;

/// How partners are found.
enum Partners {
    /// Pixel lookup inside `icp_reduce.wgsl`.
    Projective(KF32),
    Brute,
    Grid(Grid),
}

/// The target sorted into a uniform grid (CSR), for `nn_grid.wgsl`.
struct Grid {
    sorted: Vec<[u32; 4]>,
    cell_start: Vec<u32>,
    origin_cell: [f32; 4],
    dims: [u32; 3],
    pad: f32,
}

/// Sort the finite target points into cells of about radius / 4, coarser
/// when the extent would need more than `max_cells`.
fn build_grid(points: &[CloudPoint], radius: f32, max_cells: u64) -> Grid {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points.iter().filter(|p| is_finite(p)) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let extent: Vec<f64> = (0..3).map(|a| (hi[a] as f64 - lo[a] as f64).max(0.0)).collect();
    // Capped per axis so the product cannot overflow on a tiny radius.
    let dims_for = |c: f32| -> [u64; 3] { [0, 1, 2].map(|a| (extent[a] / c as f64).floor().min(1e6) as u64 + 1) };
    let cells = |d: [u64; 3]| d[0] * d[1] * d[2];
    let mut cell = (radius as f64 / CELLS_PER_RADIUS) as f32;
    while cells(dims_for(cell)) > max_cells {
        cell *= 1.25;
    }
    let dims = dims_for(cell);
    // Slack for f32 rounding of cell boxes and of the point's own position.
    let magnitude = (0..3).map(|a| lo[a].abs().max(hi[a].abs())).fold(0f32, f32::max);
    let pad = 8.0 * f32::EPSILON * (magnitude + cell * 4.0) + 1e-7;
    let cell_of = |p: &CloudPoint| -> usize {
        let mut id = 0u64;
        for a in (0..3).rev() {
            let i = (((p[a] as f64 - lo[a] as f64) / cell as f64).floor().max(0.0) as u64).min(dims[a] - 1);
            id = id * dims[a] + i;
        }
        id as usize
    };
    // Counting sort by cell, stable, so a cell lists its points by index.
    let n_cells = dims.iter().product::<u64>() as usize;
    let mut cell_start = vec![0u32; n_cells + 1];
    let ids: Vec<Option<usize>> = points.iter().map(|p| is_finite(p).then(|| cell_of(p))).collect();
    for id in ids.iter().flatten() {
        cell_start[id + 1] += 1;
    }
    for c in 0..n_cells {
        cell_start[c + 1] += cell_start[c];
    }
    let mut fill = cell_start.clone();
    let mut sorted = vec![[0u32; 4]; cell_start[n_cells] as usize];
    for (j, id) in ids.iter().enumerate() {
        if let Some(id) = id {
            let p = points[j];
            sorted[fill[*id] as usize] = [p[0].to_bits(), p[1].to_bits(), p[2].to_bits(), j as u32];
            fill[*id] += 1;
        }
    }
    Grid { sorted, cell_start, origin_cell: [lo[0], lo[1], lo[2], cell], dims: dims.map(|d| d as u32), pad }
}

/// One source chunk: buffers and bind groups live for the whole
/// registration; only the uniforms change per iteration.
struct Chunk {
    n: u32,
    source: PooledBuffer,
    partner: PooledBuffer,
    partials: PooledBuffer,
    staging: PooledBuffer,
    reduce_params: PooledBuffer,
    reduce_bg: wgpu::BindGroup,
    reduce_groups: [u32; 3],
    /// The association pass: its uniform, bind group and group counts.
    nn: Option<(PooledBuffer, wgpu::BindGroup, [u32; 3])>,
}

const NO_INTRINSICS: KF32 = KF32 { width: 0, height: 0, fx: 0.0, fy: 0.0, cx: 0.0, cy: 0.0 };

impl GpuBackend {
    pub(super) fn icp_gpu(
        &self,
        source: &[CloudPoint],
        target: &IcpTarget<'_>,
        params: &IcpParams,
    ) -> Result<IcpResult> {
        let tpts = &target.cloud.points;
        if tpts.len() as u64 * 32 > self.max_binding {
            return Err(ComputeError::Gpu(format!(
                "a target of {} points exceeds this device's storage binding of {} bytes",
                tpts.len(),
                self.max_binding
            )));
        }
        // Target as (position, valid), (normal, valid): validity is explicit,
        // never a NaN the shader would have to test.
        let with_normals = params.method == IcpMethod::PointToPlane;
        let mut packed: Vec<[f32; 4]> = Vec::with_capacity(tpts.len() * 2);
        for (j, q) in tpts.iter().enumerate() {
            packed.push(if is_finite(q) { [q[0], q[1], q[2], 1.0] } else { [0.0; 4] });
            packed.push(match target.normals {
                Some(ns) if with_normals && is_finite(&ns[j]) => [ns[j][0], ns[j][1], ns[j][2], 1.0],
                _ => [0.0; 4],
            });
        }
        let radius = params.max_correspondence_distance_m;
        let max_d2 = radius * radius;
        let brute = &self.pipelines.nn_brute;
        let partners = match target.association {
            Association::Projective(k) => Partners::Projective(KF32::from(&k)),
            Association::NearestNeighbor => {
                let brute_max = brute.constant("MAX_TARGETS")? as usize;
                let pairs = source.len() as u64 * tpts.len() as u64;
                if tpts.len() <= brute_max && pairs <= self.nn_brute_max_pairs {
                    Partners::Brute
                } else {
                    let max_cells = MAX_GRID_CELLS.min(self.max_binding / 4 - 1);
                    Partners::Grid(build_grid(tpts, radius, max_cells))
                }
            }
        };
        let reduce = &self.pipelines.icp_reduce;
        let nn: Option<&Pipeline> = match partners {
            Partners::Projective(_) => None,
            Partners::Brute => Some(brute),
            Partners::Grid(_) => Some(&self.pipelines.nn_grid),
        };
        let (association, k) = match &partners {
            Partners::Projective(k) => (0u32, *k),
            _ => (1u32, NO_INTRINSICS),
        };
        let chunk = self.chunk_items(POINT_BYTES, nn.map_or(reduce.wg, |p| p.wg.min(reduce.wg)) as u64);
        let g = &self.gpu;
        g.scoped(|| {
            // Uploaded once per registration, not per iteration.
            let mut shared = vec![g.upload("surrogate.icp.target", bytemuck::cast_slice(&packed))];
            if let Partners::Grid(grid) = &partners {
                if (grid.sorted.len() as u64 * 16).max(grid.cell_start.len() as u64 * 4) > self.max_binding {
                    return Err(ComputeError::Gpu("the target grid exceeds this device's storage binding".into()));
                }
                shared.push(g.upload("surrogate.icp.grid_points", bytemuck::cast_slice(&grid.sorted)));
                shared.push(g.upload("surrogate.icp.grid_cells", bytemuck::cast_slice(&grid.cell_start)));
            }
            let mut chunks = Vec::new();
            for start in (0..source.len()).step_by(chunk) {
                let end = (start + chunk).min(source.len());
                let n = end - start;
                let reduce_groups = self.groups(n, reduce.wg);
                // Folding can add idle groups; they write zero partials.
                let n_partials = reduce_groups[0] as u64 * reduce_groups[1] as u64 * ICP_SUMS_LEN as u64;
                let src = g.upload("surrogate.icp.source", bytemuck::cast_slice(&source[start..end]));
                let partner = g.output("surrogate.icp.partner", if nn.is_some() { n as u64 * 4 } else { 4 });
                let partials = g.output("surrogate.icp.partials", n_partials * 4);
                let staging = g.staging(partials.len);
                let reduce_params = g.uniform("surrogate.icp.params", &uniforms::IcpReduce::zeroed());
                let reduce_bg = g.bind_group(reduce, &[&reduce_params, &src, &shared[0], &partner, &partials]);
                let nn_stage = match (&partners, nn) {
                    (Partners::Brute, Some(p)) => {
                        let u = g.uniform("surrogate.nn.params", &uniforms::NnBrute::zeroed());
                        let bg = g.bind_group(p, &[&u, &src, &shared[0], &partner]);
                        Some((u, bg, self.groups(n, p.wg)))
                    }
                    (Partners::Grid(_), Some(p)) => {
                        let u = g.uniform("surrogate.nn.params", &uniforms::NnGrid::zeroed());
                        let bg = g.bind_group(p, &[&u, &src, &shared[1], &shared[2], &partner]);
                        Some((u, bg, self.groups(n, p.wg)))
                    }
                    _ => None,
                };
                chunks.push(Chunk {
                    n: n as u32,
                    source: src,
                    partner,
                    partials,
                    staging,
                    reduce_params,
                    reduce_bg,
                    reduce_groups,
                    nn: nn_stage,
                });
            }
            let result = icp::run(source, params, |t, centre| {
                let pose = icp::pose_rows_f32(t);
                let c = [centre.x as f32, centre.y as f32, centre.z as f32, 0.0];
                let mut enc = g.encoder("surrogate.icp");
                for ch in &chunks {
                    if let (Some((u, bg, groups)), Some(p)) = (&ch.nn, nn) {
                        match &partners {
                            Partners::Brute => {
                                let v = uniforms::NnBrute {
                                    pose,
                                    n_source: ch.n,
                                    n_target: tpts.len() as u32,
                                    _pad: [0; 2],
                                };
                                g.queue.write_buffer(&u.buffer, 0, bytemuck::bytes_of(&v));
                            }
                            Partners::Grid(grid) => {
                                let v = uniforms::NnGrid {
                                    pose,
                                    origin_cell: grid.origin_cell,
                                    nx: grid.dims[0],
                                    ny: grid.dims[1],
                                    nz: grid.dims[2],
                                    n_source: ch.n,
                                    radius,
                                    max_d2,
                                    pad: grid.pad,
                                    _pad: 0,
                                };
                                g.queue.write_buffer(&u.buffer, 0, bytemuck::bytes_of(&v));
                            }
                            Partners::Projective(_) => {}
                        }
                        dispatch(&mut enc, p, bg, *groups);
                    }
                    let v = uniforms::IcpReduce {
                        pose,
                        centre: c,
                        fx: k.fx,
                        fy: k.fy,
                        cx: k.cx,
                        cy: k.cy,
                        width: k.width,
                        height: k.height,
                        n_source: ch.n,
                        method: with_normals as u32,
                        association,
                        max_d2,
                        _pad: [0; 2],
                    };
                    g.queue.write_buffer(&ch.reduce_params.buffer, 0, bytemuck::bytes_of(&v));
                    dispatch(&mut enc, reduce, &ch.reduce_bg, ch.reduce_groups);
                    enc.copy_buffer_to_buffer(&ch.partials.buffer, 0, &ch.staging.buffer, 0, ch.partials.len);
                }
                let staging: Vec<&PooledBuffer> = chunks.iter().map(|c| &c.staging).collect();
                let bytes = g.submit_and_read(enc, &staging)?;
                // Partials add up in f64: only one workgroup's terms were summed in f32.
                let mut flat = [0f64; ICP_SUMS_LEN];
                for b in &bytes {
                    for part in bytemuck::pod_collect_to_vec::<u8, f32>(b).chunks_exact(ICP_SUMS_LEN) {
                        for (acc, v) in flat.iter_mut().zip(part) {
                            *acc += *v as f64;
                        }
                    }
                }
                Ok(IcpSums::from_flat(&flat))
            })?;
            g.pool.recycle_all(shared);
            for ch in chunks {
                g.pool.recycle_all([ch.source, ch.partner, ch.partials, ch.staging, ch.reduce_params]);
                if let Some((u, _, _)) = ch.nn {
                    g.pool.recycle(u);
                }
            }
            Ok(result)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_lists_every_finite_point_once_in_its_cell() {
        let mut pts: Vec<CloudPoint> = (0..500)
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin() * 0.5, (t * 1.3).cos() * 0.2, 1.0 + (t * 0.7).sin() * 0.3]
            })
            .collect();
        pts[7] = [f32::NAN; 3];
        let grid = build_grid(&pts, 0.05, MAX_GRID_CELLS);
        assert_eq!(grid.sorted.len(), 499);
        let [ox, oy, oz, c] = grid.origin_cell;
        let [nx, ny, _] = grid.dims.map(|d| d as usize);
        let mut seen = vec![false; pts.len()];
        for cell in 0..grid.cell_start.len() - 1 {
            let (x, y, z) = (cell % nx, cell / nx % ny, cell / (nx * ny));
            for t in &grid.sorted[grid.cell_start[cell] as usize..grid.cell_start[cell + 1] as usize] {
                let p = [f32::from_bits(t[0]), f32::from_bits(t[1]), f32::from_bits(t[2])];
                assert_eq!(p, pts[t[3] as usize]);
                assert!(!seen[t[3] as usize]);
                seen[t[3] as usize] = true;
                for (a, (o, i)) in [(ox, x), (oy, y), (oz, z)].into_iter().enumerate() {
                    let lo = o + i as f32 * c - grid.pad;
                    assert!(p[a] >= lo && p[a] <= lo + c + 2.0 * grid.pad, "axis {a}");
                }
            }
        }
        assert_eq!(seen.iter().filter(|s| **s).count(), 499);
    }

    #[test]
    fn grid_coarsens_past_the_cell_cap() {
        let pts = vec![[0.0, 0.0, 0.0], [100.0, 100.0, 100.0]];
        for radius in [0.01, 1e-30] {
            let grid = build_grid(&pts, radius, 1000);
            assert!(grid.dims.iter().map(|d| *d as u64).product::<u64>() <= 1000);
            assert_eq!(grid.sorted.len(), 2);
        }
    }
}

//! Criterion benches of the kernels on the shared deterministic inputs
//! (`surrogate_bench::inputs`): a CPU group, and a GPU group when a GPU
//! backend starts. `surrogate-bench run` gives the JSON form of the same.

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, criterion_group, criterion_main};
use surrogate_bench::inputs::{DEFAULT_SEED, Inputs};
use surrogate_bench::params::BenchParams;
use surrogate_bench::suite::icp_params_converge;
use surrogate_compute::icp::{Association, IcpTarget};
use surrogate_compute::ransac::{self, RansacParams};
use surrogate_compute::{BackendChoice, Cloud, ComputeError, Engine, Kernels};

/// Check the kernel runs once, then bench it; a failing kernel (e.g. one the
/// GPU backend does not have yet) is reported and skipped, not a panic.
fn bench<T>(g: &mut BenchmarkGroup<'_, WallTime>, name: &str, mut f: impl FnMut() -> Result<T, ComputeError>) {
    match f() {
        Err(e) => eprintln!("{name}: skipped: {e}"),
        Ok(_) => {
            g.bench_function(name, |b| b.iter(|| black_box(f())));
        }
    }
}

fn group(c: &mut Criterion, label: &str, engine: &Engine, inputs: &Inputs, p: &BenchParams) {
    let mut g = c.benchmark_group(label);
    // The 300k-point kernels are slow on a small machine: few samples keep
    // the whole run to minutes.
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    let k = inputs.intrinsics;
    bench(&mut g, "unproject_640x480", || engine.unproject(&inputs.depth, &k));
    bench(&mut g, "stride_4_640x480", || engine.stride_downsample(&inputs.organized, 4));
    bench(&mut g, "voxel_0.01_300k", || engine.voxel_downsample(&inputs.synthetic_points, 0.01));
    let icp = &inputs.icp;
    let cloud = Cloud::unorganized(icp.target.clone());
    let target =
        IcpTarget { cloud: &cloud, normals: Some(&icp.target_normals), association: Association::NearestNeighbor };
    let params = icp_params_converge(p);
    bench(&mut g, "icp_point_to_plane_10k", || engine.icp(&icp.source, &target, &params));
    let rp = RansacParams {
        distance_threshold_m: p.ransac.distance_threshold_m,
        hypotheses: p.ransac.hypotheses,
        seed: p.ransac.seed,
    };
    bench(&mut g, "ransac_plane_1000_300k", || ransac::fit_plane(engine, &inputs.synthetic_points, &rp));
    g.finish();
}

fn kernels(c: &mut Criterion) {
    let inputs = match Inputs::generate(DEFAULT_SEED, None) {
        Ok(i) => i,
        Err(e) => panic!("generating the benchmark inputs: {e:#}"),
    };
    let params = BenchParams::default();
    group(c, "cpu", &Engine::cpu(), &inputs, &params);
    match Engine::new(BackendChoice::Gpu) {
        Ok(gpu) => group(c, "gpu", &gpu, &inputs, &params),
        Err(e) => eprintln!("gpu group skipped: {e}"),
    }
}

criterion_group!(benches, kernels);
criterion_main!(benches);

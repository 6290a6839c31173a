//! Times voxel downsampling of a real 640x480 cloud (profiling aid).
use surrogate_compute::{Engine, Kernels};
fn main() {
    let path = format!("{}/../tests/data/clouds/table_scene_mug_stereo_textured.pcd", env!("CARGO_MANIFEST_DIR"));
    let pts = surrogate_formats::read_pcd(path).and_then(|c| c.xyz()).expect("cloud");
    let e = Engine::cpu();
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let mut times = Vec::new();
    for _ in 0..n {
        let t = std::time::Instant::now();
        let out = e.voxel_downsample(&pts, 0.02).expect("voxel");
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(out);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    println!("voxel 0.02 on {} points: median {:.2} ms min {:.2} ms", pts.len(), times[times.len() / 2], times[0]);
}

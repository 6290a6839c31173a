//! Times point-to-plane nearest-neighbour ICP of a real 13.7k-point segment
//! (PCL's milk.pcd) moved by 2 degrees and 1 cm (profiling aid).
use nalgebra::{Isometry3, Point3, Vector3};
use surrogate_compute::icp::{Association, IcpMethod, IcpParams, IcpTarget};
use surrogate_compute::{Cloud, Engine, Kernels, normals};
fn main() {
    let path = format!("{}/../tests/data/clouds/milk.pcd", env!("CARGO_MANIFEST_DIR"));
    let target = surrogate_formats::read_pcd(path).and_then(|c| c.xyz()).expect("cloud");
    let n = normals::normals_knn(&target, 20, [0.0; 3]).expect("normals");
    let truth = Isometry3::new(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 2f64.to_radians(), 0.0));
    let source: Vec<[f32; 3]> = target
        .iter()
        .map(|p| {
            let q = truth.inverse() * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let cloud = Cloud::unorganized(target);
    let t = IcpTarget { cloud: &cloud, normals: Some(&n), association: Association::NearestNeighbor };
    let p = IcpParams {
        method: IcpMethod::PointToPlane,
        max_iterations: 10,
        translation_epsilon_m: 0.0,
        rotation_epsilon_rad: 0.0,
        ..IcpParams::default()
    };
    let e = Engine::cpu();
    let mut times = Vec::new();
    for _ in 0..15 {
        let t0 = std::time::Instant::now();
        let r = e.icp(&source, &t, &p).expect("icp");
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(r);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    println!("icp 10 iterations: median {:.2} ms min {:.2} ms", times[7], times[0]);
}

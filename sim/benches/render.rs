//! Frame rendering throughput: the default busy box at 640x480 with the Kinect noise model.

use criterion::{Criterion, criterion_group, criterion_main};
use surrogate_sim::{NoiseModel, RenderedFrame, Renderer, Scene, VirtualKinect};

fn render(c: &mut Criterion) {
    let scene = Scene::default_busy_box();
    let mut group = c.benchmark_group("render_640x480");
    for (name, noise) in [("kinect", NoiseModel::kinect()), ("noise_off", NoiseModel::off())] {
        let renderer = Renderer::new(VirtualKinect { noise, ..VirtualKinect::default_pr2() });
        let mut frame = RenderedFrame::empty();
        let mut i = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                i += 1;
                renderer.render_into(&scene, i, i as f64 / 30.0, 7, &mut frame);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);

//! Same inputs give bit-identical frames, whatever the thread count; seeds change the noise.

mod common;

use surrogate_sim::{NoiseModel, RenderedFrame, Renderer, Scene, VirtualKinect};

fn same(a: &RenderedFrame, b: &RenderedFrame) -> bool {
    a.depth_m.len() == b.depth_m.len()
        && a.depth_m.iter().zip(&b.depth_m).all(|(x, y)| x.to_bits() == y.to_bits())
        && a.rgb == b.rgb
        && a.labels == b.labels
        && a.truth == b.truth
}

#[test]
fn same_inputs_give_bit_identical_frames() {
    let scene = Scene::default_busy_box();
    let r = Renderer::new(VirtualKinect::default_pr2());
    let a = r.render(&scene, 7, 0.25, 42);
    let b = r.render(&scene, 7, 0.25, 42);
    assert!(same(&a, &b));

    // render_into over a buffer that held another frame gives the same bits.
    let mut reused = r.render(&Scene::random_busy_box(3), 1, 0.0, 1);
    r.render_into(&scene, 7, 0.25, 42, &mut reused);
    assert!(same(&a, &reused));
}

#[test]
fn seed_and_frame_index_change_the_noise_not_the_truth() {
    let scene = Scene::default_busy_box();
    let r = Renderer::new(VirtualKinect::default_pr2());
    let a = r.render(&scene, 0, 0.0, 1);
    for b in [r.render(&scene, 0, 0.0, 2), r.render(&scene, 1, 0.0, 1)] {
        assert_eq!(a.labels, b.labels, "labels are ground truth, not noise");
        let depth_diff = a.depth_m.iter().zip(&b.depth_m).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
        let rgb_diff = a.rgb.iter().zip(&b.rgb).filter(|(x, y)| x != y).count();
        assert!(depth_diff > a.depth_m.len() / 10, "only {depth_diff} depth pixels differ");
        assert!(rgb_diff > a.rgb.len() / 4, "only {rgb_diff} colour samples differ");
    }
}

#[test]
fn thread_count_does_not_change_a_bit() {
    let scene = Scene::random_busy_box(11);
    let r = Renderer::new(VirtualKinect::default_pr2());
    let default_pool = r.render(&scene, 5, 0.1, 99);
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
        let f = pool.install(|| r.render(&scene, 5, 0.1, 99));
        assert!(same(&default_pool, &f), "{threads} threads differ from the default pool");
    }
}

#[test]
fn noise_off_is_seed_independent() {
    let scene = Scene::default_busy_box();
    let a = common::render(&scene, NoiseModel::off(), 1);
    let b = common::render(&scene, NoiseModel::off(), 2);
    assert!(same(&a, &b));
}

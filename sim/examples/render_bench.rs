//! Render throughput of the default busy box at 640x480 with the Kinect noise model.
//!
//! `cargo run --release -p surrogate-sim --example render_bench -- --frames 300`
//! prints one JSON line: frames, size, mean fps, median and 95th-percentile frame time, threads.

use std::time::Instant;

use surrogate_sim::{RenderedFrame, Renderer, Scene, Script, VirtualKinect};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut frames = 300usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--frames" => frames = args.next().ok_or("--frames needs a value")?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    if frames == 0 {
        return Err("--frames must be > 0".into());
    }
    let mut scene = Scene::default_busy_box();
    // Keep things moving so no frame is cheaper than a live one.
    let script: Script = "lever=sine:0:0.5:3,valve=sine:0:2:4,drawer=sine:0.08:0.06:2".parse()?;
    script.validate(&scene)?;
    let renderer = Renderer::new(VirtualKinect::default_pr2());
    let mut frame = RenderedFrame::empty();
    renderer.render_into(&scene, 0, 0.0, 1, &mut frame); // warm-up: buffers and thread pool
    let mut ms = Vec::with_capacity(frames);
    let start = Instant::now();
    for i in 0..frames {
        let t_s = i as f64 / 30.0;
        script.apply(&mut scene, t_s)?;
        let t0 = Instant::now();
        renderer.render_into(&scene, i as u64, t_s, 1, &mut frame);
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let total_s = start.elapsed().as_secs_f64();
    ms.sort_by(f64::total_cmp);
    let pick = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    let fps_mean = frames as f64 / ms.iter().sum::<f64>() * 1e3;
    println!(
        "{{\"frames\":{frames},\"width\":{},\"height\":{},\"fps_mean\":{:.1},\"ms_median\":{:.2},\"ms_p95\":{:.2},\"threads\":{},\"wall_s\":{:.2}}}",
        frame.width,
        frame.height,
        fps_mean,
        pick(0.5),
        pick(0.95),
        rayon::current_num_threads(),
        total_s
    );
    Ok(())
}

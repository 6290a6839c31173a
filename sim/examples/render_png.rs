//! Renders one frame of a busy box and writes colour, depth and label images as PNG.
//!
//! `cargo run --release -p surrogate-sim --example render_png -- [--seed N] [--random SEED] [--out DIR] [--script S]`

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use surrogate_sim::{Renderer, Scene, Script, VirtualKinect};

fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    color: png::ColorType,
    data: &[u8],
) -> Result<(), Box<dyn std::error::Error>> {
    let mut enc = png::Encoder::new(BufWriter::new(File::create(path)?), w, h);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(data)?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut seed = 0u64;
    let mut layout: Option<u64> = None;
    let mut out = PathBuf::from(".");
    let mut script = Script::default();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--seed" => seed = val()?.parse()?,
            "--random" => layout = Some(val()?.parse()?),
            "--out" => out = PathBuf::from(val()?),
            "--script" => script = val()?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    let mut scene = layout.map_or_else(Scene::default_busy_box, Scene::random_busy_box);
    script.validate(&scene)?;
    script.apply(&mut scene, 0.0)?;
    let renderer = Renderer::new(VirtualKinect::default_pr2());
    let frame = renderer.render(&scene, 0, 0.0, seed);
    let (w, h) = (frame.width, frame.height);
    write_png(&out.join("rgb.png"), w, h, png::ColorType::Rgb, &frame.rgb)?;
    // Depth: 0.5 m white to 4 m black, missing depth red.
    let depth: Vec<u8> = frame
        .depth_m
        .iter()
        .flat_map(|&d| {
            if d.is_nan() {
                [255, 0, 0]
            } else {
                let g = (255.0 * (1.0 - (f64::from(d) - 0.5) / 3.5)).clamp(0.0, 255.0) as u8;
                [g, g, g]
            }
        })
        .collect();
    write_png(&out.join("depth.png"), w, h, png::ColorType::Rgb, &depth)?;
    let labels: Vec<u8> = frame
        .labels
        .iter()
        .flat_map(|&l| {
            let x = u32::from(l).wrapping_mul(2_654_435_761);
            [(x >> 24) as u8, (x >> 16) as u8, (x >> 8) as u8]
        })
        .collect();
    write_png(&out.join("labels.png"), w, h, png::ColorType::Rgb, &labels)?;
    println!("missing depth: {:.1}%", 100.0 * frame.missing_depth_fraction());
    for m in &scene.mechanisms {
        let ids = m.moving_labels();
        let n = frame.labels.iter().filter(|l| ids.contains(l)).count();
        println!("{:15} moving pixels {n}", m.name);
    }
    Ok(())
}

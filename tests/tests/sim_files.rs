//! What the simulator renders survives every file format bit for bit: an
//! organised 640x480 cloud of a busy-box frame through PCD (all encodings)
//! and PLY (all encodings), NaN holes and grid included.

use surrogate_compute::{DepthImage, Engine, Intrinsics, Kernels as _};
use surrogate_formats::ply::{PlyCloud, PlyEncoding, parse_ply, to_ply_bytes};
use surrogate_formats::{PcdCloud, PcdData, parse_pcd};
use surrogate_sim::{Renderer, Scene, VirtualKinect};

#[test]
fn a_simulated_frame_round_trips_through_pcd_and_ply() -> anyhow::Result<()> {
    let frame = Renderer::new(VirtualKinect::default_pr2()).render(&Scene::random_busy_box(4), 0, 0.0, 4);
    let k = Intrinsics::KINECT_640X480;
    let cloud = Engine::cpu().unproject(&DepthImage { width: 640, height: 480, depth_m: frame.depth_m.clone() }, &k)?;
    let holes = cloud.points.iter().filter(|p| p[0].is_nan()).count();
    assert!(holes > 1000, "the Kinect model leaves holes ({holes})");
    let bits = |pts: &[[f32; 3]]| {
        pts.iter().map(|p| p.map(|c| if c.is_nan() { u32::MAX } else { c.to_bits() })).collect::<Vec<_>>()
    };

    let pcd = PcdCloud::from_xyz(640, 480, &cloud.points)?;
    for data in [PcdData::Ascii, PcdData::Binary, PcdData::BinaryCompressed] {
        let back = parse_pcd(&pcd.to_bytes(data)?)?;
        assert_eq!((back.width(), back.height()), (640, 480), "{data:?}");
        assert_eq!(bits(&back.xyz()?), bits(&cloud.points), "{data:?}");
    }
    let colors = frame.rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2], 255]).collect();
    let ply = PlyCloud { points: cloud.points.clone(), normals: None, colors: Some(colors), grid: Some((640, 480)) };
    for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian, PlyEncoding::BinaryBigEndian] {
        let back = parse_ply(&to_ply_bytes(&ply, enc)?)?;
        assert_eq!(back.grid, Some((640, 480)), "{enc:?}");
        assert_eq!(bits(&back.points), bits(&cloud.points), "{enc:?}");
        assert_eq!(back.colors, ply.colors, "{enc:?}");
    }
    Ok(())
}

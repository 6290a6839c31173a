//! PCL's test oracles through gRPC, written once and run on both backends:
//! always on the CPU, on the GPU when an adapter exists (else "skipping GPU:
//! <reason>", or a failure with SURROGATE_REQUIRE_GPU=1).

use bytes::Bytes;
use surrogate_compute::{BackendChoice, Intrinsics};
use surrogate_proto::convert;
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::{
    BackendKind, DownsampleRequest, FitPlanesRequest, GetInfoRequest, IcpAssociation, IcpMethod, IcpStopReason, Image,
    RegisterCloudsRequest, Stride, UnprojectDepthRequest, VoxelGrid,
};
use surrogate_tests::{TestServer, cloud_msg, load_cloud, request, server_or_skip};

/// PCL `TEST (VoxelGrid, Filters)`: bun0, leaf 0.02 m -> exactly 103 points.
async fn voxel_bun0_gives_103(s: &TestServer) -> anyhow::Result<()> {
    let r = s
        .client()
        .downsample(request(DownsampleRequest {
            cloud: Some(cloud_msg("bun0.pcd")?),
            method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: 0.02 })),
        }))
        .await?
        .into_inner();
    let cloud = r.cloud.ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((cloud.width, cloud.height), (103, 1));
    let back = convert::decode_cloud(&cloud, "cloud")?;
    assert_eq!(back.cloud.points.len(), 103);
    assert!(cloud.is_dense);
    Ok(())
}

/// PCL `TEST (PCL, IterativeClosestPoint)`: bun0 -> bun4, 50 iterations,
/// 0.05 m, translation epsilon 1e-4 m; transform within 1e-3 (entry (0,1)
/// 1e-2 as PCL allows).
async fn icp_bun0_to_bun4_matches_pcl(s: &TestServer) -> anyhow::Result<()> {
    let expected = surrogate_cli::oracles::BUN0_TO_BUN4_PCL;
    let r = s
        .client()
        .register_clouds(request(surrogate_cli::oracles::bun0_to_bun4_request(
            cloud_msg("bun0.pcd")?,
            cloud_msg("bun4.pcd")?,
        )))
        .await?
        .into_inner();
    assert_eq!(r.target_from_source_matrix.len(), 16);
    for (row, want) in expected.iter().enumerate() {
        for (col, w) in want.iter().enumerate() {
            let got = r.target_from_source_matrix[row * 4 + col];
            let tol = if (row, col) == (0, 1) { 1e-2 } else { 1e-3 };
            assert!((got - w).abs() <= tol, "({row},{col}): got {got}, want {w}");
        }
    }
    assert!(r.converged, "stop reason {:?}", r.stop_reason());
    assert_eq!(r.stop_reason(), IcpStopReason::Converged);
    assert!(r.fitness > 0.9 && r.inlier_rmse_m < 0.01, "fitness {} rmse {}", r.fitness, r.inlier_rmse_m);
    // The quaternion form agrees with the matrix.
    let t = r.target_from_source.ok_or_else(|| anyhow::anyhow!("no transform"))?;
    let iso = convert::decode_transform(&t, "t")?;
    let m = convert::matrix_row_major(&iso);
    for (a, b) in m.iter().zip(&r.target_from_source_matrix) {
        assert!((a - b).abs() < 1e-9);
    }
    Ok(())
}

/// PCL `test_sample_consensus_plane_models.cpp`: sac_plane_test.pcd, 0.03 m:
/// > 2000 inliers, (a/d, b/d, c/d) within 0.1 of (-0.8964, -0.5868, -1.208).
async fn ransac_sac_plane_matches_pcl(s: &TestServer) -> anyhow::Result<()> {
    let r = s
        .client()
        .fit_planes(request(FitPlanesRequest {
            cloud: Some(cloud_msg("sac_plane_test.pcd")?),
            distance_threshold_m: 0.03,
            hypotheses: 1000,
            seed: 7,
            max_planes: 1,
            min_inliers: 0,
        }))
        .await?
        .into_inner();
    let p = r.planes.first().ok_or_else(|| anyhow::anyhow!("no plane"))?;
    assert!(p.inlier_count > 2000, "{} inliers", p.inlier_count);
    assert_eq!(p.inlier_indices.len() as u32, p.inlier_count);
    assert!(p.inlier_indices.windows(2).all(|w| w[0] < w[1]), "indices ascending");
    let ratios = [p.a / p.d, p.b / p.d, p.c / p.d];
    for (got, want) in ratios.iter().zip([-0.8964, -0.5868, -1.208]) {
        assert!((got - want).abs() < 0.1, "ratios {ratios:?}");
    }
    let norm = (p.a * p.a + p.b * p.b + p.c * p.c).sqrt();
    assert!((norm - 1.0).abs() < 1e-9 && p.d >= 0.0);
    assert_eq!(p.hypotheses_scored, 1000);
    Ok(())
}

/// A synthetic 16UC1 depth image: pixels land where the pinhole model says,
/// and a zero pixel becomes a NaN point on the kept grid.
async fn unproject_synthetic_depth(s: &TestServer) -> anyhow::Result<()> {
    let k = Intrinsics { width: 4, height: 3, fx: 2.0, fy: 2.0, cx: 1.5, cy: 1.0 };
    let mut data = Vec::new();
    for i in 0..12u16 {
        let mm: u16 = if i == 5 { 0 } else { 1000 + i };
        data.extend_from_slice(&mm.to_le_bytes());
    }
    let r = s
        .client()
        .unproject_depth(request(UnprojectDepthRequest {
            depth: Some(Image {
                frame_id: "depth_optical".into(),
                height: 3,
                width: 4,
                encoding: "16UC1".into(),
                step: 8,
                data: Bytes::from(data),
                ..Default::default()
            }),
            camera_info: Some(convert::encode_intrinsics(&k, "depth_optical")),
        }))
        .await?
        .into_inner();
    assert_eq!(r.valid_points, 11);
    let cloud = r.cloud.ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((cloud.width, cloud.height, cloud.point_step), (4, 3, 12));
    assert!(!cloud.is_dense);
    assert_eq!(cloud.frame_id, "depth_optical");
    let c = convert::decode_cloud(&cloud, "cloud")?.cloud;
    assert!(c.points[5].iter().all(|v| v.is_nan()));
    // Pixel (u 3, v 2) at 1.011 m.
    let p = c.points[11];
    let z = 1.011f32;
    let want = [(3.0 - 1.5) * z / 2.0, (2.0 - 1.0) * z / 2.0, z];
    for (g, w) in p.iter().zip(want) {
        assert!((g - w).abs() < 1e-5, "{p:?} vs {want:?}");
    }
    Ok(())
}

/// Stride 4 on a 640x480 organised scene keeps it organised: 160x120.
async fn stride_keeps_grid(s: &TestServer) -> anyhow::Result<()> {
    let scene = load_cloud("table_scene_mug_stereo_textured.pcd")?;
    let r = s
        .client()
        .downsample(request(DownsampleRequest {
            cloud: Some(scene.msg()),
            method: Some(Method::Stride(Stride { factor: 4 })),
        }))
        .await?
        .into_inner();
    let cloud = r.cloud.ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((cloud.width, cloud.height), (160, 120));
    let c = convert::decode_cloud(&cloud, "cloud")?.cloud;
    // Output pixel (u, v) is input pixel (4u, 4v).
    let (u, v) = (100usize, 60usize);
    let a = c.points[v * 160 + u];
    let b = scene.points[4 * v * 640 + 4 * u];
    assert!(a == b || (a[0].is_nan() && b[0].is_nan()));
    Ok(())
}

/// milk.pcd is an exact subset of the organised scene: moved by 10 deg about
/// the camera z axis and 3 cm along x, point-to-plane ICP with projective
/// association (normals estimated by the server) must return the inverse
/// motion within 2 mm / 0.2 deg. The scene's grid fits the Kinect default
/// intrinsics exactly (the CLI's selfcheck fits them from the cloud).
async fn milk_projective_point_to_plane(s: &TestServer) -> anyhow::Result<()> {
    use surrogate_cli::oracles;
    let milk = load_cloud("milk.pcd")?;
    let scene = load_cloud("milk_cartoon_all_small_clorox.pcd")?;
    let moved_from_model = oracles::milk_moved_from_model();
    let moved = oracles::moved(&milk.points, &moved_from_model);
    let r = s
        .client()
        .register_clouds(request(RegisterCloudsRequest {
            source: Some(convert::encode_unorganized(&moved, "camera", None)),
            target: Some(scene.msg()),
            target_camera_info: Some(convert::encode_intrinsics(&Intrinsics::KINECT_640X480, "camera")),
            method: IcpMethod::PointToPlane as i32,
            association: IcpAssociation::Projective as i32,
            max_iterations: 100,
            max_correspondence_distance_m: 0.1,
            translation_epsilon_m: 1e-5,
            rotation_epsilon_rad: 1e-5,
            ..Default::default()
        }))
        .await?
        .into_inner();
    assert!(r.target_normals_estimated);
    let got = convert::decode_transform(&r.target_from_source.ok_or_else(|| anyhow::anyhow!("no transform"))?, "t")?;
    let delta = moved_from_model * got; // identity when got is the inverse
    let (dt_mm, dr_deg) = (delta.translation.vector.norm() * 1e3, delta.rotation.angle().to_degrees());
    assert!(
        r.converged && dt_mm <= 2.0 && dr_deg <= 0.2,
        "{dt_mm:.3} mm / {dr_deg:.4} deg after {} iterations ({:?})",
        r.iterations,
        r.stop_reason()
    );
    Ok(())
}

/// The GPU runs must really run on the GPU (no silent CPU fallback).
async fn assert_gpu_active(s: &TestServer) -> anyhow::Result<()> {
    let info = s.client().get_info(request(GetInfoRequest {})).await?.into_inner();
    println!("GPU backend: {} ({}, {})", info.adapter_name, info.driver, info.device_type);
    anyhow::ensure!(
        info.kind() == BackendKind::Gpu,
        "GPU requested but {:?} is active (lost: {:?})",
        info.kind(),
        info.gpu_lost_reason
    );
    Ok(())
}

macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {
        mod cpu {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $name() -> anyhow::Result<()> {
                    let Some(s) = super::server_or_skip(super::BackendChoice::Cpu).await? else {
                        anyhow::bail!("the CPU backend is always available");
                    };
                    super::$name(&s).await?;
                    s.stop().await
                }
            )*
        }
        mod gpu {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $name() -> anyhow::Result<()> {
                    let Some(s) = super::server_or_skip(super::BackendChoice::Gpu).await? else {
                        return Ok(());
                    };
                    super::assert_gpu_active(&s).await?;
                    super::$name(&s).await?;
                    s.stop().await
                }
            )*
        }
    };
}

on_both_backends!(
    voxel_bun0_gives_103,
    icp_bun0_to_bun4_matches_pcl,
    ransac_sac_plane_matches_pcl,
    unproject_synthetic_depth,
    stride_keeps_grid,
    milk_projective_point_to_plane,
);

//! Transport limits: the message-size cap and deadlines. After each
//! rejected call the server must still be SERVING and answer a good call.

use std::time::{Duration, Instant};

use surrogate_compute::{BackendChoice, CloudPoint};
use surrogate_proto::convert;
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::{DownsampleRequest, FitPlanesRequest, VoxelGrid};
use surrogate_service::server::ServerConfig;
use surrogate_tests::{TestServer, cloud_msg, engine, request};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;

const CAP: usize = 1024 * 1024;

fn voxel_request(n: usize) -> DownsampleRequest {
    let pts: Vec<CloudPoint> = (0..n).map(|i| [(i % 100) as f32 * 0.01, 0.0, 1.0]).collect();
    DownsampleRequest {
        cloud: Some(convert::encode_unorganized(&pts, "cam", None)),
        method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: 0.05 })),
    }
}

async fn assert_serving(server: &TestServer) -> anyhow::Result<()> {
    let r = server
        .health()
        .check(request(HealthCheckRequest { service: "surrogate.v1.PerceptionService".into() }))
        .await?
        .into_inner();
    anyhow::ensure!(r.status() == ServingStatus::Serving, "health is {:?}", r.status());
    Ok(())
}

/// A server with a 1 MiB cap: the largest request that fits is served; one
/// just over it (at most one point, 12 bytes, more) is refused with
/// OUT_OF_RANGE (tonic's code for an over-limit decode; the gRPC spec says
/// RESOURCE_EXHAUSTED), and the server stays SERVING.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_over_the_cap_is_out_of_range_and_server_survives() -> anyhow::Result<()> {
    let engine = engine(BackendChoice::Cpu).await??;
    let config = ServerConfig { max_message_bytes: CAP, ..ServerConfig::default() };
    let server = TestServer::start(engine, config).await?;
    let mut client = server.client();

    // Largest point count whose encoded request fits the cap.
    let len = |n| prost::Message::encoded_len(&voxel_request(n));
    let mut n = CAP / 12;
    while len(n) > CAP {
        n -= 1;
    }
    assert!(len(n) <= CAP && len(n + 1) > CAP && len(n + 1) - CAP <= 12);

    let ok = client.downsample(request(voxel_request(n))).await?.into_inner();
    assert!(ok.cloud.is_some_and(|c| c.width > 0));

    let err = client
        .downsample(request(voxel_request(n + 1)))
        .await
        .err()
        .ok_or_else(|| anyhow::anyhow!("an over-cap request was accepted"))?;
    println!("over the cap by {} bytes: {:?} {}", len(n + 1) - CAP, err.code(), err.message());
    assert_eq!(err.code(), tonic::Code::OutOfRange, "{err:?}");

    assert_serving(&server).await?;
    client.downsample(request(voxel_request(1000))).await?;
    server.stop().await
}

/// The default cap (64 MiB) takes a full 640x480 organised cloud, which
/// tonic's 4 MiB default would refuse.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vga_cloud_fits_the_default_cap() -> anyhow::Result<()> {
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let cloud = cloud_msg("milk_cartoon_all_small_clorox.pcd")?;
    assert_eq!((cloud.width, cloud.height), (640, 480));
    let r = server
        .client()
        .downsample(request(DownsampleRequest {
            cloud: Some(cloud),
            method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: 0.01 })),
        }))
        .await?
        .into_inner();
    assert!(r.cloud.is_some_and(|c| c.width > 1000));
    server.stop().await
}

/// A client deadline far shorter than the work: the call fails fast as a
/// deadline (tonic's server maps an expired `grpc-timeout` to CANCELLED
/// "Timeout expired"; the spec says DEADLINE_EXCEEDED; accept both), and the
/// server still answers afterwards.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn short_deadline_fails_fast_and_server_survives() -> anyhow::Result<()> {
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let mut client = server.client();
    let scene = cloud_msg("table_scene_mug_stereo_textured.pcd")?;
    let mut req = tonic::Request::new(FitPlanesRequest {
        cloud: Some(scene),
        distance_threshold_m: 0.01,
        hypotheses: 2000,
        max_planes: 2,
        ..Default::default()
    });
    req.set_timeout(Duration::from_millis(20));
    let t0 = Instant::now();
    let err = client.fit_planes(req).await.err().ok_or_else(|| anyhow::anyhow!("the call beat a 20 ms deadline"))?;
    let waited = t0.elapsed();
    println!("deadline: {:?} {:?} after {waited:?}", err.code(), err.message());
    assert!(matches!(err.code(), tonic::Code::Cancelled | tonic::Code::DeadlineExceeded), "{err:?}");
    assert!(waited < Duration::from_secs(2), "took {waited:?}");
    assert_serving(&server).await?;
    client
        .fit_planes(request(FitPlanesRequest {
            cloud: Some(cloud_msg("sac_plane_test.pcd")?),
            distance_threshold_m: 0.03,
            hypotheses: 100,
            ..Default::default()
        }))
        .await?;
    server.stop().await
}

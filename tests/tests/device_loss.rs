//! GPU device loss while serving: the engine falls back to the CPU by itself,
//! health stays SERVING, calls keep succeeding, and GetInfo reports the loss.
//! Skipped (with "skipping GPU: <reason>") when there is no GPU adapter.

use surrogate_compute::{BackendChoice, ComputeError};
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::{BackendKind, DownsampleRequest, GetInfoRequest, VoxelGrid};
use surrogate_service::server::ServerConfig;
use surrogate_tests::{TestServer, cloud_msg, engine, gpu_required, request};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gpu_loss_falls_back_to_cpu_and_keeps_serving() -> anyhow::Result<()> {
    let engine = match engine(BackendChoice::Gpu).await? {
        Ok(e) => e,
        Err(ComputeError::GpuUnavailable(reason)) if !gpu_required() => {
            println!("skipping GPU: {reason}");
            return Ok(());
        }
        Err(e) => anyhow::bail!("GPU engine: {e}"),
    };
    // Clones share the backends, so the test can break the server's GPU.
    let server = TestServer::start(engine.clone(), ServerConfig::default()).await?;
    let mut client = server.client();
    let voxel = || DownsampleRequest {
        cloud: cloud_msg("bun0.pcd").ok(),
        method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: 0.02 })),
    };

    let before = client.get_info(request(GetInfoRequest {})).await?.into_inner();
    assert_eq!(before.kind(), BackendKind::Gpu);
    let r = client.downsample(request(voxel())).await?.into_inner();
    assert_eq!(r.cloud.map(|c| c.width), Some(103));

    tokio::task::spawn_blocking(move || {
        if let Some(g) = engine.gpu_backend() {
            g.simulate_device_loss();
        }
    })
    .await?;

    // The same call now runs on the CPU and gives the same answer.
    let r = client.downsample(request(voxel())).await?.into_inner();
    assert_eq!(r.cloud.map(|c| c.width), Some(103));
    let after = client.get_info(request(GetInfoRequest {})).await?.into_inner();
    assert_eq!(after.kind(), BackendKind::Cpu);
    assert!(!after.gpu_lost_reason.is_empty(), "GetInfo must report the loss");
    println!("after loss: {:?}, reason {:?}", after.kind(), after.gpu_lost_reason);
    let health = server
        .health()
        .check(request(HealthCheckRequest { service: "surrogate.v1.PerceptionService".into() }))
        .await?
        .into_inner();
    assert_eq!(health.status(), ServingStatus::Serving);
    server.stop().await
}

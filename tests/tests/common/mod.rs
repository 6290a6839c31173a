//! The stack the end-to-end tests run against: the planner (our PR2 in the tasks stance) and
//! the service (simulated busy box, tasks layout) on ephemeral loopback ports.

#![allow(dead_code, reason = "each test binary uses part of it")]

use std::time::Duration;
use surrogate_compute::BackendChoice;
use surrogate_planner::grpc::server::{self as planner_server, ServerConfig as PlannerServerConfig};
use surrogate_planner::grpc::simulator::SimulatorSink;
use surrogate_planner::planner::PR2_RIGHT_TUCKED;
use surrogate_planner::robot::RobotModel;
use surrogate_planner::{Planner, PlannerConfig};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::sim::SimConfig;

use surrogate_proto::v1::{FrameContent, FrameView, GetFrameRequest, GetSceneResponse, PixelRect, RgbdFrame};
use surrogate_tests::{TestServer, request};
use tokio::net::TcpListener;

/// One stack at a time.
pub static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The session service and the planner it moves through.
pub struct Stack {
    pub service: Option<TestServer>,
    pub planner_url: String,
    planner_stop: Option<tokio::sync::oneshot::Sender<()>>,
}

pub fn service_config(planner_url: &str, journal: Option<std::path::PathBuf>) -> ServerConfig {
    ServerConfig {
        source: SourceConfig::Sim(SimConfig { seed: 5, tasks_layout: true, rate_hz: 10.0, ..SimConfig::default() }),
        planner: Some(planner_url.to_string()),
        session_journal: journal,
        // The browser GUI, when built (clients/web/build.sh).
        gui_dir: Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/web/dist")),
        ..ServerConfig::default()
    }
}

/// Starts the planner (our PR2 in the tasks stance, its mechanisms coupled to the service's
/// simulator) and the service on ephemeral loopback ports.
pub async fn stack(journal: Option<std::path::PathBuf>) -> Stack {
    // With RUST_LOG set, the service's and the planner's logs go to the test's output
    // (captured, so only a failing test shows them).
    if std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_test_writer()
            .try_init();
    }
    let planner_listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let planner_url = format!("http://{}", planner_listener.local_addr().unwrap());
    let service = TestServer::with_config(BackendChoice::Cpu, service_config(&planner_url, journal)).await.unwrap();
    let mut config = PlannerConfig::pr2_right_arm_with_head(0.3, 0.0, 0.9);
    config.home = PR2_RIGHT_TUCKED.to_vec();
    let planner = Planner::new(RobotModel::pr2(), config).unwrap();
    let sink = SimulatorSink::connect_lazy(&format!("http://{}", service.addr)).unwrap();
    let api = planner_server::simulated_api(planner, Some(sink));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        let cfg = PlannerServerConfig::default();
        planner_server::serve_with_listener(planner_listener, api, &cfg, async {
            let _ = rx.await;
        })
        .await
    });
    Stack { service: Some(service), planner_url, planner_stop: Some(tx) }
}

impl Stack {
    pub fn service(&self) -> &TestServer {
        self.service.as_ref().unwrap()
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        if let Some(tx) = self.planner_stop.take() {
            let _ = tx.send(());
        }
    }
}

/// The newest frame with its images, labels and truth (the first takes a moment to render).
pub async fn latest_frame(server: &TestServer) -> anyhow::Result<RgbdFrame> {
    let view = FrameView {
        content: FrameContent::Images as i32,
        include_labels: true,
        include_truth: true,
        ..FrameView::default()
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        match server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: Some(view) })).await {
            Ok(r) => return r.into_inner().frame.ok_or_else(|| anyhow::anyhow!("no frame")),
            Err(s) if s.code() == tonic::Code::NotFound && tokio::time::Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Err(s) => return Err(s.into()),
        }
    }
}

/// The supervisor's rough rectangle around a mechanism's graspable part (1.5x its box).
pub fn rough_rect(frame: &RgbdFrame, scene: &GetSceneResponse, mechanism: &str) -> PixelRect {
    let ids: Vec<u16> =
        scene.labels.iter().filter(|l| l.mechanism == mechanism && l.planar_graspable).map(|l| l.id as u16).collect();
    let labels = frame.labels.as_ref().map(|l| l.data.clone()).unwrap_or_default();
    let pixels: Vec<u32> = (0..labels.len() / 2)
        .filter(|&i| ids.contains(&u16::from_le_bytes([labels[2 * i], labels[2 * i + 1]])))
        .map(|i| i as u32)
        .collect();
    rough_rect_around(&pixels, 640)
}

/// The pixels' bounding box grown 1.5x about its centre: the supervisor's rough rectangle.
pub fn rough_rect_around(pixels: &[u32], width: u32) -> PixelRect {
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &i in pixels {
        let (u, v) = ((i % width) as f64, (i / width) as f64);
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    let (cu, cv, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, 0.75 * (u1 - u0 + 1.0), 0.75 * (v1 - v0 + 1.0));
    PixelRect {
        u_min: (cu - hu).max(0.0),
        v_min: (cv - hv).max(0.0),
        u_max: (cu + hu).min(639.0),
        v_max: (cv + hv).min(479.0),
    }
}

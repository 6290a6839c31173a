//! The stack the end-to-end tests run against: the planner (our PR2 in the tasks stance) and
//! the service (simulated busy box, tasks layout) on ephemeral loopback ports.

#![allow(dead_code, reason = "each test binary uses part of it")]

use surrogate_compute::BackendChoice;
use surrogate_planner::grpc::server::{self as planner_server, ServerConfig as PlannerServerConfig};
use surrogate_planner::grpc::simulator::SimulatorSink;
use surrogate_planner::planner::PR2_RIGHT_TUCKED;
use surrogate_planner::robot::RobotModel;
use surrogate_planner::{Planner, PlannerConfig};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::sim::SimConfig;
use surrogate_tests::TestServer;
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

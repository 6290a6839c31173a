//! Server composition: the planner service with raised message limits, standard health
//! (`grpc.health.v1`), reflection (v1 and v1alpha) and HTTP/2 keepalive, following the
//! perception service's server.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use surrogate_proto::v1::planner_service_server::PlannerServiceServer;
use tonic::transport::Server;
use tonic::transport::server::TcpIncoming;
use tonic_health::ServingStatus;

use super::service::PlannerApi;
use super::simulator::SimulatorSink;
use crate::execution::{Executor, MechanismSink, SimulatedRobot};
use crate::planner::Planner;
use crate::trajectory::Limits;

/// 64 MiB: a scene cloud of 640x480 points at 16 bytes is 4.9 MB, over tonic's 4 MiB default.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
pub const DEFAULT_KEEPALIVE_INTERVAL: Duration = Duration::from_secs(10);
pub const DEFAULT_KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub addr: SocketAddr,
    pub max_message_bytes: usize,
    /// The simulator whose mechanisms follow the gripper (`http://HOST:PORT`), if any.
    pub simulator: Option<String>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 50061)),
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            simulator: None,
        }
    }
}

/// The service with a simulated robot at the planner's home, and the mechanism sink.
pub fn simulated_api(planner: Planner, sink: Option<Arc<dyn MechanismSink>>) -> PlannerApi {
    let robot = SimulatedRobot::new(planner.config.home.clone());
    let acc = Limits::for_chain(&planner.chain, 1.0).acceleration;
    let executor = Executor::spawn(robot, planner.chain.clone(), acc, sink);
    PlannerApi::new(planner, executor)
}

/// Serves `api` on a bound listener until `shutdown` resolves.
pub async fn serve_with_listener(
    listener: tokio::net::TcpListener,
    api: PlannerApi,
    config: &ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let planner = PlannerServiceServer::new(api)
        .max_decoding_message_size(config.max_message_bytes)
        .max_encoding_message_size(config.max_message_bytes);
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<PlannerServiceServer<PlannerApi>>().await;
    health_reporter.set_service_status("", ServingStatus::Serving).await;
    let reflection_v1 = surrogate_proto::reflection_builder().build_v1().context("building reflection v1")?;
    let reflection_v1alpha =
        surrogate_proto::reflection_builder().build_v1alpha().context("building reflection v1alpha")?;
    let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
    // No server-wide timeout: it would cut Execute and StreamJointStates streams.
    Server::builder()
        .http2_keepalive_interval(Some(DEFAULT_KEEPALIVE_INTERVAL))
        .http2_keepalive_timeout(Some(DEFAULT_KEEPALIVE_TIMEOUT))
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(planner)
        .serve_with_incoming_shutdown(incoming, shutdown)
        .await
        .context("gRPC server failed")
}

/// Binds `config.addr` and serves until Ctrl-C.
pub async fn run(planner: Planner, config: ServerConfig) -> anyhow::Result<()> {
    let sink: Option<Arc<dyn MechanismSink>> = match &config.simulator {
        Some(url) => Some(SimulatorSink::connect_lazy(url).context("simulator endpoint")?),
        None => None,
    };
    let api = simulated_api(planner, sink);
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("cannot listen on {}", config.addr))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    tracing::info!(%addr, "serving");
    println!("surrogate-planner: serving surrogate.v1.PlannerService on {addr}");
    serve_with_listener(listener, api, &config, async {
        let _ = tokio::signal::ctrl_c().await;
    })
    .await
}

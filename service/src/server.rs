//! Server composition: the perception, frame and simulator services with
//! the frame source that feeds them, raised message limits,
//! standard health (`grpc.health.v1`) and reflection (v1 and v1alpha, so
//! grpcurl works without the proto files), a server-side deadline, HTTP/2
//! keepalive, and gRPC-web over HTTP/1.1 for browser clients beside the
//! browser GUI's files at `/` on the same port (same origin, so no CORS).

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use anyhow::Context as _;
use surrogate_compute::{BackendChoice, Engine};
use surrogate_proto::v1::perception_service_server::PerceptionServiceServer;
use tonic::service::Routes;
use tonic::transport::Server;
use tonic::transport::server::TcpIncoming;
use tonic_health::ServingStatus;
use tower::Layer as _;

use std::sync::Arc;

use surrogate_proto::v1::frame_service_server::FrameServiceServer;
use surrogate_proto::v1::session_service_server::SessionServiceServer;
use surrogate_proto::v1::simulator_service_server::SimulatorServiceServer;

use crate::frame_api::FrameApi;
use crate::frames::{DEFAULT_RING_CAPACITY, FrameStore};
use crate::perception::{PerceptionApi, ServiceLimits};
use crate::session::SessionApi;
use crate::simulator_api::SimulatorApi;
use crate::sources::{self, SourceConfig};

/// 64 MiB. Set on purpose: tonic's default decode cap is 4 MiB, and one
/// 640x480 organised cloud is 3.7 MB as xyz float32 and 4.9 MB at 16 bytes
/// per point, so a register request with source and target needs more. Also
/// caps encoding (tonic's default is unlimited), so a response is bounded too.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Server-side deadline of every unary call, and the longest gap between two
/// pushed frames; a shorter client deadline (`grpc-timeout`) wins. tonic
/// answers an expired client deadline with CANCELLED.
pub const DEFAULT_REQUEST_TIMEOUT: Duration = Duration::from_secs(30);

/// HTTP/2 ping interval: finds dead TCP peers within seconds even when idle.
pub const DEFAULT_KEEPALIVE_INTERVAL: Duration = Duration::from_secs(10);

/// How long a ping may go unanswered before the connection is closed
/// (gRPC's default KEEPALIVE_TIMEOUT).
pub const DEFAULT_KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to listen on (used by [`run`]; [`serve_with_listener`] takes a
    /// bound listener).
    pub addr: SocketAddr,
    /// Compute backend to ask the engine for.
    pub backend: BackendChoice,
    /// Decode and encode cap of the perception service, in bytes.
    pub max_message_bytes: usize,
    /// Server-side deadline of every call.
    pub request_timeout: Duration,
    pub http2_keepalive_interval: Duration,
    pub http2_keepalive_timeout: Duration,
    /// Kernel jobs allowed to run at once (each one already uses every core).
    pub max_concurrent_kernels: usize,
    /// What feeds frames to the service.
    pub source: SourceConfig,
    /// Frames kept for GetFrame and tracking.
    pub ring_capacity: usize,
    /// The world model's journal; `None` keeps it in memory only.
    pub session_journal: Option<std::path::PathBuf>,
    /// The planner service the session plans and moves through (e.g.
    /// `http://127.0.0.1:50061`); `None`: the session stops before grasps.
    pub planner: Option<String>,
    /// The built browser GUI (`clients/web/dist`), served at `/`; None or a folder
    /// without index.html serves a page that says how to build it.
    pub gui_dir: Option<std::path::PathBuf>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 50051)),
            backend: BackendChoice::Auto,
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            request_timeout: DEFAULT_REQUEST_TIMEOUT,
            http2_keepalive_interval: DEFAULT_KEEPALIVE_INTERVAL,
            http2_keepalive_timeout: DEFAULT_KEEPALIVE_TIMEOUT,
            max_concurrent_kernels: 2,
            source: SourceConfig::None,
            ring_capacity: DEFAULT_RING_CAPACITY,
            session_journal: None,
            planner: None,
            gui_dir: None,
        }
    }
}

/// Serve on an already bound listener until `shutdown` resolves. The engine
/// is passed in so callers (tests, `run`) decide how it is created; on GPU
/// device loss the engine falls back to the CPU by itself, so health stays
/// SERVING and GetInfo reports the loss.
pub async fn serve_with_listener(
    listener: tokio::net::TcpListener,
    engine: Engine,
    config: ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let limits = ServiceLimits { max_message_bytes: config.max_message_bytes, request_timeout: config.request_timeout };

    // The frame source: started before serving, so a bad replay path or sim
    // setting fails the start-up instead of a later call.
    let source_name = config.source.name();
    let store = Arc::new(FrameStore::new(source_name.clone(), config.ring_capacity));
    let api = PerceptionApi::new(engine, limits, config.max_concurrent_kernels).with_frames(Arc::clone(&store));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut sim_handle = None;
    let source_task = match &config.source {
        SourceConfig::None | SourceConfig::Push => None,
        SourceConfig::Sim(sim_config) => {
            let sim = Arc::new(sources::sim::SimHandle::new(sim_config).context("starting the simulated busy box")?);
            sim_handle = Some(Arc::clone(&sim));
            Some(tokio::spawn(sources::sim::run(sim, Arc::clone(&store), stop_rx)))
        }
        SourceConfig::Replay(replay_config) => {
            let rc = replay_config.clone();
            let replay = tokio::task::spawn_blocking(move || sources::replay::open(&rc))
                .await
                .context("replay start-up task failed")?
                .with_context(|| format!("cannot replay {}", replay_config.path.display()))?;
            Some(tokio::spawn(sources::replay::run(
                Arc::new(replay),
                replay_config.clone(),
                Arc::clone(&store),
                stop_rx,
            )))
        }
    };

    let frames = FrameServiceServer::new(FrameApi::new(
        Arc::clone(&store),
        api.clone(),
        matches!(config.source, SourceConfig::Push),
        stop_tx.subscribe(),
    ))
    .max_decoding_message_size(config.max_message_bytes)
    .max_encoding_message_size(config.max_message_bytes);
    let simulator = SimulatorServiceServer::new(SimulatorApi::new(sim_handle.clone(), source_name));
    let world = match &config.session_journal {
        Some(path) => {
            let (session, torn) = surrogate_session::Session::with_journal(path)
                .with_context(|| format!("opening the session journal {}", path.display()))?;
            if let Some(note) = torn {
                tracing::warn!(journal = %path.display(), "{note}");
            }
            session
        }
        None => surrogate_session::Session::in_memory(),
    };
    let mut session_api = SessionApi::new(world, api.clone(), stop_tx.subscribe()).with_sim(sim_handle.clone());
    if let Some(url) = &config.planner {
        let link = crate::session::RobotLink::connect_lazy(url)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("the planner address {url}"))?;
        session_api = session_api.with_robot(link);
    }
    let session = SessionServiceServer::new(session_api);
    let perception = PerceptionServiceServer::new(api)
        .max_decoding_message_size(config.max_message_bytes)
        .max_encoding_message_size(config.max_message_bytes);

    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<PerceptionServiceServer<PerceptionApi>>().await;
    health_reporter.set_serving::<FrameServiceServer<FrameApi>>().await;
    health_reporter.set_serving::<SimulatorServiceServer<SimulatorApi>>().await;
    health_reporter.set_serving::<SessionServiceServer<SessionApi>>().await;
    health_reporter.set_service_status("", ServingStatus::Serving).await;

    let reflection_v1 = surrogate_proto::reflection_builder().build_v1().context("building reflection v1")?;
    let reflection_v1alpha =
        surrogate_proto::reflection_builder().build_v1alpha().context("building reflection v1alpha")?;

    // gRPC-web wraps each gRPC service, not the server: a server-wide layer answers every
    // plain HTTP/1.1 request (the GUI's page) with 400.
    let web = tonic_web::GrpcWebLayer::new();
    let grpc = Routes::new(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(web.layer(perception))
        .add_service(web.layer(frames))
        .add_service(web.layer(simulator))
        .add_service(web.layer(session));
    let app = grpc.into_axum_router().fallback_service(gui_files(config.gui_dir.as_deref()));

    let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
    let served = Server::builder()
        .accept_http1(true)
        .http2_keepalive_interval(Some(config.http2_keepalive_interval))
        .http2_keepalive_timeout(Some(config.http2_keepalive_timeout))
        .add_routes(Routes::from(app))
        .serve_with_incoming_shutdown(incoming, async {
            shutdown.await;
            let _ = stop_tx.send(true);
        })
        .await
        .context("gRPC server failed");
    if let Some(task) = source_task {
        let _ = task.await;
    }
    served
}

/// Create the engine, bind `config.addr`, log what serves, and serve until
/// Ctrl-C or SIGTERM. Fails (so the binary exits non-zero) when the requested
/// backend is unavailable, e.g. `--backend gpu` without a GPU.
pub async fn run(config: ServerConfig) -> anyhow::Result<()> {
    let choice = config.backend;
    // Adapter discovery blocks: keep it off the async workers.
    let engine = tokio::task::spawn_blocking(move || Engine::new(choice))
        .await
        .context("engine start-up task failed")?
        .with_context(|| format!("cannot start the compute engine with backend {choice:?}"))?;
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("cannot listen on {}", config.addr))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    let status = engine.status();
    tracing::info!(%addr, backend = %status.active.kind, adapter = %status.active.adapter_name, "serving");
    println!(
        "surrogate: serving {} on {addr}; frame source {}; backend {} ({}, {}, device type {}){}",
        surrogate_proto::PERCEPTION_SERVICE_NAME,
        config.source.name(),
        status.active.kind,
        status.active.adapter_name,
        status.active.driver,
        status.active.device_type,
        status.no_gpu_reason.map(|r| format!("; no GPU: {r}")).unwrap_or_default(),
    );
    match config.gui_dir.as_deref().filter(|d| d.join("index.html").is_file()) {
        Some(d) => println!("surrogate: GUI at http://{addr}/ (from {})", d.display()),
        None => println!("surrogate: GUI not built (bash clients/web/build.sh); http://{addr}/ says so"),
    }
    serve_with_listener(listener, engine, config, shutdown_signal()).await
}

/// Resolves on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::warn!("cannot listen for Ctrl-C: {e}");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::warn!("cannot listen for SIGTERM: {e}");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
    tracing::info!("shutting down");
}

/// What answers every path that is not a gRPC method: the built GUI, or a page that says how
/// to build it.
fn gui_files(dir: Option<&std::path::Path>) -> axum::routing::MethodRouter {
    match dir.filter(|d| d.join("index.html").is_file()) {
        Some(d) => axum::routing::get_service(tower_http::services::ServeDir::new(d)),
        None => {
            let why = match dir {
                Some(d) => format!("no index.html in {}", d.display()),
                None => "no GUI folder given (--gui-dir)".to_string(),
            };
            axum::routing::get(move || async move {
                (
                    axum::http::StatusCode::NOT_FOUND,
                    axum::response::Html(format!(
                        "<!doctype html><title>Surrogate</title><h1>The GUI is not built</h1>\
                         <p>{why}. Build it with <code>bash clients/web/build.sh</code> \
                         (or run <code>bash scripts/setup</code>) and start \
                         <code>surrogate serve --gui-dir clients/web/dist</code>.</p>"
                    )),
                )
            })
        }
    }
}

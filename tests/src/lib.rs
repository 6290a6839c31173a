//! Helpers for the end-to-end tests: start a real server on `127.0.0.1:0`
//! (bound listener + `serve_with_listener` in a task, stopped by a oneshot),
//! connect the generated client with the server's message cap, and load
//! PCL's test clouds from `tests/data/clouds/`.

use std::net::SocketAddr;
use std::time::Duration;

use anyhow::Context as _;
use surrogate_compute::{BackendChoice, CloudPoint, ComputeError, Engine};
use surrogate_proto::convert;
use surrogate_proto::v1::PointCloud2;
use surrogate_proto::v1::frame_service_client::FrameServiceClient;
use surrogate_proto::v1::perception_service_client::PerceptionServiceClient;
use surrogate_proto::v1::simulator_service_client::SimulatorServiceClient;
use surrogate_service::server::{ServerConfig, serve_with_listener};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::transport::Channel;
use tonic_health::pb::health_client::HealthClient;

/// Where the PCD test clouds live (PCL's test clouds; provenance in `data/clouds/README.md`).
pub const CLOUDS_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/clouds/");

/// Deadline the tests put on every call: generous for lavapipe and debug
/// builds, but a hung server still fails the test instead of blocking it.
pub const CALL_TIMEOUT: Duration = Duration::from_secs(120);

/// Wrap a message in a request with [`CALL_TIMEOUT`] as its deadline.
pub fn request<T>(msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.set_timeout(CALL_TIMEOUT);
    r
}

/// A server running in a tokio task; shut down on [`TestServer::stop`] or drop.
#[derive(Debug)]
pub struct TestServer {
    pub addr: SocketAddr,
    pub channel: Channel,
    pub config: ServerConfig,
    shutdown: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<anyhow::Result<()>>>,
}

impl TestServer {
    /// Serve `engine` with `config` (its `addr` is ignored: the listener binds
    /// an ephemeral loopback port).
    pub async fn start(engine: Engine, config: ServerConfig) -> anyhow::Result<Self> {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        Self::start_on(listener, engine, config).await
    }

    /// Serve on a listener the caller bound (e.g. the port of a server it stopped, to
    /// restart "the same" service).
    pub async fn start_on(
        listener: tokio::net::TcpListener,
        engine: Engine,
        config: ServerConfig,
    ) -> anyhow::Result<Self> {
        let addr = listener.local_addr()?;
        let (tx, rx) = oneshot::channel::<()>();
        let cfg = config.clone();
        let task = tokio::spawn(async move {
            serve_with_listener(listener, engine, cfg, async {
                // A dropped sender also means "stop".
                let _ = rx.await;
            })
            .await
        });
        // The listener is already bound, so the connection succeeds at once.
        let channel = Channel::from_shared(format!("http://{addr}"))?
            .connect_timeout(Duration::from_secs(10))
            .connect()
            .await
            .with_context(|| format!("connecting to the test server at {addr}"))?;
        Ok(Self { addr, channel, config, shutdown: Some(tx), task: Some(task) })
    }

    /// Serve the given backend with the default configuration.
    pub async fn with_backend(choice: BackendChoice) -> anyhow::Result<Self> {
        let engine = engine(choice).await?.with_context(|| format!("creating a {choice:?} engine"))?;
        Self::start(engine, ServerConfig::default()).await
    }

    /// Serve the given backend with `config` (e.g. a frame source).
    pub async fn with_config(choice: BackendChoice, config: ServerConfig) -> anyhow::Result<Self> {
        let engine = engine(choice).await?.with_context(|| format!("creating a {choice:?} engine"))?;
        Self::start(engine, config).await
    }

    /// The frame service client, with the server's message cap.
    pub fn frames(&self) -> FrameServiceClient<Channel> {
        FrameServiceClient::new(self.channel.clone())
            .max_decoding_message_size(self.config.max_message_bytes)
            .max_encoding_message_size(usize::MAX)
    }

    /// The simulator service client.
    pub fn simulator(&self) -> SimulatorServiceClient<Channel> {
        SimulatorServiceClient::new(self.channel.clone())
    }

    /// The session (world model) service client.
    pub fn session(&self) -> surrogate_proto::v1::session_service_client::SessionServiceClient<Channel> {
        surrogate_proto::v1::session_service_client::SessionServiceClient::new(self.channel.clone())
    }

    /// The generated client, with the server's message cap for decoding and
    /// encoding.
    pub fn client(&self) -> PerceptionServiceClient<Channel> {
        PerceptionServiceClient::new(self.channel.clone())
            .max_decoding_message_size(self.config.max_message_bytes)
            .max_encoding_message_size(usize::MAX)
    }

    pub fn health(&self) -> HealthClient<Channel> {
        HealthClient::new(self.channel.clone())
    }

    /// Stop the server and return its result.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        match self.task.take() {
            Some(t) => t.await.context("server task")?,
            None => Ok(()),
        }
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
    }
}

/// Create an engine off the async workers (GPU adapter discovery blocks).
pub async fn engine(choice: BackendChoice) -> anyhow::Result<Result<Engine, ComputeError>> {
    Ok(tokio::task::spawn_blocking(move || Engine::new(choice)).await?)
}

/// `true` when `SURROGATE_REQUIRE_GPU=1`: a missing GPU then fails the tests.
pub fn gpu_required() -> bool {
    std::env::var("SURROGATE_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// A server on the requested backend, or `None` (after printing "skipping
/// GPU: <reason>") when the GPU backend has no adapter and the GPU is not
/// required. Any other failure is an error.
pub async fn server_or_skip(choice: BackendChoice) -> anyhow::Result<Option<TestServer>> {
    match engine(choice).await? {
        Ok(e) => Ok(Some(TestServer::start(e, ServerConfig::default()).await?)),
        Err(ComputeError::GpuUnavailable(reason)) if choice == BackendChoice::Gpu && !gpu_required() => {
            println!("skipping GPU: {reason}");
            Ok(None)
        }
        Err(ComputeError::GpuUnavailable(reason)) if choice == BackendChoice::Gpu => {
            anyhow::bail!("SURROGATE_REQUIRE_GPU=1 but there is no GPU: {reason}")
        }
        Err(e) => Err(e.into()),
    }
}

/// A test cloud's size and points (NaN kept, grid preserved).
#[derive(Debug, Clone)]
pub struct TestCloud {
    pub width: u32,
    pub height: u32,
    pub points: Vec<CloudPoint>,
    pub normals: Option<Vec<CloudPoint>>,
}

impl TestCloud {
    /// As an xyz float32 `PointCloud2` (normals left out).
    pub fn msg(&self) -> PointCloud2 {
        convert::encode_points(self.width, self.height, &self.points, "sensor", None)
    }
}

/// Load `tests/data/clouds/<name>`.
pub fn load_cloud(name: &str) -> anyhow::Result<TestCloud> {
    let path = format!("{CLOUDS_DIR}{name}");
    let pcd = surrogate_formats::read_pcd(&path).with_context(|| format!("reading {path}"))?;
    Ok(TestCloud {
        width: pcd.width(),
        height: pcd.height(),
        points: pcd.xyz().with_context(|| format!("xyz of {path}"))?,
        normals: pcd.normals().with_context(|| format!("normals of {path}"))?,
    })
}

/// Load a test cloud straight into a `PointCloud2`.
pub fn cloud_msg(name: &str) -> anyhow::Result<PointCloud2> {
    Ok(load_cloud(name)?.msg())
}

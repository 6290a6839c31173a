//! The perception side of the service: the API core ([`PerceptionApi`]: the engine, the frame
//! store, the selections and the blocking pool), its gRPC handlers ([`grpc`]), and the work on a
//! selection in domain types: segments ([`segments`]), joint models ([`joints`]), tracking
//! ([`tracking`]) and the grasp region's geometry ([`grasp_region`]). The session driver calls
//! these methods directly; only [`grpc`] sees wire types.

pub mod grasp_region;
pub mod grpc;
pub mod joints;
pub mod segments;
pub mod selections;
pub mod tracking;

use std::sync::Arc;
use std::time::Duration;

use surrogate_compute::Engine;
use tokio::sync::Semaphore;

use crate::error::ServiceError;
use crate::frames::FrameStore;
pub use selections::{MAX_SELECTIONS, SelectionSession, Sessions};

/// Defaults for proto3 zero values, as documented in perception_service.proto.
pub mod defaults {
    pub const MAX_ITERATIONS: u32 = 50;
    pub const MAX_CORRESPONDENCE_DISTANCE_M: f32 = 0.05;
    pub const TRANSLATION_EPSILON_M: f64 = 1e-4;
    pub const ROTATION_EPSILON_RAD: f64 = 1e-4;
    pub const DISTANCE_THRESHOLD_M: f32 = 0.01;
    pub const MAX_PLANES: u32 = 1;
    /// k of the k-nearest-neighbour normals estimated for unorganised targets.
    pub const NORMAL_K: usize = 20;
}

/// Limits the service reports in GetInfo; the server enforces the message
/// size and timeout, the engine the rest.
#[derive(Debug, Clone, Copy)]
pub struct ServiceLimits {
    pub max_message_bytes: usize,
    pub request_timeout: Duration,
}

/// The service implementation; cheap to clone.
#[derive(Debug, Clone)]
pub struct PerceptionApi {
    engine: Engine,
    limits: ServiceLimits,
    /// Where Select takes its frames from (None: stateless calls only).
    frames: Option<Arc<FrameStore>>,
    /// The supervisors' selections.
    sessions: Arc<Sessions>,
    /// Bounds the kernel jobs running at once. A job whose client gave up
    /// keeps its permit until it finishes (blocking work cannot be cancelled),
    /// so abandoned requests cannot pile up unboundedly.
    permits: Arc<Semaphore>,
}

impl PerceptionApi {
    pub fn new(engine: Engine, limits: ServiceLimits, max_concurrent_kernels: usize) -> Self {
        Self {
            engine,
            limits,
            frames: None,
            sessions: Arc::new(Sessions::default()),
            permits: Arc::new(Semaphore::new(max_concurrent_kernels.max(1))),
        }
    }

    /// Take frames for selections and tracking from `store`.
    pub fn with_frames(mut self, store: Arc<FrameStore>) -> Self {
        self.frames = Some(store);
        self
    }

    pub(crate) fn frames(&self) -> Result<&Arc<FrameStore>, ServiceError> {
        self.frames.as_ref().ok_or_else(|| ServiceError::FailedPrecondition("the service has no frame source".into()))
    }

    pub(crate) fn sessions(&self) -> &Arc<Sessions> {
        &self.sessions
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    pub fn limits(&self) -> ServiceLimits {
        self.limits
    }

    /// Run `f` with a clone of the engine on the blocking pool, within the
    /// server's deadline. The deadline is enforced here rather than by the
    /// server for every route, because streaming calls (PushFrames) stay
    /// open far longer than any one request; a shorter client deadline
    /// (`grpc-timeout`) still applies to every call.
    pub(crate) async fn blocking<T, F>(&self, f: F) -> Result<T, ServiceError>
    where
        T: Send + 'static,
        F: FnOnce(Engine) -> Result<T, ServiceError> + Send + 'static,
    {
        let deadline = self.limits.request_timeout;
        let run = async {
            let permit =
                Arc::clone(&self.permits).acquire_owned().await.map_err(|e| ServiceError::Task(e.to_string()))?;
            let engine = self.engine.clone();
            let joined = tokio::task::spawn_blocking(move || {
                let _permit = permit;
                f(engine)
            })
            .await;
            match joined {
                Ok(r) => r,
                Err(e) if e.is_panic() => Err(ServiceError::Task("a kernel panicked".into())),
                Err(e) => Err(ServiceError::Task(e.to_string())),
            }
        };
        match tokio::time::timeout(deadline, run).await {
            Ok(r) => r,
            Err(_) => Err(ServiceError::DeadlineExceeded(format!(
                "the server's deadline of {} ms passed",
                deadline.as_millis()
            ))),
        }
    }
}

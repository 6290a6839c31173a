//! `surrogate.v1.PerceptionService` over the compute engine. Each handler
//! validates its request at the edge (`surrogate_proto::convert`), then runs
//! decoding and kernels on the blocking pool: kernel calls block (the GPU
//! backend waits on the device) and must never run on a tokio worker.

use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use surrogate_compute::icp::{Association, IcpMethod as CIcpMethod, IcpParams, IcpTarget, StopReason};
use surrogate_compute::normals::{NormalParams, normals_knn};
use surrogate_compute::ransac::{self, RansacParams};
use surrogate_compute::{BackendChoice as CChoice, BackendKind as CKind, Engine, Kernels, Point3};
use surrogate_proto::convert::{self, MAX_POINTS};
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::perception_service_server::PerceptionService;
use surrogate_proto::v1::{
    BackendChoice, BackendKind, DetectedPlane, DownsampleRequest, DownsampleResponse, FitJointModelRequest,
    FitJointModelResponse, FitPlanesRequest, FitPlanesResponse, GetInfoRequest, GetInfoResponse, IcpAssociation,
    IcpMethod, IcpStopReason, Limits, RegisterCloudsRequest, RegisterCloudsResponse, SelectRequest, SelectResponse,
    StepSuggestionRequest, StepSuggestionResponse, SuggestSegmentsRequest, SuggestSegmentsResponse,
    TrackSegmentRequest, UnprojectDepthRequest, UnprojectDepthResponse,
};
use tokio::sync::Semaphore;
use tonic::{Request, Response, Status};

use crate::affordance::{self, Sessions};
use crate::error::ServiceError;
use crate::frames::FrameStore;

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
    pub(crate) async fn blocking<T, F>(&self, f: F) -> Result<T, Status>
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
                Ok(r) => r.map_err(Status::from),
                Err(e) if e.is_panic() => Err(ServiceError::Task("a kernel panicked".into()).into()),
                Err(e) => Err(ServiceError::Task(e.to_string()).into()),
            }
        };
        match tokio::time::timeout(deadline, run).await {
            Ok(r) => r,
            Err(_) => Err(ServiceError::DeadlineExceeded(format!(
                "the server's deadline of {} ms passed",
                deadline.as_millis()
            ))
            .into()),
        }
    }
}

fn elapsed_ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Renames the engine's generic field names to the request's.
const CLOUD_RENAMES: &[(&str, &str)] = &[("points", "cloud")];

#[tonic::async_trait]
impl PerceptionService for PerceptionApi {
    async fn get_info(&self, _req: Request<GetInfoRequest>) -> Result<Response<GetInfoResponse>, Status> {
        let s = self.engine.status();
        let kind = match s.active.kind {
            CKind::Cpu => BackendKind::Cpu,
            CKind::Gpu => BackendKind::Gpu,
        };
        let requested = match s.choice {
            CChoice::Auto => BackendChoice::Auto,
            CChoice::Cpu => BackendChoice::Cpu,
            CChoice::Gpu => BackendChoice::Gpu,
        };
        Ok(Response::new(GetInfoResponse {
            kind: kind as i32,
            adapter_name: s.active.adapter_name,
            driver: s.active.driver,
            device_type: s.active.device_type,
            requested: requested as i32,
            no_gpu_reason: s.no_gpu_reason.unwrap_or_default(),
            gpu_lost_reason: s.gpu_lost_reason.unwrap_or_default(),
            service_version: env!("CARGO_PKG_VERSION").into(),
            limits: Some(Limits {
                max_message_bytes: self.limits.max_message_bytes as u64,
                max_points: MAX_POINTS,
                max_hypotheses: ransac::MAX_HYPOTHESES,
                max_planes: 64,
                max_icp_iterations: 1000,
                request_timeout_ms: self.limits.request_timeout.as_millis() as u64,
            }),
        }))
    }

    async fn unproject_depth(
        &self,
        req: Request<UnprojectDepthRequest>,
    ) -> Result<Response<UnprojectDepthResponse>, Status> {
        let req = req.into_inner();
        self.blocking(move |engine| {
            let t0 = Instant::now();
            let img = req.depth.as_ref().ok_or_else(|| ServiceError::missing("depth"))?;
            let info = req.camera_info.as_ref().ok_or_else(|| ServiceError::missing("camera_info"))?;
            let depth = convert::decode_depth(img, "depth")?;
            let k = convert::decode_intrinsics(info, "camera_info")?;
            let cloud = engine.unproject(&depth, &k)?;
            let valid = cloud.points.iter().filter(|p| surrogate_compute::types::is_finite(p)).count();
            Ok(UnprojectDepthResponse {
                cloud: Some(convert::encode_cloud(&cloud, &img.frame_id, img.timestamp)),
                valid_points: valid as u64,
                elapsed_ms: elapsed_ms(t0),
            })
        })
        .await
        .map(Response::new)
    }

    async fn downsample(&self, req: Request<DownsampleRequest>) -> Result<Response<DownsampleResponse>, Status> {
        let req = req.into_inner();
        self.blocking(move |engine| {
            let t0 = Instant::now();
            let msg = req.cloud.as_ref().ok_or_else(|| ServiceError::missing("cloud"))?;
            let method = req.method.ok_or_else(|| ServiceError::invalid("method", "set voxel_grid or stride"))?;
            let cloud = convert::decode_cloud(msg, "cloud")?.cloud;
            let out = match method {
                Method::VoxelGrid(v) => {
                    let pts = engine.voxel_downsample(&cloud.points, v.leaf_size_m).map_err(|e| {
                        ServiceError::from_compute_renamed(
                            e,
                            &[("leaf_size_m", "voxel_grid.leaf_size_m"), ("points", "cloud")],
                        )
                    })?;
                    convert::encode_unorganized(&pts, &msg.frame_id, msg.timestamp)
                }
                Method::Stride(s) => {
                    let c = engine
                        .stride_downsample(&cloud, s.factor)
                        .map_err(|e| ServiceError::from_compute_renamed(e, &[("factor", "stride.factor")]))?;
                    convert::encode_cloud(&c, &msg.frame_id, msg.timestamp)
                }
            };
            Ok(DownsampleResponse { cloud: Some(out), elapsed_ms: elapsed_ms(t0) })
        })
        .await
        .map(Response::new)
    }

    async fn register_clouds(
        &self,
        req: Request<RegisterCloudsRequest>,
    ) -> Result<Response<RegisterCloudsResponse>, Status> {
        let req = req.into_inner();
        self.blocking(move |engine| register(&engine, &req)).await.map(Response::new)
    }

    async fn fit_planes(&self, req: Request<FitPlanesRequest>) -> Result<Response<FitPlanesResponse>, Status> {
        let req = req.into_inner();
        self.blocking(move |engine| {
            let t0 = Instant::now();
            let msg = req.cloud.as_ref().ok_or_else(|| ServiceError::missing("cloud"))?;
            let cloud = convert::decode_cloud(msg, "cloud")?.cloud;
            let params = RansacParams {
                distance_threshold_m: nonzero_or(req.distance_threshold_m, defaults::DISTANCE_THRESHOLD_M),
                hypotheses: req.hypotheses,
                seed: req.seed,
            };
            let max_planes = if req.max_planes == 0 { defaults::MAX_PLANES } else { req.max_planes };
            let fits = ransac::fit_planes(&engine, &cloud.points, &params, max_planes, req.min_inliers)
                .map_err(|e| ServiceError::from_compute_renamed(e, CLOUD_RENAMES))?;
            let planes = fits
                .into_iter()
                .map(|f| DetectedPlane {
                    a: f.plane.normal[0],
                    b: f.plane.normal[1],
                    c: f.plane.normal[2],
                    d: f.plane.d,
                    inlier_count: f.inliers.len() as u32,
                    inlier_indices: f.inliers,
                    hypothesis_inliers: f.hypothesis_inliers,
                    hypotheses_scored: f.hypotheses_scored,
                })
                .collect();
            Ok(FitPlanesResponse { planes, elapsed_ms: elapsed_ms(t0) })
        })
        .await
        .map(Response::new)
    }

    async fn select(&self, req: Request<SelectRequest>) -> Result<Response<SelectResponse>, Status> {
        affordance::select(self, req.into_inner()).await.map(Response::new)
    }

    async fn suggest_segments(
        &self,
        req: Request<SuggestSegmentsRequest>,
    ) -> Result<Response<SuggestSegmentsResponse>, Status> {
        affordance::suggest_segments(self, req.into_inner()).await.map(Response::new)
    }

    async fn step_suggestion(
        &self,
        req: Request<StepSuggestionRequest>,
    ) -> Result<Response<StepSuggestionResponse>, Status> {
        affordance::step_suggestion(self, req.into_inner()).map(Response::new).map_err(Status::from)
    }

    async fn fit_joint_model(
        &self,
        req: Request<FitJointModelRequest>,
    ) -> Result<Response<FitJointModelResponse>, Status> {
        affordance::fit_joint_model(self, req.into_inner()).await.map(Response::new)
    }

    type TrackSegmentStream = affordance::TrackStream;

    async fn track_segment(
        &self,
        req: Request<TrackSegmentRequest>,
    ) -> Result<Response<Self::TrackSegmentStream>, Status> {
        affordance::track_segment(self, req.into_inner()).await.map(Response::new)
    }
}

/// 0 (proto3's "unset") means the documented default. -0.0 counts as 0; NaN
/// does not, so the engine rejects it.
fn nonzero_or<T: PartialEq + Default>(v: T, default: T) -> T {
    if v == T::default() { default } else { v }
}

fn register(engine: &Engine, req: &RegisterCloudsRequest) -> Result<RegisterCloudsResponse, ServiceError> {
    let t0 = Instant::now();
    let src_msg = req.source.as_ref().ok_or_else(|| ServiceError::missing("source"))?;
    let tgt_msg = req.target.as_ref().ok_or_else(|| ServiceError::missing("target"))?;
    let method = match IcpMethod::try_from(req.method) {
        Ok(IcpMethod::Unspecified | IcpMethod::PointToPoint) => CIcpMethod::PointToPoint,
        Ok(IcpMethod::PointToPlane) => CIcpMethod::PointToPlane,
        Err(_) => {
            return Err(ServiceError::invalid("method", format!("unknown value {}", req.method)));
        }
    };
    let association = match IcpAssociation::try_from(req.association) {
        Ok(IcpAssociation::Unspecified | IcpAssociation::NearestNeighbor) => Association::NearestNeighbor,
        Ok(IcpAssociation::Projective) => {
            let info = req.target_camera_info.as_ref().ok_or_else(|| {
                ServiceError::invalid(
                    "target_camera_info",
                    "is required for PROJECTIVE association (the target's pixel grid intrinsics)",
                )
            })?;
            Association::Projective(convert::decode_intrinsics(info, "target_camera_info")?)
        }
        Err(_) => {
            return Err(ServiceError::invalid("association", format!("unknown value {}", req.association)));
        }
    };
    let initial = match &req.initial_target_from_source {
        Some(t) => convert::decode_transform(t, "initial_target_from_source")?,
        None => Isometry3::identity(),
    };
    let params = IcpParams {
        method,
        max_iterations: nonzero_or(req.max_iterations, defaults::MAX_ITERATIONS),
        max_correspondence_distance_m: nonzero_or(
            req.max_correspondence_distance_m,
            defaults::MAX_CORRESPONDENCE_DISTANCE_M,
        ),
        translation_epsilon_m: nonzero_or(req.translation_epsilon_m, defaults::TRANSLATION_EPSILON_M),
        rotation_epsilon_rad: nonzero_or(req.rotation_epsilon_rad, defaults::ROTATION_EPSILON_RAD),
        relative_rmse_epsilon: req.relative_rmse_epsilon,
        initial_target_from_source: initial,
        ..IcpParams::default()
    };
    let source = convert::decode_cloud(src_msg, "source")?;
    let target = convert::decode_cloud(tgt_msg, "target")?;

    // Point-to-plane needs target normals: the message's own, else estimated
    // here (window normals on the pixel grid, or k-NN for unorganised clouds),
    // both oriented towards the sensor at the origin.
    let mut estimated = false;
    let normals: Option<Vec<Point3>> = match (method, target.normals) {
        (CIcpMethod::PointToPlane, None) => {
            estimated = true;
            let n = if target.cloud.is_organized() {
                engine.normals_organized(&target.cloud, &NormalParams::default())
            } else {
                normals_knn(&target.cloud.points, defaults::NORMAL_K, [0.0; 3])
            };
            Some(n.map_err(|e| ServiceError::from_compute_renamed(e, &[("points", "target"), ("cloud", "target")]))?)
        }
        (_, n) => n,
    };
    let icp_target = IcpTarget { cloud: &target.cloud, normals: normals.as_deref(), association };
    let r = engine
        .icp(&source.cloud.points, &icp_target, &params)
        .map_err(|e| ServiceError::from_compute_renamed(e, &[("camera_info", "target_camera_info")]))?;
    let stop_reason = match r.stop_reason {
        StopReason::Converged => IcpStopReason::Converged,
        StopReason::MaxIterations => IcpStopReason::MaxIterations,
        StopReason::TooFewCorrespondences => IcpStopReason::TooFewCorrespondences,
    };
    Ok(RegisterCloudsResponse {
        target_from_source: Some(convert::encode_transform(&r.target_from_source)),
        target_from_source_matrix: convert::matrix_row_major(&r.target_from_source),
        iterations: r.iterations,
        converged: r.converged(),
        stop_reason: stop_reason as i32,
        fitness: r.fitness,
        inlier_rmse_m: r.inlier_rmse_m,
        correspondences: r.correspondences,
        target_normals_estimated: estimated,
        elapsed_ms: elapsed_ms(t0),
    })
}

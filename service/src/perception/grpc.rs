//! `surrogate.v1.PerceptionService`'s handlers. Each validates its request at the edge
//! (`surrogate_proto::convert`, [`crate::wire::perception`]), then runs decoding and kernels on
//! the blocking pool: kernel calls block (the GPU backend waits on the device) and must never
//! run on a tokio worker.

use std::pin::Pin;
use std::time::Instant;

use nalgebra::Isometry3;
use surrogate_compute::icp::{Association, IcpMethod as CIcpMethod, IcpParams, IcpTarget, StopReason};
use surrogate_compute::normals::{NormalParams, normals_knn};
use surrogate_compute::ransac::{self, RansacParams};
use surrogate_compute::{BackendChoice as CChoice, BackendKind as CKind, CloudPoint, Engine, Kernels};
use surrogate_proto::convert::{self, MAX_POINTS};
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::perception_service_server::PerceptionService;
use surrogate_proto::v1::{
    BackendChoice, BackendKind, DetectedPlane, DownsampleRequest, DownsampleResponse, FitJointModelRequest,
    FitJointModelResponse, FitPlanesRequest, FitPlanesResponse, GetInfoRequest, GetInfoResponse, IcpAssociation,
    IcpMethod, IcpStopReason, Limits, RegisterCloudsRequest, RegisterCloudsResponse, SelectRequest, SelectResponse,
    StepSuggestionRequest, StepSuggestionResponse, SuggestSegmentsRequest, SuggestSegmentsResponse,
    TrackSegmentRequest, TrackUpdate, UnprojectDepthRequest, UnprojectDepthResponse,
};
use tokio_stream::{Stream, StreamExt as _};
use tonic::{Request, Response, Status};

use super::{PerceptionApi, defaults};
use crate::error::ServiceError;
use crate::wire::perception as pw;

pub type TrackStream = Pin<Box<dyn Stream<Item = Result<TrackUpdate, Status>> + Send>>;

fn elapsed_ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Renames the engine's generic field names to the request's.
const CLOUD_RENAMES: &[(&str, &str)] = &[("points", "cloud")];

#[tonic::async_trait]
impl PerceptionService for PerceptionApi {
    async fn get_info(&self, _req: Request<GetInfoRequest>) -> Result<Response<GetInfoResponse>, Status> {
        let s = self.engine().status();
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
                max_message_bytes: self.limits().max_message_bytes as u64,
                max_points: MAX_POINTS,
                max_hypotheses: ransac::MAX_HYPOTHESES,
                max_planes: 64,
                max_icp_iterations: 1000,
                request_timeout_ms: self.limits().request_timeout.as_millis() as u64,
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
        .map_err(Status::from)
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
        .map_err(Status::from)
    }

    async fn register_clouds(
        &self,
        req: Request<RegisterCloudsRequest>,
    ) -> Result<Response<RegisterCloudsResponse>, Status> {
        let req = req.into_inner();
        self.blocking(move |engine| register(&engine, &req)).await.map(Response::new).map_err(Status::from)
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
        .map_err(Status::from)
    }

    async fn select(&self, req: Request<SelectRequest>) -> Result<Response<SelectResponse>, Status> {
        let req = req.into_inner();
        let op = pw::decode_select_op(req.op)?;
        let rect = pw::decode_rect(req.rect.as_ref(), op, "rect")?;
        let view = req.view.as_ref().map(pw::decode_select_view).transpose()?;
        let outcome = PerceptionApi::select(self, req.selection_id, req.frame_id, op, rect, view).await?;
        Ok(Response::new(pw::encode_select(&outcome)))
    }

    async fn suggest_segments(
        &self,
        req: Request<SuggestSegmentsRequest>,
    ) -> Result<Response<SuggestSegmentsResponse>, Status> {
        let req = req.into_inner();
        let outcome = PerceptionApi::suggest_segments(self, req.selection_id, pw::decode_suggest_params(&req)).await?;
        Ok(Response::new(pw::encode_suggestions(&outcome)))
    }

    async fn step_suggestion(
        &self,
        req: Request<StepSuggestionRequest>,
    ) -> Result<Response<StepSuggestionResponse>, Status> {
        let req = req.into_inner();
        let outcome = PerceptionApi::step_suggestion(self, req.selection_id, req.step)?;
        Ok(Response::new(pw::encode_step(&outcome)))
    }

    async fn fit_joint_model(
        &self,
        req: Request<FitJointModelRequest>,
    ) -> Result<Response<FitJointModelResponse>, Status> {
        let req = req.into_inner();
        // A missing selection is said before a bad field, as it always was.
        self.sessions().get(req.selection_id)?;
        let method = pw::decode_circle_method(req.circle_method)?;
        let outcome = PerceptionApi::fit_joint_model(self, req.selection_id, req.use_selection, method).await?;
        Ok(Response::new(pw::encode_fit(&outcome)))
    }

    type TrackSegmentStream = TrackStream;

    async fn track_segment(
        &self,
        req: Request<TrackSegmentRequest>,
    ) -> Result<Response<Self::TrackSegmentStream>, Status> {
        let req = req.into_inner();
        // A missing selection is said before a bad field, as it always was.
        self.sessions().get(req.selection_id)?;
        let track = pw::decode_track_request(&req)?;
        let events = PerceptionApi::track_segment(self, track).await?;
        let updates = events.map(|e| e.map(|e| pw::encode_track_event(&e)).map_err(Status::from));
        Ok(Response::new(Box::pin(updates)))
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
    let normals: Option<Vec<CloudPoint>> = match (method, target.normals) {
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

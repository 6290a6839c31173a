//! `surrogate.v1.FrameService`: robot push in, frames out, frames by id.

use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use surrogate_compute::Kernels;
use surrogate_proto::convert::ConversionError;
use surrogate_proto::v1::frame_service_server::FrameService;
use surrogate_proto::v1::frame_view::Downsample;
use surrogate_proto::v1::{
    FrameContent, FrameView, GetFrameRequest, GetFrameResponse, GetFrameSourceRequest, GetFrameSourceResponse,
    PushFramesRequest, PushFramesResponse, RgbdFrame, StreamFramesRequest, StreamFramesResponse,
};
use tokio::sync::{broadcast, mpsc, watch};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::error::ServiceError;
use crate::frames::{Frame, FrameStore, Payload};
use crate::perception::PerceptionApi;
use crate::wire::frames as wire;

/// Messages a StreamFrames client may have in flight before the producer
/// waits (and then skips frames): two, so encoding overlaps sending.
const STREAM_BUFFER: usize = 2;

/// The service implementation; cheap to clone.
#[derive(Debug, Clone)]
pub struct FrameApi {
    store: Arc<FrameStore>,
    perception: PerceptionApi,
    push_enabled: bool,
    /// Longest gap between two pushed frames.
    push_idle_timeout: Duration,
    /// Turns true when the server shuts down: open streams end.
    stop: watch::Receiver<bool>,
}

impl FrameApi {
    pub fn new(
        store: Arc<FrameStore>,
        perception: PerceptionApi,
        push_enabled: bool,
        stop: watch::Receiver<bool>,
    ) -> Self {
        let push_idle_timeout = perception.limits().request_timeout;
        Self { store, perception, push_enabled, push_idle_timeout, stop }
    }

    pub fn store(&self) -> &Arc<FrameStore> {
        &self.store
    }
}

/// A validated view request.
#[derive(Debug, Clone)]
struct View {
    msg: FrameView,
    content: FrameContent,
}

fn validate_view(view: Option<FrameView>, name: &str) -> Result<View, ServiceError> {
    let msg = view.unwrap_or_default();
    let content = FrameContent::try_from(msg.content)
        .map_err(|_| ServiceError::invalid(format!("{name}.content"), format!("unknown value {}", msg.content)))?;
    let content = if content == FrameContent::Unspecified { FrameContent::Images } else { content };
    match &msg.downsample {
        Some(_) if content != FrameContent::Cloud => {
            return Err(ServiceError::invalid(
                format!("{name}.downsample"),
                "downsampling applies to the CLOUD content only",
            ));
        }
        Some(Downsample::VoxelGrid(v)) => surrogate_compute::voxel::validate_leaf(v.leaf_size_m)
            .map_err(|e| ServiceError::from_compute_renamed(e, &[("leaf_size_m", "view.voxel_grid.leaf_size_m")]))?,
        Some(Downsample::Stride(s)) if !(1..=64).contains(&s.factor) => {
            return Err(ServiceError::invalid(
                format!("{name}.stride.factor"),
                format!("{} must be in [1, 64]", s.factor),
            ));
        }
        _ => {}
    }
    Ok(View { msg, content })
}

impl FrameApi {
    /// The frame as the view asks; CLOUD views run on the compute engine.
    /// Returns the message and the backend that computed it.
    async fn render_view(&self, frame: Arc<Frame>, view: &View) -> Result<(RgbdFrame, String), Status> {
        if view.content != FrameContent::Cloud
            || matches!(frame.payload, Payload::Cloud { .. }) && view.msg.downsample.is_none()
        {
            return Ok((wire::encode_images(&frame, &view.msg), String::new()));
        }
        let view = view.clone();
        self.perception
            .blocking(move |engine| {
                let backend = engine.active_kind().to_string();
                let (cloud, rgb) = match &frame.payload {
                    Payload::Rgbd { intrinsics, depth, rgb, .. } => {
                        let cloud = engine.unproject(depth, intrinsics)?;
                        let rgb = if view.msg.omit_color { None } else { rgb.as_deref().map(wire::rgb_pixels) };
                        (cloud, rgb)
                    }
                    Payload::Cloud { cloud, rgb } => {
                        (cloud.clone(), if view.msg.omit_color { None } else { rgb.clone() })
                    }
                };
                let (width, height, points, rgb) = match &view.msg.downsample {
                    None => (cloud.width, cloud.height, cloud.points, rgb),
                    Some(Downsample::Stride(s)) => {
                        let out = engine.stride_downsample(&cloud, s.factor)?;
                        let rgb = rgb.map(|c| {
                            if cloud.height > 1 {
                                stride_colors(&c, cloud.width, cloud.height, s.factor)
                            } else {
                                c.into_iter().step_by(s.factor as usize).collect()
                            }
                        });
                        (out.width, out.height, out.points, rgb)
                    }
                    Some(Downsample::VoxelGrid(v)) => {
                        let out = engine.voxel_downsample(&cloud.points, v.leaf_size_m)?;
                        let rgb = rgb.map(|c| wire::rgb_per_voxel(&cloud.points, &c, &out, v.leaf_size_m));
                        (out.len() as u32, 1, out, rgb)
                    }
                };
                let mut msg = wire::frame_header(&frame, view.msg.include_truth);
                if let Payload::Rgbd { intrinsics, .. } = &frame.payload {
                    msg.camera_info =
                        Some(surrogate_proto::convert::encode_intrinsics(intrinsics, wire::CAMERA_FRAME_ID));
                }
                msg.cloud = Some(wire::encode_cloud_rgb(width, height, &points, rgb.as_deref(), &frame));
                Ok((msg, backend))
            })
            .await
            .map_err(Status::from)
    }
}

/// Colours of an organised cloud's stride output (every factor-th row and
/// column, as the stride kernel keeps them).
fn stride_colors(rgb: &[[u8; 3]], width: u32, height: u32, factor: u32) -> Vec<[u8; 3]> {
    let (w, f) = (width as usize, factor as usize);
    (0..height as usize).step_by(f).flat_map(|v| (0..w).step_by(f).map(move |u| rgb[v * w + u])).collect()
}

type FrameStream = Pin<Box<dyn Stream<Item = Result<StreamFramesResponse, Status>> + Send>>;

#[tonic::async_trait]
impl FrameService for FrameApi {
    async fn push_frames(
        &self,
        req: Request<Streaming<PushFramesRequest>>,
    ) -> Result<Response<PushFramesResponse>, Status> {
        if !self.push_enabled {
            return Err(ServiceError::FailedPrecondition(format!(
                "the frame source is {:?}: PushFrames needs the service started with --source push",
                self.store.source()
            ))
            .into());
        }
        let peer = req.remote_addr().map_or_else(|| "unknown".to_string(), |a| a.to_string());
        let source: Arc<str> = Arc::from(format!("push:{peer}"));
        let mut stream = req.into_inner();
        let (mut accepted, mut first, mut last) = (0u64, 0u64, 0u64);
        let accepted_note = |accepted: u64, first: u64, last: u64| {
            if accepted == 0 {
                "no frame of this call was accepted".to_string()
            } else {
                format!("the {accepted} frames before it were accepted as ids {first}..={last}")
            }
        };
        let mut stop = self.stop.clone();
        for index in 0u64.. {
            let next = tokio::select! {
                next = tokio::time::timeout(self.push_idle_timeout, stream.message()) => next,
                _ = stop.wait_for(|s| *s) => {
                    return Err(Status::unavailable(format!(
                        "the server is shutting down; {}",
                        accepted_note(accepted, first, last)
                    )));
                }
            };
            let next = match next {
                Ok(next) => next?,
                Err(_) => {
                    return Err(ServiceError::DeadlineExceeded(format!(
                        "no frame for {} ms after frame[{}]; {}",
                        self.push_idle_timeout.as_millis(),
                        index.saturating_sub(1),
                        accepted_note(accepted, first, last)
                    ))
                    .into());
                }
            };
            let Some(msg) = next else { break };
            let name = format!("frame[{index}]");
            let decoded = match &msg.frame {
                None => Err(ConversionError::new(name.clone(), "is required")),
                Some(f) => wire::decode_pushed(f, &name, Arc::clone(&source)),
            };
            match decoded {
                Ok(frame) => {
                    let id = self.store.ingest(frame).id;
                    if accepted == 0 {
                        first = id;
                    }
                    last = id;
                    accepted += 1;
                }
                Err(e) => {
                    self.store.note_rejected();
                    let reason = format!("{}; {}", e.reason, accepted_note(accepted, first, last));
                    return Err(ServiceError::invalid(e.field, reason).into());
                }
            }
        }
        Ok(Response::new(PushFramesResponse { frames_accepted: accepted, first_frame_id: first, last_frame_id: last }))
    }

    type StreamFramesStream = FrameStream;

    async fn stream_frames(
        &self,
        req: Request<StreamFramesRequest>,
    ) -> Result<Response<Self::StreamFramesStream>, Status> {
        let req = req.into_inner();
        if !(req.max_rate_hz.is_finite() && req.max_rate_hz >= 0.0) {
            return Err(
                ServiceError::invalid("max_rate_hz", format!("{} must be finite and >= 0", req.max_rate_hz)).into()
            );
        }
        let view = validate_view(req.view, "view")?;
        let min_interval = (req.max_rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / req.max_rate_hz));
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        let api = self.clone();
        let mut stop = self.stop.clone();
        tokio::spawn(async move {
            let (latest, mut frames) = api.store.subscribe();
            let mut pending = latest;
            let mut skipped = 0u64;
            let mut last_sent: Option<Instant> = None;
            loop {
                let frame = match pending.take() {
                    Some(f) => f,
                    None => tokio::select! {
                        r = frames.recv() => match r {
                            Ok(f) => f,
                            Err(broadcast::error::RecvError::Lagged(n)) => {
                                skipped += n;
                                continue;
                            }
                            Err(broadcast::error::RecvError::Closed) => return,
                        },
                        // The client went away while no frames came.
                        () = tx.closed() => return,
                        _ = stop.wait_for(|s| *s) => return,
                    },
                };
                if let (Some(min), Some(t)) = (min_interval, last_sent)
                    && t.elapsed() < min
                {
                    skipped += 1;
                    continue;
                }
                let reply = api.render_view(frame, &view).await.map(|(frame, backend)| StreamFramesResponse {
                    frame: Some(frame),
                    frames_skipped: skipped,
                    backend,
                });
                let failed = reply.is_err();
                if tx.send(reply).await.is_err() || failed {
                    return;
                }
                skipped = 0;
                last_sent = Some(Instant::now());
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn get_frame(&self, req: Request<GetFrameRequest>) -> Result<Response<GetFrameResponse>, Status> {
        let req = req.into_inner();
        let view = validate_view(req.view, "view")?;
        let frame = match self.store.frame_for_request(req.frame_id) {
            Ok(f) => f,
            // Out of the ring but frozen by a selection: still served.
            Err(e) => self.perception.sessions().frozen_frame(req.frame_id).filter(|_| req.frame_id != 0).ok_or(e)?,
        };
        let (frame, backend) = self.render_view(frame, &view).await?;
        Ok(Response::new(GetFrameResponse { frame: Some(frame), backend }))
    }

    async fn get_frame_source(
        &self,
        _req: Request<GetFrameSourceRequest>,
    ) -> Result<Response<GetFrameSourceResponse>, Status> {
        let s = self.store.stats();
        Ok(Response::new(GetFrameSourceResponse {
            source: self.store.source().to_string(),
            ring_capacity: s.ring_capacity as u32,
            ring_len: s.ring_len as u32,
            oldest_frame_id: s.oldest_frame_id,
            latest_frame_id: s.latest_frame_id,
            frames_received: s.frames_received,
            frames_rejected: s.frames_rejected,
            ring_bytes: s.ring_bytes,
            measured_rate_hz: s.measured_rate_hz,
            stream_clients: s.stream_clients as u32,
        }))
    }
}

//! [`Planner`] over the planner service's gRPC API (`surrogate.v1.PlannerService`, called as
//! any other client calls it).

use std::time::Duration;

use surrogate_proto::v1 as pb;
use surrogate_proto::v1::planner_service_client::PlannerServiceClient;
use tokio_stream::StreamExt as _;
use tonic::transport::{Channel, Endpoint};

use super::planner::{
    ExecutionEvent, ExecutionEvents, ExecutionState, GraspCandidate, GraspRequest, JogRequest, MotionPreview,
    MotionRequest, PlanRequest, Planned, Planner, RobotWatch,
};
use crate::error::ServiceError;
use crate::wire::planner as wire;

/// Messages are capped at this size each way (a scene cloud is over gRPC's 4 MiB default).
const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// The planner service's client; cheap to clone.
#[derive(Debug, Clone)]
pub struct GrpcPlanner {
    client: PlannerServiceClient<Channel>,
}

impl GrpcPlanner {
    /// Connects on first use, so the planner may start after the service.
    pub fn connect_lazy(url: &str) -> Result<Self, ServiceError> {
        let endpoint = Endpoint::from_shared(url.to_string())
            .map_err(|e| ServiceError::invalid("planner", format!("{url}: {e}")))?
            .connect_timeout(Duration::from_secs(5))
            .tcp_nodelay(true);
        let client = PlannerServiceClient::new(endpoint.connect_lazy())
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES);
        Ok(Self { client })
    }

    fn client(&self) -> PlannerServiceClient<Channel> {
        self.client.clone()
    }
}

#[tonic::async_trait]
impl Planner for GrpcPlanner {
    async fn home_positions(&self) -> Result<Vec<f64>, ServiceError> {
        let r = self.client().get_robot(pb::GetRobotRequest {}).await.map_err(ServiceError::from_planner)?;
        Ok(r.into_inner().home_positions)
    }

    async fn plan_grasps(&self, req: GraspRequest) -> Result<Vec<GraspCandidate>, ServiceError> {
        let r =
            self.client().plan_grasps(wire::encode_grasp_request(&req)).await.map_err(ServiceError::from_planner)?;
        Ok(r.into_inner().grasps.iter().map(wire::decode_grasp).collect())
    }

    async fn plan(&self, req: PlanRequest) -> Result<Planned, ServiceError> {
        let r = self.client().plan(wire::encode_plan_request(&req)).await.map_err(ServiceError::from_planner)?;
        let r = r.into_inner();
        Ok(wire::decode_planned(r.plan_id, r.trajectory.as_ref()))
    }

    async fn preview(&self, req: MotionRequest) -> Result<MotionPreview, ServiceError> {
        let r = self.client().preview(wire::encode_motion_request(&req)).await.map_err(ServiceError::from_planner)?;
        Ok(wire::decode_preview(r.get_ref()))
    }

    async fn execute(&self, plan_id: u64) -> Result<ExecutionEvents, ServiceError> {
        let stream = self
            .client()
            .execute(pb::ExecuteRequest { plan_id })
            .await
            .map_err(ServiceError::from_planner)?
            .into_inner();
        Ok(Box::pin(stream.map(|m| m.map(|m| wire::decode_execution(&m)).map_err(ServiceError::from_planner))))
    }

    async fn jog(&self, req: JogRequest) -> Result<ExecutionEvent, ServiceError> {
        let req = pb::JogRequest {
            joint_index: req.joint,
            delta: req.delta,
            velocity_scale: 0.0,
            mechanism: req.mechanism.as_ref().map(wire::encode_held),
        };
        let r = self.client().jog(req).await.map_err(ServiceError::from_planner)?;
        Ok(wire::decode_jog(r.get_ref()))
    }

    async fn pause(&self) -> Result<(), ServiceError> {
        self.client().pause(pb::PauseRequest {}).await.map_err(ServiceError::from_planner)?;
        Ok(())
    }

    async fn resume(&self) -> Result<(), ServiceError> {
        self.client().resume(pb::ResumeRequest {}).await.map_err(ServiceError::from_planner)?;
        Ok(())
    }

    async fn cancel(&self) -> Result<Option<ExecutionState>, ServiceError> {
        match self.client().cancel(pb::CancelRequest {}).await {
            Ok(r) => Ok(Some(wire::decode_execution_state(r.into_inner().state))),
            // Nothing to cancel.
            Err(s) if s.code() == tonic::Code::FailedPrecondition => Ok(None),
            Err(s) => Err(ServiceError::from_planner(s)),
        }
    }

    async fn heartbeat(&self) -> Result<u32, ServiceError> {
        let r = self.client().heartbeat(pb::HeartbeatRequest {}).await.map_err(ServiceError::from_planner)?;
        Ok(r.into_inner().timeout_ms)
    }

    async fn watch(&self, max_rate_hz: f64) -> Result<RobotWatch, ServiceError> {
        let mut client = self.client();
        let robot = client.get_robot(pb::GetRobotRequest {}).await.map_err(ServiceError::from_planner)?.into_inner();
        let states = client
            .stream_joint_states(pb::StreamJointStatesRequest { max_rate_hz })
            .await
            .map_err(ServiceError::from_planner)?
            .into_inner();
        Ok(RobotWatch { robot, joint_states: Box::pin(states.map(|s| s.map_err(ServiceError::from_planner))) })
    }
}

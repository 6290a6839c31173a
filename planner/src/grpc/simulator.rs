//! The simulated busy box as a [`MechanismSink`]: a held mechanism's joint value goes to the
//! simulator's `SetJoints`, so the perception service sees the mechanism move with the arm.

use std::sync::Arc;

use surrogate_proto::v1::simulator_service_client::SimulatorServiceClient;
use surrogate_proto::v1::{JointTarget, SetJointsRequest};
use tonic::transport::Channel;

use crate::error::PlannerError;
use crate::execution::{MechanismSink, SinkFuture};

/// Sends joint values to a `SimulatorService`.
#[derive(Debug, Clone)]
pub struct SimulatorSink {
    client: SimulatorServiceClient<Channel>,
}

impl SimulatorSink {
    /// Connects lazily to `endpoint` (e.g. `http://127.0.0.1:50051`).
    pub fn connect_lazy(endpoint: &str) -> Result<Arc<Self>, PlannerError> {
        let channel = tonic::transport::Endpoint::from_shared(endpoint.to_string())
            .map_err(|e| PlannerError::invalid("simulator", e.to_string()))?
            .connect_timeout(std::time::Duration::from_secs(2))
            .connect_lazy();
        Ok(Arc::new(SimulatorSink { client: SimulatorServiceClient::new(channel) }))
    }
}

impl MechanismSink for SimulatorSink {
    fn set_joint(&self, name: String, value: f64) -> SinkFuture {
        let mut client = self.client.clone();
        Box::pin(async move {
            let mut req = tonic::Request::new(SetJointsRequest { joints: vec![JointTarget { name, value }] });
            req.set_timeout(std::time::Duration::from_millis(500));
            client
                .set_joints(req)
                .await
                .map_err(|s| PlannerError::Downstream(format!("SetJoints: {}", s.message())))?;
            Ok(())
        })
    }
}

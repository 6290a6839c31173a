//! `surrogate.v1.SessionService`'s handlers: commands in (decoded at the edge, carried out by
//! the driver), the world model and the robot streamed out to every watcher.

use std::pin::Pin;

use surrogate_proto::v1::session_service_server::SessionService;
use surrogate_proto::v1::{self as pb, CommandRequest, CommandResponse, WatchRequest, WorldEvent, world_event};
use surrogate_session::{Update, WatchEvent};
use tokio_stream::{Stream, StreamExt as _};
use tonic::{Request, Response, Status};

use super::SessionApi;
use super::planner::RobotWatch;
use crate::error::ServiceError;
use crate::wire::session::{decode_action, encode_state, phase};

pub type WatchStream = Pin<Box<dyn Stream<Item = Result<WorldEvent, Status>> + Send>>;
pub type WatchRobotStream = Pin<Box<dyn Stream<Item = Result<pb::RobotUpdate, Status>> + Send>>;

/// WatchRobot's rate when the caller leaves it at 0, and the most it may ask for.
const DEFAULT_ROBOT_RATE_HZ: f64 = 20.0;
const MAX_ROBOT_RATE_HZ: f64 = 100.0;

#[tonic::async_trait]
impl SessionService for SessionApi {
    type WatchStream = WatchStream;
    type WatchRobotStream = WatchRobotStream;

    async fn watch_robot(&self, req: Request<pb::WatchRobotRequest>) -> Result<Response<WatchRobotStream>, Status> {
        let rate = req.into_inner().max_rate_hz;
        if !(rate.is_finite() && (0.0..=MAX_ROBOT_RATE_HZ).contains(&rate)) {
            return Err(
                ServiceError::invalid("max_rate_hz", format!("{rate} is not in [0, {MAX_ROBOT_RATE_HZ}]")).into()
            );
        }
        let rate = if rate == 0.0 { DEFAULT_ROBOT_RATE_HZ } else { rate };
        let robot = self.link.as_ref().ok_or_else(|| {
            ServiceError::Unavailable("no planner is connected (surrogate serve --planner URL)".into())
        })?;
        let RobotWatch { robot: info, joint_states: mut states } = robot.watch(rate).await?;
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut stop = self.stop.clone();
        tokio::spawn(async move {
            let first = pb::RobotUpdate { kind: Some(pb::robot_update::Kind::Robot(info)) };
            if tx.send(Ok(first)).await.is_err() {
                return;
            }
            loop {
                let next = tokio::select! {
                    n = states.next() => n,
                    _ = stop.wait_for(|&s| s) => return,
                };
                let msg = match next {
                    Some(Ok(js)) => Ok(pb::RobotUpdate { kind: Some(pb::robot_update::Kind::JointStates(js)) }),
                    None => return,
                    Some(Err(e)) => Err(Status::unavailable(format!("the planner's joint states: {e}"))),
                };
                let failed = msg.is_err();
                if tx.send(msg).await.is_err() || failed {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn get_selection(
        &self,
        _req: Request<pb::GetSelectionRequest>,
    ) -> Result<Response<pb::GetSelectionResponse>, Status> {
        Ok(Response::new(self.perceive().selection_points()?))
    }

    async fn watch(&self, _req: Request<WatchRequest>) -> Result<Response<WatchStream>, Status> {
        let mut watcher = self.session.watch();
        // A small channel per watcher: the watcher itself skips to a snapshot when it falls
        // behind, so this only decouples the network from the world model.
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut stop = self.stop.clone();
        tokio::spawn(async move {
            loop {
                let event = tokio::select! {
                    e = watcher.next() => e,
                    _ = stop.wait_for(|&s| s) => None,
                };
                let Some(event) = event else { return };
                let msg = match event {
                    WatchEvent::Snapshot { state, missed } => {
                        WorldEvent { kind: Some(world_event::Kind::Snapshot(encode_state(&state))), missed }
                    }
                    WatchEvent::Change(c) => WorldEvent {
                        kind: Some(world_event::Kind::Change(pb::WorldChange {
                            version: c.version,
                            time_ms: c.time_ms,
                            event: c.event.clone(),
                            state: Some(encode_state(&c.state)),
                        })),
                        missed: 0,
                    },
                };
                if tx.send(Ok(msg)).await.is_err() {
                    // The client went away.
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn command(&self, req: Request<CommandRequest>) -> Result<Response<CommandResponse>, Status> {
        let req = req.into_inner();
        let command = decode_action(req.action)?;
        // A queued command is judged against the world its work will act on. One from a client
        // without control is refused at once: nothing under way can give it control.
        let holds_control = self.session.snapshot().controller.as_deref() == Some(req.client_id.as_str());
        let work =
            if !command.acts_at_once() && holds_control { Some(self.work.clone().lock_owned().await) } else { None };
        let applied = self.session.command(&req.client_id, &req.command_id, &command).map_err(ServiceError::from)?;
        let duplicate = applied.is_none();
        if !duplicate {
            // The command stands (it is in the world model and the journal): its work runs to
            // the end even when the caller stops waiting (a deadline, a closed tab), and what
            // the robot could not do is said where every watcher sees it.
            let this = self.clone();
            let carried = tokio::spawn(async move {
                if let Err(e) = this.carry_out(&command, work).await {
                    tracing::warn!(error = %e, ?command, "carrying out a session command failed");
                    this.session.update(&Update::Fault(e.to_string()))?;
                }
                Ok::<(), ServiceError>(())
            });
            carried.await.map_err(|e| Status::internal(format!("carrying out the command failed: {e}")))??;
        }
        let state = self.session.snapshot();
        Ok(Response::new(CommandResponse { version: state.version, duplicate, phase: phase(state.phase) as i32 }))
    }

    async fn heartbeat(
        &self,
        req: Request<pb::SessionHeartbeatRequest>,
    ) -> Result<Response<pb::SessionHeartbeatResponse>, Status> {
        let client = req.into_inner().client_id;
        if client.is_empty() {
            return Err(ServiceError::missing("client_id").into());
        }
        let holder = self.session.snapshot().controller.clone();
        if holder.as_deref() != Some(client.as_str()) {
            let holder = holder.as_deref().unwrap_or("nobody");
            return Err(ServiceError::PermissionDenied(format!(
                "{client} does not hold control ({holder} does): only the controlling client's heartbeat keeps the arm moving"
            ))
            .into());
        }
        let Some(robot) = &self.link else {
            return Ok(Response::new(pb::SessionHeartbeatResponse { heartbeat_timeout_ms: 0, forwarded: false }));
        };
        let timeout_ms = robot.heartbeat().await?;
        Ok(Response::new(pb::SessionHeartbeatResponse { heartbeat_timeout_ms: timeout_ms, forwarded: true }))
    }
}

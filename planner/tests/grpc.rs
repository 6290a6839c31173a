//! The planner server on 127.0.0.1:0 through the generated client: robot description, bad input
//! answered INVALID_ARGUMENT naming the field, plan -> execute (streamed) with heartbeats and
//! joint states, and an affordance preview executed while a fake SimulatorService (also on
//! 127.0.0.1:0) receives the held mechanism's joint values.
#![expect(clippy::unwrap_used, reason = "tests")]

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use surrogate_planner::Planner;
use surrogate_planner::execution::{MechanismSink, SinkFuture};
use surrogate_planner::grpc::server::{ServerConfig, serve_with_listener, simulated_api};
use surrogate_planner::grpc::simulator::SimulatorSink;
use surrogate_proto::convert::encode_unorganized;
use surrogate_proto::v1 as pb;
use surrogate_proto::v1::planner_service_client::PlannerServiceClient;
use surrogate_proto::v1::simulator_service_server::{SimulatorService, SimulatorServiceServer};
use tokio_stream::StreamExt;
use tonic::transport::Channel;
use tonic::{Code, Request, Response, Status};
use tonic_types::StatusExt;

#[derive(Debug, Default, Clone)]
struct FakeSimulator {
    set: Arc<Mutex<Vec<(String, f64)>>>,
}

#[tonic::async_trait]
impl SimulatorService for FakeSimulator {
    async fn get_scene(&self, _r: Request<pb::GetSceneRequest>) -> Result<Response<pb::GetSceneResponse>, Status> {
        Err(Status::unimplemented("fake"))
    }
    async fn set_joints(&self, r: Request<pb::SetJointsRequest>) -> Result<Response<pb::SetJointsResponse>, Status> {
        for j in r.into_inner().joints {
            self.set.lock().unwrap().push((j.name, j.value));
        }
        Ok(Response::new(pb::SetJointsResponse { mechanisms: vec![] }))
    }
    async fn animate(&self, _r: Request<pb::AnimateRequest>) -> Result<Response<pb::AnimateResponse>, Status> {
        Err(Status::unimplemented("fake"))
    }
}

async fn start_fake_simulator() -> (String, FakeSimulator) {
    let fake = FakeSimulator::default();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let svc = SimulatorServiceServer::new(fake.clone());
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(svc)
            .serve_with_incoming(tonic::transport::server::TcpIncoming::from(listener))
            .await
            .unwrap();
    });
    (format!("http://{addr}"), fake)
}

async fn start(sink: Option<Arc<dyn MechanismSink>>) -> PlannerServiceClient<Channel> {
    let planner = Planner::pr2_right_arm(0.15).unwrap();
    let api = simulated_api(planner, sink);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        serve_with_listener(listener, api, &ServerConfig::default(), std::future::pending()).await.unwrap();
    });
    let endpoint = format!("http://{addr}");
    for _ in 0..50 {
        if let Ok(c) = PlannerServiceClient::connect(endpoint.clone()).await {
            return c.max_decoding_message_size(64 << 20);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("planner server did not come up");
}

fn assert_invalid(status: &Status, field: &str) {
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert!(status.message().contains(field), "{} does not name {field}", status.message());
    let br = status.get_details_bad_request().expect("BadRequest details");
    assert_eq!(br.field_violations[0].field, field);
}

/// Heartbeats every 50 ms; the first has arrived when this returns (a spawned first one
/// could come after the caller's motion command on a loaded machine).
async fn heartbeats(client: &PlannerServiceClient<Channel>) -> tokio::task::JoinHandle<()> {
    let mut c = client.clone();
    c.heartbeat(pb::HeartbeatRequest {}).await.unwrap();
    tokio::spawn(async move {
        loop {
            if c.heartbeat(pb::HeartbeatRequest {}).await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
}

async fn run_to_end(client: &mut PlannerServiceClient<Channel>, plan_id: u64) -> Vec<pb::ExecuteResponse> {
    let mut stream = client.execute(pb::ExecuteRequest { plan_id }).await.unwrap().into_inner();
    let mut out = Vec::new();
    while let Some(m) = tokio::time::timeout(Duration::from_secs(20), stream.next()).await.unwrap() {
        out.push(m.unwrap());
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_and_bad_input() {
    let mut c = start(None).await;
    let robot = c.get_robot(pb::GetRobotRequest {}).await.unwrap().into_inner();
    assert_eq!(robot.base_link, "base_link");
    assert_eq!(robot.tip_link, "r_gripper_tool_frame");
    assert_eq!(robot.joints.len(), 7);
    assert_eq!(robot.joints[0].name, "r_shoulder_pan_joint");
    assert_eq!(robot.joints[4].kind, "continuous");
    assert_eq!(robot.heartbeat_timeout_ms, 250);
    assert_eq!(robot.current_positions, robot.home_positions);

    // A goal joint outside its limit names the joint's index.
    let mut goal = robot.home_positions.clone();
    goal[3] = 1.0;
    let req = pb::PlanRequest {
        goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: goal })),
        ..Default::default()
    };
    assert_invalid(&c.plan(req).await.unwrap_err(), "goal.joint_positions[3]");
    let req = pb::PlanRequest::default();
    assert_invalid(&c.plan(req).await.unwrap_err(), "goal");
    let req = pb::PlanRequest {
        goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: robot.home_positions.clone() })),
        planning_time_s: -1.0,
        ..Default::default()
    };
    assert_invalid(&c.plan(req).await.unwrap_err(), "planning_time_s");
    let req = pb::PlanRequest {
        start_positions: vec![0.0; 3],
        goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: robot.home_positions.clone() })),
        ..Default::default()
    };
    assert_invalid(&c.plan(req).await.unwrap_err(), "start_positions");
    let mut cloud = encode_unorganized(&[[1.0, 0.0, 0.0]; 20], "base_link", None);
    cloud.point_step = 0;
    let req = pb::PlanRequest {
        goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: robot.home_positions.clone() })),
        scene: Some(pb::CollisionScene { cloud: Some(cloud), ..Default::default() }),
        ..Default::default()
    };
    assert_invalid(&c.plan(req).await.unwrap_err(), "scene.cloud.point_step");
    let req = pb::PlanRequest {
        goal: Some(pb::plan_request::Goal::Grasp(pb::GraspGoal { index: 3, auto: false })),
        ..Default::default()
    };
    assert_invalid(&c.plan(req).await.unwrap_err(), "goal.grasp.index");

    let seg = encode_unorganized(&[[0.7, 0.0, 0.8]; 50], "base_link", None);
    let req = pb::PlanGraspsRequest { segment: Some(seg), ..Default::default() };
    assert_invalid(&c.plan_grasps(req).await.unwrap_err(), "plane_normal");
    let req = pb::PreviewRequest {
        grasp_positions: robot.home_positions.clone(),
        grasp_point: Some(pb::Vector3 { x: 0.5, y: 0.0, z: 0.8 }),
        force_direction: Some(pb::Vector3 { x: f64::NAN, y: 0.0, z: 0.0 }),
        ..Default::default()
    };
    assert_invalid(&c.preview(req).await.unwrap_err(), "force_direction");

    assert_eq!(c.execute(pb::ExecuteRequest { plan_id: 999 }).await.unwrap_err().code(), Code::NotFound);
    assert_eq!(c.pause(pb::PauseRequest {}).await.unwrap_err().code(), Code::FailedPrecondition);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_execute_stream_and_grasps() {
    let mut c = start(None).await;
    let robot = c.get_robot(pb::GetRobotRequest {}).await.unwrap().into_inner();
    let mut goal = robot.home_positions.clone();
    goal[0] += 0.3;
    goal[5] += 0.2;
    let plan = c
        .plan(pb::PlanRequest {
            goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: goal.clone() })),
            velocity_scale: 1.0,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let traj = plan.trajectory.unwrap();
    assert_eq!(traj.joint_names.len(), 7);
    assert!(traj.points.len() > 10);
    assert!(plan.stats.unwrap().validity_checks > 0);

    // Without a heartbeat the robot does not move.
    assert_eq!(
        c.execute(pb::ExecuteRequest { plan_id: plan.plan_id }).await.unwrap_err().code(),
        Code::FailedPrecondition
    );
    let beat = heartbeats(&c).await;
    let mut joints =
        c.stream_joint_states(pb::StreamJointStatesRequest { max_rate_hz: 50.0 }).await.unwrap().into_inner();
    let progress = run_to_end(&mut c, plan.plan_id).await;
    let last = progress.last().unwrap();
    assert_eq!(last.state, pb::ExecutionState::Succeeded as i32, "{last:?}");
    for (a, b) in last.positions.iter().zip(&goal) {
        assert!((a - b).abs() < 1e-9);
    }
    assert!(progress.iter().all(|p| p.execution_id == last.execution_id));
    let js = tokio::time::timeout(Duration::from_secs(2), joints.next()).await.unwrap().unwrap().unwrap();
    assert_eq!(js.names.len(), 7);
    assert_eq!(js.positions.len(), 7);

    // Grasps on a small box's front face and top.
    let mut pts = Vec::new();
    for i in 0..30 {
        for j in 0..30 {
            let (a, b) = (i as f32 / 29.0, j as f32 / 29.0);
            pts.push([0.7, -0.025 + 0.05 * a, 0.72 + 0.1 * b]);
            pts.push([0.7 + 0.05 * a, -0.025 + 0.05 * b, 0.82]);
        }
    }
    let request = pb::PlanGraspsRequest {
        segment: Some(encode_unorganized(&pts, "base_link", None)),
        plane_normal: Some(pb::Vector3 { x: -1.0, y: 0.0, z: 0.0 }),
        support: Some(pb::SupportPlane {
            normal: Some(pb::Vector3 { x: 0.0, y: 0.0, z: 1.0 }),
            d_m: -0.72,
            x_min_m: 0.5,
            x_max_m: 1.2,
            y_min_m: -0.6,
            y_max_m: 0.6,
            thickness_m: 0.03,
        }),
        max_grasps: 5,
        check_reach: true,
        scene: None,
    };
    let grasps = c.plan_grasps(request.clone()).await.unwrap().into_inner();
    assert!(!grasps.grasps.is_empty());
    // A box at 0.7 m in front of the right arm: some of its grasps are within reach.
    assert!(grasps.grasps.iter().any(|g| g.reachable), "no reachable grasp");
    assert!(grasps.grasps.iter().all(|g| g.reachable == g.unreachable_reason.is_empty()), "{grasps:?}");
    assert!(grasps.grasps.iter().all(|g| (0.0..=1.0).contains(&g.quality) && g.opening_m <= 0.09));

    // The same grasps with something in the way of each reachable pre-grasp (a 12 cm block
    // of points about the hand there): none can be approached, and none is offered as
    // reachable.
    let mut blocks = Vec::new();
    for g in grasps.grasps.iter().filter(|g| g.reachable) {
        let t = g.base_from_pregrasp.as_ref().unwrap().translation.as_ref().unwrap();
        for i in -6..=6 {
            for j in -6..=6 {
                for k in -6..=6 {
                    let d = |n: i32| n as f64 * 0.01;
                    blocks.push([(t.x + d(i)) as f32, (t.y + d(j)) as f32, (t.z + d(k)) as f32]);
                }
            }
        }
    }
    let scene =
        pb::CollisionScene { cloud: Some(encode_unorganized(&blocks, "base_link", None)), segment: None, table: None };
    let blocked = c.plan_grasps(pb::PlanGraspsRequest { scene: Some(scene), ..request }).await.unwrap().into_inner();
    assert_eq!(blocked.grasps.len(), grasps.grasps.len());
    for (g, b) in grasps.grasps.iter().zip(&blocked.grasps) {
        assert!(!b.reachable, "grasp {} was offered with its pre-grasp inside an obstacle", b.index);
        assert!(b.unreachable_reason.contains("pre-grasp"), "grasp {}: {:?}", b.index, b.unreachable_reason);
        assert_eq!(g.base_from_pregrasp, b.base_from_pregrasp, "the scene changed the candidates");
    }
    beat.abort();
}

/// A 4 cm pull along -x from the tool at (0.65, -0.2, 0.85), grasped at the end of `plan_id`
/// (or at `grasp_positions` when given), like a drawer.
fn pull_from_the_tool(plan_id: u64, grasp_positions: Vec<f64>) -> pb::PreviewRequest {
    pb::PreviewRequest {
        plan_id,
        grasp_positions,
        grasp_point: Some(pb::Vector3 { x: 0.65, y: -0.2, z: 0.85 }),
        force_direction: Some(pb::Vector3 { x: -1.0, y: 0.0, z: 0.0 }),
        motion: Some(pb::preview_request::Motion::Prismatic(pb::PrismaticMotion {
            axis_direction: Some(pb::Vector3 { x: 1.0, y: 0.0, z: 0.0 }),
            distance_m: 0.04,
        })),
        velocity_scale: 1.0,
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn preview_executes_and_moves_the_simulated_mechanism() {
    let (sim_url, fake) = start_fake_simulator().await;
    let sink: Arc<dyn MechanismSink> = SimulatorSink::connect_lazy(&sim_url).unwrap();
    let mut c = start(Some(sink)).await;
    let robot = c.get_robot(pb::GetRobotRequest {}).await.unwrap().into_inner();
    // Move to a reachable pose in front of the robot, then pull along -x like a drawer.
    let target = nalgebra::Isometry3::translation(0.65, -0.2, 0.85);
    let plan = c
        .plan(pb::PlanRequest {
            goal: Some(pb::plan_request::Goal::Pose(pb::PoseGoal {
                base_from_tool: Some(surrogate_proto::convert::encode_transform(&target)),
            })),
            velocity_scale: 1.0,
            seed: 3,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let beat = heartbeats(&c).await;
    let done = run_to_end(&mut c, plan.plan_id).await;
    assert_eq!(done.last().unwrap().state, pb::ExecutionState::Succeeded as i32);
    let preview = c
        .preview(pb::PreviewRequest {
            mechanism: Some(pb::HeldMechanism {
                name: "drawer".into(),
                initial_value: 0.1,
                lower: 0.0,
                upper: 0.16,
                ..Default::default()
            }),
            ..pull_from_the_tool(plan.plan_id, vec![])
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(preview.reachable_fraction, 1.0, "{}", preview.stop_reason);
    assert!(preview.tool_path.len() > 5);
    let done = run_to_end(&mut c, preview.plan_id).await;
    let last = done.last().unwrap();
    assert_eq!(last.state, pb::ExecutionState::Succeeded as i32);
    assert!(last.has_mechanism_value);
    // Pulling 0.04 m towards the robot along -x closes the "drawer" from 0.1 to 0.06.
    assert!((last.mechanism_value - 0.06).abs() < 1e-6, "{}", last.mechanism_value);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let sent = fake.set.lock().unwrap().clone();
    assert!(sent.len() >= 3, "{sent:?}");
    assert!(sent.iter().all(|(n, _)| n == "drawer"));
    assert!((sent.last().unwrap().1 - 0.06).abs() < 1e-6, "{sent:?}");
    assert_eq!(robot.joints.len(), 7);
    beat.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchdog_pause_resume_cancel_over_real_sockets() {
    let mut c = start(None).await;
    let robot = c.get_robot(pb::GetRobotRequest {}).await.unwrap().into_inner();
    let mut goal = robot.home_positions.clone();
    goal[0] += 0.8;
    goal[2] += 0.8;
    // Slow (10% of the limits), so there is time to interrupt it.
    let plan = c
        .plan(pb::PlanRequest {
            goal: Some(pb::plan_request::Goal::Joints(pb::JointGoal { joint_positions: goal })),
            velocity_scale: 0.1,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let beat = heartbeats(&c).await;
    let mut stream = c.execute(pb::ExecuteRequest { plan_id: plan.plan_id }).await.unwrap().into_inner();
    let mut next_state = async |want: pb::ExecutionState| {
        loop {
            let m = tokio::time::timeout(Duration::from_secs(5), stream.next()).await.unwrap().unwrap().unwrap();
            if m.state == want as i32 {
                return m;
            }
        }
    };
    next_state(pb::ExecutionState::Executing).await;
    // The supervisor goes silent: the arm stops by itself.
    beat.abort();
    let t0 = tokio::time::Instant::now();
    let stopped = next_state(pb::ExecutionState::StoppedHeartbeat).await;
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert_eq!(stopped.rate, 0.0);
    // Resume needs a fresh heartbeat.
    assert_eq!(c.resume(pb::ResumeRequest {}).await.unwrap_err().code(), Code::FailedPrecondition);
    let beat = heartbeats(&c).await;
    assert_eq!(c.resume(pb::ResumeRequest {}).await.unwrap().into_inner().state, pb::ExecutionState::Executing as i32);
    c.pause(pb::PauseRequest {}).await.unwrap();
    let paused = next_state(pb::ExecutionState::Paused).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let robot_now = c.get_robot(pb::GetRobotRequest {}).await.unwrap().into_inner();
    assert_eq!(robot_now.current_positions, paused.positions, "holds while paused");
    c.resume(pb::ResumeRequest {}).await.unwrap();
    c.cancel(pb::CancelRequest {}).await.unwrap();
    let canceled = next_state(pb::ExecutionState::Canceled).await;
    assert!(canceled.trajectory_time_s < canceled.duration_s);
    beat.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn busy_box_scene_grasps_and_auto_grasp_plan() {
    let bb = common::busybox::BusyBox::render(None, 11);
    let seg = bb.graspable_segment("drawer");
    let normal = bb.normal_towards_camera(&seg);
    let f32s = |pts: &[nalgebra::Point3<f64>]| -> Vec<[f32; 3]> {
        pts.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect()
    };
    let table = pb::SupportPlane {
        normal: Some(pb::Vector3 { x: 0.0, y: 0.0, z: 1.0 }),
        d_m: bb.table.d,
        x_min_m: bb.table.xy_min[0],
        x_max_m: bb.table.xy_max[0],
        y_min_m: bb.table.xy_min[1],
        y_max_m: bb.table.xy_max[1],
        thickness_m: bb.table.thickness_m,
    };
    // Torso up for top-down pre-grasps over the front row.
    let planner = Planner::pr2_right_arm(0.3).unwrap();
    let api = simulated_api(planner, None);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        serve_with_listener(listener, api, &ServerConfig::default(), std::future::pending()).await.unwrap();
    });
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut c =
        PlannerServiceClient::connect(format!("http://{addr}")).await.unwrap().max_encoding_message_size(64 << 20);
    let grasps = c
        .plan_grasps(pb::PlanGraspsRequest {
            segment: Some(encode_unorganized(&f32s(&seg), "base_link", None)),
            plane_normal: Some(pb::Vector3 { x: normal.x, y: normal.y, z: normal.z }),
            support: Some(table),
            max_grasps: 50,
            check_reach: false,
            scene: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert!(!grasps.grasps.is_empty());
    let cloud = bb.cloud();
    let plan = c
        .plan(pb::PlanRequest {
            goal: Some(pb::plan_request::Goal::Grasp(pb::GraspGoal { index: 0, auto: true })),
            scene: Some(pb::CollisionScene {
                cloud: Some(encode_unorganized(&f32s(&cloud), "base_link", None)),
                segment: Some(encode_unorganized(&f32s(&seg), "base_link", None)),
                table: Some(table),
            }),
            seed: 1,
            velocity_scale: 1.0,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let g = &grasps.grasps[plan.grasp_index as usize];
    // The plan ends at the grasp itself (after the straight approach from the pre-grasp).
    let traj = plan.trajectory.unwrap();
    assert!(traj.points.len() > 10);
    let end = &traj.points.last().unwrap().positions;
    let chain = Planner::pr2_right_arm(0.3).unwrap().chain;
    let tool = chain.fk(end);
    let want = surrogate_proto::convert::decode_transform(g.base_from_tool.as_ref().unwrap(), "g").unwrap();
    assert!(surrogate_planner::robot::pose_error(&tool, &want).norm() < 1e-4);
}

/// A mechanism that takes its time to follow (a simulator over the network, loaded).
#[derive(Default)]
struct SlowSink(Arc<Mutex<Vec<(String, f64)>>>);

impl MechanismSink for SlowSink {
    fn set_joint(&self, name: String, value: f64) -> SinkFuture {
        let taken = Arc::clone(&self.0);
        Box::pin(async move {
            tokio::time::sleep(Duration::from_millis(300)).await;
            taken.lock().unwrap().push((name, value));
            Ok(())
        })
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_jog_holding_a_mechanism_answers_once_the_mechanism_has_its_last_value() {
    let sink = Arc::new(SlowSink::default());
    let mut c = start(Some(sink.clone() as Arc<dyn MechanismSink>)).await;
    let beat = heartbeats(&c).await;
    let drawer = pb::HeldMechanism {
        name: "drawer".into(),
        initial_value: 0.05,
        lower: -1.0,
        upper: 1.0,
        joint_axis_origin: None,
        joint_axis_direction: Some(pb::Vector3 { x: 1.0, y: 0.0, z: 0.0 }),
        joint_revolute: false,
    };
    for delta in [-0.1, 0.05] {
        let r = c
            .jog(pb::JogRequest { joint_index: 1, delta, velocity_scale: 1.0, mechanism: Some(drawer.clone()) })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.state(), pb::ExecutionState::Succeeded, "{}", r.message);
        assert!(r.has_mechanism_value);
        // The next step starts from the part's value: it must be there when the jog answers.
        let last = sink.0.lock().unwrap().last().cloned();
        assert_eq!(last, Some(("drawer".to_string(), r.mechanism_value)), "jog by {delta}");
        assert!((r.mechanism_value - 0.05).abs() > 1e-4, "the drawer moved with the hand");
    }
    beat.abort();
}

/// A 10 cm square of points at height `z_m` over the tool at (0.65, -0.2).
fn patch_at(z_m: f32) -> Vec<[f32; 3]> {
    let mut pts = Vec::new();
    for i in 0..11 {
        for j in 0..11 {
            pts.push([0.60 + 0.01 * i as f32, -0.25 + 0.01 * j as f32, z_m]);
        }
    }
    pts
}

/// The jogs of the teleoperation baseline follow a path the robot planned and previewed; a
/// later Plan call (another grasp candidate, another frame) must not leave them checked
/// against its scene. Previewing the path's plan by id brings its own scene back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn previewing_a_plan_by_id_checks_the_motion_and_later_jogs_in_that_plans_scene() {
    let mut c = start(None).await;
    let beat = heartbeats(&c).await;
    let target = nalgebra::Isometry3::translation(0.65, -0.2, 0.85);
    let pose_goal = || {
        Some(pb::plan_request::Goal::Pose(pb::PoseGoal {
            base_from_tool: Some(surrogate_proto::convert::encode_transform(&target)),
        }))
    };
    let plan_in = |pts: &[[f32; 3]], seed: u64| pb::PlanRequest {
        goal: pose_goal(),
        scene: Some(pb::CollisionScene {
            cloud: Some(encode_unorganized(pts, "base_link", None)),
            ..Default::default()
        }),
        velocity_scale: 1.0,
        seed,
        ..Default::default()
    };
    // Plan A in a scene with nothing near the arm; go there.
    let a = c.plan(plan_in(&[[1.6f32, 1.2, 0.1]; 20], 3)).await.unwrap().into_inner();
    let done = run_to_end(&mut c, a.plan_id).await;
    assert_eq!(done.last().unwrap().state, pb::ExecutionState::Succeeded as i32);
    // Plan B, from there, in a scene with points 12 cm above and below the hand.
    let mut boxed_in = patch_at(0.97);
    boxed_in.extend(patch_at(0.73));
    let b = c.plan(plan_in(&boxed_in, 4)).await.unwrap().into_inner();
    assert!(b.plan_id > a.plan_id);
    let lift = |delta: f64| pb::JogRequest { joint_index: 1, delta, velocity_scale: 1.0, mechanism: None };
    // In B's scene the shoulder cannot lift or lower the hand by 0.2 rad.
    for delta in [-0.2, 0.2] {
        let e = c.jog(lift(delta)).await.expect_err("into the points");
        assert!(e.message().contains("would collide"), "{}", e.message());
    }
    // Previewing A (grasp positions given too, as the session service sends them): its scene.
    let q_at_a = a.trajectory.as_ref().unwrap().points.last().unwrap().positions.clone();
    let preview = c.preview(pull_from_the_tool(a.plan_id, q_at_a)).await.unwrap().into_inner();
    assert_eq!(preview.reachable_fraction, 1.0, "{}", preview.stop_reason);
    let r = c.jog(lift(-0.2)).await.unwrap().into_inner();
    assert_eq!(r.state(), pb::ExecutionState::Succeeded, "{}", r.message);
    let r = c.jog(lift(0.2)).await.unwrap().into_inner();
    assert_eq!(r.state(), pb::ExecutionState::Succeeded, "{}", r.message);
    beat.abort();
}

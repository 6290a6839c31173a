//! From a rough rectangle to a tracked joint, over gRPC on the simulated
//! busy box: Select, SuggestSegments, StepSuggestion, FitJointModel and
//! TrackSegment against the simulator's ground truth, plus their errors.

#![allow(clippy::unwrap_used, reason = "tests: a failed expectation should panic")]

use std::time::Duration;

use surrogate_compute::BackendChoice;
use surrogate_proto::v1::{
    AnimateRequest, FitJointModelRequest, GetSceneRequest, GetSceneResponse, JointAnimation, JointClass, JointKind,
    JointTrajectory, LinearMotion, PixelRect, RgbdFrame, SelectOp, SelectRequest, StepSuggestionRequest,
    SuggestSegmentsRequest, TrackSegmentRequest, TrackState, joint_trajectory,
};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::sim::SimConfig;
use surrogate_tests::{TestServer, request};
use tokio_stream::StreamExt as _;

mod common;
use common::{latest_frame, rough_rect_around};

async fn sim_server(rate_hz: f64) -> anyhow::Result<TestServer> {
    let config = ServerConfig {
        source: SourceConfig::Sim(SimConfig { seed: 11, rate_hz, ..SimConfig::default() }),
        ..ServerConfig::default()
    };
    TestServer::with_config(BackendChoice::Cpu, config).await
}

/// Pixels (with depth) whose label is a planar-graspable part of `mechanism`.
fn part_pixels(frame: &RgbdFrame, scene: &GetSceneResponse, mechanism: &str) -> Vec<u32> {
    let ids: Vec<u16> =
        scene.labels.iter().filter(|l| l.mechanism == mechanism && l.planar_graspable).map(|l| l.id as u16).collect();
    let labels = frame.labels.as_ref().map(|l| l.data.clone()).unwrap_or_default();
    let depth = frame.depth.as_ref().map(|d| d.data.clone()).unwrap_or_default();
    (0..labels.len() / 2)
        .filter(|&i| {
            let l = u16::from_le_bytes([labels[2 * i], labels[2 * i + 1]]);
            let d = u16::from_le_bytes([depth[2 * i], depth[2 * i + 1]]);
            ids.contains(&l) && d != 0
        })
        .map(|i| i as u32)
        .collect()
}

fn iou(a: &[u32], b: &[u32]) -> f64 {
    let sa: std::collections::HashSet<u32> = a.iter().copied().collect();
    let inter = b.iter().filter(|i| sa.contains(i)).count();
    inter as f64 / (a.len() + b.len() - inter) as f64
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (dot.abs() / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

#[tokio::test]
async fn select_suggest_fit_and_track_on_the_busy_box() -> anyhow::Result<()> {
    let server = sim_server(10.0).await?;
    let mut sim = server.simulator();
    let scene = sim.get_scene(request(GetSceneRequest {})).await?.into_inner();
    let frame = latest_frame(&server).await?;
    let mut perception = server.client();

    // Drawer front: rough rectangle, best suggestion against the truth.
    let truth = part_pixels(&frame, &scene, "drawer");
    assert!(truth.len() > 1000, "{} drawer-front pixels", truth.len());
    let sel = perception
        .select(request(SelectRequest {
            selection_id: 0,
            frame_id: frame.frame_id,
            op: SelectOp::Add as i32,
            rect: Some(rough_rect_around(&truth, 640)),
            view: None,
        }))
        .await?
        .into_inner();
    assert_eq!(sel.frame_id, frame.frame_id);
    assert!(sel.selected_points as usize > truth.len());
    let sugg = perception
        .suggest_segments(request(SuggestSegmentsRequest { selection_id: sel.selection_id, ..Default::default() }))
        .await?
        .into_inner();
    assert_eq!(sugg.backend, "cpu");
    let best = sugg.suggestions.first().ok_or_else(|| anyhow::anyhow!("no suggestion"))?;
    let score = iou(&best.indices, &truth);
    println!("drawer front: IoU {score:.3} of {} suggestions in {:.1} ms", sugg.suggestions.len(), sugg.elapsed_ms);
    assert!(score >= 0.85, "IoU {score}");
    if sugg.suggestions.len() > 1 {
        let next = perception
            .step_suggestion(request(StepSuggestionRequest { selection_id: sel.selection_id, step: 1 }))
            .await?
            .into_inner();
        assert_eq!(next.current, 1);
        let back = perception
            .step_suggestion(request(StepSuggestionRequest { selection_id: sel.selection_id, step: -1 }))
            .await?
            .into_inner();
        assert_eq!((back.current, back.suggestion.map(|s| s.rank)), (0, Some(0)));
    }

    // The drawer: a joint model from its edges.
    let fit = perception
        .fit_joint_model(request(FitJointModelRequest { selection_id: sel.selection_id, ..Default::default() }))
        .await?
        .into_inner();
    println!(
        "drawer fit: {} hypotheses, {} edge points, {} chains, no-model {:?}",
        fit.hypotheses.len(),
        fit.edge_points,
        fit.chains,
        fit.no_model_reason
    );
    assert!(fit.edge_points > 0 && fit.chains > 0);
    assert!(fit.hypotheses.is_empty() != fit.no_model_reason.is_empty());

    // Track the lever handle while it turns; the joint is estimated from the motion.
    let lever_truth = part_pixels(&frame, &scene, "lever");
    let lsel = perception
        .select(request(SelectRequest {
            selection_id: 0,
            frame_id: frame.frame_id,
            op: SelectOp::Add as i32,
            rect: Some(rough_rect_around(&lever_truth, 640)),
            view: None,
        }))
        .await?
        .into_inner();
    let lsugg = perception
        .suggest_segments(request(SuggestSegmentsRequest { selection_id: lsel.selection_id, ..Default::default() }))
        .await?
        .into_inner();
    let lever_iou = lsugg.suggestions.first().map_or(0.0, |b| iou(&b.indices, &lever_truth));
    println!("lever handle: IoU {lever_iou:.3}");
    let lever = scene.mechanisms.iter().find(|m| m.name == "lever").ok_or_else(|| anyhow::anyhow!("no lever"))?;
    let mut track = perception
        .track_segment(request(TrackSegmentRequest {
            selection_id: lsel.selection_id,
            max_frames: 30,
            supervisor_axis_direction: lever.axis_direction_in_base,
            supervisor_axis_point: lever.axis_origin_in_base,
            ..Default::default()
        }))
        .await?
        .into_inner();
    // 0.6 rad over 3 simulated seconds (30 frames at 10 Hz): 11.5 deg/s.
    sim.animate(request(AnimateRequest {
        joints: vec![JointAnimation {
            name: "lever".into(),
            trajectory: Some(JointTrajectory {
                kind: Some(joint_trajectory::Kind::Linear(LinearMotion {
                    from: lever.joint_value,
                    to: lever.joint_value - 0.6,
                    start_s: 0.0,
                    duration_s: 3.0,
                })),
            }),
        }],
    }))
    .await?;
    let mut last = None;
    while let Some(u) = tokio::time::timeout(Duration::from_secs(120), track.next()).await? {
        let u = u?;
        println!(
            "track frame {} {:?} fitness {:.2} rmse {:.4} {}",
            u.frame_id,
            u.state(),
            u.fitness,
            u.inlier_rmse_m,
            u.reason
        );
        assert_ne!(u.state(), TrackState::Lost, "lost: {}", u.reason);
        last = Some(u);
    }
    let last = last.ok_or_else(|| anyhow::anyhow!("no track updates"))?;
    let joint = last.joint.ok_or_else(|| anyhow::anyhow!("no joint estimate"))?;
    println!(
        "lever: {:?} conf {:.2}, travel {:.3}, axis error vs supervisor {:.2} deg, {:.1} mm, {} samples ({})",
        joint.class(),
        joint.confidence,
        joint.travel,
        joint.supervisor_axis_error_rad.to_degrees(),
        joint.supervisor_axis_distance_m * 1e3,
        joint.samples,
        joint.reason
    );
    assert_eq!(joint.class(), JointClass::Revolute);
    assert!(joint.supervisor_axis_error_rad.to_degrees() < 5.0);
    // The axis line too: estimated from the pose at the segment's centroid, not at the first
    // camera's origin a metre away, where rotation noise becomes position noise.
    assert!(joint.supervisor_axis_distance_m < 0.008, "axis {:.1} mm off", joint.supervisor_axis_distance_m * 1e3);
    server.stop().await
}

/// The error's code and message, if the call failed.
fn code<T>(r: Result<tonic::Response<T>, tonic::Status>) -> Option<(tonic::Code, String)> {
    r.err().map(|s| (s.code(), s.message().to_string()))
}

/// The valve wheel through the whole service: its rim's Canny edges, lifted
/// with the nearest depth around each edge pixel, fit a circle whose axis is
/// the wheel's (the default valve sits at about 1.6 m; perception's
/// fitting_busy_box test holds the 3-degree median over seeded layouts).
#[tokio::test]
async fn the_valve_wheel_gives_a_revolute_axis_along_its_true_axis() -> anyhow::Result<()> {
    let server = sim_server(10.0).await?;
    let mut sim = server.simulator();
    let scene = sim.get_scene(request(GetSceneRequest {})).await?.into_inner();
    let frame = latest_frame(&server).await?;
    let mut perception = server.client();
    // The valve: a wheel, so a revolute axis along its true axis.
    let valve_truth = part_pixels(&frame, &scene, "valve");
    let vsel = perception
        .select(request(SelectRequest {
            selection_id: 0,
            frame_id: frame.frame_id,
            op: SelectOp::Add as i32,
            rect: Some(rough_rect_around(&valve_truth, 640)),
            view: None,
        }))
        .await?
        .into_inner();
    perception
        .suggest_segments(request(SuggestSegmentsRequest { selection_id: vsel.selection_id, ..Default::default() }))
        .await?;
    let vfit = perception
        .fit_joint_model(request(FitJointModelRequest { selection_id: vsel.selection_id, ..Default::default() }))
        .await?
        .into_inner();
    let valve = scene.mechanisms.iter().find(|m| m.name == "valve").ok_or_else(|| anyhow::anyhow!("no valve"))?;
    let want = valve.axis_direction_in_base.map(|v| [v.x, v.y, v.z]).unwrap_or_default();
    let best = vfit.hypotheses.first().ok_or_else(|| anyhow::anyhow!("valve: no model ({})", vfit.no_model_reason))?;
    assert_eq!(best.kind(), JointKind::Revolute);
    let got = best.axis_direction_in_base.map(|v| [v.x, v.y, v.z]).unwrap_or_default();
    println!("valve axis error {:.2} deg, radius {:.4} m: {}", angle_deg(got, want), best.radius_m, best.evidence);
    assert!(angle_deg(got, want) < 5.0, "valve axis {got:?} vs truth {want:?}");

    server.stop().await
}

#[tokio::test]
async fn affordance_calls_refuse_bad_and_out_of_order_requests() -> anyhow::Result<()> {
    let server = sim_server(10.0).await?;
    let frame = latest_frame(&server).await?;
    let mut c = server.client();
    let rect = PixelRect { u_min: 100.0, v_min: 100.0, u_max: 200.0, v_max: 200.0 };
    let r = code(c.select(request(SelectRequest { op: 0, rect: Some(rect), ..Default::default() })).await);
    assert_eq!(r.as_ref().map(|r| r.0), Some(tonic::Code::InvalidArgument), "{r:?}");
    let bad = PixelRect { u_max: 50.0, ..rect };
    let r = code(
        c.select(request(SelectRequest { op: SelectOp::Add as i32, rect: Some(bad), ..Default::default() })).await,
    );
    assert!(r.as_ref().is_some_and(|r| r.0 == tonic::Code::InvalidArgument && r.1.contains("rect.u_max")), "{r:?}");
    let r = code(
        c.select(request(SelectRequest {
            selection_id: 999,
            op: SelectOp::Add as i32,
            rect: Some(rect),
            ..Default::default()
        }))
        .await,
    );
    assert_eq!(r.map(|r| r.0), Some(tonic::Code::NotFound));
    let r = code(
        c.select(request(SelectRequest {
            frame_id: frame.frame_id + 1000,
            op: SelectOp::Add as i32,
            rect: Some(rect),
            ..Default::default()
        }))
        .await,
    );
    assert_eq!(r.map(|r| r.0), Some(tonic::Code::NotFound));
    let sel = c
        .select(request(SelectRequest {
            frame_id: frame.frame_id,
            op: SelectOp::Add as i32,
            rect: Some(rect),
            ..Default::default()
        }))
        .await?
        .into_inner();
    let r = code(c.step_suggestion(request(StepSuggestionRequest { selection_id: sel.selection_id, step: 1 })).await);
    assert_eq!(r.map(|r| r.0), Some(tonic::Code::FailedPrecondition));
    let r = code(
        c.fit_joint_model(request(FitJointModelRequest { selection_id: sel.selection_id, ..Default::default() })).await,
    );
    assert_eq!(r.map(|r| r.0), Some(tonic::Code::FailedPrecondition));
    let r = c
        .track_segment(request(TrackSegmentRequest { selection_id: sel.selection_id, ..Default::default() }))
        .await
        .err();
    assert_eq!(r.map(|s| s.code()), Some(tonic::Code::FailedPrecondition));
    // Clearing empties the selection; suggesting on it then names the selection.
    let cleared = c
        .select(request(SelectRequest {
            selection_id: sel.selection_id,
            op: SelectOp::Clear as i32,
            ..Default::default()
        }))
        .await?
        .into_inner();
    assert_eq!(cleared.selected_points, 0);
    let r = code(
        c.suggest_segments(request(SuggestSegmentsRequest { selection_id: sel.selection_id, ..Default::default() }))
            .await,
    );
    assert!(r.as_ref().is_some_and(|r| r.0 == tonic::Code::InvalidArgument && r.1.contains("selection_id")), "{r:?}");
    let r = code(c.step_suggestion(request(StepSuggestionRequest { selection_id: sel.selection_id, step: 2 })).await);
    assert_eq!(r.map(|r| r.0), Some(tonic::Code::FailedPrecondition));
    server.stop().await
}

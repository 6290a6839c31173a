//! The simulated busy box as the service's frame source, its controls, and
//! recordings that replay bit-identically through the same frame path.

use std::time::Duration;

use surrogate_compute::BackendChoice;
use surrogate_proto::v1::{
    FrameContent, FrameView, GetFrameRequest, GetFrameSourceRequest, GetSceneRequest, JointAnimation, JointTarget,
    JointTrajectory, LinearMotion, SetJointsRequest, StreamFramesRequest, frame_view, joint_trajectory,
};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::replay::ReplayConfig;
use surrogate_service::sources::sim::record;
use surrogate_service::sources::sim::{SimConfig, SimHandle};
use surrogate_tests::{CLOUDS_DIR, TestServer, request};
use tokio_stream::StreamExt as _;
use tonic_types::StatusExt as _;

fn sim_config(rate_hz: f64) -> SimConfig {
    SimConfig { seed: 7, rate_hz, ..SimConfig::default() }
}

fn truth_view() -> Option<FrameView> {
    Some(FrameView {
        content: FrameContent::Images as i32,
        include_labels: true,
        include_truth: true,
        ..FrameView::default()
    })
}

#[tokio::test]
async fn the_simulator_streams_frames_with_truth_and_obeys_its_controls() -> anyhow::Result<()> {
    let config = ServerConfig { source: SourceConfig::Sim(sim_config(20.0)), ..ServerConfig::default() };
    let server = TestServer::with_config(BackendChoice::Cpu, config).await?;
    let mut sim = server.simulator();
    let scene = sim.get_scene(request(GetSceneRequest {})).await?.into_inner();
    let names: Vec<&str> = scene.mechanisms.iter().map(|m| m.name.as_str()).collect();
    for want in ["lever", "valve", "steering_wheel", "box_flap", "drawer", "soda_box", "faucet"] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    assert_eq!(scene.seed, 7);
    assert!(scene.labels.iter().enumerate().all(|(i, l)| l.id as usize == i));
    let k = scene.camera_info.as_ref().map(|c| c.k.clone()).unwrap_or_default();
    assert_eq!(k, vec![525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]);

    let mut stream = server
        .frames()
        .stream_frames(request(StreamFramesRequest { max_rate_hz: 0.0, view: truth_view() }))
        .await?
        .into_inner();
    let mut last_id = 0;
    for _ in 0..3 {
        let msg = tokio::time::timeout(Duration::from_secs(30), stream.next())
            .await?
            .ok_or_else(|| anyhow::anyhow!("ended"))??;
        let f = msg.frame.ok_or_else(|| anyhow::anyhow!("no frame"))?;
        assert!(f.frame_id > last_id);
        last_id = f.frame_id;
        assert_eq!(f.source, "sim");
        let depth = f.depth.ok_or_else(|| anyhow::anyhow!("no depth"))?;
        assert_eq!((depth.width, depth.height, depth.encoding.as_str()), (640, 480, "16UC1"));
        let labels = f.labels.ok_or_else(|| anyhow::anyhow!("no labels"))?;
        assert_eq!((labels.encoding.as_str(), labels.data.len()), ("mono16", 640 * 480 * 2));
        assert_eq!(f.color.map(|c| c.data.len()), Some(640 * 480 * 3));
        let truth = f.truth.ok_or_else(|| anyhow::anyhow!("no truth"))?;
        assert_eq!(truth.mechanisms.len(), scene.mechanisms.len());
        assert!(f.base_from_camera.is_some());
    }
    drop(stream);

    // Set a joint: later frames carry the new value.
    let lever = scene.mechanisms.iter().find(|m| m.name == "lever").ok_or_else(|| anyhow::anyhow!("no lever"))?;
    let target = lever.lower + 0.75 * (lever.upper - lever.lower);
    sim.set_joints(request(SetJointsRequest { joints: vec![JointTarget { name: "lever".into(), value: target }] }))
        .await?;
    let after = server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: truth_view() })).await?;
    let id = after.into_inner().frame.map_or(0, |f| f.frame_id);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let value = loop {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let f = server
            .frames()
            .get_frame(request(GetFrameRequest { frame_id: 0, view: truth_view() }))
            .await?
            .into_inner()
            .frame;
        let f = f.ok_or_else(|| anyhow::anyhow!("no frame"))?;
        if f.frame_id > id + 1 {
            break f.truth.and_then(|t| t.mechanisms.into_iter().find(|m| m.name == "lever")).map(|m| m.joint_value);
        }
        anyhow::ensure!(tokio::time::Instant::now() < deadline, "no new frames");
    };
    assert_eq!(value, Some(target));

    // Out of range, unknown and repeated joints: INVALID_ARGUMENT naming the entry; nothing changes.
    for (joints, field) in [
        (vec![JointTarget { name: "lever".into(), value: lever.upper + 1.0 }], "joints[0].value"),
        (
            vec![JointTarget { name: "drawer".into(), value: 0.0 }, JointTarget { name: "nope".into(), value: 0.0 }],
            "joints[1].name",
        ),
        (vec![JointTarget { name: "lever".into(), value: f64::NAN }], "joints[0].value"),
    ] {
        let status = sim
            .set_joints(request(SetJointsRequest { joints }))
            .await
            .err()
            .ok_or_else(|| anyhow::anyhow!("accepted"))?;
        assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
        let v = status.get_details_bad_request().map(|b| b.field_violations).unwrap_or_default();
        assert_eq!(v.first().map(|v| v.field.as_str()), Some(field), "{status:?}");
    }
    let now = sim.get_scene(request(GetSceneRequest {})).await?.into_inner();
    let lever_now = now.mechanisms.iter().find(|m| m.name == "lever").map(|m| m.joint_value);
    assert_eq!(lever_now, Some(target), "a refused request changed nothing");

    // Animate: a trajectory leaving the limits is refused as a whole; a valid one moves the joint.
    let linear = |from: f64, to: f64| JointTrajectory {
        kind: Some(joint_trajectory::Kind::Linear(LinearMotion { from, to, start_s: 0.0, duration_s: 0.5 })),
    };
    let status = sim
        .animate(request(surrogate_proto::v1::AnimateRequest {
            joints: vec![JointAnimation {
                name: "lever".into(),
                trajectory: Some(linear(lever.lower, lever.upper + 0.5)),
            }],
        }))
        .await
        .err();
    assert_eq!(status.map(|s| s.code()), Some(tonic::Code::InvalidArgument));
    let start = sim
        .animate(request(surrogate_proto::v1::AnimateRequest {
            joints: vec![JointAnimation { name: "lever".into(), trajectory: Some(linear(lever.lower, lever.upper)) }],
        }))
        .await?
        .into_inner()
        .start_time_s;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let s = sim.get_scene(request(GetSceneRequest {})).await?.into_inner();
        let v = s.mechanisms.iter().find(|m| m.name == "lever").map_or(f64::NAN, |m| m.joint_value);
        if s.time_s > start + 0.6 {
            assert!((v - lever.upper).abs() < 1e-9, "lever at {v} after its animation, expected {}", lever.upper);
            break;
        }
        anyhow::ensure!(tokio::time::Instant::now() < deadline, "the animation did not finish");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    // A CLOUD view of a simulator frame, voxel-downsampled, with colour.
    let cloud = server
        .frames()
        .get_frame(request(GetFrameRequest {
            frame_id: 0,
            view: Some(FrameView {
                content: FrameContent::Cloud as i32,
                downsample: Some(frame_view::Downsample::VoxelGrid(surrogate_proto::v1::VoxelGrid {
                    leaf_size_m: 0.01,
                })),
                ..FrameView::default()
            }),
        }))
        .await?
        .into_inner();
    let c = cloud.frame.and_then(|f| f.cloud).ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert!(c.width > 2000, "{} voxels of 1 cm", c.width);
    server.stop().await
}

#[tokio::test]
async fn without_the_simulator_its_calls_are_failed_precondition() -> anyhow::Result<()> {
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let status = server.simulator().get_scene(request(GetSceneRequest {})).await.err();
    assert_eq!(status.as_ref().map(|s| s.code()), Some(tonic::Code::FailedPrecondition));
    assert!(status.map(|s| s.message().contains("--source sim")).unwrap_or(false));
    let status = server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: None })).await.err();
    assert_eq!(status.map(|s| s.code()), Some(tonic::Code::NotFound));
    server.stop().await
}

/// Wait until the store has seen `n` frames.
async fn wait_for_frames(server: &TestServer, n: u64) -> anyhow::Result<()> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let s = server.frames().get_frame_source(request(GetFrameSourceRequest {})).await?.into_inner();
        if s.frames_received >= n {
            return Ok(());
        }
        anyhow::ensure!(tokio::time::Instant::now() < deadline, "only {} of {n} frames arrived", s.frames_received);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test]
async fn a_recording_replays_bit_identically_to_what_the_simulator_rendered() -> anyhow::Result<()> {
    const FRAMES: u64 = 8;
    let dir = tempfile::tempdir()?;
    let rec = dir.path().join("rec");
    let mut config = sim_config(30.0);
    config.script = "lever=linear:0:0.6:0.2,drawer=sine:0.1:0.05:0.5".parse()?;
    record(&rec, &config, FRAMES, |_| {})?;
    for f in ["rgb.txt", "depth.txt", "labels.txt", "truth.jsonl", "groundtruth.txt", "surrogate.json"] {
        assert!(rec.join(f).is_file(), "{f} missing");
    }

    // The same frames rendered directly.
    let sim = SimHandle::new(&config)?;
    let direct: Vec<_> = (0..FRAMES).map(|_| sim.step()).collect();

    let mut replays = Vec::new();
    for _ in 0..2 {
        let replay = ReplayConfig { path: rec.clone(), speed: 20.0, ..ReplayConfig::default() };
        let config =
            ServerConfig { source: SourceConfig::Replay(replay), ring_capacity: 16, ..ServerConfig::default() };
        let server = TestServer::with_config(BackendChoice::Cpu, config).await?;
        wait_for_frames(&server, FRAMES).await?;
        let mut frames = Vec::new();
        for id in 1..=FRAMES {
            let f = server
                .frames()
                .get_frame(request(GetFrameRequest { frame_id: id, view: truth_view() }))
                .await?
                .into_inner();
            frames.push(f.frame.ok_or_else(|| anyhow::anyhow!("no frame {id}"))?);
        }
        server.stop().await?;
        replays.push(frames);
    }
    assert_eq!(replays[0], replays[1], "two replays are identical");
    for (i, (f, d)) in replays[0].iter().zip(&direct).enumerate() {
        let depth = f.depth.as_ref().ok_or_else(|| anyhow::anyhow!("no depth"))?;
        assert_eq!(depth.encoding, "16UC1", "frame {i}: the simulator's whole millimetres survive the TUM file");
        let replayed: Vec<f32> = depth
            .data
            .chunks_exact(2)
            .map(|b| surrogate_compute::types::metres_from_raw_depth(u16::from_le_bytes([b[0], b[1]]), 1000.0))
            .collect();
        assert_eq!(replayed.len(), d.depth_m.len());
        let same_depth =
            replayed.iter().zip(&d.depth_m).all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
        assert!(same_depth, "frame {i}: depth differs");
        assert_eq!(f.color.as_ref().map(|c| c.data.to_vec()), Some(d.rgb.clone()), "frame {i}: colour");
        let labels: Vec<u16> = f
            .labels
            .as_ref()
            .map(|l| l.data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect())
            .unwrap_or_default();
        assert_eq!(labels, d.labels, "frame {i}: labels");
        let truth = f.truth.as_ref().ok_or_else(|| anyhow::anyhow!("no truth"))?;
        assert_eq!(truth.frame_index, d.truth.frame_index);
        let lever = truth.mechanisms.iter().find(|m| m.name == "lever").map(|m| m.joint_value);
        let direct_lever = d.truth.mechanisms.iter().find(|m| m.name == "lever").map(|m| m.joint_value);
        assert_eq!(lever, direct_lever, "frame {i}: truth");
        assert_eq!(f.sequence, i as u64);
    }
    // The lever really moved across the recording.
    let first = direct[0].truth.mechanisms.iter().find(|m| m.name == "lever").map_or(0.0, |m| m.joint_value);
    let last =
        direct[FRAMES as usize - 1].truth.mechanisms.iter().find(|m| m.name == "lever").map_or(0.0, |m| m.joint_value);
    assert!(last - first > 0.3, "lever {first} -> {last}");
    Ok(())
}

#[tokio::test]
async fn a_pcd_cloud_replays_as_one_coloured_organised_frame() -> anyhow::Result<()> {
    let path = format!("{CLOUDS_DIR}table_scene_mug_stereo_textured.pcd");
    let replay = ReplayConfig { path: path.into(), ..ReplayConfig::default() };
    let config = ServerConfig { source: SourceConfig::Replay(replay), ..ServerConfig::default() };
    let server = TestServer::with_config(BackendChoice::Cpu, config).await?;
    wait_for_frames(&server, 1).await?;
    let f = server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: None })).await?.into_inner();
    let cloud = f.frame.and_then(|f| f.cloud).ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((cloud.width, cloud.height), (640, 480));
    assert!(cloud.fields.iter().any(|f| f.name == "rgb"));
    server.stop().await
}

#[tokio::test]
async fn a_ply_cloud_and_a_plain_tum_folder_replay_through_the_same_path() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    // PLY: PCL's bunny, converted.
    let pcd = surrogate_formats::read_pcd(format!("{CLOUDS_DIR}bun0.pcd"))?;
    let ply = surrogate_formats::ply::PlyCloud::from_pcd(&pcd)?;
    let ply_path = dir.path().join("bun0.ply");
    surrogate_formats::ply::write_ply(&ply_path, &ply, surrogate_formats::ply::PlyEncoding::BinaryLittleEndian)?;
    let config = ServerConfig {
        source: SourceConfig::Replay(ReplayConfig { path: ply_path, ..ReplayConfig::default() }),
        ..ServerConfig::default()
    };
    let server = TestServer::with_config(BackendChoice::Cpu, config).await?;
    wait_for_frames(&server, 1).await?;
    let f = server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: None })).await?.into_inner();
    let cloud = f.frame.and_then(|f| f.cloud).ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((cloud.width, cloud.height), (pcd.width(), 1));
    let first = f32::from_le_bytes([cloud.data[0], cloud.data[1], cloud.data[2], cloud.data[3]]);
    assert_eq!(first.to_bits(), pcd.xyz()?[0][0].to_bits());
    server.stop().await?;

    // A TUM folder without our metadata: Kinect default intrinsics, no labels or truth.
    let rec = dir.path().join("rec");
    record(&rec, &sim_config(30.0), 3, |_| {})?;
    for extra in ["surrogate.json", "truth.jsonl"] {
        std::fs::remove_file(rec.join(extra))?;
    }
    let config = ServerConfig {
        source: SourceConfig::Replay(ReplayConfig { path: rec, speed: 10.0, ..ReplayConfig::default() }),
        ..ServerConfig::default()
    };
    let server = TestServer::with_config(BackendChoice::Cpu, config).await?;
    wait_for_frames(&server, 3).await?;
    let f = server.frames().get_frame(request(GetFrameRequest { frame_id: 2, view: truth_view() })).await?.into_inner();
    let f = f.frame.ok_or_else(|| anyhow::anyhow!("no frame"))?;
    assert!(f.labels.is_none() && f.truth.is_none());
    let k = f.camera_info.map(|c| c.k).unwrap_or_default();
    assert_eq!(k[0], 525.0);
    assert_eq!(f.depth.map(|d| (d.width, d.height)), Some((640, 480)));
    // The replay ends after the last frame (not looped): still 3 frames later.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let src = server.frames().get_frame_source(request(GetFrameSourceRequest {})).await?.into_inner();
    assert_eq!(src.frames_received, 3);
    server.stop().await
}

#[tokio::test]
async fn a_bad_replay_path_fails_the_start_up_with_a_clear_error() -> anyhow::Result<()> {
    for path in ["/nonexistent/cloud.pcd", "/nonexistent/dir/", "Cargo.toml"] {
        let config = ServerConfig {
            source: SourceConfig::Replay(ReplayConfig { path: path.into(), ..ReplayConfig::default() }),
            ..ServerConfig::default()
        };
        let engine = surrogate_compute::Engine::cpu();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let err = surrogate_service::serve_with_listener(listener, engine, config, async {}).await.err();
        let text = format!("{:#}", err.ok_or_else(|| anyhow::anyhow!("{path}: started"))?);
        assert!(text.contains("replay"), "{path}: {text}");
    }
    Ok(())
}

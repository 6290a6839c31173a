//! Frames end to end over a real loopback server: a robot-side client
//! pushing frames and other clients streaming them out see the same ids, a
//! slow client skips frames under bounded memory, bad frames are refused
//! without losing accepted ones, and frames are fetched by id.

use std::time::Duration;

use bytes::Bytes;
use surrogate_compute::{BackendChoice, Intrinsics};
use surrogate_proto::convert;
use surrogate_proto::v1::{
    FrameContent, FrameView, GetFrameRequest, GetFrameSourceRequest, PushFramesRequest, RgbdFrame, StreamFramesRequest,
    StreamFramesResponse, frame_view,
};
use surrogate_service::server::ServerConfig;
use surrogate_service::sources::SourceConfig;
use surrogate_tests::{TestServer, request};
use tokio_stream::StreamExt as _;
use tonic_types::StatusExt as _;

/// A synthetic frame: depth 16UC1 ramp (some zeros), rgb8 pattern.
fn frame(width: u32, height: u32, sequence: u64) -> RgbdFrame {
    let k = Intrinsics {
        width,
        height,
        fx: 525.0 * width as f64 / 640.0,
        fy: 525.0 * width as f64 / 640.0,
        cx: (width as f64 - 1.0) / 2.0,
        cy: (height as f64 - 1.0) / 2.0,
    };
    let n = (width * height) as usize;
    let depth: Vec<u8> = (0..n)
        .flat_map(|i| {
            let mm: u16 = if i % 97 == 0 { 0 } else { 800 + ((i as u64 + sequence) % 1000) as u16 };
            mm.to_le_bytes()
        })
        .collect();
    let rgb: Vec<u8> = (0..n).flat_map(|i| [(i % 251) as u8, (sequence % 256) as u8, (i / 7 % 256) as u8]).collect();
    let image = |encoding: &str, bpp: u32, data: Vec<u8>| {
        convert::encode_image("camera", None, width, height, encoding, bpp, data)
    };
    RgbdFrame {
        sequence,
        camera_info: Some(convert::encode_intrinsics(&k, "camera")),
        depth: Some(image("16UC1", 2, depth)),
        color: Some(image("rgb8", 3, rgb)),
        ..RgbdFrame::default()
    }
}

fn push_config(ring: usize) -> ServerConfig {
    ServerConfig { source: SourceConfig::Push, ring_capacity: ring, ..ServerConfig::default() }
}

fn images_view() -> Option<FrameView> {
    Some(FrameView { content: FrameContent::Images as i32, ..FrameView::default() })
}

#[tokio::test]
async fn pushed_frames_reach_a_streaming_client_with_the_same_ids() -> anyhow::Result<()> {
    let server = TestServer::with_config(BackendChoice::Cpu, push_config(8)).await?;
    let mut stream = server
        .frames()
        .stream_frames(request(StreamFramesRequest { max_rate_hz: 0.0, view: images_view() }))
        .await?
        .into_inner();
    let (tx, rx) = tokio::sync::mpsc::channel::<PushFramesRequest>(1);
    let mut pusher = server.frames();
    let push =
        tokio::spawn(async move { pusher.push_frames(request(tokio_stream::wrappers::ReceiverStream::new(rx))).await });
    let mut seen = Vec::new();
    for seq in 0..30u64 {
        tx.send(PushFramesRequest { frame: Some(frame(64, 48, seq)) }).await?;
        // Lock step: the next frame goes out once this one came back.
        let msg: StreamFramesResponse = tokio::time::timeout(Duration::from_secs(20), stream.next())
            .await?
            .ok_or_else(|| anyhow::anyhow!("stream ended"))??;
        let f = msg.frame.ok_or_else(|| anyhow::anyhow!("no frame"))?;
        assert_eq!(msg.frames_skipped, 0);
        assert_eq!(f.sequence, seq);
        assert!(f.source.starts_with("push:"), "{}", f.source);
        let depth = f.depth.ok_or_else(|| anyhow::anyhow!("no depth"))?;
        assert_eq!(depth.encoding, "16UC1", "millimetre depth goes out as it came in");
        assert_eq!(depth.data, frame(64, 48, seq).depth.map(|d| d.data).unwrap_or_default(), "depth bytes kept");
        assert_eq!(f.color.map(|c| c.data), frame(64, 48, seq).color.map(|c| c.data), "colour bytes kept");
        seen.push(f.frame_id);
    }
    drop(tx);
    let summary = push.await??.into_inner();
    assert_eq!(summary.frames_accepted, 30);
    assert_eq!((summary.first_frame_id, summary.last_frame_id), (1, 30));
    assert_eq!(seen, (1..=30).collect::<Vec<_>>(), "the streaming client saw exactly the pushed ids");

    // The ring kept the newest 8; older ids are NOT_FOUND, the latest is 30.
    let src = server.frames().get_frame_source(request(GetFrameSourceRequest {})).await?.into_inner();
    assert_eq!((src.source.as_str(), src.ring_len, src.oldest_frame_id, src.latest_frame_id), ("push", 8, 23, 30));
    let got = server.frames().get_frame(request(GetFrameRequest { frame_id: 25, view: images_view() })).await?;
    assert_eq!(got.into_inner().frame.map(|f| f.sequence), Some(24));
    let latest = server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: images_view() })).await?;
    assert_eq!(latest.into_inner().frame.map(|f| f.frame_id), Some(30));
    let gone = server.frames().get_frame(request(GetFrameRequest { frame_id: 3, view: None })).await.err();
    assert_eq!(gone.as_ref().map(|s| s.code()), Some(tonic::Code::NotFound));
    assert!(gone.map(|s| s.message().contains("23..=30")).unwrap_or(false));
    server.stop().await
}

/// Resident memory of this process (server and clients), in bytes.
fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

#[tokio::test]
async fn a_slow_client_skips_frames_and_memory_stays_bounded() -> anyhow::Result<()> {
    const RING: usize = 6;
    let server = TestServer::with_config(BackendChoice::Cpu, push_config(RING)).await?;
    let mut slow = server
        .frames()
        .stream_frames(request(StreamFramesRequest { max_rate_hz: 0.0, view: images_view() }))
        .await?
        .into_inner();
    let reader = tokio::spawn(async move {
        let mut got: Vec<(u64, u64)> = Vec::new();
        while let Some(Ok(msg)) = slow.next().await {
            let id = msg.frame.map_or(0, |f| f.frame_id);
            got.push((id, msg.frames_skipped));
            if id >= 240 {
                break;
            }
            // Far slower than the pusher.
            tokio::time::sleep(Duration::from_millis(40)).await;
        }
        got
    });
    let one = frame(640, 480, 0);
    let mut pusher = server.frames();
    let mut rss_after_warmup = 0;
    let (tx, rx) = tokio::sync::mpsc::channel::<PushFramesRequest>(2);
    let push =
        tokio::spawn(async move { pusher.push_frames(request(tokio_stream::wrappers::ReceiverStream::new(rx))).await });
    for seq in 0..240u64 {
        let mut f = one.clone();
        f.sequence = seq;
        tx.send(PushFramesRequest { frame: Some(f) }).await?;
        if seq == 60 {
            rss_after_warmup = rss_bytes();
        }
    }
    drop(tx);
    let summary = push.await??.into_inner();
    assert_eq!(summary.frames_accepted, 240);
    let rss_end = rss_bytes();
    let got = tokio::time::timeout(Duration::from_secs(60), reader).await??;

    // 240 frames of 1.5 MB went through; the slow client saw far fewer, each
    // message saying exactly how many it missed since the one before.
    assert!(got.len() < 120, "the slow client got {} of 240 frames", got.len());
    for pair in got.windows(2) {
        let ((a, _), (b, skipped)) = (pair[0], pair[1]);
        assert!(b > a, "ids increase: {a} then {b}");
        assert_eq!(b - a - 1, skipped, "frames_skipped between {a} and {b}");
    }
    assert_eq!(got.last().map(|g| g.0), Some(240), "the slow client still ends on the newest frame");
    let src = server.frames().get_frame_source(request(GetFrameSourceRequest {})).await?.into_inner();
    assert_eq!(src.ring_len as usize, RING);
    assert_eq!(src.ring_bytes, RING as u64 * 640 * 480 * (4 + 3), "ring holds f32 depth + rgb8 of {RING} frames");
    // Steady state: 180 more frames (270 MB) after warm-up may not grow the
    // process by more than a few frames' worth.
    let growth = rss_end.saturating_sub(rss_after_warmup);
    println!("rss after warm-up {} MB, at end {} MB", rss_after_warmup >> 20, rss_end >> 20);
    assert!(growth < 64 << 20, "memory grew by {} MB while frames streamed", growth >> 20);
    server.stop().await
}

#[tokio::test]
async fn bad_pushed_frames_are_refused_and_nothing_accepted_is_lost() -> anyhow::Result<()> {
    // Without the push source, PushFrames is refused up front.
    let sim_less = TestServer::with_backend(BackendChoice::Cpu).await?;
    let err = sim_less
        .frames()
        .push_frames(request(tokio_stream::iter(vec![PushFramesRequest { frame: Some(frame(8, 6, 0)) }])))
        .await
        .err();
    assert_eq!(err.as_ref().map(|s| s.code()), Some(tonic::Code::FailedPrecondition));
    assert!(err.map(|s| s.message().contains("--source push")).unwrap_or(false));
    sim_less.stop().await?;

    let server = TestServer::with_config(BackendChoice::Cpu, push_config(8)).await?;
    type Corrupt = Box<dyn Fn(&mut RgbdFrame)>;
    let cases: Vec<(&str, Corrupt)> = vec![
        (
            "frame[2].depth.step",
            Box::new(|f| {
                if let Some(d) = f.depth.as_mut() {
                    d.step = 3
                }
            }),
        ),
        ("frame[2].camera_info", Box::new(|f| f.camera_info = None)),
        (
            "frame[2].color.encoding",
            Box::new(|f| {
                if let Some(c) = f.color.as_mut() {
                    c.encoding = "yuv422".into()
                }
            }),
        ),
        (
            "frame[2].color.width",
            Box::new(|f| {
                if let Some(c) = f.color.as_mut() {
                    c.width = 4;
                    c.step = 12;
                    c.data = Bytes::from(vec![0; 12 * 6])
                }
            }),
        ),
        (
            "frame[2].depth.encoding",
            Box::new(|f| {
                if let Some(d) = f.depth.as_mut() {
                    d.encoding = "8UC1".into()
                }
            }),
        ),
        (
            "frame[2].depth",
            Box::new(|f| {
                f.depth = None;
            }),
        ),
        ("frame[2].timestamp", Box::new(|f| f.timestamp = Some(prost_types::Timestamp { seconds: 1, nanos: -5 }))),
        (
            "frame[2].base_from_camera.rotation",
            Box::new(|f| {
                f.base_from_camera = Some(surrogate_proto::v1::Transform {
                    translation: None,
                    rotation: Some(surrogate_proto::v1::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 2.0 }),
                })
            }),
        ),
        ("frame[2]", Box::new(|_| {})), // replaced by a missing frame below
    ];
    let mut expected_last = 0u64;
    for (field, corrupt) in cases {
        let mut bad = frame(8, 6, 2);
        corrupt(&mut bad);
        let third = if field == "frame[2]" {
            PushFramesRequest { frame: None }
        } else {
            PushFramesRequest { frame: Some(bad) }
        };
        let msgs = vec![
            PushFramesRequest { frame: Some(frame(8, 6, 0)) },
            PushFramesRequest { frame: Some(frame(8, 6, 1)) },
            third,
            PushFramesRequest { frame: Some(frame(8, 6, 3)) },
        ];
        let status = server.frames().push_frames(request(tokio_stream::iter(msgs))).await.err();
        let status = status.ok_or_else(|| anyhow::anyhow!("{field}: accepted"))?;
        assert_eq!(status.code(), tonic::Code::InvalidArgument, "{field}: {status:?}");
        let violations = status.get_details_bad_request().map(|b| b.field_violations).unwrap_or_default();
        assert_eq!(violations.first().map(|v| v.field.as_str()), Some(field), "{status:?}");
        expected_last += 2;
        assert!(
            status.message().contains(&format!("accepted as ids {}..={expected_last}", expected_last - 1)),
            "{field}: {}",
            status.message()
        );
        // The two good frames before the bad one are in the ring.
        let f = server
            .frames()
            .get_frame(request(GetFrameRequest { frame_id: expected_last, view: images_view() }))
            .await?;
        assert_eq!(f.into_inner().frame.map(|f| f.sequence), Some(1));
    }
    let src = server.frames().get_frame_source(request(GetFrameSourceRequest {})).await?.into_inner();
    assert_eq!((src.frames_received, src.frames_rejected), (18, 9));

    // Views are validated too.
    let bad_view = FrameView {
        content: FrameContent::Images as i32,
        downsample: Some(frame_view::Downsample::Stride(surrogate_proto::v1::Stride { factor: 2 })),
        ..FrameView::default()
    };
    let err = server.frames().get_frame(request(GetFrameRequest { frame_id: 0, view: Some(bad_view) })).await.err();
    assert_eq!(err.map(|s| s.code()), Some(tonic::Code::InvalidArgument));
    let err =
        server.frames().stream_frames(request(StreamFramesRequest { max_rate_hz: f64::NAN, view: None })).await.err();
    assert_eq!(err.map(|s| s.code()), Some(tonic::Code::InvalidArgument));
    server.stop().await
}

#[tokio::test]
async fn cloud_views_unproject_and_downsample_with_colour() -> anyhow::Result<()> {
    let server = TestServer::with_config(BackendChoice::Cpu, push_config(4)).await?;
    server
        .frames()
        .push_frames(request(tokio_stream::iter(vec![PushFramesRequest { frame: Some(frame(64, 48, 0)) }])))
        .await?;
    let view = |downsample| FrameView { content: FrameContent::Cloud as i32, downsample, ..FrameView::default() };
    let full =
        server.frames().get_frame(request(GetFrameRequest { frame_id: 1, view: Some(view(None)) })).await?.into_inner();
    assert_eq!(full.backend, "cpu");
    let cloud = full.frame.and_then(|f| f.cloud).ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((cloud.width, cloud.height, cloud.point_step), (64, 48, 16));
    assert_eq!(cloud.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["x", "y", "z", "rgb"]);
    // Pixel (1, 0): depth 801 mm, colour (1, 0, 0).
    let p = &cloud.data[16..32];
    let z = f32::from_le_bytes([p[8], p[9], p[10], p[11]]);
    assert!((z - 0.801).abs() < 1e-6, "{z}");
    assert_eq!(u32::from_le_bytes([p[12], p[13], p[14], p[15]]), 0x01_00_00);
    let strided = server
        .frames()
        .get_frame(request(GetFrameRequest {
            frame_id: 1,
            view: Some(view(Some(frame_view::Downsample::Stride(surrogate_proto::v1::Stride { factor: 4 })))),
        }))
        .await?
        .into_inner();
    let c = strided.frame.and_then(|f| f.cloud).ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!((c.width, c.height), (16, 12));
    let voxel = server
        .frames()
        .get_frame(request(GetFrameRequest {
            frame_id: 1,
            view: Some(view(Some(frame_view::Downsample::VoxelGrid(surrogate_proto::v1::VoxelGrid {
                leaf_size_m: 0.05,
            })))),
        }))
        .await?
        .into_inner();
    let c = voxel.frame.and_then(|f| f.cloud).ok_or_else(|| anyhow::anyhow!("no cloud"))?;
    assert_eq!(c.height, 1);
    assert!(c.width > 10 && c.width < 64 * 48, "{} voxels", c.width);
    assert_eq!(c.point_step, 16, "voxel centroids carry their mean colour");
    server.stop().await
}

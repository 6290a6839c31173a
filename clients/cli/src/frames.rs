//! `surrogate-cli frames`: stream frames from the service and summarise
//! them (ids, skips, rate, valid depth, and the simulator's ground truth).

use std::time::{Duration, Instant};

use anyhow::Context as _;
use surrogate_proto::v1::frame_service_client::FrameServiceClient;
use surrogate_proto::v1::{FrameContent, FrameView, GetFrameSourceRequest, StreamFramesRequest};
use tokio_stream::StreamExt as _;
use tonic::transport::Channel;

/// Fraction of pixels with depth in a 16UC1 or 32FC1 image.
fn valid_depth_fraction(img: &surrogate_proto::v1::Image) -> f64 {
    let n = (img.width as usize * img.height as usize).max(1);
    let valid = match img.encoding.as_str() {
        "16UC1" => img.data.chunks_exact(2).filter(|b| u16::from_le_bytes([b[0], b[1]]) != 0).count(),
        "32FC1" => img
            .data
            .chunks_exact(4)
            .filter(|b| {
                let z = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                z.is_finite() && z > 0.0
            })
            .count(),
        _ => 0,
    };
    valid as f64 / n as f64
}

pub async fn frames(channel: Channel, count: u64, max_rate_hz: f64, deadline: Duration) -> anyhow::Result<()> {
    let mut client = FrameServiceClient::new(channel).max_decoding_message_size(crate::MAX_MESSAGE_BYTES);
    let mut req = tonic::Request::new(GetFrameSourceRequest {});
    req.set_timeout(crate::SHORT_DEADLINE);
    let src = client.get_frame_source(req).await.context("GetFrameSource")?.into_inner();
    println!("source {:?}: ring {} frames, {} received so far", src.source, src.ring_capacity, src.frames_received);

    let view = FrameView { content: FrameContent::Images as i32, include_truth: true, ..FrameView::default() };
    let mut stream = client
        .stream_frames(tonic::Request::new(StreamFramesRequest { max_rate_hz, view: Some(view) }))
        .await
        .context("StreamFrames")?
        .into_inner();
    let started = Instant::now();
    let (mut received, mut skipped) = (0u64, 0u64);
    let mut first_truth = None;
    let mut last_truth = None;
    println!("{:>8} {:>8} {:>8} {:>11} {:>10}", "frame", "seq", "skipped", "depth valid", "size");
    while received < count {
        let next = tokio::time::timeout(deadline, stream.next()).await.context("no frame within the deadline")?;
        let Some(msg) = next else { anyhow::bail!("the server ended the stream") };
        let msg = msg.context("StreamFrames")?;
        let Some(f) = msg.frame else { continue };
        received += 1;
        if received > 1 {
            skipped += msg.frames_skipped;
        }
        let (valid, size) = match &f.depth {
            Some(d) => (format!("{:.1}%", 100.0 * valid_depth_fraction(d)), format!("{}x{}", d.width, d.height)),
            None => ("-".into(), f.cloud.as_ref().map_or("-".into(), |c| format!("{} pts", c.width * c.height))),
        };
        println!("{:>8} {:>8} {:>8} {:>11} {:>10}", f.frame_id, f.sequence, msg.frames_skipped, valid, size);
        if let Some(t) = f.truth {
            if first_truth.is_none() {
                first_truth = Some(t.clone());
            }
            last_truth = Some(t);
        }
    }
    let secs = started.elapsed().as_secs_f64();
    println!("{received} frames in {secs:.2} s ({:.1} Hz), {skipped} skipped", received as f64 / secs.max(1e-9));
    if let (Some(a), Some(b)) = (first_truth, last_truth) {
        println!("ground truth, simulated t {:.2} s -> {:.2} s:", a.time_s, b.time_s);
        for (m0, m1) in a.mechanisms.iter().zip(&b.mechanisms) {
            println!(
                "  {:<15} {:>9.4} -> {:>9.4}   limits [{:.3}, {:.3}]",
                m0.name, m0.joint_value, m1.joint_value, m1.lower, m1.upper
            );
        }
    }
    Ok(())
}

//! Frames: the one path every source feeds (simulator, file replay, robot
//! push) and every consumer reads from (StreamFrames, GetFrame, later
//! segmentation and tracking).
//!
//! The store gives each frame the next id, keeps the latest frames in a ring
//! of fixed capacity and publishes them on a bounded broadcast channel. A
//! consumer that falls behind is told how many frames it missed
//! (`Lagged`) and goes on from the newest ones; nothing is ever queued
//! without bound, so memory is capped by the ring and the channel, however
//! slow the clients are.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use surrogate_compute::{Cloud, DepthImage, Intrinsics};
use surrogate_sim::FrameTruth;
use tokio::sync::broadcast;

/// Frames the ring keeps by default: half a second at 30 Hz, enough for a
/// tracker to catch up on a hiccup and for a client to name a recent frame.
pub const DEFAULT_RING_CAPACITY: usize = 16;

/// Frames a StreamFrames client may fall behind before it skips: small, so
/// a stalled client pins little memory.
pub const BROADCAST_CAPACITY: usize = 4;

/// What a frame carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// A depth image with optional registered colour and ground-truth labels.
    Rgbd {
        intrinsics: Intrinsics,
        depth: DepthImage,
        /// Every depth value is a whole number of millimetres (canonically
        /// converted), so it can be sent as 16UC1 without loss.
        depth_is_mm: bool,
        /// rgb8, row-major, same size as the depth.
        rgb: Option<Vec<u8>>,
        /// Ground-truth part labels (simulator), same size as the depth.
        labels: Option<Vec<u16>>,
    },
    /// A point cloud (PCD or PLY replay), organised or not, with optional
    /// per-point colour.
    Cloud { cloud: Cloud, rgb: Option<Vec<[u8; 3]>> },
}

impl Payload {
    /// Bytes of pixel and point data, for the ring's memory accounting.
    pub fn data_bytes(&self) -> usize {
        match self {
            Payload::Rgbd { depth, rgb, labels, .. } => {
                depth.depth_m.len() * 4 + rgb.as_ref().map_or(0, Vec::len) + labels.as_ref().map_or(0, |l| l.len() * 2)
            }
            Payload::Cloud { cloud, rgb } => cloud.points.len() * 12 + rgb.as_ref().map_or(0, |c| c.len() * 3),
        }
    }
}

/// One frame, immutable once ingested (shared as `Arc<Frame>`).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Set by the store: strictly increasing from 1.
    pub id: u64,
    /// Acquisition time.
    pub timestamp: prost_types::Timestamp,
    /// "sim", "replay:PATH", "push:PEER".
    pub source: Arc<str>,
    /// The source's own counter.
    pub sequence: u64,
    pub payload: Payload,
    pub base_from_camera: Option<Isometry3<f64>>,
    /// Ground truth, for simulator frames and their recordings.
    pub truth: Option<Arc<FrameTruth>>,
}

/// The ring's and the counters' state, for GetFrameSource.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreStats {
    pub ring_capacity: usize,
    pub ring_len: usize,
    pub oldest_frame_id: u64,
    pub latest_frame_id: u64,
    pub frames_received: u64,
    pub frames_rejected: u64,
    pub ring_bytes: u64,
    pub measured_rate_hz: f64,
    pub stream_clients: usize,
}

/// A frame id that is not (or no longer) in the ring.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("frame {requested} is not in the ring (it holds frames {oldest}..={latest})")]
pub struct FrameNotFound {
    pub requested: u64,
    pub oldest: u64,
    pub latest: u64,
}

#[derive(Debug)]
struct Ring {
    frames: VecDeque<Arc<Frame>>,
    next_id: u64,
    received: u64,
    rejected: u64,
    bytes: u64,
    /// Arrival times of the last frames, for the measured rate.
    arrivals: VecDeque<Instant>,
}

/// The frame store; share it as `Arc<FrameStore>`.
#[derive(Debug)]
pub struct FrameStore {
    source: String,
    capacity: usize,
    ring: Mutex<Ring>,
    tx: broadcast::Sender<Arc<Frame>>,
}

const RATE_WINDOW: usize = 30;

impl FrameStore {
    /// `source` names what feeds the store ("sim", "push", ...).
    pub fn new(source: impl Into<String>, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let (tx, _) = broadcast::channel(BROADCAST_CAPACITY);
        Self {
            source: source.into(),
            capacity,
            ring: Mutex::new(Ring {
                frames: VecDeque::with_capacity(capacity),
                next_id: 1,
                received: 0,
                rejected: 0,
                bytes: 0,
                arrivals: VecDeque::with_capacity(RATE_WINDOW),
            }),
            tx,
        }
    }

    pub fn source(&self) -> &str {
        &self.source
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// A poisoned lock only means a panic elsewhere while holding it; the
    /// ring is still consistent (every update is a few plain assignments).
    fn lock(&self) -> MutexGuard<'_, Ring> {
        self.ring.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Give `frame` the next id, keep it and publish it. The id assignment,
    /// the ring and the publication happen under one lock, so subscribers see
    /// ids in order and [`subscribe`](Self::subscribe) never misses or
    /// repeats a frame.
    pub fn ingest(&self, mut frame: Frame) -> Arc<Frame> {
        let mut ring = self.lock();
        frame.id = ring.next_id;
        ring.next_id += 1;
        ring.received += 1;
        let frame = Arc::new(frame);
        ring.bytes += frame.payload.data_bytes() as u64;
        ring.frames.push_back(Arc::clone(&frame));
        while ring.frames.len() > self.capacity {
            if let Some(old) = ring.frames.pop_front() {
                ring.bytes -= old.payload.data_bytes() as u64;
            }
        }
        if ring.arrivals.len() == RATE_WINDOW {
            ring.arrivals.pop_front();
        }
        ring.arrivals.push_back(Instant::now());
        // No receivers is fine: nobody is streaming.
        let _ = self.tx.send(Arc::clone(&frame));
        frame
    }

    /// Count a pushed frame that failed validation.
    pub fn note_rejected(&self) {
        self.lock().rejected += 1;
    }

    /// The latest frame, if any.
    pub fn latest(&self) -> Option<Arc<Frame>> {
        self.lock().frames.back().cloned()
    }

    /// Frame `id` from the ring; 0 = the latest.
    pub fn get(&self, id: u64) -> Result<Arc<Frame>, FrameNotFound> {
        let ring = self.lock();
        let oldest = ring.frames.front().map_or(0, |f| f.id);
        let latest = ring.frames.back().map_or(0, |f| f.id);
        let found = if id == 0 {
            ring.frames.back().cloned()
        } else if id >= oldest && id <= latest {
            // Ids in the ring are consecutive.
            ring.frames.get((id - oldest) as usize).cloned()
        } else {
            None
        };
        found.ok_or(FrameNotFound { requested: id, oldest, latest })
    }

    /// [`get`](Self::get) for a request's `frame_id`: NOT_FOUND saying what
    /// the ring holds, or that nothing has arrived yet.
    pub fn frame_for_request(&self, id: u64) -> Result<Arc<Frame>, crate::error::ServiceError> {
        self.get(id).map_err(|e| {
            crate::error::ServiceError::NotFound(if e.latest == 0 {
                format!("frame_id: no frame has arrived yet from source {:?}", self.source)
            } else {
                format!("frame_id: {e}")
            })
        })
    }

    /// The latest frame and a receiver of every frame after it.
    pub fn subscribe(&self) -> (Option<Arc<Frame>>, broadcast::Receiver<Arc<Frame>>) {
        let ring = self.lock();
        (ring.frames.back().cloned(), self.tx.subscribe())
    }

    /// Wait until a frame newer than `after_id` arrives, at most `timeout`.
    pub async fn wait_for_frame_after(&self, after_id: u64, timeout: Duration) -> Option<Arc<Frame>> {
        let (latest, mut rx) = self.subscribe();
        if let Some(f) = latest.filter(|f| f.id > after_id) {
            return Some(f);
        }
        let wait = async {
            loop {
                match rx.recv().await {
                    Ok(f) if f.id > after_id => return Some(f),
                    Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(broadcast::error::RecvError::Closed) => return None,
                }
            }
        };
        tokio::time::timeout(timeout, wait).await.ok().flatten()
    }

    pub fn stats(&self) -> StoreStats {
        let ring = self.lock();
        let measured_rate_hz = match (ring.arrivals.front(), ring.arrivals.back()) {
            (Some(first), Some(last)) if ring.arrivals.len() >= 2 => {
                let span = last.duration_since(*first).as_secs_f64();
                if span > 0.0 { (ring.arrivals.len() - 1) as f64 / span } else { 0.0 }
            }
            _ => 0.0,
        };
        StoreStats {
            ring_capacity: self.capacity,
            ring_len: ring.frames.len(),
            oldest_frame_id: ring.frames.front().map_or(0, |f| f.id),
            latest_frame_id: ring.frames.back().map_or(0, |f| f.id),
            frames_received: ring.received,
            frames_rejected: ring.rejected,
            ring_bytes: ring.bytes,
            measured_rate_hz,
            stream_clients: self.tx.receiver_count(),
        }
    }
}

#[cfg(test)]
#[expect(clippy::unwrap_used, reason = "tests")]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32) -> Frame {
        let k = Intrinsics { width: w, height: h, fx: 10.0, fy: 10.0, cx: 1.0, cy: 1.0 };
        Frame {
            id: 0,
            timestamp: prost_types::Timestamp::default(),
            source: Arc::from("test"),
            sequence: 0,
            payload: Payload::Rgbd {
                intrinsics: k,
                depth: DepthImage { width: w, height: h, depth_m: vec![1.0; (w * h) as usize] },
                depth_is_mm: true,
                rgb: None,
                labels: None,
            },
            base_from_camera: None,
            truth: None,
        }
    }

    #[test]
    fn ids_increase_and_the_ring_is_bounded() {
        let store = FrameStore::new("test", 3);
        let ids: Vec<u64> = (0..10).map(|_| store.ingest(frame(4, 2)).id).collect();
        assert_eq!(ids, (1..=10).collect::<Vec<_>>());
        let s = store.stats();
        assert_eq!((s.ring_len, s.oldest_frame_id, s.latest_frame_id, s.frames_received), (3, 8, 10, 10));
        assert_eq!(s.ring_bytes, 3 * 8 * 4);
        assert_eq!(store.get(9).unwrap().id, 9);
        assert_eq!(store.get(0).unwrap().id, 10);
        let err = store.get(7).unwrap_err();
        assert_eq!((err.oldest, err.latest), (8, 10));
        assert!(store.get(11).is_err());
    }

    #[tokio::test]
    async fn subscribers_see_every_frame_after_the_latest_and_lag_is_counted() {
        let store = FrameStore::new("test", 2);
        store.ingest(frame(1, 1));
        let (latest, mut rx) = store.subscribe();
        assert_eq!(latest.unwrap().id, 1);
        for _ in 0..(BROADCAST_CAPACITY + 3) {
            store.ingest(frame(1, 1));
        }
        // The receiver fell behind by 3: it is told, then gets the newest.
        match rx.recv().await {
            Err(broadcast::error::RecvError::Lagged(n)) => assert_eq!(n, 3),
            other => panic!("expected Lagged, got {other:?}"),
        }
        assert_eq!(rx.recv().await.unwrap().id, 5);
        assert_eq!(store.stats().stream_clients, 1);
    }

    #[tokio::test]
    async fn wait_for_frame_after_times_out_and_wakes() {
        let store = Arc::new(FrameStore::new("test", 2));
        assert!(store.wait_for_frame_after(0, Duration::from_millis(10)).await.is_none());
        let s2 = Arc::clone(&store);
        let waiter = tokio::spawn(async move { s2.wait_for_frame_after(0, Duration::from_secs(5)).await });
        tokio::time::sleep(Duration::from_millis(20)).await;
        store.ingest(frame(1, 1));
        assert_eq!(waiter.await.unwrap().unwrap().id, 1);
    }
}

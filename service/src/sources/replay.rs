//! File replay as a frame source: a PCD or PLY cloud (ingested once; it
//! stays the latest frame), or a TUM RGB-D folder (frames at their recorded
//! spacing divided by `speed`, optionally looped). Folders recorded by
//! `surrogate sim record` also restore intrinsics, camera pose, labels and
//! ground truth.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use surrogate_compute::{Cloud, DepthImage, Intrinsics};
use surrogate_formats::tum::{TumOptions, TumSequence};
use surrogate_sim::FrameTruth;
use tokio::sync::watch;

use crate::frames::{Frame, FrameStore, Payload};
use surrogate_formats::recording::{self, RecordingMeta};

/// Settings of file replay.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// A `.pcd` or `.ply` file, or a TUM RGB-D folder.
    pub path: PathBuf,
    /// Playback speed factor for sequences (1 = as recorded).
    pub speed: f64,
    /// Start again after the last frame.
    pub looped: bool,
    /// Depth units per metre of a plain TUM folder (ours say it in
    /// surrogate.json): 5000 (TUM) or 1000 (millimetres).
    pub depth_units_per_metre: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self { path: PathBuf::new(), speed: 1.0, looped: false, depth_units_per_metre: 5000.0 }
    }
}

/// An opened replay input.
#[derive(Debug)]
pub enum Replay {
    /// One cloud.
    Cloud(Box<Frame>),
    /// An RGB-D sequence.
    Sequence(Box<SequenceReplay>),
}

/// A TUM folder and what our recordings add.
#[derive(Debug)]
pub struct SequenceReplay {
    pub dir: PathBuf,
    pub sequence: TumSequence,
    pub meta: Option<RecordingMeta>,
    pub truth: Option<Vec<FrameTruth>>,
    pub intrinsics: Intrinsics,
}

/// Open the input and check it, so a bad path fails at start-up.
pub fn open(config: &ReplayConfig) -> anyhow::Result<Replay> {
    if !(config.speed.is_finite() && config.speed > 0.0) {
        anyhow::bail!("replay speed {} must be finite and > 0", config.speed);
    }
    let path = &config.path;
    let source: Arc<str> = Arc::from(format!("replay:{}", path.display()));
    if path.is_dir() {
        return open_sequence(path, config).map(|s| Replay::Sequence(Box::new(s)));
    }
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let (cloud, rgb) = match ext.as_deref() {
        Some("pcd") => {
            let pcd = surrogate_formats::read_pcd(path).with_context(|| format!("reading {}", path.display()))?;
            let xyz = pcd.xyz().with_context(|| format!("{}: no x, y, z", path.display()))?;
            // PCL packs colour as 0x00RRGGBB (alpha in the top byte for rgba).
            let rgb = pcd.rgba().map(|c| c.iter().map(|&v| [(v >> 16) as u8, (v >> 8) as u8, v as u8]).collect());
            (Cloud { width: pcd.width(), height: pcd.height(), points: xyz }, rgb)
        }
        Some("ply") => {
            let ply = surrogate_formats::ply::read_ply(path).with_context(|| format!("reading {}", path.display()))?;
            let (width, height) = ply.grid.unwrap_or((ply.points.len() as u32, 1));
            let rgb = ply.colors.map(|c| c.iter().map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>());
            (Cloud { width, height, points: ply.points }, rgb)
        }
        _ => anyhow::bail!("{}: replay takes a .pcd or .ply file or a TUM RGB-D folder", path.display()),
    };
    if cloud.points.is_empty() {
        anyhow::bail!("{}: the cloud is empty", path.display());
    }
    Ok(Replay::Cloud(Box::new(Frame {
        id: 0,
        timestamp: crate::wire::frames::now_timestamp(),
        source,
        sequence: 0,
        payload: Payload::Cloud { cloud, rgb },
        base_from_camera: None,
        truth: None,
    })))
}

fn open_sequence(dir: &Path, config: &ReplayConfig) -> anyhow::Result<SequenceReplay> {
    let meta = recording::read_meta(dir)?;
    let units = meta.as_ref().map_or(config.depth_units_per_metre, |m| m.depth_units_per_metre);
    let options = TumOptions { depth_units_per_metre: units, ..TumOptions::default() };
    let sequence =
        TumSequence::open(dir, options).with_context(|| format!("opening the TUM sequence {}", dir.display()))?;
    if sequence.is_empty() {
        anyhow::bail!("{}: the sequence has no depth frames", dir.display());
    }
    let truth = recording::read_truth(dir)?;
    if let Some(t) = &truth
        && t.len() != sequence.len()
    {
        anyhow::bail!("{}: {} truth lines for {} frames", dir.display(), t.len(), sequence.len());
    }
    // TUM's own folders carry no intrinsics; the Kinect default is what TUM
    // documents for its raw depth ("ROS default").
    let intrinsics = meta.as_ref().map_or(Intrinsics::KINECT_640X480, |m| m.camera);
    surrogate_compute::check_intrinsics(&intrinsics)
        .with_context(|| format!("{}: camera intrinsics", dir.display()))?;
    Ok(SequenceReplay { dir: dir.to_path_buf(), sequence, meta, truth, intrinsics })
}

impl SequenceReplay {
    /// Frame `index` as a store frame (blocking: reads PNGs).
    pub fn frame(&self, index: usize, source: Arc<str>) -> anyhow::Result<Frame> {
        let f = self.sequence.read(index).with_context(|| format!("reading frame {index}"))?;
        if f.width != self.intrinsics.width || f.height != self.intrinsics.height {
            anyhow::bail!(
                "frame {index} is {}x{} but the camera is {}x{}",
                f.width,
                f.height,
                self.intrinsics.width,
                self.intrinsics.height
            );
        }
        let depth_m = f.depth_m();
        let depth_is_mm = super::depth_is_whole_mm(&depth_m);
        let labels = match (&self.meta, recording::label_path(&self.dir, &self.sequence.frames[index].depth_path)) {
            (Some(_), Some(p)) if p.exists() => {
                let (w, h, l) = surrogate_formats::tum::read_png_u16(&p)?;
                if (w, h) != (f.width, f.height) {
                    anyhow::bail!("{}: labels are {w}x{h}, depth {}x{}", p.display(), f.width, f.height);
                }
                Some(l)
            }
            _ => None,
        };
        Ok(Frame {
            id: 0,
            timestamp: timestamp_of(f.timestamp_s),
            source,
            sequence: index as u64,
            payload: Payload::Rgbd {
                intrinsics: self.intrinsics,
                depth: DepthImage { width: f.width, height: f.height, depth_m },
                depth_is_mm,
                rgb: f.rgb,
                labels,
            },
            base_from_camera: self.meta.as_ref().map(|m| m.base_from_camera.to_isometry()),
            truth: self.truth.as_ref().map(|t| Arc::new(t[index].clone())),
        })
    }
}

/// Seconds since the epoch (TUM's stamps) as a protobuf timestamp.
pub fn timestamp_of(seconds: f64) -> prost_types::Timestamp {
    let s = seconds.max(0.0);
    let whole = s.floor();
    let nanos = ((s - whole) * 1e9).round().min(999_999_999.0);
    prost_types::Timestamp { seconds: whole as i64, nanos: nanos as i32 }
}

/// Feed the store until the input ends (not looped) or `stop` turns true.
pub async fn run(replay: Arc<Replay>, config: ReplayConfig, store: Arc<FrameStore>, mut stop: watch::Receiver<bool>) {
    let seq = match &*replay {
        Replay::Cloud(frame) => {
            store.ingest((**frame).clone());
            return;
        }
        Replay::Sequence(seq) => seq,
    };
    let source: Arc<str> = Arc::from(format!("replay:{}", config.path.display()));
    let n = seq.sequence.len();
    let stamps: Vec<f64> = seq.sequence.frames.iter().map(|f| f.timestamp_s).collect();
    let mean_period_s = if n > 1 { (stamps[n - 1] - stamps[0]) / (n - 1) as f64 } else { 1.0 / 30.0 };
    let mut index = 0usize;
    let mut next_at = tokio::time::Instant::now();
    loop {
        if *stop.borrow() {
            return;
        }
        tokio::select! {
            _ = tokio::time::sleep_until(next_at) => {}
            _ = stop.changed() => return,
        }
        let r = Arc::clone(&replay);
        let src = Arc::clone(&source);
        let frame = tokio::task::spawn_blocking(move || match &*r {
            Replay::Sequence(s) => s.frame(index, src),
            Replay::Cloud(_) => anyhow::bail!("not a sequence"),
        })
        .await;
        match frame {
            Ok(Ok(frame)) => {
                store.ingest(frame);
            }
            Ok(Err(e)) => {
                tracing::error!("replay of {}: {e:#}; replay stops", config.path.display());
                return;
            }
            Err(e) => {
                tracing::error!("replay task failed: {e}");
                return;
            }
        }
        let gap_s = if index + 1 < n {
            (stamps[index + 1] - stamps[index]).max(0.0)
        } else if config.looped {
            mean_period_s
        } else {
            tracing::info!("replay of {} finished after {n} frames", config.path.display());
            return;
        };
        index = (index + 1) % n;
        next_at += Duration::from_secs_f64(gap_s / config.speed);
        // Behind by more than a second (slow disk): start timing afresh.
        let now = tokio::time::Instant::now();
        if next_at + Duration::from_secs(1) < now {
            next_at = now;
        }
    }
}

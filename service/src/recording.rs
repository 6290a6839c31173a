//! Recordings of the simulated busy box in the TUM RGB-D layout (rgb/,
//! depth/ and their index files, depth at TUM's 5000 units per metre), plus
//! what TUM has no place for: the label images (labels/, same file names as
//! depth/), the ground truth per frame (truth.jsonl, one `FrameTruth` per
//! line), the camera pose per frame (groundtruth.txt, TUM's format) and the
//! camera and scene description (surrogate.json). Any TUM reader can replay
//! the images; ours also restores labels, truth and intrinsics, and the
//! replay is bit-identical to what the simulator rendered.

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::{Deserialize, Serialize};
use surrogate_formats::tum::{self, TumPose, TumWriter};
use surrogate_sim::{CameraIntrinsics, FrameTruth, LabelInfo, Pose, Script};

use crate::sources::sim::{SimConfig, SimHandle};

/// Name and version of the metadata layout.
pub const FORMAT: &str = "surrogate-recording/1";
pub const META_FILE: &str = "surrogate.json";
pub const TRUTH_FILE: &str = "truth.jsonl";
pub const LABELS_DIR: &str = "labels";
/// TUM's depth scale: 5000 units per metre (0.2 mm), so the simulator's
/// whole millimetres are stored exactly (x5).
pub const DEPTH_UNITS_PER_METRE: f64 = 5000.0;

/// surrogate.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingMeta {
    pub format: String,
    pub camera: CameraIntrinsics,
    pub base_from_camera: Pose,
    pub depth_units_per_metre: f64,
    pub seed: u64,
    pub random_layout: bool,
    #[serde(default)]
    pub tasks_layout: bool,
    pub rate_hz: f64,
    pub script: Script,
    pub labels: Vec<LabelInfo>,
    pub frames: u64,
}

/// Read surrogate.json from a recording folder, if there is one.
pub fn read_meta(dir: &Path) -> anyhow::Result<Option<RecordingMeta>> {
    let path = dir.join(META_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let meta: RecordingMeta = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if meta.format != FORMAT {
        anyhow::bail!("{}: format {:?} is not {FORMAT:?}", path.display(), meta.format);
    }
    Ok(Some(meta))
}

/// Read truth.jsonl, if there is one.
pub fn read_truth(dir: &Path) -> anyhow::Result<Option<Vec<FrameTruth>>> {
    let path = dir.join(TRUTH_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let file = std::fs::File::open(&path).with_context(|| format!("opening {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        out.push(serde_json::from_str(&line).with_context(|| format!("{} line {}", path.display(), i + 1))?);
    }
    Ok(Some(out))
}

/// The label image of a depth file, by the shared file name.
pub fn label_path(dir: &Path, depth_path: &Path) -> Option<PathBuf> {
    depth_path.file_name().map(|name| dir.join(LABELS_DIR).join(name))
}

/// Render `frames` frames of the simulator configured by `config` (from
/// t = 0, deterministic) into `dir`, which must not exist or be empty.
/// `progress` is called after each frame.
pub fn record(dir: &Path, config: &SimConfig, frames: u64, mut progress: impl FnMut(u64)) -> anyhow::Result<()> {
    if frames == 0 {
        anyhow::bail!("--frames must be > 0");
    }
    let sim = SimHandle::new(config).context("configuring the simulator")?;
    let mut writer = TumWriter::create(dir, DEPTH_UNITS_PER_METRE)
        .with_context(|| format!("creating the recording {}", dir.display()))?;
    std::fs::create_dir_all(dir.join(LABELS_DIR))?;
    let mut truth_out = BufWriter::new(std::fs::File::create(dir.join(TRUTH_FILE))?);
    let mut labels_index = BufWriter::new(std::fs::File::create(dir.join("labels.txt"))?);
    writeln!(labels_index, "# ground-truth part labels (mono16, ids as in surrogate.json)")?;
    writeln!(labels_index, "# file: surrogate simulator")?;
    writeln!(labels_index, "# timestamp filename")?;
    let mut poses = Vec::with_capacity(frames as usize);
    for i in 0..frames {
        let f = sim.step();
        let t = f.truth.time_s;
        writer
            .write(t, f.width, f.height, &f.depth_m, Some(&f.rgb))
            .with_context(|| format!("writing frame {i} to {}", dir.display()))?;
        // TUM names files by their timestamp with 6 decimals.
        let name = format!("{t:.6}.png");
        tum::write_png_u16(dir.join(LABELS_DIR).join(&name), f.width, f.height, &f.labels)?;
        writeln!(labels_index, "{t:.6} {LABELS_DIR}/{name}")?;
        serde_json::to_writer(&mut truth_out, &f.truth)?;
        truth_out.write_all(b"\n")?;
        poses.push(TumPose {
            timestamp_s: t,
            translation: f.truth.base_from_camera.translation,
            rotation_xyzw: f.truth.base_from_camera.rotation_xyzw,
        });
        progress(i + 1);
    }
    writer.finish()?;
    truth_out.flush()?;
    labels_index.flush()?;
    tum::write_groundtruth(dir.join("groundtruth.txt"), &poses)?;
    let meta = RecordingMeta {
        format: FORMAT.into(),
        camera: sim.camera().intrinsics,
        base_from_camera: Pose::from(&sim.camera().base_from_camera),
        depth_units_per_metre: DEPTH_UNITS_PER_METRE,
        seed: config.seed,
        random_layout: config.random_layout,
        tasks_layout: config.tasks_layout,
        rate_hz: config.rate_hz,
        script: config.script.clone(),
        labels: sim.labels().to_vec(),
        frames,
    };
    std::fs::write(dir.join(META_FILE), serde_json::to_string_pretty(&meta)?)?;
    Ok(())
}

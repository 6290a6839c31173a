//! Surrogate recordings: the TUM RGB-D layout (rgb/, depth/ and their index files, depth at
//! TUM's 5000 units per metre), plus what TUM has no place for: the label images (labels/,
//! same file names as depth/), the ground truth per frame (truth.jsonl, one `FrameTruth` per
//! line), the camera pose per frame (groundtruth.txt, TUM's format) and the camera and scene
//! description (surrogate.json). Any TUM reader can replay the images; ours also restores
//! labels, truth and intrinsics, and the replay is bit-identical to what was recorded.

use std::fs::File;
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use surrogate_sim::{FrameTruth, Intrinsics, LabelInfo, Pose, Script};

use crate::FormatError;
use crate::tum::{self, TumPose, TumWriter};

/// Name and version of the metadata layout.
pub const FORMAT: &str = "surrogate-recording/1";
pub const META_FILE: &str = "surrogate.json";
pub const TRUTH_FILE: &str = "truth.jsonl";
pub const LABELS_DIR: &str = "labels";
/// TUM's depth scale: 5000 units per metre (0.2 mm), so the simulator's whole millimetres are
/// stored exactly (x5).
pub const DEPTH_UNITS_PER_METRE: f64 = 5000.0;

/// What can go wrong reading or writing a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    #[error(transparent)]
    Format(#[from] FormatError),
    /// A JSON file (or one line of truth.jsonl) does not parse.
    #[error("{}{}: {source}", path.display(), line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Json {
        path: PathBuf,
        line: Option<usize>,
        #[source]
        source: serde_json::Error,
    },
    /// surrogate.json is of another layout.
    #[error("{}: format {found:?} is not {FORMAT:?}", path.display())]
    WrongFormat { path: PathBuf, found: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RecordingError + '_ {
    move |source| FormatError::File { path: path.to_owned(), source }.into()
}

/// surrogate.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingMeta {
    pub format: String,
    pub camera: Intrinsics,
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

/// Reads surrogate.json from a recording folder, if there is one.
pub fn read_meta(dir: &Path) -> Result<Option<RecordingMeta>, RecordingError> {
    let path = dir.join(META_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let meta: RecordingMeta = serde_json::from_str(&text).map_err(|source| RecordingError::Json {
        path: path.clone(),
        line: None,
        source,
    })?;
    if meta.format != FORMAT {
        return Err(RecordingError::WrongFormat { path, found: meta.format });
    }
    Ok(Some(meta))
}

/// Reads truth.jsonl, if there is one.
pub fn read_truth(dir: &Path) -> Result<Option<Vec<FrameTruth>>, RecordingError> {
    let path = dir.join(TRUTH_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let file = File::open(&path).map_err(io(&path))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io(&path))?;
        if line.trim().is_empty() {
            continue;
        }
        let truth = serde_json::from_str(&line).map_err(|source| RecordingError::Json {
            path: path.clone(),
            line: Some(i + 1),
            source,
        })?;
        out.push(truth);
    }
    Ok(Some(out))
}

/// The label image of a depth file, by the shared file name.
pub fn label_path(dir: &Path, depth_path: &Path) -> Option<PathBuf> {
    depth_path.file_name().map(|name| dir.join(LABELS_DIR).join(name))
}

/// Writes a recording frame by frame; [`RecordingWriter::finish`] writes the index files, the
/// camera poses and surrogate.json.
#[derive(Debug)]
pub struct RecordingWriter {
    dir: PathBuf,
    tum: TumWriter,
    truth: BufWriter<File>,
    truth_path: PathBuf,
    labels_index: BufWriter<File>,
    labels_index_path: PathBuf,
    poses: Vec<TumPose>,
}

impl RecordingWriter {
    /// Starts a recording in `dir`, which must not exist or be empty.
    pub fn create(dir: &Path) -> Result<Self, RecordingError> {
        let tum = TumWriter::create(dir, DEPTH_UNITS_PER_METRE)?;
        let labels = dir.join(LABELS_DIR);
        std::fs::create_dir_all(&labels).map_err(io(&labels))?;
        let truth_path = dir.join(TRUTH_FILE);
        let truth = BufWriter::new(File::create(&truth_path).map_err(io(&truth_path))?);
        let index_path = dir.join("labels.txt");
        let mut labels_index = BufWriter::new(File::create(&index_path).map_err(io(&index_path))?);
        (|| {
            writeln!(labels_index, "# ground-truth part labels (mono16, ids as in surrogate.json)")?;
            writeln!(labels_index, "# file: surrogate simulator")?;
            writeln!(labels_index, "# timestamp filename")
        })()
        .map_err(io(&index_path))?;
        Ok(Self {
            dir: dir.to_owned(),
            tum,
            truth,
            truth_path,
            labels_index,
            labels_index_path: index_path,
            poses: Vec::new(),
        })
    }

    /// Writes one frame at the truth's time: depth in metres, rgb8 and the part labels, all
    /// `width` x `height`.
    pub fn write_frame(
        &mut self,
        truth: &FrameTruth,
        width: u32,
        height: u32,
        depth_m: &[f32],
        rgb: &[u8],
        labels: &[u16],
    ) -> Result<(), RecordingError> {
        let t = truth.time_s;
        self.tum.write(t, width, height, depth_m, Some(rgb))?;
        // TUM names files by their timestamp with 6 decimals.
        let name = format!("{t:.6}.png");
        tum::write_png_u16(self.dir.join(LABELS_DIR).join(&name), width, height, labels)?;
        writeln!(self.labels_index, "{t:.6} {LABELS_DIR}/{name}").map_err(io(&self.labels_index_path))?;
        serde_json::to_writer(&mut self.truth, truth).map_err(|source| RecordingError::Json {
            path: self.truth_path.clone(),
            line: None,
            source,
        })?;
        self.truth.write_all(b"\n").map_err(io(&self.truth_path))?;
        self.poses.push(TumPose {
            timestamp_s: t,
            translation: truth.base_from_camera.translation,
            rotation_xyzw: truth.base_from_camera.rotation_xyzw,
        });
        Ok(())
    }

    /// Ends the recording with its description.
    pub fn finish(mut self, meta: &RecordingMeta) -> Result<(), RecordingError> {
        self.tum.finish()?;
        self.truth.flush().map_err(io(&self.truth_path))?;
        self.labels_index.flush().map_err(io(&self.labels_index_path))?;
        tum::write_groundtruth(self.dir.join("groundtruth.txt"), &self.poses)?;
        let path = self.dir.join(META_FILE);
        let text = serde_json::to_string_pretty(meta).map_err(|source| RecordingError::Json {
            path: path.clone(),
            line: None,
            source,
        })?;
        std::fs::write(&path, text).map_err(io(&path))?;
        Ok(())
    }
}

//! The exchange format with the Open3D side: raw little-endian `f32` files
//! (N x 3, row-major; the depth frame H x W) plus `meta.json` holding the
//! shapes, the ground truth and every parameter, so Python runs on exactly
//! the bytes and settings we run on.

use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use nalgebra::{Isometry3, Matrix4};
use serde::{Deserialize, Serialize};
use surrogate_compute::{Cloud, CloudPoint, DepthImage, Intrinsics};

use crate::inputs::{self, IcpCase, Inputs, RealCloud};
use crate::params::BenchParams;

pub const FORMAT: &str = "surrogate-bench inputs v1";

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FileEntry {
    pub file: String,
    /// Rows x columns of f32 values.
    pub shape: [usize; 2],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IcpMeta {
    /// Row-major 4x4 `target_from_source`.
    pub ground_truth_target_from_source: [[f64; 4]; 4],
    pub rotation_deg: f64,
    pub rotation_axis: [f64; 3],
    pub rotation_centre_m: [f64; 3],
    pub translation_m: [f64; 3],
    pub target_noise_sigma_m: f64,
    pub crop_radius_m: f64,
    pub target_normals: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Meta {
    pub format: String,
    pub seed: u64,
    pub intrinsics: Intrinsics,
    pub scene: String,
    pub depth: FileEntry,
    pub organized_cloud: FileEntry,
    pub synthetic_points: FileEntry,
    pub table_scene_points: Option<FileEntry>,
    pub table_scene_source: Option<String>,
    pub table_scene_missing: Option<String>,
    pub icp_source: FileEntry,
    pub icp_target: FileEntry,
    pub icp_target_normals: FileEntry,
    pub icp: IcpMeta,
    pub params: BenchParams,
}

pub fn write_f32(path: &Path, values: impl Iterator<Item = f32>) -> Result<()> {
    let bytes: Vec<u8> = values.flat_map(f32::to_le_bytes).collect();
    fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

pub fn read_f32(path: &Path) -> Result<Vec<f32>> {
    let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    ensure!(bytes.len() % 4 == 0, "{}: {} bytes is not a whole number of f32", path.display(), bytes.len());
    Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

fn write_points(dir: &Path, name: &str, points: &[CloudPoint]) -> Result<FileEntry> {
    let file = format!("{name}.bin");
    write_f32(&dir.join(&file), points.iter().flatten().copied())?;
    Ok(FileEntry { file, shape: [points.len(), 3] })
}

fn read_points(dir: &Path, e: &FileEntry) -> Result<Vec<CloudPoint>> {
    ensure!(e.shape[1] == 3, "{}: expected 3 columns, metadata says {}", e.file, e.shape[1]);
    let v = read_f32(&dir.join(&e.file))?;
    ensure!(v.len() == e.shape[0] * 3, "{}: {} values, metadata says {} x 3", e.file, v.len(), e.shape[0]);
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn iso_to_rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
}

fn rows_to_iso(rows: &[[f64; 4]; 4]) -> Result<Isometry3<f64>> {
    let m = Matrix4::from_fn(|r, c| rows[r][c]);
    nalgebra::try_convert(m).context("ground truth is not a rigid transform")
}

/// Write all inputs and `meta.json` into `dir` (created if missing).
pub fn export(inputs: &Inputs, params: &BenchParams, dir: &Path) -> Result<Meta> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let k = &inputs.intrinsics;
    let depth_file = "depth.bin".to_string();
    write_f32(&dir.join(&depth_file), inputs.depth.depth_m.iter().copied())?;
    let icp = &inputs.icp;
    let meta = Meta {
        format: FORMAT.into(),
        seed: inputs.seed,
        intrinsics: *k,
        scene: format!(
            "synthetic Kinect-like frame: table + floor + wall, 3 boxes, 1 cylinder; sigma_z = {} * z^2, \
             {}% random dropouts, {}-px shadow bands at jumps > {} m, range <= {} m; NaN = no depth",
            inputs::DEPTH_NOISE_K,
            inputs::DROPOUT * 100.0,
            inputs::SHADOW_BAND_PX,
            inputs::SHADOW_JUMP_M,
            inputs::MAX_RANGE_M
        ),
        depth: FileEntry { file: depth_file, shape: [k.height as usize, k.width as usize] },
        organized_cloud: write_points(dir, "organized_cloud", &inputs.organized.points)?,
        synthetic_points: write_points(dir, "synthetic_points", &inputs.synthetic_points)?,
        table_scene_points: match &inputs.table_scene {
            Some(c) => Some(write_points(dir, "table_scene_points", &c.points)?),
            None => None,
        },
        table_scene_source: inputs.table_scene.as_ref().map(|c| c.path.display().to_string()),
        table_scene_missing: inputs.table_scene_missing.clone(),
        icp_source: write_points(dir, "icp_source", &icp.source)?,
        icp_target: write_points(dir, "icp_target", &icp.target)?,
        icp_target_normals: write_points(dir, "icp_target_normals", &icp.target_normals)?,
        icp: IcpMeta {
            ground_truth_target_from_source: iso_to_rows(&icp.ground_truth),
            rotation_deg: inputs::ICP_ROTATION_DEG,
            rotation_axis: icp.rotation_axis,
            rotation_centre_m: icp.rotation_centre,
            translation_m: icp.translation,
            target_noise_sigma_m: inputs::ICP_TARGET_NOISE_M,
            crop_radius_m: icp.crop_radius_m,
            target_normals: format!(
                "surrogate normals_knn(k = {}) on the target, computed once before timing and used by both sides",
                inputs::ICP_NORMALS_K
            ),
        },
        params: params.clone(),
    };
    let json = serde_json::to_string_pretty(&meta)?;
    fs::write(dir.join("meta.json"), json).with_context(|| format!("writing {}/meta.json", dir.display()))?;
    Ok(meta)
}

/// Read inputs written by [`export`]; the parameters come with them.
pub fn import(dir: &Path) -> Result<(Inputs, BenchParams)> {
    let path = dir.join("meta.json");
    let text = fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let meta: Meta = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if meta.format != FORMAT {
        bail!("{}: format {:?}, expected {FORMAT:?}", path.display(), meta.format);
    }
    let k = meta.intrinsics;
    let depth_m = read_f32(&dir.join(&meta.depth.file))?;
    ensure!(depth_m.len() == k.pixel_count(), "depth: {} values for {} pixels", depth_m.len(), k.pixel_count());
    let organized_points = read_points(dir, &meta.organized_cloud)?;
    ensure!(organized_points.len() == k.pixel_count(), "organized cloud does not match the intrinsics");
    let table_scene = match &meta.table_scene_points {
        Some(e) => Some(RealCloud {
            path: meta.table_scene_source.clone().unwrap_or_default().into(),
            width: 0,
            height: 0,
            points: read_points(dir, e)?,
        }),
        None => None,
    };
    let gt = rows_to_iso(&meta.icp.ground_truth_target_from_source)?;
    let inputs = Inputs {
        seed: meta.seed,
        intrinsics: k,
        depth: DepthImage { width: k.width, height: k.height, depth_m },
        organized: Cloud { width: k.width, height: k.height, points: organized_points },
        synthetic_points: read_points(dir, &meta.synthetic_points)?,
        table_scene,
        table_scene_missing: meta.table_scene_missing.clone(),
        icp: IcpCase {
            source: read_points(dir, &meta.icp_source)?,
            target: read_points(dir, &meta.icp_target)?,
            target_normals: read_points(dir, &meta.icp_target_normals)?,
            ground_truth: gt,
            rotation_axis: meta.icp.rotation_axis,
            rotation_centre: meta.icp.rotation_centre_m,
            translation: meta.icp.translation_m,
            crop_radius_m: meta.icp.crop_radius_m,
        },
    };
    Ok((inputs, meta.params))
}

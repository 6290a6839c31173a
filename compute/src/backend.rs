//! The kernel interface both backends implement. Drivers that are the same
//! for both (RANSAC hypothesis generation and refit, the ICP solver and its
//! convergence test) live in their own modules and call these kernels, so the
//! backends differ only where the hardware does.

use crate::error::Result;
use crate::icp::{IcpParams, IcpResult, IcpTarget};
use crate::normals::NormalParams;
use crate::types::{Circle3, Cloud, CloudPoint, DepthImage, EdgeMask, EdgePoint, Intrinsics};

/// Which kind of backend runs the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BackendKind {
    Cpu,
    Gpu,
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BackendKind::Cpu => "cpu",
            BackendKind::Gpu => "gpu",
        })
    }
}

/// What the operator asked for at start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// A GPU adapter if one exists, else the CPU.
    #[default]
    Auto,
    Cpu,
    /// The GPU or a clear start-up error.
    Gpu,
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            other => Err(format!("unknown backend {other:?}; expected auto, gpu or cpu")),
        }
    }
}

/// A description of a backend for logs and `GetInfo`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackendInfo {
    pub kind: BackendKind,
    /// Adapter name (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)") or the CPU's.
    pub adapter_name: String,
    /// wgpu backend ("Vulkan", ...) and driver, or "rayon, N threads".
    pub driver: String,
    /// wgpu device type ("DiscreteGpu", "Cpu" for lavapipe, ...) or "Cpu".
    pub device_type: String,
}

/// The kernels. All inputs are validated by the implementation (through the
/// shared validators) and bad input returns `ComputeError::InvalidInput`,
/// never a panic.
pub trait Kernels: Send + Sync {
    fn info(&self) -> BackendInfo;

    /// Organised depth image -> organised cloud on the same grid; pixels
    /// without depth become NaN points.
    fn unproject(&self, depth: &DepthImage, k: &Intrinsics) -> Result<Cloud>;

    /// Edge pixels with depth -> 3D points with their pixel, in row-major
    /// pixel order. Edge pixels without depth are dropped.
    fn project_edges(&self, edges: &EdgeMask, depth: &DepthImage, k: &Intrinsics) -> Result<Vec<EdgePoint>>;

    /// Keep every `factor`-th pixel in both directions of an organised cloud
    /// (the thesis's "downsampled by four"); the result stays organised.
    fn stride_downsample(&self, cloud: &Cloud, factor: u32) -> Result<Cloud>;

    /// PCL `VoxelGrid`: voxel index = floor(p / leaf) per axis, one centroid
    /// per occupied voxel, ordered by linear index (x fastest). Non-finite
    /// points are ignored.
    fn voxel_downsample(&self, points: &[CloudPoint], leaf_m: f32) -> Result<Vec<CloudPoint>>;

    /// Normals of an organised cloud from a pixel window, oriented towards
    /// the sensor origin; NaN where there is too little support.
    fn normals_organized(&self, cloud: &Cloud, params: &NormalParams) -> Result<Vec<CloudPoint>>;

    /// Register `source` to `target`; see [`crate::icp`].
    fn icp(&self, source: &[CloudPoint], target: &IcpTarget<'_>, params: &IcpParams) -> Result<IcpResult>;

    /// Inlier count of each plane `[a, b, c, d]` (unit normal) over all
    /// points: |a x + b y + c z + d| <= threshold. Non-finite points never count.
    fn score_planes(&self, points: &[CloudPoint], planes: &[[f32; 4]], threshold_m: f32) -> Result<Vec<u32>>;

    /// Inlier count of each 3D circle over all points: the distance from the
    /// point to the circle curve <= threshold.
    fn score_circles(&self, points: &[CloudPoint], circles: &[Circle3], threshold_m: f32) -> Result<Vec<u32>>;
}

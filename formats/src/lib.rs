//! Point-cloud and RGB-D file formats for Surrogate: read and write,
//! organised clouds kept organised.
//!
//! - [`pcd`]: PCD, the Point Cloud Library format (ascii, binary,
//!   binary_compressed);
//! - [`ply`]: PLY point clouds (ascii, binary little/big endian), with
//!   normals, colours and an organised-grid convention;
//! - [`tum`]: TUM RGB-D sequences (`rgb.txt`, `depth.txt`, 16-bit depth
//!   PNGs, `groundtruth.txt`) plus the PNG helpers they use;
//! - [`recording`]: Surrogate recordings, TUM sequences with part labels, per-frame ground
//!   truth and the camera description.
//!
//! Every reader returns a [`FormatError`] on malformed input instead of
//! panicking, so files from the outside world can be fed to it directly.

mod lzf_codec;
pub mod pcd;
pub mod ply;
pub mod recording;
pub mod tum;

use std::path::{Path, PathBuf};

pub use pcd::{PcdCloud, PcdData, PcdField, PcdHeader, PcdType, parse_pcd, read_pcd, to_pcd_bytes, write_pcd_xyz};
pub use ply::{PlyCloud, PlyEncoding, parse_ply, read_ply, to_ply_bytes, write_ply};
pub use tum::{
    TumFrame, TumFrameRef, TumOptions, TumPose, TumSequence, TumWriter, depth_m_to_raw, read_groundtruth,
    read_png_rgb8, read_png_u16, write_groundtruth, write_png_rgb8, write_png_u16,
};

/// Everything that can go wrong while reading or writing a point-cloud or
/// RGB-D file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The file could not be read or written.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// A named file could not be read or written (PLY and TUM readers and
    /// writers report the path this way).
    #[error("{}: {source}", path.display())]
    File {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The header is malformed; `line` is 1-based and counts comment lines.
    #[error("header line {line}: {reason}")]
    Header { line: usize, reason: String },
    /// The data section is malformed, truncated or inconsistent with the header.
    #[error("data: {reason}")]
    Data { reason: String },
    /// A field the caller asked for (e.g. `x`) is not in the cloud.
    #[error("missing field `{0}`")]
    MissingField(String),
}

impl FormatError {
    pub(crate) fn data(reason: impl Into<String>) -> Self {
        Self::Data { reason: reason.into() }
    }

    pub(crate) fn header(line: usize, reason: impl Into<String>) -> Self {
        Self::Header { line, reason: reason.into() }
    }

    pub(crate) fn file(path: &Path, source: std::io::Error) -> Self {
        Self::File { path: path.to_owned(), source }
    }
}

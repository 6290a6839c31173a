//! Point-cloud file formats for Surrogate: read and write, organised clouds
//! kept organised.
//!
//! Only PCD (the Point Cloud Library format) is implemented so far; PLY and
//! TUM RGB-D are planned. Every reader returns a [`FormatError`] on malformed
//! input instead of panicking, so files from the outside world can be fed to
//! it directly.

mod lzf_codec;
pub mod pcd;

pub use pcd::{PcdCloud, PcdData, PcdField, PcdHeader, PcdType, parse_pcd, read_pcd, to_pcd_bytes, write_pcd_xyz};

/// Everything that can go wrong while reading or writing a point-cloud file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The file could not be read or written.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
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
}

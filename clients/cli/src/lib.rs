//! The command-line client's reusable part: the scripted supervisor that runs the busy-box
//! tasks through the session service (also driven by the end-to-end tests), the
//! after-action review of a session journal, and the registration oracle the self-check
//! shares with the tests.

pub mod oracles;
pub mod review;
pub mod tasks;

/// Matches the server's default cap (64 MiB): responses can carry whole 640x480 clouds,
/// above tonic's 4 MiB default.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

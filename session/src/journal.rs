//! The append-only journal: one JSON line per accepted input, in version order, so a
//! restarted service rebuilds the world model exactly and an after-action review can replay
//! the task step by step.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::SessionError;
use crate::model::{AutoStep, Command, Update, WorldModel};

/// One journal line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JournalEntry {
    Command { version: u64, time_ms: u64, client: String, command_id: String, command: Command },
    Update { version: u64, time_ms: u64, update: Update },
    Auto { version: u64, time_ms: u64, step: String },
    Interrupted { version: u64, time_ms: u64 },
}

impl JournalEntry {
    pub fn version(&self) -> u64 {
        match self {
            JournalEntry::Command { version, .. }
            | JournalEntry::Update { version, .. }
            | JournalEntry::Auto { version, .. }
            | JournalEntry::Interrupted { version, .. } => *version,
        }
    }
}

/// The journal's format, written as its first line. Bumped whenever a change to the world
/// model's types changes what a line means, so a journal written by an incompatible build is
/// refused up front instead of failing half-way through its replay. A journal without the
/// line was written before it existed, in format 1.
pub const JOURNAL_FORMAT: u32 = 1;

/// The journal's first line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    journal: String,
    format: u32,
}

const JOURNAL_KIND: &str = "surrogate-session";

/// An open journal file.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
}

/// What reading a journal found.
#[derive(Debug, Clone, Default)]
pub(crate) struct Read {
    /// Bytes of the file up to the end of the last good line.
    pub valid_len: u64,
    /// A torn last line that was not applied, and why.
    pub torn: Option<String>,
    /// Whether the file starts with its format line.
    pub header: bool,
    /// Entries replayed.
    pub entries: usize,
}

/// Reads the journal at `path` line by line, replays each entry into `model` and hands it,
/// with the state after it, to `visit`, which may stop the reading early (`false`). A torn
/// last line (the process died mid-write) is reported, not applied; any other unreadable
/// line, or one that does not replay, is an error naming its line.
pub(crate) fn read(
    path: &Path,
    model: &mut WorldModel,
    mut visit: impl FnMut(&JournalEntry, &WorldModel) -> bool,
) -> Result<Read, SessionError> {
    let io = |e: std::io::Error| SessionError::Journal(format!("{}: {e}", path.display()));
    let mut out = Read::default();
    let reader = BufReader::new(File::open(path).map_err(io)?);
    let lines: Vec<String> = reader.lines().collect::<Result<_, _>>().map_err(io)?;
    let count = lines.len();
    for (i, line) in lines.into_iter().enumerate() {
        let n = i + 1;
        if line.trim().is_empty() {
            out.valid_len += line.len() as u64 + 1;
            continue;
        }
        if n == 1
            && let Ok(header) = serde_json::from_str::<Header>(&line)
        {
            if header.journal != JOURNAL_KIND || header.format != JOURNAL_FORMAT {
                return Err(SessionError::Journal(format!(
                    "{}: a {:?} journal in format {}, where this build reads {JOURNAL_KIND:?} format \
                     {JOURNAL_FORMAT} (move the file aside to start afresh)",
                    path.display(),
                    header.journal,
                    header.format
                )));
            }
            out.header = true;
            out.valid_len += line.len() as u64 + 1;
            continue;
        }
        let entry: JournalEntry = match serde_json::from_str(&line) {
            Ok(e) => e,
            Err(e) if n == count => {
                out.torn = Some(format!("line {n} dropped (torn write): {e}"));
                break;
            }
            Err(e) => return Err(SessionError::Journal(format!("{}: line {n}: {e}", path.display()))),
        };
        replay(model, &entry).map_err(|e| {
            SessionError::Journal(format!(
                "{}: line {n} does not replay: {e} (written by another build of the service, or edited? \
                 move the file aside to start afresh)",
                path.display()
            ))
        })?;
        out.valid_len += line.len() as u64 + 1;
        out.entries += 1;
        if !visit(&entry, model) {
            break;
        }
    }
    Ok(out)
}

impl Journal {
    /// Opens (creating if needed) the journal at `path` and replays it into a world model.
    /// A torn last line (the process died mid-write) is dropped and reported; any other
    /// unreadable line is an error, so a corrupt journal is never half-applied silently. A
    /// new journal starts with its format line. The entries themselves are for the review
    /// ([`crate::review`](mod@crate::review)) to read.
    pub fn open(path: impl AsRef<Path>) -> Result<(Self, WorldModel, Option<String>), SessionError> {
        let path = path.as_ref().to_path_buf();
        let io = |e: std::io::Error| SessionError::Journal(format!("{}: {e}", path.display()));
        let mut model = WorldModel::new();
        let found = if path.exists() { read(&path, &mut model, |_, _| true)? } else { Read::default() };
        let file = OpenOptions::new().create(true).append(true).open(&path).map_err(io)?;
        // Nothing of a task in it (new, blank, or only a torn line): it starts afresh in this
        // build's format; else a torn last line is cut off.
        let fresh = !found.header && found.entries == 0;
        if fresh || found.torn.is_some() {
            file.set_len(if fresh { 0 } else { found.valid_len }).map_err(io)?;
        }
        let mut journal = Self { path, file };
        if fresh {
            journal.write_line(&Header { journal: JOURNAL_KIND.to_string(), format: JOURNAL_FORMAT })?;
        }
        Ok((journal, model, found.torn))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one entry and flushes it to the OS.
    pub fn append(&mut self, entry: &JournalEntry) -> Result<(), SessionError> {
        self.write_line(entry)
    }

    /// One JSON line, flushed to the OS.
    fn write_line(&mut self, value: &impl Serialize) -> Result<(), SessionError> {
        let mut line = serde_json::to_string(value).map_err(|e| SessionError::Journal(e.to_string()))?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|e| SessionError::Journal(format!("{}: {e}", self.path.display())))
    }
}

/// Re-applies one journal entry; its version must be the next one.
pub fn replay(model: &mut WorldModel, entry: &JournalEntry) -> Result<(), SessionError> {
    let expected = model.state().version + 1;
    if entry.version() != expected {
        return Err(SessionError::Journal(format!("version {} where {expected} was next", entry.version())));
    }
    match entry {
        JournalEntry::Command { time_ms, client, command_id, command, .. } => {
            model.command(client, command_id, command, *time_ms)?;
        }
        JournalEntry::Update { time_ms, update, .. } => {
            model.update(update, *time_ms)?;
        }
        JournalEntry::Auto { time_ms, step, .. } => {
            let step = match step.as_str() {
                "AcceptSegment" => AutoStep::AcceptSegment,
                "Execute" => AutoStep::Execute,
                other => return Err(SessionError::Journal(format!("unknown automatic step {other}"))),
            };
            model.auto_step(step, *time_ms)?;
        }
        JournalEntry::Interrupted { time_ms, .. } => {
            model.interrupt_after_restart(*time_ms);
        }
    }
    if model.state().version != entry.version() {
        return Err(SessionError::Journal(format!("entry {} did not change the model", entry.version())));
    }
    Ok(())
}

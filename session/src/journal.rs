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

/// An open journal file.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
}

impl Journal {
    /// Opens (creating if needed) the journal at `path` and replays it into a world model.
    /// A torn last line (the process died mid-write) is dropped and reported; any other
    /// unreadable line is an error, so a corrupt journal is never half-applied silently.
    pub fn open(path: impl AsRef<Path>) -> Result<(Self, WorldModel, Vec<JournalEntry>, Option<String>), SessionError> {
        let path = path.as_ref().to_path_buf();
        let io = |e: std::io::Error| SessionError::Journal(format!("{}: {e}", path.display()));
        let mut model = WorldModel::new();
        let mut entries = Vec::new();
        let mut torn = None;
        let mut valid_len = 0u64;
        if path.exists() {
            let reader = BufReader::new(File::open(&path).map_err(io)?);
            let lines: Vec<String> = reader.lines().collect::<Result<_, _>>().map_err(io)?;
            let count = lines.len();
            for (i, line) in lines.into_iter().enumerate() {
                if line.trim().is_empty() {
                    valid_len += line.len() as u64 + 1;
                    continue;
                }
                let entry: JournalEntry = match serde_json::from_str(&line) {
                    Ok(e) => e,
                    Err(e) if i + 1 == count => {
                        torn = Some(format!("line {} dropped (torn write): {e}", i + 1));
                        break;
                    }
                    Err(e) => return Err(SessionError::Journal(format!("{}: line {}: {e}", path.display(), i + 1))),
                };
                replay(&mut model, &entry).map_err(|e| {
                    SessionError::Journal(format!(
                        "{}: line {} does not replay: {e} (written by another build of the service, or edited? \
                         move the file aside to start afresh)",
                        path.display(),
                        i + 1
                    ))
                })?;
                valid_len += line.len() as u64 + 1;
                entries.push(entry);
            }
        }
        let file = OpenOptions::new().create(true).append(true).open(&path).map_err(io)?;
        if torn.is_some() {
            file.set_len(valid_len).map_err(io)?;
        }
        Ok((Self { path, file }, model, entries, torn))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one entry and flushes it to the OS.
    pub fn append(&mut self, entry: &JournalEntry) -> Result<(), SessionError> {
        let mut line = serde_json::to_string(entry).map_err(|e| SessionError::Journal(e.to_string()))?;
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

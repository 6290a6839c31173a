//! The world model's one owner: applies inputs in order, journals each before it takes
//! effect, and broadcasts the change to every watcher.
//!
//! Watchers are bounded: each gets at most [`WATCH_BUFFER`] changes ahead; one that falls
//! further behind receives a fresh snapshot instead of the changes it missed, so a slow GUI
//! never stalls the others or the robot.

use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{SystemTime, UNIX_EPOCH};

use tokio::sync::broadcast;

use crate::SessionError;
use crate::journal::{Journal, JournalEntry};
use crate::model::{AutoStep, Change, Command, Update, WorldModel, WorldState};

/// Changes buffered per watcher before it is sent a snapshot instead.
pub const WATCH_BUFFER: usize = 64;

#[derive(Debug)]
struct Inner {
    model: WorldModel,
    journal: Option<Journal>,
}

/// A handle on the session; clones share it.
#[derive(Debug, Clone)]
pub struct Session {
    inner: Arc<Mutex<Inner>>,
    changes: broadcast::Sender<Arc<Change>>,
}

/// What a watcher receives.
#[derive(Debug, Clone, PartialEq)]
pub enum WatchEvent {
    /// The whole state: first, and again after the watcher fell behind (`missed` changes).
    Snapshot {
        state: Arc<WorldState>,
        missed: u64,
    },
    Change(Arc<Change>),
}

/// One watcher's stream of events.
#[derive(Debug)]
pub struct Watcher {
    session: Session,
    rx: broadcast::Receiver<Arc<Change>>,
    first: Option<Arc<WorldState>>,
    last_version: u64,
}

fn now_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

impl Session {
    /// A session without a journal (tests, demos that need no restart).
    pub fn in_memory() -> Self {
        Self::from_parts(WorldModel::new(), None)
    }

    /// Opens the journal at `path`, replays it, and marks a task that was moving as
    /// interrupted (the robot is stopped after a restart). Returns the session and a note
    /// about a torn last line, if one was dropped.
    pub fn with_journal(path: impl AsRef<Path>) -> Result<(Self, Option<String>), SessionError> {
        let (mut journal, mut model, torn) = Journal::open(path)?;
        let mut probe = model.clone();
        let time_ms = now_ms();
        if probe.interrupt_after_restart(time_ms).is_some() {
            journal.append(&JournalEntry::Interrupted { version: probe.state().version, time_ms })?;
            model = probe;
        }
        Ok((Self::from_parts(model, Some(journal)), torn))
    }

    fn from_parts(model: WorldModel, journal: Option<Journal>) -> Self {
        let (changes, _) = broadcast::channel(WATCH_BUFFER);
        Self { inner: Arc::new(Mutex::new(Inner { model, journal })), changes }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock cannot leave the model half-changed: every input is
        // applied to a copy first.
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub fn snapshot(&self) -> Arc<WorldState> {
        Arc::new(self.lock().model.state().clone())
    }

    /// Applies a supervisor command. `Ok(None)`: a retried command id, already applied.
    pub fn command(
        &self,
        client: &str,
        command_id: &str,
        command: &Command,
    ) -> Result<Option<Arc<Change>>, SessionError> {
        let time_ms = now_ms();
        let mut inner = self.lock();
        if let Some(previous) = inner.model.outcome_of(command_id) {
            return previous.clone().map(|_| None);
        }
        let mut next = inner.model.clone();
        let change = match next.command(client, command_id, command, time_ms) {
            Ok(Some(change)) => change,
            Ok(None) => return Ok(None),
            Err(e) => {
                // Remember the refusal too, so a retry gets the same answer.
                inner.model = next;
                return Err(e);
            }
        };
        let entry = JournalEntry::Command {
            version: change.version,
            time_ms,
            client: client.to_string(),
            command_id: command_id.to_string(),
            command: command.clone(),
        };
        self.commit(&mut inner, next, entry, change).map(Some)
    }

    /// Applies a robot-side update.
    pub fn update(&self, update: &Update) -> Result<Arc<Change>, SessionError> {
        let time_ms = now_ms();
        let mut inner = self.lock();
        let mut next = inner.model.clone();
        let change = next.update(update, time_ms)?;
        let entry = JournalEntry::Update { version: change.version, time_ms, update: update.clone() };
        self.commit(&mut inner, next, entry, change)
    }

    /// Applies one of the robot's own steps.
    pub fn auto_step(&self, step: AutoStep) -> Result<Arc<Change>, SessionError> {
        let time_ms = now_ms();
        let mut inner = self.lock();
        let mut next = inner.model.clone();
        let change = next.auto_step(step, time_ms)?;
        let entry = JournalEntry::Auto { version: change.version, time_ms, step: format!("{step:?}") };
        self.commit(&mut inner, next, entry, change)
    }

    /// What the robot should do next on its own, if anything.
    pub fn next_automatic_step(&self) -> Option<AutoStep> {
        self.lock().model.next_automatic_step()
    }

    fn commit(
        &self,
        inner: &mut Inner,
        next: WorldModel,
        entry: JournalEntry,
        change: Change,
    ) -> Result<Arc<Change>, SessionError> {
        // Durable before it takes effect: a change the journal refused never happened.
        if let Some(j) = inner.journal.as_mut() {
            j.append(&entry)?;
        }
        inner.model = next;
        let change = Arc::new(change);
        // No watchers is fine.
        let _ = self.changes.send(Arc::clone(&change));
        Ok(change)
    }

    /// A new watcher: its first event is the current snapshot, then every change.
    pub fn watch(&self) -> Watcher {
        // Subscribe under the lock so no change falls between the snapshot and the stream.
        let inner = self.lock();
        let rx = self.changes.subscribe();
        let state = Arc::new(inner.model.state().clone());
        let last_version = state.version;
        drop(inner);
        Watcher { session: self.clone(), rx, first: Some(state), last_version }
    }
}

impl Watcher {
    /// The next event; `None` once the session is gone.
    pub async fn next(&mut self) -> Option<WatchEvent> {
        if let Some(state) = self.first.take() {
            return Some(WatchEvent::Snapshot { state, missed: 0 });
        }
        loop {
            match self.rx.recv().await {
                Ok(change) if change.version <= self.last_version => continue,
                Ok(change) => {
                    self.last_version = change.version;
                    return Some(WatchEvent::Change(change));
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {
                    let state = self.session.snapshot();
                    let missed = state.version.saturating_sub(self.last_version);
                    self.last_version = state.version;
                    return Some(WatchEvent::Snapshot { state, missed });
                }
                Err(broadcast::error::RecvError::Closed) => return None,
            }
        }
    }
}

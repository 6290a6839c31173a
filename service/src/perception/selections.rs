//! The supervisors' selections: each freezes one frame of the frame store (kept alive by its
//! `Arc` even after it leaves the ring) with its organised cloud and, once suggested, its
//! segments. The service keeps the most recent [`MAX_SELECTIONS`]; older ones are evicted and
//! answer NOT_FOUND.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};

use surrogate_compute::{Cloud, Intrinsics};
use surrogate_perception::segmentation::{Selection, SuggestionCursor};

use crate::error::ServiceError;
use crate::frames::Frame;

/// selections; each holds a frame (~2.7 MB) and its cloud (3.7 MB).
pub const MAX_SELECTIONS: usize = 32;

/// One selection and what was computed on it.
#[derive(Debug)]
pub struct SelectionSession {
    pub frame: Arc<Frame>,
    pub intrinsics: Intrinsics,
    pub cloud: Arc<Cloud>,
    pub selection: Selection,
    pub suggestions: Option<SuggestionCursor>,
}

#[derive(Debug, Default)]
struct Inner {
    next_id: u64,
    map: HashMap<u64, Arc<Mutex<SelectionSession>>>,
    /// Ids from least to most recently created.
    order: VecDeque<u64>,
}

/// All selections; share as `Arc<Sessions>`.
#[derive(Debug, Default)]
pub struct Sessions {
    inner: Mutex<Inner>,
}

/// Lock a session; a poisoned lock only means a panic in another call, and
/// the session's fields are replaced whole, never left half-written.
pub fn lock(session: &Mutex<SelectionSession>) -> MutexGuard<'_, SelectionSession> {
    session.lock().unwrap_or_else(|e| e.into_inner())
}

impl Sessions {
    fn inner(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Keep a new session; returns its id (from 1), evicting the oldest.
    pub fn insert(&self, session: SelectionSession) -> (u64, Arc<Mutex<SelectionSession>>) {
        let mut inner = self.inner();
        inner.next_id += 1;
        let id = inner.next_id;
        let session = Arc::new(Mutex::new(session));
        inner.map.insert(id, Arc::clone(&session));
        inner.order.push_back(id);
        while inner.order.len() > MAX_SELECTIONS {
            if let Some(old) = inner.order.pop_front() {
                inner.map.remove(&old);
            }
        }
        (id, session)
    }

    /// A frame a live selection holds frozen, though it may have left the ring (so every
    /// supervisor view can show the cloud the selection is on).
    pub fn frozen_frame(&self, frame_id: u64) -> Option<Arc<Frame>> {
        let sessions: Vec<_> = self.inner().map.values().cloned().collect();
        sessions.iter().map(|s| Arc::clone(&lock(s).frame)).find(|f| f.id == frame_id)
    }

    pub fn get(&self, id: u64) -> Result<Arc<Mutex<SelectionSession>>, ServiceError> {
        if id == 0 {
            return Err(ServiceError::invalid("selection_id", "is required (Select returns one)"));
        }
        self.inner().map.get(&id).cloned().ok_or_else(|| {
            ServiceError::NotFound(format!(
                "selection_id: selection {id} does not exist or was evicted (the service keeps the last {MAX_SELECTIONS})"
            ))
        })
    }
}

/// The segment's pixel indices: the current suggestion's, or the selection's.
pub(crate) fn segment_indices(s: &SelectionSession, use_selection: bool, id: u64) -> Result<Vec<u32>, ServiceError> {
    if use_selection {
        if s.selection.is_empty() {
            return Err(ServiceError::invalid("selection_id", format!("selection {id} is empty")));
        }
        return Ok(s.selection.indices());
    }
    match s.suggestions.as_ref().and_then(|c| c.current()) {
        Some(sugg) => Ok(sugg.indices.clone()),
        None => Err(ServiceError::FailedPrecondition(format!(
            "selection {id} has no current suggestion: call SuggestSegments (or set use_selection)"
        ))),
    }
}

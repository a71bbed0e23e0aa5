//! Observers of conic solves: what tests and benchmarks install on a filter to see the MPC's
//! convex subproblems (to record and replay them, for instance). Nothing is installed by
//! default, and then a solve costs one branch more.

use super::ConicProgram;
use std::sync::{Arc, Mutex, PoisonError};

/// Sees every conic program just before it is solved
/// ([`ConicProgram::set_observer`], [`crate::filter::SafetyFilter::observe_solves`]).
pub trait SolveObserver: Send {
    /// Called with the program about to be solved.
    fn solving(&mut self, program: &ConicProgram);
}

/// A [`SolveObserver`] that keeps a [`ConicProgram::snapshot`] of every program solved, shared by
/// its clones (one per backup), in the order of the solves.
#[derive(Debug, Clone, Default)]
pub struct ProgramRecorder {
    programs: Arc<Mutex<Vec<ConicProgram>>>,
}

impl ProgramRecorder {
    /// A recorder with no program yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The programs recorded so far (the recorder is emptied).
    pub fn take(&self) -> Vec<ConicProgram> {
        std::mem::take(&mut *self.lock())
    }

    /// How many programs are recorded.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// Whether no program is recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<ConicProgram>> {
        // A recorder only ever pushes whole snapshots, so a poisoned list is still consistent.
        self.programs.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl SolveObserver for ProgramRecorder {
    fn solving(&mut self, program: &ConicProgram) {
        let snapshot = program.snapshot();
        self.lock().push(snapshot);
    }
}

/// A program's observer, if any (a field of [`ConicProgram`]; printed as whether one is set).
#[derive(Default)]
pub(super) struct Observer(pub(super) Option<Box<dyn SolveObserver>>);

impl std::fmt::Debug for Observer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "Some(..)" } else { "None" })
    }
}

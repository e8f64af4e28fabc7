//! Stopping long calls from outside: a process-wide stop request that the long-running loops
//! check at safe points. The Python bindings set it when Ctrl-C arrives during a call
//! (`python/`); any embedding program can do the same from a signal handler or another thread.
//!
//! Where it is checked, and what a stopped call leaves:
//! - [`crate::train::Trainer::run`], before every decision: returns [`Error::Interrupted`]; the
//!   records so far and the last checkpoint stay, so `grove train --resume DIR` continues (as after
//!   any error);
//! - [`crate::sweep::run`], before a cell starts: no new cell starts, running cells stop as above
//!   (reported as failed cells; a rerun runs them again);
//! - [`crate::bench::run`], before every case;
//! - [`crate::train::evaluate()`], before every decision.
//!
//! Searches do not check it themselves: an evaluator that wants a search to stop returns
//! [`Error::Interrupted`] from [`crate::Evaluator::evaluate`] (what the Python bindings' evaluators
//! do), which ends the search after the current wave.

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks every checking loop of the process to stop at its next check.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Withdraws the request (once the interrupted call has returned).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}

/// Whether a stop has been requested (and not cleared).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// `Err(Error::Interrupted(what))` when a stop has been requested; `what` says what stopped and
/// what survives.
pub fn check(what: impl FnOnce() -> String) -> Result<()> {
    if requested() {
        Err(Error::Interrupted(what()))
    } else {
        Ok(())
    }
}

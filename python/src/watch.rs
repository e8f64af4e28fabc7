//! Long calls without the GIL, and Ctrl-C.
//!
//! Python runs signal handlers only on the main thread and only while it holds the GIL, so a call
//! that spends seconds in Rust with the GIL released would not see Ctrl-C until it returned. A
//! long call therefore runs on a helper thread while the calling thread waits without the GIL and
//! wakes every [`POLL`] to run `PyErr_CheckSignals`. When a handler raises (KeyboardInterrupt by
//! default), the call is asked to stop (`grove::interrupt::request`): evaluators stop a search
//! after the current wave, training before its next decision, sweeps and benches before their next
//! cell or case. The calling thread waits for it, withdraws the request and raises the handler's
//! exception.

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::sync::mpsc;
use std::time::Duration;

/// How often a waiting call checks for signals.
const POLL: Duration = Duration::from_millis(50);

/// Runs `f` with the GIL released: on this thread when `long` is false (a short call: Ctrl-C is
/// seen when it returns), else on a helper thread while this one checks for signals (see the module
/// docs). A signal handler's exception is returned as the error, whatever `f` returned.
pub fn run<T, F>(py: Python<'_>, long: bool, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> T + Send,
{
    if !long {
        return Ok(py.detach(f));
    }
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel();
        let worker = scope.spawn(move || {
            // A send fails only if the waiting side is gone, which the scope rules out.
            let _ = tx.send(f());
        });
        let mut rx = rx;
        let mut raised: Option<PyErr> = None;
        loop {
            let (got, back) = py.detach(move || (rx.recv_timeout(POLL), rx));
            rx = back;
            match got {
                Ok(value) => {
                    // The worker has sent; joining it cannot block for long.
                    let _ = py.detach(|| worker.join());
                    return match raised {
                        Some(e) => {
                            grove::interrupt::clear();
                            Err(e)
                        }
                        None => Ok(value),
                    };
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if raised.is_none()
                        && let Err(e) = py.check_signals()
                    {
                        grove::interrupt::request();
                        raised = Some(e);
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    // The worker ended without sending: it panicked.
                    if raised.is_some() {
                        grove::interrupt::clear();
                    }
                    let why = match py.detach(|| worker.join()) {
                        Err(payload) => payload
                            .downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| payload.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "unknown panic".into()),
                        Ok(()) => "the worker thread ended without a result".into(),
                    };
                    return Err(PyRuntimeError::new_err(format!(
                        "grove panicked (a bug: please report it with the call that caused it): {why}"
                    )));
                }
            }
        }
    })
}

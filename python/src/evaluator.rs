//! Evaluators as the planner binding uses them: the built-in ones wrapped so that a stop request
//! ends a search ([`Watched`]), and a Python callable as a `grove::Evaluator` ([`PyEvaluator`]).

use crate::arrays;
use grove::eval::{DeviceEvaluator, Evaluator, Inputs, Leaves};
use numpy::PyArray1;
use numpy::prelude::*;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use std::sync::{Arc, Mutex};

/// What a stopped search says.
fn stopped() -> String {
    "the search was stopped before it finished; the trees are mid-search, so the next `plan` \
     needs root states"
        .into()
}

/// A built-in evaluator (uniform, rollout, the MLP) that first checks for a stop request
/// (`grove::interrupt`), once per wave; everything else, its GPU form included, is the inner
/// evaluator's.
pub struct Watched(pub Box<dyn Evaluator>);

impl Evaluator for Watched {
    fn name(&self) -> &str {
        self.0.name()
    }

    fn inputs(&self) -> Inputs {
        self.0.inputs()
    }

    fn device(&self) -> Option<DeviceEvaluator<'_>> {
        self.0.device()
    }

    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> grove::Result<()> {
        grove::interrupt::check(stopped)?;
        self.0.evaluate(leaves, priors, values)
    }
}

/// Which array a Python evaluator receives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// Observations `[L, O]` (what a network sees).
    Obs,
    /// Environment states `[L, S]` (what a model of the dynamics needs).
    States,
}

impl Input {
    pub fn parse(s: &str) -> PyResult<Self> {
        match s {
            "obs" | "observations" => Ok(Input::Obs),
            "states" => Ok(Input::States),
            other => Err(pyo3::exceptions::PyValueError::new_err(format!(
                "evaluator_input `{other}` is not known; valid: \"obs\" (observations [L, O]) or \"states\" ([L, S])"
            ))),
        }
    }
}

/// The first Python exception an evaluator raised in a search, kept for the planner to raise
/// once the search has returned.
pub type ErrorSlot = Arc<Mutex<Option<PyErr>>>;

/// A Python callable `f(x [L, C] float32) -> (priors [L, A], values [L])` as an evaluator, called
/// once per wave with the new leaves of every tree (`C` = O or S). It runs with the GIL taken
/// for the call; an exception is stored in `error` and ends the search.
pub struct PyEvaluator {
    func: Py<PyAny>,
    name: String,
    input: Input,
    /// C: columns of the input (O or S).
    cols: usize,
    /// A: actions.
    actions: usize,
    error: ErrorSlot,
}

impl PyEvaluator {
    pub fn new(
        func: Py<PyAny>,
        name: String,
        input: Input,
        cols: usize,
        actions: usize,
        error: ErrorSlot,
    ) -> Self {
        PyEvaluator {
            func,
            name,
            input,
            cols,
            actions,
            error,
        }
    }

    fn call(
        &self,
        py: Python<'_>,
        x: &[f32],
        l: usize,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> PyResult<()> {
        // A copy the callable may keep: the leaves' buffer is reused by the next wave.
        let arr = PyArray1::from_slice(py, x).reshape([l, self.cols])?;
        let out = self.func.bind(py).call1((arr,))?;
        let wrong = || {
            PyTypeError::new_err(format!(
                "the evaluator must return (priors [L, A], values [L]) = ([{l}, {}], [{l}]); got {}",
                self.actions,
                arrays::type_name(&out)
            ))
        };
        if out.len().map_err(|_| wrong())? != 2 {
            return Err(wrong());
        }
        let (p, v) = (out.get_item(0)?, out.get_item(1)?);
        let a = self.actions;
        arrays::copy_float_output(&p, "evaluator priors", "[L, A]", &[l, a], priors)?;
        arrays::copy_float_output(&v, "evaluator values", "[L]", &[l], values)?;
        Ok(())
    }
}

impl Evaluator for PyEvaluator {
    fn name(&self) -> &str {
        &self.name
    }

    fn inputs(&self) -> Inputs {
        Inputs {
            states: self.input == Input::States,
            obs: self.input == Input::Obs,
        }
    }

    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> grove::Result<()> {
        grove::interrupt::check(stopped)?;
        let l = leaves.len();
        if l == 0 {
            return Ok(());
        }
        let x = match self.input {
            Input::Obs => leaves.obs,
            Input::States => leaves.states,
        };
        attach(|py| self.call(py, x, l, priors, values)).map_err(|e| {
            raised(
                &self.error,
                e,
                &format!("the Python evaluator `{}`", self.name),
            )
        })
    }
}

/// Keeps the first exception Python code (`who`) raised in a search in `slot`, for the planner
/// to raise unchanged (its traceback with it) once the search has returned, and the error that
/// ends the search.
pub fn raised(slot: &ErrorSlot, e: PyErr, who: &str) -> grove::Error {
    let msg = e.to_string();
    slot.lock()
        .unwrap_or_else(|p| p.into_inner())
        .get_or_insert(e);
    grove::Error::config(format!("{who} raised {msg}"))
}

/// `f` with the GIL held, from any thread: a planner's worker thread that Python does not know gets
/// a Python thread state on its first call and keeps it (its GIL released between calls). Without
/// that, every call from such a thread would make a thread state and free it again (its frame
/// stack mapped and unmapped each time: tens of microseconds per wave).
pub fn attach<R>(f: impl for<'py> FnOnce(Python<'py>) -> R) -> R {
    thread_local! {
        static KEPT: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    }
    KEPT.with(|kept| {
        if !kept.get() {
            // SAFETY: the GIL is not held here (pyo3 holds it only inside `attach`, and no
            // caller is inside one): `PyGILState_Ensure` makes this thread's state and takes the
            // GIL, `PyEval_SaveThread` releases the GIL and keeps the state, whose count of 1 is
            // never released, so the later `Python::attach` calls on this thread find it.
            unsafe {
                if pyo3::ffi::PyGILState_GetThisThreadState().is_null() {
                    let _ = pyo3::ffi::PyGILState_Ensure();
                    let _ = pyo3::ffi::PyEval_SaveThread();
                }
            }
            kept.set(true);
        }
    });
    Python::attach(f)
}

/// The check for a stop request (Ctrl-C) before a call into Python.
pub fn check_stop() -> grove::Result<()> {
    grove::interrupt::check(stopped)
}

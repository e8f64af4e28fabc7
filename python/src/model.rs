//! Models and environments written in Python, as the library's `grove::model::Model` and
//! `grove::model::Simulator`:
//! - [`PyModel`]: an object with `root(states)` and `recurrent(states, actions)` (or a callable,
//!   which is `recurrent`; the roots' outputs are then given to `plan`);
//! - [`PySimulator`]: an object with a batched `step(states, actions)` (optional `observe` and
//!   `legal_actions`), searched with an evaluator through `grove::model::EnvModel`.
//!
//! Each is called once per simulation wave for the leaves of all trees, with the GIL taken for the
//! call and released between calls. Inputs are new numpy arrays the callback may keep (one copy
//! in: the planner reuses its buffers); outputs are read from any array numpy can view (a CPU
//! PyTorch tensor or a JAX array through `__array__`/DLPack without a copy; the conversion to
//! contiguous float32 copies where the dtype or layout differs, and one copy goes into the
//! planner). An exception is kept with its traceback and raised by the planner unchanged.

use crate::arrays;
use crate::evaluator::{ErrorSlot, attach, check_stop, raised};
use grove::model::{Model, RootOut, Simulator, StepOut};
use numpy::PyArray1;
use numpy::prelude::*;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use std::sync::{Arc, Mutex};

/// Root outputs given to `plan` for the next root call: priors (or logits) `[B, A]` and values
/// `[B]` (root masks go to `plan(legal=...)`).
pub struct RootRows {
    pub priors: Vec<f32>,
    pub values: Vec<f32>,
}

/// Where `plan(root=...)` leaves the roots' outputs for the model's root call.
pub type RootStash = Arc<Mutex<Option<RootRows>>>;

/// The name Python code goes by in messages: `name` if it has one, else its type's qualified name.
pub fn label(obj: &Bound<'_, PyAny>) -> String {
    obj.getattr("name")
        .and_then(|n| n.extract::<String>())
        .or_else(|_| obj.getattr("__qualname__").and_then(|n| n.extract()))
        .or_else(|_| {
            obj.get_type()
                .getattr("__qualname__")
                .and_then(|n| n.extract())
        })
        .unwrap_or_else(|_| "python".into())
}

/// The `i`-th item of a callback's tuple of `n` (or `n + 1` with masks) outputs.
fn outputs<'py>(
    out: &Bound<'py, PyAny>,
    who: &str,
    names: &str,
    n: usize,
    masks: bool,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let want = n + masks as usize;
    let wrong = || {
        PyTypeError::new_err(format!(
            "{who} must return a tuple of {want}: ({names}{}); got {}",
            if masks { ", legal [L, A]" } else { "" },
            arrays::type_name(out)
        ))
    };
    let len = out.len().map_err(|_| wrong())?;
    if len != want || out.is_instance_of::<pyo3::types::PyString>() {
        return Err(wrong());
    }
    (0..want).map(|i| out.get_item(i)).collect()
}

/// A Python model: `root(states [L, S]) -> (priors [L, A], values [L][, legal [L, A]])` and
/// `recurrent(states [L, S], actions [L] int32) -> (next [L, S], rewards [L], discounts [L],
/// priors [L, A], values [L][, legal [L, A]])`, priors as logits where `logits`.
pub struct PyModel {
    obj: Py<PyAny>,
    name: String,
    /// S.
    s: usize,
    /// A.
    a: usize,
    logits: bool,
    masks: bool,
    /// The object has `recurrent` (else it is called itself).
    method: bool,
    stash: RootStash,
    error: ErrorSlot,
}

impl PyModel {
    pub fn new(
        obj: &Bound<'_, PyAny>,
        s: usize,
        a: usize,
        logits: bool,
        masks: bool,
        error: ErrorSlot,
    ) -> PyResult<Self> {
        let method = obj.hasattr("recurrent")?;
        if !method && !obj.is_callable() {
            return Err(PyTypeError::new_err(format!(
                "model must be an object with root(states) and recurrent(states, actions) methods, \
                 or a callable recurrent(states, actions); got {}",
                arrays::type_name(obj)
            )));
        }
        Ok(PyModel {
            name: format!("python:{}", label(obj)),
            obj: obj.clone().unbind(),
            s,
            a,
            logits,
            masks,
            method,
            stash: Arc::new(Mutex::new(None)),
            error,
        })
    }

    /// Where `plan(root=...)` puts the roots' outputs.
    pub fn stash(&self) -> RootStash {
        self.stash.clone()
    }

    fn states<'py>(&self, py: Python<'py>, x: &[f32], l: usize) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyArray1::from_slice(py, x).reshape([l, self.s])?.into_any())
    }

    fn call_root(&self, py: Python<'_>, states: &[f32], out: RootOut<'_>) -> PyResult<()> {
        let (l, a) = (out.values.len(), self.a);
        let obj = self.obj.bind(py);
        if !obj.hasattr("root")? {
            return Err(PyValueError::new_err(format!(
                "model `{}` has no root(states) method: give the roots' outputs to plan \
                 (plan(states, root=(priors [B, A], values [B])))",
                self.name
            )));
        }
        let res = obj.call_method1("root", (self.states(py, states, l)?,))?;
        let who = format!("model `{}`.root", self.name);
        let items = outputs(&res, &who, "priors [L, A], values [L]", 2, self.masks)?;
        let p = "root priors";
        arrays::copy_float_output(&items[0], p, "[L, A]", &[l, a], out.priors)?;
        arrays::copy_float_output(&items[1], "root values", "[L]", &[l], out.values)?;
        if self.masks {
            arrays::copy_bool_output(&items[2], "root legal", "[L, A]", &[l, a], out.legal)?;
        }
        Ok(())
    }

    fn call_recurrent(
        &self,
        py: Python<'_>,
        states: &[f32],
        actions: &[u32],
        out: StepOut<'_>,
    ) -> PyResult<()> {
        let (l, a, s) = (actions.len(), self.a, self.s);
        let x = self.states(py, states, l)?;
        let acts: Vec<i32> = actions.iter().map(|&k| k as i32).collect();
        let acts = PyArray1::from_vec(py, acts);
        let obj = self.obj.bind(py);
        let res = if self.method {
            obj.call_method1("recurrent", (x, acts))?
        } else {
            obj.call1((x, acts))?
        };
        let who = format!("model `{}`.recurrent", self.name);
        let names = "next [L, S], rewards [L], discounts [L], priors [L, A], values [L]";
        let items = outputs(&res, &who, names, 5, self.masks)?;
        arrays::copy_float_output(&items[0], "model next states", "[L, S]", &[l, s], out.next)?;
        arrays::copy_float_output(&items[1], "model rewards", "[L]", &[l], out.rewards)?;
        arrays::copy_float_output(&items[2], "model discounts", "[L]", &[l], out.discounts)?;
        arrays::copy_float_output(&items[3], "model priors", "[L, A]", &[l, a], out.priors)?;
        arrays::copy_float_output(&items[4], "model values", "[L]", &[l], out.values)?;
        if self.masks {
            arrays::copy_bool_output(&items[5], "model legal", "[L, A]", &[l, a], out.legal)?;
        }
        Ok(())
    }
}

impl Model for PyModel {
    fn name(&self) -> &str {
        &self.name
    }
    fn state_size(&self) -> usize {
        self.s
    }
    fn num_actions(&self) -> usize {
        self.a
    }
    fn masks(&self) -> bool {
        self.masks
    }
    fn logits(&self) -> bool {
        self.logits
    }
    fn single_threaded(&self) -> bool {
        true // one Python thread holds the GIL for the call
    }

    fn root(&mut self, states: &[f32], _keys: &[u64], out: RootOut<'_>) -> grove::Result<()> {
        check_stop()?;
        let given = self.stash.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(rows) = given {
            if rows.values.len() != out.values.len() {
                return Err(grove::Error::config(format!(
                    "the roots' outputs given to plan cover {} roots but {} are new: give root= \
                     with fresh root states for every tree",
                    rows.values.len(),
                    out.values.len()
                )));
            }
            out.priors.copy_from_slice(&rows.priors);
            out.values.copy_from_slice(&rows.values);
            return Ok(());
        }
        attach(|py| self.call_root(py, states, out))
            .map_err(|e| raised(&self.error, e, &format!("model `{}`", self.name)))
    }

    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        _keys: &[u64],
        out: StepOut<'_>,
    ) -> grove::Result<()> {
        check_stop()?;
        attach(|py| self.call_recurrent(py, states, actions, out))
            .map_err(|e| raised(&self.error, e, &format!("model `{}`", self.name)))
    }
}

/// A Python environment: `step(states [L, S], actions [L] int32) -> (next [L, S], rewards [L],
/// terminated [L] bool)`, with `state_size` and `num_actions` attributes, and optionally
/// `obs_size` with `observe(states) -> [L, O]` (else the state is the observation),
/// `legal_actions(states) -> [L, A] bool`, `zero_sum` (a two-player zero-sum game) and `name`.
pub struct PySimulator {
    obj: Py<PyAny>,
    name: String,
    s: usize,
    o: usize,
    a: usize,
    zero_sum: bool,
    legal: bool,
    observe: bool,
    error: ErrorSlot,
}

/// A positive integer attribute of `obj` (or `default` where it has none).
fn size_attr(obj: &Bound<'_, PyAny>, name: &str, default: Option<usize>) -> PyResult<usize> {
    match obj.getattr(name) {
        Ok(v) => {
            let n = v.extract::<usize>().map_err(|_| {
                PyTypeError::new_err(format!("environment attribute {name} must be an int"))
            })?;
            if n == 0 {
                return Err(PyValueError::new_err(format!(
                    "environment attribute {name} = 0: it must be at least 1"
                )));
            }
            Ok(n)
        }
        Err(_) => default.ok_or_else(|| {
            PyTypeError::new_err(format!(
                "a Python environment needs an int attribute `{name}` (and step(states, actions) \
                 -> (next_states, rewards, terminated)); {} has none",
                arrays::type_name(obj)
            ))
        }),
    }
}

impl PySimulator {
    pub fn new(obj: &Bound<'_, PyAny>, error: ErrorSlot) -> PyResult<Self> {
        let s = size_attr(obj, "state_size", None)?;
        let a = size_attr(obj, "num_actions", None)?;
        let observe = obj.hasattr("observe")?;
        let o = size_attr(obj, "obs_size", Some(s))?;
        if o != s && !observe {
            return Err(PyValueError::new_err(format!(
                "obs_size = {o} differs from state_size = {s}, so the environment needs an \
                 observe(states) -> [L, obs_size] method"
            )));
        }
        let zero_sum = match obj.getattr("zero_sum") {
            Ok(v) => v.is_truthy()?,
            Err(_) => false,
        };
        let legal = obj.hasattr("legal_actions")?;
        Ok(PySimulator {
            name: label(obj),
            obj: obj.clone().unbind(),
            s,
            o,
            a,
            zero_sum,
            legal,
            observe,
            error,
        })
    }

    fn call<T>(
        &self,
        f: impl FnOnce(Python<'_>, &Bound<'_, PyAny>) -> PyResult<T>,
    ) -> grove::Result<T> {
        check_stop()?;
        attach(|py| f(py, self.obj.bind(py)))
            .map_err(|e| raised(&self.error, e, &format!("environment `{}`", self.name)))
    }

    fn states<'py>(&self, py: Python<'py>, x: &[f32]) -> PyResult<Bound<'py, PyAny>> {
        let l = x.len() / self.s;
        Ok(PyArray1::from_slice(py, x).reshape([l, self.s])?.into_any())
    }
}

impl Simulator for PySimulator {
    fn name(&self) -> &str {
        &self.name
    }
    fn state_size(&self) -> usize {
        self.s
    }
    fn obs_size(&self) -> usize {
        self.o
    }
    fn num_actions(&self) -> usize {
        self.a
    }
    fn zero_sum(&self) -> bool {
        self.zero_sum
    }
    fn has_legal_actions(&self) -> bool {
        self.legal
    }

    fn step(
        &mut self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) -> grove::Result<()> {
        let (l, s) = (actions.len(), self.s);
        self.call(|py, obj| {
            let acts: Vec<i32> = actions.iter().map(|&k| k as i32).collect();
            let res = obj.call_method1(
                "step",
                (self.states(py, states)?, PyArray1::from_vec(py, acts)),
            )?;
            let who = format!("environment `{}`.step", self.name);
            let items = outputs(
                &res,
                &who,
                "next_states [L, S], rewards [L], terminated [L]",
                3,
                false,
            )?;
            arrays::copy_float_output(&items[0], "step next states", "[L, S]", &[l, s], next)?;
            arrays::copy_float_output(&items[1], "step rewards", "[L]", &[l], rewards)?;
            arrays::copy_bool_output(&items[2], "step terminated", "[L]", &[l], terminated)
        })
    }

    fn observe(&mut self, states: &[f32], obs: &mut [f32]) -> grove::Result<()> {
        if !self.observe {
            obs.copy_from_slice(states);
            return Ok(());
        }
        let l = states.len() / self.s;
        self.call(|py, obj| {
            let res = obj.call_method1("observe", (self.states(py, states)?,))?;
            arrays::copy_float_output(&res, "observations", "[L, O]", &[l, self.o], obs)
        })
    }

    fn legal_actions(&mut self, states: &[f32], legal: &mut [bool]) -> grove::Result<()> {
        let l = states.len() / self.s;
        self.call(|py, obj| {
            let res = obj.call_method1("legal_actions", (self.states(py, states)?,))?;
            arrays::copy_bool_output(&res, "legal actions", "[L, A]", &[l, self.a], legal)
        })
    }
}

//! `grove._grove`, the extension module of the Python package `grove` (`python/grove/`).
//!
//! Everything here is a thin layer over the Rust library: [`planner`] binds the one
//! `grove::Planner` (with evaluators written in Python through [`evaluator`]), [`envs`] the
//! batched environments behind `grove.make_vec`, [`runs`] the CLI's `train`, `sweep`, `bench` and
//! `eval`. [`arrays`] checks and converts numpy arrays, [`watch`] runs long calls without the GIL
//! and turns Ctrl-C into a stop request (`grove::interrupt`).

mod arrays;
mod envs;
mod evaluator;
mod model;
mod planner;
mod runs;
mod watch;

use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;

/// A grove error as the Python exception that fits it: bad input (names, shapes, actions,
/// configs, non-finite evaluator output, weights of the wrong shape) is a `ValueError`, a stopped
/// call `KeyboardInterrupt`, a missing file `FileNotFoundError`, other I/O `OSError`, a GPU
/// device failure `RuntimeError`.
pub(crate) fn to_py(e: grove::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        grove::Error::Interrupted(_) => PyKeyboardInterrupt::new_err(msg),
        grove::Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        grove::Error::Io { .. } => PyOSError::new_err(msg),
        grove::Error::Device(_) => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// `grove::Result` into `PyResult`.
pub(crate) trait IntoPy<T> {
    fn py_err(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for grove::Result<T> {
    fn py_err(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Batched AlphaZero-style Monte Carlo tree search (grove) from Python: the extension module.
/// Import `grove`, not this module.
#[pymodule]
#[pyo3(name = "_grove")]
fn grove_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // As the CLI does first thing: the thread counts candle and rayon read, before any pool starts.
    grove::init_threads(0);
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PRESETS", grove::search::config::PRESETS.to_vec())?;
    m.add_class::<planner::Planner>()?;
    m.add_class::<planner::PlanResult>()?;
    m.add_class::<planner::Transition>()?;
    m.add_class::<envs::VecEnvCore>()?;
    m.add_function(wrap_pyfunction!(envs::env_specs, m)?)?;
    m.add_function(wrap_pyfunction!(planner::read_weights, m)?)?;
    m.add_function(wrap_pyfunction!(planner::write_weights, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_train, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_sweep, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_merge, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_bench, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_evaluate, m)?)?;
    Ok(())
}

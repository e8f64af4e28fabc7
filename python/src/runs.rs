//! `grove.train`, `grove.sweep`, `grove.merge`, `grove.bench`, `grove.evaluate`: the same library
//! calls as the CLI's `grove train`, `grove sweep`, `grove sweep merge`, `grove bench` and
//! `grove eval`, with the flags as keyword arguments, applied in the CLI's order (preset < config
//! < flags). They run on a helper thread without the GIL, so Ctrl-C stops them (see `watch`); a
//! `progress` callable is called with the GIL taken.
//!
//! Each returns what the Python wrappers (`grove/runs.py`) turn into a result: the folder and
//! the summary as JSON text.

use crate::arrays;
use crate::{IntoPy, to_py, watch};
use grove::sweep::{self, Event, RunOptions, SweepSpec, Variant};
use grove::train::{self, Budget, ConfigDoc, CostBudget, Overrides, Trainer};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The first exception a `progress` callable raised; the call is stopped when one is stored.
type CallbackError = Arc<Mutex<Option<PyErr>>>;

/// Calls `progress(payload)` with the GIL; on an exception, keeps it and asks the run to stop.
fn call_progress(
    progress: &Option<Py<PyAny>>,
    error: &CallbackError,
    payload: impl FnOnce(Python<'_>) -> PyResult<Bound<'_, PyDict>>,
) {
    let Some(f) = progress else { return };
    Python::attach(|py| {
        let out = payload(py).and_then(|d| f.bind(py).call1((d,)).map(|_| ()));
        if let Err(e) = out {
            error
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .get_or_insert(e);
            grove::interrupt::request();
        }
    });
}

/// The callback's exception if there was one (withdrawing the stop request it made), else `e`.
fn callback_error_or(error: &CallbackError, e: PyErr) -> PyErr {
    match error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        Some(cb) => {
            grove::interrupt::clear();
            cb
        }
        None => e,
    }
}

fn parse_budget(budget: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Budget>> {
    let Some(b) = budget.filter(|b| !b.is_none()) else {
        return Ok(None);
    };
    if b.is_instance_of::<PyDict>() {
        // A cost model, {"cost": X, "simulation": 1, "train_step": r, "env_step": 0}.
        let d = b.cast::<PyDict>()?;
        let pairs: Vec<(String, f64)> = d
            .iter()
            .map(|(k, v)| Ok((k.extract::<String>()?, v.extract::<f64>()?)))
            .collect::<PyResult<_>>()?;
        return CostBudget::from_pairs(pairs.iter().map(|(k, v)| (k.as_str(), *v)))
            .map(Some)
            .py_err();
    }
    let text = if let Ok(s) = b.extract::<String>() {
        s
    } else if let Ok(x) = b.extract::<f64>() {
        format!("{x}s")
    } else {
        return Err(PyValueError::new_err(
            "budget must be seconds (a number), a string (\"120s\", \"5m\", \"200000sims\") or a cost model {\"cost\": X, \"simulation\": 1, \"train_step\": r, \"env_step\": 0}",
        ));
    };
    text.parse::<Budget>().map(Some).py_err()
}

/// A `config` argument as a config document: a path to a TOML file, or a dict (as JSON).
fn config_doc(config: Option<&Bound<'_, PyAny>>) -> PyResult<Option<ConfigDoc>> {
    let Some(c) = config.filter(|c| !c.is_none()) else {
        return Ok(None);
    };
    if c.is_instance_of::<PyDict>() {
        let json = arrays::json_dumps(c, "config")?;
        let value: serde_json::Value = serde_json::from_str(&json)
            .map_err(|e| PyValueError::new_err(format!("config: {e}")))?;
        return Ok(Some(ConfigDoc::Json {
            value,
            origin: "the config dict".into(),
        }));
    }
    let path: PathBuf = c.extract().map_err(|_| {
        PyValueError::new_err("config must be a path to a TOML file or a dict of config keys")
    })?;
    ConfigDoc::read(&path).map(Some).py_err()
}

/// train(...) -> (run folder, summary JSON). See `grove.train`.
#[pyfunction(name = "train")]
#[pyo3(signature = (env="cartpole", preset="thesis", *, budget=None, seed=None, n_mcts=None,
    adaptive=false, adaptive_tau=false, actors=None, hidden=None, lr=None, episode_limit=None,
    threads=None, trainer=None, backend=None, adapter=None, config=None, out=PathBuf::from("runs"),
    resume=None, progress=None))]
#[allow(clippy::too_many_arguments)]
pub fn run_train(
    py: Python<'_>,
    env: &str,
    preset: &str,
    budget: Option<&Bound<'_, PyAny>>,
    seed: Option<u64>,
    n_mcts: Option<u32>,
    adaptive: bool,
    adaptive_tau: bool,
    actors: Option<usize>,
    hidden: Option<usize>,
    lr: Option<f64>,
    episode_limit: Option<usize>,
    threads: Option<usize>,
    trainer: Option<&str>,
    backend: Option<&str>,
    adapter: Option<String>,
    config: Option<&Bound<'_, PyAny>>,
    out: PathBuf,
    resume: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(String, String)> {
    let mut trainer_run = match resume {
        Some(dir) => py.detach(|| Trainer::resume(&dir)).py_err()?,
        None => {
            let overrides = Overrides {
                config: config_doc(config)?,
                n_mcts,
                adaptive,
                adaptive_tau,
                budget: parse_budget(budget)?,
                seed,
                actors,
                hidden,
                lr,
                episode_limit,
                threads,
                trainer: trainer.map(str::parse).transpose().py_err()?,
                backend: backend.map(str::parse).transpose().py_err()?,
                adapter,
            };
            let cfg = overrides.resolve(env, preset).py_err()?;
            py.detach(|| Trainer::new(cfg, &out)).py_err()?
        }
    };
    let error: CallbackError = Arc::new(Mutex::new(None));
    let summary = watch::run(py, true, || {
        trainer_run.run(|p| {
            call_progress(&progress, &error, |py| {
                let d = PyDict::new(py);
                d.set_item("episodes", p.episodes)?;
                d.set_item("last_return", p.last_return)?;
                d.set_item("mean20", p.mean20)?;
                d.set_item("simulations", p.simulations)?;
                d.set_item("elapsed_s", p.elapsed_s)?;
                d.set_item("sims_per_s", p.sims_per_s)?;
                d.set_item("spent", p.spent)?;
                Ok(d)
            })
        })
    })
    .map_err(|e| callback_error_or(&error, e))?;
    let summary = summary.map_err(|e| callback_error_or(&error, to_py(e)))?;
    let json = serde_json::to_string(&summary)
        .map_err(|e| PyValueError::new_err(format!("summary: {e}")))?;
    Ok((summary.run_dir.display().to_string(), json))
}

/// The JSON of what `merge` found: one object per finished cell, the missing cells, the files.
fn merged_json(m: &sweep::Merged) -> serde_json::Value {
    let cells: Vec<serde_json::Value> = m
        .results
        .iter()
        .map(|c| {
            serde_json::json!({
                "cell": c.cell,
                "env": c.env,
                "variant": c.variant,
                "n_mcts": c.n_mcts.to_string(),
                "seed": c.seed,
                "episodes": c.episodes,
                "env_steps": c.env_steps,
                "simulations": c.simulations,
                "elapsed_s": c.elapsed_s,
                "sims_per_decision": c.sims_per_decision,
                "final_return": c.final_return,
                "best_mean20": c.best_mean20,
                "mean_last20": c.mean_last20,
                "search_share": c.search_share,
            })
        })
        .collect();
    serde_json::json!({
        "cells": cells,
        "missing": m.missing,
        "results_csv": m.results_csv.display().to_string(),
        "report_md": m.report_md.display().to_string(),
        "figures": m.figures.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
    })
}

/// merge(dir) -> summary JSON: `grove sweep merge DIR`.
#[pyfunction(name = "merge")]
pub fn run_merge(py: Python<'_>, dir: PathBuf) -> PyResult<String> {
    let m = watch::run(py, true, || sweep::merge(&dir))?.py_err()?;
    Ok(merged_json(&m).to_string())
}

/// sweep(...) -> (sweep folder, summary JSON). See `grove.sweep`.
#[pyfunction(name = "sweep")]
#[pyo3(signature = (env, n_mcts, variants, seeds, budget, *, jobs=1, cell=None, threads=None,
    episode_limit=None, config=None, out=PathBuf::from("sweeps/sweep"), adaptive=false,
    command=String::new(), progress=None))]
#[allow(clippy::too_many_arguments)]
pub fn run_sweep(
    py: Python<'_>,
    env: Vec<String>,
    n_mcts: Vec<String>,
    variants: Vec<String>,
    seeds: Vec<u64>,
    budget: &Bound<'_, PyAny>,
    jobs: usize,
    cell: Option<usize>,
    threads: Option<usize>,
    episode_limit: Option<usize>,
    config: Option<&Bound<'_, PyAny>>,
    out: PathBuf,
    adaptive: bool,
    command: String,
    progress: Option<Py<PyAny>>,
) -> PyResult<(String, String)> {
    let variants: Vec<Variant> = variants
        .iter()
        .map(|v| v.parse())
        .collect::<grove::Result<_>>()
        .py_err()?;
    let budget = parse_budget(Some(budget))?
        .ok_or_else(|| PyValueError::new_err("a sweep needs a budget per cell"))?;
    let sims = sweep::sims_for(&env, &n_mcts, adaptive).py_err()?;
    let spec = SweepSpec {
        command,
        envs: env,
        sims,
        variants,
        seeds,
        budget,
        threads: threads.unwrap_or(0),
        episode_limit,
        overrides: config_doc(config)?
            .map(|d| d.toml_text())
            .transpose()
            .py_err()?,
    };
    spec.cells().py_err()?;
    let error: CallbackError = Arc::new(Mutex::new(None));
    let opts = RunOptions {
        jobs,
        only: cell,
        shuffle: None,
    };
    let on_event = |e: &Event| {
        call_progress(&progress, &error, |py| {
            let d = PyDict::new(py);
            let (kind, c) = match e {
                Event::Plan { todo, finished } => {
                    d.set_item("todo", todo)?;
                    d.set_item("finished", finished)?;
                    ("plan", None)
                }
                Event::Skipped { cell } => ("skipped", Some(cell)),
                Event::Busy { cell } => ("busy", Some(cell)),
                Event::Started { cell } => ("started", Some(cell)),
                Event::Progress {
                    cell,
                    spent,
                    mean20,
                } => {
                    d.set_item("spent", spent)?;
                    d.set_item("mean20", mean20)?;
                    ("progress", Some(cell))
                }
                Event::Finished { cell, summary } => {
                    d.set_item("episodes", summary.episodes)?;
                    d.set_item("mean_last20", summary.mean_last20)?;
                    d.set_item("best_mean20", summary.best_mean20)?;
                    d.set_item("elapsed_s", summary.elapsed_s)?;
                    ("finished", Some(cell))
                }
                Event::Failed { cell, error } => {
                    d.set_item("error", *error)?;
                    ("failed", Some(cell))
                }
            };
            d.set_item("event", kind)?;
            if let Some(c) = c {
                d.set_item("cell", c.name())?;
                d.set_item("index", c.index)?;
            }
            Ok(d)
        })
    };
    let run = watch::run(py, true, || -> grove::Result<_> {
        let outcome = sweep::run(&spec, &out, &opts, &on_event)?;
        // As `grove sweep`: merged at the end, unless one cell ran alone.
        let merged = if cell.is_none() && !grove::interrupt::requested() {
            Some(sweep::merge(&out)?)
        } else {
            None
        };
        Ok((outcome, merged))
    })
    .map_err(|e| callback_error_or(&error, e))?;
    let (outcome, merged) = run.map_err(|e| callback_error_or(&error, to_py(e)))?;
    if let Some(cb) = error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        grove::interrupt::clear();
        return Err(cb);
    }
    if let Some(failed) = outcome.failures() {
        return Err(PyRuntimeError::new_err(format!(
            "{failed} (the others finished; rerun to retry them)"
        )));
    }
    let mut summary = serde_json::json!({
        "ran": outcome.ran,
        "skipped": outcome.skipped,
        "busy": outcome.busy,
    });
    if let Some(m) = &merged
        && let (Some(obj), serde_json::Value::Object(more)) =
            (summary.as_object_mut(), merged_json(m))
    {
        obj.extend(more);
    }
    Ok((out.display().to_string(), summary.to_string()))
}

/// bench(...) -> (output folder, rows JSON). See `grove.bench`.
#[pyfunction(name = "bench")]
#[pyo3(signature = (env="cartpole", batch=vec![1, 16, 256, 1024], sims=vec![32],
    net=vec!["mlp".to_string(), "uniform".to_string()], *, hidden=256,
    backend=vec!["cpu".to_string()], adapter="auto", repeats=7, threads=0,
    preset=vec!["thesis".to_string()], out=PathBuf::from("runs/bench"), progress=None))]
#[allow(clippy::too_many_arguments)]
pub fn run_bench(
    py: Python<'_>,
    env: &str,
    batch: Vec<usize>,
    sims: Vec<u32>,
    net: Vec<String>,
    hidden: usize,
    backend: Vec<String>,
    adapter: &str,
    repeats: usize,
    threads: usize,
    preset: Vec<String>,
    out: PathBuf,
    progress: Option<Py<PyAny>>,
) -> PyResult<(String, String)> {
    let spec = grove::bench::BenchSpec {
        env: env.to_string(),
        batches: batch,
        sims,
        nets: net
            .iter()
            .map(|n| n.parse())
            .collect::<grove::Result<_>>()
            .py_err()?,
        hidden,
        backends: backend
            .iter()
            .map(|b| b.parse())
            .collect::<grove::Result<_>>()
            .py_err()?,
        adapter: grove::backend::gpu::AdapterChoice::parse(adapter).py_err()?,
        repeats,
        threads,
        presets: preset,
    };
    spec.validate().py_err()?;
    if spec.batches.iter().any(|&b| b > 1 << 24) || spec.hidden > 1 << 14 {
        return Err(PyValueError::new_err(
            "batch values must be at most 2^24 trees and hidden at most 2^14",
        ));
    }
    let error: CallbackError = Arc::new(Mutex::new(None));
    let rows = watch::run(py, true, || {
        let rows = grove::bench::run(&spec, |done, total, row| {
            call_progress(&progress, &error, |py| {
                let d = PyDict::new(py);
                d.set_item("done", done)?;
                d.set_item("total", total)?;
                match row {
                    Ok(r) => {
                        let json = serde_json::to_string(r).unwrap_or_default();
                        d.set_item("row", arrays::json_loads(py, &json)?)?;
                    }
                    Err(e) => d.set_item("skipped", e.to_string())?,
                }
                Ok(d)
            })
        })?;
        grove::bench::write_records(&rows, &out)?;
        Ok::<_, grove::Error>(rows)
    })
    .map_err(|e| callback_error_or(&error, e))?;
    let rows = rows.map_err(|e| callback_error_or(&error, to_py(e)))?;
    let json = serde_json::to_string(&rows).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((out.display().to_string(), json))
}

/// evaluate(run_dir, episodes=20, seed=12345) -> list of returns: `grove eval`.
#[pyfunction(name = "evaluate")]
#[pyo3(signature = (run_dir, episodes=20, seed=12345))]
pub fn run_evaluate(
    py: Python<'_>,
    run_dir: PathBuf,
    episodes: usize,
    seed: u64,
) -> PyResult<Vec<f64>> {
    if episodes > 1 << 20 {
        return Err(PyValueError::new_err("episodes must be at most 2^20"));
    }
    let dir: &Path = &run_dir;
    watch::run(py, true, || train::evaluate(dir, episodes, seed))?.py_err()
}

//! `grove.Planner`: the one Rust `grove::Planner` behind a Python class, its results
//! (`PlanResult`, `Transition`) and the network weights in and out (`read_weights`,
//! `write_weights`).

use crate::arrays::{self, vec1, vec2};
use crate::evaluator::{ErrorSlot, Input, PyEvaluator, Watched};
use crate::model::{PyModel, PySimulator, RootRows, RootStash};
use crate::{IntoPy, to_py, watch};
use grove::BatchEnv;
use grove::backend::ExecutorInfo;
use grove::backend::gpu::AdapterChoice;
use grove::eval::mlp::PARAM_NAMES;
use grove::eval::spec::parse_activation;
use grove::eval::{Evaluator, EvaluatorKind, EvaluatorSpec, Mlp};
use grove::planner::BackendChoice;
use grove::search::{RESULT_COLUMNS, Results, SearchConfig};
use numpy::PyArrayDyn;
use numpy::ndarray::{ArrayD, IxDyn};
use pyo3::exceptions::{PyKeyError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyString};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};

/// Searches of at least this many simulations (B x n) run on a helper thread so that Ctrl-C is
/// seen while they run (`watch`); below it (about a millisecond) the thread would cost more than
/// the wait.
const LONG_SIMS: usize = 8192;

/// What the planner's lock guards: the Rust planner and, for the built-in network, a handle on
/// its parameters (a clone of the evaluator's `Mlp`: clones share them).
struct Inner {
    planner: grove::Planner,
    mlp: Option<Mlp>,
}

/// Batched planning: B trees searched together, one per root state, on the CPU or a GPU.
///
/// Shapes: B trees, S state values, O observation values, A actions (``grove.envs()`` lists S,
/// O and A per environment).
///
/// Arguments:
///     env: an environment name (``"cartpole"``, ``"acrobot-norm"``, ``"CartPole-v1"``...) or a
///         ``grove.VectorEnv`` from ``grove.make_vec`` (its environment and episode limit).
///     preset: the search preset, one of ``grove.PRESETS`` (original, no-bias, parent-init,
///         reward-norm, adaptive-norm, chapter4 = thesis, grove, uct, ...).
///     trees: B (default: ``len(keys)``, or 1).
///     simulations: n_MCTS per search (an int), or adaptive n_MCTS (4-1) as a dict
///         ``{"kind": "adaptive", "n_base": 8, "n_min": 4, "n_max": 32, "baseline":
///         {"kind": "all-history"}}``, which gives every tree its own budget per search.
///     backend: ``"cpu"``, ``"gpu"`` (wgpu) or ``"auto"`` (a GPU where the environment and the
///         evaluator have GPU forms, else the CPU; ``backend_note`` says which).
///     evaluator: ``"uniform"`` (priors 1/A, value 0), ``"mlp"`` (the built-in two-headed
///         network), ``"rollout"`` (random rollouts of ``rollout_depth`` steps), or a callable
///         ``f(x) -> (priors, values)`` with ``x`` float32 ``[L, O]`` (observations; ``[L, S]``
///         states with ``evaluator_input="states"``), priors ``[L, A]`` (rows are distributions)
///         and values ``[L]``: called once per simulation wave with the new leaves of all trees.
///         Default: ``"mlp"`` when ``weights`` is given, else ``"uniform"``.
///     adapter: the wgpu adapter for the GPU backend: auto, hardware or software.
///     hidden: the MLP's hidden width h (default: from ``weights``, else 256).
///     activation: the MLP's nonlinearity: elu (default), relu or tanh.
///     net_seed: seed of the MLP's initial weights (PyTorch's default initialization).
///     weights: a weights file (``weights.safetensors``) or a run folder of ``grove.train``.
///     keys: per-tree stream keys ``[B]`` (default ``0..B``): a tree searched with the same key
///         gives the same results in any batch.
///     seed: seeds tie-breaks, root noise and rollouts (the config's ``seed``).
///     threads: CPU threads (0: one per core).
///     config: a dict of search settings over the preset (any key of grove's ``SearchConfig``:
///         ``{"tree_reuse": False, "c": {"c_max": 1.0, "c_min": 1.0, "decay_steps": 0},
///         "root_noise": {"alpha": 0.3, "fraction": 0.25}, "gamma": 0.99, ...}``; unknown keys
///         are errors). ``simulations`` and ``seed`` win over it.
///     max_episode_steps: the environment's episode limit (default: the environment's).
///     model: instead of ``env``, a model written in Python: an object with ``root(states)`` ->
///         ``(priors [L, A], values [L][, legal [L, A]])`` and ``recurrent(states, actions)`` ->
///         ``(next [L, S], rewards [L], discounts [L], priors [L, A], values [L][, legal])``
///         (or a callable ``recurrent``, the roots' outputs then given to ``plan(root=...)``),
///         called once per simulation wave; discount 0 ends the episode, -1 hands the move to
///         the other player. Needs ``state_size`` (S) and ``actions`` (A).
///     logits: a model's priors are logits (softmaxed over the legal actions; default True).
///     masks: a model returns legal-action masks as its last output.
///
/// ``env`` may also be an environment written in Python: an object with ``state_size``,
/// ``num_actions`` and a batched ``step(states [L, S], actions [L]) -> (next, rewards,
/// terminated)`` (optionally ``observe``, ``legal_actions``, ``zero_sum``, ``name``), searched
/// with ``evaluator`` ("uniform", "mlp" or a callable). A planner over a model or a Python
/// environment has no ``advance``: plan from the next states.
///
/// Use: ``plan(states)`` searches from fresh roots ``[B, S]`` and returns a ``PlanResult``;
/// ``advance(actions)`` takes one action per tree and, with tree reuse, keeps the chosen
/// subtrees, so the next ``plan()`` (without states) continues from them.
///
/// The GIL is released while a search or a step runs; Ctrl-C stops a long search after its
/// current wave (the trees then need fresh roots: call ``plan(states)``).
#[pyclass(frozen, module = "grove", name = "Planner")]
pub struct Planner {
    inner: Mutex<Inner>,
    error: ErrorSlot,
    env_name: String,
    preset: String,
    evaluator_name: String,
    python_evaluator: bool,
    trees: usize,
    actions: usize,
    state_size: usize,
    obs_size: usize,
    max_sims: usize,
    note: String,
    executor: &'static str,
    config_json: String,
    /// A Python model's stash for `plan(root=...)` (`None` for every other planner).
    root_stash: Option<RootStash>,
}

/// The search config: the preset, `config` over it, then `simulations` and `seed` (the
/// library's `SearchConfig::with_json`).
fn search_config(
    preset: &str,
    config: Option<&Bound<'_, PyAny>>,
    simulations: Option<&Bound<'_, PyAny>>,
    seed: Option<u64>,
) -> PyResult<SearchConfig> {
    let json_err = |e: serde_json::Error| PyValueError::new_err(format!("search config: {e}"));
    let mut over = serde_json::json!({});
    if let Some(c) = config.filter(|c| !c.is_none()) {
        if !c.is_instance_of::<PyDict>() {
            return Err(PyTypeError::new_err(format!(
                "config must be a dict of search settings (e.g. {{\"tree_reuse\": False}}), got {}",
                arrays::type_name(c)
            )));
        }
        over = serde_json::from_str(&arrays::json_dumps(c, "config")?).map_err(json_err)?;
    }
    if let Some(s) = simulations.filter(|s| !s.is_none()) {
        over["simulations"] = if let Ok(n) = s.extract::<i64>() {
            if n < 1 {
                return Err(PyValueError::new_err(format!(
                    "simulations = {n}: n_MCTS must be at least 1"
                )));
            }
            serde_json::json!({"kind": "fixed", "n": n})
        } else if s.is_instance_of::<PyDict>() {
            serde_json::from_str(&arrays::json_dumps(s, "simulations")?).map_err(json_err)?
        } else {
            return Err(PyTypeError::new_err(format!(
                "simulations must be an int (n_MCTS) or a dict such as {{\"kind\": \"adaptive\", \"n_base\": 8, \"n_min\": 4, \"n_max\": 32, \"baseline\": {{\"kind\": \"all-history\"}}}}; got {}",
                arrays::type_name(s)
            )));
        };
    }
    if let Some(seed) = seed {
        over["seed"] = serde_json::json!(seed);
    }
    SearchConfig::preset(preset)
        .and_then(|base| base.with_json(&over, "search config"))
        .py_err()
}

/// The weights file a `weights` argument names (`grove::eval::spec::weights_file`).
fn weights_file(path: &Path) -> PyResult<PathBuf> {
    grove::eval::spec::weights_file(path).py_err()
}

/// The tensors of a safetensors file as f32.
fn load_tensors(path: &Path) -> PyResult<HashMap<String, candle_core::Tensor>> {
    candle_core::safetensors::load(path, &candle_core::Device::Cpu).map_err(|e| {
        PyValueError::new_err(format!(
            "{}: not a readable safetensors file: {e}",
            path.display()
        ))
    })
}

/// The environment an `env` argument names: a name, or a `grove.VectorEnv` (its core's name and
/// episode limit).
fn resolve_env(
    env: &Bound<'_, PyAny>,
    max_episode_steps: Option<usize>,
) -> PyResult<Arc<dyn BatchEnv>> {
    let (name, limit) = if let Ok(name) = env.extract::<String>() {
        (name, max_episode_steps)
    } else if let Ok(core) = env.getattr("_core")
        && let Ok(core) = core.cast::<crate::envs::VecEnvCore>()
    {
        let core = core.get();
        (
            core.env_name().to_string(),
            max_episode_steps.or(Some(core.limit())),
        )
    } else {
        return Err(PyTypeError::new_err(format!(
            "env must be an environment name (see grove.envs()) or a grove.VectorEnv; got {}",
            arrays::type_name(env)
        )));
    };
    let e = grove::env::make_with(
        &name,
        grove::EnvOptions {
            episode_limit: limit,
        },
    )
    .py_err()?;
    Ok(Arc::from(e))
}

/// What every planner over a model is made with (`Planner::new`'s arguments, checked).
struct Built<'a> {
    preset: &'a str,
    cfg: &'a SearchConfig,
    keys: &'a [u64],
    backend: &'a grove::Backend,
    threads: usize,
    error: &'a ErrorSlot,
}

impl Built<'_> {
    /// The planner over `model` (`names`: the problem's and the evaluator's), with the built-in
    /// network `mlp` where it evaluates, the model's root stash, and O = `obs`.
    fn finish(
        self,
        py: Python<'_>,
        model: Box<dyn grove::model::Model>,
        names: (String, String),
        mlp: Option<Mlp>,
        root_stash: Option<RootStash>,
        obs: usize,
    ) -> PyResult<Planner> {
        let (a, s) = (model.num_actions(), model.state_size());
        let (cfg, keys, backend) = (self.cfg.clone(), self.keys.to_vec(), self.backend.clone());
        let threads = self.threads;
        let make = move || grove::Planner::for_model_on(backend, model, cfg, keys, threads);
        let shape = (a, s, obs);
        self.made(py, make, names, (mlp, true), root_stash, shape)
    }

    /// The Python planner around the one `make` builds (off the GIL), for a problem of `shape`
    /// (A, S, O), with the built-in network `mlp` where it evaluates and `python` where Python
    /// code runs in its searches.
    fn made(
        self,
        py: Python<'_>,
        make: impl FnOnce() -> grove::Result<grove::Planner> + Send,
        (env_name, evaluator_name): (String, String),
        (mlp, python): (Option<Mlp>, bool),
        root_stash: Option<RootStash>,
        (a, s, obs): (usize, usize, usize),
    ) -> PyResult<Planner> {
        let config_json = serde_json::to_string(self.cfg)
            .map_err(|e| PyValueError::new_err(format!("search config: {e}")))?;
        let planner = py.detach(make).py_err()?;
        let executor = match planner.executor() {
            ExecutorInfo::Cpu { .. } => "cpu",
            ExecutorInfo::Gpu { .. } => "gpu",
        };
        Ok(Planner {
            note: planner.backend_note().to_string(),
            executor,
            inner: Mutex::new(Inner { planner, mlp }),
            error: self.error.clone(),
            env_name,
            preset: self.preset.to_string(),
            evaluator_name,
            python_evaluator: python,
            trees: self.keys.len(),
            actions: a,
            state_size: s,
            obs_size: obs,
            max_sims: self.cfg.simulations.max_per_search() as usize,
            config_json,
            root_stash,
        })
    }
}

/// `env` is an environment written in Python: not a name, not a `grove.VectorEnv`, and it has a
/// `step` method.
fn is_python_env(env: &Bound<'_, PyAny>) -> PyResult<bool> {
    if env.extract::<String>().is_ok() {
        return Ok(false);
    }
    if let Ok(core) = env.getattr("_core")
        && core.cast::<crate::envs::VecEnvCore>().is_ok()
    {
        return Ok(false);
    }
    env.hasattr("step")
}

/// A Python callable `f(x [L, cols]) -> (priors [L, A], values [L])` as an evaluator.
fn python_evaluator(
    f: &Bound<'_, PyAny>,
    input: Input,
    cols: usize,
    actions: usize,
    error: &ErrorSlot,
) -> PyResult<Box<dyn Evaluator>> {
    if !f.is_callable() {
        return Err(PyTypeError::new_err(format!(
            "evaluator must be \"uniform\", \"mlp\", \"rollout\" or a callable \
             f(obs [L, O]) -> (priors [L, A], values [L]); got {}",
            arrays::type_name(f)
        )));
    }
    Ok(Box::new(PyEvaluator::new(
        f.clone().unbind(),
        format!("python:{}", crate::model::label(f)),
        input,
        cols,
        actions,
        error.clone(),
    )))
}

impl Planner {
    fn lock(&self) -> PyResult<MutexGuard<'_, Inner>> {
        match self.inner.try_lock() {
            Ok(g) => Ok(g),
            Err(TryLockError::Poisoned(p)) => Ok(p.into_inner()),
            Err(TryLockError::WouldBlock) => Err(PyRuntimeError::new_err(
                "this Planner is busy with another call (from another thread, or from its own \
                 evaluator): use one Planner per thread",
            )),
        }
    }

    /// The Python exception an evaluator raised during the last call, else `e` converted.
    fn error_or(&self, e: grove::Error) -> PyErr {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        slot.take().unwrap_or_else(|| to_py(e))
    }

    fn clear_error(&self) {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).take();
    }

    /// A model planner's `plan(root=(priors [B, A], values [B]))`, checked.
    fn root_rows(&self, root: &Bound<'_, PyAny>) -> PyResult<RootRows> {
        if self.root_stash.is_none() {
            return Err(PyValueError::new_err(format!(
                "root= gives a model planner its roots' outputs; this planner evaluates with `{}`",
                self.evaluator_name
            )));
        }
        let (b, a) = (self.trees, self.actions);
        let wrong = || {
            PyTypeError::new_err(format!(
                "root must be a pair (priors [B, A], values [B]) = ([{b}, {a}], [{b}]); got {}",
                arrays::type_name(root)
            ))
        };
        if root.len().map_err(|_| wrong())? != 2 {
            return Err(wrong());
        }
        let mut rows = RootRows {
            priors: vec![0.0; b * a],
            values: vec![0.0; b],
        };
        arrays::copy_float_output(
            &root.get_item(0)?,
            "root priors",
            "[B, A]",
            &[b, a],
            &mut rows.priors,
        )?;
        arrays::copy_float_output(
            &root.get_item(1)?,
            "root values",
            "[B]",
            &[b],
            &mut rows.values,
        )?;
        Ok(rows)
    }

    fn mlp<'a>(&self, inner: &'a Inner) -> PyResult<&'a Mlp> {
        inner.mlp.as_ref().ok_or_else(|| {
            PyValueError::new_err(format!(
                "this planner evaluates with `{}`, not the built-in network: create it with \
                 evaluator=\"mlp\" (or weights=...)",
                self.evaluator_name
            ))
        })
    }
}

#[pymethods]
impl Planner {
    #[new]
    #[pyo3(signature = (env=None, preset="thesis", trees=None, simulations=None, backend="cpu",
        evaluator=None, *, model=None, state_size=None, actions=None, logits=true, masks=false,
        adapter="auto", hidden=None, activation=None, net_seed=0, weights=None,
        rollout_depth=50, evaluator_input="obs", keys=None, seed=None, threads=0, config=None,
        max_episode_steps=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        env: Option<&Bound<'_, PyAny>>,
        preset: &str,
        trees: Option<usize>,
        simulations: Option<&Bound<'_, PyAny>>,
        backend: &str,
        evaluator: Option<&Bound<'_, PyAny>>,
        model: Option<&Bound<'_, PyAny>>,
        state_size: Option<usize>,
        actions: Option<usize>,
        logits: bool,
        masks: bool,
        adapter: &str,
        hidden: Option<usize>,
        activation: Option<&str>,
        net_seed: u64,
        weights: Option<PathBuf>,
        rollout_depth: usize,
        evaluator_input: &str,
        keys: Option<Vec<u64>>,
        seed: Option<u64>,
        threads: usize,
        config: Option<&Bound<'_, PyAny>>,
        max_episode_steps: Option<usize>,
    ) -> PyResult<Self> {
        let cfg = search_config(preset, config, simulations, seed)?;
        let keys = match (keys, trees) {
            (Some(k), Some(b)) if k.len() != b => {
                return Err(PyValueError::new_err(format!(
                    "keys has {} entries but trees = {b}: give one key per tree",
                    k.len()
                )));
            }
            (Some(k), _) => k,
            (None, b) => (0..b.unwrap_or(1) as u64).collect(),
        };
        let b = keys.len();
        if b == 0 {
            return Err(PyValueError::new_err(
                "trees = 0: a planner needs at least one tree",
            ));
        }
        let backend = grove::Backend::from_choice(
            backend.parse::<BackendChoice>().py_err()?,
            AdapterChoice::parse(adapter).py_err()?,
        );
        let error: ErrorSlot = Arc::new(Mutex::new(None));
        let choice: Option<&Bound<'_, PyAny>> = evaluator.filter(|e| !e.is_none());
        let env = env.filter(|e| !e.is_none());
        let built = Built {
            preset,
            cfg: &cfg,
            keys: &keys,
            backend: &backend,
            threads,
            error: &error,
        };
        if let Some(m) = model.filter(|m| !m.is_none()) {
            if env.is_some() || choice.is_some() {
                return Err(PyValueError::new_err(
                    "model= brings its own dynamics, priors and values: give it without env= and evaluator=",
                ));
            }
            let (s, a) = match (state_size, actions) {
                (Some(s), Some(a)) => (s, a),
                _ => {
                    return Err(PyValueError::new_err(
                        "a model planner needs state_size= (S, the floats of a state or embedding) and actions= (A)",
                    ));
                }
            };
            let pm = PyModel::new(m, s, a, logits, masks, error.clone())?;
            let stash = pm.stash();
            let name = grove::model::Model::name(&pm).to_string();
            return built.finish(py, Box::new(pm), (name.clone(), name), None, Some(stash), 0);
        }
        let env = env.ok_or_else(|| {
            PyTypeError::new_err(
                "give env= (an environment name, a grove.VectorEnv, or a Python environment with step(states, actions)) or model= (an object with root and recurrent)",
            )
        })?;
        // The evaluator: a built-in one by name (the library's `EvaluatorSpec` decides the rest),
        // else (`None`) the callable `choice`.
        let name = match choice {
            None if weights.is_some() => Some("mlp".to_string()),
            None => Some("uniform".to_string()),
            Some(e) => e.extract::<String>().ok(),
        };
        let spec = |name: &str| -> PyResult<EvaluatorSpec> {
            Ok(EvaluatorSpec {
                kind: name.parse().py_err()?,
                hidden,
                activation: activation.map(parse_activation).transpose().py_err()?,
                net_seed,
                weights: weights.clone(),
                rollout_depth,
            })
        };
        let input = Input::parse(evaluator_input)?;
        if is_python_env(env)? {
            let sim = PySimulator::new(env, error.clone())?;
            let (o, a, s) = (
                grove::model::Simulator::obs_size(&sim),
                grove::model::Simulator::num_actions(&sim),
                grove::model::Simulator::state_size(&sim),
            );
            let sim_name = grove::model::Simulator::name(&sim).to_string();
            let (eval, mlp): (Box<dyn Evaluator>, Option<Mlp>) = match name {
                None => {
                    let f = choice.ok_or_else(|| PyTypeError::new_err("no evaluator"))?;
                    let cols = if input == Input::Obs { o } else { s };
                    (python_evaluator(f, input, cols, a, &error)?, None)
                }
                Some(name) => {
                    let spec = spec(&name)?;
                    match spec.kind {
                        EvaluatorKind::Mlp => {
                            let m = spec.mlp_for(o, a, &sim_name).py_err()?;
                            (Box::new(Watched(Box::new(m.clone()))), Some(m))
                        }
                        EvaluatorKind::Uniform => (
                            Box::new(Watched(Box::new(grove::eval::UniformEvaluator))),
                            None,
                        ),
                        _ => {
                            return Err(PyValueError::new_err(format!(
                                "evaluator `{name}` needs one of grove's environments; a Python \
                                 environment is searched with \"uniform\", \"mlp\" or a callable"
                            )));
                        }
                    }
                }
            };
            let eval_name = eval.name().to_string();
            let model = grove::model::EnvModel::with_simulator(Box::new(sim), eval);
            return built.finish(py, Box::new(model), (sim_name, eval_name), mlp, None, o);
        }
        let env = resolve_env(env, max_episode_steps)?;
        let (eval, mlp, python): (Box<dyn Evaluator>, Option<Mlp>, bool) = match name {
            Some(name) => {
                let spec = spec(&name)?;
                let mlp = match spec.kind {
                    // Kept as the handle on the evaluator's parameters (clones share them).
                    EvaluatorKind::Mlp => Some(spec.mlp(env.as_ref()).py_err()?),
                    _ => None,
                };
                let eval: Box<dyn Evaluator> = match &mlp {
                    Some(m) => Box::new(Watched(Box::new(m.clone()))),
                    None => Box::new(Watched(spec.build(&env, cfg.gamma, cfg.seed).py_err()?)),
                };
                (eval, mlp, false)
            }
            None => {
                let f = choice.ok_or_else(|| PyTypeError::new_err("no evaluator"))?;
                if weights.is_some() {
                    return Err(PyValueError::new_err(
                        "weights= loads the built-in network; a Python evaluator brings its own",
                    ));
                }
                let cols = match input {
                    Input::Obs => env.obs_size(),
                    Input::States => env.state_size(),
                };
                let pe = python_evaluator(f, input, cols, env.num_actions(), &error)?;
                (pe, None, true)
            }
        };
        let names = (env.name().to_string(), eval.name().to_string());
        let shape = (env.num_actions(), env.state_size(), env.obs_size());
        let (cfg, keys, backend) = (cfg.clone(), keys.clone(), backend.clone());
        let make = move || grove::Planner::on(backend, env, eval, cfg, keys, threads);
        built.made(py, make, names, (mlp, python), None, shape)
    }

    /// plan(states=None, legal=None, root=None) -> PlanResult
    ///
    /// One search of every tree. With ``states`` (float32 ``[B, S]``), every tree first becomes a
    /// fresh root with that state; without, the search continues from the current roots (after
    /// ``advance``, the reused subtrees). Per-tree statistics (the return normalizer, the
    /// variance baseline, the decision count behind the c schedule) carry on across calls.
    ///
    /// ``legal`` (bool ``[B, A]``, with ``states``) masks the roots: no tree policy selects an
    /// illegal root action, and the action, the noise and the policy target are zero there
    /// (mctx's ``invalid_actions``, negated), on top of any mask of the environment or model.
    /// ``root`` (a model planner's, with ``states``): the roots' ``(priors [B, A], values [B])``
    /// (priors as logits where the planner was made with ``logits=True``), used instead of the
    /// model's ``root`` method (mctx's ``RootFnOutput``).
    ///
    /// An exception raised by a Python evaluator, model or environment is raised here,
    /// unchanged; the trees are then mid-search, so the next call must pass ``states``.
    #[pyo3(signature = (states=None, legal=None, root=None))]
    fn plan(
        &self,
        py: Python<'_>,
        states: Option<&Bound<'_, PyAny>>,
        legal: Option<&Bound<'_, PyAny>>,
        root: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PlanResult> {
        let (b, a) = (self.trees, self.actions);
        let roots = match states.filter(|s| !s.is_none()) {
            Some(s) => Some(arrays::f32_matrix(
                s,
                "states",
                "[B, S]",
                Some(b),
                self.state_size,
            )?),
            None => None,
        };
        let legal = match legal.filter(|l| !l.is_none()) {
            Some(l) => {
                let mut out = vec![false; b * a];
                arrays::copy_bool_output(l, "legal", "[B, A]", &[b, a], &mut out)?;
                Some(out)
            }
            None => None,
        };
        let root = match root.filter(|r| !r.is_none()) {
            Some(r) => Some(self.root_rows(r)?),
            None => None,
        };
        if roots.is_none() && (legal.is_some() || root.is_some()) {
            return Err(PyValueError::new_err(
                "legal= and root= describe fresh roots: pass states= with them",
            ));
        }
        let slice = match &roots {
            Some(r) => Some(
                r.as_slice()
                    .map_err(|e| PyValueError::new_err(e.to_string()))?,
            ),
            None => None,
        };
        let mut guard = self.lock()?;
        let inner = &mut *guard;
        self.clear_error();
        if let (Some(rows), Some(stash)) = (root, &self.root_stash) {
            *stash.lock().unwrap_or_else(|p| p.into_inner()) = Some(rows);
        }
        let long = self.python_evaluator || self.trees.saturating_mul(self.max_sims) >= LONG_SIMS;
        let out = watch::run(py, long, || -> grove::Result<Results> {
            let r = match (slice, &legal) {
                (Some(s), Some(l)) => inner.planner.plan_legal(s, l)?,
                (Some(s), None) => inner.planner.plan(s)?,
                (None, _) => inner.planner.search()?,
            };
            Ok(r.clone())
        })?;
        if let Some(stash) = &self.root_stash {
            // Unused roots' outputs (an error before the root call) do not reach the next search.
            stash.lock().unwrap_or_else(|p| p.into_inner()).take();
        }
        let results = out.map_err(|e| self.error_or(e))?;
        Ok(PlanResult::new(results))
    }

    /// tree() -> dict[str, numpy.ndarray]
    ///
    /// The trees of the last search as arrays in mctx's ``Tree`` layout (``grove::tree``): with
    /// B trees, N nodes (the most any tree uses), A actions and S state values, ``node_visits``,
    /// ``raw_values``, ``node_values``, ``parents`` (-1 at the root), ``action_from_parent``
    /// (-1 at the root) ``[B, N]``; ``children_index`` (-1: none), ``children_prior``,
    /// ``children_prior_logits``, ``children_visits``, ``children_rewards``,
    /// ``children_discounts``, ``children_values``, ``children_q`` (W / n) and
    /// ``children_legal`` ``[B, N, A]``; ``embeddings`` ``[B, N, S]`` and
    /// ``root_invalid_actions`` ``[B, A]``. ``grove.SearchTree(planner.tree())`` adds mctx's
    /// ``summary()``.
    fn tree<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let mut guard = self.lock()?;
        let planner = &mut guard.planner;
        let t = py.detach(move || planner.tree()).py_err()?;
        let (b, n, a, s) = (t.trees, t.nodes, t.actions, t.state_size);
        let out = PyDict::new(py);
        let put = |name: &str, arr: Bound<'py, PyAny>| out.set_item(name, arr);
        let shaped =
            |v: Bound<'py, PyAny>, dims: &[usize]| v.call_method1("reshape", (dims.to_vec(),));
        put(
            "node_visits",
            shaped(arrays::vec1(py, t.node_visits), &[b, n])?,
        )?;
        put(
            "raw_values",
            shaped(arrays::vec1(py, t.raw_values), &[b, n])?,
        )?;
        put(
            "node_values",
            shaped(arrays::vec1(py, t.node_values), &[b, n])?,
        )?;
        put("parents", shaped(arrays::vec1(py, t.parents), &[b, n])?)?;
        put(
            "action_from_parent",
            shaped(arrays::vec1(py, t.action_from_parent), &[b, n])?,
        )?;
        let edges: [(&str, Vec<f32>); 6] = [
            ("children_prior", t.children_prior),
            ("children_prior_logits", t.children_prior_logits),
            ("children_rewards", t.children_rewards),
            ("children_discounts", t.children_discounts),
            ("children_values", t.children_values),
            ("children_q", t.children_q),
        ];
        for (name, v) in edges {
            put(name, shaped(arrays::vec1(py, v), &[b, n, a])?)?;
        }
        put(
            "children_index",
            shaped(arrays::vec1(py, t.children_index), &[b, n, a])?,
        )?;
        put(
            "children_visits",
            shaped(arrays::vec1(py, t.children_visits), &[b, n, a])?,
        )?;
        put(
            "children_legal",
            shaped(arrays::vec1(py, t.children_legal), &[b, n, a])?,
        )?;
        put(
            "embeddings",
            shaped(arrays::vec1(py, t.embeddings), &[b, n, s])?,
        )?;
        put(
            "root_invalid_actions",
            shaped(arrays::vec1(py, t.root_invalid_actions), &[b, a])?,
        )?;
        Ok(out)
    }

    /// advance(actions, reset_mask=None, reset_states=None) -> Transition
    ///
    /// Takes ``actions`` (integers ``[B]``, usually ``result.action``) from every root: steps the
    /// environment and, with tree reuse (on in every preset), keeps the subtree under each action
    /// as the tree's new root (a fresh root where that edge was never expanded). Then every tree
    /// with ``reset_mask[t]`` true (bool ``[B]``) becomes a fresh root with ``reset_states[t]``
    /// (float32 ``[B, S]``; rows where the mask is false are ignored), e.g. where an episode
    /// ended. Returns the step taken (before those resets). Follow it with ``plan()``.
    #[pyo3(signature = (actions, reset_mask=None, reset_states=None))]
    fn advance(
        &self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        reset_mask: Option<&Bound<'_, PyAny>>,
        reset_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Transition> {
        let (b, s) = (self.trees, self.state_size);
        let acts = arrays::index_vector(actions, "actions", b, self.actions, "tree")?;
        let mask = match reset_mask.filter(|m| !m.is_none()) {
            Some(m) => Some(arrays::bool_vector(m, "reset_mask", b)?),
            None => None,
        };
        let fresh = match reset_states.filter(|m| !m.is_none()) {
            Some(x) => Some(arrays::f32_matrix(x, "reset_states", "[B, S]", Some(b), s)?),
            None => None,
        };
        if mask.is_some() != fresh.is_some() {
            return Err(PyValueError::new_err(
                "reset_mask and reset_states go together: reset_mask (bool [B]) says which trees \
                 start again, reset_states (float32 [B, S]) their fresh root states",
            ));
        }
        let fresh_slice = match &fresh {
            Some(f) => Some(
                f.as_slice()
                    .map_err(|e| PyValueError::new_err(e.to_string()))?,
            ),
            None => None,
        };
        let mut guard = self.lock()?;
        let inner = &mut *guard;
        let tr = py
            .detach(|| -> grove::Result<grove::Transition> {
                let tr = inner.planner.advance(&acts)?.clone();
                if let (Some(m), Some(f)) = (&mask, fresh_slice) {
                    for (t, _) in m.iter().enumerate().filter(|(_, on)| **on) {
                        inner.planner.reset_tree(t, &f[t * s..(t + 1) * s])?;
                    }
                }
                Ok(tr)
            })
            .py_err()?;
        Transition::new(py, tr, b, s)
    }

    /// set_roots(states, mask=None)
    ///
    /// Makes every tree (or, with ``mask`` bool ``[B]``, the trees where it is true) a fresh root
    /// with its row of ``states`` (float32 ``[B, S]``), without searching. ``plan(states)`` is
    /// ``set_roots(states)`` then ``plan()``.
    #[pyo3(signature = (states, mask=None))]
    fn set_roots(
        &self,
        py: Python<'_>,
        states: &Bound<'_, PyAny>,
        mask: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let (b, s) = (self.trees, self.state_size);
        let roots = arrays::f32_matrix(states, "states", "[B, S]", Some(b), s)?;
        let slice = roots
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let mask = match mask.filter(|m| !m.is_none()) {
            Some(m) => Some(arrays::bool_vector(m, "mask", b)?),
            None => None,
        };
        let mut guard = self.lock()?;
        let inner = &mut *guard;
        py.detach(|| -> grove::Result<()> {
            match &mask {
                None => inner.planner.set_roots(slice),
                Some(m) => {
                    for (t, _) in m.iter().enumerate().filter(|(_, on)| **on) {
                        inner.planner.reset_tree(t, &slice[t * s..(t + 1) * s])?;
                    }
                    Ok(())
                }
            }
        })
        .py_err()
    }

    /// restart(seed)
    ///
    /// Starts the planner over as if it had just been made with ``seed``: every tree's
    /// statistics afresh (decision counts, normalizers, budgets) and the next ``plan`` needs
    /// states; the forest is kept allocated (``grove.mctx`` reuses one planner this way).
    fn restart(&self, seed: u64) -> PyResult<()> {
        self.lock()?.planner.restart(seed);
        Ok(())
    }

    /// set_budgets(budgets)
    ///
    /// Gives every tree its own simulations per search: ``budgets`` (integers ``[B]``) replaces
    /// the planner's ``simulations`` (n_MCTS, or n_base when adaptive) for tree t from the next
    /// search on; 0 gives a tree the planner's back. The trees' capacity stays sized from
    /// ``simulations``: raise ``capacity`` (``config={"capacity": N}``) for budgets far above it.
    fn set_budgets(&self, py: Python<'_>, budgets: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = arrays::index_vector(budgets, "budgets", self.trees, (1 << 24) + 1, "tree")?;
        let mut guard = self.lock()?;
        let inner = &mut *guard;
        py.detach(|| inner.planner.set_budgets(&n)).py_err()
    }

    /// load_weights(path)
    ///
    /// Loads the built-in network's parameters from a weights file (``weights.safetensors``, or
    /// a snapshot under ``weights/``) or a run folder (its ``weights.safetensors``). The shapes
    /// must match this planner's network (same environment and hidden width).
    fn load_weights(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let guard = self.lock()?;
        let mlp = self.mlp(&guard)?;
        let file = weights_file(&path)?;
        py.detach(|| mlp.load(&file)).py_err()
    }

    /// weights() -> dict[str, numpy.ndarray]
    ///
    /// The built-in network's parameters, float32, named as in grove's weights files (PyTorch's
    /// ``nn.Linear`` layout, ``weight [out, in]``): ``l1.weight [h, O]``, ``l1.bias [h]``,
    /// ``l2.weight [h, h]``, ``l2.bias [h]``, ``policy.weight [A, h]``, ``policy.bias [A]``,
    /// ``value.weight [1, h]``, ``value.bias [1]``. The network is ``x -> act(l1) -> act(l2)``,
    /// then softmax of ``policy`` (priors) and ``value`` (V).
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let guard = self.lock()?;
        let mlp = self.mlp(&guard)?;
        let flat = mlp.flat_params().py_err()?;
        let out = PyDict::new(py);
        for ((name, var), values) in PARAM_NAMES.iter().zip(mlp.vars()).zip(flat) {
            let a = ArrayD::from_shape_vec(IxDyn(var.dims()), values)
                .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
            out.set_item(*name, PyArrayDyn::from_owned_array(py, a))?;
        }
        Ok(out)
    }

    /// set_weights(weights)
    ///
    /// Replaces the built-in network's parameters by ``weights``, a dict with the eight arrays
    /// that ``weights()`` returns (any float dtype or array-like, e.g. a PyTorch ``state_dict``
    /// converted with ``.numpy()``), of exactly those shapes.
    fn set_weights(&self, weights: &Bound<'_, PyAny>) -> PyResult<()> {
        let guard = self.lock()?;
        let mlp = self.mlp(&guard)?;
        let mut params = Vec::with_capacity(PARAM_NAMES.len());
        for (name, var) in PARAM_NAMES.iter().zip(mlp.vars()) {
            let dims = var.dims().to_vec();
            let item = weights.get_item(*name).map_err(|_| {
                PyKeyError::new_err(format!(
                    "weights has no `{name}` (shape {dims:?}); it needs {}",
                    PARAM_NAMES.join(", ")
                ))
            })?;
            let mut v = vec![0.0f32; var.elem_count()];
            let symbols = format!("{dims:?}");
            arrays::copy_float_output(&item, name, &symbols, &dims, &mut v)?;
            params.push(v);
        }
        mlp.set_flat_params(&params).py_err()
    }

    /// set_profiling(on)
    ///
    /// Turns phase timing on (from zero) or off; profiled searches run a little slower.
    fn set_profiling(&self, on: bool) -> PyResult<()> {
        self.lock()?.planner.set_profiling(on);
        Ok(())
    }

    /// phase_times() -> dict | None
    ///
    /// Seconds per phase (select, expand, evaluate, backup, other) since profiling was turned on.
    fn phase_times<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(t) = self.lock()?.planner.phase_times() else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("select", t.select)?;
        d.set_item("expand", t.expand)?;
        d.set_item("evaluate", t.evaluate)?;
        d.set_item("backup", t.backup)?;
        d.set_item("other", t.other)?;
        Ok(Some(d))
    }

    /// B: trees searched together.
    #[getter]
    fn trees(&self) -> usize {
        self.trees
    }

    /// A: actions per node.
    #[getter]
    fn num_actions(&self) -> usize {
        self.actions
    }

    /// S: values per environment state.
    #[getter]
    fn state_size(&self) -> usize {
        self.state_size
    }

    /// O: values per observation (what a network sees).
    #[getter]
    fn obs_size(&self) -> usize {
        self.obs_size
    }

    /// The environment's registry name (``cartpole``, ``acrobot-norm``...).
    #[getter]
    fn env(&self) -> &str {
        &self.env_name
    }

    /// The search preset the planner started from.
    #[getter]
    fn preset(&self) -> &str {
        &self.preset
    }

    /// The evaluator's name (``uniform``, ``mlp``, ``rollout``, ``python:<callable>``).
    #[getter]
    fn evaluator(&self) -> &str {
        &self.evaluator_name
    }

    /// ``"cpu"`` or ``"gpu"``: which executor runs the searches.
    #[getter]
    fn executor(&self) -> &str {
        self.executor
    }

    /// A sentence naming the executor (threads or adapter) and, for backend="auto" on the CPU,
    /// why no GPU was used.
    #[getter]
    fn backend_note(&self) -> &str {
        &self.note
    }

    /// The most simulations one search runs per tree (n_MCTS, or n_base + n_max when adaptive).
    #[getter]
    fn simulations(&self) -> usize {
        self.max_sims
    }

    /// The resolved search config as a dict (the keys ``config=`` accepts).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::json_loads(py, &self.config_json)
    }

    /// Decisions each tree has finished, int64 ``[B]`` (what drives the c schedule).
    #[getter]
    fn decisions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let guard = self.lock()?;
        let d: Vec<i64> = guard
            .planner
            .stats()
            .trees
            .iter()
            .map(|t| t.decisions as i64)
            .collect();
        Ok(vec1(py, d))
    }

    fn __repr__(&self) -> String {
        format!(
            "Planner(env={:?}, preset={:?}, trees={}, simulations={}, evaluator={:?}, executor={:?})",
            self.env_name,
            self.preset,
            self.trees,
            self.max_sims,
            self.evaluator_name,
            self.executor
        )
    }
}

/// The results of one search over B trees with A actions (``Planner.plan``). Arrays are made on
/// first access and kept; row ``t`` of every array is tree ``t``.
///
/// Headline fields: ``action`` int64 ``[B]`` (the most visited root action), ``policy`` float32
/// ``[B, A]`` (the policy target pi_hat (2-13)), ``root_value`` float32 ``[B]`` (the root's mean
/// value estimate V_hat), ``visit_counts`` int64 ``[B, A]`` (root visit counts, reused
/// subtrees' visits included), ``q`` float32 ``[B, A]`` (root Q, raw).
#[pyclass(frozen, module = "grove", name = "PlanResult")]
pub struct PlanResult {
    r: Results,
    /// One NumPy array per column of `grove::search::RESULT_COLUMNS`, made on first use.
    cache: Vec<PyOnceLock<Py<PyAny>>>,
}

impl PlanResult {
    fn new(r: Results) -> Self {
        PlanResult {
            r,
            cache: RESULT_COLUMNS.iter().map(|_| PyOnceLock::new()).collect(),
        }
    }

    fn cached<'py>(
        &self,
        py: Python<'py>,
        slot: usize,
        make: impl FnOnce() -> PyResult<Bound<'py, PyAny>>,
    ) -> PyResult<Py<PyAny>> {
        self.cache[slot]
            .get_or_try_init(py, || make().map(Bound::unbind))
            .map(|o| o.clone_ref(py))
    }

    /// Column `v` as a NumPy array: `[B]` (width 1) or `[B, A]`; counts as int64.
    fn array<'py, T: Copy + IntoNumpyValue>(
        &self,
        py: Python<'py>,
        v: &[T],
        per_action: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let values: Vec<T::Out> = v.iter().map(|&x| x.numpy_value()).collect();
        if per_action {
            vec2(py, values, self.r.trees, self.r.actions)
        } else {
            Ok(vec1(py, values))
        }
    }
}

/// How a result column's values reach NumPy: counts as int64, floats as float32.
trait IntoNumpyValue {
    type Out: numpy::Element + Copy;
    fn numpy_value(self) -> Self::Out;
}

impl IntoNumpyValue for u32 {
    type Out = i64;
    fn numpy_value(self) -> i64 {
        self as i64
    }
}

impl IntoNumpyValue for f32 {
    type Out = f32;
    fn numpy_value(self) -> f32 {
        self
    }
}

/// NumPy's name of a column's type.
macro_rules! numpy_dtype {
    (u32) => {
        "int64"
    };
    (f32) => {
        "float32"
    };
}

/// A column's shape, in symbols.
macro_rules! numpy_shape {
    (tree) => {
        "[B]"
    };
    (action) => {
        "[B, A]"
    };
}

/// `PlanResult`'s methods: a getter per result column and `tree(t)` with every column, from
/// the one list of the columns (`grove::with_result_columns!`).
macro_rules! plan_result_methods {
    ($( $name:ident, $py:ident, $ty:ident, $w:ident, $doc:literal; )*) => {
        #[pymethods]
        impl PlanResult {
            $(
                #[doc = concat!(numpy_dtype!($ty), " ``", numpy_shape!($w), "``: ", $doc, ".")]
                #[getter]
                fn $py(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
                    let slot = RESULT_COLUMNS
                        .iter()
                        .position(|c| c.name == stringify!($name))
                        .expect("the column is in RESULT_COLUMNS");
                    self.cached(py, slot, || {
                        self.array(py, &self.r.$name, stringify!($w) == "action")
                    })
                }
            )*

            /// B.
            #[getter]
            fn trees(&self) -> usize {
                self.r.trees
            }

            /// A.
            #[getter]
            fn num_actions(&self) -> usize {
                self.r.actions
            }

            /// draw_actions(temperature, seed) -> numpy.ndarray
            ///
            /// int32 ``[B]``: an action per tree drawn from its root visit counts at
            /// ``temperature``, ``p(a) = n(a)^(1/T) / sum_b n(b)^(1/T)`` (mctx's
            /// ``muzero_policy``), from ``seed``; ``temperature`` 0 takes the most visited (the
            /// first of ties). ``grove::search::draw_by_visits``.
            fn draw_actions<'py>(
                &self,
                py: Python<'py>,
                temperature: f64,
                seed: u64,
            ) -> PyResult<Bound<'py, PyAny>> {
                let drawn =
                    grove::search::draw_by_visits(&self.r.visits, self.r.actions, temperature, seed)
                        .py_err()?;
                let out: Vec<i32> = drawn.into_iter().map(|k| k as i32).collect();
                Ok(vec1(py, out))
            }

            /// tree(t) -> dict: tree ``t``'s row of every field, as Python numbers and lists.
            fn tree<'py>(&self, py: Python<'py>, t: usize) -> PyResult<Bound<'py, PyAny>> {
                if t >= self.r.trees {
                    return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                        "tree {t} is out of range: this result has {} trees",
                        self.r.trees
                    )));
                }
                let r = self.r.tree(t);
                let d = PyDict::new(py);
                $( d.set_item(stringify!($py), r.$name)?; )*
                Ok(d.into_any())
            }

            fn __len__(&self) -> usize {
                self.r.trees
            }

            fn __repr__(&self) -> String {
                let names: Vec<&str> = RESULT_COLUMNS.iter().map(|c| c.python).collect();
                format!(
                    "PlanResult(trees={}, num_actions={}; fields: {})",
                    self.r.trees,
                    self.r.actions,
                    names.join(", ")
                )
            }
        }
    };
}

grove::with_result_columns!(plan_result_methods);

/// One step of every root (``Planner.advance``): ``next_states`` float32 ``[B, S]``, ``rewards``
/// float32 ``[B]``, ``terminated`` bool ``[B]`` (the episode ended there), ``reused`` bool
/// ``[B]`` (the tree kept the subtree under the action).
#[pyclass(frozen, module = "grove", name = "Transition")]
pub struct Transition {
    /// float32 ``[B, S]``: the states after the actions.
    #[pyo3(get)]
    next_states: Py<PyAny>,
    /// float32 ``[B]``: the rewards of the actions.
    #[pyo3(get)]
    rewards: Py<PyAny>,
    /// bool ``[B]``: the episode ended there.
    #[pyo3(get)]
    terminated: Py<PyAny>,
    /// bool ``[B]``: the tree kept its subtree (tree reuse, and the edge had been expanded).
    #[pyo3(get)]
    reused: Py<PyAny>,
}

impl Transition {
    fn new(py: Python<'_>, tr: grove::Transition, b: usize, s: usize) -> PyResult<Self> {
        Ok(Transition {
            next_states: vec2(py, tr.next_states, b, s)?.unbind(),
            rewards: vec1(py, tr.rewards).unbind(),
            terminated: vec1(py, tr.terminated).unbind(),
            reused: vec1(py, tr.reused).unbind(),
        })
    }
}

#[pymethods]
impl Transition {
    fn __repr__(&self, py: Python<'_>) -> String {
        let b = self
            .rewards
            .bind(py)
            .len()
            .map_or_else(|_| "?".into(), |n| n.to_string());
        format!("Transition(trees={b}; fields: next_states, rewards, terminated, reused)")
    }
}

/// read_weights(path) -> dict[str, numpy.ndarray]
///
/// The tensors of a safetensors file (a run's ``weights.safetensors``, or one written by
/// ``write_weights``), as float32 arrays by name. For grove's network these are the eight arrays
/// of ``Planner.weights()``.
#[pyfunction]
pub fn read_weights<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let file = weights_file(&path)?;
    let tensors = load_tensors(&file)?;
    let out = PyDict::new(py);
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        let t = &tensors[name];
        let values: Vec<f32> = t
            .to_dtype(candle_core::DType::F32)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| PyValueError::new_err(format!("{}: `{name}`: {e}", file.display())))?;
        let a = ArrayD::from_shape_vec(IxDyn(t.dims()), values)
            .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
        out.set_item(PyString::new(py, name), PyArrayDyn::from_owned_array(py, a))?;
    }
    Ok(out)
}

/// write_weights(path, weights)
///
/// Writes a dict of float arrays (name -> array of any shape) as a safetensors file, e.g. a
/// network trained in PyTorch under grove's names (see ``Planner.weights()``) for
/// ``Planner(weights=path)``.
#[pyfunction]
pub fn write_weights(path: PathBuf, weights: &Bound<'_, PyDict>) -> PyResult<()> {
    let mut map: HashMap<String, candle_core::Tensor> = HashMap::new();
    for (k, v) in weights.iter() {
        let name: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("weights' keys must be strings"))?;
        let shape: Vec<usize> = arrays::numpy(v.py())?
            .call_method1("shape", (&v,))?
            .extract()?;
        let mut values = vec![0.0f32; shape.iter().product()];
        let symbols = format!("{shape:?}");
        arrays::copy_float_output(&v, &name, &symbols, &shape, &mut values)?;
        let t = candle_core::Tensor::from_vec(values, shape, &candle_core::Device::Cpu)
            .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
        map.insert(name, t);
    }
    candle_core::safetensors::save(&map, &path).map_err(|e| {
        pyo3::exceptions::PyOSError::new_err(format!("writing {}: {e}", path.display()))
    })
}

//! Batched planning as a library call: an environment, an evaluator and a search config; B root
//! states in, one action, a policy and the root statistics per root out.
//!
//! ```
//! use grove::{Planner, env, eval::RolloutEvaluator, search::SearchConfig};
//! use std::sync::Arc;
//! let env: Arc<dyn grove::BatchEnv> = Arc::from(env::make("cartpole")?);
//! let eval = RolloutEvaluator::new(env.clone(), 50, 1.0, 0);
//! let mut planner = Planner::new(env.clone(), Box::new(eval), SearchConfig::preset("uct")?, 64)?;
//! let mut roots = vec![0.0; 64 * env.state_size()];
//! env.reset(0, &mut roots)?;
//! let results = planner.plan(&roots)?;
//! println!("tree 0 takes action {}", results.action[0]);
//! let actions = results.action.clone(); // `results` borrows the planner until here
//! let step = planner.advance(&actions)?; // tree reuse: the subtrees stay
//! println!("tree 0 got reward {}", step.rewards[0]);
//! # Ok::<(), grove::Error>(())
//! ```

use crate::backend::gpu::{AdapterChoice, GpuContext, GpuExecutor};
use crate::backend::{CpuExecutor, Executor, ExecutorInfo, PhaseTimes, Source, Transition};
use crate::env::{BatchEnv, check_actions};
use crate::error::{Error, Result, check_len};
use crate::eval::Evaluator;
use crate::forest::{Forest, Shape};
use crate::model::{ChanceModel, Model, StochasticModel};
use crate::search::{ForestStats, Results, SearchConfig};
use std::borrow::Cow;
use std::sync::Arc;

/// Where a planner's searches run.
#[derive(Clone, Debug, Default)]
pub enum Backend {
    /// The rayon executor (`backend::cpu`).
    #[default]
    Cpu,
    /// The wgpu executor on the adapter `adapter` picks; an error if none is usable, or if the
    /// environment has no WGSL form. An evaluator without a shader ([`Evaluator::device`]) is
    /// run on the host: each simulation's leaves are read back, evaluated and written again.
    Gpu {
        /// Which adapter (hardware, software, or the best there is).
        adapter: AdapterChoice,
    },
    /// The wgpu executor on a device already open (one device shared by several planners).
    Device(Arc<GpuContext>),
    /// The GPU executor where it can run this search (an adapter `adapter` allows, where
    /// `AdapterChoice::Auto` means a hardware one; the environment and the evaluator have WGSL
    /// forms), else the CPU executor; [`Planner::backend_note`] says which and why.
    Auto {
        /// Which adapters count (`Auto`: hardware only).
        adapter: AdapterChoice,
    },
}

impl Backend {
    /// The backend a config names: `backend` (`cpu`, `gpu`, `auto`) with `adapter`.
    pub fn from_choice(backend: BackendChoice, adapter: AdapterChoice) -> Self {
        match backend {
            BackendChoice::Cpu => Backend::Cpu,
            BackendChoice::Gpu => Backend::Gpu { adapter },
            BackendChoice::Auto => Backend::Auto { adapter },
        }
    }
}

/// B trees searched together, kept between decisions when tree reuse is on, on either executor
/// (see [`Backend`]): the same calls and, for the same trees and keys, the same results.
///
/// The planner owns what both executors share: the argument checks, the per-tree statistics
/// (`[B]`: normalizer, variance baseline, decision count) and the results; the executor owns the
/// forest and runs steps 1 to 4 of the search (`search/`).
pub struct Planner {
    /// The environment `advance` steps; `None` for a planner over a [`Model`].
    env: Option<Arc<dyn BatchEnv>>,
    expands: Expands,
    config: SearchConfig,
    shape: Shape,
    stats: ForestStats,
    executor: Box<dyn Executor>,
    note: String,
    results: Results,
    roots_set: bool,
    step: Transition,
    /// `[B, A]` the roots' legal actions given to [`Planner::plan_legal`], until the next roots.
    root_legal: Option<Vec<bool>>,
    /// A problem with chance nodes: its A decision actions and the results over them (the
    /// forest's nodes have W = max(A, C) edges, `results` W columns).
    decisions: Option<(usize, Results)>,
}

/// What a planner expands its leaves with.
enum Expands {
    /// Its environment and this evaluator.
    Evaluator(Box<dyn Evaluator>),
    /// A model (no environment).
    Model(Box<dyn Model>),
}

impl Planner {
    /// A planner for `trees` roots on the CPU, with tree stream keys `0..trees` and one thread
    /// per core.
    pub fn new(
        env: Arc<dyn BatchEnv>,
        evaluator: Box<dyn Evaluator>,
        config: SearchConfig,
        trees: usize,
    ) -> Result<Self> {
        Self::with_keys(env, evaluator, config, (0..trees as u64).collect(), 0)
    }

    /// As [`Planner::new`], with explicit per-tree stream keys (a tree searched with the same key
    /// gives the same results in any batch) and `threads` CPU threads (0: one per core).
    pub fn with_keys(
        env: Arc<dyn BatchEnv>,
        evaluator: Box<dyn Evaluator>,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<Self> {
        Self::on(Backend::Cpu, env, evaluator, config, keys, threads)
    }

    /// A planner on `backend`, one tree per key of `keys`; `threads` is the CPU executor's thread
    /// count (0: one per core; the GPU executor ignores it).
    pub fn on(
        backend: Backend,
        env: Arc<dyn BatchEnv>,
        evaluator: Box<dyn Evaluator>,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<Self> {
        let b = keys.len();
        let shape = Self::shape_for(&config, b, env.num_actions(), env.state_size(), threads)?;
        let cpu = |why: Option<String>| -> Result<(Box<dyn Executor>, String)> {
            Self::check_memory(shape)?;
            let exec = CpuExecutor::new(Some(env.clone()), config.clone(), shape, threads)?;
            let note = match why {
                None => exec.info().to_string(),
                Some(why) => format!("{} ({why})", exec.info()),
            };
            Ok((Box::new(exec), note))
        };
        let gpu = |ctx: Arc<GpuContext>| -> Result<(Box<dyn Executor>, String)> {
            let exec = GpuExecutor::new(ctx, env.clone(), evaluator.as_ref(), config.clone(), b)?;
            let note = exec.info().to_string();
            Ok((Box::new(exec), note))
        };
        let (executor, note) = match backend {
            Backend::Cpu => cpu(None)?,
            Backend::Gpu { adapter } => gpu(Arc::new(GpuContext::new(adapter)?))?,
            Backend::Device(ctx) => gpu(ctx)?,
            Backend::Auto { adapter } => {
                let want = if adapter == AdapterChoice::Auto {
                    AdapterChoice::Hardware
                } else {
                    adapter
                };
                if evaluator.device().is_none() {
                    // The GPU would evaluate it on the host with a round trip per simulation.
                    cpu(Some(format!(
                        "auto: evaluator `{}` has no GPU shader",
                        evaluator.name()
                    )))?
                } else {
                    match GpuContext::new(want).and_then(|ctx| gpu(Arc::new(ctx))) {
                        Ok(found) => found,
                        Err(e) => cpu(Some(format!("auto: {e}")))?,
                    }
                }
            }
        };
        Ok(Planner {
            stats: ForestStats::new(keys, shape.actions, &config),
            results: Results::new(b, shape.actions),
            step: Transition::new(b, shape.state_size),
            env: Some(env),
            expands: Expands::Evaluator(evaluator),
            config,
            shape,
            executor,
            note,
            roots_set: false,
            root_legal: None,
            decisions: None,
        })
    }

    /// A planner over a [`Model`] (a learned model, a table, your own dynamics) on the CPU, one
    /// tree per key of `keys`, on `threads` threads (0: one per core). It has no environment:
    /// give it the roots' states (or embeddings) with [`Planner::plan`] at every decision.
    ///
    /// ```
    /// use grove::model::TableModel;
    /// use grove::{Planner, SearchConfig};
    /// // Two states; from 0, action 1 pays 1 and ends the episode, action 0 pays 0 and stays.
    /// let table = TableModel {
    ///     actions: 2,
    ///     next: vec![0, 1, 1, 1],
    ///     reward: vec![0.0, 1.0, 0.0, 0.0],
    ///     discount: vec![1.0, 0.0, 0.0, 0.0],
    ///     logits: vec![0.0; 4],
    ///     value: vec![0.0, 0.0],
    ///     legal: vec![],
    /// };
    /// let cfg = SearchConfig::preset("muzero")?;
    /// let cfg = SearchConfig { root_noise: None, ..cfg };
    /// let mut planner = Planner::for_model(Box::new(table), cfg, vec![0], 0)?;
    /// let results = planner.plan(&[0.0])?;
    /// assert_eq!(results.action[0], 1);
    /// # Ok::<(), grove::Error>(())
    /// ```
    pub fn for_model(
        model: Box<dyn Model>,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<Self> {
        Self::for_model_on(Backend::Cpu, model, config, keys, threads)
    }

    /// [`Planner::for_model`] on `backend`. The GPU executor keeps the trees on the device and
    /// calls the model on the host once per simulation wave (a round trip per wave); `auto`
    /// therefore picks the CPU for a model. `threads` is the CPU executor's thread count.
    pub fn for_model_on(
        backend: Backend,
        model: Box<dyn Model>,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<Self> {
        let b = keys.len();
        let (a, s) = (model.num_actions(), model.state_size());
        if a == 0 || s == 0 {
            return Err(Error::config(format!(
                "model `{}` declares A = {a} actions and S = {s} state values: both must be at least 1",
                model.name()
            )));
        }
        if config.knows_steps_left {
            return Err(Error::config(format!(
                "search.knows_steps_left needs an environment's episode limit, and model `{}` has none: leave it false (a model can carry the steps left in its state)",
                model.name()
            )));
        }
        let shape = Self::shape_for(&config, b, a, s, threads)?;
        let gpu = |ctx: Arc<GpuContext>| -> Result<Box<dyn Executor>> {
            Ok(Box::new(GpuExecutor::for_model(
                ctx,
                model.as_ref(),
                config.clone(),
                b,
            )?))
        };
        let executor: Box<dyn Executor> = match backend {
            Backend::Cpu | Backend::Auto { .. } => {
                Self::check_memory(shape)?;
                Box::new(CpuExecutor::new(None, config.clone(), shape, threads)?)
            }
            Backend::Gpu { adapter } => gpu(Arc::new(GpuContext::new(adapter)?))?,
            Backend::Device(ctx) => gpu(ctx)?,
        };
        let note = format!("{} (model `{}`)", executor.info(), model.name());
        let exec = executor;
        Ok(Planner {
            stats: ForestStats::new(keys, a, &config),
            results: Results::new(b, a),
            step: Transition::new(b, s),
            env: None,
            expands: Expands::Model(model),
            config,
            shape,
            executor: exec,
            note,
            roots_set: false,
            root_legal: None,
            decisions: None,
        })
    }

    /// The forest's shape for B trees of A actions and S state values, after the config and the
    /// sizes are checked (before anything is allocated).
    fn shape_for(
        config: &SearchConfig,
        b: usize,
        a: usize,
        s: usize,
        threads: usize,
    ) -> Result<Shape> {
        config.validate()?;
        if b == 0 {
            return Err(Error::config("a planner needs at least one tree (B >= 1)"));
        }
        let shape = Shape {
            trees: b,
            capacity: config.resolved_capacity(),
            actions: a,
            state_size: s,
        };
        Self::check_sizes(config, shape, threads)?;
        Ok(shape)
    }

    /// The sizes a planner may be asked for (`limits`): checked before anything is allocated.
    fn check_sizes(config: &SearchConfig, shape: Shape, threads: usize) -> Result<()> {
        use crate::limits::{self, check_max};
        check_max("trees", shape.trees, limits::MAX_TREES)?;
        check_max("threads", threads, limits::max_threads())?;
        check_max(
            "simulations per search",
            config.simulations.max_per_search() as usize,
            limits::MAX_SIMULATIONS,
        )?;
        Ok(())
    }

    /// The CPU executor's forest against the memory there is (the GPU executor checks its
    /// buffers against the device's limits itself).
    fn check_memory(shape: Shape) -> Result<()> {
        crate::limits::check_memory(
            Forest::bytes_for(shape),
            format_args!("{} trees of {} nodes", shape.trees, shape.capacity),
            "lower the trees, the simulations or the capacity",
        )
    }

    /// B.
    pub fn trees(&self) -> usize {
        self.shape.trees
    }

    /// Which executor runs the searches.
    pub fn executor(&self) -> ExecutorInfo {
        self.executor.info()
    }

    /// A sentence naming the executor, and for [`Backend::Auto`] on the CPU why no GPU was used.
    pub fn backend_note(&self) -> &str {
        &self.note
    }

    /// Turns phase timing on (from zero) or off. Profiled searches run their phases apart (on
    /// the CPU three passes instead of one fused pass; on the GPU one submission per kernel), so
    /// they run a little slower.
    pub fn set_profiling(&mut self, on: bool) {
        self.executor.set_profiling(on);
    }

    /// Seconds per phase since profiling was turned on.
    pub fn phase_times(&self) -> Option<PhaseTimes> {
        self.executor.phase_times()
    }

    /// The environment (`None` for a planner over a model).
    pub fn env(&self) -> Option<&Arc<dyn BatchEnv>> {
        self.env.as_ref()
    }

    /// The search config.
    pub fn config(&self) -> &SearchConfig {
        &self.config
    }

    /// The forest's shape: B trees of N nodes, A actions, S state values (N grows with the trees
    /// when the config's `capacity` is 0, see [`SearchConfig::grown_capacity`]).
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The forest as it is now (from the GPU executor: a copy read back from the device).
    pub fn forest(&self) -> Result<Cow<'_, Forest>> {
        self.executor.forest()
    }

    /// The trees as arrays in mctx's `Tree` layout ([`crate::tree::TreeArrays`]), to look
    /// inside the last search (from the GPU: downloaded).
    pub fn tree(&self) -> Result<crate::tree::TreeArrays> {
        Ok(crate::tree::TreeArrays::of(
            self.executor.forest()?.as_ref(),
        ))
    }

    /// Per-tree statistics.
    pub fn stats(&self) -> &ForestStats {
        &self.stats
    }

    /// Per-tree statistics, mutably (e.g. to restore a checkpoint's normalizer and counters).
    pub fn stats_mut(&mut self) -> &mut ForestStats {
        &mut self.stats
    }

    /// The results of the last search.
    pub fn results(&self) -> &Results {
        match &self.decisions {
            Some((_, r)) => r,
            None => &self.results,
        }
    }

    /// The evaluator, e.g. to update a network's weights between searches (the GPU executor
    /// copies an MLP's weights to the device when their generation changed).
    pub fn evaluator_mut(&mut self) -> Option<&mut dyn Evaluator> {
        match &mut self.expands {
            Expands::Evaluator(e) => Some(e.as_mut()),
            Expands::Model(_) => None,
        }
    }

    /// The model of a planner over a model ([`Planner::for_model`]), e.g. to update its weights.
    pub fn model_mut(&mut self) -> Option<&mut dyn Model> {
        match &mut self.expands {
            Expands::Model(m) => Some(m.as_mut()),
            Expands::Evaluator(_) => None,
        }
    }

    /// Replaces every tree by a fresh root with the given state (`[B, S]`). Per-tree statistics
    /// (normalizer, variance baseline, decision count) carry on.
    pub fn set_roots(&mut self, states: &[f32]) -> Result<()> {
        self.shape.check_roots(states)?;
        self.executor.reset_roots(states)?;
        for stat in &mut self.stats.trees {
            stat.episode_steps = 0;
        }
        self.roots_set = true;
        self.root_legal = None;
        Ok(())
    }

    /// Sets how many decisions each tree's episode has taken (`[B]`), for a search that knows
    /// the steps left (`SearchConfig::knows_steps_left`) from roots given by `set_roots` or
    /// `plan`, which start at 0: call it after them. `advance` counts on from there.
    pub fn set_episode_steps(&mut self, steps: &[u32]) -> Result<()> {
        let b = self.trees();
        check_len("episode steps", || format!("[B] = [{b}]"), b, steps.len())?;
        for (stat, &k) in self.stats.trees.iter_mut().zip(steps) {
            stat.episode_steps = k;
        }
        Ok(())
    }

    /// Starts the planner over as if it had just been made with `seed` as its search seed
    /// (`SearchConfig::seed`): every tree's statistics afresh (decision counts, normalizers,
    /// variance baselines, budgets) and the next search from fresh roots, without allocating the
    /// forest again. What a caller that plans a new batch per call with a new random key (mctx's
    /// interface, `grove.mctx`) needs to reuse one planner.
    pub fn restart(&mut self, seed: u64) {
        self.config.seed = seed;
        self.executor.set_seed(seed);
        let keys: Vec<u64> = self.stats.trees.iter().map(|t| t.key).collect();
        self.stats = ForestStats::new(keys, self.shape.actions, &self.config);
        self.roots_set = false;
        self.root_legal = None;
    }

    /// Gives every tree its own simulations per search (`[B]`): `budgets[t]` replaces the config's
    /// n_MCTS (or n_base when adaptive) for tree t from the next search on; 0 gives the tree the
    /// config's back. A growing forest (`capacity = 0`) grows to hold the largest budget; a fixed
    /// `capacity` does not, so a budget far above it counts simulations that found the tree full
    /// (`Results::overflow`): raise `capacity` then.
    pub fn set_budgets(&mut self, budgets: &[u32]) -> Result<()> {
        let b = self.trees();
        check_len("budgets", || format!("[B] = [{b}]"), b, budgets.len())?;
        const MOST: u32 = 1 << 24;
        if let Some((t, n)) = budgets.iter().enumerate().find(|(_, n)| **n > MOST) {
            return Err(Error::config(format!(
                "budget {n} for tree {t} is above the limit of {MOST} simulations per search"
            )));
        }
        for (stat, &n) in self.stats.trees.iter_mut().zip(budgets) {
            stat.budget = n;
        }
        Ok(())
    }

    /// Replaces every tree by `forest`'s, e.g. a checkpoint's (`Planner::forest` of a planner of
    /// the same trees, actions and state size; its capacity becomes this planner's): the next
    /// search continues from those trees as the saved planner would have. The per-tree statistics
    /// are the caller's to restore ([`Planner::stats_mut`]).
    pub fn load_forest(&mut self, forest: &Forest) -> Result<()> {
        let theirs = forest.shape();
        let same_trees = Shape {
            capacity: self.shape.capacity,
            ..theirs
        };
        if same_trees != self.shape {
            return Err(Error::config(format!(
                "the forest to load has shape {theirs:?}, this planner's is {:?}: load trees saved by a planner of the same trees, actions and state size",
                self.shape
            )));
        }
        self.executor.load_forest(forest)?;
        self.shape.capacity = theirs.capacity;
        self.roots_set = true;
        Ok(())
    }

    /// Replaces tree `t` by a fresh root with `state` (S values), e.g. when its episode ends.
    pub fn reset_tree(&mut self, t: usize, state: &[f32]) -> Result<()> {
        self.shape.check_tree_root(t, state)?;
        self.executor.reset_tree(t, state)?;
        // A new episode in this tree (the c schedule's clock where it decays per episode).
        self.stats.trees[t].episodes += 1;
        self.stats.trees[t].episode_steps = 0;
        Ok(())
    }

    /// One search of every tree from its current root; returns its results (kept until the next
    /// search, see [`Planner::results`]; clone what must outlive a call of [`Planner::advance`]).
    pub fn search(&mut self) -> Result<&Results> {
        if !self.roots_set {
            return Err(Error::config(
                "no root states: call `set_roots` (or `plan`) before `search`",
            ));
        }
        let sims = crate::search::max_simulations(&self.stats, &self.config);
        let (capacity, used) = (self.executor.capacity(), self.executor.nodes_in_use());
        let most = self.executor.max_capacity();
        if let Some(grown) = self.config.grown_capacity(capacity, used, sims, most) {
            self.executor.set_capacity(grown)?;
            self.shape.capacity = grown;
        }
        let source = match &mut self.expands {
            Expands::Evaluator(e) => Source::Evaluator(e.as_mut()),
            Expands::Model(m) => Source::Model(m.as_mut()),
        };
        let out = self.executor.search(
            &mut self.stats,
            source,
            self.root_legal.as_deref(),
            &mut self.results,
        );
        if out.is_err() {
            // The trees are mid-search: a search needs fresh roots first.
            self.roots_set = false;
        }
        out?;
        if let Some((a, r)) = &mut self.decisions {
            *r = self.results.narrowed(*a);
        }
        Ok(self.results())
    }

    /// Fresh roots from `states` (`[B, S]`), then one search.
    pub fn plan(&mut self, states: &[f32]) -> Result<&Results> {
        self.set_roots(states)?;
        self.search()
    }

    /// Fresh roots from `states` (`[B, S]`) whose legal actions are `legal` (`[B, A]`, `true` =
    /// legal; mctx's `invalid_actions` negated), on top of any mask of the environment or model,
    /// then one search. No tree policy selects an illegal root action, and the action taken, the
    /// noise and the policy target are zero there.
    pub fn plan_legal(&mut self, states: &[f32], legal: &[bool]) -> Result<&Results> {
        let (b, w) = (self.shape.trees, self.shape.actions);
        let a = self.decisions.as_ref().map_or(w, |(a, _)| *a);
        check_len(
            "root legal actions",
            || format!("[B, A] = [{b}, {a}]"),
            b * a,
            legal.len(),
        )?;
        self.set_roots(states)?;
        // With chance nodes the forest's W edges: the actions beyond A are not legal.
        let wide = (0..b * w).map(|e| {
            let (t, k) = (e / w, e % w);
            k < a && legal[t * a + k]
        });
        self.root_legal = Some(wide.collect());
        self.search()
    }

    /// The next decision of a planner over a model, with tree reuse: every tree takes
    /// `actions[t]` (`[B]`) from its root and, with chance nodes, the outcome that happened,
    /// `outcomes[t]` (`[B]`, `None` for a deterministic model). Where `tree_reuse` is on and the
    /// tree holds that node, its subtree becomes the tree (the node's stored state is the new
    /// root's); elsewhere the tree starts afresh from `next_states[t]` (`[B, S]`). Returns `[B]`
    /// whether each tree was kept. Search again with [`Planner::search`].
    pub fn advance_model(
        &mut self,
        actions: &[u32],
        outcomes: Option<&[u32]>,
        next_states: &[f32],
    ) -> Result<Vec<bool>> {
        if self.env.is_some() {
            return Err(Error::config(
                "advance_model is for a planner over a model; a planner over an environment steps it with `advance`",
            ));
        }
        if !self.roots_set {
            return Err(Error::config(
                "no root states: call `set_roots` (or `plan`) before `advance_model`",
            ));
        }
        let b = self.trees();
        let (w, s) = (self.shape.actions, self.shape.state_size);
        check_len("actions", || format!("[B] = [{b}]"), b, actions.len())?;
        check_len(
            "next states",
            || format!("[B, S] = [{b}, {s}]"),
            b * s,
            next_states.len(),
        )?;
        let a = self.decisions.as_ref().map_or(w, |(a, _)| *a);
        if let Some((t, &x)) = actions.iter().enumerate().find(|&(_, &x)| x as usize >= a) {
            return Err(Error::config(format!(
                "action {x} for tree {t} is out of range: there are {a} actions (0..{a})"
            )));
        }
        let mut path = Vec::with_capacity(2 * b);
        match (outcomes, self.decisions.is_some()) {
            (Some(o), true) => {
                check_len("outcomes", || format!("[B] = [{b}]"), b, o.len())?;
                let c = self.expands_outcomes();
                if let Some((t, &x)) = o.iter().enumerate().find(|&(_, &x)| x as usize >= c) {
                    return Err(Error::config(format!(
                        "outcome {x} for tree {t} is out of range: the model has {c} outcomes (0..{c})"
                    )));
                }
                for t in 0..b {
                    path.extend([actions[t], o[t]]);
                }
            }
            (None, false) => path.extend_from_slice(actions),
            (Some(_), false) => {
                return Err(Error::config(
                    "outcomes given to advance_model, but the model has no chance nodes: pass None",
                ));
            }
            (None, true) => {
                return Err(Error::config(
                    "the model has chance nodes: give advance_model the outcome that happened in each tree",
                ));
            }
        }
        if let Some(i) = next_states.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFinite(format!(
                "next state of tree {} holds {}: states must be finite",
                i / s,
                next_states[i]
            )));
        }
        let mut kept = vec![false; b];
        let reuse = self.config.tree_reuse;
        self.executor.reroot(&path, next_states, reuse, &mut kept)?;
        for stat in &mut self.stats.trees {
            stat.episode_steps += 1;
        }
        self.root_legal = None;
        Ok(kept)
    }

    /// C of the model's chance nodes (0 for none).
    fn expands_outcomes(&self) -> usize {
        match &self.expands {
            Expands::Model(m) => m.num_outcomes(),
            Expands::Evaluator(_) => 0,
        }
    }

    /// A planner over a [`StochasticModel`] on the CPU (chance nodes: afterstates, then outcomes
    /// with probabilities; docs/design.md, "Chance nodes"), one tree per key of `keys`, on
    /// `threads` threads (0: one per core). Its results are over the model's A actions; how
    /// outcomes are picked and valued is `config.chance`. Plan from each decision's roots with
    /// [`Planner::plan`].
    pub fn for_stochastic(
        model: Box<dyn StochasticModel>,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<Self> {
        Self::for_stochastic_on(Backend::Cpu, model, config, keys, threads)
    }

    /// [`Planner::for_stochastic`] on `backend`: the GPU executor keeps the trees on the device
    /// and calls the model on the host once per wave (its afterstates and its outcomes, each over
    /// its own rows), with Stochastic MuZero's outcome rule (`chance.select = "lagging"`) and
    /// W = max(A, C) <= 32; `auto` picks the CPU.
    pub fn for_stochastic_on(
        backend: Backend,
        model: Box<dyn StochasticModel>,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<Self> {
        let model = ChanceModel::new(model)?;
        let a = model.decision_actions();
        let b = keys.len();
        let mut planner = Self::for_model_on(backend, Box::new(model), config, keys, threads)?;
        planner.decisions = Some((a, Results::new(b, a)));
        Ok(planner)
    }

    /// Takes `actions` (`[B]`, usually `results().action`) from every root: steps the environment,
    /// and with tree reuse keeps the subtree under each action as the new tree (a fresh root where
    /// the edge was never expanded). Returns the transition.
    pub fn advance(&mut self, actions: &[u32]) -> Result<&Transition> {
        let b = self.trees();
        check_len(
            "advance actions",
            || format!("[B] = [{b}]"),
            b,
            actions.len(),
        )?;
        let env = self.env.as_ref().ok_or_else(|| {
            Error::config(
                "a planner over a model has no environment to step: plan from the next roots' states instead of `advance`",
            )
        })?;
        check_actions(env.as_ref(), actions)?;
        if !self.roots_set {
            return Err(Error::config(
                "no root states: call `set_roots` (or `plan`) before `advance`",
            ));
        }
        if let Some(legal) = &self.root_legal {
            let a = self.shape.actions;
            if let Some((t, &x)) = actions
                .iter()
                .enumerate()
                .find(|&(t, &x)| !legal[t * a + x as usize])
            {
                return Err(Error::config(format!(
                    "action {x} for tree {t} is illegal at its root (the mask given to plan_legal)"
                )));
            }
        }
        self.executor.advance(actions, &mut self.step)?;
        for stat in &mut self.stats.trees {
            stat.episode_steps += 1;
        }
        self.root_legal = None;
        Ok(&self.step)
    }
}

/// Which executor runs the search.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    /// The rayon CPU backend.
    #[default]
    Cpu,
    /// The wgpu backend (any adapter that `adapter` allows).
    Gpu,
    /// A hardware GPU adapter if there is one, else the CPU backend.
    Auto,
}

impl std::str::FromStr for BackendChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        crate::error::check_name("backend", s)?;
        match s.to_ascii_lowercase().as_str() {
            "cpu" => Ok(BackendChoice::Cpu),
            "gpu" => Ok(BackendChoice::Gpu),
            "auto" => Ok(BackendChoice::Auto),
            other => Err(Error::config(format!(
                "unknown backend `{other}`; valid: cpu, gpu, auto"
            ))),
        }
    }
}

/// One search of `trees` roots of environment `env` (reset from `seed`), with the search preset
/// `preset`, `simulations` per tree and `evaluator`, on the CPU: its trees as arrays (what
/// `grove tree` writes as JSON).
pub fn search_env(
    env: &str,
    preset: &str,
    simulations: u32,
    evaluator: &crate::eval::EvaluatorSpec,
    trees: usize,
    seed: u64,
) -> Result<crate::tree::TreeArrays> {
    let env: std::sync::Arc<dyn crate::env::BatchEnv> =
        std::sync::Arc::from(crate::env::make(env)?);
    let cfg = crate::search::SearchConfig {
        simulations: crate::search::Simulations::Fixed { n: simulations },
        seed,
        ..crate::search::SearchConfig::preset(preset)?
    };
    let eval = evaluator.build(&env, cfg.gamma, cfg.seed)?;
    let mut planner = Planner::new(env.clone(), eval, cfg, trees)?;
    let mut roots = vec![0.0; trees * env.state_size()];
    env.reset(seed, &mut roots)?;
    planner.plan(&roots)?;
    planner.tree()
}

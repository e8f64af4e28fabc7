//! Batched planning as a library call: an environment, an evaluator and a search config; B root
//! states in, one action, a policy and the root statistics per root out.
//!
//! ```no_run
//! use grove::{Planner, env, eval::RolloutEvaluator, search::SearchConfig};
//! use std::sync::Arc;
//! let env: Arc<dyn grove::BatchEnv> = Arc::from(env::make("cartpole")?);
//! let eval = RolloutEvaluator::new(env.clone(), 50, 1.0, 0);
//! let mut planner = Planner::new(env.clone(), Box::new(eval), SearchConfig::preset("uct")?, 1024)?;
//! let mut roots = vec![0.0; 1024 * env.state_size()];
//! env.reset(0, &mut roots)?;
//! let results = planner.plan(&roots)?;
//! println!("tree 0 takes action {}", results.action[0]);
//! # Ok::<(), grove::Error>(())
//! ```

use crate::backend::CpuBackend;
use crate::env::{BatchEnv, check_actions};
use crate::error::{Error, Result, check_len};
use crate::eval::Evaluator;
use crate::forest::{Forest, Shape};
use crate::search::{ForestStats, Results, SearchConfig};
use std::sync::Arc;

/// B trees searched together, kept between decisions when tree reuse is on.
pub struct Planner {
    env: Arc<dyn BatchEnv>,
    evaluator: Box<dyn Evaluator>,
    config: SearchConfig,
    forest: Forest,
    stats: ForestStats,
    backend: CpuBackend,
    results: Results,
    roots_set: bool,
    // [B, S], [B], [B] buffers of `advance`.
    next: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
}

/// What [`Planner::advance`] stepped: `next_states` `[B, S]`, `rewards` and `terminated` `[B]`.
#[derive(Debug)]
pub struct Transition<'a> {
    pub next_states: &'a [f32],
    pub rewards: &'a [f32],
    pub terminated: &'a [bool],
}

impl Planner {
    /// A planner for `trees` roots, with tree stream keys `0..trees` and one CPU thread per core.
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
        config.validate()?;
        let b = keys.len();
        if b == 0 {
            return Err(Error::config("a planner needs at least one tree (B >= 1)"));
        }
        let shape = Shape {
            trees: b,
            capacity: config.resolved_capacity(),
            actions: env.num_actions(),
            state_size: env.state_size(),
        };
        let cells = shape
            .trees
            .checked_mul(shape.capacity)
            .and_then(|x| x.checked_mul(shape.actions.max(shape.state_size)));
        if cells.is_none_or(|c| c > (1usize << 34)) {
            return Err(Error::config(format!(
                "B x N x max(A, S) = {} x {} x {} is too large for memory; lower the number of trees or `capacity`",
                shape.trees,
                shape.capacity,
                shape.actions.max(shape.state_size)
            )));
        }
        let stats = ForestStats::new(keys, shape.actions, &config);
        Ok(Planner {
            results: Results::new(b, shape.actions),
            forest: Forest::new(shape),
            stats,
            backend: CpuBackend::new(threads)?,
            env,
            evaluator,
            config,
            roots_set: false,
            next: vec![0.0; b * shape.state_size],
            rewards: vec![0.0; b],
            terminated: vec![false; b],
        })
    }

    /// B.
    pub fn trees(&self) -> usize {
        self.forest.shape().trees
    }

    /// CPU threads of the search.
    pub fn threads(&self) -> usize {
        self.backend.threads()
    }

    /// Turns phase timing on (from zero) or off; see [`CpuBackend::set_profiling`].
    pub fn set_profiling(&mut self, on: bool) {
        self.backend.set_profiling(on);
    }

    /// Seconds per phase since profiling was turned on.
    pub fn phase_times(&self) -> Option<crate::backend::PhaseTimes> {
        self.backend.phase_times()
    }

    pub fn env(&self) -> &Arc<dyn BatchEnv> {
        &self.env
    }

    pub fn config(&self) -> &SearchConfig {
        &self.config
    }

    pub fn forest(&self) -> &Forest {
        &self.forest
    }

    pub fn stats(&self) -> &ForestStats {
        &self.stats
    }

    /// Per-tree statistics, mutably (e.g. to restore a checkpoint's normalizer and counters).
    pub fn stats_mut(&mut self) -> &mut ForestStats {
        &mut self.stats
    }

    /// Tree `t`'s root state (S values).
    pub fn root_state(&self, t: usize) -> &[f32] {
        let (n, s) = (self.forest.shape().capacity, self.env.state_size());
        &self.forest.state()[t * n * s..t * n * s + s]
    }

    /// The results of the last search.
    pub fn results(&self) -> &Results {
        &self.results
    }

    /// The evaluator, e.g. to update a network's weights between searches.
    pub fn evaluator_mut(&mut self) -> &mut dyn Evaluator {
        self.evaluator.as_mut()
    }

    /// Replaces every tree by a fresh root with the given state (`[B, S]`). Per-tree statistics
    /// (normalizer, variance baseline, decision count) carry on.
    pub fn set_roots(&mut self, states: &[f32]) -> Result<()> {
        self.forest.reset_roots(states)?;
        self.roots_set = true;
        Ok(())
    }

    /// Replaces tree `t` by a fresh root with `state` (S values), e.g. when its episode ends.
    pub fn reset_tree(&mut self, t: usize, state: &[f32]) -> Result<()> {
        self.forest.shape().check_tree_root(t, state)?;
        self.forest.trees_mut().tree(t).reset(state);
        Ok(())
    }

    /// One search of every tree from its current root.
    pub fn search(&mut self) -> Result<&Results> {
        if !self.roots_set {
            return Err(Error::config(
                "no root states: call `set_roots` (or `plan`) before `search`",
            ));
        }
        self.backend.search(
            &mut self.forest,
            &mut self.stats,
            &self.config,
            self.env.as_ref(),
            self.evaluator.as_mut(),
            &mut self.results,
        )?;
        Ok(&self.results)
    }

    /// Fresh roots from `states` (`[B, S]`), then one search.
    pub fn plan(&mut self, states: &[f32]) -> Result<&Results> {
        self.set_roots(states)?;
        self.search()
    }

    /// Takes `actions` (`[B]`, usually `results().action`) from every root: steps the environment,
    /// and with tree reuse keeps the subtree under each action as the new tree (a fresh root where
    /// the edge was never expanded). Returns the transition.
    pub fn advance(&mut self, actions: &[u32]) -> Result<Transition<'_>> {
        let (b, s) = (self.trees(), self.env.state_size());
        check_len(
            "advance actions",
            || format!("[B] = [{b}]"),
            b,
            actions.len(),
        )?;
        check_actions(self.env.as_ref(), actions)?;
        let n = self.forest.shape().capacity;
        let roots: Vec<f32> = (0..b)
            .flat_map(|t| self.forest.state()[t * n * s..t * n * s + s].to_vec())
            .collect();
        self.env.step(
            &roots,
            actions,
            &mut self.next,
            &mut self.rewards,
            &mut self.terminated,
        )?;
        let mut trees = self.forest.trees_mut();
        for (t, &a) in actions.iter().enumerate() {
            let mut tree = trees.tree(t);
            if !(self.config.tree_reuse && tree.reroot(a as usize)) {
                tree.reset(&self.next[t * s..(t + 1) * s]);
            }
        }
        Ok(Transition {
            next_states: &self.next,
            rewards: &self.rewards,
            terminated: &self.terminated,
        })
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
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" => Ok(BackendChoice::Cpu),
            "gpu" => Ok(BackendChoice::Gpu),
            "auto" => Ok(BackendChoice::Auto),
            other => Err(Error::config(format!(
                "unknown backend `{other}`; valid: cpu, gpu, auto"
            ))),
        }
    }
}

/// The leaf evaluator of a [`Searcher`], in a form both executors can run.
#[derive(Clone, Debug)]
pub enum EvalSpec {
    /// Uniform priors, value 0.
    Uniform,
    /// The two-headed network (on the GPU: its weights copied to the device).
    Mlp(crate::eval::Mlp),
}

/// A batched search on either executor: the same calls, the same results.
pub enum Searcher {
    Cpu(Box<Planner>),
    Gpu(Box<crate::backend::gpu::GpuSearch>),
}

impl Searcher {
    /// A searcher on the chosen backend; returns it with a sentence saying what was chosen (for
    /// `auto`: which adapter, or that it fell back to the CPU and why).
    pub fn new(
        backend: BackendChoice,
        adapter: crate::backend::gpu::AdapterChoice,
        env: Arc<dyn BatchEnv>,
        eval: EvalSpec,
        config: SearchConfig,
        keys: Vec<u64>,
        threads: usize,
    ) -> Result<(Self, String)> {
        use crate::backend::gpu::{AdapterChoice, GpuContext, GpuEvaluator, GpuSearch};
        let cpu = |why: String| -> Result<(Self, String)> {
            let evaluator: Box<dyn Evaluator> = match &eval {
                EvalSpec::Uniform => Box::new(crate::eval::UniformEvaluator),
                EvalSpec::Mlp(m) => Box::new(m.clone()),
            };
            let p = Planner::with_keys(
                env.clone(),
                evaluator,
                config.clone(),
                keys.clone(),
                threads,
            )?;
            Ok((Searcher::Cpu(Box::new(p)), why))
        };
        let gpu = |ctx: GpuContext| -> Result<(Self, String)> {
            let name = ctx.adapter.to_string();
            let ev = match &eval {
                EvalSpec::Uniform => GpuEvaluator::Uniform,
                EvalSpec::Mlp(m) => GpuEvaluator::Mlp(m.shape()),
            };
            let mut g =
                GpuSearch::new(Arc::new(ctx), env.clone(), ev, config.clone(), keys.clone())?;
            if let EvalSpec::Mlp(m) = &eval {
                g.set_weights(m)?;
            }
            Ok((Searcher::Gpu(Box::new(g)), format!("GPU backend on {name}")))
        };
        match backend {
            BackendChoice::Cpu => cpu("CPU backend".into()),
            BackendChoice::Gpu => gpu(GpuContext::new(adapter)?),
            BackendChoice::Auto => {
                let want = if adapter == AdapterChoice::Auto {
                    AdapterChoice::Hardware
                } else {
                    adapter
                };
                match GpuContext::new(want) {
                    Ok(ctx) => gpu(ctx),
                    Err(e) => cpu(format!("CPU backend (auto: no usable GPU adapter: {e})")),
                }
            }
        }
    }

    /// B.
    pub fn trees(&self) -> usize {
        match self {
            Searcher::Cpu(p) => p.trees(),
            Searcher::Gpu(g) => g.trees(),
        }
    }

    /// Turns phase timing on (from zero) or off, on either backend.
    pub fn set_profiling(&mut self, on: bool) {
        match self {
            Searcher::Cpu(p) => p.set_profiling(on),
            Searcher::Gpu(g) => g.set_profiling(on),
        }
    }

    /// Seconds per phase since profiling was turned on.
    pub fn phase_times(&self) -> Option<crate::backend::PhaseTimes> {
        match self {
            Searcher::Cpu(p) => p.phase_times(),
            Searcher::Gpu(g) => g.phase_times(),
        }
    }

    /// `plan`: set the roots `[B, S]`, then search.
    pub fn plan(&mut self, states: &[f32]) -> Result<&Results> {
        self.set_roots(states)?;
        self.search()
    }

    pub fn set_roots(&mut self, states: &[f32]) -> Result<()> {
        match self {
            Searcher::Cpu(p) => p.set_roots(states),
            Searcher::Gpu(g) => g.set_roots(states),
        }
    }

    pub fn reset_tree(&mut self, t: usize, state: &[f32]) -> Result<()> {
        match self {
            Searcher::Cpu(p) => p.reset_tree(t, state),
            Searcher::Gpu(g) => g.reset_tree(t, state),
        }
    }

    pub fn search(&mut self) -> Result<&Results> {
        match self {
            Searcher::Cpu(p) => p.search(),
            Searcher::Gpu(g) => g.search(),
        }
    }

    pub fn results(&self) -> &Results {
        match self {
            Searcher::Cpu(p) => p.results(),
            Searcher::Gpu(g) => g.results(),
        }
    }

    pub fn stats(&self) -> &ForestStats {
        match self {
            Searcher::Cpu(p) => p.stats(),
            Searcher::Gpu(g) => g.stats(),
        }
    }

    pub fn stats_mut(&mut self) -> &mut ForestStats {
        match self {
            Searcher::Cpu(p) => p.stats_mut(),
            Searcher::Gpu(g) => g.stats_mut(),
        }
    }

    /// Takes `actions` from every root (tree reuse as configured); returns `(next_states [B, S],
    /// rewards [B], terminated [B])`.
    pub fn advance(&mut self, actions: &[u32]) -> Result<(Vec<f32>, Vec<f32>, Vec<bool>)> {
        match self {
            Searcher::Cpu(p) => {
                let t = p.advance(actions)?;
                Ok((
                    t.next_states.to_vec(),
                    t.rewards.to_vec(),
                    t.terminated.to_vec(),
                ))
            }
            Searcher::Gpu(g) => {
                let t = g.advance(actions)?;
                Ok((t.next_states, t.rewards, t.terminated))
            }
        }
    }

    /// After a training step: the GPU backend copies the network's weights to the device (the CPU
    /// backend's evaluator shares them already).
    pub fn weights_changed(&mut self, net: &crate::eval::Mlp) -> Result<()> {
        match self {
            Searcher::Cpu(_) => Ok(()),
            Searcher::Gpu(g) => g.set_weights(net),
        }
    }
}

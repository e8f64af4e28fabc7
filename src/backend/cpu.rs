//! The CPU executor: every simulation wave runs
//! 1. select + expand, in parallel over ranges of trees (each tree walks its policy, then the leaf
//!    edges of the range are stepped in one batched environment call);
//! 2. evaluate: one evaluator call over the new, non-terminal leaves of all trees;
//! 3. backup, in parallel over ranges of trees.
//!
//! Backup of one wave and select of the next touch the same tree, so they run in the same parallel
//! pass, tree by tree (`wave_range`): one pass over memory and one fork-join per wave.
//!
//! With a [`Model`] (not an environment and an evaluator), step 1 only selects, step 2 is one model
//! call over the wave's leaves (transition and evaluation together), and the expansion of each new
//! leaf happens in the next pass, before its backup.
//!
//! Trees whose simulation target is met sit out the remaining waves (adaptive n_MCTS). The whole
//! search runs inside one `ThreadPool::install`, so a wave costs fork-joins, not pool entries; a
//! forest of one range (B <= 8) runs on the calling thread instead, without the pool.

use super::{
    Executor, ExecutorInfo, PhaseTimes, Source, Transition, check_some_legal, each_part,
    results_by_parts,
};
use crate::env::BatchEnv;
use crate::error::{Error, Result};
use crate::eval::{Evaluator, Inputs, Leaves, check_outputs};
use crate::forest::{self, Forest, Shape, Trees};
use crate::model::{self, Model, RootOut, StepOut};
use crate::search::stats::StatsChunk;
use crate::search::{
    self, ForestStats, Leaf, LeafKind, Results, SearchConfig, TreePolicy, backup, expand, leaf_key,
};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::Arc;

/// The CPU [`Executor`]: the forest in host memory and a [`CpuSearcher`] that searches it.
pub struct CpuExecutor {
    /// The environment that `advance` steps and [`Source::Evaluator`] searches in; `None` for a
    /// planner over a [`Model`].
    env: Option<Arc<dyn BatchEnv>>,
    config: SearchConfig,
    forest: Forest,
    backend: CpuSearcher,
}

impl CpuExecutor {
    /// A forest of `shape` for `env`, searched with `config` on `threads` threads (0: one per
    /// core); an error, before anything is allocated, if the forest cannot fit in memory.
    pub fn new(
        env: Option<Arc<dyn BatchEnv>>,
        config: SearchConfig,
        shape: crate::forest::Shape,
        threads: usize,
    ) -> Result<Self> {
        check_size(shape)?;
        Ok(CpuExecutor {
            forest: Forest::new(shape),
            backend: CpuSearcher::new(threads)?,
            env,
            config,
        })
    }
}

impl Executor for CpuExecutor {
    fn info(&self) -> ExecutorInfo {
        ExecutorInfo::Cpu {
            threads: self.backend.threads(),
        }
    }

    fn reset_roots(&mut self, states: &[f32]) -> Result<()> {
        self.backend.masked = false;
        self.forest.reset_roots(states)
    }

    fn reset_tree(&mut self, t: usize, state: &[f32]) -> Result<()> {
        self.forest.trees_mut().tree(t).reset(state);
        Ok(())
    }

    fn search(
        &mut self,
        stats: &mut ForestStats,
        source: Source<'_>,
        root_legal: Option<&[bool]>,
        results: &mut Results,
    ) -> Result<()> {
        let expander = match source {
            Source::Evaluator(evaluator) => {
                let env = self.env.as_deref().ok_or_else(|| {
                    Error::config("this planner searches a model: it has no environment to step")
                })?;
                Expander::Env { env, evaluator }
            }
            Source::Model(model) => Expander::Model(model),
        };
        self.backend.search(
            &mut self.forest,
            stats,
            &self.config,
            expander,
            root_legal,
            results,
        )
    }

    fn advance(&mut self, actions: &[u32], out: &mut Transition) -> Result<()> {
        let env = self.env.as_deref().ok_or_else(|| {
            Error::config(
                "a planner over a model has no environment to step: plan from the next roots' states instead of `advance`",
            )
        })?;
        let shape = self.forest.shape();
        let (n, s) = (shape.capacity, shape.state_size);
        let roots: Vec<f32> = (0..shape.trees)
            .flat_map(|t| {
                self.forest.state()[t * n * s..t * n * s + s]
                    .iter()
                    .copied()
            })
            .collect();
        if env.has_legal_actions() {
            check_legal(env, &roots, actions)?;
        }
        env.step(
            &roots,
            actions,
            &mut out.next_states,
            &mut out.rewards,
            &mut out.terminated,
        )?;
        let keep = self.config.kept_max(n);
        let mut trees = self.forest.trees_mut();
        for (t, &a) in actions.iter().enumerate() {
            let mut tree = trees.tree(t);
            let kept = if self.config.tree_reuse {
                tree.reroot(a as usize, keep)
            } else {
                None
            };
            out.reused[t] = kept.is_some();
            out.trimmed[t] = kept.unwrap_or(0) as u32;
            if !out.reused[t] {
                tree.reset(&out.next_states[t * s..(t + 1) * s]);
            }
        }
        Ok(())
    }

    fn reroot(
        &mut self,
        path: &[u32],
        states: &[f32],
        reuse: bool,
        kept: &mut [bool],
    ) -> Result<()> {
        let shape = self.forest.shape();
        let (b, s) = (shape.trees, shape.state_size);
        let l = path.len() / b.max(1);
        let keep = self.config.kept_max(shape.capacity);
        let mut trees = self.forest.trees_mut();
        for t in 0..b {
            let mut tree = trees.tree(t);
            kept[t] = reuse
                && path[t * l..(t + 1) * l]
                    .iter()
                    .all(|&e| tree.reroot(e as usize, keep).is_some());
            if !kept[t] {
                tree.reset(&states[t * s..(t + 1) * s]);
            }
        }
        Ok(())
    }

    fn forest(&self) -> Result<Cow<'_, Forest>> {
        Ok(Cow::Borrowed(&self.forest))
    }

    fn load_forest(&mut self, forest: &Forest) -> Result<()> {
        self.forest.clone_from(forest);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.forest.shape().capacity
    }

    fn nodes_in_use(&self) -> usize {
        forest::nodes_in_use(self.forest.next_free())
    }

    fn set_capacity(&mut self, capacity: usize) -> Result<()> {
        let shape = Shape {
            capacity,
            ..self.forest.shape()
        };
        check_size(shape)?;
        self.forest = self.forest.with_capacity(capacity)?;
        Ok(())
    }

    fn set_seed(&mut self, seed: u64) {
        self.config.seed = seed;
    }

    fn set_profiling(&mut self, on: bool) {
        self.backend.set_profiling(on);
    }

    fn phase_times(&self) -> Option<PhaseTimes> {
        self.backend.phase_times()
    }
}

/// An error naming the first tree whose action is illegal at its root.
fn check_legal(env: &dyn BatchEnv, roots: &[f32], actions: &[u32]) -> Result<()> {
    let a = env.num_actions();
    let mut legal = vec![false; actions.len() * a];
    env.legal_actions(roots, &mut legal)?;
    match actions
        .iter()
        .enumerate()
        .find(|&(t, &x)| !legal[t * a + x as usize])
    {
        None => Ok(()),
        Some((t, &x)) => {
            let valid: Vec<usize> = (0..a).filter(|&k| legal[t * a + k]).collect();
            Err(Error::config(format!(
                "action {x} for tree {t} is illegal in its root state in `{}`; legal there: {valid:?}",
                env.name()
            )))
        }
    }
}

/// Refuses a forest too large to allocate, naming its sizes.
fn check_size(shape: Shape) -> Result<()> {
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
    Ok(())
}

/// The most trees in one range of a wave (a unit of parallel work).
const RANGE_MAX: usize = 256;

/// Runs searches on the CPU with a thread pool of its own.
pub struct CpuSearcher {
    pool: Arc<rayon::ThreadPool>,
    ws: Workspace,
    /// The second group's slots when the waves are overlapped ([`overlapped_waves`]).
    ws_second: Workspace,
    /// Phase times while profiling (`set_profiling`): the phases then run unfused, one pass each.
    profile: Option<PhaseTimes>,
    /// One range's results per range of trees, filled in parallel at the end of a search and
    /// then copied into the search's `Results`.
    finish_parts: Vec<Results>,
    /// The forest may hold [`ILLEGAL`] edges (a mask was applied since its roots were last all
    /// reset): the tree policy then checks every edge.
    masked: bool,
}

/// What a search expands its leaves with (see [`Source`]), with the environment resolved.
pub enum Expander<'a> {
    /// Step `env` per range of trees, evaluate with `evaluator` in one call.
    Env {
        /// The environment.
        env: &'a dyn BatchEnv,
        /// The evaluator.
        evaluator: &'a mut dyn Evaluator,
    },
    /// One model call per wave.
    Model(&'a mut dyn Model),
}

impl Expander<'_> {
    fn name(&self) -> String {
        match self {
            Expander::Env { evaluator, .. } => evaluator.name().to_string(),
            Expander::Model(m) => m.name().to_string(),
        }
    }

    /// The source gives legal-action masks.
    fn masks(&self) -> bool {
        match self {
            Expander::Env { env, .. } => env.has_legal_actions(),
            Expander::Model(m) => m.masks(),
        }
    }
}

/// Per-wave buffers, one slot per tree (`[B]`, `[B, S]`, `[B, O]`, `[B, A]`), plus the compacted
/// evaluator batch `[L, ...]`. Reused across waves and searches: no allocation per wave.
#[derive(Default)]
struct Workspace {
    /// The forest's index of the tree in slot 0 (the second group's slots start at its first).
    first: usize,
    leaf: Vec<Leaf>,
    discount: Vec<f32>,
    legal: Vec<bool>,
    eval_actions: Vec<u32>,
    eval_next: Vec<f32>,
    eval_rewards: Vec<f32>,
    eval_discounts: Vec<f32>,
    eval_legal: Vec<bool>,
    active: Vec<bool>,
    child: Vec<i32>,
    key: Vec<u64>,
    cur: Vec<f32>,
    action: Vec<u32>,
    next: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    obs: Vec<f32>,
    value: Vec<f32>,
    priors: Vec<f32>,
    /// The slot's `priors` row holds a model's logits, made probabilities in the backup pass
    /// (there on the pool's threads, not on the thread that called the model).
    from_logits: Vec<bool>,
    /// The row of the last model call's outputs (`eval_*`) that slot t has yet to take, or -1:
    /// [`scatter_range`] copies them in the backup pass, on the pool's threads.
    eval_index: Vec<i32>,
    /// How the last model call's rows are to be read: logits, masks, afterstates.
    eval_kind: EvalKind,
    eval_slots: Vec<u32>,
    eval_states: Vec<f32>,
    eval_obs: Vec<f32>,
    eval_keys: Vec<u64>,
    eval_priors: Vec<f32>,
    eval_values: Vec<f32>,
}

/// One range of trees' slots of the workspace.
struct Slots<'a> {
    leaf: &'a mut [Leaf],
    discount: &'a mut [f32],
    legal: &'a mut [bool],
    active: &'a mut [bool],
    child: &'a mut [i32],
    key: &'a mut [u64],
    cur: &'a mut [f32],
    action: &'a mut [u32],
    next: &'a mut [f32],
    reward: &'a mut [f32],
    terminated: &'a mut [bool],
    obs: &'a mut [f32],
    value: &'a mut [f32],
    priors: &'a mut [f32],
    from_logits: &'a mut [bool],
    eval_index: &'a mut [i32],
    /// The last model call's outputs, `[L, ...]` (read by [`scatter_range`]).
    eval: EvalRows<'a>,
}

/// How a model call's rows are read into the slots.
#[derive(Clone, Copy, Default)]
struct EvalKind {
    logits: bool,
    masks: bool,
    afterstates: bool,
}

/// A model call's outputs, one row per evaluated leaf (`[L, S]`, `[L]`, `[L, A]`).
#[derive(Clone, Copy)]
struct EvalRows<'a> {
    next: &'a [f32],
    rewards: &'a [f32],
    discounts: &'a [f32],
    values: &'a [f32],
    priors: &'a [f32],
    legal: &'a [bool],
    kind: EvalKind,
}

impl Workspace {
    fn resize(&mut self, b: usize, s: usize, o: usize, a: usize) {
        let blank = Leaf {
            node: 0,
            action: 0,
            kind: LeafKind::Terminal,
            depth: 0,
        };
        self.leaf.resize(b, blank);
        self.discount.resize(b, 1.0);
        self.legal.resize(b * a, true);
        self.active.resize(b, false);
        self.child.resize(b, -1);
        self.key.resize(b, 0);
        self.cur.resize(b * s, 0.0);
        self.action.resize(b, 0);
        self.next.resize(b * s, 0.0);
        self.reward.resize(b, 0.0);
        self.terminated.resize(b, false);
        self.obs.resize(b * o, 0.0);
        self.value.resize(b, 0.0);
        self.priors.resize(b * a, 0.0);
        self.from_logits.resize(b, false);
        self.eval_index.resize(b, -1);
    }

    fn slots(&mut self, per: usize, s: usize, o: usize, a: usize) -> Vec<Slots<'_>> {
        let leaf = self.leaf.chunks_mut(per);
        let mut discount = self.discount.chunks_mut(per);
        let mut legal = self.legal.chunks_mut(per * a);
        let mut active = self.active.chunks_mut(per);
        let mut child = self.child.chunks_mut(per);
        let mut key = self.key.chunks_mut(per);
        let mut cur = self.cur.chunks_mut(per * s);
        let mut action = self.action.chunks_mut(per);
        let mut next = self.next.chunks_mut(per * s);
        let mut reward = self.reward.chunks_mut(per);
        let mut terminated = self.terminated.chunks_mut(per);
        let mut obs = self.obs.chunks_mut((per * o).max(1));
        let mut value = self.value.chunks_mut(per);
        let mut priors = self.priors.chunks_mut(per * a);
        let mut from_logits = self.from_logits.chunks_mut(per);
        let mut eval_index = self.eval_index.chunks_mut(per);
        let eval = EvalRows {
            next: &self.eval_next,
            rewards: &self.eval_rewards,
            discounts: &self.eval_discounts,
            values: &self.eval_values,
            priors: &self.eval_priors,
            legal: &self.eval_legal,
            kind: self.eval_kind,
        };
        let mut out = Vec::new();
        for leaf in leaf {
            out.push(Slots {
                leaf,
                discount: discount.next().unwrap_or_default(),
                legal: legal.next().unwrap_or_default(),
                active: active.next().unwrap_or_default(),
                child: child.next().unwrap_or_default(),
                key: key.next().unwrap_or_default(),
                cur: cur.next().unwrap_or_default(),
                action: action.next().unwrap_or_default(),
                next: next.next().unwrap_or_default(),
                reward: reward.next().unwrap_or_default(),
                terminated: terminated.next().unwrap_or_default(),
                obs: obs.next().unwrap_or_default(),
                value: value.next().unwrap_or_default(),
                priors: priors.next().unwrap_or_default(),
                from_logits: from_logits.next().unwrap_or_default(),
                eval_index: eval_index.next().unwrap_or_default(),
                eval,
            });
        }
        out
    }
}

impl CpuSearcher {
    /// A backend with `threads` worker threads (0: one per available core).
    pub fn new(threads: usize) -> Result<Self> {
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("grove-cpu-{i}"))
            .build()
            .map_err(|e| Error::config(format!("cannot start {threads} CPU threads: {e}")))?;
        Ok(CpuSearcher {
            pool: Arc::new(pool),
            ws: Workspace::default(),
            ws_second: Workspace::default(),
            profile: None,
            finish_parts: Vec::new(),
            masked: false,
        })
    }

    /// Turns phase timing on (from zero) or off. Profiled searches run backup, select and expand
    /// as separate passes (fused otherwise), so they are a little slower than unprofiled ones.
    pub fn set_profiling(&mut self, on: bool) {
        self.profile = on.then(PhaseTimes::default);
    }

    /// The phase times accumulated since profiling was turned on.
    pub fn phase_times(&self) -> Option<PhaseTimes> {
        self.profile
    }

    /// Worker threads of this backend.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// One search over every tree of `forest`: evaluates unevaluated roots, runs the simulations and
    /// writes each tree's root summary into `results`. `root_legal` (`[B, A]`) masks the roots on
    /// top of the source's masks. On error (a non-finite evaluation) the forest is left
    /// mid-search: reset its roots before searching again.
    pub fn search(
        &mut self,
        forest: &mut Forest,
        stats: &mut ForestStats,
        cfg: &SearchConfig,
        mut source: Expander<'_>,
        root_legal: Option<&[bool]>,
        results: &mut Results,
    ) -> Result<()> {
        let shape = forest.shape();
        let (b, a, s) = (shape.trees, shape.actions, shape.state_size);
        let o = match &source {
            Expander::Env { env, .. } => env.obs_size(),
            Expander::Model(_) => 0,
        };
        if let Some(legal) = root_legal {
            crate::error::check_len(
                "root legal actions",
                || format!("[B, A] = [{b}, {a}]"),
                b * a,
                legal.len(),
            )?;
        }
        if results.trees != b || results.actions != a {
            *results = Results::new(b, a);
        }
        self.masked |= source.masks() || root_legal.is_some();
        let masked = self.masked;
        let threads = self.threads();
        // Ranges of at most RANGE_MAX trees: a wave's backup, select and expand of one range then
        // share the cache (docs/performance.md, "Scale", has the measured cost of larger ones).
        let per = b.div_ceil(threads * 4).clamp(8, RANGE_MAX);
        // A model whose calls hold one thread overlaps them with the other half's tree work
        // (`Model::single_threaded`); not when profiling, whose phases are timed one by one.
        let overlap = matches!(&source, Expander::Model(m) if m.single_threaded())
            && self.profile.is_none()
            && b > per
            && threads > 1;
        let half = if overlap { b / 2 } else { b };
        let ws = &mut self.ws;
        ws.resize(half, s, o, a);
        ws.first = 0;
        let ws_second = &mut self.ws_second;
        if overlap {
            ws_second.resize(b - half, s, o, a);
            ws_second.first = half;
        }
        let parts_out = &mut self.finish_parts;
        let pool = self.pool.clone();
        let mut profile = self.profile;
        let started = std::time::Instant::now();
        // One range of trees (B <= `per`): the search runs on the calling thread, because handing
        // it to the pool costs two thread switches per decision and wakes the idle workers (a
        // tenth of a one-tree training run's time went to the scheduler).
        let serial = b <= per;
        let mut run = || {
            let t0 = std::time::Instant::now();
            if let Some(legal) = root_legal {
                unmask_reused_roots(forest, legal);
            }
            evaluate_roots(forest, stats, &mut source, root_legal, ws)?;
            timed(profile.as_mut().map(|p| &mut p.evaluate), t0);
            let uniform_discount = match &source {
                Expander::Env { env, .. } if !env.zero_sum() => Some(cfg.gamma),
                _ => None,
            };
            let horizon = match &source {
                Expander::Env { env, .. } if cfg.knows_steps_left => {
                    Some(env.episode_limit().min(u32::MAX as usize) as u32)
                }
                _ => None,
            };
            let stochastic = match &source {
                Expander::Model(m) => m.num_outcomes() > 0,
                _ => false,
            };
            let ctx = WaveCtx {
                cfg,
                per,
                masked,
                uniform_discount,
                stochastic,
                horizon,
                a,
                s,
                o,
            };
            if let (true, Expander::Model(model)) = (overlap, &mut source) {
                overlapped_waves(forest, stats, &ctx, &mut **model, [ws, ws_second])?;
            } else {
                begin_group(forest.trees_mut(), stats.all_mut(), cfg, per);
                plain_waves(forest, stats, &ctx, &mut source, ws, profile.as_mut())?;
            }
            // Step 4 for every tree, in ranges (each into a `Results` of its own), then copied.
            let parts = forest.trees_mut().chunks(per).into_iter();
            let parts = parts.zip(stats.all_mut().chunks(per)).collect();
            results_by_parts(
                parts,
                per,
                parts_out,
                results,
                |_, (mut trees, mut st), rows| {
                    for t in 0..trees.len() {
                        search::finish_search(
                            &mut trees.tree(t),
                            &mut st.tree_mut(t),
                            cfg,
                            rows,
                            t,
                        );
                    }
                },
            );
            Ok(())
        };
        let out = if serial { run() } else { pool.install(run) };
        if let (Some(p), Some(before)) = (profile.as_mut(), self.profile) {
            p.close_search(before, started.elapsed().as_secs_f64());
        }
        self.profile = profile;
        out
    }
}

/// Adds the time since `since` to a profile's slot (where the search is profiled).
fn timed(slot: Option<&mut f64>, since: std::time::Instant) {
    if let Some(slot) = slot {
        *slot += since.elapsed().as_secs_f64();
    }
}

/// The waves of a search, one after another over all trees: each wave's pass (backup of the last
/// simulation, select, and with an environment its step and expansion), then one evaluator or
/// model call over all new leaves.
fn plain_waves(
    forest: &mut Forest,
    stats: &mut ForestStats,
    ctx: &WaveCtx,
    source: &mut Expander,
    ws: &mut Workspace,
    mut profile: Option<&mut PhaseTimes>,
) -> Result<()> {
    let (a, s, o) = (ctx.a, ctx.s, ctx.o);
    // `pending`: the slots hold leaves of the previous wave that await backup.
    let mut pending = false;
    loop {
        let env = match source {
            Expander::Env { env, evaluator } => Some((*env, evaluator.inputs().obs)),
            Expander::Model(_) => None,
        };
        let profiled = profile.as_deref_mut();
        if !wave(
            forest.trees_mut(),
            stats.all_mut(),
            ctx,
            env,
            ws,
            pending,
            profiled,
        ) {
            return Ok(());
        }
        let t0 = std::time::Instant::now();
        match source {
            Expander::Env { evaluator, .. } => {
                let inputs = evaluator.inputs();
                evaluate_leaves(*evaluator, ws, a, s, o, inputs)?;
            }
            Expander::Model(model) => expand_with_model(*model, ws, ctx)?,
        }
        timed(profile.as_deref_mut().map(|p| &mut p.evaluate), t0);
        pending = true;
    }
}

/// The sizes and switches every pass of a search's waves reads.
struct WaveCtx<'a> {
    cfg: &'a SearchConfig,
    /// Trees per range.
    per: usize,
    /// The forest may hold illegal edges.
    masked: bool,
    /// Every transition is gamma or terminal (backup need not read `discount`).
    uniform_discount: Option<f32>,
    /// The problem has chance nodes (a model with outcomes): every odd depth is one.
    stochastic: bool,
    /// The environment's episode limit where the search knows the steps left
    /// (`SearchConfig::knows_steps_left`): a transition at episode step `limit` ends the episode.
    horizon: Option<u32>,
    a: usize,
    s: usize,
    o: usize,
}

/// A reused root whose kept edges a root mask makes illegal (an expanded or visited edge) starts
/// afresh from its state: its statistics would otherwise count moves that are not allowed.
fn unmask_reused_roots(forest: &mut Forest, legal: &[bool]) {
    let shape = forest.shape();
    let a = shape.actions;
    let mut trees = forest.trees_mut();
    for t in 0..shape.trees {
        let mut tree = trees.tree(t);
        let row = &legal[t * a..(t + 1) * a];
        let conflict = (0..a).any(|k| !row[k] && (tree.child[k] >= 0 || tree.edge_visits[k] > 0));
        if tree.node_visits[0] > 0 && conflict {
            let state = tree.node_state(0).to_vec();
            tree.reset(&state);
        }
    }
}

/// Evaluates every root that has not been (a fresh tree) in one batch and stores it as visited
/// once, with its mask (the source's and `root_legal`, `[B, A]`); a reused root takes
/// `root_legal` on top of the mask it has. A root with no legal action is an error.
fn evaluate_roots(
    forest: &mut Forest,
    stats: &ForestStats,
    source: &mut Expander<'_>,
    root_legal: Option<&[bool]>,
    ws: &mut Workspace,
) -> Result<()> {
    let shape = forest.shape();
    let (n, a, s) = (shape.capacity, shape.actions, shape.state_size);
    let fresh: Vec<usize> = (0..shape.trees)
        .filter(|&t| forest.node_visits()[t * n] == 0)
        .collect();
    if let Some(legal) = root_legal {
        check_some_legal(legal, a, |t| format!("tree {t}'s root (given to plan)"))?;
        let mut trees = forest.trees_mut();
        for t in 0..shape.trees {
            let mut tree = trees.tree(t);
            if tree.node_visits[0] > 0 {
                search::expand::apply_mask(&mut tree, 0, &legal[t * a..(t + 1) * a]);
            }
        }
    }
    if fresh.is_empty() {
        return Ok(());
    }
    ws.eval_states.clear();
    ws.eval_keys.clear();
    for &t in &fresh {
        ws.eval_states
            .extend_from_slice(&forest.state()[t * n * s..t * n * s + s]);
        ws.eval_keys.push(leaf_key(
            stats.trees[t].key,
            stats.trees[t].decisions,
            u32::MAX,
        ));
    }
    let l = fresh.len();
    ws.eval_priors.resize(l * a, 0.0);
    ws.eval_values.resize(l, 0.0);
    ws.eval_legal.clear();
    ws.eval_legal.resize(l * a, true);
    let name = source.name();
    let which = |i: usize| (fresh[i], "root".to_string());
    match source {
        Expander::Env { env, evaluator } => {
            run_evaluator(*env, *evaluator, ws, a, l)?;
            check_outputs(&name, &ws.eval_priors, &ws.eval_values, a, which)?;
            if env.has_legal_actions() {
                env.legal_actions_unchecked(&ws.eval_states, &mut ws.eval_legal);
            }
        }
        Expander::Model(model) => {
            let out = RootOut {
                priors: &mut ws.eval_priors,
                values: &mut ws.eval_values,
                legal: &mut ws.eval_legal,
            };
            model::root_checked(*model, &ws.eval_states, &ws.eval_keys, out, which)?;
            if model.logits() {
                for i in 0..l {
                    model::softmax_legal(
                        &mut ws.eval_priors[i * a..(i + 1) * a],
                        &ws.eval_legal[i * a..(i + 1) * a],
                    );
                }
            }
        }
    }
    let masks = source.masks();
    if let Some(legal) = root_legal {
        for (i, &t) in fresh.iter().enumerate() {
            for k in 0..a {
                ws.eval_legal[i * a + k] &= legal[t * a + k];
            }
        }
    }
    if masks || root_legal.is_some() {
        check_some_legal(&ws.eval_legal, a, |i| format!("tree {}'s root", fresh[i]))?;
    }
    let masked = masks || root_legal.is_some();
    let mut trees = forest.trees_mut();
    for (i, &t) in fresh.iter().enumerate() {
        let mut tree = trees.tree(t);
        expand::store_evaluation(
            &mut tree,
            0,
            &ws.eval_priors[i * a..(i + 1) * a],
            ws.eval_values[i],
            masked.then(|| &ws.eval_legal[i * a..(i + 1) * a]),
        );
        tree.node_visits[0] = 1;
    }
    Ok(())
}

/// One pass over every tree: back up the previous wave's simulation (when `pending`; with a
/// model, expand its leaf first), then select, and with an environment (`env`, and whether the
/// evaluator reads observations) expand the next one where the tree wants it. Returns whether
/// any tree selected.
///
/// With `profile`, the three phases run as three parallel passes, each timed (wall clock) into it:
/// the same work in the same order per tree, only not fused.
fn wave(
    mut trees: Trees,
    mut stats: StatsChunk,
    ctx: &WaveCtx,
    env: Option<(&dyn BatchEnv, bool)>,
    ws: &mut Workspace,
    pending: bool,
    profile: Option<&mut PhaseTimes>,
) -> bool {
    let (a, s, o, per) = (trees.actions, trees.state_size, ctx.o, ctx.per);
    // A model's leaves are expanded in the backup pass (the model ran after the last pass).
    let expand_in_backup = env.is_none();
    // Runs `f` on every range of trees in parallel; true if it returned true for any range.
    // (One range: on this thread, see `CpuSearcher::search`.)
    let serial = trees.len() <= per;
    let mut ranges = |f: &(dyn Fn(&mut Trees, &mut StatsChunk, &mut Slots) -> bool + Sync)| {
        let parts: Vec<_> = trees
            .reborrow()
            .chunks(per)
            .into_iter()
            .zip(stats.reborrow().chunks(per))
            .zip(ws.slots(per, s, o, a))
            .collect();
        let run = |((mut trees, mut st), mut sl): ((Trees, StatsChunk), Slots)| {
            f(&mut trees, &mut st, &mut sl)
        };
        if serial {
            parts.into_iter().map(run).fold(false, |x, y| x | y)
        } else {
            parts
                .into_par_iter()
                .map(run)
                .reduce(|| false, |x, y| x | y)
        }
    };
    let Some(times) = profile else {
        return ranges(&|trees, st, sl| {
            if pending && expand_in_backup {
                scatter_range(sl, ctx);
            }
            backup_select_range(trees, st, sl, ctx, pending, expand_in_backup) && {
                if let Some((env, observe)) = env {
                    step_range(trees, st, sl, env, ctx, observe);
                    expand_slots(trees, st, sl);
                }
                true
            }
        });
    };
    let mut clock = std::time::Instant::now();
    let mut lap = |slot: &mut f64| {
        let now = std::time::Instant::now();
        *slot += (now - clock).as_secs_f64();
        clock = now;
    };
    if pending {
        ranges(&|trees, st, sl| {
            if expand_in_backup {
                scatter_range(sl, ctx);
                expand_slots(trees, st, sl);
            }
            backup_range(trees, st, sl, ctx);
            false
        });
        lap(&mut times.backup);
    }
    let any = ranges(&|trees, st, sl| select_range(trees, st, sl, ctx));
    lap(&mut times.select);
    if let (true, Some((env, observe))) = (any, env) {
        ranges(&|trees, st, sl| {
            step_range(trees, st, sl, env, ctx, observe);
            expand_slots(trees, st, sl);
            false
        });
        lap(&mut times.expand);
    }
    any
}

/// The waves of a search whose model's calls hold one thread (`Model::single_threaded`): the
/// trees are cut into two groups, and while the model evaluates one group's leaves on this thread
/// the pool's other threads back up the other group's last wave and select its next (in its
/// first pass, after its step 1: [`begin_group`]). Every tree runs the same steps in the same
/// order as with [`begin_group`] and [`wave`] alone (trees are independent and every
/// draw is keyed by its tree), so the results are the same; the model gets a call per group per
/// wave, each with that group's leaves. `ws[g]` holds group g's slots.
fn overlapped_waves(
    forest: &mut Forest,
    stats: &mut ForestStats,
    ctx: &WaveCtx,
    model: &mut dyn Model,
    ws: [&mut Workspace; 2],
) -> Result<()> {
    let half = ws[0].active.len();
    let (first, second) = forest.trees_mut().split_at(half);
    let mut st = stats.all_mut().chunks(half).into_iter();
    let (Some(st0), Some(st1)) = (st.next(), st.next()) else {
        return Err(Error::config(
            "an overlapped search needs two groups of trees",
        ));
    };
    let [ws0, ws1] = ws;
    let mut groups = [(first, st0, ws0), (second, st1, ws1)];
    // Per group: leaves selected and awaiting the model; evaluated and awaiting backup; finished
    // (its last pass backed up and selected nothing).
    let (mut selected, mut evaluated, mut done) = ([false; 2], [false; 2], [false; 2]);
    // The second group's step 1 runs in its first pass, beside the model's first call (root
    // noise, a few gamma draws per edge, was a tenth of the time around a Python model's calls).
    let mut begun_second = false;
    {
        let (trees, st, w) = &mut groups[0];
        begin_group(trees.reborrow(), st.reborrow(), ctx.cfg, ctx.per);
        selected[0] = wave(trees.reborrow(), st.reborrow(), ctx, None, w, false, None);
        done[0] = !selected[0];
    }
    let mut g = 0;
    while !(done[0] && done[1]) {
        let o = 1 - g;
        let [g0, g1] = &mut groups;
        let (this, other) = if g == 0 { (g0, g1) } else { (g1, g0) };
        let (eval, pass) = rayon::join(
            || {
                if selected[g] {
                    expand_with_model(model, this.2, ctx)
                } else {
                    Ok(())
                }
            },
            || {
                let (trees, st, w) = other;
                if o == 1 && !begun_second {
                    begin_group(trees.reborrow(), st.reborrow(), ctx.cfg, ctx.per);
                }
                !done[o]
                    && wave(
                        trees.reborrow(),
                        st.reborrow(),
                        ctx,
                        None,
                        w,
                        evaluated[o],
                        None,
                    )
            },
        );
        eval?;
        begun_second |= o == 1;
        evaluated[g] = selected[g];
        selected[g] = false;
        if !done[o] {
            selected[o] = pass;
            evaluated[o] = false;
            done[o] = !pass;
        }
        g = o;
    }
    Ok(())
}

/// Step 1 of the algorithm (`search::begin_search`: the search's statistics, root noise) for
/// every tree of a group, in ranges of `per` trees (a few gamma draws per root edge: worth the
/// pool at large B).
fn begin_group(trees: Trees, stats: StatsChunk, cfg: &SearchConfig, per: usize) {
    let parts = trees
        .chunks(per)
        .into_iter()
        .zip(stats.chunks(per))
        .collect();
    each_part(parts, |_, (mut trees, mut st): (Trees, StatsChunk)| {
        for t in 0..trees.len() {
            search::begin_search(&mut trees.tree(t), &mut st.tree_mut(t), cfg);
        }
    });
}

/// Backup (step 3) of the previous wave's simulation in every active tree of the range (see
/// [`backup_tree`]).
fn backup_range(trees: &mut Trees, st: &mut StatsChunk, sl: &mut Slots, ctx: &WaveCtx) {
    for t in 0..trees.len() {
        if sl.active[t] {
            backup_tree(&mut trees.tree(t), st, sl, t, ctx);
        }
    }
}

/// Backup (step 3) of slot t's simulation in its tree (`tree`, the range's tree t): store the
/// new leaf's evaluation (with its mask where the forest is masked), back the value up the path,
/// and close the tree's phase if it is done.
#[inline(always)]
fn backup_tree(tree: &mut Trees, st: &mut StatsChunk, sl: &mut Slots, t: usize, ctx: &WaveCtx) {
    let (a, cfg) = (tree.actions, ctx.cfg);
    let track = cfg.q_norm == search::QNorm::MinMax;
    let mut stat = st.tree_mut(t);
    let leaf = sl.leaf[t];
    let child = (sl.child[t] >= 0).then_some(sl.child[t] as usize);
    if let Some(c) = child
        && !sl.terminated[t]
    {
        let legal = ctx.masked.then(|| &sl.legal[t * a..(t + 1) * a]);
        if sl.from_logits[t] {
            // A model's logits: the softmax over the legal actions, then stored as priors.
            let row = &mut sl.priors[t * a..(t + 1) * a];
            model::softmax_legal(row, &sl.legal[t * a..(t + 1) * a]);
            sl.from_logits[t] = false;
        }
        expand::store_evaluation(tree, c, &sl.priors[t * a..(t + 1) * a], sl.value[t], legal);
    }
    backup::backup(
        tree,
        stat.stat,
        &leaf,
        child,
        sl.value[t],
        sl.discount[t],
        ctx.uniform_discount,
        track,
        ctx.stochastic.then_some(cfg.chance.backup),
    );
    if !search::wants_simulation(stat.stat) {
        search::end_of_phase(tree, &mut stat, cfg);
    }
}

/// Selection (step 2) in every tree of the range that wants a simulation (see [`select_tree`]).
/// Returns whether any tree selected.
fn select_range(trees: &mut Trees, st: &StatsChunk, sl: &mut Slots, ctx: &WaveCtx) -> bool {
    let mut any = false;
    for t in 0..trees.len() {
        any |= select_tree(&trees.tree(t), st, sl, t, ctx);
    }
    any
}

/// Selection (step 2) in the range's tree t (`tree`) if it wants a simulation: gathers the leaf's
/// state and action into slot t. Returns whether it selected.
#[inline(always)]
fn select_tree(tree: &Trees, st: &StatsChunk, sl: &mut Slots, t: usize, ctx: &WaveCtx) -> bool {
    let s = tree.state_size;
    let stat = &st.trees[t];
    let active = search::wants_simulation(stat);
    sl.active[t] = active;
    if active {
        let policy = TreePolicy::new(ctx.cfg, stat)
            .with_masks(ctx.masked)
            .with_chance(ctx.stochastic, ctx.cfg);
        let leaf = policy.select(tree, sim_counter(stat), st.root_plan(t));
        sl.leaf[t] = leaf;
        sl.key[t] = leaf_key(stat.key, stat.decisions, stat.sims_done);
        sl.cur[t * s..(t + 1) * s].copy_from_slice(tree.node_state(leaf.node as usize));
        sl.action[t] = leaf.action;
    }
    active
}

/// The fused pass of a wave over a range (one view of each tree, see [`wave`]): in each tree,
/// with a model (`expand_in_backup`) the last wave's leaf expanded, then (`pending`) its backup,
/// then the next selection. Returns whether any tree selected.
fn backup_select_range(
    trees: &mut Trees,
    st: &mut StatsChunk,
    sl: &mut Slots,
    ctx: &WaveCtx,
    pending: bool,
    expand_in_backup: bool,
) -> bool {
    let mut any = false;
    for t in 0..trees.len() {
        let mut tree = trees.tree(t);
        if pending {
            if expand_in_backup {
                expand_tree(&mut tree, st, sl, t);
            }
            if sl.active[t] {
                backup_tree(&mut tree, st, sl, t, ctx);
            }
        }
        any |= select_tree(&tree, st, sl, t, ctx);
    }
    any
}

/// The environment's part of expansion: one batched step for the range (slots of inactive trees
/// step stale but valid states), each transition's discount, and where they are read the new
/// states' observations and legal actions. Where the search knows the steps left, a transition
/// that reaches the episode limit ends the episode (`episode_steps + depth + 1 >= limit`).
fn step_range(
    trees: &Trees,
    st: &StatsChunk,
    sl: &mut Slots,
    env: &dyn BatchEnv,
    ctx: &WaveCtx,
    observe: bool,
) {
    env.step_unchecked(sl.cur, sl.action, sl.next, sl.reward, sl.terminated);
    if let Some(limit) = ctx.horizon {
        for t in 0..trees.len() {
            let step = st.trees[t].episode_steps as u64 + sl.leaf[t].depth as u64 + 1;
            sl.terminated[t] |= step >= limit as u64;
        }
    }
    if observe {
        env.observe_unchecked(sl.next, sl.obs);
    }
    if ctx.masked && env.has_legal_actions() {
        env.legal_actions_unchecked(sl.next, sl.legal);
    }
    let zero_sum = env.zero_sum();
    for t in 0..trees.len() {
        sl.discount[t] = expand::transition_discount(ctx.cfg.gamma, sl.terminated[t], zero_sum);
    }
}

/// Expansion: the new child of every expanding tree of the range (see [`expand_tree`]).
fn expand_slots(trees: &mut Trees, st: &mut StatsChunk, sl: &mut Slots) {
    for t in 0..trees.len() {
        expand_tree(&mut trees.tree(t), st, sl, t);
    }
}

/// Expansion in the range's tree t (`tree`): the new child from slot t's transition, if its
/// leaf expands (`sl.child[t]`: the child, or -1).
#[inline(always)]
fn expand_tree(tree: &mut Trees, st: &mut StatsChunk, sl: &mut Slots, t: usize) {
    let s = tree.state_size;
    sl.child[t] = -1;
    if !sl.active[t] || sl.leaf[t].kind != LeafKind::Expand {
        return;
    }
    let next = &sl.next[t * s..(t + 1) * s];
    let created = expand::expand(
        tree,
        &mut st.trees[t],
        &sl.leaf[t],
        next,
        sl.reward[t],
        sl.discount[t],
    );
    sl.child[t] = created.map_or(-1, |c| c as i32);
}

/// A model's part of a wave: gathers the expanding leaves' parents and actions, makes the one
/// `recurrent` call, checks it (nothing is stored when a row is bad) and marks each slot's row of
/// its outputs, which [`scatter_range`] copies into the slots in the next backup pass (the
/// discount times gamma; priors from logits; a terminal's value 0; the mask where the model gives
/// one, else all legal). With chance nodes
/// (`ctx.stochastic`) the leaves below decision nodes make one `afterstate` call (discount 1, the
/// outcome distribution as priors, checked to be one) and those below chance nodes the
/// `recurrent` call.
fn expand_with_model(model: &mut dyn Model, ws: &mut Workspace, ctx: &WaveCtx) -> Result<()> {
    for t in 0..ws.active.len() {
        ws.value[t] = 0.0;
        ws.from_logits[t] = false;
        ws.eval_index[t] = -1;
    }
    if ctx.stochastic {
        // Two calls into the same rows: each call's rows go into the slots before the next.
        expand_group(model, ws, ctx, Some(false))?;
        scatter_now(ws, ctx);
        expand_group(model, ws, ctx, Some(true))?;
        scatter_now(ws, ctx);
        Ok(())
    } else {
        expand_group(model, ws, ctx, None)
    }
}

/// One model call for the expanding leaves whose node is a chance node (`Some(true)`), a decision
/// node of a stochastic problem (`Some(false)`: afterstates), or any (`None`).
fn expand_group(
    model: &mut dyn Model,
    ws: &mut Workspace,
    ctx: &WaveCtx,
    below_chance: Option<bool>,
) -> Result<()> {
    let (a, s) = (ctx.a, ctx.s);
    ws.eval_slots.clear();
    ws.eval_states.clear();
    ws.eval_keys.clear();
    ws.eval_actions.clear();
    for t in 0..ws.active.len() {
        let leaf = ws.leaf[t];
        let wanted = below_chance.is_none_or(|c| c == search::policy::is_chance(true, leaf.depth));
        if ws.active[t] && leaf.kind == LeafKind::Expand && wanted {
            ws.eval_slots.push(t as u32);
            ws.eval_keys.push(ws.key[t]);
            ws.eval_actions.push(ws.action[t]);
            ws.eval_states
                .extend_from_slice(&ws.cur[t * s..(t + 1) * s]);
        }
    }
    let l = ws.eval_slots.len();
    if l == 0 {
        return Ok(());
    }
    ws.eval_next.resize(l * s, 0.0);
    ws.eval_rewards.resize(l, 0.0);
    ws.eval_discounts.resize(l, 0.0);
    ws.eval_priors.resize(l * a, 0.0);
    ws.eval_values.resize(l, 0.0);
    ws.eval_legal.clear();
    ws.eval_legal.resize(l * a, true);
    let out = StepOut {
        next: &mut ws.eval_next,
        rewards: &mut ws.eval_rewards,
        discounts: &mut ws.eval_discounts,
        priors: &mut ws.eval_priors,
        values: &mut ws.eval_values,
        legal: &mut ws.eval_legal,
    };
    let afterstates = below_chance == Some(false);
    let (slots, keys, leaves, first) = (&ws.eval_slots, &ws.key, &ws.leaf, ws.first);
    model::expand_checked(
        model,
        afterstates,
        (&ws.eval_states, &ws.eval_actions, &ws.eval_keys),
        out,
        |i| {
            let t = slots[i] as usize;
            (first + t, format!("leaf key {:#x}", keys[t]))
        },
        |i| {
            let t = slots[i] as usize;
            (first + t, leaves[t].action, leaves[t].node)
        },
    )?;
    ws.eval_kind = EvalKind {
        logits: model.logits(),
        masks: model.masks(),
        afterstates,
    };
    for (i, &t) in ws.eval_slots.iter().enumerate() {
        ws.eval_index[t as usize] = i as i32;
    }
    Ok(())
}

/// The last model call's rows into the slots of one range (those with an `eval_index`): the
/// transition (the discount times gamma, an afterstate's as given; a terminal's value 0), the
/// priors or logits (`from_logits`: made probabilities in [`backup_tree`]) and the mask (all
/// legal where the model gives none).
fn scatter_range(sl: &mut Slots, ctx: &WaveCtx) {
    let (a, s, ev) = (ctx.a, ctx.s, sl.eval);
    for t in 0..sl.eval_index.len() {
        let Ok(i) = usize::try_from(sl.eval_index[t]) else {
            continue;
        };
        sl.eval_index[t] = -1;
        let d = ev.discounts[i];
        sl.next[t * s..(t + 1) * s].copy_from_slice(&ev.next[i * s..(i + 1) * s]);
        sl.reward[t] = ev.rewards[i];
        // The search's gamma discounts real steps: an afterstate's transition is half of one.
        sl.discount[t] = if ev.kind.afterstates {
            d
        } else {
            ctx.cfg.gamma * d
        };
        sl.terminated[t] = d == 0.0;
        sl.value[t] = if d == 0.0 { 0.0 } else { ev.values[i] };
        sl.priors[t * a..(t + 1) * a].copy_from_slice(&ev.priors[i * a..(i + 1) * a]);
        let legal = &mut sl.legal[t * a..(t + 1) * a];
        if ev.kind.masks {
            legal.copy_from_slice(&ev.legal[i * a..(i + 1) * a]);
        } else {
            legal.fill(true);
        }
        sl.from_logits[t] = ev.kind.logits;
    }
}

/// [`scatter_range`] over all of the workspace's slots, on this thread.
fn scatter_now(ws: &mut Workspace, ctx: &WaveCtx) {
    let b = ws.active.len();
    for mut sl in ws.slots(b.max(1), ctx.s, ctx.o, ctx.a) {
        scatter_range(&mut sl, ctx);
    }
}

/// Gathers the new non-terminal leaves into one batch, evaluates it, and scatters the outputs back
/// to their trees' slots (terminal and depth-limit leaves get value 0 here; backup knows their value).
fn evaluate_leaves(
    evaluator: &mut dyn Evaluator,
    ws: &mut Workspace,
    a: usize,
    s: usize,
    o: usize,
    inputs: Inputs,
) -> Result<()> {
    ws.eval_slots.clear();
    ws.eval_states.clear();
    ws.eval_keys.clear();
    ws.eval_obs.clear();
    for t in 0..ws.active.len() {
        ws.value[t] = 0.0;
        if ws.active[t] && ws.leaf[t].kind == LeafKind::Expand && !ws.terminated[t] {
            ws.eval_slots.push(t as u32);
            ws.eval_keys.push(ws.key[t]);
            if inputs.states {
                ws.eval_states
                    .extend_from_slice(&ws.next[t * s..(t + 1) * s]);
            }
            if inputs.obs {
                ws.eval_obs.extend_from_slice(&ws.obs[t * o..(t + 1) * o]);
            }
        }
    }
    let l = ws.eval_slots.len();
    if l == 0 {
        return Ok(());
    }
    run_evaluator_on_gathered(evaluator, ws, a, l)?;
    let slots = &ws.eval_slots;
    let keys = &ws.key;
    check_outputs(evaluator.name(), &ws.eval_priors, &ws.eval_values, a, |i| {
        let t = slots[i] as usize;
        (t, format!("leaf key {:#x}", keys[t]))
    })?;
    for (i, &t) in ws.eval_slots.iter().enumerate() {
        let t = t as usize;
        ws.value[t] = ws.eval_values[i];
        ws.priors[t * a..(t + 1) * a].copy_from_slice(&ws.eval_priors[i * a..(i + 1) * a]);
    }
    Ok(())
}

/// Observes `ws.eval_states` into `ws.eval_obs` and evaluates `l` leaves.
fn run_evaluator(
    env: &dyn BatchEnv,
    evaluator: &mut dyn Evaluator,
    ws: &mut Workspace,
    a: usize,
    l: usize,
) -> Result<()> {
    ws.eval_obs.resize(l * env.obs_size(), 0.0);
    env.observe_unchecked(&ws.eval_states, &mut ws.eval_obs);
    run_evaluator_on_gathered(evaluator, ws, a, l)
}

fn run_evaluator_on_gathered(
    evaluator: &mut dyn Evaluator,
    ws: &mut Workspace,
    a: usize,
    l: usize,
) -> Result<()> {
    ws.eval_priors.resize(l * a, 0.0);
    ws.eval_values.resize(l, 0.0);
    let leaves = Leaves {
        states: &ws.eval_states,
        obs: &ws.eval_obs,
        keys: &ws.eval_keys,
    };
    evaluator.evaluate(leaves, &mut ws.eval_priors, &mut ws.eval_values)
}

/// A counter unique per simulation of a tree: `(decision, simulation)`.
#[inline]
fn sim_counter(stat: &search::TreeStat) -> u64 {
    ((stat.decisions as u64) << 32) | stat.sims_done as u64
}

//! Executors of the search phases over the forest layout: [`cpu`] runs them as rayon loops over
//! ranges of trees with one batched evaluator call per simulation wave, [`gpu`] as WGSL compute
//! passes over all trees. Both implement [`Executor`], the one interface [`crate::Planner`]
//! drives; the algorithm itself is written once, in `search/`.

pub mod cpu;
pub mod gpu;

pub use cpu::{CpuExecutor, CpuSearcher};

use crate::error::Result;
use crate::eval::Evaluator;
use crate::forest::Forest;
use crate::model::Model;
use crate::search::{ForestStats, Results};
use rayon::prelude::*;
use std::borrow::Cow;

/// One executor of the search over a forest of B trees: it owns the forest (on the host or on a
/// device); the planner owns the per-tree statistics and checks every argument before it calls
/// in (shapes, actions, that roots were set), so an executor may assume them.
pub trait Executor: Send {
    /// Which executor this is, for records and for `grove bench`.
    fn info(&self) -> ExecutorInfo;

    /// Replaces every tree by a fresh root from `states` (`[B, S]`).
    fn reset_roots(&mut self, states: &[f32]) -> Result<()>;

    /// Replaces tree `t` by a fresh root from `state` (`[S]`).
    fn reset_tree(&mut self, t: usize, state: &[f32]) -> Result<()>;

    /// One search of every tree from its current root: steps 1 to 4 of the algorithm (`search/`),
    /// with `stats` (`[B]` per-tree statistics) updated and `results` (`[B]`, `[B, A]` rows)
    /// written. Leaves are expanded by `source`; `root_legal` (`[B, A]`, `true` = legal), where
    /// given, masks the roots on top of any mask of the source. On error the trees are left
    /// mid-search: reset their roots before searching again.
    fn search(
        &mut self,
        stats: &mut ForestStats,
        source: Source<'_>,
        root_legal: Option<&[bool]>,
        results: &mut Results,
    ) -> Result<()>;

    /// Takes `actions` (`[B]`, valid) from every root: steps the environment and, with tree reuse,
    /// keeps the subtree under each action (a fresh root where the edge was never expanded).
    fn advance(&mut self, actions: &[u32], out: &mut Transition) -> Result<()>;

    /// Tree reuse without an environment (a planner over a model): for each tree t the node
    /// reached from its root along `path[t]` (`[B, L]` edge indices: the action taken, and with
    /// chance nodes the outcome that happened; valid) becomes its root with its subtree, where
    /// `reuse` and every edge on the way has a child; else tree t starts afresh from `states[t]`
    /// (`[B, S]`). Writes `[B]` whether each tree was kept to `kept`.
    fn reroot(
        &mut self,
        path: &[u32],
        states: &[f32],
        reuse: bool,
        kept: &mut [bool],
    ) -> Result<()>;

    /// The forest as it is now (from the GPU: a copy downloaded for tests and debugging).
    fn forest(&self) -> Result<Cow<'_, Forest>>;

    /// Replaces every tree by `forest`'s (of this executor's trees, actions and state size, which
    /// the planner checked; its capacity becomes the executor's): a checkpoint's trees, so that a
    /// resumed run continues its searches where they were.
    fn load_forest(&mut self, forest: &Forest) -> Result<()>;

    /// N, the nodes per tree the executor holds now.
    fn capacity(&self) -> usize;

    /// The most nodes any tree uses now (an upper bound where the executor does not know exactly).
    fn nodes_in_use(&self) -> usize;

    /// The most nodes per tree this executor can hold (a software GPU adapter's loop limit,
    /// `gpu::limits`; unbounded elsewhere): a growing forest stops growing there, and tree reuse
    /// then keeps what a fixed forest of that capacity keeps.
    fn max_capacity(&self) -> usize {
        usize::MAX
    }

    /// Moves every tree into a forest of `capacity` nodes per tree (at least
    /// [`Executor::nodes_in_use`]), its nodes kept: how a forest with `capacity = 0` grows.
    fn set_capacity(&mut self, capacity: usize) -> Result<()>;

    /// Replaces the search's seed (`SearchConfig::seed`: tie-breaks, root noise, Gumbel noise)
    /// from the next search on.
    fn set_seed(&mut self, seed: u64);

    /// Turns phase timing on (from zero) or off.
    fn set_profiling(&mut self, on: bool);

    /// Seconds per phase since profiling was turned on.
    fn phase_times(&self) -> Option<PhaseTimes>;
}

/// The error of a root with no legal action (`what` names it: "tree 3's root").
pub(crate) fn no_legal_action(what: &str) -> crate::error::Error {
    crate::error::Error::config(format!(
        "{what} has no legal action: a search needs at least one; do not plan from a finished game (its episode has ended)"
    ))
}

/// [`no_legal_action`] for the first row of `legal` (`[L, A]`, `true` = legal) with none
/// (`which(row)` names it).
pub(crate) fn check_some_legal(
    legal: &[bool],
    a: usize,
    which: impl Fn(usize) -> String,
) -> Result<()> {
    match legal.chunks(a).position(|row| !row.contains(&true)) {
        None => Ok(()),
        Some(i) => Err(no_legal_action(&which(i))),
    }
}

/// What expands a search's leaves.
pub enum Source<'a> {
    /// The executor's environment steps them and this evaluator evaluates the new states (the
    /// [`crate::model::EnvModel`] computation, with the environment's step batched per range of
    /// trees, or on the device).
    Evaluator(&'a mut dyn Evaluator),
    /// This model does both, in one batched call per simulation wave.
    Model(&'a mut dyn Model),
}

/// One step of every root (what [`Executor::advance`] writes and [`crate::Planner::advance`]
/// returns): `next_states` `[B, S]`, `rewards` `[B]`, `terminated` `[B]`, and `reused` `[B]` (the
/// tree kept the subtree under the action).
#[derive(Clone, Debug, Default)]
pub struct Transition {
    /// `[B, S]` the states after the actions.
    pub next_states: Vec<f32>,
    /// `[B]` the rewards of the actions.
    pub rewards: Vec<f32>,
    /// `[B]` whether the episode ended there.
    pub terminated: Vec<bool>,
    /// `[B]` whether the tree kept its subtree (tree reuse, and the edge had been expanded).
    pub reused: Vec<bool>,
    /// `[B]` nodes of the kept subtree dropped because they did not fit beside the next search's
    /// (`SearchConfig::kept_max`; 0 without reuse).
    pub trimmed: Vec<u32>,
}

impl Transition {
    /// Buffers for `trees` trees of state size `s`.
    pub fn new(trees: usize, s: usize) -> Self {
        Transition {
            next_states: vec![0.0; trees * s],
            rewards: vec![0.0; trees],
            terminated: vec![false; trees],
            reused: vec![false; trees],
            trimmed: vec![0; trees],
        }
    }
}

/// Which executor runs a planner's searches.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ExecutorInfo {
    /// The rayon executor with this many worker threads.
    Cpu {
        /// Worker threads of its pool.
        threads: usize,
    },
    /// The wgpu executor on this adapter.
    Gpu {
        /// The adapter's name as wgpu reports it.
        adapter: String,
        /// How the forest lies on the device: `rows` or `blocked` (`gpu::layout::ForestLayout`).
        layout: &'static str,
        /// Which kernels evaluate an MLP: `tiled`, `lanes`, `rows` or `per-tree` (`gpu::MlpKernel`).
        mlp_kernel: &'static str,
    },
}

impl std::fmt::Display for ExecutorInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExecutorInfo::Cpu { threads } => write!(f, "CPU backend ({threads} threads)"),
            ExecutorInfo::Gpu {
                adapter,
                layout,
                mlp_kernel,
            } => write!(
                f,
                "GPU backend on {adapter} (forest layout {layout}, MLP kernel {mlp_kernel})"
            ),
        }
    }
}

/// Seconds spent in each phase of the searches run while profiling was on (summed over searches;
/// wall clock of the whole forest, so the parts add up to the search time).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PhaseTimes {
    /// Tree policy down to a leaf (step 2).
    pub select: f64,
    /// Environment step of the leaf edges and the new nodes.
    pub expand: f64,
    /// The evaluator calls (roots and leaves), with gathering their inputs and scattering outputs.
    pub evaluate: f64,
    /// Value backup along the paths (step 3), with the adaptive-n_MCTS bookkeeping.
    pub backup: f64,
    /// Everything else: steps 1 and 4 per tree, uploads and readbacks.
    pub other: f64,
}

impl PhaseTimes {
    /// Seconds in all phases together.
    pub fn total(&self) -> f64 {
        self.select + self.expand + self.evaluate + self.backup + self.other
    }

    /// Closes one search that took `elapsed` seconds and began when the times were `before`: what
    /// the timed phases since then do not account for goes to `other`.
    pub fn close_search(&mut self, before: PhaseTimes, elapsed: f64) {
        let timed = self.total() - before.total();
        self.other += (elapsed - timed).max(0.0);
    }

    /// Each phase's share of the total, in the order select, expand, evaluate, backup, other.
    pub fn shares(&self) -> [f64; 5] {
        let t = self.total().max(f64::MIN_POSITIVE);
        [
            self.select / t,
            self.expand / t,
            self.evaluate / t,
            self.backup / t,
            self.other / t,
        ]
    }
}

/// Runs `f` on every part with its index: on this thread where there is one part (no pool
/// round trip for small B), else in parallel on the current rayon pool.
pub(crate) fn each_part<T: Send>(parts: Vec<T>, f: impl Fn(usize, T) + Sync + Send) {
    if parts.len() <= 1 {
        parts.into_iter().enumerate().for_each(|(i, p)| f(i, p));
    } else {
        parts.into_par_iter().enumerate().for_each(|(i, p)| f(i, p));
    }
}

/// Fills `res` (`[B]` and `[B, A]` rows) range by range with [`each_part`]: `fill(i, part, rows)`
/// writes range i's trees (rows `i * per ..`, at most `per` of them) into `rows`, a `Results` of
/// its own from `scratch`, which is then copied into `res`.
pub(crate) fn results_by_parts<T: Send>(
    parts: Vec<T>,
    per: usize,
    scratch: &mut Vec<Results>,
    res: &mut Results,
    fill: impl Fn(usize, T, &mut Results) + Sync + Send,
) {
    let (b, a) = (res.trees, res.actions);
    scratch.resize_with(parts.len(), Results::default);
    let jobs: Vec<_> = parts.into_iter().zip(scratch.iter_mut()).collect();
    each_part(jobs, |i, (p, rows)| {
        let len = per.min(b - i * per);
        if rows.trees != len || rows.actions != a {
            *rows = Results::new(len, a);
        }
        fill(i, p, rows);
    });
    for (i, rows) in scratch.iter_mut().enumerate() {
        res.copy_rows(i * per, rows);
    }
}

//! The model interface: what a search expands its leaves with.
//!
//! A [`Model`] answers two batched calls, in the shapes of mctx's `root_fn` and `recurrent_fn`:
//! - [`Model::root`]: for L roots' states `[L, S]`, their priors `[L, A]`, values `[L]` and
//!   (where the model has them) legal-action masks `[L, A]`;
//! - [`Model::recurrent`]: for L leaves being expanded, the parents' states `[L, S]` and the
//!   actions `[L]`: the next states `[L, S]`, rewards `[L]`, discounts `[L]`, the new states'
//!   priors `[L, A]`, values `[L]` and masks `[L, A]`.
//!
//! The state is whatever the model needs: an environment's state, or a learned embedding. One
//! simulation wave makes one `recurrent` call for the leaves of all trees.
//!
//! Conventions (docs/design.md, "Backup"):
//! - a **discount** d lies in [-1, 1]: 0 ends the episode (the new node is terminal), 1 (or gamma)
//!   goes on, -1 hands the move to the other player of a two-player zero-sum game, where every
//!   value and reward is from the view of the player who moves at the parent. The search's
//!   `gamma` multiplies it (a model that discounts itself runs with `gamma = 1`, mctx's way);
//! - **priors** are probabilities (or logits, with [`Model::logits`]); on illegal actions they are
//!   set to 0 and the rest renormalized (`search::expand::apply_mask`);
//! - **masks** say `true` for a legal action; a node with none is terminal.
//!
//! Implementations: [`EnvModel`], an environment with an evaluator (what every built-in search
//! runs; the executors call its two parts directly, which is the same computation),
//! [`TableModel`], an MDP given by tables (exact tests, and the cross-check against mctx), and
//! [`MuZeroModel`], a learned model of three candle networks.

pub mod chance;
pub mod muzero;
pub mod stochastic_muzero;
pub mod table;

pub use chance::{
    AfterOut, ChanceEnv, ChanceEnvModel, ChanceModel, SampledChanceModel, StochasticModel,
    TableChanceModel,
};
pub use muzero::{MuZeroModel, MuZeroShape, MuZeroTrainer, Unroll};
pub use stochastic_muzero::{
    ChanceLoss, ChanceUnroll, StochasticMuZeroModel, StochasticMuZeroShape, StochasticMuZeroTrainer,
};
pub use table::TableModel;

use crate::env::BatchEnv;
use crate::error::{Error, Result};
use crate::eval::{Evaluator, Leaves};
use std::sync::Arc;

/// What [`Model::root`] writes, for L roots.
#[derive(Debug)]
pub struct RootOut<'a> {
    /// `[L, A]` priors pi(.|s) (or logits, see [`Model::logits`]).
    pub priors: &'a mut [f32],
    /// `[L]` V(s), from the view of the player to move at s.
    pub values: &'a mut [f32],
    /// `[L, A]` legal actions (`true` = legal); all `true` when the model gives no masks.
    pub legal: &'a mut [bool],
}

/// What [`Model::recurrent`] writes, for L expanded leaves.
#[derive(Debug)]
pub struct StepOut<'a> {
    /// `[L, S]` the next states.
    pub next: &'a mut [f32],
    /// `[L]` r(s, a), from the view of the player who moved.
    pub rewards: &'a mut [f32],
    /// `[L]` d in [-1, 1]: 0 terminal, 1 same player, -1 the other player (times the search's
    /// gamma).
    pub discounts: &'a mut [f32],
    /// `[L, A]` the next states' priors (or logits).
    pub priors: &'a mut [f32],
    /// `[L]` the next states' values V(s').
    pub values: &'a mut [f32],
    /// `[L, A]` the next states' legal actions; all `true` when the model gives no masks.
    pub legal: &'a mut [bool],
}

/// A batched model of the problem a search plans in. See the module docs.
pub trait Model: Send {
    /// A short name for records and errors.
    fn name(&self) -> &str;
    /// S: f32 values per state (or embedding).
    fn state_size(&self) -> usize;
    /// A: number of actions, `0..A`.
    fn num_actions(&self) -> usize;
    /// The model writes legal-action masks (otherwise every action is legal and the executors
    /// skip the checks).
    fn masks(&self) -> bool {
        false
    }
    /// The priors it writes are logits (a softmax over the legal actions makes them priors).
    fn logits(&self) -> bool {
        false
    }
    /// Priors, values and masks of L roots (`states` `[L, S]`); `keys` `[L]` are per-root stream
    /// keys for randomized models.
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()>;
    /// One transition for each of L leaves: from `states` `[L, S]` by `actions` `[L]`. In a
    /// problem with chance nodes ([`Model::num_outcomes`] > 0) these leaves are chance nodes:
    /// `states` are afterstates and `actions` outcomes.
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()>;
    /// Each call runs on the calling thread alone and leaves the others idle (a Python callback
    /// under the GIL, a call to another process). The CPU executor then overlaps the calls with
    /// its own work: while the model evaluates one half of the trees' leaves, the other half backs
    /// up and selects (docs/design.md, "Overlapped waves"). The search's results are the same; the
    /// model gets two calls per wave of half the rows each. Default `false`: the model's calls
    /// use the whole thread pool (candle, the fused MLP), and overlapping would only split it.
    fn single_threaded(&self) -> bool {
        false
    }
    /// C: chance outcomes after each action ([`ChanceModel`]); 0 (the default): a deterministic
    /// problem, whose every node is a decision node.
    fn num_outcomes(&self) -> usize {
        0
    }
    /// In a problem with chance nodes: the afterstates of L decision leaves (`out.next`), their
    /// rewards, discounts 1, outcome distributions as priors `[L, A]` (impossible outcomes
    /// illegal) and values. See [`chance`].
    fn afterstate(
        &mut self,
        _states: &[f32],
        _actions: &[u32],
        _keys: &[u64],
        _out: StepOut<'_>,
    ) -> Result<()> {
        Err(Error::config(format!(
            "model `{}` has no chance nodes (num_outcomes = 0): it has no afterstates",
            self.name()
        )))
    }
}

/// Batched dynamics that may fail: what [`EnvModel`] steps. Every [`BatchEnv`] is one (through
/// `Arc`); a simulator of the user's own whose step can fail (a Python environment, a process
/// behind a socket) implements it directly. Shapes as in [`BatchEnv`]: states `[L, S]`, actions
/// `[L]`, observations `[L, O]`, legal actions `[L, A]`.
pub trait Simulator: Send {
    /// A short name for records and errors.
    fn name(&self) -> &str;
    /// S.
    fn state_size(&self) -> usize;
    /// O.
    fn obs_size(&self) -> usize;
    /// A.
    fn num_actions(&self) -> usize;
    /// A two-player zero-sum game: every value from the view of the player to move.
    fn zero_sum(&self) -> bool {
        false
    }
    /// It gives legal-action masks.
    fn has_legal_actions(&self) -> bool {
        false
    }
    /// One step of L states: next states, rewards and whether each episode ended.
    fn step(
        &mut self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) -> Result<()>;
    /// The observations of L states (what an evaluator sees).
    fn observe(&mut self, states: &[f32], obs: &mut [f32]) -> Result<()>;
    /// The legal actions of L states (only called where [`Simulator::has_legal_actions`]).
    fn legal_actions(&mut self, states: &[f32], legal: &mut [bool]) -> Result<()>;
}

impl<E: BatchEnv + ?Sized> Simulator for Arc<E> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn state_size(&self) -> usize {
        (**self).state_size()
    }
    fn obs_size(&self) -> usize {
        (**self).obs_size()
    }
    fn num_actions(&self) -> usize {
        (**self).num_actions()
    }
    fn zero_sum(&self) -> bool {
        (**self).zero_sum()
    }
    fn has_legal_actions(&self) -> bool {
        (**self).has_legal_actions()
    }
    fn step(
        &mut self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) -> Result<()> {
        (**self).step(states, actions, next, rewards, terminated)
    }
    fn observe(&mut self, states: &[f32], obs: &mut [f32]) -> Result<()> {
        (**self).observe(states, obs)
    }
    fn legal_actions(&mut self, states: &[f32], legal: &mut [bool]) -> Result<()> {
        BatchEnv::legal_actions(&**self, states, legal)
    }
}

/// A simulator (an environment) and an evaluator as one [`Model`]: `recurrent` steps it and
/// evaluates the next states' observations; the discount is 0 where the episode ended, -1 in a
/// zero-sum game ([`Simulator::zero_sum`]), else 1.
pub struct EnvModel {
    sim: Box<dyn Simulator>,
    evaluator: Box<dyn Evaluator>,
    obs: Vec<f32>,
    terminated: Vec<bool>,
}

impl EnvModel {
    /// `env` searched with `evaluator`'s priors and values.
    pub fn new(env: Arc<dyn BatchEnv>, evaluator: Box<dyn Evaluator>) -> Self {
        Self::with_simulator(Box::new(env), evaluator)
    }

    /// Any [`Simulator`] searched with `evaluator`'s priors and values.
    pub fn with_simulator(sim: Box<dyn Simulator>, evaluator: Box<dyn Evaluator>) -> Self {
        EnvModel {
            sim,
            evaluator,
            obs: Vec::new(),
            terminated: Vec::new(),
        }
    }

    fn evaluate(
        &mut self,
        states: &[f32],
        keys: &[u64],
        priors: &mut [f32],
        values: &mut [f32],
        legal: &mut [bool],
    ) -> Result<()> {
        let l = keys.len();
        self.obs.resize(l * self.sim.obs_size(), 0.0);
        self.sim.observe(states, &mut self.obs)?;
        if self.sim.has_legal_actions() {
            self.sim.legal_actions(states, legal)?;
        } else {
            legal.fill(true);
        }
        let leaves = Leaves {
            states,
            obs: &self.obs,
            keys,
        };
        self.evaluator.evaluate(leaves, priors, values)
    }
}

impl Model for EnvModel {
    fn name(&self) -> &str {
        self.sim.name()
    }
    fn state_size(&self) -> usize {
        self.sim.state_size()
    }
    fn num_actions(&self) -> usize {
        self.sim.num_actions()
    }
    fn masks(&self) -> bool {
        self.sim.has_legal_actions()
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        self.evaluate(states, keys, out.priors, out.values, out.legal)
    }
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        self.terminated.resize(actions.len(), false);
        self.sim
            .step(states, actions, out.next, out.rewards, &mut self.terminated)?;
        let sign = if self.sim.zero_sum() { -1.0 } else { 1.0 };
        for (d, &done) in out.discounts.iter_mut().zip(&self.terminated) {
            *d = if done { 0.0 } else { sign };
        }
        self.evaluate(out.next, keys, out.priors, out.values, out.legal)?;
        // A terminal state is worth 0 and is never expanded: its evaluation is not used.
        for (v, &done) in out.values.iter_mut().zip(&self.terminated) {
            if done {
                *v = 0.0;
            }
        }
        Ok(())
    }
}

/// The executors' check of a model's outputs for L rows: the first row with a non-finite or
/// negative prior (logits may be negative), a non-finite value or reward, or a discount outside
/// [-1, 1] is an error naming the model, the tree and leaf (`which(row)`), and the fix.
#[allow(clippy::too_many_arguments)]
pub fn check_outputs(
    name: &str,
    logits: bool,
    a: usize,
    priors: &[f32],
    values: &[f32],
    rewards: Option<&[f32]>,
    discounts: Option<&[f32]>,
    which: impl Fn(usize) -> (usize, String),
) -> Result<()> {
    for (i, &v) in values.iter().enumerate() {
        let p = &priors[i * a..(i + 1) * a];
        let bad_prior = p.iter().any(|x| !x.is_finite() || (!logits && *x < 0.0));
        let r = rewards.map_or(0.0, |r| r[i]);
        let d = discounts.map_or(1.0, |d| d[i]);
        let problem = if bad_prior || !v.is_finite() {
            format!(
                "value {v} and {} {p:?}; {} must be finite{} and values finite",
                if logits { "logits" } else { "priors" },
                if logits { "logits" } else { "priors" },
                if logits { "" } else { " and >= 0" }
            )
        } else if !r.is_finite() {
            format!("reward {r}; rewards must be finite")
        } else if !(-1.0..=1.0).contains(&d) {
            format!(
                "discount {d}; a discount must lie in [-1, 1] (0 ends the episode, -1 hands the move to the other player)"
            )
        } else {
            continue;
        };
        let (tree, leaf) = which(i);
        return Err(Error::NonFinite(format!(
            "model `{name}` returned {problem} for tree {tree} ({leaf}); nothing of this wave was stored: check the model's outputs"
        )));
    }
    Ok(())
}

/// Where a model gives no masks ([`Model::masks`] false) every row it writes must stay all legal:
/// the executors fill the rows with `true` before the call and read no mask after it, so a
/// `false` the model wrote would be ignored without a word. This makes it an error naming the
/// row's tree (`which(row)`) and the fix.
fn check_unmasked(
    name: &str,
    masks: bool,
    a: usize,
    legal: &[bool],
    which: impl Fn(usize) -> (usize, String),
) -> Result<()> {
    if masks || a == 0 {
        return Ok(());
    }
    let Some(k) = legal.iter().position(|&l| !l) else {
        return Ok(());
    };
    let (tree, leaf) = which(k / a);
    Err(Error::config(format!(
        "model `{name}` marked action {} illegal for tree {tree} ({leaf}), but its `masks()` is false, so the search would ignore the mask: return true from `Model::masks` (or leave every action legal); nothing of this wave was stored",
        k % a
    )))
}

/// The root call of L roots with the executors' checks: every row's outputs ([`check_outputs`])
/// and, for a model without masks, rows left all legal (`check_unmasked`; `out.legal` is
/// filled with `true` first). `which(row)` names the row's tree. Both executors call it.
pub fn root_checked(
    model: &mut dyn Model,
    states: &[f32],
    keys: &[u64],
    out: RootOut<'_>,
    which: impl Fn(usize) -> (usize, String),
) -> Result<()> {
    let RootOut {
        priors,
        values,
        legal,
    } = out;
    let (masks, a) = (model.masks(), model.num_actions());
    if !masks {
        legal.fill(true);
    }
    model.root(
        states,
        keys,
        RootOut {
            priors: &mut *priors,
            values: &mut *values,
            legal: &mut *legal,
        },
    )?;
    let name = model.name().to_string();
    check_outputs(&name, model.logits(), a, priors, values, None, None, &which)?;
    check_unmasked(&name, masks, a, legal, which)
}

/// One model call for L expanding leaves of one kind (`inputs`: their parents' states `[L, S]`,
/// actions `[L]` and stream keys `[L]`), with the executors' checks: `afterstates` (the leaves
/// below decision nodes of a problem with chance nodes) calls [`Model::afterstate`] and checks
/// every row's outcome distribution first ([`chance::check_distributions`]; `chance_node(row)`
/// gives its tree and the action and node the chance node follows), else [`Model::recurrent`];
/// then every row's outputs ([`check_outputs`]; `leaf(row)` names its tree and leaf) and, for a
/// model without masks, rows left all legal (`check_unmasked`). The CPU
/// executor and the GPU executor's host call both expand through it; on an error they store
/// nothing of the wave.
pub fn expand_checked(
    model: &mut dyn Model,
    afterstates: bool,
    (states, actions, keys): (&[f32], &[u32], &[u64]),
    out: StepOut<'_>,
    leaf: impl Fn(usize) -> (usize, String),
    chance_node: impl Fn(usize) -> (usize, u32, u32),
) -> Result<()> {
    let StepOut {
        next,
        rewards,
        discounts,
        priors,
        values,
        legal,
    } = out;
    let masks = model.masks();
    if !masks {
        legal.fill(true);
    }
    let step = StepOut {
        next,
        rewards: &mut *rewards,
        discounts: &mut *discounts,
        priors: &mut *priors,
        values: &mut *values,
        legal: &mut *legal,
    };
    let (name, a) = (model.name().to_string(), model.num_actions());
    if afterstates {
        model.afterstate(states, actions, keys, step)?;
        chance::check_distributions(&name, a, priors, |i| {
            let (t, action, node) = chance_node(i);
            (
                t,
                format!("the chance node after action {action} of node {node}"),
            )
        })?;
    } else {
        model.recurrent(states, actions, keys, step)?;
    }
    check_outputs(
        &name,
        model.logits(),
        a,
        priors,
        values,
        Some(rewards),
        Some(discounts),
        &leaf,
    )?;
    check_unmasked(&name, masks, a, legal, leaf)
}

/// `row` (logits, `[A]`) as probabilities over the legal actions (`legal` `[A]`): a softmax with
/// the max subtracted; illegal actions get 0.
pub fn softmax_legal(row: &mut [f32], legal: &[bool]) {
    let max = row
        .iter()
        .zip(legal)
        .filter(|(_, l)| **l)
        .map(|(x, _)| *x)
        .fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for (x, &l) in row.iter_mut().zip(legal) {
        *x = if l && max.is_finite() {
            (*x - max).exp()
        } else {
            0.0
        };
        sum += *x;
    }
    if sum > 0.0 {
        for x in row.iter_mut() {
            *x /= sum;
        }
    }
}

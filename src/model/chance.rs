//! Chance nodes: a [`StochasticModel`] plans a problem where an action leads to an afterstate and
//! chance then picks the next state among C outcomes (dice, a tile spawn, a noisy simulator), in
//! the shapes of mctx's `stochastic_muzero_policy`:
//! - [`StochasticModel::root`]: as [`Model::root`], priors `[L, A]`;
//! - [`StochasticModel::afterstate`]: for L decision leaves, the afterstates `[L, S]` of
//!   (state, action), the rewards `[L]`, the outcome distributions `[L, C]` (probabilities, or
//!   logits with [`StochasticModel::chance_logits`]) and the afterstates' values `[L]`;
//! - [`StochasticModel::outcome`]: for L chance leaves, the next states of (afterstate, outcome)
//!   with their rewards, discounts, priors `[L, A]`, values and masks, as [`Model::recurrent`].
//!
//! The search calls `afterstate` only for the leaves below a decision node and `outcome` only for
//! those below a chance node: one call of each per wave, each over its own rows (mctx computes
//! both for every leaf). The transition into an afterstate has discount 1; the search's gamma
//! applies to the outcome's transition.
//!
//! In the forest a stochastic search stores both kinds of node with `W = max(A, C)` edges each
//! ([`ChanceModel`] presents the problem so): a decision node's edges `A..W` and a chance node's
//! impossible outcomes are illegal, and a chance node's `prior` row is its outcome distribution.
//! Decision and chance nodes alternate from the root, so the depth says which a node is.
//!
//! Implementations: [`TableChanceModel`] (exact tests, the mctx cross-check),
//! [`super::StochasticMuZeroModel`] (the learned model) and
//! [`ChanceEnvModel`], a [`ChanceEnv`] (an environment with outcome distributions, such as
//! `env::game2048::Game2048`) with an evaluator; [`SampledChanceModel`] is the plain MCTS that
//! samples the next state instead, for comparison.

use super::{Model, RootOut, StepOut, softmax_legal};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// What [`StochasticModel::afterstate`] writes, for L decision leaves.
#[derive(Debug)]
pub struct AfterOut<'a> {
    /// `[L, S]` the afterstates.
    pub afterstates: &'a mut [f32],
    /// `[L]` r(s, a), from the view of the player who moved.
    pub rewards: &'a mut [f32],
    /// `[L, C]` p(o | afterstate): probabilities (or logits, see
    /// [`StochasticModel::chance_logits`]).
    pub chance: &'a mut [f32],
    /// `[L]` the afterstates' values.
    pub values: &'a mut [f32],
}

/// A batched model with chance outcomes. See the module docs.
pub trait StochasticModel: Send {
    /// A short name for records and errors.
    fn name(&self) -> &str;
    /// S: f32 values per state (and afterstate).
    fn state_size(&self) -> usize;
    /// A: actions, `0..A`.
    fn num_actions(&self) -> usize;
    /// C: chance outcomes per afterstate, `0..C`.
    fn num_outcomes(&self) -> usize;
    /// The model writes legal-action masks.
    fn masks(&self) -> bool {
        false
    }
    /// The action priors it writes are logits.
    fn logits(&self) -> bool {
        false
    }
    /// The outcome distributions it writes are logits (Stochastic MuZero's chance head), not
    /// probabilities (an environment's).
    fn chance_logits(&self) -> bool {
        false
    }
    /// Priors `[L, A]`, values and masks of L roots.
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()>;
    /// The afterstates of L decision leaves: from `states` `[L, S]` by `actions` `[L]`.
    fn afterstate(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: AfterOut<'_>,
    ) -> Result<()>;
    /// The next states of L chance leaves: from `afterstates` `[L, S]` by `outcomes` `[L]`.
    fn outcome(
        &mut self,
        afterstates: &[f32],
        outcomes: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()>;
}

/// How far a row of outcome probabilities may sum from 1.
pub const PROBABILITY_TOLERANCE: f32 = 1e-4;

/// A [`StochasticModel`] as the search's [`Model`] of `W = max(A, C)` edges per node: priors as
/// probabilities (softmaxed here where the model gives logits), `A..W` illegal at decision nodes,
/// the outcome distribution as a chance node's priors (impossible outcomes illegal), and
/// afterstates with discount 1. See the module docs.
pub struct ChanceModel {
    inner: Box<dyn StochasticModel>,
    scratch_priors: Vec<f32>,
    scratch_legal: Vec<bool>,
    scratch_chance: Vec<f32>,
}

impl ChanceModel {
    /// `inner` with its sizes checked: A, C and S at least 1.
    pub fn new(inner: Box<dyn StochasticModel>) -> Result<Self> {
        let (a, c, s) = (
            inner.num_actions(),
            inner.num_outcomes(),
            inner.state_size(),
        );
        if a == 0 || c == 0 || s == 0 {
            return Err(Error::config(format!(
                "stochastic model `{}` declares A = {a} actions, C = {c} outcomes and S = {s} state values: each must be at least 1",
                inner.name()
            )));
        }
        Ok(ChanceModel {
            inner,
            scratch_priors: Vec::new(),
            scratch_legal: Vec::new(),
            scratch_chance: Vec::new(),
        })
    }

    /// A: the decision actions.
    pub fn decision_actions(&self) -> usize {
        self.inner.num_actions()
    }

    /// W = max(A, C): edges per node of the search's forest.
    pub fn width(&self) -> usize {
        self.inner.num_actions().max(self.inner.num_outcomes())
    }

    /// Widens L rows of A-wide priors and masks (the scratch buffers) to W, as probabilities:
    /// actions `A..W` illegal.
    fn widen_priors(&self, l: usize, priors: &mut [f32], legal: &mut [bool]) {
        let (a, w) = (self.decision_actions(), self.width());
        for i in 0..l {
            let (p, m) = (
                &self.scratch_priors[i * a..(i + 1) * a],
                &self.scratch_legal[i * a..(i + 1) * a],
            );
            priors[i * w..i * w + a].copy_from_slice(p);
            priors[i * w + a..(i + 1) * w].fill(0.0);
            legal[i * w..i * w + a].copy_from_slice(m);
            legal[i * w + a..(i + 1) * w].fill(false);
            if self.inner.logits() {
                softmax_legal(&mut priors[i * w..i * w + a], m);
            }
        }
    }

    fn scratch(&mut self, l: usize) {
        let a = self.decision_actions();
        self.scratch_priors.resize(l * a, 0.0);
        self.scratch_legal.clear();
        self.scratch_legal.resize(l * a, true);
    }
}

impl Model for ChanceModel {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn state_size(&self) -> usize {
        self.inner.state_size()
    }
    fn num_actions(&self) -> usize {
        self.width()
    }
    fn num_outcomes(&self) -> usize {
        self.inner.num_outcomes()
    }
    fn masks(&self) -> bool {
        true
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        let l = out.values.len();
        self.scratch(l);
        self.inner.root(
            states,
            keys,
            RootOut {
                priors: &mut self.scratch_priors,
                values: out.values,
                legal: &mut self.scratch_legal,
            },
        )?;
        self.widen_priors(l, out.priors, out.legal);
        Ok(())
    }
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let l = actions.len();
        self.scratch(l);
        self.inner.outcome(
            states,
            actions,
            keys,
            StepOut {
                next: out.next,
                rewards: out.rewards,
                discounts: out.discounts,
                priors: &mut self.scratch_priors,
                values: out.values,
                legal: &mut self.scratch_legal,
            },
        )?;
        self.widen_priors(l, out.priors, out.legal);
        Ok(())
    }
    fn afterstate(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let (l, c, w) = (actions.len(), self.inner.num_outcomes(), self.width());
        self.scratch_chance.resize(l * c, 0.0);
        self.inner.afterstate(
            states,
            actions,
            keys,
            AfterOut {
                afterstates: out.next,
                rewards: out.rewards,
                chance: &mut self.scratch_chance,
                values: out.values,
            },
        )?;
        out.discounts.fill(1.0);
        for i in 0..l {
            let row = &mut out.priors[i * w..(i + 1) * w];
            row[..c].copy_from_slice(&self.scratch_chance[i * c..(i + 1) * c]);
            row[c..].fill(0.0);
            let legal = &mut out.legal[i * w..(i + 1) * w];
            if self.inner.chance_logits() {
                legal[..c].fill(true);
                legal[c..].fill(false);
                softmax_legal(row, legal);
            }
            for (m, &p) in legal.iter_mut().zip(row.iter()) {
                // NaN stays legal here so that the executor's check names it.
                *m = p > 0.0 || p.is_nan();
            }
        }
        Ok(())
    }
}

/// The first row of outcome distributions (`[L, W]`, W = max(A, C), the first C meaningful) that is
/// not a distribution: an entry negative or not finite, or a sum more than
/// [`PROBABILITY_TOLERANCE`] from 1. The error names the model, the tree and node (`which(row)`)
/// and the fix.
pub fn check_distributions(
    name: &str,
    w: usize,
    probs: &[f32],
    which: impl Fn(usize) -> (usize, String),
) -> Result<()> {
    for (i, row) in probs.chunks(w).enumerate() {
        let sum: f32 = row.iter().sum();
        let problem = if let Some(p) = row.iter().find(|p| !p.is_finite() || **p < 0.0) {
            format!("an outcome probability {p}")
        } else if (sum - 1.0).abs() > PROBABILITY_TOLERANCE {
            format!("outcome probabilities that sum to {sum}")
        } else {
            continue;
        };
        let (tree, node) = which(i);
        return Err(Error::NonFinite(format!(
            "stochastic model `{name}` returned {problem} for tree {tree} ({node}); probabilities must be finite, >= 0 and sum to 1 (within {PROBABILITY_TOLERANCE}); nothing of this wave was stored"
        )));
    }
    Ok(())
}

/// A finite stochastic MDP given by tables, as a [`StochasticModel`]: K states and K_after
/// afterstates, each one f32 index (S = 1). Row-major `[K, A]`, `[K_after, C]` or `[K]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableChanceModel {
    /// A: actions per state.
    pub actions: usize,
    /// C: outcomes per afterstate.
    pub outcomes: usize,
    /// `[K, A]` the afterstate's index.
    pub after: Vec<u32>,
    /// `[K, A]` the reward of the action.
    pub reward: Vec<f32>,
    /// `[K_after, C]` p(o | afterstate), or its logits where `chance_logits`.
    pub chance: Vec<f32>,
    /// `chance` holds logits (mctx's `chance_logits`), not probabilities.
    #[serde(default)]
    pub chance_logits: bool,
    /// `[K_after, C]` the next state's index.
    pub next: Vec<u32>,
    /// `[K_after, C]` the reward of the outcome.
    pub outcome_reward: Vec<f32>,
    /// `[K_after, C]` the discount of the outcome's transition (0 ends the episode).
    pub discount: Vec<f32>,
    /// `[K, A]` each state's prior logits.
    pub logits: Vec<f32>,
    /// `[K]` each state's value.
    pub value: Vec<f32>,
    /// `[K_after]` each afterstate's value.
    pub after_value: Vec<f32>,
}

impl TableChanceModel {
    /// Checks the tables' shapes and indices; the error names the table and the fix.
    pub fn validate(&self) -> Result<()> {
        let (k, a, c) = (self.value.len(), self.actions, self.outcomes);
        let ka = self.after_value.len();
        if k == 0 || a == 0 || c == 0 || ka == 0 {
            return Err(Error::config(
                "a stochastic table model needs at least one state, afterstate, action and outcome",
            ));
        }
        for (name, len, want) in [
            ("after", self.after.len(), k * a),
            ("reward", self.reward.len(), k * a),
            ("logits", self.logits.len(), k * a),
            ("chance", self.chance.len(), ka * c),
            ("next", self.next.len(), ka * c),
            ("outcome_reward", self.outcome_reward.len(), ka * c),
            ("discount", self.discount.len(), ka * c),
        ] {
            if len != want {
                return Err(Error::config(format!(
                    "table `{name}` holds {len} entries, its shape needs {want}"
                )));
            }
        }
        if let Some(i) = self.after.iter().position(|&n| n as usize >= ka) {
            return Err(Error::config(format!(
                "table `after` entry {i} is {}, but there are only {ka} afterstates",
                self.after[i]
            )));
        }
        if let Some(i) = self.next.iter().position(|&n| n as usize >= k) {
            return Err(Error::config(format!(
                "table `next` entry {i} is {}, but there are only {k} states",
                self.next[i]
            )));
        }
        Ok(())
    }

    fn row(x: f32, k: usize, what: &str) -> Result<usize> {
        if x >= 0.0 && x.fract() == 0.0 && (x as usize) < k {
            Ok(x as usize)
        } else {
            Err(Error::config(format!(
                "stochastic table model: {what} {x} is not an index in 0..{k}"
            )))
        }
    }

    fn predict(&self, s: usize, i: usize, priors: &mut [f32], values: &mut [f32]) {
        let a = self.actions;
        priors[i * a..(i + 1) * a].copy_from_slice(&self.logits[s * a..(s + 1) * a]);
        values[i] = self.value[s];
    }
}

impl StochasticModel for TableChanceModel {
    fn name(&self) -> &str {
        "chance-table"
    }
    fn state_size(&self) -> usize {
        1
    }
    fn num_actions(&self) -> usize {
        self.actions
    }
    fn num_outcomes(&self) -> usize {
        self.outcomes
    }
    fn logits(&self) -> bool {
        true
    }
    fn chance_logits(&self) -> bool {
        self.chance_logits
    }
    fn root(&mut self, states: &[f32], _keys: &[u64], out: RootOut<'_>) -> Result<()> {
        for (i, &x) in states.iter().enumerate() {
            let s = Self::row(x, self.value.len(), "root state")?;
            self.predict(s, i, out.priors, out.values);
        }
        Ok(())
    }
    fn afterstate(
        &mut self,
        states: &[f32],
        actions: &[u32],
        _keys: &[u64],
        out: AfterOut<'_>,
    ) -> Result<()> {
        let (a, c) = (self.actions, self.outcomes);
        for (i, (&x, &act)) in states.iter().zip(actions).enumerate() {
            let s = Self::row(x, self.value.len(), "state")?;
            let e = s * a + act as usize;
            let after = self.after[e] as usize;
            out.afterstates[i] = after as f32;
            out.rewards[i] = self.reward[e];
            out.chance[i * c..(i + 1) * c]
                .copy_from_slice(&self.chance[after * c..(after + 1) * c]);
            out.values[i] = self.after_value[after];
        }
        Ok(())
    }
    fn outcome(
        &mut self,
        afterstates: &[f32],
        outcomes: &[u32],
        _keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let c = self.outcomes;
        for (i, (&x, &o)) in afterstates.iter().zip(outcomes).enumerate() {
            let after = Self::row(x, self.after_value.len(), "afterstate")?;
            let e = after * c + o as usize;
            let n = self.next[e] as usize;
            out.next[i] = n as f32;
            out.rewards[i] = self.outcome_reward[e];
            out.discounts[i] = self.discount[e];
            self.predict(n, i, out.priors, out.values);
        }
        Ok(())
    }
}

pub use crate::env::ChanceEnv;

/// The evaluator's part shared by [`ChanceEnvModel`] and [`SampledChanceModel`]: observations,
/// masks, priors and values of L states.
struct Judge {
    env: std::sync::Arc<dyn ChanceEnv>,
    evaluator: Box<dyn crate::eval::Evaluator>,
    obs: Vec<f32>,
    /// `[L, A]` scratch for the afterstates' priors and masks (only their values count).
    priors: Vec<f32>,
    legal: Vec<bool>,
}

impl Judge {
    fn new(env: std::sync::Arc<dyn ChanceEnv>, evaluator: Box<dyn crate::eval::Evaluator>) -> Self {
        Judge {
            env,
            evaluator,
            obs: Vec::new(),
            priors: Vec::new(),
            legal: Vec::new(),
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
        self.obs.resize(keys.len() * self.env.obs_size(), 0.0);
        self.env.observe(states, &mut self.obs)?;
        self.env.legal_actions(states, legal)?;
        let leaves = crate::eval::Leaves {
            states,
            obs: &self.obs,
            keys,
        };
        self.evaluator.evaluate(leaves, priors, values)
    }

    /// V of L afterstates: the evaluator's value of each as a state (2048: a board).
    fn afterstate_values(
        &mut self,
        afters: &[f32],
        keys: &[u64],
        values: &mut [f32],
    ) -> Result<()> {
        let l = keys.len();
        let a = self.env.num_actions();
        let mut priors = std::mem::take(&mut self.priors);
        let mut legal = std::mem::take(&mut self.legal);
        priors.resize(l * a, 0.0);
        legal.resize(l * a, true);
        let out = self.evaluate(afters, keys, &mut priors, values, &mut legal);
        (self.priors, self.legal) = (priors, legal);
        out
    }
}

/// A [`ChanceEnv`] with an evaluator as a [`StochasticModel`]: its chance nodes are the
/// environment's outcomes with their probabilities; priors and values come from the evaluator
/// (an afterstate's value from the evaluator's value of it as a state); an outcome that ends the
/// episode has discount 0.
pub struct ChanceEnvModel {
    judge: Judge,
    terminated: Vec<bool>,
}

impl ChanceEnvModel {
    /// `env` searched with `evaluator`.
    pub fn new(
        env: std::sync::Arc<dyn ChanceEnv>,
        evaluator: Box<dyn crate::eval::Evaluator>,
    ) -> Self {
        ChanceEnvModel {
            judge: Judge::new(env, evaluator),
            terminated: Vec::new(),
        }
    }
}

impl StochasticModel for ChanceEnvModel {
    fn name(&self) -> &str {
        self.judge.env.name()
    }
    fn state_size(&self) -> usize {
        self.judge.env.state_size()
    }
    fn num_actions(&self) -> usize {
        self.judge.env.num_actions()
    }
    fn num_outcomes(&self) -> usize {
        self.judge.env.num_outcomes()
    }
    fn masks(&self) -> bool {
        true
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        self.judge
            .evaluate(states, keys, out.priors, out.values, out.legal)
    }
    fn afterstate(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: AfterOut<'_>,
    ) -> Result<()> {
        let env = &self.judge.env;
        env.afterstate(states, actions, out.afterstates, out.rewards)?;
        env.outcome_probs(out.afterstates, out.chance)?;
        self.judge
            .afterstate_values(out.afterstates, keys, out.values)
    }
    fn outcome(
        &mut self,
        afterstates: &[f32],
        outcomes: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        self.terminated.resize(outcomes.len(), false);
        self.judge
            .env
            .resolve(afterstates, outcomes, out.next, &mut self.terminated)?;
        for (d, &t) in out.discounts.iter_mut().zip(&self.terminated) {
            *d = if t { 0.0 } else { 1.0 };
        }
        out.rewards.fill(0.0);
        self.judge
            .evaluate(out.next, keys, out.priors, out.values, out.legal)
    }
}

/// The plain MCTS a chance-node search is measured against: a [`ChanceEnv`] as a deterministic
/// [`Model`] whose every expansion samples one outcome (from the leaf's key) and keeps it, so a
/// tree edge stands for the one next state it happened to draw.
pub struct SampledChanceModel {
    judge: Judge,
    afters: Vec<f32>,
    probs: Vec<f32>,
    outcomes: Vec<u32>,
    terminated: Vec<bool>,
}

impl SampledChanceModel {
    /// `env` searched with `evaluator`, outcomes sampled.
    pub fn new(
        env: std::sync::Arc<dyn ChanceEnv>,
        evaluator: Box<dyn crate::eval::Evaluator>,
    ) -> Self {
        SampledChanceModel {
            judge: Judge::new(env, evaluator),
            afters: Vec::new(),
            probs: Vec::new(),
            outcomes: Vec::new(),
            terminated: Vec::new(),
        }
    }
}

impl Model for SampledChanceModel {
    fn name(&self) -> &str {
        self.judge.env.name()
    }
    fn state_size(&self) -> usize {
        self.judge.env.state_size()
    }
    fn num_actions(&self) -> usize {
        self.judge.env.num_actions()
    }
    fn masks(&self) -> bool {
        true
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        self.judge
            .evaluate(states, keys, out.priors, out.values, out.legal)
    }
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let (l, s, c) = (
            actions.len(),
            self.judge.env.state_size(),
            self.judge.env.num_outcomes(),
        );
        let env = self.judge.env.clone();
        self.afters.resize(l * s, 0.0);
        self.probs.resize(l * c, 0.0);
        env.afterstate(states, actions, &mut self.afters, out.rewards)?;
        env.outcome_probs(&self.afters, &mut self.probs)?;
        self.outcomes.clear();
        for (i, &key) in keys.iter().enumerate() {
            let u = crate::rng::uniform(0x5341_4d50_4c45, key, 0);
            self.outcomes.push(crate::search::policy::draw_index(
                &self.probs[i * c..(i + 1) * c],
                u,
            ));
        }
        self.terminated.resize(l, false);
        env.resolve(&self.afters, &self.outcomes, out.next, &mut self.terminated)?;
        for (d, &t) in out.discounts.iter_mut().zip(&self.terminated) {
            *d = if t { 0.0 } else { 1.0 };
        }
        self.judge
            .evaluate(out.next, keys, out.priors, out.values, out.legal)
    }
}

//! [`TableModel`]: a finite MDP given by tables, as a [`Model`]. The state is one f32, the index
//! of a table row (S = 1). Small exact problems for tests, and the hashed MDPs of the cross-check
//! against mctx (`scripts/mctx-check`), which reads the same tables in JAX.

use super::{Model, RootOut, StepOut};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// K states and A actions: every array is row-major, `[K, A]` or `[K]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableModel {
    /// A: actions per state.
    pub actions: usize,
    /// `[K, A]` the next state's index.
    pub next: Vec<u32>,
    /// `[K, A]` the reward of the transition, from the view of the player who moved.
    pub reward: Vec<f32>,
    /// `[K, A]` the discount of the transition in [-1, 1].
    pub discount: Vec<f32>,
    /// `[K, A]` the prior logits of each state.
    pub logits: Vec<f32>,
    /// `[K]` each state's value.
    pub value: Vec<f32>,
    /// `[K, A]` legal actions, or empty: every action legal.
    #[serde(default)]
    pub legal: Vec<bool>,
}

impl TableModel {
    /// K: the number of states.
    pub fn states(&self) -> usize {
        self.value.len()
    }

    /// Checks the tables' shapes and entries; the error names the table and the fix.
    pub fn validate(&self) -> Result<()> {
        let (k, a) = (self.states(), self.actions);
        if a == 0 || k == 0 {
            return Err(Error::config(
                "a table model needs at least one state and one action",
            ));
        }
        for (name, len) in [
            ("next", self.next.len()),
            ("reward", self.reward.len()),
            ("discount", self.discount.len()),
            ("logits", self.logits.len()),
        ] {
            if len != k * a {
                return Err(Error::config(format!(
                    "table `{name}` holds {len} entries, [K, A] = [{k}, {a}] needs {}",
                    k * a
                )));
            }
        }
        if !self.legal.is_empty() && self.legal.len() != k * a {
            return Err(Error::config(format!(
                "table `legal` holds {} entries, [K, A] = [{k}, {a}] needs {} (or none)",
                self.legal.len(),
                k * a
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

    fn row(&self, state: f32, what: &str) -> Result<usize> {
        let k = self.states();
        if state >= 0.0 && state.fract() == 0.0 && (state as usize) < k {
            Ok(state as usize)
        } else {
            Err(Error::config(format!(
                "table model: {what} state {state} is not a state index in 0..{k}"
            )))
        }
    }

    fn predict(
        &self,
        s: usize,
        i: usize,
        priors: &mut [f32],
        values: &mut [f32],
        legal: &mut [bool],
    ) {
        let a = self.actions;
        priors[i * a..(i + 1) * a].copy_from_slice(&self.logits[s * a..(s + 1) * a]);
        values[i] = self.value[s];
        if self.legal.is_empty() {
            legal[i * a..(i + 1) * a].fill(true);
        } else {
            legal[i * a..(i + 1) * a].copy_from_slice(&self.legal[s * a..(s + 1) * a]);
        }
    }
}

impl Model for TableModel {
    fn name(&self) -> &str {
        "table"
    }
    fn state_size(&self) -> usize {
        1
    }
    fn num_actions(&self) -> usize {
        self.actions
    }
    fn masks(&self) -> bool {
        !self.legal.is_empty()
    }
    fn logits(&self) -> bool {
        true
    }
    fn root(&mut self, states: &[f32], _keys: &[u64], out: RootOut<'_>) -> Result<()> {
        for (i, &x) in states.iter().enumerate() {
            let s = self.row(x, "root")?;
            self.predict(s, i, out.priors, out.values, out.legal);
        }
        Ok(())
    }
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        _keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let a = self.actions;
        for (i, (&x, &act)) in states.iter().zip(actions).enumerate() {
            let s = self.row(x, "leaf")?;
            let e = s * a + act as usize;
            let n = self.next[e] as usize;
            out.next[i] = n as f32;
            out.rewards[i] = self.reward[e];
            out.discounts[i] = self.discount[e];
            self.predict(n, i, out.priors, out.values, out.legal);
        }
        Ok(())
    }
}

//! Leaf evaluators: one batched call returns priors pi(.|s) and a value V(s) for every leaf of every
//! tree of a simulation wave.
//!
//! `uniform` and `rollout` need no network, so plain MCTS runs without one; the candle MLP comes
//! through the same trait.

mod chains;
pub mod fused;
pub mod fused_train;
mod matrix;
pub mod mlp;
pub mod rollout;
pub mod spec;
pub mod uniform;

pub use fused_train::FusedTrainer;
pub use mlp::{Activation, Mlp, MlpShape};
pub use rollout::RolloutEvaluator;
pub use spec::{EvaluatorKind, EvaluatorSpec};
pub use uniform::UniformEvaluator;

use crate::error::Result;

/// The leaves of one wave, L of them, in the order of the output arrays.
#[derive(Clone, Copy, Debug)]
pub struct Leaves<'a> {
    /// `[L, S]` environment states (what a rollout steps from).
    pub states: &'a [f32],
    /// `[L, O]` observations (what a network sees).
    pub obs: &'a [f32],
    /// `[L]` one stream key per leaf, unique per (tree, decision, simulation): randomized
    /// evaluators draw from it so a tree's results do not depend on its batch.
    pub keys: &'a [u64],
}

impl Leaves<'_> {
    /// L: the number of leaves.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// No leaves in this wave.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
}

/// Which parts of [`Leaves`] an evaluator reads (the keys are always there). The executors gather
/// only these: the others arrive as empty slices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Inputs {
    /// The evaluator reads `states` (`[L, S]`).
    pub states: bool,
    /// The evaluator reads `obs` (`[L, O]`).
    pub obs: bool,
}

impl Inputs {
    /// Both the states and the observations.
    pub const ALL: Inputs = Inputs {
        states: true,
        obs: true,
    };
}

/// The executors' check of an evaluator's outputs, `priors` `[L, A]` and `values` `[L]`: a clear
/// error for the first row with a non-finite value or a non-finite or negative prior, naming the
/// evaluator and (by `which(row)`) the tree and leaf.
pub fn check_outputs(
    name: &str,
    priors: &[f32],
    values: &[f32],
    a: usize,
    which: impl Fn(usize) -> (usize, String),
) -> Result<()> {
    for (i, &v) in values.iter().enumerate() {
        let p = &priors[i * a..(i + 1) * a];
        if !v.is_finite() || p.iter().any(|x| !x.is_finite() || *x < 0.0) {
            let (tree, leaf) = which(i);
            return Err(crate::error::Error::NonFinite(format!(
                "evaluator `{name}` returned value {v} and priors {p:?} for tree {tree} ({leaf}); priors must be finite and >= 0 and values finite: check the network's weights and inputs"
            )));
        }
    }
    Ok(())
}

/// An evaluator's shader on the GPU executor (`shaders/evaluate.wgsl`).
#[derive(Clone, Copy, Debug)]
pub enum DeviceEvaluator<'a> {
    /// pi = 1/A, V = 0 ([`UniformEvaluator`]).
    Uniform,
    /// The two-headed MLP with this network's weights, copied to the device again whenever its
    /// generation ([`Mlp::generation`]) changes.
    Mlp(&'a Mlp),
}

/// Evaluates batches of leaves.
pub trait Evaluator: Send {
    /// A short name for records (`uniform`, `rollout`, `mlp`).
    fn name(&self) -> &str;

    /// What `evaluate` reads; by default the states and the observations.
    fn inputs(&self) -> Inputs {
        Inputs::ALL
    }

    /// The evaluator's form on the GPU executor, if it has a shader there (the default: none, so
    /// the GPU executor reads each wave's leaves back and calls [`Evaluator::evaluate`] on the
    /// host, and `Backend::Auto` prefers the CPU executor).
    fn device(&self) -> Option<DeviceEvaluator<'_>> {
        None
    }

    /// Writes `priors` (`[L, A]`, each row a distribution) and `values` (`[L]`) for `leaves`.
    /// The executor checks the outputs for non-finite numbers.
    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> Result<()>;
}

//! Leaf evaluators: one batched call returns priors pi(.|s) and a value V(s) for every leaf of every
//! tree of a simulation wave.
//!
//! `uniform` and `rollout` need no network, so plain MCTS runs without one; the candle MLP comes
//! through the same trait.

mod chains;
pub mod fused;
pub mod fused_train;
pub mod mlp;
pub mod rollout;
pub mod uniform;

pub use fused_train::FusedTrainer;
pub use mlp::{Activation, Mlp, MlpShape};
pub use rollout::RolloutEvaluator;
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
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
}

/// Which parts of [`Leaves`] an evaluator reads (the keys are always there). The executors gather
/// only these: the others arrive as empty slices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Inputs {
    pub states: bool,
    pub obs: bool,
}

impl Inputs {
    pub const ALL: Inputs = Inputs {
        states: true,
        obs: true,
    };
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
    /// a planner with `Backend::Gpu` refuses it and `Backend::Auto` runs it on the CPU).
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

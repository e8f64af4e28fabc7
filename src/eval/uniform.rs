//! Uniform priors and a value of 0: search and environment cost alone.

use super::{Evaluator, Leaves};
use crate::error::Result;

/// pi(a|s) = 1/A, V(s) = 0.
#[derive(Clone, Debug, Default)]
pub struct UniformEvaluator;

impl Evaluator for UniformEvaluator {
    fn name(&self) -> &str {
        "uniform"
    }

    fn device(&self) -> Option<super::DeviceEvaluator<'_>> {
        Some(super::DeviceEvaluator::Uniform)
    }

    fn inputs(&self) -> super::Inputs {
        super::Inputs {
            states: false,
            obs: false,
        }
    }

    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> Result<()> {
        let a = priors.len() / leaves.len().max(1);
        priors.fill(1.0 / a.max(1) as f32);
        values.fill(0.0);
        Ok(())
    }
}

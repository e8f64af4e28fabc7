//! [`StochasticMuZeroModel`]: Stochastic MuZero's learned model (Antonoglou et al., ICLR 2022) as
//! a [`StochasticModel`], five candle networks over embeddings `[L, E]`:
//! - representation `h`: observation `[L, O]` -> state embedding (`represent`);
//! - afterstate dynamics `phi`: (state, one-hot action `[L, A]`) -> afterstate embedding;
//! - afterstate prediction `psi`: afterstate -> chance logits sigma `[L, C]`, afterstate value Q;
//! - dynamics `g`: (afterstate, one-hot chance code `[L, C]`) -> next state embedding, reward;
//! - prediction `f`: state -> policy logits `[L, A]`, value.
//!
//! Each is an [`Mlp`] (two ReLU layers of h units, two heads; embeddings pass through tanh, as in
//! [`super::MuZeroModel`]). The search calls `afterstate` (phi then psi; reward 0, as the paper and
//! mctx put the reward on the chance transition) and `outcome` (g then f; the shape's discount).
//! Training (the chance encoder and its VQ codebook) is not here: the networks take weights from
//! a safetensors file ([`StochasticMuZeroModel::load`]) or a seed.

use super::chance::{AfterOut, StochasticModel};
use super::{RootOut, StepOut};
use crate::error::{Error, Result};
use crate::eval::mlp::PARAM_NAMES;
use crate::eval::{Activation, Mlp, MlpShape};
use crate::rng;
use candle_core::{Device, Tensor};
use std::path::Path;

/// The sizes of a [`StochasticMuZeroModel`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StochasticMuZeroShape {
    /// O: observation size.
    pub obs: usize,
    /// E: embedding size (the search's state size S), of states and afterstates alike.
    pub embedding: usize,
    /// h: units of every hidden layer.
    pub hidden: usize,
    /// A: actions.
    pub actions: usize,
    /// C: chance codes.
    pub outcomes: usize,
    /// The discount of every chance transition, in [-1, 1] (times the search's gamma).
    pub discount: f32,
}

/// The five networks. See the module docs.
pub struct StochasticMuZeroModel {
    shape: StochasticMuZeroShape,
    /// h: O -> (E pre-activations, unused head).
    repr: Mlp,
    /// phi: E + A -> (E pre-activations, unused head).
    after: Mlp,
    /// psi: E -> (C chance logits, afterstate value).
    chance: Mlp,
    /// g: E + C -> (E pre-activations, reward).
    dynamics: Mlp,
    /// f: E -> (A logits, value).
    prediction: Mlp,
    device: Device,
}

/// The networks' file prefixes, in the order of [`StochasticMuZeroModel::nets`].
const NETS: [&str; 5] = ["repr", "after", "chance", "dyn", "pred"];

impl StochasticMuZeroModel {
    /// Fresh networks, PyTorch's default initialization drawn from `seed`.
    pub fn new(shape: StochasticMuZeroShape, seed: u64) -> Result<Self> {
        let StochasticMuZeroShape {
            obs: o,
            embedding: e,
            hidden: h,
            actions: a,
            outcomes: c,
            discount,
        } = shape;
        if o == 0 || e == 0 || h == 0 || a == 0 || c == 0 {
            return Err(Error::config(format!(
                "Stochastic MuZero sizes must be positive: {shape:?}"
            )));
        }
        if !(-1.0..=1.0).contains(&discount) {
            return Err(Error::config(format!(
                "Stochastic MuZero discount {discount} must lie in [-1, 1]"
            )));
        }
        let net = |obs, actions, k: u64| {
            let s = MlpShape {
                obs,
                hidden: h,
                actions,
                activation: Activation::Relu,
            };
            Mlp::new(s, rng::mix64(seed ^ (0x5a17 + k)))
        };
        Ok(StochasticMuZeroModel {
            shape,
            repr: net(o, e, 0)?,
            after: net(e + a, e, 1)?,
            chance: net(e, c, 2)?,
            dynamics: net(e + c, e, 3)?,
            prediction: net(e, a, 4)?,
            device: Device::Cpu,
        })
    }

    /// The sizes.
    pub fn shape(&self) -> StochasticMuZeroShape {
        self.shape
    }

    fn nets(&self) -> [&Mlp; 5] {
        [
            &self.repr,
            &self.after,
            &self.chance,
            &self.dynamics,
            &self.prediction,
        ]
    }

    /// Writes every network's parameters to `path` (safetensors, `<net>.<PARAM_NAMES>`).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut map = std::collections::HashMap::new();
        for (prefix, net) in NETS.iter().zip(self.nets()) {
            for (name, v) in PARAM_NAMES.iter().zip(net.vars()) {
                map.insert(format!("{prefix}.{name}"), v.as_tensor().clone());
            }
        }
        candle_core::safetensors::save(&map, path)
            .map_err(|e| Error::Network(format!("saving {}: {e}", path.display())))
    }

    /// Reads the parameters [`StochasticMuZeroModel::save`] wrote; the shapes must match.
    pub fn load(&self, path: &Path) -> Result<()> {
        let map = candle_core::safetensors::load(path, &self.device)
            .map_err(|e| Error::Network(format!("loading {}: {e}", path.display())))?;
        for (prefix, net) in NETS.iter().zip(self.nets()) {
            for (name, v) in PARAM_NAMES.iter().zip(net.vars()) {
                let key = format!("{prefix}.{name}");
                let t = map.get(&key).ok_or_else(|| {
                    Error::Network(format!("{} has no tensor `{key}`", path.display()))
                })?;
                if t.dims() != v.dims() {
                    return Err(Error::Network(format!(
                        "{}: `{key}` is {:?}, this model's is {:?}",
                        path.display(),
                        t.dims(),
                        v.dims()
                    )));
                }
                v.set(t)?;
            }
            net.weights_changed();
        }
        Ok(())
    }

    /// h: observations `[L, O]` -> state embeddings `[L, E]` (the roots' states).
    pub fn represent(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let o = self.shape.obs;
        if obs.is_empty() || !obs.len().is_multiple_of(o) {
            return Err(Error::config(format!(
                "Stochastic MuZero observations hold {} values, not a multiple of O = {o}",
                obs.len()
            )));
        }
        let x = Tensor::from_slice(obs, (obs.len() / o, o), &self.device)?;
        let (pre, _) = self.repr.forward(&x)?;
        Ok(pre.tanh()?.flatten_all()?.to_vec1()?)
    }

    /// `[L, E]` embeddings as a tensor, their length checked.
    fn embeddings(&self, states: &[f32], l: usize, what: &str) -> Result<Tensor> {
        let e = self.shape.embedding;
        if states.len() != l * e {
            return Err(Error::config(format!(
                "Stochastic MuZero {what}: {} values for {l} rows of E = {e}",
                states.len()
            )));
        }
        Ok(Tensor::from_slice(states, (l, e), &self.device)?)
    }

    /// `[L, n]` one-hot rows of `codes` (each below `n`, else an error naming `what`).
    fn one_hot(&self, codes: &[u32], n: usize, what: &str) -> Result<Tensor> {
        if let Some(i) = codes.iter().position(|&k| k as usize >= n) {
            return Err(Error::config(format!(
                "Stochastic MuZero {what} {} at row {i} is not below {n}",
                codes[i]
            )));
        }
        let mut x = vec![0.0f32; codes.len() * n];
        for (i, &k) in codes.iter().enumerate() {
            x[i * n + k as usize] = 1.0;
        }
        Ok(Tensor::from_vec(x, (codes.len(), n), &self.device)?)
    }

    /// f on `[L, E]` states: logits and values written to `priors`, `values`.
    fn predict(&self, s: &Tensor, priors: &mut [f32], values: &mut [f32]) -> Result<()> {
        let (logits, v) = self.prediction.forward(s)?;
        priors.copy_from_slice(&logits.flatten_all()?.to_vec1::<f32>()?);
        values.copy_from_slice(&v.to_vec1::<f32>()?);
        Ok(())
    }
}

impl StochasticModel for StochasticMuZeroModel {
    fn name(&self) -> &str {
        "stochastic-muzero"
    }
    fn state_size(&self) -> usize {
        self.shape.embedding
    }
    fn num_actions(&self) -> usize {
        self.shape.actions
    }
    fn num_outcomes(&self) -> usize {
        self.shape.outcomes
    }
    fn logits(&self) -> bool {
        true
    }
    fn chance_logits(&self) -> bool {
        true
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        let s = self.embeddings(states, keys.len(), "root states")?;
        self.predict(&s, out.priors, out.values)?;
        out.legal.fill(true);
        Ok(())
    }
    fn afterstate(
        &mut self,
        states: &[f32],
        actions: &[u32],
        _keys: &[u64],
        out: AfterOut<'_>,
    ) -> Result<()> {
        let l = actions.len();
        let s = self.embeddings(states, l, "states")?;
        let x = Tensor::cat(
            &[&s, &self.one_hot(actions, self.shape.actions, "action")?],
            1,
        )?;
        let after = self.after.forward(&x)?.0.tanh()?;
        out.afterstates
            .copy_from_slice(&after.flatten_all()?.to_vec1::<f32>()?);
        let (sigma, q) = self.chance.forward(&after)?;
        out.chance
            .copy_from_slice(&sigma.flatten_all()?.to_vec1::<f32>()?);
        out.values.copy_from_slice(&q.to_vec1::<f32>()?);
        out.rewards.fill(0.0);
        Ok(())
    }
    fn outcome(
        &mut self,
        afterstates: &[f32],
        outcomes: &[u32],
        _keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let l = outcomes.len();
        let a = self.embeddings(afterstates, l, "afterstates")?;
        let code = self.one_hot(outcomes, self.shape.outcomes, "chance code")?;
        let (pre, reward) = self.dynamics.forward(&Tensor::cat(&[&a, &code], 1)?)?;
        let next = pre.tanh()?;
        out.next
            .copy_from_slice(&next.flatten_all()?.to_vec1::<f32>()?);
        out.rewards.copy_from_slice(&reward.to_vec1::<f32>()?);
        self.predict(&next, out.priors, out.values)?;
        out.discounts.fill(self.shape.discount);
        out.legal.fill(true);
        Ok(())
    }
}

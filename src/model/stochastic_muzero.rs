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
//!
//! Training ([`StochasticMuZeroModel::loss`], [`StochasticMuZeroTrainer`]) is the paper's K-step
//! unroll with its chance encoder `e`: observation `o_{t+1}` -> code logits `[C]`, the code
//! `c_t = onehot(argmax e(o_{t+1}))` passed straight through (`c = onehot + softmax - sg(softmax)`,
//! the paper's VQ-VAE with a fixed one-hot codebook). Per step: value `(v - z)^2`, policy
//! cross-entropy, afterstate value `(Q - z)^2`, reward `(r - u)^2`, the chance head's
//! cross-entropy against `sg(c_t)`, and the commitment `||c_t - softmax(e)||^2` (weight beta).

use super::chance::{AfterOut, StochasticModel};
use super::muzero::{adam, check_unroll, one_hot};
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
    /// e: O -> (C code logits, unused head), the chance encoder (training only).
    encoder: Mlp,
    device: Device,
}

/// A minibatch of M unrolls of K steps with the observations after every step (what the chance
/// encoder reads).
#[derive(Clone, Debug, Default)]
pub struct ChanceUnroll {
    /// K: steps unrolled.
    pub steps: usize,
    /// `[M, K + 1, O]` the observations o_t .. o_{t+K}.
    pub obs: Vec<f32>,
    /// `[M, K]` the actions taken.
    pub actions: Vec<u32>,
    /// `[M, K]` the rewards received.
    pub rewards: Vec<f32>,
    /// `[M, K + 1]` the value targets (also the afterstates' before each action).
    pub values: Vec<f32>,
    /// `[M, K + 1, A]` the policy targets.
    pub policies: Vec<f32>,
}

/// The parts of [`StochasticMuZeroModel::loss`] (means over the minibatch, summed over steps).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChanceLoss {
    /// Squared value error.
    pub value: f32,
    /// Policy cross-entropy.
    pub policy: f32,
    /// Squared afterstate-value error.
    pub afterstate: f32,
    /// Squared reward error.
    pub reward: f32,
    /// The chance head's cross-entropy against the encoder's codes.
    pub chance: f32,
    /// The encoder's commitment to its codes.
    pub commitment: f32,
}

/// The networks' file prefixes, in the order of [`StochasticMuZeroModel::nets`].
const NETS: [&str; 6] = ["repr", "after", "chance", "dyn", "pred", "enc"];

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
            encoder: net(o, c, 5)?,
            device: Device::Cpu,
        })
    }

    /// The sizes.
    pub fn shape(&self) -> StochasticMuZeroShape {
        self.shape
    }

    fn nets(&self) -> [&Mlp; 6] {
        [
            &self.repr,
            &self.after,
            &self.chance,
            &self.dynamics,
            &self.prediction,
            &self.encoder,
        ]
    }

    /// Every parameter (each network's in [`PARAM_NAMES`] order).
    pub fn vars(&self) -> Vec<candle_core::Var> {
        self.nets()
            .iter()
            .flat_map(|n| n.vars().iter().cloned())
            .collect()
    }

    /// The chance encoder's code distribution `softmax(e(o))` `[L, C]` for observations `[L, O]`:
    /// which outcome it reads in each.
    pub fn encode(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let o = self.shape.obs;
        let x = Tensor::from_slice(obs, (obs.len() / o.max(1), o), &self.device)?;
        let p = candle_nn::ops::softmax(&self.encoder.forward(&x)?.0, candle_core::D::Minus1)?;
        Ok(p.flatten_all()?.to_vec1()?)
    }

    /// The unroll loss of `batch` (see the module docs) with commitment weight `beta`:
    /// differentiable total, and its parts.
    pub fn loss(&self, batch: &ChanceUnroll, beta: f32) -> Result<(Tensor, ChanceLoss)> {
        use candle_core::{D, DType};
        let StochasticMuZeroShape {
            obs: o,
            actions: a,
            outcomes: c,
            ..
        } = self.shape;
        let k = batch.steps;
        let m = batch.values.len() / (k + 1);
        check_unroll(
            m,
            k,
            &[
                ("unroll observations", m * (k + 1) * o, batch.obs.len()),
                ("unroll actions", m * k, batch.actions.len()),
                ("unroll rewards", m * k, batch.rewards.len()),
                ("unroll values", m * (k + 1), batch.values.len()),
                ("unroll policies", m * (k + 1) * a, batch.policies.len()),
            ],
        )?;
        let dev = &self.device;
        let obs = Tensor::from_slice(&batch.obs, (m, k + 1, o), dev)?;
        let values = Tensor::from_slice(&batch.values, (m, k + 1), dev)?;
        let policies = Tensor::from_slice(&batch.policies, (m, k + 1, a), dev)?;
        let at =
            |x: &Tensor, step: usize| -> Result<Tensor> { Ok(x.narrow(1, step, 1)?.squeeze(1)?) };
        let mut s = self.repr.forward(&at(&obs, 0)?)?.0.tanh()?;
        let mut total = Tensor::zeros((), DType::F32, dev)?;
        let mut parts = ChanceLoss::default();
        let add = |t: &mut Tensor, x: Tensor, part: &mut f32| -> Result<()> {
            *part += x.to_scalar::<f32>()?;
            *t = (&*t + x)?;
            Ok(())
        };
        for step in 0..=k {
            let (logits, v) = self.prediction.forward(&s)?;
            let z = at(&values, step)?;
            add(&mut total, (v - &z)?.sqr()?.mean_all()?, &mut parts.value)?;
            let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
            let lp = (at(&policies, step)? * logp)?.sum(1)?.neg()?.mean_all()?;
            add(&mut total, lp, &mut parts.policy)?;
            if step == k {
                break;
            }
            let acts: Vec<u32> = (0..m).map(|i| batch.actions[i * k + step]).collect();
            let x = Tensor::cat(
                &[
                    &s,
                    &one_hot(&acts, a, "Stochastic MuZero action", "A", dev)?,
                ],
                1,
            )?;
            let after = self.after.forward(&x)?.0.tanh()?;
            let (sigma, q) = self.chance.forward(&after)?;
            add(
                &mut total,
                (q - &z)?.sqr()?.mean_all()?,
                &mut parts.afterstate,
            )?;
            // The encoder's code of what happened: one-hot, passed straight through.
            let probs =
                candle_nn::ops::softmax(&self.encoder.forward(&at(&obs, step + 1)?)?.0, D::Minus1)?;
            let picks: Vec<u32> = probs.argmax(D::Minus1)?.to_vec1()?;
            let hard = one_hot(&picks, c, "Stochastic MuZero code", "C", dev)?;
            let code = ((&hard - &probs)?.detach() + &probs)?;
            let commit = (&hard - &probs)?.sqr()?.sum(1)?.mean_all()?;
            add(
                &mut total,
                (commit * f64::from(beta))?,
                &mut parts.commitment,
            )?;
            let logq = candle_nn::ops::log_softmax(&sigma, D::Minus1)?;
            add(
                &mut total,
                (&hard * logq)?.sum(1)?.neg()?.mean_all()?,
                &mut parts.chance,
            )?;
            let (pre, r) = self.dynamics.forward(&Tensor::cat(&[&after, &code], 1)?)?;
            let u: Vec<f32> = (0..m).map(|i| batch.rewards[i * k + step]).collect();
            add(
                &mut total,
                (r - Tensor::from_vec(u, m, dev)?)?.sqr()?.mean_all()?,
                &mut parts.reward,
            )?;
            s = pre.tanh()?;
        }
        let p = parts;
        if ![
            p.value,
            p.policy,
            p.afterstate,
            p.reward,
            p.chance,
            p.commitment,
        ]
        .iter()
        .all(|x| x.is_finite())
        {
            return Err(Error::NonFinite(format!(
                "Stochastic MuZero loss is not finite ({parts:?}): lower the learning rate or check the targets"
            )));
        }
        Ok((total, parts))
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
            &[
                &s,
                &one_hot(
                    actions,
                    self.shape.actions,
                    "Stochastic MuZero action",
                    "A",
                    &self.device,
                )?,
            ],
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
        let code = one_hot(
            outcomes,
            self.shape.outcomes,
            "Stochastic MuZero chance code",
            "C",
            &self.device,
        )?;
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

/// Adam steps on [`StochasticMuZeroModel::loss`].
pub struct StochasticMuZeroTrainer {
    opt: candle_nn::AdamW,
    beta: f32,
}

impl StochasticMuZeroTrainer {
    /// An optimizer over every network of `model` (the encoder included) with learning rate `lr`
    /// (no weight decay) and commitment weight `beta`.
    pub fn new(model: &StochasticMuZeroModel, lr: f64, beta: f32) -> Result<Self> {
        Ok(StochasticMuZeroTrainer {
            opt: adam(model.vars(), lr)?,
            beta,
        })
    }

    /// One step on `batch`; returns the loss's parts before the step (an error, and no step,
    /// where it is not finite).
    pub fn step(
        &mut self,
        model: &StochasticMuZeroModel,
        batch: &ChanceUnroll,
    ) -> Result<ChanceLoss> {
        use candle_nn::Optimizer;
        let (total, parts) = model.loss(batch, self.beta)?;
        self.opt.backward_step(&total)?;
        for net in model.nets() {
            net.weights_changed();
        }
        Ok(parts)
    }
}

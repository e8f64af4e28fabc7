//! [`MuZeroModel`]: a learned model of three candle networks (Schrittwieser et al., 2020), the
//! functions a MuZero search runs on embeddings instead of environment states:
//! - representation `h`: observation `[L, O]` -> embedding `[L, E]` (`MuZeroModel::represent`);
//! - dynamics `g`: (embedding `[L, E]`, one-hot action `[L, A]`) -> next embedding `[L, E]`,
//!   reward `[L]`;
//! - prediction `f`: embedding `[L, E]` -> policy logits `[L, A]`, value `[L]`.
//!
//! Each network is two ReLU layers of h units; embeddings pass through tanh (bounded, as MuZero
//! scales its hidden states). As a [`Model`], `root` is `f` on the roots' embeddings and
//! `recurrent` is `g` then `f`, one batched call per wave; its discount is the shape's constant (1,
//! gamma, or -1 for a two-player game).
//!
//! Training is MuZero's K-step unroll ([`MuZeroModel::loss`]): from `h(o_t)`, predict the policy
//! and value targets at every step and the rewards along the taken actions; [`MuZeroTrainer`]
//! takes Adam steps on it.

use super::{Model, RootOut, StepOut};
use crate::error::{Error, Result};
use crate::rng;
use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::Optimizer;
use std::path::Path;

/// The sizes of a [`MuZeroModel`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MuZeroShape {
    /// O: observation size (the representation's input).
    pub obs: usize,
    /// E: embedding size (the search's state size S).
    pub embedding: usize,
    /// h: units of every hidden layer.
    pub hidden: usize,
    /// A: actions.
    pub actions: usize,
    /// The discount of every transition the model makes, in [-1, 1] (times the search's gamma).
    pub discount: f32,
}

/// The layers, in the order of the parameters: `[out, in]` weights and `[out]` biases.
const LAYERS: [&str; 10] = [
    "repr.l1",
    "repr.l2",
    "dyn.l1",
    "dyn.l2",
    "dyn.state",
    "dyn.reward",
    "pred.l1",
    "pred.l2",
    "pred.policy",
    "pred.value",
];

/// The three networks. See the module docs.
pub struct MuZeroModel {
    shape: MuZeroShape,
    /// `[w, b]` per layer of [`LAYERS`].
    vars: Vec<Var>,
    device: Device,
}

/// The parts of the unroll loss (means over the minibatch, summed over the K + 1 steps).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MuZeroLoss {
    /// Squared value error.
    pub value: f32,
    /// Squared reward error.
    pub reward: f32,
    /// Policy cross-entropy.
    pub policy: f32,
}

/// A minibatch of M unrolls of K steps.
#[derive(Clone, Debug, Default)]
pub struct Unroll {
    /// K: steps unrolled.
    pub steps: usize,
    /// `[M, O]` the first observation.
    pub obs: Vec<f32>,
    /// `[M, K]` the actions taken.
    pub actions: Vec<u32>,
    /// `[M, K]` the rewards received.
    pub rewards: Vec<f32>,
    /// `[M, K + 1]` the value targets.
    pub values: Vec<f32>,
    /// `[M, K + 1, A]` the policy targets.
    pub policies: Vec<f32>,
}

impl MuZeroModel {
    /// Fresh networks, PyTorch's default initialization drawn from `seed`.
    pub fn new(shape: MuZeroShape, seed: u64) -> Result<Self> {
        let MuZeroShape {
            obs: o,
            embedding: e,
            hidden: h,
            actions: a,
            discount,
        } = shape;
        if o == 0 || e == 0 || h == 0 || a == 0 {
            return Err(Error::config(format!(
                "MuZero sizes must be positive: {shape:?}"
            )));
        }
        if !(-1.0..=1.0).contains(&discount) {
            return Err(Error::config(format!(
                "MuZero discount {discount} must lie in [-1, 1]"
            )));
        }
        let dims = [
            (h, o),
            (e, h),
            (h, e + a),
            (h, h),
            (e, h),
            (1, h),
            (h, e),
            (h, h),
            (a, h),
            (1, h),
        ];
        let device = Device::Cpu;
        let mut vars = Vec::with_capacity(2 * dims.len());
        for (i, &(out, inp)) in dims.iter().enumerate() {
            let bound = 1.0 / (inp as f32).sqrt();
            let draw = |part: u64, n: usize| -> Vec<f32> {
                (0..n)
                    .map(|k| rng::uniform_in(seed, 2 * i as u64 + part, k as u64, -bound, bound))
                    .collect()
            };
            let w = Tensor::from_vec(draw(0, out * inp), (out, inp), &device)?;
            let b = Tensor::from_vec(draw(1, out), out, &device)?;
            vars.push(Var::from_tensor(&w)?);
            vars.push(Var::from_tensor(&b)?);
        }
        Ok(MuZeroModel {
            shape,
            vars,
            device,
        })
    }

    /// The sizes.
    pub fn shape(&self) -> MuZeroShape {
        self.shape
    }

    /// Every parameter (weights and biases of each layer, in order).
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    fn dense(&self, layer: usize, x: &Tensor) -> Result<Tensor> {
        let (w, b) = (&self.vars[2 * layer], &self.vars[2 * layer + 1]);
        Ok(x.matmul(&w.t()?)?.broadcast_add(b)?)
    }

    /// h: observations `[L, O]` -> embeddings `[L, E]`.
    pub fn represent_tensor(&self, obs: &Tensor) -> Result<Tensor> {
        let x = self.dense(0, obs)?.relu()?;
        Ok(self.dense(1, &x)?.tanh()?)
    }

    /// g: embeddings `[L, E]` and one-hot actions `[L, A]` -> next embeddings `[L, E]`, rewards
    /// `[L]`.
    pub fn dynamics_tensor(&self, s: &Tensor, onehot: &Tensor) -> Result<(Tensor, Tensor)> {
        let x = Tensor::cat(&[s, onehot], 1)?;
        let x = self.dense(2, &x)?.relu()?;
        let x = self.dense(3, &x)?.relu()?;
        let next = self.dense(4, &x)?.tanh()?;
        let reward = self.dense(5, &x)?.squeeze(1)?;
        Ok((next, reward))
    }

    /// f: embeddings `[L, E]` -> policy logits `[L, A]`, values `[L]`.
    pub fn predict_tensor(&self, s: &Tensor) -> Result<(Tensor, Tensor)> {
        let x = self.dense(6, s)?.relu()?;
        let x = self.dense(7, &x)?.relu()?;
        let logits = self.dense(8, &x)?;
        let value = self.dense(9, &x)?.squeeze(1)?;
        Ok((logits, value))
    }

    /// The roots' embeddings `[L, E]` of observations `[L, O]` (what to give `Planner::plan`).
    pub fn represent(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let o = self.shape.obs;
        if obs.is_empty() || !obs.len().is_multiple_of(o) {
            return Err(Error::Shape {
                what: "MuZero observations",
                shape: format!("[L, O] with O = {o}"),
                expected: obs.len().div_ceil(o).max(1) * o,
                got: obs.len(),
            });
        }
        let x = Tensor::from_slice(obs, (obs.len() / o, o), &self.device)?;
        Ok(self.represent_tensor(&x)?.flatten_all()?.to_vec1::<f32>()?)
    }

    fn onehot(&self, actions: &[u32]) -> Result<Tensor> {
        let a = self.shape.actions;
        let mut x = vec![0.0f32; actions.len() * a];
        for (i, &k) in actions.iter().enumerate() {
            if k as usize >= a {
                return Err(Error::config(format!(
                    "MuZero action {k} at row {i} is not below A = {a}"
                )));
            }
            x[i * a + k as usize] = 1.0;
        }
        Ok(Tensor::from_vec(x, (actions.len(), a), &self.device)?)
    }

    /// The unroll loss (summed over the K + 1 predictions and K rewards, each a mean over the
    /// minibatch): differentiable total, and its parts.
    pub fn loss(&self, batch: &Unroll) -> Result<(Tensor, MuZeroLoss)> {
        let MuZeroShape {
            obs: o, actions: a, ..
        } = self.shape;
        let k = batch.steps;
        let m = batch.values.len() / (k + 1);
        let bad = |what: &'static str, expected: usize, got: usize| Error::Shape {
            what,
            shape: format!("M = {m} unrolls of K = {k} steps"),
            expected,
            got,
        };
        for (what, expected, got) in [
            ("unroll observations", m * o, batch.obs.len()),
            ("unroll actions", m * k, batch.actions.len()),
            ("unroll rewards", m * k, batch.rewards.len()),
            ("unroll values", m * (k + 1), batch.values.len()),
            ("unroll policies", m * (k + 1) * a, batch.policies.len()),
        ] {
            if m == 0 || expected != got {
                return Err(bad(what, expected, got));
            }
        }
        let dev = &self.device;
        let obs = Tensor::from_slice(&batch.obs, (m, o), dev)?;
        let values = Tensor::from_slice(&batch.values, (m, k + 1), dev)?;
        let policies = Tensor::from_slice(&batch.policies, (m, k + 1, a), dev)?;
        let mut s = self.represent_tensor(&obs)?;
        let mut total = Tensor::zeros((), DType::F32, dev)?;
        let mut parts = MuZeroLoss {
            value: 0.0,
            reward: 0.0,
            policy: 0.0,
        };
        for step in 0..=k {
            let (logits, v) = self.predict_tensor(&s)?;
            let vt = values.narrow(1, step, 1)?.squeeze(1)?;
            let lv = (v - vt)?.sqr()?.mean_all()?;
            let pt = policies.narrow(1, step, 1)?.squeeze(1)?;
            let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
            let lp = (pt * logp)?.sum(1)?.neg()?.mean_all()?;
            parts.value += lv.to_scalar::<f32>()?;
            parts.policy += lp.to_scalar::<f32>()?;
            total = ((total + lv)? + lp)?;
            if step < k {
                let acts: Vec<u32> = (0..m).map(|i| batch.actions[i * k + step]).collect();
                let (next, r) = self.dynamics_tensor(&s, &self.onehot(&acts)?)?;
                let rt: Vec<f32> = (0..m).map(|i| batch.rewards[i * k + step]).collect();
                let rt = Tensor::from_vec(rt, m, dev)?;
                let lr = (r - rt)?.sqr()?.mean_all()?;
                parts.reward += lr.to_scalar::<f32>()?;
                total = (total + lr)?;
                s = next;
            }
        }
        if !(parts.value.is_finite() && parts.policy.is_finite() && parts.reward.is_finite()) {
            return Err(Error::NonFinite(format!(
                "MuZero loss is not finite ({parts:?}): lower the learning rate or check the targets"
            )));
        }
        Ok((total, parts))
    }

    /// Writes every parameter to a safetensors file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut map = std::collections::HashMap::new();
        for (i, v) in self.vars.iter().enumerate() {
            let name = format!("{}.{}", LAYERS[i / 2], ["weight", "bias"][i % 2]);
            map.insert(name, v.as_tensor().clone());
        }
        candle_core::safetensors::save(&map, path)
            .map_err(|e| Error::Network(format!("{}: {e}", path.display())))
    }

    /// Reads every parameter from a file [`MuZeroModel::save`] wrote for the same shape.
    pub fn load(&self, path: &Path) -> Result<()> {
        let st = candle_core::safetensors::load(path, &self.device)
            .map_err(|e| Error::Network(format!("{}: {e}", path.display())))?;
        for (i, v) in self.vars.iter().enumerate() {
            let name = format!("{}.{}", LAYERS[i / 2], ["weight", "bias"][i % 2]);
            let t = st
                .get(&name)
                .ok_or_else(|| Error::Network(format!("{}: no `{name}`", path.display())))?;
            if t.dims() != v.dims() {
                return Err(Error::Network(format!(
                    "{}: `{name}` is {:?}, this model's is {:?} (another shape)",
                    path.display(),
                    t.dims(),
                    v.dims()
                )));
            }
            v.set(t)?;
        }
        Ok(())
    }

    fn check_states(&self, states: &[f32], rows: usize) -> Result<Tensor> {
        let e = self.shape.embedding;
        if states.len() != rows * e {
            return Err(Error::Shape {
                what: "MuZero embeddings",
                shape: format!("[L, E] = [{rows}, {e}]"),
                expected: rows * e,
                got: states.len(),
            });
        }
        Ok(Tensor::from_slice(states, (rows, e), &self.device)?)
    }
}

impl Model for MuZeroModel {
    fn name(&self) -> &str {
        "muzero"
    }
    fn state_size(&self) -> usize {
        self.shape.embedding
    }
    fn num_actions(&self) -> usize {
        self.shape.actions
    }
    fn logits(&self) -> bool {
        true
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        let s = self.check_states(states, keys.len())?;
        let (logits, value) = self.predict_tensor(&s)?;
        out.priors
            .copy_from_slice(&logits.flatten_all()?.to_vec1::<f32>()?);
        out.values.copy_from_slice(&value.to_vec1::<f32>()?);
        out.legal.fill(true);
        Ok(())
    }
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        _keys: &[u64],
        out: StepOut<'_>,
    ) -> Result<()> {
        let s = self.check_states(states, actions.len())?;
        let (next, reward) = self.dynamics_tensor(&s, &self.onehot(actions)?)?;
        let (logits, value) = self.predict_tensor(&next)?;
        out.next
            .copy_from_slice(&next.flatten_all()?.to_vec1::<f32>()?);
        out.rewards.copy_from_slice(&reward.to_vec1::<f32>()?);
        out.discounts.fill(self.shape.discount);
        out.priors
            .copy_from_slice(&logits.flatten_all()?.to_vec1::<f32>()?);
        out.values.copy_from_slice(&value.to_vec1::<f32>()?);
        out.legal.fill(true);
        Ok(())
    }
}

/// Adam steps on [`MuZeroModel::loss`].
pub struct MuZeroTrainer {
    opt: candle_nn::AdamW,
}

impl MuZeroTrainer {
    /// An optimizer over `model`'s parameters with learning rate `lr` (no weight decay).
    pub fn new(model: &MuZeroModel, lr: f64) -> Result<Self> {
        let params = candle_nn::ParamsAdamW {
            lr,
            weight_decay: 0.0,
            ..Default::default()
        };
        Ok(MuZeroTrainer {
            opt: candle_nn::AdamW::new(model.vars().to_vec(), params)?,
        })
    }

    /// One step on `batch`; returns the loss's parts before the step (an error, and no step,
    /// where it is not finite).
    pub fn step(&mut self, model: &MuZeroModel, batch: &Unroll) -> Result<MuZeroLoss> {
        let (total, parts) = model.loss(batch)?;
        self.opt.backward_step(&total)?;
        Ok(parts)
    }
}

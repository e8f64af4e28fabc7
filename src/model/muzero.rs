//! [`MuZeroModel`]: a learned model of three candle networks (Schrittwieser et al., 2020), the
//! functions a MuZero search runs on embeddings instead of environment states:
//! - representation `h`: observation `[L, O]` -> embedding `[L, E]` (`MuZeroModel::represent`);
//! - dynamics `g`: (embedding `[L, E]`, one-hot action `[L, A]`) -> next embedding `[L, E]`,
//!   reward `[L]`;
//! - prediction `f`: embedding `[L, E]` -> policy logits `[L, A]`, value `[L]`.
//!
//! Each network is two ReLU layers of h units (h is one); embeddings pass through tanh (bounded,
//! as MuZero scales its hidden states). g and f are two-headed [`Mlp`]s (g's heads: the E
//! embedding pre-activations and the reward; f's: the A logits and the value), so a search runs
//! them with the MLP evaluator's fused forward ([`FusedForward`]), and training differentiates
//! the same networks with candle. As a [`Model`], `root` is `f` on the roots' embeddings and
//! `recurrent` is `g` then `f`, one batched call per wave; its discount is the shape's constant
//! (1, gamma, or -1 for a two-player game).
//!
//! Training is MuZero's K-step unroll ([`MuZeroModel::loss`]): from `h(o_t)`, predict the policy
//! and value targets at every step and the rewards along the taken actions; [`MuZeroTrainer`]
//! takes Adam steps on it.

use super::{Model, RootOut, StepOut};
use crate::error::{Error, Result};
use crate::eval::fused::FusedForward;
use crate::eval::mlp::PARAM_NAMES;
use crate::eval::{Activation, Mlp, MlpShape};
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

/// The representation's two layers, `[out, in]` weights and `[out]` biases, by name.
const REPR: [&str; 4] = [
    "repr.l1.weight",
    "repr.l1.bias",
    "repr.l2.weight",
    "repr.l2.bias",
];

/// The three networks. See the module docs.
pub struct MuZeroModel {
    shape: MuZeroShape,
    /// h: `[h, O] [h] [E, h] [E]`.
    repr: Vec<Var>,
    /// g: `[E + A]` -> h -> h -> (E pre-activations, reward).
    dynamics: Mlp,
    /// f: `[E]` -> h -> h -> (A logits, value).
    prediction: Mlp,
    device: Device,
    /// The fused forwards of g and f, packed on first use and again when the weights change.
    fused: Option<(FusedForward, FusedForward)>,
    /// `[L, E + A]` g's input (the parent's embedding and the action one-hot), kept between waves.
    input: Vec<f32>,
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
        let device = Device::Cpu;
        let mut repr = Vec::with_capacity(4);
        for (i, &(out, inp)) in [(h, o), (e, h)].iter().enumerate() {
            let bound = 1.0 / (inp as f32).sqrt();
            let draw = |part: u64, n: usize| -> Vec<f32> {
                (0..n)
                    .map(|k| rng::uniform_in(seed, 2 * i as u64 + part, k as u64, -bound, bound))
                    .collect()
            };
            let w = Tensor::from_vec(draw(0, out * inp), (out, inp), &device)?;
            let b = Tensor::from_vec(draw(1, out), out, &device)?;
            repr.push(Var::from_tensor(&w)?);
            repr.push(Var::from_tensor(&b)?);
        }
        let net = |obs, actions| MlpShape {
            obs,
            hidden: h,
            actions,
            activation: Activation::Relu,
        };
        Ok(MuZeroModel {
            shape,
            repr,
            dynamics: Mlp::new(net(e + a, e), rng::mix64(seed ^ 0xd1))?,
            prediction: Mlp::new(net(e, a), rng::mix64(seed ^ 0xf2))?,
            device,
            fused: None,
            input: Vec::new(),
        })
    }

    /// The sizes.
    pub fn shape(&self) -> MuZeroShape {
        self.shape
    }

    /// Every parameter: h's four, then g's and f's (each in [`PARAM_NAMES`] order).
    pub fn vars(&self) -> Vec<Var> {
        let mut v = self.repr.clone();
        v.extend(self.dynamics.vars().iter().cloned());
        v.extend(self.prediction.vars().iter().cloned());
        v
    }

    /// Tells the fused forwards that the parameters changed (after an optimizer step or a load).
    pub fn weights_changed(&self) {
        self.dynamics.weights_changed();
        self.prediction.weights_changed();
    }

    /// Every parameter with its file name (`repr.*`, `dyn.<PARAM_NAMES>`, `pred.<PARAM_NAMES>`).
    fn named(&self) -> Vec<(String, Var)> {
        let mut out: Vec<(String, Var)> = REPR
            .iter()
            .map(|n| n.to_string())
            .zip(self.repr.iter().cloned())
            .collect();
        for (prefix, net) in [("dyn", &self.dynamics), ("pred", &self.prediction)] {
            for (name, v) in PARAM_NAMES.iter().zip(net.vars()) {
                out.push((format!("{prefix}.{name}"), v.clone()));
            }
        }
        out
    }

    /// h: observations `[L, O]` -> embeddings `[L, E]`.
    pub fn represent_tensor(&self, obs: &Tensor) -> Result<Tensor> {
        let r = &self.repr;
        let x = obs.matmul(&r[0].t()?)?.broadcast_add(&r[1])?.relu()?;
        Ok(x.matmul(&r[2].t()?)?.broadcast_add(&r[3])?.tanh()?)
    }

    /// g: embeddings `[L, E]` and one-hot actions `[L, A]` -> next embeddings `[L, E]`, rewards
    /// `[L]` (differentiable).
    pub fn dynamics_tensor(&self, s: &Tensor, onehot: &Tensor) -> Result<(Tensor, Tensor)> {
        let (pre, reward) = self.dynamics.forward(&Tensor::cat(&[s, onehot], 1)?)?;
        Ok((pre.tanh()?, reward))
    }

    /// f: embeddings `[L, E]` -> policy logits `[L, A]`, values `[L]` (differentiable).
    pub fn predict_tensor(&self, s: &Tensor) -> Result<(Tensor, Tensor)> {
        self.prediction.forward(s)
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

    /// The unroll loss (summed over the K + 1 predictions and K rewards, each a mean over the
    /// minibatch): differentiable total, and its parts.
    pub fn loss(&self, batch: &Unroll) -> Result<(Tensor, MuZeroLoss)> {
        let MuZeroShape {
            obs: o, actions: a, ..
        } = self.shape;
        let k = batch.steps;
        let m = batch.values.len() / (k + 1);
        check_unroll(
            m,
            k,
            &[
                ("unroll observations", m * o, batch.obs.len()),
                ("unroll actions", m * k, batch.actions.len()),
                ("unroll rewards", m * k, batch.rewards.len()),
                ("unroll values", m * (k + 1), batch.values.len()),
                ("unroll policies", m * (k + 1) * a, batch.policies.len()),
            ],
        )?;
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
                let (next, r) =
                    self.dynamics_tensor(&s, &one_hot(&acts, a, "MuZero action", "A", dev)?)?;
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
        let map: std::collections::HashMap<String, Tensor> = self
            .named()
            .into_iter()
            .map(|(n, v)| (n, v.as_tensor().clone()))
            .collect();
        candle_core::safetensors::save(&map, path)
            .map_err(|e| Error::Network(format!("{}: {e}", path.display())))
    }

    /// Reads every parameter from a file [`MuZeroModel::save`] wrote for the same shape.
    pub fn load(&self, path: &Path) -> Result<()> {
        let st = candle_core::safetensors::load(path, &self.device)
            .map_err(|e| Error::Network(format!("{}: {e}", path.display())))?;
        let named = self.named();
        for (name, v) in &named {
            let t = st
                .get(name)
                .ok_or_else(|| Error::Network(format!("{}: no `{name}`", path.display())))?;
            if t.dims() != v.dims() {
                return Err(Error::Network(format!(
                    "{}: `{name}` is {:?}, this model's is {:?} (another shape)",
                    path.display(),
                    t.dims(),
                    v.dims()
                )));
            }
        }
        for (name, v) in &named {
            v.set(&st[name])?;
        }
        self.weights_changed();
        Ok(())
    }

    fn check_states(&self, states: &[f32], rows: usize) -> Result<()> {
        let e = self.shape.embedding;
        if states.len() != rows * e {
            return Err(Error::Shape {
                what: "MuZero embeddings",
                shape: format!("[L, E] = [{rows}, {e}]"),
                expected: rows * e,
                got: states.len(),
            });
        }
        Ok(())
    }

    /// The fused forwards of g and f with the current weights.
    fn fused(&mut self) -> Result<&mut (FusedForward, FusedForward)> {
        match &mut self.fused {
            Some(f) => {
                f.0.refresh(&self.dynamics)?;
                f.1.refresh(&self.prediction)?;
            }
            None => {
                let f = (
                    FusedForward::new(&self.dynamics)?,
                    FusedForward::new(&self.prediction)?,
                );
                self.fused = Some(f);
            }
        }
        Ok(self.fused.as_mut().expect("set above"))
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
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> Result<()> {
        self.check_states(states, keys.len())?;
        let (_, predict) = self.fused()?;
        predict.forward(states, out.priors, out.values)?;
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
        let (l, e, a) = (actions.len(), self.shape.embedding, self.shape.actions);
        self.check_states(states, l)?;
        check_below(actions, a, "MuZero action", "A")?;
        let discount = self.shape.discount;
        let mut input = std::mem::take(&mut self.input);
        input.clear();
        input.resize(l * (e + a), 0.0);
        for (i, row) in input.chunks_exact_mut(e + a).enumerate() {
            row[..e].copy_from_slice(&states[i * e..(i + 1) * e]);
            row[e + actions[i] as usize] = 1.0;
        }
        let (dynamics, predict) = self.fused()?;
        // g's E heads go straight into the next states, then their tanh in place (vectorized:
        // libm's scalar tanhf was 3% of a search at h = 256).
        let done = dynamics
            .forward_raw(&input, out.next, out.rewards)
            .and_then(|_| {
                crate::eval::fused::activate(Activation::Tanh, out.next);
                predict.forward(out.next, out.priors, out.values)
            });
        self.input = input;
        done?;
        out.discounts.fill(discount);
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
        Ok(MuZeroTrainer {
            opt: adam(model.vars(), lr)?,
        })
    }

    /// One step on `batch`; returns the loss's parts before the step (an error, and no step,
    /// where it is not finite).
    pub fn step(&mut self, model: &MuZeroModel, batch: &Unroll) -> Result<MuZeroLoss> {
        let (total, parts) = model.loss(batch)?;
        self.opt.backward_step(&total)?;
        model.weights_changed();
        Ok(parts)
    }
}

/// The first of `codes` (`[L]`) that is not below `n` (the size of axis `axis`), as an error
/// naming `what`.
pub(super) fn check_below(codes: &[u32], n: usize, what: &str, axis: &str) -> Result<()> {
    match codes.iter().position(|&k| k as usize >= n) {
        None => Ok(()),
        Some(i) => Err(Error::config(format!(
            "{what} {} at row {i} is not below {axis} = {n}",
            codes[i]
        ))),
    }
}

/// `[L, n]` one-hot rows of `codes` (each checked by [`check_below`]).
pub(super) fn one_hot(
    codes: &[u32],
    n: usize,
    what: &str,
    axis: &str,
    device: &Device,
) -> Result<Tensor> {
    check_below(codes, n, what, axis)?;
    let mut x = vec![0.0f32; codes.len() * n];
    for (i, &k) in codes.iter().enumerate() {
        x[i * n + k as usize] = 1.0;
    }
    Ok(Tensor::from_vec(x, (codes.len(), n), device)?)
}

/// The shape check of an unroll minibatch of M unrolls of K steps: each `(what, expected, got)`
/// array length, and M at least 1.
pub(super) fn check_unroll(
    m: usize,
    k: usize,
    arrays: &[(&'static str, usize, usize)],
) -> Result<()> {
    for &(what, expected, got) in arrays {
        if m == 0 || expected != got {
            return Err(Error::Shape {
                what,
                shape: format!("M = {m} unrolls of K = {k} steps"),
                expected,
                got,
            });
        }
    }
    Ok(())
}

/// Adam over `vars` with learning rate `lr` and no weight decay (both models' trainers).
pub(super) fn adam(vars: Vec<Var>, lr: f64) -> Result<candle_nn::AdamW> {
    let params = candle_nn::ParamsAdamW {
        lr,
        weight_decay: 0.0,
        ..Default::default()
    };
    Ok(candle_nn::AdamW::new(vars, params)?)
}

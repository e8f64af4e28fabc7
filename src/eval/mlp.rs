//! The thesis's two-headed network (A-2-2) with candle on the CPU: observation -> h -> h, then a
//! policy head (A logits) and a value head (1), h1 = h2, ELU by default; trained with Adam on
//! loss (2-14). As an [`Evaluator`] it runs one forward call for all leaves of a wave.

use super::{Evaluator, Leaves};
use crate::error::{Error, Result};
use crate::rng;
use candle_core::{D, DType, Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Hidden-layer nonlinearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    Elu,
    Relu,
    Tanh,
}

/// The shape of the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpShape {
    /// O: observation size.
    pub obs: usize,
    /// h = h1 = h2 (Table A-1).
    pub hidden: usize,
    /// A: policy logits.
    pub actions: usize,
    pub activation: Activation,
}

/// Parameter names, in the order of [`Mlp::vars`]: `[h, O] [h] [h, h] [h] [A, h] [A] [1, h] [1]`.
pub const PARAM_NAMES: [&str; 8] = [
    "l1.weight",
    "l1.bias",
    "l2.weight",
    "l2.bias",
    "policy.weight",
    "policy.bias",
    "value.weight",
    "value.bias",
];

/// The network. Cloning shares the parameters (candle `Var`s), so an evaluator clone sees every
/// training step.
///
/// As an [`Evaluator`] it runs the fused forward of [`super::fused`], which packs the weights once
/// per generation: anything that changes the parameters other than [`Adam::step`] and
/// [`Mlp::load`] (a `Var::set` of your own) must call [`Mlp::weights_changed`].
#[derive(Clone, Debug)]
pub struct Mlp {
    shape: MlpShape,
    vars: Vec<Var>,
    device: Device,
    /// Bumped on every change of the parameters; shared by clones.
    generation: Arc<AtomicU64>,
    /// This clone's packed weights (per clone: each evaluator thread has its own scratch).
    fused: Option<Box<super::fused::FusedForward>>,
}

/// The parts of loss (2-14) over a minibatch (means over its rows).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Loss {
    /// mean (V(s) - V_hat)^2
    pub value: f32,
    /// mean -sum_a pi_hat(a) log pi(a|s)
    pub policy: f32,
}

impl Mlp {
    /// A network with PyTorch's default initialization, `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` for
    /// weights and biases, drawn from `seed`.
    pub fn new(shape: MlpShape, seed: u64) -> Result<Self> {
        if shape.obs == 0 || shape.hidden == 0 || shape.actions == 0 {
            return Err(Error::config(format!(
                "network sizes must be positive: {shape:?}"
            )));
        }
        let device = Device::Cpu;
        let (o, h, a) = (shape.obs, shape.hidden, shape.actions);
        let dims: [(usize, usize); 8] = [
            (h, o),
            (h, 1),
            (h, h),
            (h, 1),
            (a, h),
            (a, 1),
            (1, h),
            (1, 1),
        ];
        let fan_in = [o, o, h, h, h, h, h, h];
        let mut vars = Vec::with_capacity(8);
        for (i, (&(rows, cols), &fan)) in dims.iter().zip(&fan_in).enumerate() {
            let bound = 1.0 / (fan as f32).sqrt();
            let values: Vec<f32> = (0..rows * cols)
                .map(|k| rng::uniform_in(seed, i as u64, k as u64, -bound, bound))
                .collect();
            let t = if cols == 1 && i % 2 == 1 {
                Tensor::from_vec(values, rows, &device)?
            } else {
                Tensor::from_vec(values, (rows, cols), &device)?
            };
            vars.push(Var::from_tensor(&t)?);
        }
        Ok(Mlp {
            shape,
            vars,
            device,
            generation: Arc::new(AtomicU64::new(0)),
            fused: None,
        })
    }

    pub fn shape(&self) -> MlpShape {
        self.shape
    }

    /// Tells every clone that the parameters changed (the fused forward re-packs them).
    pub fn weights_changed(&self) {
        self.generation.fetch_add(1, Ordering::Release);
    }

    /// The parameters' generation (see [`Mlp::weights_changed`]).
    pub fn generation(&self) -> u64 {
        self.generation.load(Ordering::Acquire)
    }

    /// The parameters, in the order of [`PARAM_NAMES`].
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// Multiply-adds per forward row: `O h + h h + (A + 1) h`.
    pub fn flops_per_row(&self) -> usize {
        let MlpShape {
            obs,
            hidden,
            actions,
            ..
        } = self.shape;
        2 * (obs * hidden + hidden * hidden + (actions + 1) * hidden)
    }

    fn act(&self, x: &Tensor) -> Result<Tensor> {
        Ok(match self.shape.activation {
            Activation::Elu => x.elu(1.0)?,
            Activation::Relu => x.relu()?,
            Activation::Tanh => x.tanh()?,
        })
    }

    /// `x` `[L, O]` -> (policy logits `[L, A]`, value `[L]`).
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let v = &self.vars;
        let h1 = self.act(&x.matmul(&v[0].t()?)?.broadcast_add(&v[1])?)?;
        let h2 = self.act(&h1.matmul(&v[2].t()?)?.broadcast_add(&v[3])?)?;
        let logits = h2.matmul(&v[4].t()?)?.broadcast_add(&v[5])?;
        let value = h2.matmul(&v[6].t()?)?.broadcast_add(&v[7])?.squeeze(1)?;
        Ok((logits, value))
    }

    /// Priors (softmax of the logits, `[L, A]`) and values (`[L]`) for observations `[L, O]`, with
    /// candle op by op: the reference the fused forward ([`Evaluator::evaluate`]) is tested against.
    pub fn predict(&self, obs: &[f32], priors: &mut [f32], values: &mut [f32]) -> Result<()> {
        let l = values.len();
        let x = Tensor::from_slice(obs, (l, self.shape.obs), &self.device)?;
        let (logits, value) = self.forward(&x)?;
        let p = candle_nn::ops::softmax_last_dim(&logits)?;
        priors.copy_from_slice(&p.flatten_all()?.to_vec1::<f32>()?);
        values.copy_from_slice(&value.to_vec1::<f32>()?);
        Ok(())
    }

    /// Loss (2-14) on a minibatch: `obs` `[M, O]`, `pi_target` `[M, A]`, `v_target` `[M]`. Returns the
    /// differentiable total (mean value error + mean cross-entropy) and its parts.
    pub fn loss(&self, obs: &[f32], pi_target: &[f32], v_target: &[f32]) -> Result<(Tensor, Loss)> {
        let m = v_target.len();
        let x = Tensor::from_slice(obs, (m, self.shape.obs), &self.device)?;
        let pi = Tensor::from_slice(pi_target, (m, self.shape.actions), &self.device)?;
        let vt = Tensor::from_slice(v_target, m, &self.device)?;
        let (logits, value) = self.forward(&x)?;
        let value_loss = (value - vt)?.sqr()?.mean_all()?;
        let log_p = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
        let policy_loss = (pi * log_p)?.sum(D::Minus1)?.neg()?.mean_all()?;
        let parts = Loss {
            value: value_loss.to_scalar::<f32>()?,
            policy: policy_loss.to_scalar::<f32>()?,
        };
        Ok(((value_loss + policy_loss)?, parts))
    }

    /// Writes the parameters to a safetensors file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let map: HashMap<String, Tensor> = PARAM_NAMES
            .iter()
            .zip(&self.vars)
            .map(|(n, v)| (n.to_string(), v.as_tensor().clone()))
            .collect();
        candle_core::safetensors::save(&map, path)
            .map_err(|e| Error::Network(format!("saving {}: {e}", path.display())))
    }

    /// Replaces the parameters by those of a safetensors file written by [`Mlp::save`].
    pub fn load(&self, path: &Path) -> Result<()> {
        let map = candle_core::safetensors::load(path, &self.device)
            .map_err(|e| Error::Network(format!("loading {}: {e}", path.display())))?;
        for (name, var) in PARAM_NAMES.iter().zip(&self.vars) {
            let t = map.get(*name).ok_or_else(|| {
                Error::Network(format!("{} has no tensor `{name}`", path.display()))
            })?;
            if t.dims() != var.dims() {
                return Err(Error::Network(format!(
                    "{}: `{name}` has shape {:?}, this network needs {:?} (hidden size or environment differ)",
                    path.display(),
                    t.dims(),
                    var.dims()
                )));
            }
            var.set(&t.to_dtype(DType::F32)?)?;
        }
        self.weights_changed();
        Ok(())
    }

    /// Every parameter as a flat f32 vector (`PARAM_NAMES` order), e.g. to upload to a GPU.
    pub fn flat_params(&self) -> Result<Vec<Vec<f32>>> {
        self.vars
            .iter()
            .map(|v| Ok(v.as_tensor().flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }
}

impl Evaluator for Mlp {
    fn name(&self) -> &str {
        "mlp"
    }

    fn inputs(&self) -> super::Inputs {
        super::Inputs {
            states: false,
            obs: true,
        }
    }

    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> Result<()> {
        let mut fused = match self.fused.take() {
            Some(f) => f,
            None => Box::new(super::fused::FusedForward::new(self)?),
        };
        let out = fused
            .refresh(self)
            .and_then(|()| fused.forward(leaves.obs, priors, values));
        self.fused = Some(fused);
        out
    }
}

/// Adam with bias correction. The update runs in plain Rust over the parameters' values:
/// one pass per parameter instead of a dozen candle elementwise kernels, each allocating.
#[derive(Clone, Debug)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Steps taken.
    pub t: u64,
    /// First and second moments, one flat vector per parameter (`PARAM_NAMES` order).
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    /// Fresh moments for `vars`.
    pub fn new(vars: &[Var], lr: f64, eps: f64) -> Result<Self> {
        let zeros: Vec<Vec<f32>> = vars.iter().map(|v| vec![0.0; v.elem_count()]).collect();
        Ok(Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps,
            t: 0,
            m: zeros.clone(),
            v: zeros,
        })
    }

    /// One step on `loss`: `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
    /// `p -= lr m_hat / (sqrt(v_hat) + eps)`.
    pub fn step(&mut self, net: &Mlp, loss: &Tensor) -> Result<()> {
        let vars = net.vars();
        let grads = loss.backward()?;
        self.t += 1;
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let c1 = 1.0 / (1.0 - self.beta1.powi(self.t as i32)) as f32;
        let c2 = 1.0 / (1.0 - self.beta2.powi(self.t as i32)) as f32;
        let (lr, eps) = (self.lr as f32, self.eps as f32);
        for (i, var) in vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = g.flatten_all()?.to_vec1::<f32>()?;
            let mut p = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let (m, v) = (&mut self.m[i], &mut self.v[i]);
            // Zipped iterators: no bounds checks, so the loop vectorizes (sqrt and division included).
            for (((p, m), v), &g) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(&g) {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= lr * (*m * c1) / ((*v * c2).sqrt() + eps);
            }
            var.set(&Tensor::from_vec(p, var.shape(), var.device())?)?;
        }
        net.weights_changed();
        Ok(())
    }

    /// The moments and step count, for a checkpoint.
    pub fn state(&self) -> Result<HashMap<String, Tensor>> {
        let mut map = HashMap::new();
        for (i, name) in PARAM_NAMES.iter().enumerate() {
            map.insert(
                format!("adam.m.{name}"),
                Tensor::from_slice(&self.m[i], self.m[i].len(), &Device::Cpu)?,
            );
            map.insert(
                format!("adam.v.{name}"),
                Tensor::from_slice(&self.v[i], self.v[i].len(), &Device::Cpu)?,
            );
        }
        // f64 -> two f32 halves would be exact; a step count below 2^24 is exact in one f32.
        map.insert(
            "adam.t".into(),
            Tensor::new(&[self.t as f32], &Device::Cpu)?,
        );
        Ok(map)
    }

    /// Restores [`Adam::state`].
    pub fn load_state(&mut self, map: &HashMap<String, Tensor>) -> Result<()> {
        for (i, name) in PARAM_NAMES.iter().enumerate() {
            let get = |k: String| -> Result<Vec<f32>> {
                let t = map
                    .get(&k)
                    .ok_or_else(|| Error::Network(format!("checkpoint has no `{k}`")))?;
                Ok(t.flatten_all()?.to_vec1::<f32>()?)
            };
            let (m, v) = (
                get(format!("adam.m.{name}"))?,
                get(format!("adam.v.{name}"))?,
            );
            if m.len() != self.m[i].len() || v.len() != self.v[i].len() {
                return Err(Error::Network(format!(
                    "checkpoint's Adam moments for `{name}` have the wrong size"
                )));
            }
            self.m[i] = m;
            self.v[i] = v;
        }
        if let Some(t) = map.get("adam.t") {
            self.t = t.to_vec1::<f32>()?[0] as u64;
        }
        Ok(())
    }
}

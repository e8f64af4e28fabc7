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
    /// ELU with alpha = 1: `x` for `x > 0`, else `exp(x) - 1` (the default).
    Elu,
    /// ReLU: `max(x, 0)`.
    Relu,
    /// tanh.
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
    /// The hidden layers' nonlinearity.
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

impl Loss {
    /// The loss itself, or an error naming both parts where either is not finite (checked before
    /// any optimizer step, so the parameters stay as they were).
    pub fn check_finite(self) -> Result<Self> {
        if self.value.is_finite() && self.policy.is_finite() {
            Ok(self)
        } else {
            Err(Error::NonFinite(format!(
                "training loss is not finite (value {}, policy {})",
                self.value, self.policy
            )))
        }
    }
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

    /// O, h, A and the activation of this network.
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

    /// h of the network in the safetensors file `path` (its `l1.weight`, `[h, O]`), checked
    /// against an environment `env` with `obs` observations: errors name a file that is not
    /// grove's or holds a network for another environment.
    pub fn hidden_of(path: &Path, obs: usize, env: &str) -> Result<usize> {
        let map = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| {
            Error::config(format!(
                "{}: not a readable safetensors file: {e}",
                path.display()
            ))
        })?;
        let l1 = map.get("l1.weight").ok_or_else(|| {
            Error::config(format!(
                "{}: no tensor `l1.weight`; grove's network files hold {}",
                path.display(),
                PARAM_NAMES.join(", ")
            ))
        })?;
        let dims = l1.dims();
        if dims.len() != 2 || dims[1] != obs {
            return Err(Error::config(format!(
                "{}: `l1.weight` has shape {dims:?}, a network for `{env}` needs [h, O] = [h, {obs}]: the weights are for another environment",
                path.display()
            )));
        }
        Ok(dims[0])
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

    /// Replaces every parameter by a flat vector (`PARAM_NAMES` order, [`Mlp::flat_params`]'s
    /// layout) and tells the clones ([`Mlp::weights_changed`]).
    pub fn set_flat_params(&self, params: &[Vec<f32>]) -> Result<()> {
        if params.len() != self.vars.len() {
            return Err(Error::Network(format!(
                "{} parameter vectors given, the network has {}",
                params.len(),
                self.vars.len()
            )));
        }
        for ((name, var), p) in PARAM_NAMES.iter().zip(&self.vars).zip(params) {
            if p.len() != var.elem_count() {
                return Err(Error::Network(format!(
                    "`{name}` needs {} values, got {}",
                    var.elem_count(),
                    p.len()
                )));
            }
            var.set(&Tensor::from_slice(p, var.shape(), var.device())?)?;
        }
        self.weights_changed();
        Ok(())
    }
}

impl Evaluator for Mlp {
    fn name(&self) -> &str {
        "mlp"
    }

    fn device(&self) -> Option<super::DeviceEvaluator<'_>> {
        Some(super::DeviceEvaluator::Mlp(self))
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

/// Adam with bias correction, shared by both trainers: the update runs in plain Rust over
/// the parameters' values, one pass per parameter (instead of a dozen candle elementwise kernels,
/// each allocating), so its moments mean the same under either and checkpoints move between them.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment (0.9).
    pub beta1: f64,
    /// Decay of the second moment (0.999).
    pub beta2: f64,
    /// Added to the denominator's square root.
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

    /// One step on `loss` through candle's autograd (the `candle` trainer): the gradients of
    /// every parameter, then [`Adam::update`] over the parameters' values, written back.
    pub fn step(&mut self, net: &Mlp, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        let mut params = net.flat_params()?;
        let grads = PARAM_NAMES
            .iter()
            .zip(net.vars())
            .map(|(name, var)| {
                let g = grads.get(var.as_tensor()).ok_or_else(|| {
                    Error::Network(format!("the loss has no gradient for `{name}`"))
                })?;
                Ok(g.flatten_all()?.to_vec1::<f32>()?)
            })
            .collect::<Result<Vec<_>>>()?;
        self.update(&mut params, &grads)?;
        net.set_flat_params(&params)
    }

    /// One Adam step over flat parameters and their gradients (`PARAM_NAMES` order, the
    /// layout of [`Mlp::flat_params`]): `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
    /// `p -= lr m_hat / (sqrt(v_hat) + eps)`. A non-finite gradient changes nothing and is an
    /// error naming the parameter.
    pub fn update(&mut self, params: &mut [Vec<f32>], grads: &[Vec<f32>]) -> Result<()> {
        let sizes_match = params.len() == self.m.len()
            && grads.len() == self.m.len()
            && (0..self.m.len())
                .all(|i| params[i].len() == self.m[i].len() && grads[i].len() == self.m[i].len());
        if !sizes_match {
            return Err(Error::Network(
                "Adam: parameters or gradients do not match the moments' shapes".into(),
            ));
        }
        if let Some(i) = grads.iter().position(|g| !all_finite(g)) {
            return Err(Error::NonFinite(format!(
                "the gradient of `{}` is not finite",
                PARAM_NAMES[i]
            )));
        }
        self.t += 1;
        let k = AdamStep {
            b1: self.beta1 as f32,
            b2: self.beta2 as f32,
            c1: 1.0 / (1.0 - self.beta1.powi(self.t as i32)) as f32,
            c2: 1.0 / (1.0 - self.beta2.powi(self.t as i32)) as f32,
            lr: self.lr as f32,
            eps: self.eps as f32,
        };
        for ((p, g), (m, v)) in params
            .iter_mut()
            .zip(grads)
            .zip(self.m.iter_mut().zip(self.v.iter_mut()))
        {
            k.apply(p, m, v, g);
        }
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

/// Whether every value is finite: an OR over the exponent bits (all ones only for inf and NaN),
/// which vectorizes where a short-circuiting `all` would not.
fn all_finite(x: &[f32]) -> bool {
    const EXP: u32 = 0x7f80_0000;
    x.iter()
        .fold(0u32, |acc, v| acc | ((v.to_bits() & EXP) == EXP) as u32)
        == 0
}

/// The coefficients of one Adam step: `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
/// `p -= lr (c1 m) / (sqrt(c2 v) + eps)` with the bias corrections `c1 = 1 / (1 - b1^t)`,
/// `c2 = 1 / (1 - b2^t)`.
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    /// b1: decay of the first moment.
    pub b1: f32,
    /// b2: decay of the second moment.
    pub b2: f32,
    /// c1 = 1 / (1 - b1^t): the first moment's bias correction.
    pub c1: f32,
    /// c2 = 1 / (1 - b2^t): the second moment's bias correction.
    pub c2: f32,
    /// Learning rate.
    pub lr: f32,
    /// eps, added to `sqrt(c2 v)`.
    pub eps: f32,
}

impl AdamStep {
    /// The step over one parameter `p` with its moments and gradient (equal lengths). With
    /// AVX-512 the square root and the division come from the 14-bit hardware estimates refined
    /// by one Newton step each (relative error about 1e-7, see the tests), because the exact
    /// instructions share one divider and made this loop a third of a training step.
    pub fn apply(&self, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        let n = p.len().min(m.len()).min(v.len()).min(g.len());
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above); the kernel touches indices < n only.
            done = unsafe { self.apply_avx512(&mut p[..n], &mut m[..n], &mut v[..n], &g[..n]) };
        }
        self.apply_exact(
            &mut p[done..n],
            &mut m[done..n],
            &mut v[done..n],
            &g[done..n],
        );
    }

    /// The step with exact square roots and divisions.
    pub fn apply_exact(&self, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        let AdamStep {
            b1,
            b2,
            c1,
            c2,
            lr,
            eps,
        } = *self;
        // sqrt(c2 v) as sqrt(v) sqrt(c2): c2 v overflows for gradients near 1e19, sqrt(v) does not.
        let sqrt_c2 = c2.sqrt();
        // Zipped iterators: no bounds checks, so the loop vectorizes (sqrt and division included).
        for (((p, m), v), &g) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= lr * (*m * c1) / (v.sqrt() * sqrt_c2 + eps);
        }
    }

    /// The step over whole blocks of 16 values; returns how many it did (the rest is the
    /// caller's). All slices have the same length.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn apply_avx512(&self, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) -> usize {
        use std::arch::x86_64::*;
        let blocks = p.len() / 16;
        let set = |x: f32| _mm512_set1_ps(x);
        let (b1, nb1, b2, nb2) = (
            set(self.b1),
            set(1.0 - self.b1),
            set(self.b2),
            set(1.0 - self.b2),
        );
        let (sqrt_c2, eps, lr_c1) = (set(self.c2.sqrt()), set(self.eps), set(self.lr * self.c1));
        let (half, three_halves, two) = (set(0.5), set(1.5), set(2.0));
        for blk in 0..blocks {
            let i = blk * 16;
            // SAFETY: i + 16 <= len for every slice (blocks = len / 16; equal lengths).
            unsafe {
                let gv = _mm512_loadu_ps(g.as_ptr().add(i));
                let mv = _mm512_fmadd_ps(
                    b1,
                    _mm512_loadu_ps(m.as_ptr().add(i)),
                    _mm512_mul_ps(nb1, gv),
                );
                let vv = _mm512_fmadd_ps(
                    b2,
                    _mm512_loadu_ps(v.as_ptr().add(i)),
                    _mm512_mul_ps(_mm512_mul_ps(nb2, gv), gv),
                );
                _mm512_storeu_ps(m.as_mut_ptr().add(i), mv);
                _mm512_storeu_ps(v.as_mut_ptr().add(i), vv);
                // sqrt(x) = x / sqrt(x): y ~ 1/sqrt(x), refined y (1.5 - 0.5 x y^2).
                let x = vv;
                let num = _mm512_mul_ps(lr_c1, mv);
                let pv = _mm512_loadu_ps(p.as_ptr().add(i));
                if _mm512_cmp_ps_mask::<_CMP_GE_OQ>(x, _mm512_set1_ps(f32::MAX)) != 0 {
                    // v overflowed to infinity somewhere in the block (a gradient above 5e20):
                    // the estimates would give inf * 0; the exact instructions give a zero step.
                    let root = _mm512_mul_ps(_mm512_sqrt_ps(x), sqrt_c2);
                    let exact = _mm512_div_ps(num, _mm512_add_ps(root, eps));
                    _mm512_storeu_ps(p.as_mut_ptr().add(i), _mm512_sub_ps(pv, exact));
                    continue;
                }
                let y = _mm512_rsqrt14_ps(x);
                let y = _mm512_mul_ps(
                    y,
                    _mm512_fnmadd_ps(_mm512_mul_ps(half, x), _mm512_mul_ps(y, y), three_halves),
                );
                // Below the smallest normal (v < 1.2e-38, a subnormal) the estimate overflows in
                // y^2: take sqrt(v) as 0 there, which is exact to far below eps (>= 1e-8 here).
                let positive =
                    _mm512_cmp_ps_mask::<_CMP_GE_OQ>(x, _mm512_set1_ps(f32::MIN_POSITIVE));
                let root = _mm512_mul_ps(_mm512_maskz_mul_ps(positive, x, y), sqrt_c2);
                // 1 / d: q ~ 1/d, refined q (2 - d q).
                let d = _mm512_add_ps(root, eps);
                let q = _mm512_rcp14_ps(d);
                let q = _mm512_mul_ps(q, _mm512_fnmadd_ps(d, q, two));
                _mm512_storeu_ps(p.as_mut_ptr().add(i), _mm512_fnmadd_ps(num, q, pv));
            }
        }
        blocks * 16
    }
}

#[cfg(test)]
mod adam_tests {
    use super::AdamStep;

    /// The estimate-based step against the formula in f64, over moments from 0 to 1e6 and
    /// gradients of every sign and scale (tiny, zero, huge).
    #[test]
    fn fast_adam_step_matches_the_exact_formula() {
        let k = AdamStep {
            b1: 0.9,
            b2: 0.999,
            c1: 1.0 / (1.0 - 0.9f32.powi(7)),
            c2: 1.0 / (1.0 - 0.999f32.powi(7)),
            lr: 1e-3,
            eps: 1e-8,
        };
        let n = 4099;
        let u = |s: u64, i: usize| crate::rng::uniform_in(17, s, i as u64, -1.0, 1.0);
        let g: Vec<f32> = (0..n)
            // Every 97th gradient zero; every 101st 1e21, whose square overflows v to infinity;
            // every 83rd 1e-22, which keeps v subnormal.
            .map(|i| match i {
                _ if i % 101 == 0 => 1e21,
                _ if i % 97 == 0 => 0.0,
                _ if i % 83 == 0 => 1e-22,
                _ => u(1, i) * 10f32.powf(6.0 * u(2, i)),
            })
            .collect();
        let m0: Vec<f32> = (0..n)
            .map(|i| u(3, i) * 10f32.powf(3.0 * u(4, i)))
            .collect();
        let v0: Vec<f32> = (0..n)
            .map(|i| {
                if i % 89 == 0 {
                    0.0
                } else if i % 83 == 0 {
                    // Subnormal second moments (a unit whose gradient has died away).
                    1e-41
                } else {
                    10f32.powf(6.0 * u(5, i))
                }
            })
            .collect();
        let p0: Vec<f32> = (0..n).map(|i| u(6, i)).collect();
        let (mut p, mut m, mut v) = (p0.clone(), m0.clone(), v0.clone());
        k.apply(&mut p, &mut m, &mut v, &g);
        for i in 0..n {
            let (b1, b2) = (k.b1 as f64, k.b2 as f64);
            let mi = b1 * m0[i] as f64 + (1.0 - b1) * g[i] as f64;
            let vi = b2 * v0[i] as f64 + (1.0 - b2) * (g[i] as f64).powi(2);
            // The moments to the rounding of their terms; the step (from the moments the kernel
            // stored) to 1e-6 of itself, plus the f32 rounding of p.
            let terms_m = (b1 * m0[i] as f64).abs() + ((1.0 - b1) * g[i] as f64).abs();
            assert!(
                (m[i] as f64 - mi).abs() <= 1e-6 * terms_m.max(1e-30),
                "m[{i}]"
            );
            if vi > f32::MAX as f64 {
                assert_eq!(v[i], f32::INFINITY, "v[{i}] overflows");
            } else {
                assert!(((v[i] as f64 - vi) / vi.max(1e-30)).abs() < 1e-6, "v[{i}]");
            }
            let (mf, vf) = (m[i] as f64, v[i] as f64);
            let step =
                k.lr as f64 * mf * k.c1 as f64 / (vf.sqrt() * (k.c2 as f64).sqrt() + k.eps as f64);
            let pi = p0[i] as f64 - step;
            let tol = 1e-6 * step.abs() + 1e-7 * pi.abs().max(1e-30);
            assert!(
                (p[i] as f64 - pi).abs() <= tol,
                "p[{i}] = {} vs {pi} (step {step})",
                p[i]
            );
        }
    }
}

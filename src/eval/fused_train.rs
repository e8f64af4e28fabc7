//! One training step of the two-headed MLP (A-2-2) in one pass over preallocated buffers: forward,
//! loss (2-14), backward and Adam (A-5), for a minibatch of M rows, on the calling thread.
//!
//! ```text
//! forward                                   backward (d = d loss / d ., all means over M rows)
//! z1 = x W1^T + b1      a1 = act(z1)        dv   = 2 (v - v_hat) / M                      [M]
//! z2 = a1 W2^T + b2     a2 = act(z2)        dl   = (softmax(l) sum_a pi_hat - pi_hat) / M   [M, A]
//! l  = a2 Wp^T + bp     (logits [M, A])     dWp  = dl^T a2, dbp = sum dl; dWv, dbv alike
//! v  = a2 Wv^T + bv     (value  [M])        dz2  = (dl Wp + dv Wv) * act'(z2)              [M, h]
//! loss = mean (v - v_hat)^2                 dW2  = dz2^T a1, db2 = sum dz2
//!      + mean -sum_a pi_hat log softmax(l)  dz1  = (dz2 W2) * act'(z1), dW1 = dz1^T x, ...
//! ```
//!
//! Shapes follow candle's parameter layout (`W [out, in]`, [`PARAM_NAMES`] order), so the
//! parameters and the Adam moments move between this kernel and [`Mlp`] unchanged and a checkpoint
//! of either trainer resumes under the other. The `h x h`, `h x O` products are `gemm` calls on
//! strided views (no transposed copies), except `a1 W2^T`, a `chains::chain_matmul` with the
//! minibatch in the SIMD lanes; the head products (A + 1 <= 10 columns) are dot products
//! and axpys that vectorize. candle's autograd over [`Mlp::loss`] is the oracle (`tests/train.rs`:
//! loss, gradients and weights after 1 and 200 steps).
//!
//! Why: candle at batch 16 spends about 1 ms a step in per-op allocation, packing and thread
//! wake-ups for 6.5 MFLOP of arithmetic; this kernel allocates nothing after its first step.
//!
//! [`PARAM_NAMES`]: super::mlp::PARAM_NAMES

use super::chains::{Init, chain_matmul};
use super::fused::{MatRef, activate, dense, matmul, transpose_into};
use super::mlp::{Activation, Adam, Loss, Mlp, MlpShape};
use crate::error::{Error, Result, check_len};

/// Parameter slots, in [`super::mlp::PARAM_NAMES`] order.
const W1: usize = 0;
const B1: usize = 1;
const W2: usize = 2;
const B2: usize = 3;
const WP: usize = 4;
const BP: usize = 5;
const WV: usize = 6;
const BV: usize = 7;

/// Minibatch rows from which a trainer with more than one thread lets `gemm` split the products
/// (below it, fork-join costs more than it saves: at M = 16 a whole step is about 0.1 ms).
pub const PARALLEL_ROWS: usize = 256;

/// Activations and their gradients for up to `rows` rows.
#[derive(Clone, Debug, Default)]
struct Scratch {
    /// `[M, h]` pre-activations and activations of both hidden layers.
    z1: Vec<f32>,
    a1: Vec<f32>,
    z2: Vec<f32>,
    a2: Vec<f32>,
    /// `[M, A]` logits, then their gradient; `[M]` values, then theirs.
    logits: Vec<f32>,
    value: Vec<f32>,
    /// `[M, h]` gradients with respect to z2 and z1.
    dz2: Vec<f32>,
    dz1: Vec<f32>,
    /// `[h, L]` a1^T and `[h, L]` (W2 a1^T), L = M rounded up to [`LANES`] (zero columns past
    /// M): `z2 = a1 W2^T` reads W2 by columns, so it is computed transposed, with W2 the
    /// row-major left operand of [`chain_matmul`] (`gemm` would pack a transposed W2 per step,
    /// a fifth of the step at h = 256; a1 is 16 times smaller).
    a1t: Vec<f32>,
    z2t: Vec<f32>,
}

/// Minibatch rows per SIMD block of [`chain_matmul`]'s right operand.
const LANES: usize = 16;

/// The fused trainer of one network shape: its own copy of the parameters (synced with an
/// [`Mlp`] by [`FusedTrainer::pull`] and [`FusedTrainer::push`]), their gradients and scratch.
#[derive(Clone, Debug)]
pub struct FusedTrainer {
    shape: MlpShape,
    /// The 8 parameters, flat, in `PARAM_NAMES` order and candle's layout.
    params: Vec<Vec<f32>>,
    /// Gradients of the last step's loss, same layout.
    grads: Vec<Vec<f32>>,
    scratch: Scratch,
    threads: usize,
}

impl FusedTrainer {
    /// A trainer for `net`'s shape, holding `net`'s current parameters. `threads` > 1 lets `gemm`
    /// split minibatches of at least [`PARALLEL_ROWS`] rows over the current rayon pool.
    pub fn new(net: &Mlp, threads: usize) -> Result<Self> {
        let params = net.flat_params()?;
        let grads = params.iter().map(|p| vec![0.0; p.len()]).collect();
        Ok(FusedTrainer {
            shape: net.shape(),
            params,
            grads,
            scratch: Scratch::default(),
            threads: threads.max(1),
        })
    }

    /// Copies `net`'s parameters in (after a `load` or a candle step).
    pub fn pull(&mut self, net: &Mlp) -> Result<()> {
        if net.shape() != self.shape {
            return Err(Error::config(format!(
                "fused trainer built for {:?} cannot train a network of shape {:?}",
                self.shape,
                net.shape()
            )));
        }
        self.params = net.flat_params()?;
        Ok(())
    }

    /// Writes the parameters into `net` (every clone sees them; the fused forward re-packs).
    pub fn push(&self, net: &Mlp) -> Result<()> {
        net.set_flat_params(&self.params)
    }

    /// The parameters, `PARAM_NAMES` order.
    pub fn params(&self) -> &[Vec<f32>] {
        &self.params
    }

    /// The gradients of the last [`FusedTrainer::loss_and_grads`], `PARAM_NAMES` order.
    pub fn grads(&self) -> &[Vec<f32>] {
        &self.grads
    }

    /// Forward and backward on one minibatch: `obs` `[M, O]`, `pi_target` `[M, A]`, `v_target`
    /// `[M]`. Returns loss (2-14) and leaves its gradients in [`FusedTrainer::grads`].
    pub fn loss_and_grads(
        &mut self,
        obs: &[f32],
        pi_target: &[f32],
        v_target: &[f32],
    ) -> Result<Loss> {
        #[cfg(target_arch = "x86_64")]
        if super::fused::fma_cpu() {
            // SAFETY: the CPU has AVX2 and FMA (checked).
            return unsafe { self.loss_and_grads_fma(obs, pi_target, v_target) };
        }
        self.loss_and_grads_body(obs, pi_target, v_target)
    }

    /// [`FusedTrainer::loss_and_grads`] compiled with FMA (its dot products are `mul_add`s).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn loss_and_grads_fma(
        &mut self,
        obs: &[f32],
        pi_target: &[f32],
        v_target: &[f32],
    ) -> Result<Loss> {
        self.loss_and_grads_body(obs, pi_target, v_target)
    }

    #[inline(always)]
    fn loss_and_grads_body(
        &mut self,
        obs: &[f32],
        pi_target: &[f32],
        v_target: &[f32],
    ) -> Result<Loss> {
        let MlpShape {
            obs: o,
            hidden: h,
            actions: a,
            activation,
        } = self.shape;
        let m = v_target.len();
        check_len(
            "minibatch observations",
            || format!("[{m}, {o}]"),
            m * o,
            obs.len(),
        )?;
        check_len(
            "minibatch policy targets",
            || format!("[{m}, {a}]"),
            m * a,
            pi_target.len(),
        )?;
        if m == 0 {
            return Err(Error::config("a training minibatch needs at least one row"));
        }
        let par = if self.threads > 1 && m >= PARALLEL_ROWS {
            gemm::Parallelism::Rayon(self.threads)
        } else {
            gemm::Parallelism::None
        };
        let p = &self.params;
        let g = &mut self.grads;
        let s = &mut self.scratch;
        for buf in [
            &mut s.z1, &mut s.a1, &mut s.z2, &mut s.a2, &mut s.dz2, &mut s.dz1,
        ] {
            buf.resize(m * h, 0.0);
        }
        s.logits.resize(m * a, 0.0);
        s.value.resize(m, 0.0);

        // Forward.
        let w1t = MatRef::row_major(&p[W1], h, o).t();
        dense(&mut s.z1, MatRef::row_major(obs, m, o), w1t, &p[B1], par);
        s.a1.copy_from_slice(&s.z1);
        activate(activation, &mut s.a1);
        let lanes = m.div_ceil(LANES) * LANES;
        if lanes == m {
            transpose_into(&s.a1, m, h, &mut s.a1t);
        } else {
            s.a1t.clear();
            s.a1t.resize(h * lanes, 0.0);
            for (i, row) in s.a1.chunks_exact(h).enumerate() {
                for (j, &x) in row.iter().enumerate() {
                    s.a1t[j * lanes + i] = x;
                }
            }
        }
        s.z2t.resize(h * lanes, 0.0);
        let w2 = MatRef::row_major(&p[W2], h, h);
        // z2 = b2 + (a1 W2^T) in `gemm`'s orders (the same bits as before this kernel): the bias
        // added last, or for one row (an epoch's last minibatch can be one) the chain from it.
        let init = if m == 1 {
            Init::Rows(&p[B2])
        } else {
            Init::Zero
        };
        chain_matmul(&mut s.z2t, w2, &s.a1t, lanes, init);
        if lanes == m {
            transpose_into(&s.z2t, h, m, &mut s.z2);
            for row in s.z2.chunks_exact_mut(h) {
                row.iter_mut().zip(&p[B2]).for_each(|(z, &b)| *z += b);
            }
        } else {
            for (i, row) in s.z2.chunks_exact_mut(h).enumerate() {
                for (j, (z, &b)) in row.iter_mut().zip(&p[B2]).enumerate() {
                    let t = s.z2t[j * lanes + i];
                    *z = if m == 1 { t } else { b + t };
                }
            }
        }
        s.a2.copy_from_slice(&s.z2);
        activate(activation, &mut s.a2);
        for (i, row) in s.a2.chunks_exact(h).enumerate() {
            for j in 0..a {
                s.logits[i * a + j] = p[BP][j] + dot(row, &p[WP][j * h..(j + 1) * h]);
            }
            s.value[i] = p[BV][0] + dot(row, &p[WV]);
        }

        // Loss (2-14), and the gradients of its two means with respect to the heads, in place.
        let inv_m = 1.0 / m as f32;
        let (mut value_loss, mut policy_loss) = (0.0f64, 0.0f64);
        for i in 0..m {
            let err = s.value[i] - v_target[i];
            value_loss += (err * err) as f64;
            s.value[i] = 2.0 * err * inv_m;
            let l = &mut s.logits[i * a..(i + 1) * a];
            let pi = &pi_target[i * a..(i + 1) * a];
            // In f64: p sum(pi) - pi cancels where the network already fits the target.
            let max = l.iter().fold(f32::NEG_INFINITY, |x, &y| x.max(y)) as f64;
            let sum: f64 = l.iter().map(|&x| (x as f64 - max).exp()).sum();
            let log_sum = sum.ln();
            let pi_sum: f64 = pi.iter().map(|&t| t as f64).sum();
            let mut ce = 0.0f64;
            for (l, &t) in l.iter_mut().zip(pi) {
                let log_p = *l as f64 - max - log_sum;
                ce -= t as f64 * log_p;
                *l = ((log_p.exp() * pi_sum - t as f64) * inv_m as f64) as f32;
            }
            policy_loss += ce;
        }
        let (dl, dv) = (&s.logits, &s.value);

        // Heads: dWp = dl^T a2, dWv = dv^T a2, their biases; dz2 = dl Wp + dv Wv.
        g[WP].fill(0.0);
        g[WV].fill(0.0);
        for (i, (row, dz)) in
            s.a2.chunks_exact(h)
                .zip(s.dz2.chunks_exact_mut(h))
                .enumerate()
        {
            dz.fill(0.0);
            for j in 0..a {
                let d = dl[i * a + j];
                axpy(d, row, &mut g[WP][j * h..(j + 1) * h]);
                axpy(d, &p[WP][j * h..(j + 1) * h], dz);
            }
            axpy(dv[i], row, &mut g[WV]);
            axpy(dv[i], &p[WV], dz);
        }
        column_sums(dl, a, &mut g[BP]);
        g[BV][0] = dv.iter().sum();
        activation_grad(activation, &s.z2, &s.a2, &mut s.dz2);

        // Layer 2: dW2 = dz2^T a1, db2; dz1 = (dz2 W2) * act'(z1).
        let dz2 = MatRef::row_major(&s.dz2, m, h);
        matmul(
            &mut g[W2],
            dz2.t(),
            MatRef::row_major(&s.a1, m, h),
            false,
            par,
        );
        column_sums(&s.dz2, h, &mut g[B2]);
        matmul(&mut s.dz1, dz2, MatRef::row_major(&p[W2], h, h), false, par);
        activation_grad(activation, &s.z1, &s.a1, &mut s.dz1);

        // Layer 1: dW1 = dz1^T x, db1.
        let dz1 = MatRef::row_major(&s.dz1, m, h);
        matmul(
            &mut g[W1],
            dz1.t(),
            MatRef::row_major(obs, m, o),
            false,
            par,
        );
        column_sums(&s.dz1, h, &mut g[B1]);

        Ok(Loss {
            value: (value_loss / m as f64) as f32,
            policy: (policy_loss / m as f64) as f32,
        })
    }

    /// [`FusedTrainer::loss_and_grads`], then one Adam step (A-5) on the parameters, unless the
    /// loss or a gradient is not finite: then nothing changes and the error says which.
    pub fn step(
        &mut self,
        adam: &mut Adam,
        obs: &[f32],
        pi_target: &[f32],
        v_target: &[f32],
    ) -> Result<Loss> {
        let loss = self
            .loss_and_grads(obs, pi_target, v_target)?
            .check_finite()?;
        adam.update(&mut self.params, &self.grads)?;
        Ok(loss)
    }
}

/// `d *= act'(z)`, with act'(z) written through `a = act(z)` where candle's autograd does:
/// ELU: 1 for z > 0, `a + 1` (= e^z) for z <= 0; ReLU: 1 for z >= 0, else 0; tanh: `1 - a^2`.
fn activation_grad(act: Activation, z: &[f32], a: &[f32], d: &mut [f32]) {
    let it = d.iter_mut().zip(z).zip(a);
    match act {
        Activation::Elu => it.for_each(|((d, &z), &a)| *d *= if z > 0.0 { 1.0 } else { a + 1.0 }),
        Activation::Relu => it.for_each(|((d, &z), _)| *d *= if z >= 0.0 { 1.0 } else { 0.0 }),
        Activation::Tanh => it.for_each(|((d, _), &a)| *d *= 1.0 - a * a),
    }
}

#[inline(always)]
fn dot(x: &[f32], y: &[f32]) -> f32 {
    // Eight partial sums, so the loop vectorizes without reassociating one long chain.
    let mut acc = [0.0f32; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let tail: f32 = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (xs, ys) in xc.zip(yc) {
        for k in 0..8 {
            acc[k] = xs[k].mul_add(ys[k], acc[k]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// `y += alpha x`.
#[inline(always)]
fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = alpha.mul_add(x, *y);
    }
}

/// `out [n] = sum over rows of m [R, n]`.
fn column_sums(m: &[f32], n: usize, out: &mut [f32]) {
    out.fill(0.0);
    for row in m.chunks_exact(n) {
        for (o, &x) in out.iter_mut().zip(row) {
            *o += x;
        }
    }
}

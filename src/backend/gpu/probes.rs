//! Test probes: what the tests (`tests/gpu.rs`, `tests/custom_env.rs`) run on the device beside a
//! search, to check a part of it alone. The evaluate pass on given observations
//! ([`GpuExecutor::evaluate_on_device`], with [`GpuExecutor::poison_evaluation`] to see what it
//! leaves unwritten) and one environment step of given states ([`step_on_device`],
//! [`step_and_observe_on_device`], re-exported at `envs::`). No search uses them.

use super::buffers::Buffers;
use super::device::GpuContext;
use super::layout::{Params, TreeGpu};
use super::pipelines::{Kernel, Pipelines, dispatch};
use super::schedule;
use super::search::GpuExecutor;
use crate::env::BatchEnv;
use crate::error::{Error, Result, check_len};
use crate::forest::Shape;

impl GpuExecutor {
    /// Fills the evaluate pass's outputs and scratch (`eval_prior`, `eval_value`, `mlp_h1`,
    /// `mlp_h2`) with NaN, so that a test sees any value a kernel fails to write.
    pub fn poison_evaluation(&self) {
        let q = &self.ctx.queue;
        for buf in [
            &self.bufs.eval_prior,
            &self.bufs.eval_value,
            &self.bufs.mlp_h1,
            &self.bufs.mlp_h2,
        ] {
            let nan = vec![f32::NAN; (buf.size() / 4) as usize];
            q.write_buffer(buf, 0, bytemuck::cast_slice(&nan));
        }
    }

    /// The evaluate pass alone on `obs` (`[B, O]`, one row per tree): `(priors [B, A], values [B])`.
    /// For parity tests of the device evaluator (e.g. against `Mlp::predict`); leaves the trees'
    /// leaf records changed, so call it between searches only.
    pub fn evaluate_on_device(&mut self, obs: &[f32]) -> Result<(Vec<f32>, Vec<f32>)> {
        let (b, o, a) = (self.trees(), self.bufs.obs, self.bufs.shape.actions);
        check_len(
            "device evaluate obs",
            || format!("[B, O] = [{b}, {o}]"),
            b * o,
            obs.len(),
        )?;
        for tr in self.trees.iter_mut() {
            *tr = TreeGpu {
                leaf_eval: 1,
                ..TreeGpu::default()
            };
        }
        let ctx = &self.ctx;
        ctx.queue
            .write_buffer(&self.bufs.trees, 0, bytemuck::cast_slice(&self.trees));
        ctx.queue
            .write_buffer(&self.bufs.leaf_obs, 0, bytemuck::cast_slice(obs));
        let Some(eval) = schedule::eval_kernels(self.evaluator, self.mlp_kernel) else {
            return Err(Error::config(
                "this GPU search evaluates on the host; it has no evaluate pass of its own",
            ));
        };
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        self.encode(&mut enc, eval);
        let data = ctx.submit_and_read(enc, &[&self.bufs.eval_prior, &self.bufs.eval_value])?;
        Ok((
            bytemuck::cast_slice::<u8, f32>(&data[0])[..b * a].to_vec(),
            bytemuck::cast_slice::<u8, f32>(&data[1])[..b].to_vec(),
        ))
    }
}

/// One environment step of B states on the device: `states` `[B, S]` and `actions` `[B]` in,
/// `(next [B, S], rewards [B], terminated [B])` out. Used to test the shaders against the Rust step.
pub fn step_on_device(
    ctx: &GpuContext,
    env: &dyn BatchEnv,
    states: &[f32],
    actions: &[u32],
) -> Result<(Vec<f32>, Vec<f32>, Vec<bool>)> {
    let (next, rewards, done, _) = step_and_observe_on_device(ctx, env, states, actions)?;
    Ok((next, rewards, done))
}

/// [`step_on_device`], plus the device's observation of each next state, `[B, O]` (what the
/// evaluate pass reads).
#[allow(clippy::type_complexity)]
pub fn step_and_observe_on_device(
    ctx: &GpuContext,
    env: &dyn BatchEnv,
    states: &[f32],
    actions: &[u32],
) -> Result<(Vec<f32>, Vec<f32>, Vec<bool>, Vec<f32>)> {
    let b = actions.len();
    let s = env.state_size();
    check_len(
        "device step states",
        || format!("[B, S] = [{b}, {s}]"),
        b * s,
        states.len(),
    )?;
    let shape = Shape {
        trees: b,
        capacity: 1,
        actions: env.num_actions(),
        state_size: s,
    };
    let bufs = Buffers::new(ctx, shape, env.obs_size(), 1, 1, 0)?;
    let glue = super::envs::env_glue(env)?;
    let pipes = Pipelines::new(ctx, &bufs, &glue, env.name(), &[Kernel::StepBatch], None)?;
    ctx.queue.write_buffer(
        &bufs.params,
        0,
        bytemuck::bytes_of(&Params::for_env(env, shape)),
    );
    // Both are forest arrays (N = 1), so they go in the context's layout.
    let layout = bufs.forest_layout;
    let states = layout.to_device(bytemuck::cast_slice(states), b, 1);
    let actions = layout.to_device(actions, b, 1);
    ctx.queue
        .write_buffer(&bufs.state, 0, bytemuck::cast_slice(&states));
    ctx.queue
        .write_buffer(&bufs.action_from_parent, 0, bytemuck::cast_slice(&actions));
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        bufs.bind(&mut pass);
        dispatch(&mut pass, &pipes, Kernel::StepBatch, b, 0, ctx);
    }
    let data = ctx.submit_and_read(enc, &[&bufs.leaf_state, &bufs.trees, &bufs.leaf_obs])?;
    let next = bytemuck::cast_slice::<u8, f32>(&data[0])[..b * s].to_vec();
    let trees: &[TreeGpu] = bytemuck::cast_slice(&data[1]);
    let rewards = trees.iter().take(b).map(|t| t.leaf_reward).collect();
    let done = trees.iter().take(b).map(|t| t.leaf_done != 0).collect();
    let obs = bytemuck::cast_slice::<u8, f32>(&data[2])[..b * env.obs_size()].to_vec();
    Ok((next, rewards, done, obs))
}

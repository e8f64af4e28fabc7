//! The WGSL environments: each environment that has one gives its WGSL twin ([`BatchEnv::wgsl`];
//! the built-ins' are `shaders/envs/*.wgsl`), glued here into the phase shaders, and a batch-step kernel (`step_batch` in `shaders/expand.wgsl`)
//! that steps B given states on the device, for parity tests against the Rust step.

use super::buffers::{Buffers, Params, TreeGpu};
use super::device::GpuContext;
use super::layout::S_MAX;
use super::pipelines::{Kernel, Pipelines, dispatch};
use crate::env::{BatchEnv, RewardVariant, WgslEnv};
use crate::error::{Error, Result};
use crate::forest::Shape;

/// `sin_cos`, `wrap_angle`, `clip`: shared by the environment shaders.
pub const MATH_WGSL: &str = include_str!("../../../shaders/envs/math.wgsl");

/// The WGSL twin of `env` ([`BatchEnv::wgsl`]), or an error saying that it has none.
pub fn env_source(env: &dyn BatchEnv) -> Result<WgslEnv> {
    env.wgsl().ok_or_else(|| {
        Error::config(format!(
            "environment `{}` has no WGSL step (`BatchEnv::wgsl`), so the GPU backend cannot run it; use the CPU backend, or `auto`, which picks it",
            env.name()
        ))
    })
}

/// The environment part of every phase shader: the math helpers, the environment, and
/// `env_step(s, a) -> Step` / `env_observe(s) -> State` bound to it and its reward variant.
pub fn env_glue(env: &dyn BatchEnv) -> Result<String> {
    let WgslEnv {
        source: src,
        prefix,
    } = env_source(env)?;
    if env.state_size() > S_MAX || env.obs_size() > S_MAX {
        return Err(Error::config(format!(
            "environment `{}` has S = {} and O = {}; the GPU backend allows at most {S_MAX} each",
            env.name(),
            env.state_size(),
            env.obs_size()
        )));
    }
    Ok(format!(
        "{MATH_WGSL}\n{src}\n\
         fn env_step(s: State, a: u32) -> Step {{ return {prefix}_step(s, a, P.reward_norm != 0u); }}\n\
         fn env_observe(s: State) -> State {{ return {prefix}_observe(s); }}\n"
    ))
}

/// The uniform block's environment fields for `env` (the rest as in `Params::default`).
pub fn env_params(env: &dyn BatchEnv, shape: Shape) -> Params {
    Params {
        b: shape.trees as u32,
        n: shape.capacity as u32,
        a: shape.actions as u32,
        s: shape.state_size as u32,
        o: env.obs_size() as u32,
        inf: f32::INFINITY,
        uniform_prior: 1.0 / shape.actions as f32,
        reward_norm: (env.reward_variant() == RewardVariant::Norm) as u32,
        table_len: super::buffers::TABLE_LEN as u32,
        ..Params::default()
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
    crate::error::check_len(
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
    let pipes = Pipelines::new(ctx, &bufs, env, &[Kernel::StepBatch], None)?;
    ctx.queue
        .write_buffer(&bufs.params, 0, bytemuck::bytes_of(&env_params(env, shape)));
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

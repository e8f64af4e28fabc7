//! The forest and per-tree buffers on the device, their shapes, and the one bind group every pass
//! shares (the binding numbers of `shaders/common.wgsl`).
//!
//! | binding | buffer | shape | type |
//! | --- | --- | --- | --- |
//! | 0 | params | one [`Params`] | uniform |
//! | 1 | state | [B, N, S] | f32 |
//! | 2 | parent | [B, N] | i32 (-1 at the root) |
//! | 3 | action_from_parent | [B, N] | u32 |
//! | 4 | node_visits | [B, N] | u32 |
//! | 5 | raw_value | [B, N] | f32 |
//! | 6 | terminal | [B, N] | u32 |
//! | 7 | child | [B, N, A] | i32 (-1 unexpanded) |
//! | 8 | prior | [B, N, A] | f32 |
//! | 9 | reward | [B, N, A] | f32 |
//! | 10 | edge_visits | [B, N, A] | u32 |
//! | 11 | edge_value_sum | [B, N, A] | f32 |
//! | 12 | next_free | [B] | u32 |
//! | 13 | trees | [B] [`TreeGpu`] | struct |
//! | 14 | leaf_state | [B, S] | f32 (the expanded/advanced next state; reset input) |
//! | 15 | leaf_obs | [B, O] | f32 (the evaluator's input) |
//! | 16 | eval_prior | [B, A] | f32 |
//! | 17 | eval_value | [B] | f32 |
//! | 18 | tables | [2, T] | f32: ln n and sqrt n for n < T, as the host computes them |
//! | 19 | out | [B, 5A + 1] | f32: the root summary (see `shaders/summary.wgsl`) |
//! | 20 | weights | [W] | f32: MLP parameters, `eval::mlp::PARAM_NAMES` order |
//! | 21 | remap | [B, N] | i32: reroot scratch |

use super::device::GpuContext;
use crate::error::{Error, Result};
use crate::forest::{Forest, NONE, Shape};
use bytemuck::{Pod, Zeroable};

/// Storage buffers in the bind group (bindings 1..=21).
pub const STORAGE_BUFFERS: u32 = 21;

/// Entries of each of the ln and sqrt tables.
pub const TABLE_LEN: usize = 1 << 16;

/// The uniform block of every pass (`struct Params` in `shaders/common.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Params {
    pub b: u32,
    pub n: u32,
    pub a: u32,
    pub s: u32,
    pub o: u32,
    pub formula: u32,
    pub bias: u32,
    pub q_init: u32,
    pub q_norm: u32,
    pub max_depth: u32,
    pub gamma: f32,
    pub uniform_prior: f32,
    pub inf: f32,
    pub hidden: u32,
    pub activation: u32,
    pub table_len: u32,
    pub adaptive: u32,
    pub n_min: u32,
    pub n_max: u32,
    pub baseline_kind: u32,
    pub baseline_rate: f32,
    pub reward_norm: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// One tree's record on the device (`struct Tree` in `shaders/common.wgsl`): the GPU mirror of the
/// in-search fields of `search::TreeStat`, plus the current leaf.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TreeGpu {
    pub c: f32,
    pub shift: f32,
    pub inv_scale: f32,
    pub sims_wanted: u32,
    pub sims_done: u32,
    pub return_mean: f32,
    pub return_m2: f32,
    pub q_min: f32,
    pub q_max: f32,
    pub overflow: u32,
    pub active: u32,
    pub leaf_node: u32,
    pub leaf_action: u32,
    pub leaf_kind: u32,
    pub leaf_child: i32,
    pub leaf_done: u32,
    pub leaf_eval: u32,
    pub leaf_reward: f32,
    pub base_done: u32,
    pub n_adt: u32,
    pub variance: f32,
    pub variance_ratio: f32,
    pub baseline: f32,
    pub baseline_count: u32,
}

/// The device-resident forest and scratch buffers, with the bind group over all of them.
pub struct Buffers {
    pub shape: Shape,
    pub obs: usize,
    pub params: wgpu::Buffer,
    pub state: wgpu::Buffer,
    pub parent: wgpu::Buffer,
    pub action_from_parent: wgpu::Buffer,
    pub node_visits: wgpu::Buffer,
    pub raw_value: wgpu::Buffer,
    pub terminal: wgpu::Buffer,
    pub child: wgpu::Buffer,
    pub prior: wgpu::Buffer,
    pub reward: wgpu::Buffer,
    pub edge_visits: wgpu::Buffer,
    pub edge_value_sum: wgpu::Buffer,
    pub next_free: wgpu::Buffer,
    pub trees: wgpu::Buffer,
    pub leaf_state: wgpu::Buffer,
    pub leaf_obs: wgpu::Buffer,
    pub eval_prior: wgpu::Buffer,
    pub eval_value: wgpu::Buffer,
    pub tables: wgpu::Buffer,
    pub out: wgpu::Buffer,
    pub weights: wgpu::Buffer,
    pub remap: wgpu::Buffer,
    pub layout: wgpu::BindGroupLayout,
    pub bind_group: wgpu::BindGroup,
}

/// The largest number of f32/u32 cells of one buffer: `B * N * max(A, S)` (and the [B, 5A + 1]
/// summary).
fn largest_cells(shape: Shape) -> u64 {
    let (b, n) = (shape.trees as u64, shape.capacity as u64);
    let per = shape.actions.max(shape.state_size) as u64;
    (b * n * per).max(b * (5 * shape.actions as u64 + 1))
}

/// Checks that the forest fits the device's buffer limits; the error names the largest B x N.
pub fn check_fits(ctx: &GpuContext, shape: Shape, weights: usize) -> Result<()> {
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    let per = 4 * shape.actions.max(shape.state_size) as u64;
    let bytes = 4 * largest_cells(shape);
    if bytes > limit {
        return Err(Error::config(format!(
            "B x N = {} x {} = {} nodes is too large for GPU adapter {}: its largest storage buffer is {} bytes, and a node takes {} bytes in the [B, N, {}] arrays, so B x N may be at most {}; lower the number of trees or `capacity`, or use the CPU backend",
            shape.trees,
            shape.capacity,
            shape.trees as u64 * shape.capacity as u64,
            ctx.adapter.name,
            limit,
            per,
            shape.actions.max(shape.state_size),
            limit / per
        )));
    }
    if 4 * weights as u64 > limit {
        return Err(Error::config(format!(
            "the network's {weights} parameters do not fit one storage buffer of GPU adapter {} ({limit} bytes)",
            ctx.adapter.name
        )));
    }
    let need = STORAGE_BUFFERS;
    let have = ctx.limits.max_storage_buffers_per_shader_stage;
    if have < need {
        return Err(Error::config(format!(
            "GPU adapter {} binds {have} storage buffers per shader stage; grove's search needs {need}",
            ctx.adapter.name
        )));
    }
    let groups = (shape.trees as u64).div_ceil(64);
    let max_groups = ctx.limits.max_compute_workgroups_per_dimension as u64;
    if groups > max_groups * max_groups {
        return Err(Error::config(format!(
            "B = {} trees exceed what GPU adapter {} can dispatch",
            shape.trees, ctx.adapter.name
        )));
    }
    Ok(())
}

impl Buffers {
    /// Buffers for `shape` (every tree one unevaluated root with zero state), O = `obs`, and a
    /// weight buffer of `weights` floats (at least one).
    pub fn new(ctx: &GpuContext, shape: Shape, obs: usize, weights: usize) -> Result<Self> {
        check_fits(ctx, shape, weights)?;
        let Shape {
            trees: b,
            capacity: n,
            actions: a,
            state_size: s,
        } = shape;
        let mut tables = vec![0f32; 2 * TABLE_LEN];
        for i in 0..TABLE_LEN {
            tables[i] = (i as f32).ln();
            tables[TABLE_LEN + i] = (i as f32).sqrt();
        }
        let layout_entries: Vec<wgpu::BindGroupLayoutEntry> = (0..=STORAGE_BUFFERS)
            .map(|i| wgpu::BindGroupLayoutEntry {
                binding: i,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: if i == 0 {
                        wgpu::BufferBindingType::Uniform
                    } else {
                        wgpu::BufferBindingType::Storage { read_only: false }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("grove forest"),
                entries: &layout_entries,
            });
        let params = ctx.uniform("params", &Params::default());
        let state = ctx.storage("state", &vec![0f32; b * n * s]);
        let parent = ctx.storage("parent", &vec![NONE; b * n]);
        let action_from_parent = ctx.storage("action_from_parent", &vec![0u32; b * n]);
        let node_visits = ctx.storage("node_visits", &vec![0u32; b * n]);
        let raw_value = ctx.storage("raw_value", &vec![0f32; b * n]);
        let terminal = ctx.storage("terminal", &vec![0u32; b * n]);
        let child = ctx.storage("child", &vec![NONE; b * n * a]);
        let prior = ctx.storage("prior", &vec![0f32; b * n * a]);
        let reward = ctx.storage("reward", &vec![0f32; b * n * a]);
        let edge_visits = ctx.storage("edge_visits", &vec![0u32; b * n * a]);
        let edge_value_sum = ctx.storage("edge_value_sum", &vec![0f32; b * n * a]);
        let next_free = ctx.storage("next_free", &vec![1u32; b]);
        let trees = ctx.storage("trees", &vec![TreeGpu::default(); b]);
        let leaf_state = ctx.storage("leaf_state", &vec![0f32; b * s]);
        let leaf_obs = ctx.storage("leaf_obs", &vec![0f32; b * obs]);
        let eval_prior = ctx.storage("eval_prior", &vec![0f32; b * a]);
        let eval_value = ctx.storage("eval_value", &vec![0f32; b]);
        let tables = ctx.storage("tables", &tables);
        let out = ctx.storage("out", &vec![0f32; b * (5 * a + 1)]);
        let weights = ctx.storage("weights", &vec![0f32; weights.max(1)]);
        let remap = ctx.storage("remap", &vec![NONE; b * n]);
        let all = [
            &params,
            &state,
            &parent,
            &action_from_parent,
            &node_visits,
            &raw_value,
            &terminal,
            &child,
            &prior,
            &reward,
            &edge_visits,
            &edge_value_sum,
            &next_free,
            &trees,
            &leaf_state,
            &leaf_obs,
            &eval_prior,
            &eval_value,
            &tables,
            &out,
            &weights,
            &remap,
        ];
        let entries: Vec<wgpu::BindGroupEntry> = all
            .iter()
            .enumerate()
            .map(|(i, buf)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: buf.as_entire_binding(),
            })
            .collect();
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("grove forest"),
            layout: &layout,
            entries: &entries,
        });
        Ok(Buffers {
            shape,
            obs,
            params,
            state,
            parent,
            action_from_parent,
            node_visits,
            raw_value,
            terminal,
            child,
            prior,
            reward,
            edge_visits,
            edge_value_sum,
            next_free,
            trees,
            leaf_state,
            leaf_obs,
            eval_prior,
            eval_value,
            tables,
            out,
            weights,
            remap,
            layout,
            bind_group,
        })
    }

    /// The whole forest, copied back to the host (for tests and debugging; a search never needs it).
    pub fn download(&self, ctx: &GpuContext) -> Result<Forest> {
        let enc = ctx.device.create_command_encoder(&Default::default());
        let bufs = [
            &self.state,
            &self.parent,
            &self.action_from_parent,
            &self.node_visits,
            &self.raw_value,
            &self.terminal,
            &self.child,
            &self.prior,
            &self.reward,
            &self.edge_visits,
            &self.edge_value_sum,
            &self.next_free,
        ];
        let data = ctx.submit_and_read(enc, &bufs)?;
        let mut forest = Forest::new(self.shape);
        let t = forest.trees_mut();
        fn copy<T: Pod>(dst: &mut [T], src: &[u8]) {
            dst.copy_from_slice(&bytemuck::cast_slice::<u8, T>(src)[..dst.len()]);
        }
        copy(t.state, &data[0]);
        copy(t.parent, &data[1]);
        copy(t.action_from_parent, &data[2]);
        copy(t.node_visits, &data[3]);
        copy(t.raw_value, &data[4]);
        copy(t.terminal, &data[5]);
        copy(t.child, &data[6]);
        copy(t.prior, &data[7]);
        copy(t.reward, &data[8]);
        copy(t.edge_visits, &data[9]);
        copy(t.edge_value_sum, &data[10]);
        copy(t.next_free, &data[11]);
        Ok(forest)
    }
}

//! One compute pipeline per kernel, all sharing the forest's bind group layout. Each phase shader
//! is compiled as the layout's generated prelude ([`super::layout::wgsl_prelude`]: constants,
//! codes, structs, bindings) + `common.wgsl` + the environment (see [`super::envs::env_glue`]) +
//! the phase file.

use super::buffers::Buffers;
use super::device::GpuContext;
use super::layout::{WORKGROUP, lanes_constants, wgsl_prelude};
use crate::error::{Error, Result};
use crate::eval::MlpShape;
use std::collections::HashMap;

/// `shaders/common.wgsl`: the helpers every pass shares.
pub const COMMON_WGSL: &str = include_str!("../../../shaders/common.wgsl");
/// `shaders/rng.wgsl`: `grove::rng`'s hash in 32-bit WGSL.
pub const RNG_WGSL: &str = include_str!("../../../shaders/rng.wgsl");
/// `shaders/select.wgsl`: step 1, the tree policy's walk.
pub const SELECT_WGSL: &str = include_str!("../../../shaders/select.wgsl");
/// `shaders/gumbel.wgsl`: the Gumbel tree policy (`search::gumbel`), used by select.
pub const GUMBEL_WGSL: &str = include_str!("../../../shaders/gumbel.wgsl");
/// `shaders/expand.wgsl`: step 2, the environment step and the new node.
pub const EXPAND_WGSL: &str = include_str!("../../../shaders/expand.wgsl");
/// `shaders/evaluate.wgsl`: step 3, the uniform evaluator and the MLP.
pub const EVALUATE_WGSL: &str = include_str!("../../../shaders/evaluate.wgsl");
/// `shaders/mlp.wgsl`: step 3 with the MLP as batched passes over all trees (a tiled GEMM).
pub const MLP_WGSL: &str = include_str!("../../../shaders/mlp.wgsl");
/// `shaders/mlp_lanes.wgsl`: the MLP's hidden layer one thread per tree with the k steps written
/// out for the network's width (a software adapter's kernel).
pub const MLP_LANES_WGSL: &str = include_str!("../../../shaders/mlp_lanes.wgsl");
/// `shaders/backup.wgsl`: step 4, the backup and adaptive n_MCTS (4-1).
pub const BACKUP_WGSL: &str = include_str!("../../../shaders/backup.wgsl");
/// `shaders/summary.wgsl`: a search's first and last passes.
pub const SUMMARY_WGSL: &str = include_str!("../../../shaders/summary.wgsl");
/// `shaders/forest.wgsl`: reset and tree reuse.
pub const FOREST_WGSL: &str = include_str!("../../../shaders/forest.wgsl");
/// `shaders/simulate.wgsl`: phases fused into fewer dispatches (up to `SIM_CHUNK` uniform
/// simulations in one; backup, select and expand between two MLP evaluations in one).
pub const SIMULATE_WGSL: &str = include_str!("../../../shaders/simulate.wgsl");

/// Every kernel grove dispatches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// `select_leaf`: every tree walks to its leaf.
    Select,
    /// `expand`: the leaf edges' environment step and new nodes.
    Expand,
    /// `root_prepare`: flags and observes the roots that need an evaluation.
    RootPrepare,
    /// `step_batch`: one environment step of B given states (parity tests).
    StepBatch,
    /// `model_prepare`: flags the expanding trees and gathers their leaves' states for a model on
    /// the host.
    ModelPrepare,
    /// `expand_model`: stores the host model's step as the new node.
    ExpandModel,
    /// `evaluate_uniform`: pi = 1/A, V = 0.
    EvaluateUniform,
    /// `evaluate_mlp`: the MLP, one workgroup per tree.
    EvaluateMlp,
    /// `evaluate_mlp_rows`: the MLP, one thread per tree (h <= 128).
    EvaluateMlpRows,
    /// `mlp_input`: the MLP's first layer for every tree, one thread per hidden unit.
    MlpInput,
    /// `mlp_hidden_tiled`: the MLP's second layer for all trees, a GEMM in 64 x 64 tiles staged in
    /// workgroup memory.
    MlpHiddenTiled,
    /// `mlp_hidden_rows`: the same GEMM with one thread per tree and 16 units, no workgroup
    /// memory.
    MlpHiddenRows,
    /// `mlp_hidden_lanes` (`shaders/mlp_lanes.wgsl`): the MLP's second layer one thread per
    /// tree, 16 units per dispatch and h / 16 dispatches, compiled for the network's shape.
    MlpHiddenLanes,
    /// `mlp_heads`: the MLP's heads and softmax, 64 trees per workgroup.
    MlpHeads,
    /// `backup`: the value up the path; adaptive n_MCTS at the end of the n_base phase.
    Backup,
    /// `begin`: stores root evaluations, mixes root noise, starts min-max extremes.
    Begin,
    /// `summary`: the root summary row of every tree.
    Summary,
    /// `reset_roots`: fresh roots where the host's mask says.
    ResetRoots,
    /// `advance`: the root step and tree reuse.
    Advance,
    /// Up to `SIM_CHUNK` simulations of a search in one dispatch (`simulate.wgsl`), uniform
    /// evaluator.
    SimulateUniform,
    /// `wave_step`: backup of this wave, select and expand of the next (`simulate.wgsl`), after
    /// a per-tree evaluate kernel.
    WaveStep,
    /// `wave_step_heads`: the MLP's heads, then [`Kernel::WaveStep`]'s three (`simulate.wgsl`),
    /// after the batched MLP's input and hidden passes.
    WaveStepHeads,
}

impl Kernel {
    /// (shader file, its source files in order, entry point).
    fn source(self) -> (&'static str, &'static [&'static str], &'static str) {
        const SIMULATE: &[&str] = &[
            GUMBEL_WGSL,
            SELECT_WGSL,
            EXPAND_WGSL,
            EVALUATE_WGSL,
            MLP_WGSL,
            BACKUP_WGSL,
            SIMULATE_WGSL,
        ];
        match self {
            Kernel::Select => ("select.wgsl", &[GUMBEL_WGSL, SELECT_WGSL], "select_leaf"),
            Kernel::Expand => ("expand.wgsl", &[EXPAND_WGSL], "expand"),
            Kernel::RootPrepare => ("expand.wgsl", &[EXPAND_WGSL], "root_prepare"),
            Kernel::StepBatch => ("expand.wgsl", &[EXPAND_WGSL], "step_batch"),
            Kernel::ModelPrepare => ("expand.wgsl", &[EXPAND_WGSL], "model_prepare"),
            Kernel::ExpandModel => ("expand.wgsl", &[EXPAND_WGSL], "expand_model"),
            Kernel::EvaluateUniform => ("evaluate.wgsl", &[EVALUATE_WGSL], "evaluate_uniform"),
            Kernel::EvaluateMlp => ("evaluate.wgsl", &[EVALUATE_WGSL], "evaluate_mlp"),
            Kernel::EvaluateMlpRows => ("evaluate.wgsl", &[EVALUATE_WGSL], "evaluate_mlp_rows"),
            Kernel::MlpInput => ("mlp.wgsl", &[EVALUATE_WGSL, MLP_WGSL], "mlp_input"),
            Kernel::MlpHiddenTiled => ("mlp.wgsl", &[EVALUATE_WGSL, MLP_WGSL], "mlp_hidden_tiled"),
            Kernel::MlpHiddenRows => ("mlp.wgsl", &[EVALUATE_WGSL, MLP_WGSL], "mlp_hidden_rows"),
            Kernel::MlpHiddenLanes => (
                "mlp_lanes.wgsl",
                &[EVALUATE_WGSL, MLP_LANES_WGSL],
                "mlp_hidden_lanes",
            ),
            Kernel::MlpHeads => ("mlp.wgsl", &[EVALUATE_WGSL, MLP_WGSL], "mlp_heads"),
            Kernel::Backup => ("backup.wgsl", &[BACKUP_WGSL], "backup"),
            Kernel::Begin => ("summary.wgsl", &[SUMMARY_WGSL], "begin"),
            Kernel::Summary => ("summary.wgsl", &[SUMMARY_WGSL], "summary"),
            Kernel::ResetRoots => ("forest.wgsl", &[FOREST_WGSL], "reset_roots"),
            Kernel::Advance => ("forest.wgsl", &[FOREST_WGSL], "advance"),
            Kernel::SimulateUniform => ("simulate.wgsl", SIMULATE, "simulate_uniform"),
            Kernel::WaveStep => ("simulate.wgsl", SIMULATE, "wave_step"),
            Kernel::WaveStepHeads => ("simulate.wgsl", SIMULATE, "wave_step_heads"),
        }
    }

    /// Workgroups of one dispatch over `b` trees (and an MLP of hidden width `h`): one thread per
    /// tree in workgroups of `WORKGROUP`, except where the kernel's docs say otherwise
    /// ([`Kernel::MlpHiddenLanes`] runs h / 16 dispatches of this size).
    fn groups(self, b: usize, h: usize) -> u64 {
        let (b, h, wg) = (b as u64, h.max(1) as u64, WORKGROUP as u64);
        match self {
            Kernel::EvaluateMlp => b,
            Kernel::MlpInput => (b * h).div_ceil(wg),
            Kernel::MlpHiddenTiled => b.div_ceil(64) * h.div_ceil(64),
            Kernel::MlpHiddenRows => b.div_ceil(wg) * h.div_ceil(16),
            _ => b.div_ceil(wg),
        }
    }

    /// `shaders/mlp_lanes.wgsl`'s kernels: compiled for one network's shape, with immediates.
    pub const LANES: [Kernel; 1] = [Kernel::MlpHiddenLanes];

    /// The kernels a search may dispatch (compiled when a GPU executor is made; and
    /// [`Kernel::LANES`] where the executor runs them).
    pub const SEARCH: [Kernel; 18] = [
        Kernel::Select,
        Kernel::Expand,
        Kernel::RootPrepare,
        Kernel::EvaluateUniform,
        Kernel::EvaluateMlp,
        Kernel::EvaluateMlpRows,
        Kernel::MlpInput,
        Kernel::MlpHiddenTiled,
        Kernel::MlpHiddenRows,
        Kernel::MlpHeads,
        Kernel::Backup,
        Kernel::Begin,
        Kernel::Summary,
        Kernel::ResetRoots,
        Kernel::Advance,
        Kernel::SimulateUniform,
        Kernel::WaveStep,
        Kernel::WaveStepHeads,
    ];

    /// The kernels a search with a model on the host dispatches (`schedule::model_steps`).
    pub const MODEL: [Kernel; 8] = [
        Kernel::Select,
        Kernel::RootPrepare,
        Kernel::ModelPrepare,
        Kernel::ExpandModel,
        Kernel::Backup,
        Kernel::Begin,
        Kernel::Summary,
        Kernel::ResetRoots,
    ];
}

/// Compiled pipelines by kernel.
pub struct Pipelines {
    map: HashMap<Kernel, wgpu::ComputePipeline>,
}

impl Pipelines {
    /// Compiles the shaders `kernels` need with `glue`, the environment's part of every shader
    /// (`envs::env_glue`, or `envs::host_model_glue`, for the problem called `what`), and for
    /// [`Kernel::MlpHiddenLanes`] the network `mlp`; an error names the shader file.
    pub fn new(
        ctx: &GpuContext,
        bufs: &Buffers,
        glue: &str,
        what: &str,
        kernels: &[Kernel],
        mlp: Option<MlpShape>,
    ) -> Result<Self> {
        let prelude = wgsl_prelude(bufs.forest_layout);
        let pipeline_layout = |immediate_size| {
            ctx.device
                .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: Some("grove"),
                    bind_group_layouts: &[Some(&bufs.layouts[0]), Some(&bufs.layouts[1])],
                    immediate_size,
                })
        };
        let layout = pipeline_layout(0);
        let mut lanes_layout = None;
        let mut modules: HashMap<&'static str, wgpu::ShaderModule> = HashMap::new();
        let mut map = HashMap::new();
        for &k in kernels {
            let (file, parts, entry) = k.source();
            let lanes = Kernel::LANES.contains(&k);
            let layout = if lanes {
                lanes_layout.get_or_insert_with(|| pipeline_layout(LANES_IMMEDIATES))
            } else {
                &layout
            };
            if !modules.contains_key(file) {
                let constants = match (lanes, mlp) {
                    (true, Some(m)) => lanes_constants(m.obs, m.hidden, m.actions),
                    (true, None) => {
                        return Err(Error::config(format!(
                            "the GPU kernel `{entry}` is compiled for a network; none was given"
                        )));
                    }
                    (false, _) => String::new(),
                };
                let full = format!(
                    "{prelude}\n{constants}{COMMON_WGSL}\n{RNG_WGSL}\n{glue}\n{}",
                    parts.join("\n")
                );
                let name = format!("shaders/{file} (with {what})");
                modules.insert(file, ctx.shader(&name, &full)?);
            }
            let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
            let pipe = ctx
                .device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: Some(layout),
                    module: &modules[file],
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                });
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(Error::config(format!(
                    "GPU shader `shaders/{file}` entry `{entry}` failed to build: {e}"
                )));
            }
            map.insert(k, pipe);
        }
        Ok(Pipelines { map })
    }

    /// The pipeline of kernel `k` (compiled by `new`).
    pub fn get(&self, k: Kernel) -> &wgpu::ComputePipeline {
        &self.map[&k]
    }
}

/// Bytes of `mlp_lanes.wgsl`'s immediates (`LanesBlock`: the first unit, u32).
const LANES_IMMEDIATES: u32 = 4;

/// Units of one `mlp_hidden_lanes` dispatch (`LANE_UNITS` in `shaders/mlp_lanes.wgsl`).
const LANE_UNITS: usize = 16;

/// Records kernel `k` over `b` trees (with an MLP of hidden width `h`, 0 without) into `pass` (the
/// bind group already set). Workgroups past 65535 go into a second dimension (the kernels fold
/// `workgroup_id` back into one index). [`Kernel::MlpHiddenLanes`] is h / 16 dispatches, each
/// with its first unit in the immediates.
pub fn dispatch(
    pass: &mut wgpu::ComputePass<'_>,
    pipes: &Pipelines,
    k: Kernel,
    b: usize,
    h: usize,
    ctx: &GpuContext,
) {
    pass.set_pipeline(pipes.get(k));
    let groups = k.groups(b, h).min(u32::MAX as u64) as u32;
    let max = ctx.limits.max_compute_workgroups_per_dimension.max(1);
    let x = groups.min(max);
    let y = groups.div_ceil(x.max(1)).max(1);
    if k == Kernel::MlpHiddenLanes {
        for col0 in (0..h).step_by(LANE_UNITS) {
            pass.set_immediates(0, bytemuck::bytes_of(&(col0 as u32)));
            pass.dispatch_workgroups(x.max(1), y, 1);
        }
    } else {
        pass.dispatch_workgroups(x.max(1), y, 1);
    }
}

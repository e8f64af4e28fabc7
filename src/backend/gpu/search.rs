//! The GPU search driver: the forest stays on the device between searches (tree reuse included);
//! per search the host uploads each tree's constants (c from the schedule and the normalizer, exactly
//! as `search::begin_search` computes them), records every simulation into one command encoder
//! (with the uniform evaluator as dispatches of `SIM_CHUNK` simulations each, fewer on a software
//! adapter, `shaders/simulate.wgsl`; with the MLP, per wave its passes and one fused step),
//! submits once, and reads back only the root summary `[B, 6A + 2]`, the per-tree records `[B]` and
//! `next_free` `[B]`. The action, pi_hat (2-13) or Gumbel's improved policy, and the entropy are
//! derived on the host with the same
//! functions as the CPU backend, and the normalizer and decision count are updated as
//! `search::finish_search` does.

use super::super::{Executor, ExecutorInfo, PhaseTimes, Transition};
use super::buffers::{Buffers, Params, TreeGpu};
use super::device::GpuContext;
use super::envs::env_params;
use super::layout as code;
use super::limits::{self, LoopShape};
use super::pipelines::{Kernel, MlpKernel, Pipelines, dispatch};
use crate::env::BatchEnv;
use crate::error::{Error, Result, check_len};
use crate::eval::{Activation, DeviceEvaluator, Evaluator, Mlp, MlpShape};
use crate::forest::{self, Forest, Shape};
use crate::search::{
    self, Baseline, ForestStats, Formula, QInit, QNorm, Results, SearchConfig, Simulations,
    TieBreak, gumbel,
};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::Arc;

/// The evaluator of the device's evaluate pass (from [`Evaluator::device`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GpuEvaluator {
    /// pi = 1/A, V = 0 (`eval::UniformEvaluator`).
    Uniform,
    /// The two-headed MLP; its weights are uploaded whenever the network's generation changes.
    Mlp(MlpShape),
    /// An evaluator without a shader, run on the host: each wave's leaves are read back,
    /// evaluated, and their outputs written to the device (one round trip per simulation).
    Host,
}

/// One step of a search's schedule on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    /// A kernel over all trees.
    Run(Kernel),
    /// The host evaluates the flagged leaves (`Tree::leaf_eval`) of simulation `Some(i)`, or the
    /// unevaluated roots (`None`).
    HostEval(Option<u32>),
}

/// The hidden width of the batched MLP passes (`shaders/mlp.wgsl`): their activation buffers' and
/// dispatches' size; 0 where they do not run.
fn batched_hidden(evaluator: GpuEvaluator, kernel: MlpKernel) -> usize {
    match (evaluator, kernel) {
        (GpuEvaluator::Mlp(m), MlpKernel::Tiled | MlpKernel::Lanes | MlpKernel::Rows) => m.hidden,
        _ => 0,
    }
}

/// The kernels an executor compiles: every search kernel, and [`Kernel::LANES`] (compiled for the
/// network's shape) where `kernel` is [`MlpKernel::Lanes`].
fn search_kernels(evaluator: GpuEvaluator, kernel: MlpKernel) -> (Vec<Kernel>, Option<MlpShape>) {
    let mut ks = Kernel::SEARCH.to_vec();
    match evaluator {
        GpuEvaluator::Mlp(m) if kernel == MlpKernel::Lanes => {
            ks.extend(Kernel::LANES);
            (ks, Some(m))
        }
        _ => (ks, None),
    }
}

impl GpuEvaluator {
    /// Floats of the weight buffer.
    fn weights(&self) -> usize {
        match *self {
            GpuEvaluator::Uniform | GpuEvaluator::Host => 1,
            GpuEvaluator::Mlp(m) => code::mlp_weights(m.obs, m.hidden, m.actions),
        }
    }
}

/// What bounds a forest's capacity on this device: nothing, or on a software adapter its loop
/// limit (`limits`), for the loops of `env` searched with `cfg`.
#[derive(Clone, Copy, Debug)]
struct CapacityBound {
    /// The sizes the loop bounds depend on.
    loops: LoopShape,
    /// The most nodes per tree (`usize::MAX` on hardware).
    max: usize,
    /// The adapter is a software one (the bound applies).
    software: bool,
}

impl CapacityBound {
    /// The bound for `env` and `cfg` on `ctx`, with the MLP's heads run per tree at the end of each
    /// wave when `heads_hidden` > 0 (`wave_step_heads`, the batched MLP of that hidden width).
    fn new(ctx: &GpuContext, env: &dyn BatchEnv, cfg: &SearchConfig, heads_hidden: usize) -> Self {
        let k = match cfg.simulations {
            Simulations::Adaptive {
                baseline: Baseline::Window { k },
                ..
            } => k,
            _ => 0,
        };
        let a = env.num_actions() as u64;
        let loops = LoopShape {
            a,
            s: env.state_size() as u64,
            o: env.obs_size() as u64,
            k: k as u64,
            max_depth: cfg.max_depth as u64,
            heads: limits::LoopShape::heads(heads_hidden as u64, a),
        };
        let software = ctx.adapter.software;
        let max = if software {
            limits::max_capacity(&loops)
        } else {
            usize::MAX
        };
        CapacityBound {
            loops,
            max,
            software,
        }
    }

    /// The capacity to start with: `cfg`'s, or where that passes the bound, the bound for a
    /// growing forest that can still hold one search; otherwise an error naming the limit.
    fn start(&self, ctx: &GpuContext, cfg: &SearchConfig) -> Result<usize> {
        let wanted = cfg.resolved_capacity();
        let one_search = cfg.simulations.max_per_search() as usize + 1;
        if wanted > self.max && cfg.grows() && one_search <= self.max {
            return Ok(self.max);
        }
        self.check(ctx, wanted)?;
        Ok(wanted)
    }

    /// An error naming the limit where `capacity` passes the bound (a forest loaded from a
    /// checkpoint, say).
    fn check(&self, ctx: &GpuContext, capacity: usize) -> Result<()> {
        if capacity <= self.max {
            return Ok(());
        }
        let l = &self.loops;
        Err(Error::config(format!(
            "GPU adapter {} is a software adapter, and grove keeps every shader invocation within Mesa llvmpipe's {} loop iterations (past them llvmpipe ends the loops silently); with A = {}, S = {} and max_depth = {} a tree may hold at most {} nodes there, and this forest needs {capacity} per tree; lower n_MCTS or `capacity` (or max_depth), or use a hardware adapter or the CPU backend",
            ctx.adapter.name,
            limits::SOFTWARE_LOOP_LIMIT,
            l.a,
            l.s,
            l.max_depth,
            self.max
        )))
    }

    /// The parameters that follow from trees of `capacity` nodes: N, the kept subtree's most nodes
    /// and the simulations per `simulate.wgsl` dispatch (`SIM_CHUNK`, or on a software adapter
    /// as many as its loop limit allows).
    fn apply(&self, cfg: &SearchConfig, params: &mut Params, capacity: usize) {
        params.n = capacity as u32;
        params.kept_max = cfg.kept_max_within(capacity, self.max) as u32;
        params.sim_chunk = if self.software {
            limits::sim_chunk(&self.loops, capacity as u64)
        } else {
            code::SIM_CHUNK
        };
    }
}

/// Trees per range of the host's per-tree loops around a search (one rayon task each).
const HOST_RANGE: usize = 4096;

/// Runs `f` on every part with its index: on this thread where there is one part (no pool
/// round trip for small B), else in parallel on rayon's pool.
fn each_part<T: Send>(parts: Vec<T>, f: impl Fn(usize, T) + Sync + Send) {
    if parts.len() <= 1 {
        parts.into_iter().enumerate().for_each(|(i, p)| f(i, p));
    } else {
        parts.into_par_iter().enumerate().for_each(|(i, p)| f(i, p));
    }
}

/// Tree `stat`'s record for a search (`search::begin_search`, the host half): c, the normalizer,
/// the simulation target, its stream for random tie-breaks; the accumulators zeroed.
fn begin_tree(stat: &mut search::TreeStat, cfg: &SearchConfig) -> TreeGpu {
    search::begin_stat(stat, cfg);
    let base = crate::rng::stream_base(cfg.seed, stat.key);
    let (shift, inv_scale) = match cfg.q_norm {
        QNorm::Moments => (stat.norm_mu, 1.0 / stat.norm_sigma),
        _ => (0.0, 1.0),
    };
    TreeGpu {
        c: stat.c,
        shift,
        inv_scale,
        sims_wanted: stat.sims_wanted,
        variance_ratio: 1.0,
        baseline: stat.baseline,
        baseline_count: stat.baseline_count,
        q_min: f32::INFINITY,
        q_max: f32::NEG_INFINITY,
        decisions: stat.decisions,
        rng_lo: base as u32,
        rng_hi: (base >> 32) as u32,
        ..TreeGpu::default()
    }
}

/// What a search read back: the root summary `[B, 6A + 2]` (`row` = 6A + 2 floats per tree),
/// the tree records `[B]` and `next_free` `[B]`.
struct Finished<'a> {
    out: &'a [f32],
    dev: &'a [TreeGpu],
    next_free: &'a [u32],
    row: usize,
    /// Adaptive n_MCTS (4-1) ran on the device.
    adaptive: bool,
    /// k of the window baseline's rings (0 without).
    window_len: usize,
}

impl Finished<'_> {
    /// Steps 3 and 4 (end_of_phase, finish_search), the host half, for tree `t`: its statistics
    /// (`st`'s tree `j`) from the device's record, and row `j` of `res`.
    fn finish_tree(
        &self,
        t: usize,
        st: &mut search::stats::StatsChunk,
        j: usize,
        res: &mut Results,
        cfg: &SearchConfig,
    ) {
        let a = res.actions;
        let o = &self.out[t * self.row..(t + 1) * self.row];
        let d = &self.dev[t];
        let stat = &mut st.trees[j];
        stat.sims_done = d.sims_done;
        stat.return_mean = d.return_mean;
        stat.return_m2 = d.return_m2;
        stat.overflow = d.overflow;
        if self.adaptive {
            // The device's baseline update put this search's variance in the ring's next slot
            // (search::stats::update_baseline); the host's copy of the ring follows.
            let k = self.window_len;
            if k > 0 && d.baseline_count > stat.baseline_count {
                let slot = (d.baseline_count as usize - 1) % k;
                st.window[j * k + slot] = d.variance;
            }
            stat.base_done = d.base_done != 0;
            stat.variance = d.variance;
            stat.variance_ratio = d.variance_ratio;
            stat.n_adt = d.n_adt;
            stat.baseline = d.baseline;
            stat.baseline_count = d.baseline_count;
            stat.sims_wanted = d.sims_wanted;
        }
        let tau = search::temperature(&mut st.tree_mut(j), cfg);
        for k in 0..a {
            res.visits[j * a + k] = o[k] as u32;
            res.q[j * a + k] = o[a + k];
            res.q_norm[j * a + k] = o[2 * a + k];
            res.explore[j * a + k] = o[3 * a + k];
            res.prior[j * a + k] = o[4 * a + k];
        }
        res.network_value[j] = o[5 * a + 1];
        let s = st.tree_mut(j);
        for (start, &v) in s.phase_start.iter_mut().zip(&o[5 * a + 2..6 * a + 2]) {
            *start = v as u32;
        }
        let plan = gumbel::RootPlan {
            noise: s.gumbel,
            phase_start: s.phase_start,
        };
        res.finish_row(j, s.stat, cfg, tau, o[5 * a], self.next_free[t], plan);
        search::end_decision(s.stat, cfg);
    }
}

/// The GPU [`Executor`]: B trees searched on the device, the forest kept there between searches.
pub struct GpuExecutor {
    ctx: Arc<GpuContext>,
    env: Arc<dyn BatchEnv>,
    cfg: SearchConfig,
    evaluator: GpuEvaluator,
    mlp_kernel: MlpKernel,
    bufs: Buffers,
    pipes: Pipelines,
    params: Params,
    trees: Vec<TreeGpu>,
    /// The generation of the network whose weights are on the device (`Mlp::generation`).
    weights: Option<u64>,
    /// At least the most nodes any tree uses (`next_free`, as last read back).
    used_max: usize,
    /// Phase times while profiling (`set_profiling`).
    profile: Option<PhaseTimes>,
    /// One [`Results`] per range of [`HOST_RANGE`] trees, filled in parallel after a search.
    scratch: Vec<Results>,
    /// What bounds the capacity (a software adapter's loop limit, `limits`).
    bound: CapacityBound,
}

impl GpuExecutor {
    /// Buffers and pipelines for `trees` trees of `env` searched with `cfg` and `evaluator` (its
    /// [`Evaluator::device`] form; an MLP's weights are uploaded here). Errors name what the GPU
    /// backend does not run yet, what does not fit the adapter, and a shader that fails to compile.
    pub fn new(
        ctx: Arc<GpuContext>,
        env: Arc<dyn BatchEnv>,
        evaluator: &dyn Evaluator,
        cfg: SearchConfig,
        trees: usize,
    ) -> Result<Self> {
        cfg.validate()?;
        let b = trees;
        if b == 0 {
            return Err(Error::config(
                "a GPU search needs at least one tree (B >= 1)",
            ));
        }
        let (evaluator, mlp) = match evaluator.device() {
            Some(DeviceEvaluator::Uniform) => (GpuEvaluator::Uniform, None),
            Some(DeviceEvaluator::Mlp(m)) => (GpuEvaluator::Mlp(m.shape()), Some(m)),
            None => (GpuEvaluator::Host, None),
        };
        let mlp_kernel = match evaluator {
            GpuEvaluator::Mlp(m) => ctx.mlp_kernel.for_shape(m),
            _ => ctx.mlp_kernel,
        };
        // Only a search that evaluates an MLP on the device runs the lanes kernel.
        if matches!(evaluator, GpuEvaluator::Mlp(_))
            && mlp_kernel == MlpKernel::Lanes
            && !ctx.immediates
        {
            return Err(Error::config(
                "the `lanes` GPU MLP kernel needs immediates (push constants), which this adapter \
                 does not offer; choose `tiled`, `rows` or `per-tree` (GROVE_GPU_MLP), or leave \
                 GROVE_GPU_MLP unset for the adapter's choice",
            ));
        }
        let bound = CapacityBound::new(
            &ctx,
            env.as_ref(),
            &cfg,
            batched_hidden(evaluator, mlp_kernel),
        );
        let shape = Shape {
            trees: b,
            capacity: bound.start(&ctx, &cfg)?,
            actions: env.num_actions(),
            state_size: env.state_size(),
        };
        let mut params = env_params(env.as_ref(), shape);
        params.formula = match cfg.formula {
            Formula::Uct => code::FORMULA_UCT,
            Formula::AlphaZero => code::FORMULA_ALPHA_ZERO,
            Formula::Gumbel => code::FORMULA_GUMBEL,
        };
        params.gumbel_m = cfg.gumbel.max_considered;
        bound.apply(&cfg, &mut params, shape.capacity);
        params.c_visit = cfg.gumbel.c_visit;
        params.c_scale = cfg.gumbel.c_scale;
        params.bias = cfg.exploration_bias as u32;
        params.q_init = match cfg.q_init {
            QInit::Zero => code::Q_INIT_ZERO,
            QInit::ParentValue => code::Q_INIT_PARENT,
        };
        params.q_norm = match cfg.q_norm {
            QNorm::None => code::Q_NORM_NONE,
            QNorm::Moments => code::Q_NORM_MOMENTS,
            QNorm::MinMax => code::Q_NORM_MIN_MAX,
        };
        params.max_depth = cfg.max_depth;
        params.tie_random = (cfg.tie_break == TieBreak::Random) as u32;
        if let Some(noise) = cfg.root_noise {
            params.noise = 1;
            params.noise_fraction = noise.fraction;
        }
        params.gamma = cfg.gamma;
        if let Simulations::Adaptive {
            n_base,
            n_min,
            n_max,
            baseline,
        } = cfg.simulations
        {
            params.adaptive = 1;
            params.n_base = n_base;
            params.n_min = n_min;
            params.n_max = n_max;
            (params.baseline_kind, params.baseline_rate) = match baseline {
                Baseline::Exponential { rate } => (code::BASELINE_EXPONENTIAL, rate),
                Baseline::Window { k } => {
                    params.window_k = k;
                    (code::BASELINE_WINDOW, 0.0)
                }
                Baseline::AllHistory => (code::BASELINE_ALL_HISTORY, 0.0),
            };
        }
        if let GpuEvaluator::Mlp(m) = evaluator {
            if m.obs != env.obs_size() || m.actions != shape.actions {
                return Err(Error::config(format!(
                    "the network takes {} inputs and gives {} priors, environment `{}` has O = {} and A = {}",
                    m.obs,
                    m.actions,
                    env.name(),
                    env.obs_size(),
                    shape.actions
                )));
            }
            if m.hidden > code::MLP_HIDDEN_MAX || m.actions + 1 > code::MLP_OUTPUTS_MAX {
                return Err(Error::config(format!(
                    "the GPU MLP pass allows hidden <= {} and A <= {} (got hidden = {}, A = {})",
                    code::MLP_HIDDEN_MAX,
                    code::MLP_OUTPUTS_MAX - 1,
                    m.hidden,
                    m.actions
                )));
            }
            params.hidden = m.hidden as u32;
            params.activation = match m.activation {
                Activation::Elu => code::ACT_ELU,
                Activation::Relu => code::ACT_RELU,
                Activation::Tanh => code::ACT_TANH,
            };
        }
        let window = params.window_k.max(1) as usize;
        let hidden = batched_hidden(evaluator, mlp_kernel);
        let bufs = Buffers::new(
            &ctx,
            shape,
            env.obs_size(),
            evaluator.weights(),
            window,
            hidden,
        )?;
        let (kernels, lanes) = search_kernels(evaluator, mlp_kernel);
        let pipes = Pipelines::new(&ctx, &bufs, env.as_ref(), &kernels, lanes)?;
        ctx.queue
            .write_buffer(&bufs.params, 0, bytemuck::bytes_of(&params));
        let mut g = GpuExecutor {
            trees: vec![TreeGpu::default(); b],
            weights: None,
            used_max: 1,
            mlp_kernel,
            ctx,
            env,
            cfg,
            evaluator,
            bufs,
            pipes,
            params,
            profile: None,
            scratch: Vec::new(),
            bound,
        };
        if let Some(m) = mlp {
            g.set_weights(m)?;
        }
        Ok(g)
    }

    /// B.
    pub fn trees(&self) -> usize {
        self.bufs.shape.trees
    }

    /// Copies the network's parameters (candle `Mlp::flat_params`) to the device. A search does
    /// this itself whenever the evaluator's generation changed (after training steps).
    pub fn set_weights(&mut self, mlp: &Mlp) -> Result<()> {
        let GpuEvaluator::Mlp(shape) = self.evaluator else {
            return Err(Error::config(
                "this GPU search uses the uniform evaluator; create it with the network as its evaluator",
            ));
        };
        if mlp.shape() != shape {
            return Err(Error::config(format!(
                "network shape {:?} differs from the GPU search's {shape:?}",
                mlp.shape()
            )));
        }
        let flat: Vec<f32> = mlp.flat_params()?.concat();
        self.ctx
            .queue
            .write_buffer(&self.bufs.weights, 0, bytemuck::cast_slice(&flat));
        self.weights = Some(mlp.generation());
        Ok(())
    }

    /// Moves the device's trees into buffers shaped for `forest` (its capacity may differ: a grown
    /// forest, or a checkpoint's) and uploads it; the weights go up again with the next search.
    /// The compiled pipelines stay: they depend on the forest layout and the bind group layouts,
    /// not on the capacity, and wgpu gives the new buffers' identical bind group layouts the same
    /// identity (its deduplication), so a growing forest does not pay for the shaders again (the
    /// `lanes` kernel takes seconds to compile on llvmpipe).
    fn rebuild(&mut self, forest: &Forest) -> Result<()> {
        let shape = forest.shape();
        self.bound.check(&self.ctx, shape.capacity)?;
        let window = self.params.window_k.max(1) as usize;
        let bufs = Buffers::new(
            &self.ctx,
            shape,
            self.bufs.obs,
            self.evaluator.weights(),
            window,
            batched_hidden(self.evaluator, self.mlp_kernel),
        )?;
        self.bound
            .apply(&self.cfg, &mut self.params, shape.capacity);
        self.ctx
            .queue
            .write_buffer(&bufs.params, 0, bytemuck::bytes_of(&self.params));
        bufs.upload(&self.ctx, forest);
        self.bufs = bufs;
        self.weights = None;
        self.used_max = forest::nodes_in_use(forest.next_free());
        Ok(())
    }

    /// Uploads the evaluator's weights if they changed since the last upload.
    fn sync_weights(&mut self, evaluator: &dyn Evaluator) -> Result<()> {
        match (self.evaluator, evaluator.device()) {
            (GpuEvaluator::Uniform, Some(DeviceEvaluator::Uniform)) => Ok(()),
            (GpuEvaluator::Host, None) => Ok(()),
            (GpuEvaluator::Mlp(_), Some(DeviceEvaluator::Mlp(m))) => {
                if self.weights != Some(m.generation()) {
                    self.set_weights(m)?;
                }
                Ok(())
            }
            _ => Err(Error::config(format!(
                "the GPU search was built for another evaluator than `{}`",
                evaluator.name()
            ))),
        }
    }

    fn reset_masked(&mut self, states: &[f32], mask: &[bool]) {
        for (tr, &m) in self.trees.iter_mut().zip(mask) {
            *tr = TreeGpu {
                reset: m as u32,
                ..TreeGpu::default()
            };
        }
        let q = &self.ctx.queue;
        q.write_buffer(&self.bufs.leaf_state, 0, bytemuck::cast_slice(states));
        q.write_buffer(&self.bufs.trees, 0, bytemuck::cast_slice(&self.trees));
        let enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record(enc, &[Kernel::ResetRoots]);
    }

    /// One search of every tree from its current root, all simulations in one submission.
    fn run_search(
        &mut self,
        stats: &mut ForestStats,
        evaluator: &mut dyn Evaluator,
        res: &mut Results,
    ) -> Result<()> {
        self.sync_weights(evaluator)?;
        let cfg = &self.cfg;
        let b = self.trees();
        let a = self.bufs.shape.actions;
        // Step 1 (begin_search), the host half: c, the normalizer and the simulation target.
        let parts: Vec<_> = stats
            .trees
            .chunks_mut(HOST_RANGE)
            .zip(self.trees.chunks_mut(HOST_RANGE))
            .collect();
        each_part(parts, |_, (stats, trees)| {
            for (stat, tr) in stats.iter_mut().zip(trees) {
                *tr = begin_tree(stat, cfg);
            }
        });
        // The root noise of this search, drawn on the host as the CPU draws it (`begin` mixes it
        // into the root priors and `summary` restores them): rows [eta (A), saved prior (A)].
        // A Gumbel search's noise g goes the same way (rows [g (A), phase-start visits (A)], the
        // second half written by `begin`).
        if cfg.root_noise.is_some() || cfg.formula == Formula::Gumbel {
            let mut rows = vec![0.0f32; b * 2 * a];
            let parts: Vec<_> = rows
                .chunks_mut(HOST_RANGE * 2 * a)
                .zip(stats.chunks_mut(HOST_RANGE))
                .collect();
            each_part(parts, |_, (rows, st)| {
                for (j, stat) in st.trees.iter().enumerate() {
                    let row = &mut rows[j * 2 * a..j * 2 * a + a];
                    if cfg.formula == Formula::Gumbel {
                        let g = &mut st.gumbel[j * a..(j + 1) * a];
                        gumbel::noise(stat, cfg.seed, cfg.gumbel.noise_scale, g);
                        row.copy_from_slice(g);
                    } else {
                        row.copy_from_slice(&search::root_noise(stat, cfg, a).unwrap_or_default());
                    }
                }
            });
            self.ctx
                .queue
                .write_buffer(&self.bufs.root_noise, 0, bytemuck::cast_slice(&rows));
        }
        // The window baseline's rings (the device reads them; the host keeps them, below).
        if self.params.baseline_kind == code::BASELINE_WINDOW {
            self.ctx
                .queue
                .write_buffer(&self.bufs.window, 0, bytemuck::cast_slice(&stats.window));
        }
        let started = std::time::Instant::now();
        let profiled_before = self.profile;
        let ctx = self.ctx.clone();
        ctx.queue
            .write_buffer(&self.bufs.trees, 0, bytemuck::cast_slice(&self.trees));
        // The whole search as one kernel sequence: with the uniform evaluator, `simulate.wgsl`
        // dispatches of SIM_CHUNK simulations each (enough for the largest target); with the
        // MLP, select and expand, then per wave its evaluation passes and one fused step (backup,
        // then the next wave's select and expand, `simulate.wgsl` wave_step); when profiling, to
        // time the phases apart, one dispatch per phase and simulation. A host evaluator splits
        // it into one submission per simulation.
        let eval = |sim: Option<u32>| -> Vec<Op> {
            match self.eval_kernels() {
                Some(ks) => ks.iter().map(|&k| Op::Run(k)).collect(),
                None => vec![Op::HostEval(sim)],
            }
        };
        let mut schedule = vec![Op::Run(Kernel::RootPrepare)];
        schedule.extend(eval(None));
        schedule.push(Op::Run(Kernel::Begin));
        let sims = search::max_simulations(stats, cfg);
        match (
            self.simulate_kernel(),
            self.wave_kernels(),
            self.profile.is_some(),
        ) {
            (Some(k), _, false) => {
                for _ in 0..sims.div_ceil(self.params.sim_chunk).max(1) {
                    schedule.push(Op::Run(k));
                }
            }
            (None, Some((passes, step)), false) => {
                schedule.extend([Op::Run(Kernel::Select), Op::Run(Kernel::Expand)]);
                for _ in 0..sims {
                    schedule.extend(passes.iter().map(|&k| Op::Run(k)));
                    schedule.push(Op::Run(step));
                }
            }
            _ => {
                for i in 0..sims {
                    schedule.extend([Op::Run(Kernel::Select), Op::Run(Kernel::Expand)]);
                    schedule.extend(eval(Some(i)));
                    schedule.push(Op::Run(Kernel::Backup));
                }
            }
        }
        schedule.push(Op::Run(Kernel::Summary));
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let mut pending = Vec::new();
        for &op in &schedule {
            let k = match op {
                Op::Run(k) => k,
                Op::HostEval(sim) => {
                    let t0 = std::time::Instant::now();
                    let done = std::mem::replace(
                        &mut enc,
                        ctx.device.create_command_encoder(&Default::default()),
                    );
                    self.record(done, &pending);
                    pending.clear();
                    self.evaluate_on_host(evaluator, stats, sim)?;
                    if let Some(times) = self.profile.as_mut() {
                        times.evaluate += t0.elapsed().as_secs_f64();
                    }
                    continue;
                }
            };
            if self.profile.is_none() {
                pending.push(k);
                continue;
            }
            // Profiling: one submission per kernel, waited for and timed (slower than one
            // submission, but it says where the time goes).
            let t0 = std::time::Instant::now();
            self.record(ctx.device.create_command_encoder(&Default::default()), &[k]);
            ctx.device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| Error::device(format!("lost while waiting: {e}")))?;
            let dt = t0.elapsed().as_secs_f64();
            let times = self.profile.as_mut().expect("profiling");
            match k {
                Kernel::Select => times.select += dt,
                Kernel::Expand => times.expand += dt,
                Kernel::Backup => times.backup += dt,
                Kernel::RootPrepare
                | Kernel::EvaluateUniform
                | Kernel::EvaluateMlp
                | Kernel::EvaluateMlpRows
                | Kernel::MlpInput
                | Kernel::MlpHiddenTiled
                | Kernel::MlpHiddenRows
                | Kernel::MlpHiddenLanes
                | Kernel::MlpHeads => times.evaluate += dt,
                _ => times.other += dt,
            }
        }
        self.encode(&mut enc, &pending);
        let data = ctx.submit_and_read(
            enc,
            &[&self.bufs.out, &self.bufs.trees, &self.bufs.next_free],
        )?;
        let out: &[f32] = bytemuck::cast_slice(&data[0]);
        let dev: &[TreeGpu] = bytemuck::cast_slice(&data[1]);
        let next_free: &[u32] = bytemuck::cast_slice(&data[2]);
        self.used_max = forest::nodes_in_use(next_free);
        let row = 6 * a + 2;
        if res.trees != b || res.actions != a {
            *res = Results::new(b, a);
        }
        // Steps 3 and 4 (end_of_phase, finish_search), the host half, in ranges of trees in
        // parallel, each into results of its own, then gathered.
        let done = Finished {
            out,
            dev,
            next_free,
            row,
            adaptive: self.params.adaptive == 1,
            window_len: stats.window_len,
        };
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.resize_with(b.div_ceil(HOST_RANGE), Results::default);
        let parts: Vec<_> = stats
            .chunks_mut(HOST_RANGE)
            .into_iter()
            .zip(scratch.iter_mut())
            .collect();
        each_part(parts, |i, (mut st, part)| {
            let len = st.trees.len();
            if part.trees != len || part.actions != a {
                *part = Results::new(len, a);
            }
            for j in 0..len {
                done.finish_tree(i * HOST_RANGE + j, &mut st, j, part, cfg);
            }
        });
        for (i, part) in scratch.iter_mut().enumerate() {
            res.copy_rows(i * HOST_RANGE, part);
        }
        self.scratch = scratch;
        if let (Some(p), Some(before)) = (self.profile.as_mut(), profiled_before) {
            p.close_search(before, started.elapsed().as_secs_f64());
        }
        Ok(())
    }

    /// Takes `actions` (`[B]`) from every root on the device: steps the environment there and, with
    /// tree reuse, keeps the subtree under each action (a fresh root where it was never expanded).
    /// Reads back the transition (`[B, S]` and `[B]`) only.
    fn run_advance(&mut self, actions: &[u32], out: &mut Transition) -> Result<()> {
        let b = self.trees();
        let s = self.env.state_size();
        for (tr, &a) in self.trees.iter_mut().zip(actions) {
            *tr = TreeGpu {
                reuse: self.cfg.tree_reuse as u32,
                leaf_action: a,
                ..TreeGpu::default()
            };
        }
        let ctx = &self.ctx;
        ctx.queue
            .write_buffer(&self.bufs.trees, 0, bytemuck::cast_slice(&self.trees));
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        self.encode(&mut enc, &[Kernel::Advance]);
        let data = ctx.submit_and_read(
            enc,
            &[
                &self.bufs.leaf_state,
                &self.bufs.trees,
                &self.bufs.next_free,
            ],
        )?;
        let dev: &[TreeGpu] = bytemuck::cast_slice(&data[1]);
        let next_free: &[u32] = bytemuck::cast_slice(&data[2]);
        self.used_max = forest::nodes_in_use(next_free);
        out.next_states
            .copy_from_slice(&bytemuck::cast_slice::<u8, f32>(&data[0])[..b * s]);
        for (t, d) in dev.iter().enumerate() {
            out.rewards[t] = d.leaf_reward;
            out.terminated[t] = d.leaf_done != 0;
            out.reused[t] = d.reused != 0;
            out.trimmed[t] = d.trimmed;
        }
        Ok(())
    }

    /// The simulation loop in a kernel for this evaluator, if it has one (`simulate.wgsl`; uniform
    /// only, see there).
    fn simulate_kernel(&self) -> Option<Kernel> {
        match self.eval_kernels() {
            Some([Kernel::EvaluateUniform]) => Some(Kernel::SimulateUniform),
            _ => None,
        }
    }

    /// A device evaluator's passes that need the whole wave (all but its per-tree end) and the
    /// fused kernel that ends each wave (`simulate.wgsl`: the MLP's heads where they run per
    /// tree, then backup and the next wave's select and expand); `None` for a host evaluator.
    fn wave_kernels(&self) -> Option<(&'static [Kernel], Kernel)> {
        let ks = self.eval_kernels()?;
        Some(match ks.split_last() {
            Some((Kernel::MlpHeads, passes)) => (passes, Kernel::WaveStepHeads),
            _ => (ks, Kernel::WaveStep),
        })
    }

    /// The evaluate pass's kernels, `None` for a host evaluator. The MLP: the three batched passes
    /// of `shaders/mlp.wgsl`, the hidden layer a tiled GEMM over all trees (`tiled`), one thread
    /// per tree (`rows`), or `shaders/mlp_lanes.wgsl` (`lanes`); with `GROVE_GPU_MLP=per-tree`
    /// the per-tree kernels of `evaluate.wgsl` (one thread per tree for h <= 128, else one
    /// workgroup per tree), kept to compare against.
    fn eval_kernels(&self) -> Option<&'static [Kernel]> {
        match (self.evaluator, self.mlp_kernel) {
            (GpuEvaluator::Uniform, _) => Some(&[Kernel::EvaluateUniform]),
            (GpuEvaluator::Mlp(_), MlpKernel::Tiled) => {
                Some(&[Kernel::MlpInput, Kernel::MlpHiddenTiled, Kernel::MlpHeads])
            }
            (GpuEvaluator::Mlp(_), MlpKernel::Rows) => {
                Some(&[Kernel::MlpInput, Kernel::MlpHiddenRows, Kernel::MlpHeads])
            }
            (GpuEvaluator::Mlp(_), MlpKernel::Lanes) => {
                Some(&[Kernel::MlpInput, Kernel::MlpHiddenLanes, Kernel::MlpHeads])
            }
            // The one-thread-per-tree kernel runs h^2 loop iterations per tree: past h = 128 it
            // would near llvmpipe's 65535 per invocation (`limits`), and it cut off at h = 256.
            (GpuEvaluator::Mlp(m), MlpKernel::PerTree) if m.hidden <= code::MLP_ROWS_HIDDEN_MAX => {
                Some(&[Kernel::EvaluateMlpRows])
            }
            (GpuEvaluator::Mlp(_), MlpKernel::PerTree) => Some(&[Kernel::EvaluateMlp]),
            (GpuEvaluator::Host, _) => None,
        }
    }

    /// Records `kernels` over all trees into `enc`, as one compute pass with the forest's bind
    /// group.
    fn encode(&self, enc: &mut wgpu::CommandEncoder, kernels: &[Kernel]) {
        let mut pass = enc.begin_compute_pass(&Default::default());
        self.bufs.bind(&mut pass);
        for &k in kernels {
            dispatch(
                &mut pass,
                &self.pipes,
                k,
                self.trees(),
                batched_hidden(self.evaluator, self.mlp_kernel),
                &self.ctx,
            );
        }
    }

    /// [`GpuExecutor::encode`], then submits `enc`.
    fn record(&self, mut enc: wgpu::CommandEncoder, kernels: &[Kernel]) {
        self.encode(&mut enc, kernels);
        self.ctx.queue.submit([enc.finish()]);
    }

    /// The host half of an evaluate pass: reads the trees' leaf flags, observations and states
    /// back, evaluates the flagged leaves (of simulation `sim`, or the roots) in one call with the
    /// CPU executor's stream keys, checks the outputs as it does, and writes them to `eval_prior`
    /// `[B, A]` and `eval_value` `[B]`.
    fn evaluate_on_host(
        &self,
        evaluator: &mut dyn Evaluator,
        stats: &ForestStats,
        sim: Option<u32>,
    ) -> Result<()> {
        let (b, a, s, o) = (
            self.trees(),
            self.bufs.shape.actions,
            self.bufs.shape.state_size,
            self.bufs.obs,
        );
        // The leaf flags, and only the inputs the evaluator reads.
        let inputs = evaluator.inputs();
        let mut wanted = vec![&self.bufs.trees];
        if inputs.obs {
            wanted.push(&self.bufs.leaf_obs);
        }
        if inputs.states {
            wanted.push(&self.bufs.leaf_state);
        }
        let enc = self.ctx.device.create_command_encoder(&Default::default());
        let data = self.ctx.submit_and_read(enc, &wanted)?;
        let dev: &[TreeGpu] = bytemuck::cast_slice(&data[0]);
        let obs_all: &[f32] = if inputs.obs {
            bytemuck::cast_slice(&data[1])
        } else {
            &[]
        };
        let states_all: &[f32] = if inputs.states {
            bytemuck::cast_slice(data.last().expect("the states were read"))
        } else {
            &[]
        };
        let flagged: Vec<usize> = (0..b).filter(|&t| dev[t].leaf_eval != 0).collect();
        if flagged.is_empty() {
            return Ok(());
        }
        let (mut obs, mut states, mut keys) = (Vec::new(), Vec::new(), Vec::new());
        for &t in &flagged {
            if inputs.obs {
                obs.extend_from_slice(&obs_all[t * o..(t + 1) * o]);
            }
            if inputs.states {
                states.extend_from_slice(&states_all[t * s..(t + 1) * s]);
            }
            let stat = &stats.trees[t];
            keys.push(search::leaf_key(
                stat.key,
                stat.decisions,
                sim.unwrap_or(u32::MAX),
            ));
        }
        let l = flagged.len();
        let (mut priors, mut values) = (vec![0.0; l * a], vec![0.0; l]);
        let leaves = crate::eval::Leaves {
            states: &states,
            obs: &obs,
            keys: &keys,
        };
        evaluator.evaluate(leaves, &mut priors, &mut values)?;
        crate::eval::check_outputs(evaluator.name(), &priors, &values, a, |i| {
            let leaf = match sim {
                None => "root".to_string(),
                Some(i) => format!("leaf of simulation {i}"),
            };
            (flagged[i], leaf)
        })?;
        let (mut all_priors, mut all_values) = (vec![0.0f32; b * a], vec![0.0f32; b]);
        for (i, &t) in flagged.iter().enumerate() {
            all_priors[t * a..(t + 1) * a].copy_from_slice(&priors[i * a..(i + 1) * a]);
            all_values[t] = values[i];
        }
        let q = &self.ctx.queue;
        q.write_buffer(&self.bufs.eval_prior, 0, bytemuck::cast_slice(&all_priors));
        q.write_buffer(&self.bufs.eval_value, 0, bytemuck::cast_slice(&all_values));
        Ok(())
    }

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
        let Some(eval) = self.eval_kernels() else {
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

impl Executor for GpuExecutor {
    fn info(&self) -> ExecutorInfo {
        ExecutorInfo::Gpu {
            adapter: self.ctx.adapter.name.clone(),
            layout: self.bufs.forest_layout.name(),
            mlp_kernel: self.mlp_kernel.name(),
        }
    }

    fn reset_roots(&mut self, states: &[f32]) -> Result<()> {
        let mask = vec![true; self.trees()];
        self.reset_masked(states, &mask);
        self.used_max = 1;
        Ok(())
    }

    fn reset_tree(&mut self, t: usize, state: &[f32]) -> Result<()> {
        let (b, s) = (self.trees(), self.env.state_size());
        let mut states = vec![0.0; b * s];
        states[t * s..(t + 1) * s].copy_from_slice(state);
        let mut mask = vec![false; b];
        mask[t] = true;
        self.reset_masked(&states, &mask);
        Ok(())
    }

    fn search(
        &mut self,
        stats: &mut ForestStats,
        evaluator: &mut dyn Evaluator,
        results: &mut Results,
    ) -> Result<()> {
        self.run_search(stats, evaluator, results)
    }

    fn advance(&mut self, actions: &[u32], out: &mut Transition) -> Result<()> {
        self.run_advance(actions, out)
    }

    /// The device's forest, copied to the host.
    fn forest(&self) -> Result<Cow<'_, Forest>> {
        Ok(Cow::Owned(self.bufs.download(&self.ctx)?))
    }

    /// Uploads every forest array into its buffer (the layout is the CPU's).
    fn load_forest(&mut self, forest: &Forest) -> Result<()> {
        if forest.shape() != self.bufs.shape {
            return self.rebuild(forest);
        }
        self.bufs.upload(&self.ctx, forest);
        self.used_max = forest::nodes_in_use(forest.next_free());
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.bufs.shape.capacity
    }

    /// Unbounded, except on a software adapter (`limits::max_capacity`).
    fn max_capacity(&self) -> usize {
        self.bound.max
    }

    fn nodes_in_use(&self) -> usize {
        self.used_max
    }

    /// Reads the forest back, moves it into `capacity` nodes per tree and uploads it (rare: a
    /// growing forest grows by at least 1.5x).
    fn set_capacity(&mut self, capacity: usize) -> Result<()> {
        let forest = self.bufs.download(&self.ctx)?.with_capacity(capacity)?;
        self.rebuild(&forest)
    }

    /// A profiled search submits each kernel on its own and waits for it, so it runs slower than
    /// an unprofiled one (one submission per search).
    fn set_profiling(&mut self, on: bool) {
        self.profile = on.then(PhaseTimes::default);
    }

    fn phase_times(&self) -> Option<PhaseTimes> {
        self.profile
    }
}

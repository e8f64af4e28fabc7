//! The GPU search driver ([`GpuExecutor`]): the forest stays on the device between searches (tree
//! reuse included); per search the host uploads each tree's constants (`super::host`: c from the
//! schedule and the normalizer, exactly as `search::begin_search` computes them), records the
//! search's kernel schedule (`super::schedule`) into one command encoder, submits once, and reads
//! back only the root summary `[B, 6A + 2]`, the per-tree records `[B]` and `next_free` `[B]`.
//! The action, pi_hat (2-13) or Gumbel's improved policy, and the entropy are derived on the host
//! with the same functions as the CPU backend, and the normalizer and decision count are updated
//! as `search::finish_search` does.
//!
//! This file wires the parts: the uniform block (`super::params`), the capacity bound
//! (`super::limits`), the buffers and pipelines, the schedule and its walk, profiling
//! (`super::profile`) and a host evaluator's bridge (`super::host_eval`).

use super::super::{Executor, ExecutorInfo, PhaseTimes, Source, Transition};
use super::buffers::Buffers;
use super::choices::{GpuEvaluator, MlpKernel, Problem};
use super::device::GpuContext;
use super::host::{self, Finished};
use super::host_eval::evaluate_on_host;
use super::host_model::{model_on_host, root_bits};
use super::layout::{self as code, Params, SummaryRow, TreeGpu};
use super::limits::CapacityBound;
use super::pipelines::{Kernel, Pipelines, dispatch};
use super::profile;
use super::schedule::{self, Step, batched_hidden};
use crate::env::BatchEnv;
use crate::error::{Error, Result};
use crate::eval::{DeviceEvaluator, Evaluator, Mlp};
use crate::forest::{self, Forest, Shape};
use crate::model::Model;
use crate::search::{self, ForestStats, Results, SearchConfig};
use std::borrow::Cow;
use std::sync::Arc;

/// Floats of the weight buffer for `evaluator` (one where it has no weights).
fn weight_floats(evaluator: GpuEvaluator) -> usize {
    match evaluator {
        GpuEvaluator::Uniform | GpuEvaluator::Host => 1,
        GpuEvaluator::Mlp(m) => code::mlp_weights(m.obs, m.hidden, m.actions),
    }
}

/// The GPU [`Executor`]: B trees searched on the device, the forest kept there between searches.
pub struct GpuExecutor {
    pub(super) ctx: Arc<GpuContext>,
    /// The environment stepped on the device; `None` where a model on the host expands the
    /// leaves ([`GpuExecutor::for_model`]).
    env: Option<Arc<dyn BatchEnv>>,
    /// What the device knows of the problem (the environment's or the model's sizes).
    problem: Problem,
    cfg: SearchConfig,
    pub(super) evaluator: GpuEvaluator,
    pub(super) mlp_kernel: MlpKernel,
    pub(super) bufs: Buffers,
    pipes: Pipelines,
    params: Params,
    /// The per-tree records the host writes to the device (`trees`).
    pub(super) trees: Vec<TreeGpu>,
    /// The generation of the network whose weights are on the device (`Mlp::generation`).
    weights: Option<u64>,
    /// At least the most nodes any tree uses (`next_free`, as last read back).
    used_max: usize,
    /// Phase times while profiling (`set_profiling`).
    profile: Option<PhaseTimes>,
    /// One [`Results`] per range of `host::HOST_RANGE` trees, filled in parallel after a search.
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
        let (gpu_evaluator, mlp) = GpuEvaluator::of(evaluator);
        let problem = Problem::of_env(env.as_ref());
        let glue = super::envs::env_glue(env.as_ref())?;
        let mlp_kernel = ctx.mlp_kernel.for_search(gpu_evaluator, ctx.immediates)?;
        let (kernels, lanes) = schedule::compiled_kernels(gpu_evaluator, mlp_kernel);
        let mut g = Self::build(
            ctx,
            Some(env),
            problem,
            (gpu_evaluator, mlp_kernel),
            (&glue, &kernels, lanes),
            cfg,
            trees,
        )?;
        if let Some(m) = mlp {
            g.set_weights(m)?;
        }
        Ok(g)
    }

    /// Buffers and pipelines for `trees` trees searched with `cfg` over `model`, which the host
    /// calls once per simulation wave (`super::host_model`): the device selects, stores the
    /// model's steps and backs up; the host gathers each wave's parents and actions, calls the
    /// model and writes its outputs. Masks need A <= 32.
    pub fn for_model(
        ctx: Arc<GpuContext>,
        model: &dyn Model,
        cfg: SearchConfig,
        trees: usize,
    ) -> Result<Self> {
        // Any S: the device only copies a model's states (`model_prepare`, `expand_model`).
        let problem = Problem::of_model(model);
        let glue = super::envs::host_model_glue();
        let kernels = super::pipelines::Kernel::MODEL.to_vec();
        Self::build(
            ctx,
            None,
            problem,
            (GpuEvaluator::Host, MlpKernel::Tiled),
            (&glue, &kernels, None),
            cfg,
            trees,
        )
    }

    /// The executor for `problem` (stepped on the device as `env`, or by a model on the host
    /// where `env` is `None`), its leaves evaluated by `evaluator` with `mlp_kernel`, its shaders
    /// compiled with `glue` for `kernels` (and the lanes kernel's network).
    fn build(
        ctx: Arc<GpuContext>,
        env: Option<Arc<dyn BatchEnv>>,
        problem: Problem,
        (evaluator, mlp_kernel): (GpuEvaluator, MlpKernel),
        (glue, kernels, lanes): (&str, &[Kernel], Option<crate::eval::MlpShape>),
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
        if cfg.knows_steps_left {
            return Err(Error::config(
                "search.knows_steps_left (a search that knows the steps left in the episode) runs on the CPU executor only: use backend cpu (auto picks it)",
            ));
        }
        let hidden = batched_hidden(evaluator, mlp_kernel);
        let bound = CapacityBound::new(&ctx, &problem, &cfg, hidden);
        let shape = Shape {
            trees: b,
            capacity: bound.start(&ctx, &cfg)?,
            actions: problem.actions,
            state_size: problem.state_size,
        };
        let mut params = Params::for_search(&cfg, &problem, shape, evaluator.mlp())?;
        bound.apply(&cfg, &mut params, shape.capacity);
        let window = params.window_k.max(1) as usize;
        let bufs = Buffers::new(
            &ctx,
            shape,
            problem.obs_size,
            weight_floats(evaluator),
            window,
            hidden,
        )?;
        let pipes = Pipelines::new(&ctx, &bufs, glue, &problem.name, kernels, lanes)?;
        ctx.queue
            .write_buffer(&bufs.params, 0, bytemuck::bytes_of(&params));
        Ok(GpuExecutor {
            trees: vec![TreeGpu::default(); b],
            weights: None,
            used_max: 1,
            mlp_kernel,
            ctx,
            env,
            problem,
            cfg,
            evaluator,
            bufs,
            pipes,
            params,
            profile: None,
            scratch: Vec::new(),
            bound,
        })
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
            weight_floats(self.evaluator),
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

    /// Writes plan_legal's root mask (`[B, A]`) to `host_legal` for `begin` and turns the masks
    /// on (for this and every later search, as the CPU executor does); without one, turns the
    /// root mask off. Masks on the device need A <= 32.
    fn set_root_mask(&mut self, root_legal: Option<&[bool]>) -> Result<()> {
        let a = self.bufs.shape.actions;
        let mut params = self.params;
        params.root_masked = root_legal.is_some() as u32;
        if let Some(legal) = root_legal {
            if a > 32 {
                return Err(Error::config(format!(
                    "the GPU executor masks at most 32 actions and this planner has A = {a}: plan with root masks on the CPU (Backend::Cpu)"
                )));
            }
            params.masked = 1;
            if self.env.is_some() {
                let bits = root_bits(legal, a);
                self.ctx
                    .queue
                    .write_buffer(&self.bufs.host_legal, 0, bytemuck::cast_slice(&bits));
            }
        }
        if bytemuck::bytes_of(&params) != bytemuck::bytes_of(&self.params) {
            self.params = params;
            self.ctx
                .queue
                .write_buffer(&self.bufs.params, 0, bytemuck::bytes_of(&params));
        }
        Ok(())
    }

    /// One search of every tree from its current root, all simulations in one submission: the
    /// host's step 1, the schedule (`super::schedule`) walked, then the host's steps 3 and 4.
    fn run_search(
        &mut self,
        stats: &mut ForestStats,
        mut source: Source<'_>,
        root_legal: Option<&[bool]>,
        res: &mut Results,
    ) -> Result<()> {
        if let Source::Evaluator(evaluator) = &source {
            self.sync_weights(&**evaluator)?;
        }
        self.set_root_mask(root_legal)?;
        let cfg = &self.cfg;
        let b = self.trees();
        let a = self.bufs.shape.actions;
        // Step 1 (begin_search), the host half: c, the normalizer and the simulation target; the
        // root noise; the window baseline's rings (the device reads them; the host keeps them).
        host::begin_trees(stats, &mut self.trees, cfg);
        if let Some(rows) = host::root_noise_rows(stats, cfg, b, a) {
            self.ctx
                .queue
                .write_buffer(&self.bufs.root_noise, 0, bytemuck::cast_slice(&rows));
        }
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
        let sims = search::max_simulations(stats, cfg);
        let steps = match source {
            Source::Model(_) => schedule::model_steps(sims),
            Source::Evaluator(_) => schedule::steps(
                self.evaluator,
                self.mlp_kernel,
                sims,
                self.params.sim_chunk,
                self.profile.is_some(),
            ),
        };
        // The kernels go into one encoder; a host evaluation submits those before it, and a
        // profiled search submits each on its own, waited for and timed (slower than one
        // submission, but it says where the time goes).
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let mut pending = Vec::new();
        for &step in &steps {
            match step {
                Step::HostEvaluate(sim) | Step::HostModel(sim) => {
                    let t0 = std::time::Instant::now();
                    let done = std::mem::replace(
                        &mut enc,
                        ctx.device.create_command_encoder(&Default::default()),
                    );
                    self.record(done, &pending);
                    pending.clear();
                    match &mut source {
                        Source::Evaluator(evaluator) => {
                            evaluate_on_host(&self.ctx, &self.bufs, &mut **evaluator, stats, sim)?
                        }
                        Source::Model(model) => model_on_host(
                            &self.ctx,
                            &self.bufs,
                            &mut **model,
                            stats,
                            sim,
                            self.cfg.gamma,
                            root_legal,
                        )?,
                    }
                    if let Some(times) = self.profile.as_mut() {
                        times.evaluate += t0.elapsed().as_secs_f64();
                    }
                }
                Step::Dispatch(k) if self.profile.is_none() => pending.push(k),
                Step::Dispatch(k) => {
                    let dt = profile::timed(&ctx, || {
                        self.record(ctx.device.create_command_encoder(&Default::default()), &[k])
                    })?;
                    profile::charge(self.profile.as_mut().expect("profiling"), k, dt);
                }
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
        // Steps 3 and 4 (end_of_phase, finish_search), the host half.
        let done = Finished {
            out,
            dev,
            next_free,
            row: SummaryRow { a }.width(),
            adaptive: self.params.adaptive == 1,
            window_len: stats.window_len,
        };
        done.finish(stats, &mut self.scratch, res, cfg, b, a);
        if let (Some(p), Some(before)) = (self.profile.as_mut(), profiled_before) {
            p.close_search(before, started.elapsed().as_secs_f64());
        }
        Ok(())
    }

    /// Takes `actions` (`[B]`) from every root on the device: steps the environment there and, with
    /// tree reuse, keeps the subtree under each action (a fresh root where it was never expanded).
    /// Reads back the transition (`[B, S]` and `[B]`) only.
    fn run_advance(&mut self, actions: &[u32], out: &mut Transition) -> Result<()> {
        if self.env.is_none() {
            return Err(Error::config(
                "a planner over a model has no environment to step: plan from the next roots' states instead of `advance`",
            ));
        }
        let b = self.trees();
        let s = self.problem.state_size;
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

    /// Records `kernels` over all trees into `enc`, as one compute pass with the forest's bind
    /// group.
    pub(super) fn encode(&self, enc: &mut wgpu::CommandEncoder, kernels: &[Kernel]) {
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
        let (b, s) = (self.trees(), self.problem.state_size);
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
        source: Source<'_>,
        root_legal: Option<&[bool]>,
        results: &mut Results,
    ) -> Result<()> {
        match (&source, self.env.is_some()) {
            (Source::Evaluator(_), true) | (Source::Model(_), false) => {}
            (Source::Evaluator(e), false) => {
                return Err(Error::config(format!(
                    "this GPU executor searches a model; evaluator `{}` needs one made for an environment (GpuExecutor::new)",
                    e.name()
                )));
            }
            (Source::Model(m), true) => {
                return Err(Error::config(format!(
                    "this GPU executor steps an environment; model `{}` needs one made for it (GpuExecutor::for_model)",
                    m.name()
                )));
            }
        }
        self.run_search(stats, source, root_legal, results)?;
        // A root with no legal action is terminal on the device: no simulation passed any of its
        // edges (the CPU executor refuses it before searching).
        let a = results.actions;
        if (self.problem.masked || root_legal.is_some())
            && let Some(t) = (0..results.trees)
                .find(|&t| results.visits[t * a..(t + 1) * a].iter().all(|&v| v == 0))
        {
            return Err(crate::backend::no_legal_action(&format!("tree {t}'s root")));
        }
        Ok(())
    }

    fn advance(&mut self, actions: &[u32], out: &mut Transition) -> Result<()> {
        self.run_advance(actions, out)
    }

    fn reroot(
        &mut self,
        _path: &[u32],
        _states: &[f32],
        _reuse: bool,
        _kept: &mut [bool],
    ) -> Result<()> {
        Err(Error::config(
            "the GPU executor keeps a model's trees only through `advance` with an environment: plan from fresh roots (`plan`), or use backend cpu for `advance_model`",
        ))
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

    fn set_seed(&mut self, seed: u64) {
        self.cfg.seed = seed;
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

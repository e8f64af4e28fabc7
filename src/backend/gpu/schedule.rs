//! The kernel schedule of a search, as a pure function of what the search runs ([`steps`]): which
//! kernels run in which order, and where the host evaluates. The executor walks it
//! (`GpuExecutor::run_search`): it records the dispatches into one command encoder and submits
//! once, except that a host evaluation submits what came before it, and a profiled search
//! submits and times each kernel on its own.
//!
//! A search is `root_prepare`, the roots' evaluation, `begin`, then its simulations, then
//! `summary`. The simulations are, with the uniform evaluator, `simulate.wgsl` dispatches of up to
//! `sim_chunk` simulations each (enough for the largest target); with a device MLP, select and
//! expand, then per wave the evaluation's passes and one fused step (backup, then the next wave's
//! select and expand: `simulate.wgsl` wave_step); with a host evaluator, or when profiling (to
//! time the phases apart), one dispatch per phase and simulation.

use super::choices::{GpuEvaluator, MlpKernel};
use super::layout::MLP_ROWS_HIDDEN_MAX;
use super::pipelines::Kernel;
use crate::eval::MlpShape;

/// One step of a search's schedule on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Step {
    /// A kernel over all trees.
    Dispatch(Kernel),
    /// The host evaluates the flagged leaves (`Tree::leaf_eval`) of simulation `Some(i)`, or the
    /// unevaluated roots (`None`).
    HostEvaluate(Option<u32>),
    /// A model on the host expands the flagged leaves of simulation `Some(i)` (their states
    /// gathered by `model_prepare`), or evaluates the unevaluated roots (`None`).
    HostModel(Option<u32>),
}

/// The schedule of one search whose leaves a model on the host expands, of `sims` simulations at
/// most: `root_prepare`, the roots' model call, `begin`; per simulation select, `model_prepare`,
/// the model call, `expand_model` and backup; then `summary`.
pub(super) fn model_steps(sims: u32) -> Vec<Step> {
    let mut schedule = vec![
        Step::Dispatch(Kernel::RootPrepare),
        Step::HostModel(None),
        Step::Dispatch(Kernel::Begin),
    ];
    for i in 0..sims {
        schedule.extend([
            Step::Dispatch(Kernel::Select),
            Step::Dispatch(Kernel::ModelPrepare),
            Step::HostModel(Some(i)),
            Step::Dispatch(Kernel::ExpandModel),
            Step::Dispatch(Kernel::Backup),
        ]);
    }
    schedule.push(Step::Dispatch(Kernel::Summary));
    schedule
}

/// The schedule of one search with `evaluator` (its MLP evaluated by `kernel`) of `sims`
/// simulations at most (`search::max_simulations`), the uniform evaluator running `sim_chunk`
/// (at least 1) per dispatch; `profiling` runs every phase as a kernel of its own.
pub(super) fn steps(
    evaluator: GpuEvaluator,
    kernel: MlpKernel,
    sims: u32,
    sim_chunk: u32,
    profiling: bool,
) -> Vec<Step> {
    let eval = |sim: Option<u32>| -> Vec<Step> {
        match eval_kernels(evaluator, kernel) {
            Some(ks) => ks.iter().map(|&k| Step::Dispatch(k)).collect(),
            None => vec![Step::HostEvaluate(sim)],
        }
    };
    let mut schedule = vec![Step::Dispatch(Kernel::RootPrepare)];
    schedule.extend(eval(None));
    schedule.push(Step::Dispatch(Kernel::Begin));
    match (
        simulate_kernel(evaluator, kernel),
        wave_kernels(evaluator, kernel),
        profiling,
    ) {
        (Some(k), _, false) => {
            for _ in 0..sims.div_ceil(sim_chunk).max(1) {
                schedule.push(Step::Dispatch(k));
            }
        }
        (None, Some((passes, step)), false) => {
            schedule.extend([
                Step::Dispatch(Kernel::Select),
                Step::Dispatch(Kernel::Expand),
            ]);
            for _ in 0..sims {
                schedule.extend(passes.iter().map(|&k| Step::Dispatch(k)));
                schedule.push(Step::Dispatch(step));
            }
        }
        _ => {
            for i in 0..sims {
                schedule.extend([
                    Step::Dispatch(Kernel::Select),
                    Step::Dispatch(Kernel::Expand),
                ]);
                schedule.extend(eval(Some(i)));
                schedule.push(Step::Dispatch(Kernel::Backup));
            }
        }
    }
    schedule.push(Step::Dispatch(Kernel::Summary));
    schedule
}

/// The evaluate pass's kernels, `None` for a host evaluator. The MLP: the three batched passes
/// of `shaders/mlp.wgsl`, the hidden layer a tiled GEMM over all trees (`tiled`), one thread
/// per tree (`rows`), or `shaders/mlp_lanes.wgsl` (`lanes`); with `GROVE_GPU_MLP=per-tree`
/// the per-tree kernels of `evaluate.wgsl` (one thread per tree for h <= 128, else one
/// workgroup per tree), kept to compare against.
pub(super) fn eval_kernels(
    evaluator: GpuEvaluator,
    kernel: MlpKernel,
) -> Option<&'static [Kernel]> {
    match (evaluator, kernel) {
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
        (GpuEvaluator::Mlp(m), MlpKernel::PerTree) if m.hidden <= MLP_ROWS_HIDDEN_MAX => {
            Some(&[Kernel::EvaluateMlpRows])
        }
        (GpuEvaluator::Mlp(_), MlpKernel::PerTree) => Some(&[Kernel::EvaluateMlp]),
        (GpuEvaluator::Host, _) => None,
    }
}

/// The simulation loop in a kernel for this evaluator, if it has one (`simulate.wgsl`; uniform
/// only, see there).
fn simulate_kernel(evaluator: GpuEvaluator, kernel: MlpKernel) -> Option<Kernel> {
    match eval_kernels(evaluator, kernel) {
        Some([Kernel::EvaluateUniform]) => Some(Kernel::SimulateUniform),
        _ => None,
    }
}

/// A device evaluator's passes that need the whole wave (all but its per-tree end) and the
/// fused kernel that ends each wave (`simulate.wgsl`: the MLP's heads where they run per
/// tree, then backup and the next wave's select and expand); `None` for a host evaluator.
fn wave_kernels(evaluator: GpuEvaluator, kernel: MlpKernel) -> Option<(&'static [Kernel], Kernel)> {
    let ks = eval_kernels(evaluator, kernel)?;
    Some(match ks.split_last() {
        Some((Kernel::MlpHeads, passes)) => (passes, Kernel::WaveStepHeads),
        _ => (ks, Kernel::WaveStep),
    })
}

/// The hidden width of the batched MLP passes (`shaders/mlp.wgsl`): their activation buffers' and
/// dispatches' size; 0 where they do not run.
pub(super) fn batched_hidden(evaluator: GpuEvaluator, kernel: MlpKernel) -> usize {
    match (evaluator, kernel) {
        (GpuEvaluator::Mlp(m), MlpKernel::Tiled | MlpKernel::Lanes | MlpKernel::Rows) => m.hidden,
        _ => 0,
    }
}

/// The kernels an executor compiles: every search kernel, and [`Kernel::LANES`] (compiled for the
/// network's shape) where `kernel` is [`MlpKernel::Lanes`].
pub(super) fn compiled_kernels(
    evaluator: GpuEvaluator,
    kernel: MlpKernel,
) -> (Vec<Kernel>, Option<MlpShape>) {
    let mut ks = Kernel::SEARCH.to_vec();
    match evaluator {
        GpuEvaluator::Mlp(m) if kernel == MlpKernel::Lanes => {
            ks.extend(Kernel::LANES);
            (ks, Some(m))
        }
        _ => (ks, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Activation;

    fn mlp(hidden: usize) -> GpuEvaluator {
        GpuEvaluator::Mlp(MlpShape {
            obs: 4,
            hidden,
            actions: 2,
            activation: Activation::Elu,
        })
    }

    fn dispatches(s: &[Step]) -> usize {
        s.iter().filter(|s| matches!(s, Step::Dispatch(_))).count()
    }

    /// An MLP search of n simulations on the batched passes: root_prepare, the roots' three
    /// passes, begin, select and expand, n waves of two passes and the fused step, summary:
    /// 3n + 8 dispatches (104 at n = 32); the per-tree kernel: 2n + 6.
    #[test]
    fn an_mlp_search_is_3n_plus_8_dispatches() {
        for kernel in [MlpKernel::Tiled, MlpKernel::Rows, MlpKernel::Lanes] {
            let s = steps(mlp(64), kernel, 32, 16, false);
            assert_eq!(s.len(), 104, "{kernel:?}");
            assert_eq!(dispatches(&s), 104, "{kernel:?}");
            let hidden = match kernel {
                MlpKernel::Tiled => Kernel::MlpHiddenTiled,
                MlpKernel::Rows => Kernel::MlpHiddenRows,
                _ => Kernel::MlpHiddenLanes,
            };
            let d = Step::Dispatch;
            assert_eq!(
                s[..9],
                [
                    d(Kernel::RootPrepare),
                    d(Kernel::MlpInput),
                    d(hidden),
                    d(Kernel::MlpHeads),
                    d(Kernel::Begin),
                    d(Kernel::Select),
                    d(Kernel::Expand),
                    d(Kernel::MlpInput),
                    d(hidden),
                ]
            );
            assert_eq!(s[9], d(Kernel::WaveStepHeads));
            assert_eq!(s[103], d(Kernel::Summary));
        }
        for (h, eval) in [(128, Kernel::EvaluateMlpRows), (129, Kernel::EvaluateMlp)] {
            let s = steps(mlp(h), MlpKernel::PerTree, 32, 16, false);
            assert_eq!(s.len(), 2 * 32 + 6);
            assert_eq!(s[1], Step::Dispatch(eval));
            assert_eq!(s[6], Step::Dispatch(Kernel::WaveStep));
        }
    }

    /// A uniform search runs its simulations in dispatches of at most `sim_chunk` (16 on hardware,
    /// fewer on a software adapter), at least one even for no simulations.
    #[test]
    fn a_uniform_search_is_chunked() {
        for chunk in [16, 3, 1] {
            for n in [0, 1, 15, 16, 17, 100, 200] {
                let s = steps(GpuEvaluator::Uniform, MlpKernel::Tiled, n, chunk, false);
                let sims = s
                    .iter()
                    .filter(|&&k| k == Step::Dispatch(Kernel::SimulateUniform))
                    .count() as u32;
                assert_eq!(sims, n.div_ceil(chunk).max(1), "n = {n}, chunk = {chunk}");
                assert!(sims * chunk >= n);
                assert_eq!(s.len() as u32, sims + 4);
                assert_eq!(
                    s[..3],
                    [
                        Step::Dispatch(Kernel::RootPrepare),
                        Step::Dispatch(Kernel::EvaluateUniform),
                        Step::Dispatch(Kernel::Begin),
                    ]
                );
                assert_eq!(s.last(), Some(&Step::Dispatch(Kernel::Summary)));
            }
        }
    }

    /// A host evaluator gets a host step for the roots and one per wave, between expand and
    /// backup, profiled or not.
    #[test]
    fn a_host_evaluator_gets_a_host_step_per_wave() {
        for profiling in [false, true] {
            let s = steps(GpuEvaluator::Host, MlpKernel::Tiled, 5, 16, profiling);
            let mut want = vec![
                Step::Dispatch(Kernel::RootPrepare),
                Step::HostEvaluate(None),
                Step::Dispatch(Kernel::Begin),
            ];
            for i in 0..5 {
                want.extend([
                    Step::Dispatch(Kernel::Select),
                    Step::Dispatch(Kernel::Expand),
                    Step::HostEvaluate(Some(i)),
                    Step::Dispatch(Kernel::Backup),
                ]);
            }
            want.push(Step::Dispatch(Kernel::Summary));
            assert_eq!(s, want);
        }
    }

    /// Profiling runs every phase of every simulation as a kernel of its own: no fused kernel, and
    /// per simulation select, expand, the evaluation's kernels and backup.
    #[test]
    fn profiling_runs_the_phases_apart() {
        let fused = [
            Kernel::SimulateUniform,
            Kernel::WaveStep,
            Kernel::WaveStepHeads,
        ];
        for (e, kernel, per_eval) in [
            (GpuEvaluator::Uniform, MlpKernel::Tiled, 1),
            (mlp(64), MlpKernel::Tiled, 3),
            (mlp(64), MlpKernel::PerTree, 1),
        ] {
            let s = steps(e, kernel, 7, 16, true);
            assert!(
                s.iter()
                    .all(|k| !fused.iter().any(|&f| *k == Step::Dispatch(f)))
            );
            assert_eq!(s.len(), 3 + per_eval + 7 * (3 + per_eval));
            let backups = s
                .iter()
                .filter(|&&k| k == Step::Dispatch(Kernel::Backup))
                .count();
            assert_eq!(backups, 7);
        }
    }

    /// Every kernel a schedule dispatches is compiled, the lanes kernel (and the network's shape
    /// it is compiled for) only where it runs; the batched passes' width is the network's.
    #[test]
    fn the_compiled_kernels_cover_every_schedule() {
        for e in [GpuEvaluator::Uniform, GpuEvaluator::Host, mlp(64), mlp(200)] {
            for kernel in MlpKernel::ALL {
                let (compiled, lanes) = compiled_kernels(e, kernel);
                for profiling in [false, true] {
                    for step in steps(e, kernel, 20, 4, profiling) {
                        if let Step::Dispatch(k) = step {
                            assert!(compiled.contains(&k), "{e:?} {kernel:?}: {k:?}");
                        }
                    }
                }
                let runs_lanes = matches!(e, GpuEvaluator::Mlp(_)) && kernel == MlpKernel::Lanes;
                assert_eq!(lanes.is_some(), runs_lanes, "{e:?} {kernel:?}");
                let batched = matches!(e, GpuEvaluator::Mlp(_)) && kernel != MlpKernel::PerTree;
                assert_eq!(batched_hidden(e, kernel) > 0, batched, "{e:?} {kernel:?}");
            }
        }
    }
}

//! What a software adapter allows beyond the limits wgpu reports: the loop limit of Mesa's
//! llvmpipe (lavapipe), and the forest sizes and simulation chunks that stay inside it.
//!
//! llvmpipe compiles every loop of a shader with one shared counter per invocation (gallivm's
//! loop limiter, `LP_MAX_TGSI_LOOP_ITERATIONS` = 65535, there to stop runaway shaders): once an
//! invocation has run 65535 loop iterations in all, every loop it enters or is in ends at once,
//! silently. A kernel past that budget leaves its outputs partly unwritten or wrong, with no error.
//! This was the cause of the two unexplained llvmpipe failures of earlier versions: the
//! one-thread-per-tree MLP kernel at h = 256 (h^2 = 65536 iterations in its hidden layer alone;
//! `tests/gpu.rs` `software_loop_limit_is_what_llvmpipe_does` reproduces it in a ten-line shader)
//! and that kernel looped over all simulations in one dispatch. Hardware drivers have no such
//! limit.
//!
//! The bounds below count, per kernel invocation, every loop iteration the shaders can run (the
//! loops of `shaders/*.wgsl` and `shaders/envs/*.wgsl`, each counted at its largest trip count).
//! On a software adapter the GPU executor keeps every kernel inside [`SOFTWARE_LOOP_LIMIT`]: the
//! forest's capacity at most [`max_capacity`] (a growing forest stops growing there, and tree
//! reuse then keeps what fits, counted as trimmed), and the uniform search's dispatches of at most
//! [`sim_chunk`] simulations; `CapacityBound` applies both to one executor.

use super::choices::Problem;
use super::device::GpuContext;
use super::layout::{MLP_HIDDEN_MAX, MLP_OUTPUTS_MAX, MLP_ROWS_HIDDEN_MAX, Params, SIM_CHUNK};
use crate::error::{Error, Result};
use crate::search::{Baseline, SearchConfig, Simulations};

/// Loop iterations one invocation may run on llvmpipe (`LP_MAX_TGSI_LOOP_ITERATIONS`).
pub const SOFTWARE_LOOP_LIMIT: u64 = 65535;

/// Loop iterations of one environment step in the environment shaders: racecar's 50 substeps,
/// two angle-wrapping loops of at most 64 (`shaders/envs/math.wgsl`), acrobot's 4 RK4 stages;
/// rounded up.
const ENV_STEP_LOOPS: u64 = 256;

/// Sequential Halving's schedule loop (`considered_visit`, at most 64 rounds).
const HALVING_ROUNDS: u64 = 64;

/// The sizes the bounds depend on.
#[derive(Clone, Copy, Debug)]
pub struct LoopShape {
    /// A: actions.
    pub a: u64,
    /// S: state values.
    pub s: u64,
    /// O: observation values.
    pub o: u64,
    /// K: the window baseline's ring (0 without one).
    pub k: u64,
    /// The deepest walk below the root (`max_depth`).
    pub max_depth: u64,
    /// The MLP heads' loops where they end each wave in the same invocation as backup, select
    /// and expand (`simulate.wgsl` wave_step_heads; [`LoopShape::heads`]), else 0.
    pub heads: u64,
}

impl LoopShape {
    /// The largest advance (`shaders/forest.wgsl`) in a tree of `n` nodes: the root's state and
    /// step, then reroot's three passes over the used nodes, the last copying S state values and
    /// A edges of each kept node, and the clearing of the others (A edges each): at most
    /// n (3 + S + A) with every node kept, n (4 + A) with none; more than `reset_roots` runs.
    pub fn forest(&self, n: u64) -> u64 {
        n * (self.a + self.s + 4) + 3 * self.s + ENV_STEP_LOOPS
    }

    /// The loops of the MLP heads of hidden width `h` (0: none) run per tree with A actions:
    /// h (A + 1) for the logits and the value, 3A for the softmax.
    pub fn heads(h: u64, a: u64) -> u64 {
        if h == 0 { 0 } else { h * (a + 1) + 3 * a }
    }

    /// One simulation (`simulate.wgsl`'s loop body, or one fused wave step) in a tree of `n`
    /// nodes: the walk, at most min(max_depth, n) levels plus the last node, each scoring A
    /// edges (Gumbel: completed Q and the policy, 4A; the parent's mean value, A more) plus
    /// Sequential Halving's schedule at the root; the expansion (S state values three times, O
    /// observations, one environment step); the uniform evaluation (A) or the MLP heads
    /// (`heads`); the backup (the new node's A priors, the path, the end of the n_base phase:
    /// the window ring and A root visits).
    pub fn simulation(&self, n: u64) -> u64 {
        let levels = self.max_depth.min(n) + 1;
        self.heads
            + levels * (4 * self.a + 2)
            + HALVING_ROUNDS
            + 5 * self.a
            + 3 * self.s
            + self.o
            + self.k
            + ENV_STEP_LOOPS
            + 1
    }

    /// The largest MLP kernel invocation for hidden width `h` (`shaders/evaluate.wgsl` and
    /// `shaders/mlp.wgsl`): the per-tree rows kernel (h <= 128) runs O h + h + h^2 + (A + 1) h;
    /// the per-tree workgroup kernel h / 64 (O + h + A + 1) + 64 (A + 1); the batched passes at
    /// most h (A + 1) (the heads), 17 h (the rows GEMM) or h / 32 x 193 + 72 (a tile: 32 staging
    /// and 32 x 5 multiply-add iterations per step of 32, then the 8 x 8 outputs). The lanes kernel
    /// (`shaders/mlp_lanes.wgsl`) has no loop but its 16 stores, far below all of these.
    pub fn mlp(&self, h: u64) -> u64 {
        let rows = if h <= MLP_ROWS_HIDDEN_MAX as u64 {
            self.o * h + h + h * h + (self.a + 1) * h
        } else {
            0
        };
        let group = h.div_ceil(64) * (self.o + h + self.a + 1) + 64 * (self.a + 1);
        let heads = h * (self.a + 1) + 3 * MLP_OUTPUTS_MAX as u64;
        rows.max(group)
            .max(heads)
            .max(17 * h)
            .max(h.div_ceil(32) * 193 + 72)
    }
}

/// The largest capacity whose every kernel stays inside [`SOFTWARE_LOOP_LIMIT`] on a software
/// adapter: advance in a full tree, and one simulation walking as deep as the tree allows.
pub fn max_capacity(shape: &LoopShape) -> usize {
    // Both bounds grow with n; find the largest n by bisection over [1, 2^20].
    let fits = |n: u64| {
        shape.forest(n) <= SOFTWARE_LOOP_LIMIT && shape.simulation(n) <= SOFTWARE_LOOP_LIMIT
    };
    let (mut lo, mut hi) = (0u64, 1u64 << 20);
    while lo < hi {
        let mid = (lo + hi).div_ceil(2);
        if fits(mid) { lo = mid } else { hi = mid - 1 }
    }
    lo as usize
}

/// Simulations per `simulate.wgsl` dispatch on a software adapter in trees of `n` nodes: as many
/// as fit the loop limit, at most [`SIM_CHUNK`], at least 1 (n at most [`max_capacity`] makes one
/// fit).
pub fn sim_chunk(shape: &LoopShape, n: u64) -> u32 {
    let per = shape.simulation(n).max(1);
    (SOFTWARE_LOOP_LIMIT / per).clamp(1, SIM_CHUNK as u64) as u32
}

/// Whether an MLP of hidden width up to the pass's largest fits: checked in the tests, since every
/// MLP kernel's loops are bounded by the network alone.
pub fn mlp_fits(shape: &LoopShape) -> bool {
    shape.mlp(MLP_HIDDEN_MAX as u64) <= SOFTWARE_LOOP_LIMIT
}

/// What bounds a forest's capacity on this device: nothing, or on a software adapter its loop
/// limit ([`max_capacity`]), for the loops of a problem searched with `cfg`.
#[derive(Clone, Copy, Debug)]
pub(super) struct CapacityBound {
    /// The sizes the loop bounds depend on.
    loops: LoopShape,
    /// The most nodes per tree (`usize::MAX` on hardware).
    pub(super) max: usize,
    /// The adapter is a software one (the bound applies).
    software: bool,
}

impl CapacityBound {
    /// The bound for `problem` and `cfg` on `ctx`, with the MLP's heads run per tree at the end of each
    /// wave when `heads_hidden` > 0 (`wave_step_heads`, the batched MLP of that hidden width).
    pub(super) fn new(
        ctx: &GpuContext,
        problem: &Problem,
        cfg: &SearchConfig,
        heads_hidden: usize,
    ) -> Self {
        let k = match cfg.simulations {
            Simulations::Adaptive {
                baseline: Baseline::Window { k },
                ..
            } => k,
            _ => 0,
        };
        let a = problem.actions as u64;
        let loops = LoopShape {
            a,
            s: problem.state_size as u64,
            o: problem.obs_size as u64,
            k: k as u64,
            max_depth: cfg.max_depth as u64,
            heads: LoopShape::heads(heads_hidden as u64, a),
        };
        let software = ctx.adapter.software;
        let max = if software {
            max_capacity(&loops)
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
    pub(super) fn start(&self, ctx: &GpuContext, cfg: &SearchConfig) -> Result<usize> {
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
    pub(super) fn check(&self, ctx: &GpuContext, capacity: usize) -> Result<()> {
        if capacity <= self.max {
            return Ok(());
        }
        let l = &self.loops;
        Err(Error::config(format!(
            "GPU adapter {} is a software adapter, and grove keeps every shader invocation within Mesa llvmpipe's {} loop iterations (past them llvmpipe ends the loops silently); with A = {}, S = {} and max_depth = {} a tree may hold at most {} nodes there, and this forest needs {capacity} per tree; lower n_MCTS or `capacity` (or max_depth), or use a hardware adapter or the CPU backend",
            ctx.adapter.name, SOFTWARE_LOOP_LIMIT, l.a, l.s, l.max_depth, self.max
        )))
    }

    /// The parameters that follow from trees of `capacity` nodes: N, the kept subtree's most nodes
    /// and the simulations per `simulate.wgsl` dispatch (`SIM_CHUNK`, or on a software adapter
    /// as many as its loop limit allows).
    pub(super) fn apply(&self, cfg: &SearchConfig, params: &mut Params, capacity: usize) {
        params.n = capacity as u32;
        params.kept_max = cfg.kept_max_within(capacity, self.max) as u32;
        params.sim_chunk = if self.software {
            sim_chunk(&self.loops, capacity as u64)
        } else {
            SIM_CHUNK
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(a: u64, s: u64, max_depth: u64) -> LoopShape {
        LoopShape {
            a,
            s,
            o: s,
            k: 8,
            max_depth,
            heads: LoopShape::heads(1024, a),
        }
    }

    #[test]
    fn capacities_and_chunks_stay_inside_the_limit() {
        for (a, s) in [(2, 4), (3, 6), (9, 5)] {
            for depth in [1, 200, 100_000] {
                let sh = shape(a, s, depth);
                let n = max_capacity(&sh) as u64;
                assert!(n > 100, "A {a} S {s} depth {depth}: {n}");
                assert!(sh.forest(n) <= SOFTWARE_LOOP_LIMIT);
                let over = sh.forest(n + 1).max(sh.simulation(n + 1));
                assert!(
                    over > SOFTWARE_LOOP_LIMIT,
                    "A {a} S {s} depth {depth}: {n} is not the most"
                );
                for m in [1, 33, n / 2, n] {
                    let chunk = sim_chunk(&sh, m) as u64;
                    assert!(
                        chunk * sh.simulation(m) <= SOFTWARE_LOOP_LIMIT,
                        "{m}: {chunk}"
                    );
                }
            }
        }
        // CartPole at the default max_depth: a forest of n = 32 runs whole chunks of 16.
        assert_eq!(sim_chunk(&shape(2, 4, 200), 33), SIM_CHUNK);
        assert!(mlp_fits(&shape(9, 8, 200)));
    }
}

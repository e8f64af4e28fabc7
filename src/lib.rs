//! grove: AlphaZero-style Monte Carlo tree search over many independent trees at once.
//!
//! Layers, each depending only on those below it (see `docs/design.md`):
//! - [`sweep`]: n_MCTS x variant x seed grids of training runs, resumable, and their figures;
//! - [`train`]: the AlphaZero loop under a budget, replay memory, Table A-1 presets;
//! - [`planner`]: batched planning as a library call ([`Planner`]), on either executor ([`Backend`]);
//! - [`backend`]: the executors of the search phases behind one trait ([`backend::Executor`]:
//!   CPU, rayon; GPU, WGSL passes on wgpu);
//! - [`search`]: the algorithm, per tree (tree policies, backup, statistics, adaptive search);
//! - [`forest`]: struct-of-arrays storage of B trees;
//! - [`env`](mod@env): batched environments (CartPole, MountainCar, Acrobot, a racecar stand-in);
//! - [`eval`]: leaf evaluators (uniform, rollout, the candle MLP);
//! - [`report`]: CSV/JSONL records and plots;
//! - [`grid`]: the n_MCTS axis of a grid of runs, shared by sweeps and their figures;
//! - [`rng`], [`error`]: counter-based random numbers and the one error type;
//! - [`limits`]: the sizes a user may ask for and the memory check;
//! - [`interrupt`]: a stop request that training, sweeps and benches check (Ctrl-C in Python).

#![deny(missing_docs)]

pub mod backend;
pub mod bench;
pub mod env;
pub mod error;
pub mod eval;
pub mod forest;
pub mod grid;
pub mod interrupt;
pub mod limits;
pub mod model;
pub mod planner;
pub mod report;
pub mod rng;
pub mod search;
pub mod sweep;
pub mod train;
pub mod tree;

/// The README's code blocks, compiled and run as doctests (so the README cannot drift from the API).
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

/// docs/design.md's code blocks, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../docs/design.md")]
pub struct DesignDoctests;

pub use backend::Transition;
pub use env::{BatchEnv, EnvOptions, RewardVariant};
pub use error::{Error, Result};
pub use eval::Evaluator;
pub use planner::{Backend, Planner};
pub use search::SearchConfig;

/// Sets up the CPU thread count once, before any pool starts: candle 0.11 reads `RAYON_NUM_THREADS`
/// on every matmul and falls back to re-reading the CPU description (about 9x slower at batch 1)
/// when it is unset. `threads = 0` means one per available core. Keeps a value already set.
///
/// It also sets `CANDLE_NUM_THREADS=1` (unless set): candle's elementwise pool busy-waits on its
/// workers, and the network's elementwise work (at most 256 x 256 values) is memory-bound, so
/// spreading it only costs; matmuls still use `RAYON_NUM_THREADS`.
pub fn init_threads(threads: usize) {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
            // SAFETY: as below.
            unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
        }
        if std::env::var_os("RAYON_NUM_THREADS").is_none() {
            let n = if threads == 0 {
                std::thread::available_parallelism().map_or(1, |n| n.get())
            } else {
                threads
            };
            // SAFETY: called before grove starts any thread of its own; the binary calls it first
            // thing in `main`, and tests get the variable from `.cargo/config.toml`.
            unsafe { std::env::set_var("RAYON_NUM_THREADS", n.to_string()) };
        }
    });
}

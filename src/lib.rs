//! grove: AlphaZero-style Monte Carlo tree search over many independent trees at once.
//!
//! Layers, each depending only on those below it (see `DESIGN.md`):
//! - [`planner`]: batched planning as a library call;
//! - [`backend`]: executors of the search phases (CPU: rayon);
//! - [`search`]: the algorithm, per tree (tree policies, backup, statistics, adaptive search);
//! - [`forest`]: struct-of-arrays storage of B trees;
//! - [`env`]: batched environments (CartPole, MountainCar, Acrobot, a racecar stand-in);
//! - [`eval`]: leaf evaluators (uniform, rollout), used by the backends;
//! - [`rng`], [`error`]: counter-based random numbers and the one error type.

pub mod backend;
pub mod env;
pub mod error;
pub mod eval;
pub mod forest;
pub mod planner;
pub mod rng;
pub mod search;

pub use env::{BatchEnv, EnvOptions, RewardVariant};
pub use error::{Error, Result};
pub use eval::Evaluator;
pub use planner::Planner;
pub use search::SearchConfig;

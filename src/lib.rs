//! grove: AlphaZero-style Monte Carlo tree search over many independent trees at once.
//!
//! Layers, each depending only on those below it (see `DESIGN.md`):
//! - [`env`]: batched environments (CartPole, MountainCar, Acrobot, a racecar stand-in);
//! - [`rng`]: counter-based random numbers shared by every layer;
//! - [`error`]: the one error type.

pub mod env;
pub mod error;
pub mod rng;

pub use env::{BatchEnv, EnvOptions, RewardVariant};
pub use error::{Error, Result};

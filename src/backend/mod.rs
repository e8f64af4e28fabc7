//! Executors of the search phases over the forest layout. `cpu` runs them as rayon loops over
//! ranges of trees with one batched evaluator call per simulation wave.

pub mod cpu;
pub mod gpu;

pub use cpu::CpuBackend;

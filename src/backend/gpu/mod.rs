//! The GPU executor (wgpu): the forest lives in storage buffers with the CPU layout, and every phase
//! of a simulation is a WGSL compute pass over all trees (`shaders/`). One search records every
//! simulation into one command encoder, submits once, and reads back only the per-tree root results.
//!
//! - [`device`]: adapters, the device (requested with the adapter's own limits), shader compilation;
//! - [`envs`]: the WGSL environments and a batch-step kernel for parity tests;
//! - [`buffers`]: the forest and per-tree buffers, their shapes, and the shared bind group;
//! - [`pipelines`]: one compute pipeline per kernel, built from `shaders/*.wgsl`;
//! - [`search`]: the driver ([`GpuExecutor`], the GPU [`crate::backend::Executor`]): begin,
//!   n x (select, expand, evaluate, backup), summary; tree reuse (`advance`) on the device.
//!
//! Per simulation, for all B trees: `select` walks each tree by the policy of `search::policy`;
//! `expand` steps the WGSL environment and allocates the child; `evaluate_uniform`/`evaluate_mlp`
//! values the new leaves; `backup` stores the evaluation and returns up to the root
//! (`search::backup`), with adaptive n_MCTS (4-1) decided there per tree. Scores use the same
//! operation order as the CPU, and ln n / sqrt n come from host-computed tables, so the uniform
//! evaluator gives the CPU backend's visit counts exactly.

pub mod buffers;
pub mod device;
pub mod envs;
pub mod layout;
pub mod limits;
pub mod pipelines;
pub mod search;

pub use device::{AdapterChoice, AdapterSummary, GpuContext, INSTALL_HINT, list_adapters};
pub use pipelines::MlpKernel;
pub use search::GpuExecutor;

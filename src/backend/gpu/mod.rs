//! The GPU executor (wgpu): the forest lives in storage buffers with the CPU layout, and every phase
//! of a simulation is a WGSL compute pass over all trees (`shaders/`). One search records every
//! simulation into one command encoder, submits once, and reads back only the per-tree root results.
//!
//! From the bottom up (each module imports only those above it in this list):
//! - [`choices`]: what a search runs under: the adapter, the forest layout, the MLP kernel, the
//!   evaluator on the device, the problem (an environment on the device, or a model on the host);
//! - [`layout`]: the device layout, declared once: the uniform block, the per-tree record, the
//!   storage buffers, the codes, the WGSL prelude;
//! - [`device`]: adapters, the device (requested with the adapter's own limits), shader compilation;
//! - [`limits`]: a software adapter's loop limit, and the capacity bound it puts on a forest;
//! - [`envs`]: the WGSL environments, glued into the phase shaders (it also re-exports the
//!   environment runners of `probes` at their public path, the one name that points down the list);
//! - [`buffers`]: every buffer on the device: the forest and per-tree buffers, the shared bind
//!   groups, uploads and readbacks;
//! - [`pipelines`]: one compute pipeline per kernel, built from `shaders/*.wgsl`, and its dispatch;
//! - `params`: a search's configuration as the uniform block's values;
//! - `schedule`: which kernels a search runs in which order (a pure function, tested alone);
//! - `host`, `host_eval`, `host_model`, `profile`: a search's host halves per tree, the bridges
//!   to an evaluator without a shader and to a model on the host, and the profiled walk's timing;
//! - [`search`]: the driver ([`GpuExecutor`], the GPU [`crate::backend::Executor`]) wiring them:
//!   begin, n x (select, expand, evaluate, backup), summary; tree reuse (`advance`) on the device;
//! - `probes`: what the tests run beside a search (the evaluate pass and an environment step
//!   alone).
//!
//! Per simulation, for all B trees: `select` walks each tree by the policy of `search::policy`;
//! `expand` steps the WGSL environment and allocates the child; `evaluate_uniform`/`evaluate_mlp`
//! values the new leaves; `backup` stores the evaluation and returns up to the root
//! (`search::backup`), with adaptive n_MCTS (4-1) decided there per tree. Scores use the same
//! operation order as the CPU, and ln n / sqrt n come from host-computed tables, so the uniform
//! evaluator gives the CPU backend's visit counts exactly.

pub mod buffers;
pub mod choices;
pub mod device;
pub mod envs;
mod host;
mod host_eval;
mod host_model;
pub mod layout;
pub mod limits;
mod params;
pub mod pipelines;
mod probes;
mod profile;
mod schedule;
pub mod search;

pub use choices::{AdapterChoice, ForestLayout, MlpKernel, Problem};
pub use device::{AdapterSummary, GpuContext, INSTALL_HINT, list_adapters};
pub use search::GpuExecutor;

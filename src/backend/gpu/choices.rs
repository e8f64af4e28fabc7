//! The choices a GPU search runs under, at the bottom of the GPU modules (this file imports none of
//! them): which adapter ([`AdapterChoice`]), how the forest lies on the device ([`ForestLayout`]),
//! which kernels evaluate an MLP ([`MlpKernel`]), what the evaluator is on the device
//! (`GpuEvaluator`), and what the device knows of the problem ([`Problem`]: an environment stepped
//! there, or a model on the host); each with how it is named, parsed and defaulted.

use crate::env::{BatchEnv, RewardVariant};
use crate::error::{Error, Result};
use crate::eval::{DeviceEvaluator, Evaluator, Mlp, MlpShape};
use crate::model::Model;

/// Which adapter to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AdapterChoice {
    /// A hardware GPU when there is one (discrete first, then integrated, virtual, other), else
    /// the software adapter.
    #[default]
    Auto,
    /// Hardware GPUs only.
    Hardware,
    /// The software adapter only (`--adapter software`): Mesa llvmpipe/lavapipe, WARP, SwiftShader.
    Software,
}

impl AdapterChoice {
    /// Parses `auto`, `hardware` (or `gpu`) and `software` (or `cpu`, `fallback`).
    pub fn parse(s: &str) -> Result<Self> {
        crate::error::check_name("adapter", s)?;
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(AdapterChoice::Auto),
            "hardware" | "gpu" => Ok(AdapterChoice::Hardware),
            "software" | "cpu" | "fallback" => Ok(AdapterChoice::Software),
            other => Err(Error::config(format!(
                "unknown adapter `{other}`; valid: auto, hardware, software"
            ))),
        }
    }
}

/// How the forest's node and edge arrays lie on the device (the shaders index them only through
/// `node_at`, `edge_at` and `state_at` of `shaders/common.wgsl`, which read `TREE_BLOCK`).
///
/// Element `j` (of `m` per node: 1, A or S) of node `i` of tree `t`, with N nodes per tree, is at
/// `(((t / K) * N + i) * m + j) * K + t % K` for a block of K trees: `Rows` is K = 1, the CPU's
/// `[B, N, m]`; `Blocked` is K = [`super::layout::TREE_BLOCK`], `[B / K, N, m, K]` with B padded
/// to a multiple of K, so that the threads of a one-thread-per-tree kernel, which serve
/// neighbouring trees and stand at the same node and edge in lockstep far more often than not
/// (the root, each wave's first levels), read and write neighbouring words: one memory
/// transaction per warp where `Rows` takes one per thread (nodes of neighbouring trees are `N m`
/// words apart there). The conversions and the block size are in [`super::layout`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForestLayout {
    /// Tree-major, as [`crate::forest::Forest`] (K = 1).
    Rows,
    /// Trees innermost in blocks of [`super::layout::TREE_BLOCK`].
    Blocked,
}

impl ForestLayout {
    /// The environment variable `GROVE_GPU_LAYOUT` (`blocked` or `rows`) if set, else the layout
    /// for this adapter: blocked on hardware, where a warp's 32 reads of one field coalesce into
    /// one transaction; rows on a software adapter, whose SIMD lanes gather word by word either
    /// way (on llvmpipe the two run within noise of each other, docs/performance.md).
    pub fn for_adapter(software: bool) -> Result<Self> {
        match std::env::var("GROVE_GPU_LAYOUT").as_deref() {
            Err(_) | Ok("") => Ok(if software {
                ForestLayout::Rows
            } else {
                ForestLayout::Blocked
            }),
            Ok(name) if name == ForestLayout::Blocked.name() => Ok(ForestLayout::Blocked),
            Ok(name) if name == ForestLayout::Rows.name() => Ok(ForestLayout::Rows),
            Ok(other) => Err(Error::config(format!(
                "GROVE_GPU_LAYOUT = `{other}` names no forest layout; use `blocked` or `rows` (unset: blocked on a hardware adapter, rows on a software one)"
            ))),
        }
    }

    /// Its name, as `GROVE_GPU_LAYOUT` takes it.
    pub const fn name(self) -> &'static str {
        match self {
            ForestLayout::Rows => "rows",
            ForestLayout::Blocked => "blocked",
        }
    }
}

/// The widest hidden layer `shaders/mlp_lanes.wgsl` takes: its k steps are written out for h and
/// its compile time grows faster than h (on llvmpipe about 0.7 s at h = 33, 2.5 s at 256, 3 s at
/// 300, and 100 s at 512); wider networks use the tiled GEMM.
pub const LANES_HIDDEN_MAX: usize = 320;

/// Which kernels evaluate the MLP on the device: the environment variable `GROVE_GPU_MLP`
/// (`tiled`, `lanes`, `rows` or `per-tree`), read when a [`super::GpuContext`] is made
/// ([`super::GpuContext::with_choices`] sets another). Unset, it is [`MlpKernel::for_adapter`]'s
/// choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MlpKernel {
    /// `shaders/mlp.wgsl`: three batched passes over all trees, the hidden layer a tiled GEMM
    /// (the default on a hardware adapter).
    Tiled,
    /// The same passes with the hidden layer from `shaders/mlp_lanes.wgsl`: one thread per tree
    /// and 16 units per dispatch, the sum along h written out for the network's width and every
    /// weight's address a constant (the default on a software adapter that has immediates, for
    /// h <= [`LANES_HIDDEN_MAX`]; wider networks use the tiled GEMM).
    Lanes,
    /// The same passes with the GEMM one thread per tree (`mlp_hidden_rows`).
    Rows,
    /// `shaders/evaluate.wgsl`: one matrix-vector product per tree (the kernel before the tiled
    /// one, kept to compare against).
    PerTree,
}

impl MlpKernel {
    /// Every kernel.
    pub const ALL: [MlpKernel; 4] = [
        MlpKernel::Tiled,
        MlpKernel::Lanes,
        MlpKernel::Rows,
        MlpKernel::PerTree,
    ];

    /// Its name, as `GROVE_GPU_MLP` takes it.
    pub const fn name(self) -> &'static str {
        match self {
            MlpKernel::Tiled => "tiled",
            MlpKernel::Lanes => "lanes",
            MlpKernel::Rows => "rows",
            MlpKernel::PerTree => "per-tree",
        }
    }

    /// The kernel for an adapter: `lanes` on a software adapter with immediates (the faster one
    /// there, docs/performance.md), `tiled` elsewhere.
    pub fn for_adapter(software: bool, immediates: bool) -> Self {
        if software && immediates {
            MlpKernel::Lanes
        } else {
            MlpKernel::Tiled
        }
    }

    /// The choice `GROVE_GPU_MLP` names (unset or empty: `None`, the adapter's choice). Whether
    /// the device can run it (`lanes` needs immediates) is checked by an MLP search.
    pub fn from_env() -> Result<Option<Self>> {
        match std::env::var("GROVE_GPU_MLP").as_deref() {
            Err(_) | Ok("") => Ok(None),
            Ok(name) if let Some(&k) = Self::ALL.iter().find(|k| k.name() == name) => Ok(Some(k)),
            Ok(other) => Err(Error::config(format!(
                "GROVE_GPU_MLP = `{other}` names no GPU MLP kernel; use `tiled`, `lanes`, `rows` or \
                 `per-tree`, or leave it unset for the adapter's choice"
            ))),
        }
    }

    /// The kernel a search of network `m` runs when this one is chosen: `lanes` past
    /// [`LANES_HIDDEN_MAX`] falls back to `tiled`.
    pub fn for_shape(self, m: MlpShape) -> Self {
        match self {
            MlpKernel::Lanes if m.hidden > LANES_HIDDEN_MAX => MlpKernel::Tiled,
            k => k,
        }
    }

    /// The kernel a search with `evaluator` runs when this one is chosen ([`MlpKernel::for_shape`]
    /// for an MLP), or an error where that is `lanes` and the device has no `immediates`: only a
    /// search that evaluates an MLP on the device runs the lanes kernel.
    pub(super) fn for_search(self, evaluator: GpuEvaluator, immediates: bool) -> Result<Self> {
        let kernel = match evaluator {
            GpuEvaluator::Mlp(m) => self.for_shape(m),
            _ => self,
        };
        if matches!(evaluator, GpuEvaluator::Mlp(_)) && kernel == MlpKernel::Lanes && !immediates {
            return Err(Error::config(
                "the `lanes` GPU MLP kernel needs immediates (push constants), which this adapter \
                 does not offer; choose `tiled`, `rows` or `per-tree` (GROVE_GPU_MLP), or leave \
                 GROVE_GPU_MLP unset for the adapter's choice",
            ));
        }
        Ok(kernel)
    }
}

/// The evaluator of the device's evaluate pass (from [`Evaluator::device`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum GpuEvaluator {
    /// pi = 1/A, V = 0 (`eval::UniformEvaluator`).
    Uniform,
    /// The two-headed MLP; its weights are uploaded whenever the network's generation changes.
    Mlp(MlpShape),
    /// An evaluator without a shader, run on the host: each wave's leaves are read back,
    /// evaluated, and their outputs written to the device (one round trip per simulation).
    Host,
}

impl GpuEvaluator {
    /// What `evaluator` is on the device, with its network where it is an MLP.
    pub(super) fn of(evaluator: &dyn Evaluator) -> (Self, Option<&Mlp>) {
        match evaluator.device() {
            Some(DeviceEvaluator::Uniform) => (GpuEvaluator::Uniform, None),
            Some(DeviceEvaluator::Mlp(m)) => (GpuEvaluator::Mlp(m.shape()), Some(m)),
            None => (GpuEvaluator::Host, None),
        }
    }

    /// The network's shape where it is an MLP.
    pub(super) fn mlp(self) -> Option<MlpShape> {
        match self {
            GpuEvaluator::Mlp(m) => Some(m),
            _ => None,
        }
    }
}

/// What the device must know of the problem a search plans: an environment with a WGSL twin
/// (stepped on the device), or a model's sizes where a model on the host expands the leaves
/// (`super::host_model`).
#[derive(Clone, Debug)]
pub struct Problem {
    /// The environment's or the model's name, for errors and shader labels.
    pub name: String,
    /// A.
    pub actions: usize,
    /// S.
    pub state_size: usize,
    /// O (0 for a model: it reads states).
    pub obs_size: usize,
    /// A two-player zero-sum environment (`BatchEnv::zero_sum`; a model gives its discounts).
    pub zero_sum: bool,
    /// Legal-action masks at every node (`BatchEnv::has_legal_actions`, `Model::masks`).
    pub masked: bool,
    /// The environment's normalized reward variant.
    pub reward_norm: bool,
    /// A model on the host expands the leaves.
    pub host_model: bool,
    /// The model has chance nodes (`Model::num_outcomes` > 0).
    pub stochastic: bool,
}

impl Problem {
    /// An environment stepped on the device.
    pub fn of_env(env: &dyn BatchEnv) -> Problem {
        Problem {
            name: env.name().to_string(),
            actions: env.num_actions(),
            state_size: env.state_size(),
            obs_size: env.obs_size(),
            zero_sum: env.zero_sum(),
            masked: env.has_legal_actions(),
            reward_norm: env.reward_variant() == RewardVariant::Norm,
            host_model: false,
            stochastic: false,
        }
    }

    /// A model called on the host once per wave.
    pub fn of_model(model: &dyn Model) -> Problem {
        Problem {
            name: model.name().to_string(),
            actions: model.num_actions(),
            state_size: model.state_size(),
            obs_size: 0,
            zero_sum: false,
            masked: model.masks(),
            reward_norm: false,
            host_model: true,
            stochastic: model.num_outcomes() > 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Activation;

    /// `lanes` on a software adapter that has immediates, `tiled` otherwise; `lanes` falls back
    /// to `tiled` past its widest layer.
    #[test]
    fn the_mlp_kernel_follows_the_adapter_and_the_width() {
        assert_eq!(MlpKernel::for_adapter(true, true), MlpKernel::Lanes);
        assert_eq!(MlpKernel::for_adapter(true, false), MlpKernel::Tiled);
        assert_eq!(MlpKernel::for_adapter(false, true), MlpKernel::Tiled);
        let shape = |hidden| MlpShape {
            obs: 4,
            hidden,
            actions: 2,
            activation: Activation::Elu,
        };
        let max = LANES_HIDDEN_MAX;
        assert_eq!(MlpKernel::Lanes.for_shape(shape(max)), MlpKernel::Lanes);
        assert_eq!(MlpKernel::Lanes.for_shape(shape(max + 1)), MlpKernel::Tiled);
        assert_eq!(MlpKernel::Rows.for_shape(shape(max + 1)), MlpKernel::Rows);
        // Every name parses back to its kernel.
        for k in MlpKernel::ALL {
            assert_eq!(
                MlpKernel::ALL.iter().find(|j| j.name() == k.name()),
                Some(&k)
            );
        }
    }

    /// Only an MLP search needs immediates for `lanes`; a uniform or host search keeps the
    /// context's kernel whatever it is.
    #[test]
    fn only_an_mlp_search_needs_immediates_for_lanes() {
        let m = MlpShape {
            obs: 4,
            hidden: 8,
            actions: 2,
            activation: Activation::Elu,
        };
        let lanes = MlpKernel::Lanes;
        assert!(lanes.for_search(GpuEvaluator::Mlp(m), false).is_err());
        assert_eq!(
            lanes.for_search(GpuEvaluator::Mlp(m), true).unwrap(),
            MlpKernel::Lanes
        );
        for e in [GpuEvaluator::Uniform, GpuEvaluator::Host] {
            assert_eq!(lanes.for_search(e, false).unwrap(), MlpKernel::Lanes);
        }
        // Past the widest lanes layer the tiled GEMM runs, which needs no immediates.
        let wide = MlpShape {
            hidden: LANES_HIDDEN_MAX + 1,
            ..m
        };
        assert_eq!(
            lanes.for_search(GpuEvaluator::Mlp(wide), false).unwrap(),
            MlpKernel::Tiled
        );
    }
}

//! The WGSL environments: each environment that has one gives its WGSL twin ([`BatchEnv::wgsl`];
//! the built-ins' are `shaders/envs/*.wgsl`), glued here into the phase shaders. The batch-step
//! kernel that tests them against the Rust step is a probe (`super::probes`), re-exported here
//! where it has always been.

use super::layout::S_MAX;
use crate::env::{BatchEnv, WgslEnv};
use crate::error::{Error, Result};

/// The parity runners of the environment shaders, at their public path (`tests/gpu.rs`,
/// `tests/custom_env.rs`); they live with the other test probes.
pub use super::probes::{step_and_observe_on_device, step_on_device};

/// `sin_cos`, `wrap_angle`, `clip`: shared by the environment shaders.
pub const MATH_WGSL: &str = include_str!("../../../shaders/envs/math.wgsl");

/// The WGSL twin of `env` ([`BatchEnv::wgsl`]), or an error saying that it has none.
pub fn env_source(env: &dyn BatchEnv) -> Result<WgslEnv> {
    env.wgsl().ok_or_else(|| {
        Error::config(format!(
            "environment `{}` has no WGSL step (`BatchEnv::wgsl`), so the GPU backend cannot run it; use the CPU backend, or `auto`, which picks it",
            env.name()
        ))
    })
}

/// The environment part of every phase shader: the math helpers, the environment, and
/// `env_step(s, a) -> Step` / `env_observe(s) -> State` / `env_legal(s, a) -> bool` bound to it
/// and its reward variant, with `legal_bits(s) -> u32` over `env_legal` and
/// `node_legal_bits(t, g) -> u32`, the legal actions of tree t's global node g (from its state).
pub fn env_glue(env: &dyn BatchEnv) -> Result<String> {
    let WgslEnv {
        source: src,
        prefix,
    } = env_source(env)?;
    if env.state_size() > S_MAX || env.obs_size() > S_MAX {
        return Err(Error::config(format!(
            "environment `{}` has S = {} and O = {}; the GPU backend allows at most {S_MAX} each",
            env.name(),
            env.state_size(),
            env.obs_size()
        )));
    }
    // A masked environment's twin defines `<prefix>_legal(s, a) -> bool` (`BatchEnv::wgsl`).
    let legal = if env.has_legal_actions() {
        format!("return {prefix}_legal(s, a);")
    } else {
        "return true;".to_string()
    };
    Ok(format!(
        "{MATH_WGSL}\n{src}\n\
         fn env_step(s: State, a: u32) -> Step {{ return {prefix}_step(s, a, P.reward_norm != 0u); }}\n\
         fn env_observe(s: State) -> State {{ return {prefix}_observe(s); }}\n\
         fn env_legal(s: State, a: u32) -> bool {{ {legal} }}\n\
         // The legal actions of state s as bits (masked environments have A <= 32).\n\
         fn legal_bits(s: State) -> u32 {{\n\
             var bits = 0u;\n\
             for (var k = 0u; k < P.a; k++) {{ if env_legal(s, k) {{ bits |= 1u << k; }} }}\n\
             return bits;\n\
         }}\n\
         fn node_legal_bits(t: u32, g: u32) -> u32 {{ return legal_bits(node_state(g)); }}\n"
    ))
}

/// The part of every phase shader that stands for the environment when a model on the host
/// expands the leaves (`super::host_model`): no environment is stepped on the device (`expand`,
/// `step_batch` and `advance` are never dispatched, so their `env_step` is a terminal stub), and
/// a new node's legal actions are the bits the host wrote to `host_legal`.
pub fn host_model_glue() -> String {
    "// A model on the host expands the leaves: nothing below is stepped on the device.\n\
     fn env_step(s: State, a: u32) -> Step { var out: Step; out.next = s; out.done = true; return out; }\n\
     fn env_observe(s: State) -> State { return s; }\n\
     fn node_legal_bits(t: u32, g: u32) -> u32 { return host_legal[t]; }\n"
        .to_string()
}

//! Batched environments: B states in, B next states, rewards and terminated flags out.
//!
//! Every array is a flat row-major slice, the layout the forest stores (`[B, S]`: the S values of one
//! state are contiguous). Shapes and actions are checked once per call by the trait's provided
//! methods; the per-environment kernels (`*_unchecked`) then run without bounds checks in the loop.
//!
//! The environment is the true model the search plans against (the thesis plans with the real
//! simulator), so it must be deterministic: the same state and action always give the same result.
//!
//! Speed: the kernels are written as scalar code for one state and run by the block drivers below
//! (`step_rows`, `step_lanes`, `step_blocks`), fixed-size loops that LLVM vectorizes; the
//! math they call ([`math::sin_cos`]) is branch-free for the same reason. A state's result does not
//! depend on its position in the batch (every lane runs the same instructions), so a batch equals
//! its states stepped one at a time, bit for bit.

pub mod acrobot;
pub mod cartpole;
pub mod connect_four;
pub mod game2048;
pub mod math;
pub mod mountain_car;
pub mod racecar;
pub mod tictactoe;

use crate::error::{Error, Result, check_len};
use serde::{Deserialize, Serialize};

/// Which reward function an environment uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardVariant {
    /// Gymnasium's reward (or the stand-in's own, for racecar).
    Raw,
    /// The thesis's fixed normalization (A.1, A.2), or grove's analogue where the thesis gives none.
    Norm,
}

impl RewardVariant {
    /// The suffix of the registry name: `""` or `"-norm"`.
    pub fn suffix(self) -> &'static str {
        match self {
            RewardVariant::Raw => "",
            RewardVariant::Norm => "-norm",
        }
    }
}

/// An environment's WGSL twin: what the GPU executor compiles into every phase shader after
/// `shaders/common.wgsl` and `shaders/envs/math.wgsl` (`sin_cos`, `wrap_angle`, `clip`).
///
/// `source` defines, for `p` = `prefix`,
///
/// ```text
/// fn <p>_step(s: State, a: u32, norm: bool) -> Step   // one decision; `norm`: the -norm rewards
/// fn <p>_observe(s: State) -> State                   // the observation, in the first O slots
/// fn <p>_legal(s: State, a: u32) -> bool              // only where `has_legal_actions`
/// ```
///
/// where `State` is `array<f32, 12>` (`S_MAX`) (the first S slots used) and `Step` is `struct { next: State,
/// reward: f32, done: bool }`. Names of its own should start with the prefix, so they cannot meet
/// grove's. The built-ins' sources are `shaders/envs/*.wgsl`; `examples/custom_env.rs` writes one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WgslEnv {
    /// The WGSL functions (and any constants and helpers they need).
    pub source: std::borrow::Cow<'static, str>,
    /// The prefix of `<prefix>_step` and `<prefix>_observe`.
    pub prefix: std::borrow::Cow<'static, str>,
}

impl WgslEnv {
    /// A twin from static source, as the built-ins give it.
    pub const fn from_static(source: &'static str, prefix: &'static str) -> Self {
        WgslEnv {
            source: std::borrow::Cow::Borrowed(source),
            prefix: std::borrow::Cow::Borrowed(prefix),
        }
    }
}

/// A batch of B environments that share one model. Implementations are stateless: the state lives in
/// the caller's arrays (the forest), so one instance serves any number of trees and threads.
pub trait BatchEnv: Send + Sync {
    /// Registry name, with the reward variant (`cartpole`, `cartpole-norm`, ...).
    fn name(&self) -> &str;
    /// S: f32 values per state (what the dynamics need).
    fn state_size(&self) -> usize;
    /// O: f32 values per observation (what a network sees).
    fn obs_size(&self) -> usize;
    /// A: number of discrete actions, `0..A`.
    fn num_actions(&self) -> usize;
    /// Decisions per episode before truncation.
    fn episode_limit(&self) -> usize;
    /// The reward function in use.
    fn reward_variant(&self) -> RewardVariant;

    /// Fills `states` (`[B, S]`) with initial states drawn from `seed`; state b uses random stream b,
    /// so a batch and its parts agree.
    fn reset_unchecked(&self, seed: u64, states: &mut [f32]);

    /// One decision for B states: `states`, `next` `[B, S]`, `actions`, `rewards`, `terminated` `[B]`.
    /// Callers must have checked shapes and actions (see [`BatchEnv::step`]).
    fn step_unchecked(
        &self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    );

    /// The environment's WGSL twin for the GPU executor, or `None` (the default): then a planner
    /// on `Backend::Gpu` refuses the environment and `Backend::Auto` searches it on the CPU. On a
    /// software adapter grove bounds each kernel's loop iterations (`backend::gpu::limits`)
    /// assuming an environment step runs at most 256 loop iterations, as the built-in ones do;
    /// a step with longer loops there can pass llvmpipe's limit and be cut off silently.
    fn wgsl(&self) -> Option<WgslEnv> {
        None
    }

    /// Writes the observations (`[B, O]`) of `states` (`[B, S]`). Default: the state itself (O = S).
    fn observe_unchecked(&self, states: &[f32], obs: &mut [f32]) {
        obs.copy_from_slice(states);
    }

    /// A two-player zero-sum game with alternating moves: every reward is from the view of the
    /// player who moved, and every non-terminal transition hands the move over (discount
    /// `-gamma`, so that values are from the view of the player to move). Default: `false`, one
    /// player.
    fn zero_sum(&self) -> bool {
        false
    }

    /// The environment has actions that are illegal in some states ([`BatchEnv::legal_actions`]).
    /// Default: `false`, every action legal everywhere.
    fn has_legal_actions(&self) -> bool {
        false
    }

    /// Writes the legal actions (`[B, A]`, `true` = legal) of `states` (`[B, S]`). Default: all
    /// legal. An environment that overrides it returns `true` from
    /// [`BatchEnv::has_legal_actions`]; a state with no legal action is treated as terminal.
    fn legal_actions_unchecked(&self, states: &[f32], legal: &mut [bool]) {
        let _ = states;
        legal.fill(true);
    }

    /// Checked [`BatchEnv::legal_actions_unchecked`].
    fn legal_actions(&self, states: &[f32], legal: &mut [bool]) -> Result<()> {
        let (s, a) = (self.state_size(), self.num_actions());
        let b = states.len() / s;
        check_len(
            "legal-action states",
            || format!("[B, S] with S = {s}"),
            b * s,
            states.len(),
        )?;
        check_len(
            "legal actions",
            || format!("[B, A] = [{b}, {a}]"),
            b * a,
            legal.len(),
        )?;
        self.legal_actions_unchecked(states, legal);
        Ok(())
    }

    /// Checked [`BatchEnv::reset_unchecked`]: `states.len()` must be a multiple of S.
    fn reset(&self, seed: u64, states: &mut [f32]) -> Result<()> {
        let s = self.state_size();
        if !states.len().is_multiple_of(s) {
            return Err(Error::Shape {
                what: "reset states",
                shape: format!("[B, S] with S = {s}"),
                expected: states.len().div_ceil(s) * s,
                got: states.len(),
            });
        }
        self.reset_unchecked(seed, states);
        Ok(())
    }

    /// Checked [`BatchEnv::step_unchecked`]: B is `actions.len()`; every other slice must match it and
    /// every action must be below A.
    fn step(
        &self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) -> Result<()> {
        let b = actions.len();
        let s = self.state_size();
        let shape = || format!("[B, S] = [{b}, {s}]");
        check_len("step states", shape, b * s, states.len())?;
        check_len("step next states", shape, b * s, next.len())?;
        check_len("step rewards", || format!("[B] = [{b}]"), b, rewards.len())?;
        check_len(
            "step terminated",
            || format!("[B] = [{b}]"),
            b,
            terminated.len(),
        )?;
        check_actions(self, actions)?;
        self.step_unchecked(states, actions, next, rewards, terminated);
        Ok(())
    }

    /// Checked [`BatchEnv::observe_unchecked`].
    fn observe(&self, states: &[f32], obs: &mut [f32]) -> Result<()> {
        let (s, o) = (self.state_size(), self.obs_size());
        let b = states.len() / s;
        check_len(
            "observe states",
            || format!("[B, S] with S = {s}"),
            b * s,
            states.len(),
        )?;
        check_len(
            "observe obs",
            || format!("[B, O] = [{b}, {o}]"),
            b * o,
            obs.len(),
        )?;
        self.observe_unchecked(states, obs);
        Ok(())
    }
}

/// Returns an error naming the first action that is not below A.
pub fn check_actions<E: BatchEnv + ?Sized>(env: &E, actions: &[u32]) -> Result<()> {
    let a = env.num_actions() as u32;
    // One pass that vectorizes; the slow search for the culprit only runs on failure.
    if actions.iter().fold(0u32, |m, &x| m.max(x)) < a {
        return Ok(());
    }
    let index = actions.iter().position(|&x| x >= a).unwrap_or(0);
    Err(Error::InvalidAction {
        env: env.name().to_string(),
        index,
        action: actions[index],
        num_actions: a as usize,
    })
}

/// The usual lanes per block: two AVX2 (or one AVX-512) vectors of f32.
pub(crate) const BLOCK: usize = 16;

/// One block of L rows: states, actions, next states, rewards, terminated.
pub(crate) type BlockKernel<'a, const S: usize, const L: usize> = (
    &'a [[f32; S]; L],
    &'a [u32; L],
    &'a mut [[f32; S]; L],
    &'a mut [f32; L],
    &'a mut [bool; L],
);

/// Drives a block kernel over a `[B, S]` batch, L rows at a time, as fixed-size arrays (no bounds
/// checks, fixed trip counts: what LLVM's vectorizer needs). The last partial block is padded (with
/// copies of its first state and action) and run through the same code, so a state's result never
/// depends on its position in the batch or on B, and B = 1 costs one block rather than a
/// masked-gather epilogue. Callers must have checked the shapes (`states`, `next`: B * S;
/// `rewards`, `terminated`: B); on a mismatch this writes less, never panics.
#[inline(always)]
pub(crate) fn step_blocks<const S: usize, const L: usize, F>(
    states: &[f32],
    actions: &[u32],
    next: &mut [f32],
    rewards: &mut [f32],
    terminated: &mut [bool],
    kernel: F,
) where
    F: Fn(BlockKernel<'_, S, L>),
{
    let (rows, _) = states.as_chunks::<S>();
    let (out_rows, _) = next.as_chunks_mut::<S>();
    let (s_blocks, s_tail) = rows.as_chunks::<L>();
    let (n_blocks, n_tail) = out_rows.as_chunks_mut::<L>();
    let (a_blocks, a_tail) = actions.as_chunks::<L>();
    let (r_blocks, r_tail) = rewards.as_chunks_mut::<L>();
    let (t_blocks, t_tail) = terminated.as_chunks_mut::<L>();
    let blocks = s_blocks.iter().zip(n_blocks.iter_mut()).zip(
        a_blocks
            .iter()
            .zip(r_blocks.iter_mut().zip(t_blocks.iter_mut())),
    );
    for ((s, n), (a, (r, t))) in blocks {
        kernel((s, a, n, r, t));
    }
    let len = s_tail.len();
    if len == 0 || a_tail.len() != len {
        return;
    }
    // Fixed-count copies with a clamped index: small `memcpy` calls would cost more than the block.
    let mut s = [[0.0; S]; L];
    let mut a = [0; L];
    for i in 0..L {
        let j = if i < len { i } else { 0 };
        s[i] = s_tail[j];
        a[i] = a_tail[j];
    }
    let mut n = [[0.0; S]; L];
    let mut r = [0.0; L];
    let mut t = [false; L];
    kernel((&s, &a, &mut n, &mut r, &mut t));
    let outs = n_tail
        .iter_mut()
        .zip(r_tail.iter_mut().zip(t_tail.iter_mut()));
    for (i, (nt, (rt, tt))) in outs.enumerate() {
        *nt = n[i];
        *rt = r[i];
        *tt = t[i];
    }
}

/// [`step_blocks`] with a one-state kernel `f(state, action) -> (next, reward, terminated)`, run in a
/// fixed L-iteration loop per block (L = [`BLOCK`] = 16 unless a kernel gains from more lanes in
/// flight). LLVM vectorizes that loop: it de-interleaves the row-major `[L, S]` block into vector
/// registers with shuffles, runs `f` on 8 or 16 lanes at once and re-interleaves. So a kernel is
/// written once, as scalar code, and the public layout stays `[B, S]`.
///
/// `f` must be straight-line code (`if` only as a select of two values, `|` rather than `||`, no
/// loops with data-dependent trip counts, no calls that are not inlined) and capture only `Copy`
/// values, by `move`; otherwise the loop stays scalar (still correct, about 8x slower).
#[inline(always)]
pub(crate) fn step_rows<const S: usize, const L: usize, F>(
    states: &[f32],
    actions: &[u32],
    next: &mut [f32],
    rewards: &mut [f32],
    terminated: &mut [bool],
    f: F,
) where
    F: Fn([f32; S], u32) -> ([f32; S], f32, bool),
{
    step_blocks::<S, L, _>(
        states,
        actions,
        next,
        rewards,
        terminated,
        #[inline(always)]
        |(s, a, n, r, t)| {
            for i in 0..L {
                (n[i], r[i], t[i]) = f(s[i], a[i]);
            }
        },
    );
}

/// [`step_rows`] with the block transposed to struct-of-arrays form first (`x[k][i]`: component k of
/// lane i), so that the kernel's loop reads and writes unit-stride arrays. Which of the two is faster
/// depends on the kernel (measured with `benches/envs.rs`): for MountainCar (S = 2) LLVM gives the
/// interleaved form only 4 lanes and this one 8 (1.6x), for Acrobot's long kernel this one is 1.5x
/// faster, for CartPole the transposes cost more than they save (step_rows is 2x faster).
#[inline(always)]
pub(crate) fn step_lanes<const S: usize, const L: usize, F>(
    states: &[f32],
    actions: &[u32],
    next: &mut [f32],
    rewards: &mut [f32],
    terminated: &mut [bool],
    f: F,
) where
    F: Fn([f32; S], u32) -> ([f32; S], f32, bool),
{
    step_blocks::<S, L, _>(
        states,
        actions,
        next,
        rewards,
        terminated,
        #[inline(always)]
        |(s, a, n, r, t)| {
            let mut x = [[0.0f32; L]; S];
            for i in 0..L {
                for k in 0..S {
                    x[k][i] = s[i][k];
                }
            }
            let mut y = [[0.0f32; L]; S];
            for i in 0..L {
                let mut state = [0.0; S];
                for k in 0..S {
                    state[k] = x[k][i];
                }
                let (out, reward, done) = f(state, a[i]);
                for k in 0..S {
                    y[k][i] = out[k];
                }
                r[i] = reward;
                t[i] = done;
            }
            for i in 0..L {
                for k in 0..S {
                    n[i][k] = y[k][i];
                }
            }
        },
    );
}

/// Options that apply to every environment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnvOptions {
    /// Decisions per episode; `None` keeps the environment's default (200 for the classic-control
    /// tasks, as in the thesis; 20 for racecar).
    pub episode_limit: Option<usize>,
}

/// One entry of the registry: an environment family with its reward variants.
pub struct EnvSpec {
    /// Base name (`cartpole`); `<name>-norm` selects the normalized reward.
    pub name: &'static str,
    /// One line on the task and its source.
    pub description: &'static str,
    /// What the raw and normalized rewards are.
    pub rewards: &'static str,
    /// It has a `-norm` reward variant (the control tasks; a game's rewards are its outcome and
    /// have none).
    pub norm: bool,
    make: fn(RewardVariant, EnvOptions) -> Box<dyn BatchEnv>,
}

impl EnvSpec {
    /// The names it answers to: `name`, and `name-norm` where it has that variant.
    pub fn names(&self) -> Vec<String> {
        let variants: &[RewardVariant] = if self.norm {
            &[RewardVariant::Raw, RewardVariant::Norm]
        } else {
            &[RewardVariant::Raw]
        };
        variants
            .iter()
            .map(|v| format!("{}{}", self.name, v.suffix()))
            .collect()
    }
}

/// Every environment grove knows, in the order `grove envs` lists them.
pub fn registry() -> &'static [EnvSpec] {
    static REGISTRY: [EnvSpec; 5] = [
        EnvSpec {
            name: "cartpole",
            description: cartpole::DESCRIPTION,
            rewards: cartpole::REWARDS,
            norm: true,
            make: |r, o| Box::new(cartpole::CartPole::new(r, o)),
        },
        EnvSpec {
            name: "mountaincar",
            description: mountain_car::DESCRIPTION,
            rewards: mountain_car::REWARDS,
            norm: true,
            make: |r, o| Box::new(mountain_car::MountainCar::new(r, o)),
        },
        EnvSpec {
            name: "acrobot",
            description: acrobot::DESCRIPTION,
            rewards: acrobot::REWARDS,
            norm: true,
            make: |r, o| Box::new(acrobot::Acrobot::new(r, o)),
        },
        EnvSpec {
            name: "racecar",
            description: racecar::DESCRIPTION,
            rewards: racecar::REWARDS,
            norm: true,
            make: |r, o| Box::new(racecar::Racecar::new(r, o)),
        },
        EnvSpec {
            name: "tictactoe",
            description: tictactoe::DESCRIPTION,
            rewards: tictactoe::REWARDS,
            norm: false,
            // One variant, and no episode limit: `make_with` refuses one for a game.
            make: |_, _| Box::new(tictactoe::TicTacToe),
        },
    ];
    &REGISTRY
}

/// Every valid name, variants included (`cartpole, cartpole-norm, ...`).
pub fn names() -> Vec<String> {
    registry().iter().flat_map(EnvSpec::names).collect()
}

/// Splits a name into its registry entry and reward variant. Accepts Gymnasium ids too
/// (`CartPole-v1`, `MountainCar-v0`, `Acrobot-v1`) and `_` for `-`.
pub fn lookup(name: &str) -> Result<(&'static EnvSpec, RewardVariant)> {
    crate::error::check_name("environment", name)?;
    let lower = name.to_ascii_lowercase().replace('_', "");
    let (base, variant) = match lower.strip_suffix("-norm") {
        Some(b) => (b, RewardVariant::Norm),
        None => (lower.as_str(), RewardVariant::Raw),
    };
    let base = match base {
        "cartpole-v1" | "cartpole-v0" => "cartpole",
        "mountaincar-v0" => "mountaincar",
        "acrobot-v1" => "acrobot",
        other => other,
    };
    let spec = registry()
        .iter()
        .find(|s| s.name == base)
        .ok_or_else(|| Error::UnknownEnv {
            name: name.to_string(),
            valid: names().join(", "),
        })?;
    if variant == RewardVariant::Norm && !spec.norm {
        return Err(Error::config(format!(
            "`{name}`: {} has no -norm reward variant (a game's rewards are its outcome, already in [-1, 1]): use `{}`",
            spec.name, spec.name
        )));
    }
    Ok((spec, variant))
}

/// The environment registered under `name`, with default options.
pub fn make(name: &str) -> Result<Box<dyn BatchEnv>> {
    make_with(name, EnvOptions::default())
}

/// The environment registered under `name`, with `options`.
pub fn make_with(name: &str, options: EnvOptions) -> Result<Box<dyn BatchEnv>> {
    if options.episode_limit == Some(0) {
        return Err(Error::config("episode_limit must be at least 1 decision"));
    }
    let (spec, variant) = lookup(name)?;
    let env = (spec.make)(variant, options);
    if env.zero_sum() && options.episode_limit.is_some() {
        return Err(Error::config(format!(
            "{} is a game, which ends by its rules: an episode limit would cut games short with no outcome; leave episode_limit unset",
            spec.name
        )));
    }
    Ok(env)
}

/// One step of one state, for the environments' unit tests: `(next, reward, terminated)`.
/// Batched dynamics with chance outcomes (an environment: 2048's tile spawn, dice): what
/// [`crate::model::ChanceEnvModel`] searches and [`crate::model::SampledChanceModel`] samples. Shapes: states and
/// afterstates `[L, S]`, actions and outcomes `[L]`, distributions `[L, C]`, observations
/// `[L, O]`, legal actions `[L, A]`.
pub trait ChanceEnv: Send + Sync {
    /// A short name for records and errors.
    fn name(&self) -> &str;
    /// S: f32 values per state and afterstate.
    fn state_size(&self) -> usize;
    /// O: f32 values per observation (what an evaluator sees).
    fn obs_size(&self) -> usize;
    /// A.
    fn num_actions(&self) -> usize;
    /// C.
    fn num_outcomes(&self) -> usize;
    /// The afterstates and rewards of L (state, action) pairs.
    fn afterstate(
        &self,
        states: &[f32],
        actions: &[u32],
        afterstates: &mut [f32],
        rewards: &mut [f32],
    ) -> Result<()>;
    /// p(o | afterstate) of L afterstates (probabilities).
    fn outcome_probs(&self, afterstates: &[f32], probs: &mut [f32]) -> Result<()>;
    /// The next states of L (afterstate, outcome) pairs, and whether each episode ended there.
    fn resolve(
        &self,
        afterstates: &[f32],
        outcomes: &[u32],
        next: &mut [f32],
        terminated: &mut [bool],
    ) -> Result<()>;
    /// The observations of L states (or afterstates).
    fn observe(&self, states: &[f32], obs: &mut [f32]) -> Result<()>;
    /// The legal actions of L states.
    fn legal_actions(&self, states: &[f32], legal: &mut [bool]) -> Result<()>;
}

#[cfg(test)]
pub(crate) fn step_one<const S: usize>(
    env: &dyn BatchEnv,
    state: [f32; S],
    action: u32,
) -> ([f32; S], f32, bool) {
    let (mut n, mut r, mut t) = ([0.0; S], [0.0], [false]);
    env.step(&state, &[action], &mut n, &mut r, &mut t).unwrap();
    (n, r[0], t[0])
}

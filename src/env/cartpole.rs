//! CartPole-v1 (Gymnasium 1.3.0), batched. Constants and equations: `reference/CONSTANTS.md`.
//!
//! State `[x (m), x_dot (m/s), theta (rad), theta_dot (rad/s)]`, S = O = 4, A = 2 (push left, right).
//! One explicit Euler step of 0.02 s per decision, every update from the old state.

use super::math::{fma, sin_cos};
use super::{BLOCK, BatchEnv, EnvOptions, RewardVariant, step_rows};
use crate::rng;

/// One line on the task and its source (`grove envs`).
pub const DESCRIPTION: &str =
    "Gymnasium CartPole-v1: balance a pole on a cart (Euler, 0.02 s per step)";
/// What the raw and normalized rewards are (`grove envs`).
pub const REWARDS: &str =
    "raw: +1 per step (Gymnasium); norm (A.1): +0.005 per step, -1 on failure";

const GRAVITY: f32 = 9.8; // m/s^2
const MASS_CART: f32 = 1.0; // kg
const MASS_POLE: f32 = 0.1; // kg
const TOTAL_MASS: f32 = MASS_CART + MASS_POLE;
const HALF_LENGTH: f32 = 0.5; // m, half the pole's length
const INV_TOTAL_MASS: f32 = 1.0 / TOTAL_MASS; // 1/kg
const POLEMASS_LENGTH: f32 = MASS_POLE * HALF_LENGTH;
const FORCE_MAG: f32 = 10.0; // N
const TAU: f32 = 0.02; // s per step
/// Failure bound on the cart position `|x|` (m; strict inequality on the new state).
pub const X_THRESHOLD: f32 = 2.4; // m
/// Failure bound on the pole angle `|theta|` (rad, 12 degrees; strict inequality on the new state).
pub const THETA_THRESHOLD: f32 = 12.0 * 2.0 * std::f32::consts::PI / 360.0; // rad
/// Default episode limit: 200 decisions, as in the thesis (Gymnasium's v1 uses 500).
pub const DEFAULT_LIMIT: usize = 200;

/// Batched CartPole.
#[derive(Clone, Debug)]
pub struct CartPole {
    name: String,
    reward: RewardVariant,
    limit: usize,
}

impl CartPole {
    /// CartPole with the `reward` variant (name `cartpole` or `cartpole-norm`) and `options`'
    /// episode limit.
    pub fn new(reward: RewardVariant, options: EnvOptions) -> Self {
        CartPole {
            name: format!("cartpole{}", reward.suffix()),
            reward,
            limit: options.episode_limit.unwrap_or(DEFAULT_LIMIT),
        }
    }
}

impl BatchEnv for CartPole {
    fn name(&self) -> &str {
        &self.name
    }
    fn state_size(&self) -> usize {
        4
    }
    fn obs_size(&self) -> usize {
        4
    }
    fn num_actions(&self) -> usize {
        2
    }
    fn episode_limit(&self) -> usize {
        self.limit
    }
    fn reward_variant(&self) -> RewardVariant {
        self.reward
    }

    fn wgsl(&self) -> Option<super::WgslEnv> {
        Some(super::WgslEnv::from_static(
            include_str!("../../shaders/envs/cartpole.wgsl"),
            "cartpole",
        ))
    }

    fn reset_unchecked(&self, seed: u64, states: &mut [f32]) {
        for (b, s) in states.chunks_exact_mut(4).enumerate() {
            for (k, v) in s.iter_mut().enumerate() {
                *v = rng::uniform_in(seed, b as u64, k as u64, -0.05, 0.05);
            }
        }
    }

    fn step_unchecked(
        &self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) {
        let (r_alive, r_fail) = match self.reward {
            RewardVariant::Raw => (1.0, 1.0),
            RewardVariant::Norm => (0.005, -1.0),
        };
        step_rows::<4, BLOCK, _>(
            states,
            actions,
            next,
            rewards,
            terminated,
            #[inline(always)]
            move |s, a| {
                let [x, x_dot, theta, theta_dot] = s;
                let force = if a == 1 { FORCE_MAG } else { -FORCE_MAG };
                let (sin, cos) = sin_cos(theta);
                // Divisions by the constant total mass are multiplications by its inverse and
                // `a * b + c` is fused: each differs from Gymnasium's f64 evaluation by about an f32 ulp,
                // and one true division per state is left.
                let temp =
                    fma(POLEMASS_LENGTH * theta_dot * theta_dot, sin, force) * INV_TOTAL_MASS;
                let theta_acc = fma(GRAVITY, sin, -cos * temp)
                    / (HALF_LENGTH * fma(-MASS_POLE * INV_TOTAL_MASS, cos * cos, 4.0 / 3.0));
                let x_acc = fma(-POLEMASS_LENGTH * INV_TOTAL_MASS * theta_acc, cos, temp);
                // Euler: every update from the old state.
                let nx = fma(TAU, x_dot, x);
                let ntheta = fma(TAU, theta_dot, theta);
                let n = [
                    nx,
                    fma(TAU, x_acc, x_dot),
                    ntheta,
                    fma(TAU, theta_acc, theta_dot),
                ];
                // `|`, not `||`: no short-circuit branches in the vector loop.
                // |x| > bound is Gymnasium's `x < -bound or x > bound`, NaN included (not terminal).
                let done = (nx.abs() > X_THRESHOLD) | (ntheta.abs() > THETA_THRESHOLD);
                (n, if done { r_fail } else { r_alive }, done)
            },
        );
    }
}

//! CartPole-v1 (Gymnasium 1.3.0), batched. Constants and equations: `reference/CONSTANTS.md`.
//!
//! State `[x (m), x_dot (m/s), theta (rad), theta_dot (rad/s)]`, S = O = 4, A = 2 (push left, right).
//! One explicit Euler step of 0.02 s per decision, every update from the old state.

use super::math::sin_cos;
use super::{BatchEnv, EnvOptions, RewardVariant};
use crate::rng;

pub const DESCRIPTION: &str =
    "Gymnasium CartPole-v1: balance a pole on a cart (Euler, 0.02 s per step)";
pub const REWARDS: &str =
    "raw: +1 per step (Gymnasium); norm (A.1): +0.005 per step, -1 on failure";

const GRAVITY: f32 = 9.8; // m/s^2
const MASS_CART: f32 = 1.0; // kg
const MASS_POLE: f32 = 0.1; // kg
const TOTAL_MASS: f32 = MASS_CART + MASS_POLE;
const HALF_LENGTH: f32 = 0.5; // m, half the pole's length
const POLEMASS_LENGTH: f32 = MASS_POLE * HALF_LENGTH;
const FORCE_MAG: f32 = 10.0; // N
const TAU: f32 = 0.02; // s per step
/// Failure bounds (strict inequalities on the new state).
pub const X_THRESHOLD: f32 = 2.4; // m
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
        let it = states.chunks_exact(4).zip(next.chunks_exact_mut(4)).zip(
            actions
                .iter()
                .zip(rewards.iter_mut().zip(terminated.iter_mut())),
        );
        for ((s, n), (&a, (r, t))) in it {
            let (x, x_dot, theta, theta_dot) = (s[0], s[1], s[2], s[3]);
            let force = if a == 1 { FORCE_MAG } else { -FORCE_MAG };
            let (sin, cos) = sin_cos(theta);
            let temp = (force + POLEMASS_LENGTH * theta_dot * theta_dot * sin) / TOTAL_MASS;
            let theta_acc = (GRAVITY * sin - cos * temp)
                / (HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * cos * cos / TOTAL_MASS));
            let x_acc = temp - POLEMASS_LENGTH * theta_acc * cos / TOTAL_MASS;
            let nx = x + TAU * x_dot;
            let ntheta = theta + TAU * theta_dot;
            n[0] = nx;
            n[1] = x_dot + TAU * x_acc;
            n[2] = ntheta;
            n[3] = theta_dot + TAU * theta_acc;
            let done = nx < -X_THRESHOLD
                || nx > X_THRESHOLD
                || ntheta < -THETA_THRESHOLD
                || ntheta > THETA_THRESHOLD;
            *t = done;
            *r = if done { r_fail } else { r_alive };
        }
    }
}

//! MountainCar-v0 (Gymnasium 1.3.0), batched. Constants and equations: `reference/CONSTANTS.md`.
//!
//! State `[position (m), velocity (m/step)]`, S = O = 2, A = 3 (push left, none, right). Gymnasium's
//! units are nominal: the track is `y = sin(3x)` and velocity is the position change per step.
//! One step: `velocity += (action - 1) * force - cos(3 * position) * gravity`, clipped to
//! +-0.07; `position += velocity`, clipped to [-1.2, 0.6]; at the left wall a negative velocity
//! becomes 0. The goal is `position >= 0.5` with `velocity >= 0`.

use super::math::{clip, cos, fma};
use super::{BLOCK, BatchEnv, EnvOptions, RewardVariant, step_lanes};
use crate::rng;

/// One line on the task and its source (`grove envs`).
pub const DESCRIPTION: &str =
    "Gymnasium MountainCar-v0: drive an underpowered car up a hill (-1 per step until the goal)";
/// What the raw and normalized rewards are (`grove envs`).
pub const REWARDS: &str =
    "raw: -1 per step (Gymnasium); norm (A.2): -0.005 per step, +1 on reaching the goal";

/// Left end of the track (m); the car stops dead against this wall.
pub const MIN_POSITION: f32 = -1.2;
/// Right end of the track (m).
pub const MAX_POSITION: f32 = 0.6;
/// Speed limit (m/step), both directions.
pub const MAX_SPEED: f32 = 0.07;
/// The flag (m): reaching `position >= GOAL_POSITION` with `velocity >= GOAL_VELOCITY` ends the episode.
pub const GOAL_POSITION: f32 = 0.5;
/// Minimum velocity at the goal (m/step).
pub const GOAL_VELOCITY: f32 = 0.0;
/// Engine: velocity change per step per unit of push (m/step^2).
const FORCE: f32 = 0.001;
/// Gravity along the slope, times `cos(3 * position)` (m/step^2).
const GRAVITY: f32 = 0.0025;
/// Reset: position ~ U(-0.6, -0.4) m, velocity 0.
const RESET_LOW: f32 = -0.6;
const RESET_HIGH: f32 = -0.4;
/// Default episode limit: 200 decisions (as in the thesis and Gymnasium's v0).
pub const DEFAULT_LIMIT: usize = 200;

/// Batched MountainCar.
#[derive(Clone, Debug)]
pub struct MountainCar {
    name: String,
    reward: RewardVariant,
    limit: usize,
}

impl MountainCar {
    /// MountainCar with the `reward` variant (name `mountaincar` or `mountaincar-norm`) and
    /// `options`' episode limit.
    pub fn new(reward: RewardVariant, options: EnvOptions) -> Self {
        MountainCar {
            name: format!("mountaincar{}", reward.suffix()),
            reward,
            limit: options.episode_limit.unwrap_or(DEFAULT_LIMIT),
        }
    }
}

impl BatchEnv for MountainCar {
    fn name(&self) -> &str {
        &self.name
    }
    fn state_size(&self) -> usize {
        2
    }
    fn obs_size(&self) -> usize {
        2
    }
    fn num_actions(&self) -> usize {
        3
    }
    fn episode_limit(&self) -> usize {
        self.limit
    }
    fn reward_variant(&self) -> RewardVariant {
        self.reward
    }

    fn wgsl(&self) -> Option<super::WgslEnv> {
        Some(super::WgslEnv::from_static(
            include_str!("../../shaders/envs/mountain_car.wgsl"),
            "mountain_car",
        ))
    }

    fn reset_unchecked(&self, seed: u64, states: &mut [f32]) {
        for (b, s) in states.chunks_exact_mut(2).enumerate() {
            s[0] = rng::uniform_in(seed, b as u64, 0, RESET_LOW, RESET_HIGH);
            s[1] = 0.0;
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
        // (per step, at the goal)
        let (r_step, r_goal) = match self.reward {
            RewardVariant::Raw => (-1.0, -1.0),
            RewardVariant::Norm => (-0.005, 1.0),
        };
        step_lanes::<2, BLOCK, _>(
            states,
            actions,
            next,
            rewards,
            terminated,
            #[inline(always)]
            move |s, a| {
                let [position, velocity] = s;
                let push = a as f32 - 1.0;
                let velocity = velocity + fma(push, FORCE, cos(3.0 * position) * -GRAVITY);
                let velocity = clip(velocity, -MAX_SPEED, MAX_SPEED);
                let position = clip(position + velocity, MIN_POSITION, MAX_POSITION);
                // The wall: Gymnasium's `if position == min_position and velocity < 0: velocity = 0`.
                let at_wall = (position == MIN_POSITION) & (velocity < 0.0);
                let velocity = if at_wall { 0.0 } else { velocity };
                let done = (position >= GOAL_POSITION) & (velocity >= GOAL_VELOCITY);
                (
                    [position, velocity],
                    if done { r_goal } else { r_step },
                    done,
                )
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::step_one as step1;

    #[test]
    fn wall_stops_the_car_and_goal_terminates() {
        let env = MountainCar::new(RewardVariant::Raw, EnvOptions::default());
        let (n, r, t) = step1(&env, [-1.19, -0.05], 0);
        assert_eq!(n, [MIN_POSITION, 0.0]);
        assert_eq!((r, t), (-1.0, false));
        let (n, r, t) = step1(&env, [0.49, 0.03], 2);
        assert!(n[0] >= GOAL_POSITION && n[1] > 0.0);
        assert_eq!((r, t), (-1.0, true));
        let norm = MountainCar::new(RewardVariant::Norm, EnvOptions::default());
        assert_eq!(step1(&norm, [0.49, 0.03], 2).1, 1.0);
        assert_eq!(step1(&norm, [-0.5, 0.0], 1).1, -0.005);
    }

    #[test]
    fn speed_is_clipped() {
        let env = MountainCar::new(RewardVariant::Raw, EnvOptions::default());
        let (n, _, _) = step1(&env, [-0.5, 0.0699], 2);
        assert_eq!(n[1], MAX_SPEED);
        let (n, _, _) = step1(&env, [-0.5, -0.0699], 0);
        assert_eq!(n[1], -MAX_SPEED);
    }
}

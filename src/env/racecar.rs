//! PLACEHOLDER, being written.
use super::{BatchEnv, EnvOptions, RewardVariant};
pub const DESCRIPTION: &str = "placeholder";
pub const REWARDS: &str = "placeholder";
pub struct Racecar {
    name: String,
    reward: RewardVariant,
}
impl Racecar {
    pub fn new(reward: RewardVariant, _o: EnvOptions) -> Self {
        Racecar {
            name: "racecar".into(),
            reward,
        }
    }
}
impl BatchEnv for Racecar {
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
        200
    }
    fn reward_variant(&self) -> RewardVariant {
        self.reward
    }
    fn reset_unchecked(&self, _seed: u64, _states: &mut [f32]) {
        todo!()
    }
    fn step_unchecked(
        &self,
        _s: &[f32],
        _a: &[u32],
        _n: &mut [f32],
        _r: &mut [f32],
        _t: &mut [bool],
    ) {
        todo!()
    }
}

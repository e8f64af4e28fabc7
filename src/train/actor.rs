//! One actor's episode: what it gathers decision by decision, how an episode starts (its seeded
//! start state) and how it ends (its samples into the replay memory, its row for `episodes.csv`),
//! and the seed formulas of the actors' trees and episodes.

use super::Trainer;
use super::config::ValueTarget;
use super::records::{EpisodeRecord, TimeSplit};
use crate::error::Result;
use crate::rng;
use crate::search::TreeResult;
use serde::{Deserialize, Serialize};

/// The stream key of actor `t`'s search tree in a run seeded `seed`.
pub(super) fn tree_key(seed: u64, t: u64) -> u64 {
    rng::mix64(seed.wrapping_mul(1000).wrapping_add(t))
}

/// The seed of episode `id`'s start state in a run seeded `seed` (ids count the run's episodes
/// over all actors, in the order they start).
pub(super) fn episode_seed(seed: u64, id: u64) -> u64 {
    rng::mix64(seed ^ id.wrapping_mul(0x9e37))
}

/// An episode in progress on one actor; T is its decisions so far.
#[derive(Clone, Debug, Default)]
pub(super) struct Actor {
    pub(super) episode_id: u64,
    /// `[T, O]` the observation at each decision.
    obs: Vec<f32>,
    /// `[T, A]` pi_hat at each decision.
    policy: Vec<f32>,
    /// `[T]` the root value V_hat at each decision.
    root_value: Vec<f32>,
    /// `[T]` the (trained-on) reward of each step.
    rewards: Vec<f32>,
    /// Sum of the raw rewards (see `EpisodeRecord::raw_return`).
    raw_return: f64,
    /// Sums over the decisions: H(pi_hat) (nats), simulations, additional simulations (4-1), root
    /// return variance and variance baseline.
    entropy: f64,
    simulations: u64,
    n_adt: f64,
    variance: f64,
    baseline: f64,
    /// Simulations that found the tree full; kept nodes tree reuse dropped.
    overflow: u64,
    trimmed: u64,
}

/// The scalars of an actor's episode in progress, as `checkpoint.json` keeps them (its
/// per-decision arrays, `steps` rows each, go into `checkpoint.safetensors`; see
/// [`Actor::arrays`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct ActorTotals {
    pub(super) episode_id: u64,
    /// T: decisions (and steps) so far.
    pub(super) steps: usize,
    pub(super) raw_return: f64,
    pub(super) entropy: f64,
    pub(super) simulations: u64,
    pub(super) n_adt: f64,
    pub(super) variance: f64,
    pub(super) baseline: f64,
    #[serde(default)]
    pub(super) overflow: u64,
    #[serde(default)]
    pub(super) trimmed: u64,
}

impl Actor {
    /// The scalars a checkpoint keeps.
    pub(super) fn totals(&self) -> ActorTotals {
        ActorTotals {
            episode_id: self.episode_id,
            steps: self.steps(),
            raw_return: self.raw_return,
            entropy: self.entropy,
            simulations: self.simulations,
            n_adt: self.n_adt,
            variance: self.variance,
            baseline: self.baseline,
            overflow: self.overflow,
            trimmed: self.trimmed,
        }
    }

    /// The per-decision arrays a checkpoint keeps: observations `[T, O]`, policy targets `[T, A]`,
    /// root values `[T]` and rewards `[T]` (between decisions, every actor has one reward per
    /// decision).
    pub(super) fn arrays(&self) -> [&[f32]; 4] {
        [&self.obs, &self.policy, &self.root_value, &self.rewards]
    }

    /// An actor from a checkpoint's `totals` and `arrays` (in [`Actor::arrays`] order).
    pub(super) fn from_parts(totals: &ActorTotals, arrays: [Vec<f32>; 4]) -> Self {
        let [obs, policy, root_value, rewards] = arrays;
        Actor {
            episode_id: totals.episode_id,
            obs,
            policy,
            root_value,
            rewards,
            raw_return: totals.raw_return,
            entropy: totals.entropy,
            simulations: totals.simulations,
            n_adt: totals.n_adt,
            variance: totals.variance,
            baseline: totals.baseline,
            overflow: totals.overflow,
            trimmed: totals.trimmed,
        }
    }

    /// Steps taken in the episode so far.
    pub(super) fn steps(&self) -> usize {
        self.rewards.len()
    }

    /// Adds one decision: the observation `obs` `[O]` and the search's result `r` for this actor.
    pub(super) fn push_decision(&mut self, obs: &[f32], r: &TreeResult) {
        self.obs.extend_from_slice(obs);
        self.policy.extend_from_slice(&r.policy);
        self.root_value.push(r.root_value);
        self.entropy += r.entropy as f64;
        self.simulations += r.simulations as u64;
        self.n_adt += r.n_adt as f64;
        self.variance += r.return_var as f64;
        self.baseline += r.baseline as f64;
        self.overflow += r.overflow as u64;
    }

    /// Adds the step that followed the last decision: its reward, its raw reward, and the kept
    /// nodes tree reuse dropped there.
    pub(super) fn push_reward(&mut self, reward: f32, raw_reward: f32, trimmed: u32) {
        self.rewards.push(reward);
        self.raw_return += raw_reward as f64;
        self.trimmed += trimmed as u64;
    }

    /// `[T]` the value targets, each from the view of the player to move at its decision: the root
    /// values (the search's are from that view already), or the discounted returns from each step,
    /// `G_t = r_t + d G_{t+1}` = `sum_k d^k r_{t+k}`, with the discount `d` between decisions: gamma
    /// for one player, -gamma in a zero-sum game (`r_{t+k}` is the reward of the mover at t + k,
    /// who is the opponent of the mover at t for odd k; the search backs up the same way).
    fn value_targets(&self, target: ValueTarget, d: f64) -> Vec<f32> {
        let mut targets = self.root_value.clone();
        if target == ValueTarget::EpisodeReturn {
            let mut g = 0.0f64;
            for k in (0..self.rewards.len()).rev() {
                g = self.rewards[k] as f64 + d * g;
                targets[k] = g as f32;
            }
        }
        targets
    }

    /// The undiscounted outcome of a finished game from the first player's view: `sum_t (-1)^t r_t`
    /// (`r_t` is the reward of the mover at decision t, the first player at even t): +1 when the
    /// first player won, -1 when the second did, 0 a draw (tic-tac-toe's rewards).
    fn first_player_outcome(rewards: &[f32]) -> f64 {
        rewards
            .iter()
            .enumerate()
            .map(|(t, &r)| first_player_sign(t) * r as f64)
            .sum()
    }
}

/// In a two-player game, the sign that turns the reward of decision `t` (its mover's) into the
/// first player's: +1 at even t (the first player moved), -1 at odd t.
pub(super) fn first_player_sign(t: usize) -> f64 {
    if t.is_multiple_of(2) { 1.0 } else { -1.0 }
}

impl Trainer {
    /// Starts the run's next episode on actor `t`, writing its start state into `state` `[S]`.
    pub(super) fn start_episode(&mut self, t: usize, state: &mut [f32]) -> Result<()> {
        let id = self.next_episode_id;
        self.next_episode_id += 1;
        self.start_episode_with(t, id, state)
    }

    /// Starts episode `id` on actor `t` (a new one, or one a checkpoint had in progress).
    pub(super) fn start_episode_with(
        &mut self,
        t: usize,
        id: u64,
        state: &mut [f32],
    ) -> Result<()> {
        self.actors[t] = Actor {
            episode_id: id,
            ..Actor::default()
        };
        self.env.reset(episode_seed(self.cfg.seed, id), state)
    }

    /// Moves actor t's finished episode into the replay memory and returns its record (losses NaN
    /// until the following training epoch fills them in); `wall_s` is the seconds since the run
    /// began.
    pub(super) fn finish_episode(&mut self, t: usize, wall_s: f64) -> EpisodeRecord {
        let (o, a) = (self.env.obs_size(), self.env.num_actions());
        let gamma = self.cfg.search.gamma as f64;
        let zero_sum = self.env.zero_sum();
        // The discount between decisions (see `Actor::value_targets`).
        let d = if zero_sum { -gamma } else { gamma };
        let actor = std::mem::take(&mut self.actors[t]);
        let len = actor.rewards.len();
        let targets = actor.value_targets(self.cfg.value_target, d);
        for ((obs, pi), &v) in actor
            .obs
            .chunks_exact(o)
            .zip(actor.policy.chunks_exact(a))
            .zip(&targets)
        {
            self.replay.push(obs, pi, v);
        }
        // A game records its outcome for the first player (both players' rewards summed would
        // count every win as +1); a game has no `-norm` variant, so the raw return is the same.
        let (ret, raw_return) = if zero_sum {
            let outcome = Actor::first_player_outcome(&actor.rewards);
            (outcome, outcome)
        } else {
            let ret: f64 = actor.rewards.iter().map(|&r| r as f64).sum();
            (ret, actor.raw_return)
        };
        let n = len.max(1) as f64;
        EpisodeRecord {
            episode: actor.episode_id,
            actor: t,
            wall_s,
            env_steps: self.env_steps,
            ret,
            raw_return,
            length: len,
            mean_entropy: actor.entropy / n,
            value_loss: f64::NAN,
            policy_loss: f64::NAN,
            simulations: actor.simulations,
            mean_n_adt: actor.n_adt / n,
            mean_root_variance: actor.variance / n,
            mean_baseline: actor.baseline / n,
            time: TimeSplit::default(),
            overflow: actor.overflow,
            trimmed: actor.trimmed,
            // Filled in when the row is written, after the epoch that follows the episode.
            train_steps: 0,
            last_decision_sims: 0,
            cost: f64::NAN,
        }
    }

    /// Ends actor t's episode (see [`Trainer::finish_episode`]) and starts the next one in its tree.
    pub(super) fn restart_actor(&mut self, t: usize, wall_s: f64) -> Result<EpisodeRecord> {
        let rec = self.finish_episode(t, wall_s);
        let s = self.env.state_size();
        let mut state = vec![0.0f32; s];
        self.start_episode(t, &mut state)?;
        self.searcher.reset_tree(t, &state)?;
        self.roots[t * s..(t + 1) * s].copy_from_slice(&state);
        Ok(rec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An episode of rewards `r` `[T]` (root values 0.5).
    fn episode(r: &[f32]) -> Actor {
        Actor {
            root_value: vec![0.5; r.len()],
            rewards: r.to_vec(),
            ..Actor::default()
        }
    }

    #[test]
    fn game_targets_are_from_each_movers_view() {
        // The first player wins with its third move (decision 4): +1 for it at even decisions,
        // -1 for its opponent at odd ones.
        let won = episode(&[0.0, 0.0, 0.0, 0.0, 1.0]);
        let t = won.value_targets(ValueTarget::EpisodeReturn, -1.0);
        assert_eq!(t, [1.0, -1.0, 1.0, -1.0, 1.0]);
        assert_eq!(Actor::first_player_outcome(&won.rewards), 1.0);
        // The second player wins on decision 5; discounted by gamma = 0.9 per move.
        let lost = episode(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let t = lost.value_targets(ValueTarget::EpisodeReturn, -0.9);
        assert!(
            (t[5] - 1.0).abs() < 1e-6 && (t[4] + 0.9).abs() < 1e-6,
            "{t:?}"
        );
        assert!((t[0] + 0.9f32.powi(5)).abs() < 1e-6, "{t:?}");
        assert_eq!(Actor::first_player_outcome(&lost.rewards), -1.0);
        // Root values are the mover's already; one player's returns are unchanged.
        assert_eq!(lost.value_targets(ValueTarget::RootValue, -1.0), [0.5; 6]);
        let one = episode(&[1.0, 1.0, 1.0]);
        assert_eq!(
            one.value_targets(ValueTarget::EpisodeReturn, 1.0),
            [3.0, 2.0, 1.0]
        );
    }
}

//! Tic-tac-toe as a batched two-player zero-sum game ([`BatchEnv::zero_sum`]), with legal-action
//! masks: the small exact game that tests masks and two-player backups (its value under perfect
//! play is known for every position; `tests/games.rs` solves it by minimax).
//!
//! State `[S = 10]`: cells 0..9 in row-major order (+1 an X, -1 an O, 0 empty), then the player to
//! move (+1 X, -1 O). Action a puts the mover's mark on cell a. Reward: +1 to the mover who
//! completes a line (the game ends), 0 otherwise; a full board ends in a draw. Observation `[O =
//! 9]`: the cells from the view of the player to move (+1 own, -1 the opponent's), so one network
//! serves both players.
//!
//! An illegal move (an occupied cell, or any move after the game ended) loses: reward -1 and the
//! game ends. Searches never make one (the mask); `BatchEnv::step` callers should check
//! [`BatchEnv::legal_actions`].

use super::{BatchEnv, RewardVariant, WgslEnv};

/// The eight lines of three cells.
pub const LINES: [[usize; 3]; 8] = [
    [0, 1, 2],
    [3, 4, 5],
    [6, 7, 8],
    [0, 3, 6],
    [1, 4, 7],
    [2, 5, 8],
    [0, 4, 8],
    [2, 4, 6],
];

/// One line on the game (`grove envs`).
pub const DESCRIPTION: &str =
    "Tic-tac-toe: two players, 9 cells, legal-action masks (reward +1 to the player who completes a line)";

/// Batched tic-tac-toe. See the module docs.
#[derive(Clone, Debug, Default)]
pub struct TicTacToe;

/// The board `[9]` and the player to move of a state.
fn board(s: &[f32]) -> ([f32; 9], f32) {
    let mut b = [0.0; 9];
    b.copy_from_slice(&s[..9]);
    (b, s[9])
}

/// The mark (+1 or -1) with a complete line on `b`, or 0.
pub fn winner(b: &[f32; 9]) -> f32 {
    for l in LINES {
        let v = b[l[0]];
        if v != 0.0 && b[l[1]] == v && b[l[2]] == v {
            return v;
        }
    }
    0.0
}

/// The game is over: a line, or a full board.
pub fn finished(b: &[f32; 9]) -> bool {
    winner(b) != 0.0 || b.iter().all(|&c| c != 0.0)
}

/// One move: `(next state, reward to the mover, game over)`.
pub fn step_one(s: &[f32], a: u32) -> ([f32; 10], f32, bool) {
    let (mut b, mover) = board(s);
    let mut next = [0.0f32; 10];
    let a = a as usize;
    if a >= 9 || b[a] != 0.0 || finished(&b) {
        next[..9].copy_from_slice(&b);
        next[9] = mover;
        return (next, -1.0, true);
    }
    b[a] = mover;
    next[..9].copy_from_slice(&b);
    next[9] = -mover;
    if winner(&b) != 0.0 {
        (next, 1.0, true)
    } else {
        (next, 0.0, finished(&b))
    }
}

impl BatchEnv for TicTacToe {
    fn name(&self) -> &str {
        "tictactoe"
    }
    fn state_size(&self) -> usize {
        10
    }
    fn obs_size(&self) -> usize {
        9
    }
    fn num_actions(&self) -> usize {
        9
    }
    fn episode_limit(&self) -> usize {
        9
    }
    fn reward_variant(&self) -> RewardVariant {
        RewardVariant::Raw
    }
    fn zero_sum(&self) -> bool {
        true
    }
    fn has_legal_actions(&self) -> bool {
        true
    }

    /// The empty board, X to move (the seed is not used: the game has one start).
    fn reset_unchecked(&self, _seed: u64, states: &mut [f32]) {
        for s in states.chunks_exact_mut(10) {
            s[..9].fill(0.0);
            s[9] = 1.0;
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
        for (i, &a) in actions.iter().enumerate() {
            let (n, r, done) = step_one(&states[i * 10..(i + 1) * 10], a);
            next[i * 10..(i + 1) * 10].copy_from_slice(&n);
            rewards[i] = r;
            terminated[i] = done;
        }
    }

    fn observe_unchecked(&self, states: &[f32], obs: &mut [f32]) {
        for (s, o) in states.chunks_exact(10).zip(obs.chunks_exact_mut(9)) {
            for k in 0..9 {
                o[k] = s[k] * s[9];
            }
        }
    }

    fn legal_actions_unchecked(&self, states: &[f32], legal: &mut [bool]) {
        for (s, l) in states.chunks_exact(10).zip(legal.chunks_exact_mut(9)) {
            let (b, _) = board(s);
            let over = finished(&b);
            for k in 0..9 {
                l[k] = !over && b[k] == 0.0;
            }
        }
    }

    fn wgsl(&self) -> Option<WgslEnv> {
        None
    }
}

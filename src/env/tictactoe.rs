//! Tic-tac-toe as a batched two-player zero-sum game ([`BatchEnv::zero_sum`]), with legal-action
//! masks: the small exact game that tests masks and two-player backups (its value under perfect
//! play is known for every position; `tests/games.rs` solves it by minimax).
//!
//! State `[S = 3]`: the X cells and the O cells as 9-bit masks (bit k = cell k, row-major; exact
//! in f32), then the player to move (+1 X, -1 O). Action a puts the mover's mark on cell a.
//! Reward: +1 to the mover who completes a line (the game ends), 0 otherwise; a full board ends in
//! a draw. Observation `[O = 9]`: the cells from the view of the player to move (+1 own, -1 the
//! opponent's, 0 empty), so one network serves both players.
//!
//! An illegal move (an occupied cell, or any move after the game ended) loses: reward -1 and the
//! game ends. Searches never make one (the mask); `BatchEnv::step` callers should check
//! [`BatchEnv::legal_actions`].

use super::{BLOCK, BatchEnv, RewardVariant, WgslEnv, step_rows};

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
pub const DESCRIPTION: &str = "Tic-tac-toe: two players, 9 cells, legal-action masks (reward +1 to the player who completes a line)";

/// Its rewards, in words (`grove envs`).
pub const REWARDS: &str =
    "+1 to the mover who completes a line, 0 otherwise (a draw: 0 to both); no -norm variant";

/// Batched tic-tac-toe. See the module docs.
#[derive(Clone, Debug, Default)]
pub struct TicTacToe;

/// The eight lines as 9-bit masks.
const LINE_MASKS: [u32; 8] = {
    let mut out = [0u32; 8];
    let mut i = 0;
    while i < 8 {
        out[i] = (1 << LINES[i][0]) | (1 << LINES[i][1]) | (1 << LINES[i][2]);
        i += 1;
    }
    out
};

/// The X mask, the O mask and the player to move (+1 X, -1 O) of a state `[3]`.
pub fn board(s: &[f32]) -> (u32, u32, f32) {
    (s[0] as u32 & 511, s[1] as u32 & 511, s[2])
}

/// The state `[3]` of a board.
pub fn state(x: u32, o: u32, mover: f32) -> [f32; 3] {
    [x as f32, o as f32, mover]
}

/// `mask` holds a complete line.
pub fn has_line(mask: u32) -> bool {
    LINE_MASKS.iter().filter(|&&l| mask & l == l).count() > 0
}

/// The game is over: a line, or a full board.
pub fn finished(x: u32, o: u32) -> bool {
    has_line(x) || has_line(o) || (x | o) == 511
}

/// One move: `(next state, reward to the mover, game over)`.
pub fn step_one(s: &[f32], a: u32) -> ([f32; 3], f32, bool) {
    let (x, o, mover) = board(s);
    let bit = 1u32 << a.min(31);
    if a >= 9 || (x | o) & bit != 0 || finished(x, o) {
        return (state(x, o, mover), -1.0, true);
    }
    let (x, o) = if mover > 0.0 {
        (x | bit, o)
    } else {
        (x, o | bit)
    };
    let won = has_line(if mover > 0.0 { x } else { o });
    let next = state(x, o, -mover);
    if won {
        (next, 1.0, true)
    } else {
        (next, 0.0, finished(x, o))
    }
}

impl BatchEnv for TicTacToe {
    fn name(&self) -> &str {
        "tictactoe"
    }
    fn state_size(&self) -> usize {
        3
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
        for s in states.chunks_exact_mut(3) {
            s.copy_from_slice(&state(0, 0, 1.0));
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
        step_rows::<3, BLOCK, _>(states, actions, next, rewards, terminated, |s, a| {
            step_one(&s, a)
        });
    }

    fn observe_unchecked(&self, states: &[f32], obs: &mut [f32]) {
        for (s, out) in states.chunks_exact(3).zip(obs.chunks_exact_mut(9)) {
            let (x, o, mover) = board(s);
            for (k, v) in out.iter_mut().enumerate() {
                let own = if mover > 0.0 { x } else { o };
                let theirs = if mover > 0.0 { o } else { x };
                *v = ((own >> k) & 1) as f32 - ((theirs >> k) & 1) as f32;
            }
        }
    }

    fn legal_actions_unchecked(&self, states: &[f32], legal: &mut [bool]) {
        for (s, l) in states.chunks_exact(3).zip(legal.chunks_exact_mut(9)) {
            let (x, o, _) = board(s);
            let over = finished(x, o);
            for (k, v) in l.iter_mut().enumerate() {
                *v = !over && (x | o) & (1 << k) == 0;
            }
        }
    }

    fn wgsl(&self) -> Option<WgslEnv> {
        Some(WgslEnv::from_static(
            include_str!("../../shaders/envs/tictactoe.wgsl"),
            "ttt",
        ))
    }
}

//! Connect Four as a batched two-player zero-sum game with legal-action masks: 7 columns of 6
//! rows; a move drops the mover's disc into a column; four in a row (across, up, or diagonal)
//! wins.
//!
//! State `[S = 5]`: each player's discs as a 42-bit mask (bit `6 c + r` = column c, row r from the
//! bottom) split into two 21-bit halves exact in f32: X low, X high, O low, O high; then the player
//! to move (+1 X, -1 O). Action c drops into column c. Reward +1 to the mover who connects four
//! (the game ends); a full board is a draw. Observation `[O = 42]`: the cells (column-major) from
//! the view of the player to move (+1 own, -1 the opponent's). An illegal move (a full column,
//! or any move after the end) loses: reward -1, the game ends. No WGSL twin (O = 42 is above the
//! GPU's `S_MAX`): the CPU executor searches it.

use super::{BLOCK, BatchEnv, RewardVariant, step_rows};

/// Columns (= actions).
pub const COLS: usize = 7;
/// Rows.
pub const ROWS: usize = 6;
const HALF: u32 = 21;
const LOW: u64 = (1 << HALF) - 1;

/// One line on the game (`grove envs`).
pub const DESCRIPTION: &str = "Connect Four: two players, 7 columns of 6, legal-action masks (+1 to the player who connects four)";

/// Batched Connect Four. See the module docs.
#[derive(Clone, Debug, Default)]
pub struct ConnectFour;

/// The X mask, the O mask (42 bits each) and the player to move of a state `[5]`.
pub fn board(s: &[f32]) -> (u64, u64, f32) {
    let join = |lo: f32, hi: f32| (lo as u64 & LOW) | ((hi as u64 & LOW) << HALF);
    (join(s[0], s[1]), join(s[2], s[3]), s[4])
}

/// The state `[5]` of a board.
pub fn state(x: u64, o: u64, mover: f32) -> [f32; 5] {
    [
        (x & LOW) as f32,
        (x >> HALF & LOW) as f32,
        (o & LOW) as f32,
        (o >> HALF & LOW) as f32,
        mover,
    ]
}

/// The cell bit of column c, row r.
#[inline]
fn bit(c: usize, r: usize) -> u64 {
    1 << (c * ROWS + r)
}

/// The row a disc dropped into column c lands in, or `None` when the column is full.
pub fn landing_row(all: u64, c: usize) -> Option<usize> {
    (0..ROWS).find(|&r| all & bit(c, r) == 0)
}

/// `mask` has four in a row through (c, r).
fn connects(mask: u64, c: usize, r: usize) -> bool {
    let has = |dc: i32, dr: i32| {
        let (mut n, mut cc, mut rr) = (0, c as i32 + dc, r as i32 + dr);
        while (0..COLS as i32).contains(&cc)
            && (0..ROWS as i32).contains(&rr)
            && mask & bit(cc as usize, rr as usize) != 0
        {
            n += 1;
            cc += dc;
            rr += dr;
        }
        n
    };
    [(1, 0), (0, 1), (1, 1), (1, -1)]
        .iter()
        .any(|&(dc, dr)| 1 + has(dc, dr) + has(-dc, -dr) >= 4)
}

/// `mask` has four in a row anywhere.
pub fn has_four(mask: u64) -> bool {
    (0..COLS).any(|c| (0..ROWS).any(|r| mask & bit(c, r) != 0 && connects(mask, c, r)))
}

/// The game is over: four in a row, or a full board.
pub fn finished(x: u64, o: u64) -> bool {
    has_four(x) || has_four(o) || (x | o).count_ones() as usize == COLS * ROWS
}

/// One move: `(next state, reward to the mover, game over)`.
pub fn step_one(s: &[f32], a: u32) -> ([f32; 5], f32, bool) {
    let (x, o, mover) = board(s);
    let c = a as usize;
    let row = if c < COLS && !finished(x, o) {
        landing_row(x | o, c)
    } else {
        None
    };
    let Some(r) = row else {
        return (state(x, o, mover), -1.0, true);
    };
    let (mut x, mut o) = (x, o);
    let own = if mover > 0.0 { &mut x } else { &mut o };
    *own |= bit(c, r);
    let won = connects(*own, c, r);
    let full = (x | o).count_ones() as usize == COLS * ROWS;
    let next = state(x, o, -mover);
    if won {
        (next, 1.0, true)
    } else {
        (next, 0.0, full)
    }
}

impl BatchEnv for ConnectFour {
    fn name(&self) -> &str {
        "connect-four"
    }
    fn state_size(&self) -> usize {
        5
    }
    fn obs_size(&self) -> usize {
        COLS * ROWS
    }
    fn num_actions(&self) -> usize {
        COLS
    }
    fn episode_limit(&self) -> usize {
        COLS * ROWS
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

    /// The empty board, X to move (the seed is not used).
    fn reset_unchecked(&self, _seed: u64, states: &mut [f32]) {
        for s in states.chunks_exact_mut(5) {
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
        step_rows::<5, BLOCK, _>(states, actions, next, rewards, terminated, |s, a| {
            step_one(&s, a)
        });
    }

    fn observe_unchecked(&self, states: &[f32], obs: &mut [f32]) {
        for (s, out) in states
            .chunks_exact(5)
            .zip(obs.chunks_exact_mut(COLS * ROWS))
        {
            let (x, o, mover) = board(s);
            let (own, theirs) = if mover > 0.0 { (x, o) } else { (o, x) };
            for (k, v) in out.iter_mut().enumerate() {
                *v = ((own >> k) & 1) as f32 - ((theirs >> k) & 1) as f32;
            }
        }
    }

    fn legal_actions_unchecked(&self, states: &[f32], legal: &mut [bool]) {
        for (s, l) in states.chunks_exact(5).zip(legal.chunks_exact_mut(COLS)) {
            let (x, o, _) = board(s);
            let over = finished(x, o);
            for (c, v) in l.iter_mut().enumerate() {
                *v = !over && landing_row(x | o, c).is_some();
            }
        }
    }
}

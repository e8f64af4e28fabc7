//! The 2048 game as pure, allocation-free functions over a board, with its tile spawn as a chance
//! outcome, for a search with chance nodes (decision: a slide; chance: where the new tile lands).
//!
//! The board is 16 log2 exponents ([`Board`], 0 = empty, 1 = a 2, 2 = a 4, ...), row-major (cell
//! `4 * row + col`, row 0 at the top), as `info["board"]` of gymnasium-2048 0.1.2
//! (`gymnasium_2048/TwentyFortyEight-v0`). Its conventions, which this module follows:
//! - actions: 0 up, 1 right, 2 down, 3 left (the direction the tiles move);
//! - a slide packs each line toward that side and merges equal neighbours from that side on, each
//!   tile at most once per move: `[2,2,2,2]` left gives `[4,4,0,0]`, `[2,2,2,0]` left `[4,2,0,0]`,
//!   `[4,2,2,0]` left `[4,4,0,0]` (no second merge);
//! - the reward (`step_score`) is the sum of the values of the tiles the merges make
//!   (`[2,2,2,2]` left: 4 + 4 = 8), 0 for a move without merges;
//! - a move that does not change the board is illegal: gymnasium-2048 leaves the board as it is,
//!   spawns no tile, gives reward 0 and counts it (`info["is_legal"]` false); the search should
//!   mask such moves ([`legal_moves`]);
//! - after a legal move one tile spawns on an empty cell chosen uniformly, a 2 with probability 0.9
//!   and a 4 with 0.1 (`1 if random() > 0.1 else 2`); [`outcome_probs`] and [`apply_outcome`] give
//!   that step as chance outcome `o = 2 * cell + k`;
//! - reset spawns two tiles in the same way on the empty board ([`initial`]);
//! - the episode terminates when no move is legal (a full board without equal neighbours), judged
//!   on the board after the spawn; gymnasium-2048 has no step limit. [`game_over`] says the same on
//!   every board the game can reach (it calls the empty board over too, where gymnasium does not).
//!
//! Exponents are at most 31 ([`from_state`] refuses more; the game cannot pass 17 on 16 cells).
//!
//! Speed: the functions allocate nothing (but an error's message); the first [`slide`] builds a
//! 65536-entry line table once (512 KiB, `OnceLock`); a slide is then four table lookups,
//! [`legal_moves`] a few word operations on the board read as one `u128` (no slides).
//!
//! Parity: `tests/game2048.rs` replays every recorded step of `tests/data/game2048/trajectories.json`
//! (40 gymnasium-2048 episodes played to termination with random actions, illegal ones included)
//! and checks that [`slide`] gives the recorded reward and legality (and [`legal_moves`] agrees);
//! that after a legal move the recorded next board differs from the afterstate in exactly one
//! formerly empty cell holding a 2 or a 4, whose outcome has probability 0.9 or 0.1 over the number
//! of empty cells in [`outcome_probs`] and which [`apply_outcome`] reproduces; that an illegal move
//! leaves the board unchanged with reward 0; and that [`game_over`] agrees with `terminated`. It
//! also checks that the data would catch a wrong merge order or a double merge. Regenerate the data
//! with `python scripts/game2048-reference.py` (needs `gymnasium` and `gymnasium-2048==0.1.2`).

use crate::error::{Error, Result, check_len};
use crate::rng;
use std::sync::OnceLock;

/// Cells of the 4 x 4 board.
pub const CELLS: usize = 16;
/// Moves: 0 up, 1 right, 2 down, 3 left.
pub const ACTIONS: usize = 4;
/// Chance outcomes per afterstate: outcome o = 2 * cell + k, k = 0 spawns a 2 (exponent 1, p 0.9),
/// k = 1 a 4 (exponent 2, p 0.1).
pub const OUTCOMES: usize = 32;
/// The largest exponent [`from_state`] accepts.
pub const MAX_EXPONENT: u8 = 31;
/// The probability that a spawned tile is a 2 (else a 4).
pub const P_TWO: f32 = 0.9;
/// The probability that a spawned tile is a 4.
pub const P_FOUR: f32 = 0.1;

/// A board: 16 log2 exponents, 0 = empty, row-major.
pub type Board = [u8; CELLS];

/// The cells of the four lines of each move, each listed from the side the tiles move toward.
const LINES: [[[usize; 4]; 4]; ACTIONS] = lines();

const fn lines() -> [[[usize; 4]; 4]; ACTIONS] {
    let mut out = [[[0; 4]; 4]; ACTIONS];
    let mut l = 0;
    while l < 4 {
        let mut k = 0;
        while k < 4 {
            out[0][l][k] = 4 * k + l; // up: column l, top to bottom
            out[1][l][k] = 4 * l + 3 - k; // right: row l, right to left
            out[2][l][k] = 4 * (3 - k) + l; // down: column l, bottom to top
            out[3][l][k] = 4 * l + k; // left: row l, left to right
            k += 1;
        }
        l += 1;
    }
    out
}

/// 2^e as f32 (exact for e <= 127).
#[inline(always)]
fn tile_value(e: u8) -> f32 {
    f32::from_bits((127 + e.min(128) as u32) << 23)
}

/// One line slid toward its first cell: the new line and the merged tiles' values.
#[inline(always)]
fn slide_line(line: [u8; 4]) -> ([u8; 4], f32) {
    let mut out = [0u8; 4];
    let mut n = 0usize;
    // A tile waiting for its partner (0: none); a merged tile never waits, so it merges once.
    let mut held = 0u8;
    let mut reward = 0.0f32;
    for x in line {
        if x == 0 {
            continue;
        }
        if x == held {
            let merged = x.wrapping_add(1);
            out[n & 3] = merged;
            n += 1;
            reward += tile_value(merged);
            held = 0;
        } else {
            if held != 0 {
                out[n & 3] = held;
                n += 1;
            }
            held = x;
        }
    }
    out[n & 3] |= held; // the last one waiting (n < 4 here whenever held != 0)
    (out, reward)
}

/// Line slides for every line of exponents below 16, keyed by its 4 nibbles (nibble k = the k-th
/// cell from the side the tiles move toward): the new line's 4 exponent bytes (little-endian) in
/// the low 32 bits, the reward's f32 bits in the high 32. 512 KiB, built on first use.
fn line_table() -> &'static [u64; 1 << 16] {
    static TABLE: OnceLock<Box<[u64; 1 << 16]>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut table: Box<[u64; 1 << 16]> = vec![0u64; 1 << 16]
            .into_boxed_slice()
            .try_into()
            .expect("65536 entries");
        for (key, entry) in table.iter_mut().enumerate() {
            let line = [0, 4, 8, 12].map(|shift| ((key >> shift) & 15) as u8);
            let (out, reward) = slide_line(line);
            *entry = u64::from(u32::from_le_bytes(out)) | (u64::from(reward.to_bits()) << 32);
        }
        table
    })
}

/// The slide of `action`: (afterstate, reward = sum of the merged tiles' values (as
/// gymnasium-2048's `step_score`), changed). An action >= [`ACTIONS`] changes nothing:
/// `(*board, 0.0, false)`.
///
/// Each line is one lookup in a 65536-entry table (lines with an exponent of 16 or more, which
/// the table does not cover, take the direct slide).
#[inline]
pub fn slide(board: &Board, action: u32) -> (Board, f32, bool) {
    let Some(lines) = LINES.get(action as usize) else {
        return (*board, 0.0, false);
    };
    let table = line_table();
    let mut after = [0u8; CELLS];
    let mut reward = 0.0;
    for cells in lines {
        let line = cells.map(|c| board[c]);
        let (out, r) = if (line[0] | line[1] | line[2] | line[3]) < 16 {
            let key = usize::from(line[0])
                | usize::from(line[1]) << 4
                | usize::from(line[2]) << 8
                | usize::from(line[3]) << 12;
            let entry = table[key & 0xffff];
            (
                (entry as u32).to_le_bytes(),
                f32::from_bits((entry >> 32) as u32),
            )
        } else {
            slide_line(line)
        };
        for (&c, v) in cells.iter().zip(out) {
            after[c] = v;
        }
        reward += r;
    }
    (after, reward, after != *board)
}

/// Byte masks of a board read as one 16-byte word (SWAR, for [`legal_moves`]).
const HIGH: u128 = u128::from_le_bytes([0x80; 16]);
const LOW7: u128 = u128::from_le_bytes([0x7f; 16]);

/// 0x80 in each byte of `x` that is zero, 0 elsewhere (exact: no carries between bytes).
#[inline(always)]
fn zero_bytes(x: u128) -> u128 {
    !(((x & LOW7).wrapping_add(LOW7)) | x | LOW7)
}

/// Whether some byte pair (`ahead`, `behind`) under `mask` moves: `behind` holds a tile and
/// `ahead` is empty or holds the same tile.
#[inline(always)]
fn pairs_move(ahead: u128, behind: u128, mask: u128) -> bool {
    let tile = !zero_bytes(behind) & HIGH;
    (tile & (zero_bytes(ahead) | zero_bytes(ahead ^ behind)) & mask) != 0
}

/// `[A]` legal moves: those that change the board.
#[inline]
pub fn legal_moves(board: &Board) -> [bool; ACTIONS] {
    // A line moves iff some tile has an empty cell or an equal tile just ahead of it. With byte c
    // of `x` = cell c, byte c of `x >> 8` is cell c + 1 (its right neighbour: a pair when
    // c % 4 != 3) and byte c of `x >> 32` is cell c + 4 (the one below: a pair when c < 12).
    const ROW_PAIRS: u128 = u128::from_le_bytes([
        0x80, 0x80, 0x80, 0, 0x80, 0x80, 0x80, 0, 0x80, 0x80, 0x80, 0, 0x80, 0x80, 0x80, 0,
    ]);
    const COLUMN_PAIRS: u128 = u128::from_le_bytes([
        0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0, 0, 0, 0,
    ]);
    let x = u128::from_le_bytes(*board);
    let (right, below) = (x >> 8, x >> 32);
    [
        pairs_move(x, below, COLUMN_PAIRS), // up: the tile below moves up
        pairs_move(right, x, ROW_PAIRS),    // right
        pairs_move(below, x, COLUMN_PAIRS), // down
        pairs_move(x, right, ROW_PAIRS),    // left
    ]
}

/// Game over: no legal move.
#[inline]
pub fn game_over(board: &Board) -> bool {
    !legal_moves(board).contains(&true)
}

/// Empty cells of a board.
#[inline]
pub fn empty_cells(board: &Board) -> usize {
    board.iter().filter(|&&e| e == 0).count()
}

/// The spawn distribution of an afterstate: [OUTCOMES] probabilities, uniform over empty cells x
/// {0.9, 0.1}, 0 elsewhere; all 0 if the board is full.
#[inline]
pub fn outcome_probs(after: &Board, probs: &mut [f32; OUTCOMES]) {
    let empty = empty_cells(after);
    let (p2, p4) = if empty == 0 {
        (0.0, 0.0)
    } else {
        (P_TWO / empty as f32, P_FOUR / empty as f32)
    };
    for (cell, &e) in after.iter().enumerate() {
        let free = e == 0;
        probs[2 * cell] = if free { p2 } else { 0.0 };
        probs[2 * cell + 1] = if free { p4 } else { 0.0 };
    }
}

/// The board after outcome o: the tile placed. Err ([`Error::Config`], naming o and the cell) if
/// the cell is taken or o >= [`OUTCOMES`].
#[inline]
pub fn apply_outcome(after: &Board, o: usize) -> Result<Board> {
    if o >= OUTCOMES {
        return Err(Error::config(format!(
            "2048: chance outcome {o} is out of range: outcomes are 0..{OUTCOMES} (2 * cell + k, k = 0 a 2, k = 1 a 4)"
        )));
    }
    let cell = o / 2;
    if after[cell] != 0 {
        return Err(Error::config(format!(
            "2048: chance outcome {o} places a tile on cell {cell} (row {}, column {}), which holds exponent {}: a tile spawns only on an empty cell",
            cell / 4,
            cell % 4,
            after[cell]
        )));
    }
    let mut next = *after;
    next[cell] = 1 + (o % 2) as u8;
    Ok(next)
}

/// The outcome (`2 * cell + k`) that 64 random bits draw from [`outcome_probs`] of `after`: the
/// cell from the high 32 bits (uniform over the empty cells, in row-major order), the tile from the
/// low 32 (a 4 with probability 0.1); `None` if the board is full.
#[inline]
pub fn sample_outcome(after: &Board, bits: u64) -> Option<usize> {
    let empty = empty_cells(after) as u64;
    if empty == 0 {
        return None;
    }
    let mut pick = ((bits >> 32) * empty) >> 32; // Lemire: uniform in 0..empty
    // 0.1 * 2^32, rounded up: P(low < FOUR) = 0.1 within 1e-10.
    const FOUR: u32 = 429_496_730;
    let k = usize::from((bits as u32) < FOUR);
    for (cell, &e) in after.iter().enumerate() {
        if e == 0 {
            if pick == 0 {
                return Some(2 * cell + k);
            }
            pick -= 1;
        }
    }
    None // unreachable: pick < empty
}

/// [`initial`] for random stream `stream` (one per tree or environment of a batch).
pub fn initial_stream(seed: u64, stream: u64) -> Board {
    let mut board = [0u8; CELLS];
    for counter in 0..2 {
        if let Some(o) = sample_outcome(&board, rng::bits(seed, stream, counter)) {
            board[o / 2] = 1 + (o % 2) as u8;
        }
    }
    board
}

/// A start board drawn from `seed`: two spawned tiles, as gymnasium-2048's reset does (each on an
/// empty cell chosen uniformly, a 2 with probability 0.9, else a 4), from [`crate::rng`] stream 0.
pub fn initial(seed: u64) -> Board {
    initial_stream(seed, 0)
}

/// The board as an f32 state row (the forest stores f32): `out[i]` = exponent of cell i.
///
/// # Panics
/// If `out.len() != CELLS`.
#[inline]
pub fn to_state(board: &Board, out: &mut [f32]) {
    assert_eq!(
        out.len(),
        CELLS,
        "2048: a state row has {CELLS} values, got a slice of {}",
        out.len()
    );
    for (o, &e) in out.iter_mut().zip(board) {
        *o = f32::from(e);
    }
}

/// The board of an f32 state row: refuses a row that is not [`CELLS`] long and values that are not
/// integer exponents in `0..=31`.
pub fn from_state(state: &[f32]) -> Result<Board> {
    check_len(
        "2048 state",
        || format!("[S] = [{CELLS}]"),
        CELLS,
        state.len(),
    )?;
    let mut board = [0u8; CELLS];
    for (cell, (b, &v)) in board.iter_mut().zip(state).enumerate() {
        if !(v >= 0.0 && v <= f32::from(MAX_EXPONENT) && v.fract() == 0.0) {
            return Err(Error::config(format!(
                "2048 state: cell {cell} holds {v}, not a tile exponent: expected an integer in 0..={MAX_EXPONENT} (0 empty, e the tile 2^e)"
            )));
        }
        *b = v as u8;
    }
    Ok(board)
}

/// 2048 as a [`super::ChanceEnv`]: states and afterstates are boards as f32 rows
/// ([`to_state`], S = 16), the observation the exponents / 16 (O = 16), the actions the slides,
/// the outcomes the spawns ([`OUTCOMES`] = 32), and an episode ends where no move is legal.
/// Searched with chance nodes by `model::ChanceEnvModel`, or with sampled spawns by
/// `model::SampledChanceModel`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Game2048;

impl super::ChanceEnv for Game2048 {
    fn name(&self) -> &str {
        "2048"
    }
    fn state_size(&self) -> usize {
        CELLS
    }
    fn obs_size(&self) -> usize {
        CELLS
    }
    fn num_actions(&self) -> usize {
        ACTIONS
    }
    fn num_outcomes(&self) -> usize {
        OUTCOMES
    }
    fn afterstate(
        &self,
        states: &[f32],
        actions: &[u32],
        afterstates: &mut [f32],
        rewards: &mut [f32],
    ) -> Result<()> {
        for (i, &a) in actions.iter().enumerate() {
            let board = from_state(&states[i * CELLS..(i + 1) * CELLS])?;
            let (after, reward, _) = slide(&board, a);
            to_state(&after, &mut afterstates[i * CELLS..(i + 1) * CELLS]);
            rewards[i] = reward;
        }
        Ok(())
    }
    fn outcome_probs(&self, afterstates: &[f32], probs: &mut [f32]) -> Result<()> {
        for (after, row) in afterstates
            .chunks_exact(CELLS)
            .zip(probs.chunks_exact_mut(OUTCOMES))
        {
            let board = from_state(after)?;
            let row: &mut [f32; OUTCOMES] = row.try_into().expect("rows of OUTCOMES");
            outcome_probs(&board, row);
        }
        Ok(())
    }
    fn resolve(
        &self,
        afterstates: &[f32],
        outcomes: &[u32],
        next: &mut [f32],
        terminated: &mut [bool],
    ) -> Result<()> {
        for (i, &o) in outcomes.iter().enumerate() {
            let after = from_state(&afterstates[i * CELLS..(i + 1) * CELLS])?;
            let board = apply_outcome(&after, o as usize)?;
            to_state(&board, &mut next[i * CELLS..(i + 1) * CELLS]);
            terminated[i] = game_over(&board);
        }
        Ok(())
    }
    fn observe(&self, states: &[f32], obs: &mut [f32]) -> Result<()> {
        for (o, &x) in obs.iter_mut().zip(states) {
            *o = x / 16.0;
        }
        Ok(())
    }
    fn legal_actions(&self, states: &[f32], legal: &mut [bool]) -> Result<()> {
        for (state, row) in states
            .chunks_exact(CELLS)
            .zip(legal.chunks_exact_mut(ACTIONS))
        {
            row.copy_from_slice(&legal_moves(&from_state(state)?));
        }
        Ok(())
    }
}

/// `[B, S]` boards of the middle of a game, for benchmarks: board b is `initial_stream(seed, b)`
/// after `moves` uniformly random legal moves and their spawns (fewer where the next would end the
/// game: every board has a legal move).
pub fn midgame_boards(b: usize, moves: u32, seed: u64) -> Vec<f32> {
    let mut out = vec![0.0; b * CELLS];
    for (g, row) in out.chunks_exact_mut(CELLS).enumerate() {
        let mut board = initial_stream(seed, g as u64);
        for m in 0..moves {
            let legal = legal_moves(&board);
            let count = legal.iter().filter(|&&l| l).count() as u32;
            if count == 0 {
                break;
            }
            let k = rng::below(seed ^ 0x4d49_4447, g as u64, 2 * u64::from(m), count);
            let a = (0..ACTIONS)
                .filter(|&a| legal[a])
                .nth(k as usize)
                .unwrap_or(0);
            let (after, _, _) = slide(&board, a as u32);
            let bits = rng::bits(seed ^ 0x4d49_4447, g as u64, 2 * u64::from(m) + 1);
            // Stop before a move that would end the game: every board has a legal move.
            match sample_outcome(&after, bits).and_then(|o| apply_outcome(&after, o).ok()) {
                Some(next) if !game_over(&next) => board = next,
                _ => break,
            }
        }
        to_state(&board, row);
    }
    out
}

/// One game of [`play`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GameRecord {
    /// The game's score: the sum of its rewards.
    pub score: f64,
    /// Moves played.
    pub moves: u32,
    /// The largest tile at the end (2, 4, ..., 2048, ...).
    pub max_tile: u32,
    /// The game reached its end (no legal move) within the move limit.
    pub over: bool,
}

/// Plays `games` games of 2048 at once, each move chosen by `choose` (`[G, S]` boards as states
/// -> `[G]` moves; e.g. a planner over 2048 as a model, with chance nodes through
/// `model::ChanceEnvModel` or sampled spawns through `model::SampledChanceModel`:
/// `|roots| Ok(planner.plan(roots)?.action.clone())`), until no move is legal or `max_moves`.
/// Game g starts from `initial_stream(seed, g)` and its real spawns draw from stream
/// `(seed ^ SPAWNS, g)` by move, so every player meets the same spawn draws on the same board.
/// `progress` sees the moves played so far and the games still running.
pub fn play(
    games: usize,
    mut choose: impl FnMut(&[f32]) -> Result<Vec<u32>>,
    seed: u64,
    max_moves: u32,
    mut progress: impl FnMut(u32, usize),
) -> Result<Vec<GameRecord>> {
    const SPAWNS: u64 = 0x5350_4157_4e53;
    let b = games;
    let mut boards: Vec<Board> = (0..b as u64).map(|g| initial_stream(seed, g)).collect();
    let mut records = vec![
        GameRecord {
            score: 0.0,
            moves: 0,
            max_tile: 0,
            over: false,
        };
        b
    ];
    let mut roots = vec![0.0f32; b * CELLS];
    for moves in 0..max_moves {
        let running = records.iter().filter(|r| !r.over).count();
        progress(moves, running);
        if running == 0 {
            break;
        }
        for (g, board) in boards.iter().enumerate() {
            // A finished game's tree plans a stand-in board (its results are not used).
            let root = if records[g].over { initial(0) } else { *board };
            to_state(&root, &mut roots[g * CELLS..(g + 1) * CELLS]);
        }
        let actions = choose(&roots)?;
        if actions.len() != b {
            return Err(Error::config(format!(
                "the player chose {} moves for {b} games: one per game",
                actions.len()
            )));
        }
        for g in 0..b {
            if records[g].over {
                continue;
            }
            let (after, reward, changed) = slide(&boards[g], actions[g]);
            if !changed {
                return Err(Error::config(format!(
                    "game {g}: the search chose move {} that does not change the board",
                    actions[g]
                )));
            }
            let bits = rng::bits(seed ^ SPAWNS, g as u64, u64::from(moves));
            let o = sample_outcome(&after, bits).ok_or_else(|| {
                Error::config(format!("game {g}: no empty cell after move {}", actions[g]))
            })?;
            boards[g] = apply_outcome(&after, o)?;
            let r = &mut records[g];
            r.score += f64::from(reward);
            r.moves += 1;
            r.over = game_over(&boards[g]);
        }
    }
    for (r, board) in records.iter_mut().zip(&boards) {
        r.max_tile = 1u32 << board.iter().copied().max().unwrap_or(0);
    }
    Ok(records)
}

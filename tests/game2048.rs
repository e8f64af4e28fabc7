//! grove's 2048 logic (`grove::env::game2048`) against gymnasium-2048 0.1.2, step for step.
//!
//! `tests/data/game2048/trajectories.json` (written by `python scripts/game2048-reference.py`)
//! holds gymnasium-2048 episodes played with random actions, illegal ones included. Every recorded
//! step is replayed from its recorded board: `slide` must give the recorded reward and legality
//! (and `legal_moves` the same legality); after a legal move the recorded next board must differ
//! from grove's afterstate in exactly one formerly empty cell holding a 2 or a 4, whose outcome has
//! probability 0.9 / empty or 0.1 / empty in `outcome_probs` and is reproduced by `apply_outcome`;
//! after an illegal move the board is unchanged and the reward 0; `game_over` agrees with
//! `terminated`. `data_catches_wrong_merges` shows the data would catch a slide that merges from
//! the wrong end or merges a tile twice. The other tests check the functions on their own.

use std::path::Path;

use grove::env::game2048::{
    ACTIONS, Board, CELLS, OUTCOMES, P_FOUR, P_TWO, apply_outcome, empty_cells, from_state,
    game_over, initial, initial_stream, legal_moves, outcome_probs, sample_outcome, slide,
    to_state,
};
use grove::rng;
use serde::Deserialize;

#[derive(Deserialize)]
struct Data {
    env_id: String,
    episodes: Vec<Episode>,
}

#[derive(Deserialize)]
struct Episode {
    seed: u64,
    reset: Board,
    steps: Vec<Step>,
}

#[derive(Deserialize)]
struct Step {
    board: Board,
    action: u32,
    reward: u64,
    next: Board,
    terminated: bool,
    is_legal: bool,
}

fn data() -> Data {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/game2048/trajectories.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// The chance outcome that turns `after` into `next`: exactly one cell differs, it was empty and
/// now holds a 2 or a 4.
fn spawned_outcome(after: &Board, next: &Board) -> Option<usize> {
    let mut diff = (0..CELLS).filter(|&c| after[c] != next[c]);
    let cell = diff.next()?;
    if diff.next().is_some() || after[cell] != 0 || !(1..=2).contains(&next[cell]) {
        return None;
    }
    Some(2 * cell + usize::from(next[cell] - 1))
}

const LINE_CELLS: [[[usize; 4]; 4]; 4] = {
    let mut out = [[[0; 4]; 4]; 4];
    let mut l = 0;
    while l < 4 {
        let mut k = 0;
        while k < 4 {
            out[0][l][k] = 4 * k + l;
            out[1][l][k] = 4 * l + 3 - k;
            out[2][l][k] = 4 * (3 - k) + l;
            out[3][l][k] = 4 * l + k;
            k += 1;
        }
        l += 1;
    }
    out
};

/// A deliberately wrong slide for the mutation checks: `far_end` merges pairs starting from the
/// side away from the move (`[2,2,2,0]` left -> `[2,4,0,0]`), `twice` lets a merged tile merge
/// again (`[4,2,2,0]` left -> `[8,0,0,0]`).
fn wrong_slide(board: &Board, action: u32, far_end: bool, twice: bool) -> (Board, u64) {
    let mut after = [0u8; CELLS];
    let mut reward = 0u64;
    for cells in LINE_CELLS[action as usize] {
        let mut tiles: Vec<u8> = cells
            .iter()
            .map(|&c| board[c])
            .filter(|&e| e != 0)
            .collect();
        if far_end {
            tiles.reverse();
        }
        let mut out: Vec<u8> = Vec::new();
        let mut can_merge = false;
        for t in tiles {
            if can_merge && out.last() == Some(&t) {
                *out.last_mut().unwrap() += 1;
                reward += 1 << (t + 1);
                can_merge = twice;
            } else {
                out.push(t);
                can_merge = true;
            }
        }
        if far_end {
            out.reverse();
        }
        for (k, v) in out.into_iter().enumerate() {
            after[cells[k]] = v;
        }
    }
    (after, reward)
}

#[test]
fn parity_with_gymnasium_2048() {
    let data = data();
    assert_eq!(data.env_id, "gymnasium_2048/TwentyFortyEight-v0");
    let (mut failures, mut failed) = (Vec::new(), 0usize);
    let mut fail = |msg: String| {
        failed += 1;
        if failures.len() < 20 {
            failures.push(msg);
        }
    };
    let (mut steps, mut legal, mut fours, mut terminated) = (0usize, 0usize, 0usize, 0usize);
    let mut probs = [0.0f32; OUTCOMES];
    for ep in &data.episodes {
        let tiles: Vec<u8> = ep.reset.iter().copied().filter(|&e| e != 0).collect();
        if tiles.len() != 2 || tiles.iter().any(|&e| e > 2) {
            fail(format!("episode {}: reset board {:?}", ep.seed, ep.reset));
        }
        let mut prev = ep.reset;
        for (t, s) in ep.steps.iter().enumerate() {
            let at = format!(
                "episode {} step {t} (board {:?}, action {})",
                ep.seed, s.board, s.action
            );
            steps += 1;
            if s.board != prev {
                fail(format!(
                    "{at}: the record does not continue the previous step"
                ));
            }
            prev = s.next;
            let (after, reward, changed) = slide(&s.board, s.action);
            if reward != s.reward as f32 {
                fail(format!("{at}: reward {reward}, gymnasium {}", s.reward));
            }
            if changed != s.is_legal || legal_moves(&s.board)[s.action as usize] != s.is_legal {
                fail(format!("{at}: legal {changed}, gymnasium {}", s.is_legal));
            }
            for a in 0..ACTIONS as u32 {
                if legal_moves(&s.board)[a as usize] != slide(&s.board, a).2 {
                    fail(format!(
                        "{at}: legal_moves disagrees with slide for action {a}"
                    ));
                }
            }
            if s.is_legal {
                legal += 1;
                match spawned_outcome(&after, &s.next) {
                    None => fail(format!(
                        "{at}: afterstate {after:?} is not the recorded next {:?} less one spawned tile",
                        s.next
                    )),
                    Some(o) => {
                        fours += o % 2;
                        outcome_probs(&after, &mut probs);
                        let empty = empty_cells(&after) as f32;
                        let want = if o % 2 == 0 { P_TWO } else { P_FOUR } / empty;
                        if !(probs[o] > 0.0 && (probs[o] - want).abs() <= 1e-6) {
                            fail(format!(
                                "{at}: outcome {o} has probability {}, want {want}",
                                probs[o]
                            ));
                        }
                        match apply_outcome(&after, o) {
                            Ok(b) if b == s.next => {}
                            other => fail(format!("{at}: apply_outcome({o}) gave {other:?}")),
                        }
                    }
                }
            } else if s.next != s.board || s.reward != 0 {
                fail(format!(
                    "{at}: gymnasium changed the board on an illegal move"
                ));
            }
            if game_over(&s.next) != s.terminated {
                fail(format!(
                    "{at}: game_over({:?}) = {}, gymnasium terminated {}",
                    s.next,
                    game_over(&s.next),
                    s.terminated
                ));
            }
            if s.terminated {
                terminated += 1;
                if t + 1 != ep.steps.len() {
                    fail(format!("{at}: the episode goes on after terminating"));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{failed} mismatches, the first {}:\n{}",
        failures.len(),
        failures.join("\n")
    );
    println!(
        "checked {steps} steps of {} episodes: {legal} legal, {} illegal, {fours} fours spawned, {terminated} terminated",
        data.episodes.len(),
        steps - legal
    );
    assert!(
        steps >= 2000 && legal >= 1000 && steps - legal >= 200,
        "too little data"
    );
    assert!(
        terminated >= data.episodes.len() / 2,
        "too few episodes reach termination"
    );
    // The 0.9 / 0.1 split, loosely (thousands of spawns): a 4 with p 0.9 would land far outside.
    let frac = fours as f64 / legal as f64;
    assert!(
        (0.07..0.13).contains(&frac),
        "fraction of 4s spawned {frac}"
    );
}

/// The data holds lines of three equal tiles (e.g. `[2,2,2,0]` in the move's direction) and other
/// merge-order cases, and a slide that got them wrong would fail the parity test.
#[test]
fn data_catches_wrong_merges() {
    let data = data();
    let (mut triples, mut far_end_caught, mut twice_caught) = (0, 0, 0);
    for s in data.episodes.iter().flat_map(|e| &e.steps) {
        if !s.is_legal {
            continue;
        }
        for cells in LINE_CELLS[s.action as usize] {
            let tiles: Vec<u8> = cells
                .iter()
                .map(|&c| s.board[c])
                .filter(|&e| e != 0)
                .collect();
            if tiles.len() >= 3 && tiles[0] == tiles[1] && tiles[1] == tiles[2] {
                triples += 1;
            }
        }
        for (far_end, twice, caught) in [
            (true, false, &mut far_end_caught),
            (false, true, &mut twice_caught),
        ] {
            let (after, reward) = wrong_slide(&s.board, s.action, far_end, twice);
            if spawned_outcome(&after, &s.next).is_none() || reward != s.reward {
                *caught += 1;
            }
        }
        // The mutant with neither fault is the right slide.
        let (after, reward) = wrong_slide(&s.board, s.action, false, false);
        assert_eq!(
            (after, reward as f32),
            (slide(&s.board, s.action).0, slide(&s.board, s.action).1)
        );
    }
    println!(
        "lines of three equal tiles: {triples}; steps catching far-end merges: {far_end_caught}, double merges: {twice_caught}"
    );
    assert!(
        triples >= 10,
        "too few lines of three equal tiles: {triples}"
    );
    assert!(
        far_end_caught >= 10,
        "the data barely catches a far-end merge order: {far_end_caught}"
    );
    assert!(
        twice_caught >= 10,
        "the data barely catches double merges: {twice_caught}"
    );
}

/// A row of a board (row 0) as the line `l`, moved left.
fn row(l: [u8; 4]) -> Board {
    let mut b = [0u8; CELLS];
    b[..4].copy_from_slice(&l);
    b
}

/// Rotates a board a quarter turn clockwise: up becomes right, right down, and so on.
fn rotate(b: &Board) -> Board {
    let mut out = [0u8; CELLS];
    for r in 0..4 {
        for c in 0..4 {
            out[4 * r + c] = b[4 * (3 - c) + r];
        }
    }
    out
}

fn random_board(seed: u64, max_exponent: u64) -> Board {
    std::array::from_fn(|c| (rng::bits(seed, 1, c as u64) % (max_exponent + 1)) as u8)
}

#[test]
fn slide_lines_by_hand() {
    let cases: [([u8; 4], [u8; 4], f32); 13] = [
        ([1, 1, 1, 1], [2, 2, 0, 0], 8.0),
        ([1, 1, 1, 0], [2, 1, 0, 0], 4.0),
        ([0, 1, 1, 1], [2, 1, 0, 0], 4.0),
        ([2, 1, 1, 0], [2, 2, 0, 0], 4.0),
        ([1, 1, 2, 2], [2, 3, 0, 0], 12.0),
        ([1, 0, 0, 1], [2, 0, 0, 0], 4.0),
        ([0, 0, 0, 3], [3, 0, 0, 0], 0.0),
        ([1, 2, 1, 2], [1, 2, 1, 2], 0.0),
        ([3, 3, 0, 3], [4, 3, 0, 0], 16.0),
        ([15, 15, 15, 0], [16, 15, 0, 0], 65536.0),
        ([16, 16, 1, 0], [17, 1, 0, 0], 131072.0),
        ([20, 0, 20, 20], [21, 20, 0, 0], 2097152.0),
        ([30, 30, 31, 31], [31, 32, 0, 0], 6442450944.0),
    ];
    for (line, want, reward) in cases {
        // Left on row 0, then the same line in every other direction by rotation.
        let (mut b, mut w) = (row(line), row(want));
        for a in [3u32, 0, 1, 2] {
            let got = slide(&b, a);
            assert_eq!(got, (w, reward, line != want), "line {line:?}, action {a}");
            b = rotate(&b);
            w = rotate(&w);
        }
    }
    let b = random_board(3, 4);
    assert_eq!(slide(&b, 4), (b, 0.0, false));
}

#[test]
fn slide_commutes_with_rotation_and_legal_moves_agree() {
    for seed in 0..6000 {
        // Small exponents (many merges, the line table) and large ones up to 31 (the direct slide).
        let b = random_board(seed, if seed % 3 == 2 { 31 } else { 1 + seed % 5 });
        let r = rotate(&b);
        let legal = legal_moves(&b);
        for a in 0..4u32 {
            let (after, reward, changed) = slide(&b, a);
            assert_eq!(slide(&r, (a + 1) % 4), (rotate(&after), reward, changed));
            assert_eq!(legal[a as usize], changed, "board {b:?}, action {a}");
            // A slide keeps the sum of the tile values, less nothing, plus nothing.
            let value = |x: &Board| {
                x.iter()
                    .map(|&e| if e == 0 { 0u64 } else { 1 << e })
                    .sum::<u64>()
            };
            assert_eq!(value(&after), value(&b));
        }
        assert_eq!(game_over(&b), !legal.contains(&true));
    }
}

#[test]
fn game_over_cases() {
    let locked: Board = [1, 2, 3, 4, 5, 6, 7, 8, 1, 2, 3, 4, 5, 6, 7, 8];
    assert!(game_over(&locked));
    assert_eq!(legal_moves(&locked), [false; 4]);
    let mut merge = locked;
    merge[15] = 7; // equal to its left neighbour only
    assert!(!game_over(&merge));
    assert_eq!(legal_moves(&merge), [false, true, false, true]);
    let mut hole = locked;
    hole[5] = 0;
    assert!(!game_over(&hole));
    assert_eq!(legal_moves(&hole), [true; 4]);
}

#[test]
fn outcome_probs_sum_to_one() {
    let mut probs = [0.0f32; OUTCOMES];
    for seed in 0..2000 {
        let b = random_board(seed, 1 + seed % 4);
        outcome_probs(&b, &mut probs);
        let sum: f32 = probs.iter().sum();
        for (o, &p) in probs.iter().enumerate() {
            assert_eq!(p > 0.0, b[o / 2] == 0, "board {b:?}, outcome {o}");
            if p > 0.0 {
                let want = if o % 2 == 0 { 0.9 } else { 0.1 } / empty_cells(&b) as f32;
                assert!((p - want).abs() < 1e-7);
            }
        }
        if b.contains(&0) {
            assert!((sum - 1.0).abs() < 1e-5, "board {b:?}: sum {sum}");
        } else {
            assert_eq!(sum, 0.0);
        }
    }
    outcome_probs(&[0; CELLS], &mut probs);
    assert!((probs.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    outcome_probs(&[1; CELLS], &mut probs);
    assert_eq!(probs, [0.0; OUTCOMES]);
}

#[test]
fn apply_outcome_places_or_refuses() {
    let mut b = [0u8; CELLS];
    b[6] = 3;
    assert_eq!(apply_outcome(&b, 0).unwrap()[0], 1);
    assert_eq!(apply_outcome(&b, 31).unwrap()[15], 2);
    let after = apply_outcome(&b, 2 * 9 + 1).unwrap();
    assert_eq!((after[9], after[6], empty_cells(&after)), (2, 3, 14));
    for o in [12, 13] {
        let msg = apply_outcome(&b, o).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("outcome {o}")) && msg.contains("cell 6"),
            "{msg}"
        );
    }
    for o in [32, 33, usize::MAX] {
        let msg = apply_outcome(&b, o).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("outcome {o}")) && msg.contains("0..32"),
            "{msg}"
        );
    }
}

#[test]
fn sample_outcome_follows_outcome_probs() {
    let b: Board = [1, 0, 2, 0, 0, 3, 0, 0, 4, 4, 0, 0, 1, 0, 0, 5];
    let mut probs = [0.0f32; OUTCOMES];
    outcome_probs(&b, &mut probs);
    let n = 200_000;
    let mut counts = [0u32; OUTCOMES];
    for i in 0..n {
        let o = sample_outcome(&b, rng::bits(11, 0, i)).unwrap();
        assert!(probs[o] > 0.0);
        counts[o] += 1;
    }
    for o in 0..OUTCOMES {
        let f = counts[o] as f32 / n as f32;
        assert!(
            (f - probs[o]).abs() < 0.005,
            "outcome {o}: {f} vs {}",
            probs[o]
        );
    }
    assert_eq!(sample_outcome(&[2; CELLS], 12345), None);
}

#[test]
fn initial_has_two_small_tiles() {
    let (mut fours, mut cells) = (0, [0u32; CELLS]);
    let n = 20_000;
    for seed in 0..n {
        let b = initial(seed);
        assert_eq!(b, initial(seed));
        let tiles: Vec<usize> = (0..CELLS).filter(|&c| b[c] != 0).collect();
        assert_eq!(tiles.len(), 2, "seed {seed}: {b:?}");
        for &c in &tiles {
            assert!(b[c] == 1 || b[c] == 2, "seed {seed}: {b:?}");
            fours += usize::from(b[c] == 2);
            cells[c] += 1;
        }
    }
    let frac = fours as f64 / (2 * n) as f64;
    assert!((0.09..0.11).contains(&frac), "fraction of 4s {frac}");
    for c in cells {
        let f = c as f64 / (2 * n) as f64;
        assert!((f - 1.0 / 16.0).abs() < 0.01, "cell frequency {f}");
    }
    assert_ne!(initial(1), initial(2));
    assert_ne!(initial_stream(1, 0), initial_stream(1, 1));
    assert_eq!(initial(1), initial_stream(1, 0));
}

#[test]
fn state_round_trip_and_refusals() {
    let b: Board = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 17, 31];
    let mut s = [0.0f32; CELLS];
    to_state(&b, &mut s);
    assert_eq!(s[15], 31.0);
    assert_eq!(from_state(&s).unwrap(), b);
    for bad in [-1.0, 0.5, 32.0, 2.0001, f32::NAN, f32::INFINITY, -0.5] {
        let mut t = s;
        t[7] = bad;
        let msg = from_state(&t).unwrap_err().to_string();
        assert!(
            msg.contains("cell 7") && msg.contains("0..=31"),
            "{bad}: {msg}"
        );
    }
    let msg = from_state(&s[..15]).unwrap_err().to_string();
    assert!(
        msg.contains("expected 16") && msg.contains("got 15"),
        "{msg}"
    );
    // -0.0 is an integer exponent 0.
    let mut t = s;
    t[0] = -0.0;
    assert_eq!(from_state(&t).unwrap(), b);
}

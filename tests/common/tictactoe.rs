//! An independent tic-tac-toe and its minimax solution (all 5,478 reachable positions), to judge
//! grove's play against perfect play (`tests/games.rs`, `tests/selfplay.rs`).

use std::collections::HashMap;

/// An independent tic-tac-toe: a board as 9 cells of 0 (empty), 1 (X), 2 (O) and the mover.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct Pos {
    pub cells: [u8; 9],
    pub mover: u8,
}

const LINES: [[usize; 3]; 8] = [
    [0, 1, 2],
    [3, 4, 5],
    [6, 7, 8],
    [0, 3, 6],
    [1, 4, 7],
    [2, 5, 8],
    [0, 4, 8],
    [2, 4, 6],
];

impl Pos {
    pub fn start() -> Self {
        Pos {
            cells: [0; 9],
            mover: 1,
        }
    }
    pub fn won_by(&self) -> u8 {
        for l in LINES {
            let c = self.cells[l[0]];
            if c != 0 && self.cells[l[1]] == c && self.cells[l[2]] == c {
                return c;
            }
        }
        0
    }
    pub fn over(&self) -> bool {
        self.won_by() != 0 || self.cells.iter().all(|&c| c != 0)
    }
    pub fn moves(&self) -> Vec<usize> {
        if self.over() {
            return vec![];
        }
        (0..9).filter(|&k| self.cells[k] == 0).collect()
    }
    pub fn play(&self, k: usize) -> Pos {
        let mut p = *self;
        p.cells[k] = self.mover;
        p.mover = 3 - self.mover;
        p
    }
    /// grove's state layout: the X cells' bits, the O cells' bits, then the mover (+1 X).
    pub fn state(&self) -> [f32; 3] {
        let bits = |who: u8| {
            (0..9)
                .filter(|&k| self.cells[k] == who)
                .map(|k| 1 << k)
                .sum::<u32>()
        };
        [
            bits(1) as f32,
            bits(2) as f32,
            if self.mover == 1 { 1.0 } else { -1.0 },
        ]
    }
}

/// Minimax value of every reachable position, from the view of the player to move (+1 win).
pub fn solve(p: Pos, memo: &mut HashMap<Pos, i8>) -> i8 {
    if let Some(&v) = memo.get(&p) {
        return v;
    }
    let v = if p.won_by() != 0 {
        -1 // the previous mover completed a line
    } else if p.over() {
        0
    } else {
        p.moves()
            .into_iter()
            .map(|k| -solve(p.play(k), memo))
            .max()
            .unwrap()
    };
    memo.insert(p, v);
    v
}

pub fn reachable() -> (Vec<Pos>, HashMap<Pos, i8>) {
    let mut memo = HashMap::new();
    solve(Pos::start(), &mut memo);
    let mut open: Vec<Pos> = memo.keys().copied().filter(|p| !p.over()).collect();
    open.sort_by_key(|p| (p.cells, p.mover));
    (open, memo)
}

/// Move `a` in open position `p` keeps its minimax value (the mover does as well as it can).
pub fn preserves_value(memo: &HashMap<Pos, i8>, p: &Pos, a: usize) -> bool {
    -memo[&p.play(a)] == memo[p]
}

//! Two-player games and legal-action masks: tic-tac-toe against an independent minimax solver,
//! masks honoured by every tree policy, and the model interface against the environment path.

use grove::env::tictactoe::TicTacToe;
use grove::eval::{RolloutEvaluator, UniformEvaluator};
use grove::forest::ILLEGAL;
use grove::model::{EnvModel, TableModel};
use grove::search::{Formula, SearchConfig, Simulations, TieBreak};
use grove::{BatchEnv, Planner};
use std::sync::Arc;

mod common;
use common::tictactoe::{Pos, preserves_value, reachable};

#[test]
fn the_solver_knows_tic_tac_toe() {
    let (open, memo) = reachable();
    assert_eq!(memo.len(), 5478, "reachable positions");
    assert_eq!(open.len(), 4520, "positions with a move to make");
    assert_eq!(memo[&Pos::start()], 0, "a draw under perfect play");
}

#[test]
fn the_environment_matches_the_solver_rules() {
    let env = TicTacToe;
    let (open, _) = reachable();
    for p in open.iter().take(600) {
        let s = p.state();
        let mut legal = [false; 9];
        env.legal_actions(&s, &mut legal).unwrap();
        let mine: Vec<usize> = (0..9).filter(|&k| legal[k]).collect();
        assert_eq!(mine, p.moves(), "{p:?}");
        for k in p.moves() {
            let (mut n, mut r, mut d) = ([0.0; 3], [0.0], [false]);
            env.step(&s, &[k as u32], &mut n, &mut r, &mut d).unwrap();
            let q = p.play(k);
            assert_eq!(n, q.state());
            assert_eq!(d[0], q.over());
            assert_eq!(r[0], if q.won_by() != 0 { 1.0 } else { 0.0 });
        }
    }
}

/// grove's choice is value-preserving (a minimax-optimal move) in every reachable position, for
/// both players, so it never loses against perfect play from any of them.
fn plays_perfectly(cfg: SearchConfig) {
    let (open, memo) = reachable();
    let env: Arc<dyn BatchEnv> = Arc::new(TicTacToe);
    let mut wrong = Vec::new();
    for chunk in open.chunks(500) {
        let mut planner = Planner::new(
            env.clone(),
            Box::new(UniformEvaluator),
            cfg.clone(),
            chunk.len(),
        )
        .unwrap();
        let roots: Vec<f32> = chunk.iter().flat_map(|p| p.state()).collect();
        assert_eq!(roots.len(), chunk.len() * env.state_size());
        let r = planner.plan(&roots).unwrap();
        for (t, p) in chunk.iter().enumerate() {
            let a = r.action[t] as usize;
            assert!(p.moves().contains(&a), "illegal move {a} in {p:?}");
            if !preserves_value(&memo, p, a) {
                wrong.push((*p, a, memo[p], -memo[&p.play(a)]));
            }
            for k in 0..9 {
                if !p.moves().contains(&k) {
                    assert_eq!(r.visits[t * 9 + k], 0, "an illegal edge was visited");
                    assert_eq!(r.policy[t * 9 + k], 0.0, "policy on an illegal action");
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "{} of {} positions got a losing move, e.g. {:?}",
        wrong.len(),
        open.len(),
        &wrong[..wrong.len().min(3)]
    );
}

#[test]
fn uct_never_loses_tic_tac_toe() {
    plays_perfectly(SearchConfig {
        simulations: Simulations::Fixed { n: 3000 },
        tree_reuse: false,
        c: grove::search::CSchedule::constant(1.0),
        ..SearchConfig::preset("uct").unwrap()
    });
}

/// AlphaZero's PUCT (2-15) with uniform priors and V = 0 (so every value comes from the game's
/// ends). (The `grove` and `muzero` presets, whose normalized Q makes them greedier, still miss
/// 18 and 13 of the 4520 positions at this budget.)
#[test]
fn puct_never_loses_tic_tac_toe() {
    plays_perfectly(SearchConfig {
        simulations: Simulations::Fixed { n: 3000 },
        tree_reuse: false,
        ..SearchConfig::preset("original").unwrap()
    });
}

/// Every formula keeps to the legal actions at every node, and the root's policy target and
/// noise are zero on illegal ones.
#[test]
fn every_policy_honours_masks_at_every_node() {
    let env: Arc<dyn BatchEnv> = Arc::new(TicTacToe);
    let (open, _) = reachable();
    let roots: Vec<f32> = open.iter().step_by(37).flat_map(|p| p.state()).collect();
    let b = roots.len() / 3;
    for preset in [
        "original", "no-bias", "thesis", "grove", "uct", "gumbel", "muzero",
    ] {
        let mut cfg = SearchConfig {
            simulations: Simulations::Fixed { n: 64 },
            tie_break: TieBreak::Random,
            ..SearchConfig::preset(preset).unwrap()
        };
        if cfg.formula != Formula::Gumbel {
            cfg.root_noise = Some(grove::search::RootNoise {
                alpha: 0.3,
                fraction: 0.5,
            });
        }
        let mut p = Planner::new(env.clone(), Box::new(UniformEvaluator), cfg, b).unwrap();
        let r = p.plan(&roots).unwrap().clone();
        let forest = p.forest().unwrap();
        let shape = forest.shape();
        let (n, a) = (shape.capacity, shape.actions);
        for t in 0..b {
            let s = &roots[t * 3..(t + 1) * 3];
            let mut legal = [false; 9];
            env.legal_actions(s, &mut legal).unwrap();
            assert!(
                legal[r.action[t] as usize],
                "{preset}: illegal action taken"
            );
            for (k, &ok) in legal.iter().enumerate() {
                if !ok {
                    assert_eq!(r.visits[t * 9 + k], 0, "{preset}");
                    assert_eq!(r.policy[t * 9 + k], 0.0, "{preset}");
                    assert_eq!(
                        r.prior[t * 9 + k],
                        0.0,
                        "{preset}: noise on an illegal action"
                    );
                }
            }
            // Every expanded node's children are legal moves from it.
            let used = forest.next_free()[t] as usize;
            for node in 0..used {
                let g = t * n + node;
                let st = &forest.state()[g * 3..(g + 1) * 3];
                env.legal_actions(st, &mut legal).unwrap();
                for (k, &ok) in legal.iter().enumerate().take(a) {
                    let c = forest.child()[g * a + k];
                    if forest.node_visits()[g] > 0 && forest.terminal()[g] == 0 {
                        assert_eq!(
                            c == ILLEGAL,
                            !ok,
                            "{preset}: tree {t} node {node} action {k}"
                        );
                    }
                    if c >= 0 {
                        assert!(ok, "{preset}: an illegal edge was expanded");
                    }
                }
            }
        }
    }
}

/// The environment as an opaque model ([`EnvModel`], one model call per wave) searches exactly
/// as the environment path (the environment stepped per range of trees): the model interface
/// carries the existing searches unchanged.
#[test]
fn env_model_searches_as_the_environment_path() {
    let cases: Vec<(Arc<dyn BatchEnv>, &str)> = vec![
        (Arc::new(TicTacToe), "grove"),
        (grove::env::make("cartpole").unwrap().into(), "thesis"),
        (grove::env::make("acrobot").unwrap().into(), "gumbel"),
    ];
    for (env, preset) in cases {
        let cfg = SearchConfig {
            simulations: Simulations::Fixed { n: 48 },
            ..SearchConfig::preset(preset).unwrap()
        };
        let b = 24;
        let s = env.state_size();
        let mut roots = vec![0.0; b * s];
        env.reset(7, &mut roots).unwrap();
        let keys: Vec<u64> = (0..b as u64).collect();
        let rollout = || Box::new(RolloutEvaluator::new(env.clone(), 10, 1.0, 3));
        let mut direct =
            Planner::with_keys(env.clone(), rollout(), cfg.clone(), keys.clone(), 2).unwrap();
        let model = EnvModel::new(env.clone(), rollout());
        let mut modelled = Planner::for_model(Box::new(model), cfg, keys, 2).unwrap();
        let x = direct.plan(&roots).unwrap().clone();
        let y = modelled.plan(&roots).unwrap().clone();
        assert_eq!(x.visits, y.visits, "{}: visits", env.name());
        assert_eq!(x.q, y.q, "{}: Q", env.name());
        assert_eq!(x.action, y.action, "{}: actions", env.name());
        assert_eq!(x.root_value, y.root_value, "{}", env.name());
    }
}

/// A two-player table game solved by hand: the root player picks between a move that lets the
/// opponent win and one after which the opponent's best reply draws.
#[test]
fn two_player_backup_is_exact_on_a_hand_solved_game() {
    // States: 0 root (player 1 to move), 1 and 2 the opponent to move, 3 the end.
    // 0 -a0-> 1: either reply wins for the opponent (+1 to it).
    // 0 -a1-> 2: the opponent's replies pay it -0.5 and 0, and end the game.
    // Values are exact from the mover's view: V(1) = +1, V(2) = 0 (its best reply).
    let d = -1.0;
    let table = TableModel {
        actions: 2,
        next: vec![1, 2, 3, 3, 3, 3, 3, 3],
        reward: vec![0.0, 0.0, 1.0, 1.0, -0.5, 0.0, 0.0, 0.0],
        discount: vec![d, d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        logits: vec![0.0; 8],
        value: vec![0.0, 1.0, 0.0, 0.0],
        legal: vec![],
    };
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 400 },
        capacity: 512,
        ..SearchConfig::preset("uct").unwrap()
    };
    let mut p = Planner::for_model(Box::new(table), cfg, vec![0], 1).unwrap();
    let r = p.plan(&[0.0]).unwrap().tree(0);
    assert_eq!(r.action, 1, "the drawing move");
    // Every return through a0 is 0 + (-1) * (+1): exactly -1.
    assert_eq!(r.q[0], -1.0);
    // Through a1 the opponent's replies are worth -0.5 and 0 to it, so 0.5 and 0 to us; it
    // mostly plays its best (0), so Q(0, a1) is a little above 0.
    assert!((0.0..0.25).contains(&r.q[1]), "Q(root, 1) = {}", r.q[1]);
    // At state 2 the opponent's own Q values are from its view.
    let f = p.forest().unwrap();
    let two = f.child()[1] as usize;
    let q = |k: usize| f.edge_value_sum()[two * 2 + k] / f.edge_visits()[two * 2 + k] as f32;
    assert_eq!(q(0), -0.5);
    assert_eq!(q(1), 0.0);
    assert!(
        f.edge_visits()[two * 2 + 1] > f.edge_visits()[two * 2],
        "it prefers its best reply"
    );
}

/// Bad model outputs are clear errors naming the tree, and the planner stays usable.
#[test]
fn bad_model_outputs_are_refused() {
    let base = TableModel {
        actions: 2,
        next: vec![0, 0],
        reward: vec![0.0, 0.0],
        discount: vec![1.0, 1.0],
        logits: vec![0.0, 0.0],
        value: vec![0.0],
        legal: vec![],
    };
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 8 },
        ..SearchConfig::preset("muzero").unwrap()
    };
    let bad = [
        TableModel {
            discount: vec![1.5, 1.0],
            ..base.clone()
        },
        TableModel {
            value: vec![f32::NAN],
            ..base.clone()
        },
        TableModel {
            reward: vec![f32::INFINITY, 0.0],
            ..base.clone()
        },
        TableModel {
            legal: vec![false, false],
            ..base.clone()
        },
    ];
    for m in bad {
        let mut p = Planner::for_model(Box::new(m.clone()), cfg.clone(), vec![0, 1], 1).unwrap();
        let e = p.plan(&[0.0, 0.0]).unwrap_err().to_string();
        assert!(e.contains("tree"), "{e}");
    }
    let mut p = Planner::for_model(Box::new(base), cfg, vec![0], 1).unwrap();
    let e = p.plan(&[5.0]).unwrap_err().to_string();
    assert!(e.contains("not a state index"), "{e}");
    assert!(
        p.plan(&[0.0]).is_ok(),
        "the planner is usable after an error"
    );
    let e = p
        .plan_legal(&[0.0], &[false, false])
        .unwrap_err()
        .to_string();
    assert!(e.contains("no legal action"), "{e}");
    let r = p.plan_legal(&[0.0], &[false, true]).unwrap();
    assert_eq!(r.action[0], 1);
    assert_eq!(r.visits[0], 0);
}

/// An independent Connect Four for the baseline: `grid[c][r]` 0 empty, 1 X, 2 O.
#[derive(Clone, Copy)]
struct C4 {
    grid: [[u8; 6]; 7],
    mover: u8,
}

impl C4 {
    fn start() -> Self {
        C4 {
            grid: [[0; 6]; 7],
            mover: 1,
        }
    }
    fn moves(&self) -> Vec<usize> {
        if self.winner() != 0 {
            return vec![];
        }
        (0..7).filter(|&c| self.grid[c][5] == 0).collect()
    }
    fn play(&self, c: usize) -> C4 {
        let mut p = *self;
        let r = (0..6).find(|&r| p.grid[c][r] == 0).unwrap();
        p.grid[c][r] = self.mover;
        p.mover = 3 - self.mover;
        p
    }
    fn winner(&self) -> u8 {
        for c in 0..7i32 {
            for r in 0..6i32 {
                let v = self.grid[c as usize][r as usize];
                if v == 0 {
                    continue;
                }
                for (dc, dr) in [(1, 0), (0, 1), (1, 1), (1, -1)] {
                    let run = (0..4).all(|k| {
                        let (cc, rr) = (c + k * dc, r + k * dr);
                        (0..7).contains(&cc)
                            && (0..6).contains(&rr)
                            && self.grid[cc as usize][rr as usize] == v
                    });
                    if run {
                        return v;
                    }
                }
            }
        }
        0
    }
    fn state(&self) -> [f32; 5] {
        let mask = |who: u8| {
            let mut m = 0u64;
            for c in 0..7 {
                for r in 0..6 {
                    if self.grid[c][r] == who {
                        m |= 1 << (c * 6 + r);
                    }
                }
            }
            m
        };
        let mover = if self.mover == 1 { 1.0 } else { -1.0 };
        grove::env::connect_four::state(mask(1), mask(2), mover)
    }
}

/// The baseline: plain UCT (c = sqrt 2) with uniformly random rollouts to the end, one tree,
/// `n` simulations, written here without grove (a splitmix stream for its randomness).
fn baseline_move(root: &C4, n: usize, seed: u64) -> usize {
    struct Node {
        pos: C4,
        children: Vec<(usize, usize)>, // (move, node)
        untried: Vec<usize>,
        visits: f64,
        wins: f64, // from the view of the player who moved into this node
    }
    let mut rng = seed;
    let mut next = || {
        rng = rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let mut nodes = vec![Node {
        pos: *root,
        children: vec![],
        untried: root.moves(),
        visits: 0.0,
        wins: 0.0,
    }];
    for _ in 0..n {
        let mut path = vec![0usize];
        let mut cur = 0;
        while nodes[cur].untried.is_empty() && !nodes[cur].children.is_empty() {
            let ln = nodes[cur].visits.ln();
            let best = nodes[cur]
                .children
                .iter()
                .map(|&(_, k)| {
                    let ch = &nodes[k];
                    (ch.wins / ch.visits + (2.0 * ln / ch.visits).sqrt(), k)
                })
                .fold((f64::NEG_INFINITY, 0), |a, b| if b.0 > a.0 { b } else { a });
            cur = best.1;
            path.push(cur);
        }
        if !nodes[cur].untried.is_empty() {
            let i = (next() % nodes[cur].untried.len() as u64) as usize;
            let m = nodes[cur].untried.swap_remove(i);
            let pos = nodes[cur].pos.play(m);
            nodes.push(Node {
                pos,
                children: vec![],
                untried: pos.moves(),
                visits: 0.0,
                wins: 0.0,
            });
            let k = nodes.len() - 1;
            nodes[cur].children.push((m, k));
            cur = k;
            path.push(cur);
        }
        let mut pos = nodes[cur].pos;
        loop {
            let moves = pos.moves();
            if moves.is_empty() {
                break;
            }
            pos = pos.play(moves[(next() % moves.len() as u64) as usize]);
        }
        let w = pos.winner();
        for &k in &path {
            // The player who moved into node k is the opposite of the one to move there.
            let moved = 3 - nodes[k].pos.mover;
            nodes[k].visits += 1.0;
            nodes[k].wins += if w == 0 {
                0.5
            } else if w == moved {
                1.0
            } else {
                0.0
            };
        }
    }
    nodes[0]
        .children
        .iter()
        .max_by(|a, b| nodes[a.1].visits.total_cmp(&nodes[b.1].visits))
        .map(|&(m, _)| m)
        .unwrap()
}

/// grove's score (win 1, draw 0.5) over `games` games against the baseline, half as each side,
/// grove at `grove_sims` simulations (the `original` preset, two-player random rollouts),
/// the baseline at `base_sims`; all of grove's games searched as one batch.
fn connect_four_match(games: usize, grove_sims: u32, base_sims: usize) -> (f64, usize, usize) {
    use grove::env::connect_four::ConnectFour;
    let env: Arc<dyn BatchEnv> = Arc::new(ConnectFour);
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: grove_sims },
        tree_reuse: false,
        c: grove::search::CSchedule::constant(1.4),
        ..SearchConfig::preset("original").unwrap()
    };
    let rollout = Box::new(RolloutEvaluator::new(env.clone(), 42, 1.0, 5));
    let mut planner = Planner::new(env.clone(), rollout, cfg, games).unwrap();
    let mut pos = vec![C4::start(); games];
    let mut over = vec![false; games];
    let grove_is = |g: usize| if g.is_multiple_of(2) { 1 } else { 2 };
    for ply in 0..42 {
        // A finished game has no legal action: its slot searches the start (its move is unused).
        let roots: Vec<f32> = (0..games)
            .flat_map(|g| if over[g] { C4::start() } else { pos[g] }.state())
            .collect();
        let r = planner.plan(&roots).unwrap().clone();
        for g in 0..games {
            if over[g] {
                continue;
            }
            let m = if pos[g].mover == grove_is(g) {
                r.action[g] as usize
            } else {
                baseline_move(&pos[g], base_sims, (g * 131 + ply) as u64)
            };
            assert!(pos[g].moves().contains(&m), "an illegal move");
            pos[g] = pos[g].play(m);
            over[g] = pos[g].moves().is_empty();
        }
        if over.iter().all(|&x| x) {
            break;
        }
    }
    let (mut score, mut wins, mut losses) = (0.0, 0, 0);
    for (g, p) in pos.iter().enumerate() {
        match p.winner() {
            0 => score += 0.5,
            w if w == grove_is(g) => {
                score += 1.0;
                wins += 1
            }
            _ => losses += 1,
        }
    }
    (score / games as f64, wins, losses)
}

/// Wilson's 95% interval of a proportion `p` over `n` trials.
fn wilson(p: f64, n: usize) -> (f64, f64) {
    let (z, n) = (1.96f64, n as f64);
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    (centre - half, centre + half)
}

#[test]
fn connect_four_rules_match_an_independent_implementation() {
    use grove::env::connect_four::ConnectFour;
    let env = ConnectFour;
    let mut seed = 7u64;
    for game in 0..200 {
        let mut p = C4::start();
        loop {
            let s = p.state();
            let mut legal = [false; 7];
            env.legal_actions(&s, &mut legal).unwrap();
            let mine: Vec<usize> = (0..7).filter(|&k| legal[k]).collect();
            assert_eq!(mine, p.moves(), "game {game}");
            if mine.is_empty() {
                break;
            }
            seed = grove::rng::mix64(seed);
            let m = mine[(seed % mine.len() as u64) as usize];
            let (mut n, mut r, mut d) = ([0.0; 5], [0.0], [false]);
            env.step(&s, &[m as u32], &mut n, &mut r, &mut d).unwrap();
            let q = p.play(m);
            assert_eq!(n, q.state());
            assert_eq!(d[0], q.moves().is_empty(), "game {game}");
            assert_eq!(r[0], if q.winner() != 0 { 1.0 } else { 0.0 });
            p = q;
        }
    }
}

/// grove against the independent UCT baseline: with 8x the simulations it must win clearly (the
/// 95% interval of its score above 1/2); at equal simulations, over 400 games (an interval of
/// about +-0.05), the score and its interval are printed (docs/results/README.md records them:
/// not decided).
#[test]
fn connect_four_against_an_independent_baseline() {
    let games = 60;
    let (strong, w, l) = connect_four_match(games, 400, 50);
    let (lo, hi) = wilson(strong, games);
    eprintln!(
        "grove n = 400 vs baseline n = 50: score {strong:.3} [{lo:.3}, {hi:.3}] ({w} wins, {l} losses, {games} games)"
    );
    assert!(lo > 0.5, "score {strong} [{lo}, {hi}]");
    let games = 400;
    let (equal, w, l) = connect_four_match(games, 100, 100);
    let (lo, hi) = wilson(equal, games);
    eprintln!(
        "grove n = 100 vs baseline n = 100: score {equal:.3} [{lo:.3}, {hi:.3}] ({w} wins, {l} losses, {games} games)"
    );
}

/// The positions the player to move has lost under perfect play (value -1), as root states.
fn lost_positions() -> Vec<f32> {
    let (open, memo) = reachable();
    open.iter()
        .filter(|p| memo[p] == -1)
        .flat_map(|p| p.state())
        .collect()
}

/// Lost positions (issue 37): every legal move loses, so the value that completes the unvisited
/// illegal edges lies above every legal Q, and Gumbel's weight of such an edge was 0 * inf = NaN
/// from about 100 simulations on (80 of 4,520 tic-tac-toe roots at n = 800 put 1/9 of the policy
/// target on each action, illegal ones included). Every policy, at n = 200 and 800: no policy
/// target mass on an illegal action, no NaN anywhere in the results, a legal action taken.
#[test]
fn lost_positions_keep_the_policy_target_on_legal_actions_in_every_policy() {
    let env: Arc<dyn BatchEnv> = Arc::new(TicTacToe);
    let roots = lost_positions();
    let b = roots.len() / 3;
    assert!(b > 100, "{b} lost positions");
    for n in [200, 800] {
        for preset in [
            "original", "no-bias", "thesis", "grove", "uct", "gumbel", "muzero",
        ] {
            let cfg = SearchConfig {
                simulations: Simulations::Fixed { n },
                ..SearchConfig::preset(preset).unwrap()
            };
            let mut p = Planner::new(env.clone(), Box::new(UniformEvaluator), cfg, b).unwrap();
            let r = p.plan(&roots).unwrap();
            let mut bad = 0;
            for t in 0..b {
                let mut legal = [false; 9];
                env.legal_actions(&roots[t * 3..(t + 1) * 3], &mut legal)
                    .unwrap();
                assert!(
                    legal[r.action[t] as usize],
                    "{preset} n = {n}: illegal action"
                );
                let pi = &r.policy[t * 9..(t + 1) * 9];
                assert!(
                    pi.iter().all(|x| x.is_finite()) && r.root_value[t].is_finite(),
                    "{preset} n = {n}: tree {t}: {pi:?}"
                );
                if (0..9).any(|k| !legal[k] && pi[k] != 0.0) {
                    bad += 1;
                }
            }
            assert_eq!(
                bad, 0,
                "{preset} n = {n}: {bad} of {b} roots with mass on illegal actions"
            );
        }
    }
}

/// A model that marks an action illegal but says it gives no masks (`Model::masks` false): the
/// mask would be ignored, so the search refuses it by name (issue 36), at the root and below it;
/// with `masks()` true the same model searches and never takes the action.
#[test]
fn a_mask_from_a_model_without_masks_is_an_error_not_ignored() {
    use grove::model::{Model, RootOut, StepOut};
    struct Coin {
        masks: bool,
        at_root: bool,
    }
    impl Model for Coin {
        fn name(&self) -> &str {
            "coin"
        }
        fn state_size(&self) -> usize {
            1
        }
        fn num_actions(&self) -> usize {
            2
        }
        fn masks(&self) -> bool {
            self.masks
        }
        fn root(&mut self, _: &[f32], _: &[u64], out: RootOut<'_>) -> grove::Result<()> {
            out.priors.fill(0.5);
            out.values.fill(0.0);
            for row in out.legal.chunks_mut(2) {
                row[1] = !self.at_root;
            }
            Ok(())
        }
        fn recurrent(
            &mut self,
            states: &[f32],
            _: &[u32],
            _: &[u64],
            out: StepOut<'_>,
        ) -> grove::Result<()> {
            out.next.copy_from_slice(states);
            out.rewards.fill(1.0);
            out.discounts.fill(1.0);
            out.priors.fill(0.5);
            out.values.fill(0.0);
            for row in out.legal.chunks_mut(2) {
                row[1] = false;
            }
            Ok(())
        }
    }
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 16 },
        ..SearchConfig::preset("muzero").unwrap()
    };
    for at_root in [true, false] {
        let model = Coin {
            masks: false,
            at_root,
        };
        let mut p = Planner::for_model(Box::new(model), cfg.clone(), vec![0, 1, 2], 1).unwrap();
        let e = p.plan(&[0.0; 3]).unwrap_err().to_string();
        assert!(
            e.contains("model `coin` marked action 1 illegal") && e.contains("Model::masks"),
            "{e}"
        );
        let model = Coin {
            masks: true,
            at_root,
        };
        let mut p = Planner::for_model(Box::new(model), cfg.clone(), vec![0, 1, 2], 1).unwrap();
        let r = p.plan(&[0.0; 3]).unwrap();
        if at_root {
            assert!(r.action.iter().all(|&a| a == 0), "{:?}", r.action);
        }
    }
}

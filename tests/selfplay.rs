//! AlphaZero self-play on a two-player game: tic-tac-toe trained from scratch by `Trainer` draws
//! against perfect play, and the network itself learns (judged by the independent minimax solver
//! of `tests/common/tictactoe.rs`).

mod common;
mod support;

use common::tictactoe::{Pos, preserves_value, reachable};
use grove::eval::mlp::Mlp;
use grove::search::{CSchedule, SearchConfig, Simulations};
use grove::train::{TrainConfig, Trainer, make_net};
use grove::{BatchEnv, Planner};
use std::collections::HashMap;
use std::sync::Arc;

/// Simulations of the trained agent's search when it plays (fewer than the 3000 that uniform
/// priors need to play perfectly, `tests/games.rs`).
const PLAY_SIMS: u32 = 64;

/// The run the test trains: the `tictactoe` preset (8 actors, n = 16, episode-return targets, 6
/// sampled first moves, Dirichlet root noise, 2M simulations) with the `grove` search, seed 1,
/// on 2 threads, without checkpoints or decision logs.
fn config() -> TrainConfig {
    let mut cfg = TrainConfig::preset("tictactoe", "grove").unwrap();
    cfg.seed = 1;
    cfg.threads = 2;
    cfg.checkpoint_every = 0;
    cfg.checkpoint_every_s = 0.0;
    cfg.log_decisions_every = 0;
    cfg
}

/// `[P]` the agent's move in each open position `open` `[P]`: its search with `net` at
/// `PLAY_SIMS` simulations, without root noise, c at the end of its schedule, from a fresh tree
/// (and, for the `grove` search, a fresh return normalizer: its prior, eta = 1).
fn search_moves(net: &Mlp, cfg: &TrainConfig, open: &[Pos]) -> Vec<usize> {
    let env: Arc<dyn BatchEnv> = Arc::new(grove::env::tictactoe::TicTacToe);
    let search = SearchConfig {
        simulations: Simulations::Fixed { n: PLAY_SIMS },
        root_noise: None,
        tree_reuse: false,
        c: CSchedule::constant(cfg.search.c.c_min),
        seed: 5,
        ..cfg.search.clone()
    };
    let mut planner = Planner::new(env, Box::new(net.clone()), search, open.len()).unwrap();
    let roots: Vec<f32> = open.iter().flat_map(|p| p.state()).collect();
    let r = planner.plan(&roots).unwrap();
    r.action.iter().map(|&a| a as usize).collect()
}

/// `[P]` the raw network's move in each open position: the legal cell of highest prior.
fn network_moves(net: &Mlp, open: &[Pos]) -> Vec<usize> {
    let env = grove::env::tictactoe::TicTacToe;
    let roots: Vec<f32> = open.iter().flat_map(|p| p.state()).collect();
    // `[P, 9]` observations and priors, `[P]` values.
    let mut obs = vec![0.0f32; open.len() * 9];
    env.observe(&roots, &mut obs).unwrap();
    let mut priors = vec![0.0f32; open.len() * 9];
    let mut values = vec![0.0f32; open.len()];
    net.predict(&obs, &mut priors, &mut values).unwrap();
    open.iter()
        .zip(priors.chunks_exact(9))
        .map(|(p, pi)| {
            p.moves()
                .into_iter()
                .max_by(|&a, &b| pi[a].total_cmp(&pi[b]))
                .unwrap()
        })
        .collect()
}

/// The share of `open` where `moves` keeps the minimax value.
fn value_preserving(open: &[Pos], memo: &HashMap<Pos, i8>, moves: &[usize]) -> f64 {
    let good = open
        .iter()
        .zip(moves)
        .filter(|&(p, &a)| preserves_value(memo, p, a))
        .count();
    good as f64 / open.len() as f64
}

/// Games, draws and losses of the agent (`moves`: its move in every open position) as player
/// `agent` (1 = X, first; 2 = O) from the empty board against every perfect opponent: at each of
/// its turns the opponent plays each value-preserving move in turn, so every line of perfect play
/// is one game.
fn against_perfect_play(
    moves: &HashMap<Pos, usize>,
    memo: &HashMap<Pos, i8>,
    agent: u8,
) -> (usize, usize, usize) {
    fn walk(
        p: Pos,
        moves: &HashMap<Pos, usize>,
        memo: &HashMap<Pos, i8>,
        agent: u8,
        tally: &mut (usize, usize, usize),
    ) {
        if p.over() {
            tally.0 += 1;
            match p.won_by() {
                0 => tally.1 += 1,
                w if w != agent => tally.2 += 1,
                _ => {}
            }
            return;
        }
        if p.mover == agent {
            walk(p.play(moves[&p]), moves, memo, agent, tally);
        } else {
            for a in p.moves() {
                if preserves_value(memo, &p, a) {
                    walk(p.play(a), moves, memo, agent, tally);
                }
            }
        }
    }
    let mut tally = (0, 0, 0);
    walk(Pos::start(), moves, memo, agent, &mut tally);
    tally
}

/// The measures of one network: the value-preserving shares of its search's moves and of its raw
/// policy's, and (games, draws, losses) of its search as X and as O against perfect play.
struct Measured {
    search_share: f64,
    network_share: f64,
    as_x: (usize, usize, usize),
    as_o: (usize, usize, usize),
}

fn measure(net: &Mlp, cfg: &TrainConfig) -> Measured {
    let (open, memo) = reachable();
    let searched = search_moves(net, cfg, &open);
    let table: HashMap<Pos, usize> = open.iter().copied().zip(searched.iter().copied()).collect();
    Measured {
        search_share: value_preserving(&open, &memo, &searched),
        network_share: value_preserving(&open, &memo, &network_moves(net, &open)),
        as_x: against_perfect_play(&table, &memo, 1),
        as_o: against_perfect_play(&table, &memo, 2),
    }
}

fn report(when: &str, m: &Measured) {
    eprintln!(
        "{when}: value-preserving moves in the 4520 open positions: search (n = {PLAY_SIMS}) {:.1}%, raw network {:.1}%; against perfect play as X {} games {} draws {} losses, as O {} games {} draws {} losses",
        100.0 * m.search_share,
        100.0 * m.network_share,
        m.as_x.0,
        m.as_x.1,
        m.as_x.2,
        m.as_o.0,
        m.as_o.1,
        m.as_o.2,
    );
}

/// Trained from scratch by self-play, the agent (its search with the trained network, n = 64)
/// never loses to perfect play, as either player, in any line of perfect play; and the network
/// alone plays value-preserving moves in far more positions than before training.
#[test]
fn tic_tac_toe_self_play_draws_against_perfect_play() {
    let cfg = config();
    let env = grove::env::make("tictactoe").unwrap();
    let before = measure(&make_net(&cfg, env.as_ref()).unwrap(), &cfg);
    report("before training", &before);
    let out = support::tmp("selfplay", "tictactoe");
    let mut trainer = Trainer::new(cfg.clone(), &out).unwrap();
    let t0 = std::time::Instant::now();
    let summary = trainer.run(|_| {}).unwrap();
    eprintln!(
        "trained {} episodes, {} simulations in {:.1} s; mean outcome of the last 20 for X {:.2}",
        summary.episodes,
        summary.simulations,
        t0.elapsed().as_secs_f64(),
        summary.mean_last20
    );
    let after = measure(trainer.net(), &cfg);
    report("after training", &after);
    let _ = std::fs::remove_dir_all(&out);
    for (side, (games, draws, losses)) in [("X", after.as_x), ("O", after.as_o)] {
        assert!(games > 0);
        assert_eq!(
            losses, 0,
            "as {side}: lost {losses} of {games} games to perfect play"
        );
        assert_eq!(
            draws, games,
            "as {side}: every game against perfect play is a draw"
        );
    }
    assert!(
        after.network_share > before.network_share + 0.2,
        "the network learned: {:.3} -> {:.3} value-preserving",
        before.network_share,
        after.network_share
    );
}

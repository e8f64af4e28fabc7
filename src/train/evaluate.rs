//! Playing a trained agent: the final network of a run folder with search, no training, every
//! episode at once on its own tree; what `grove eval` prints.

use super::actor::first_player_sign;
use super::checkpoint::{self, Checkpoint};
use super::config::TrainConfig;
use super::{make_env, make_net};
use crate::error::{Error, Result};
use crate::planner::Planner;
use crate::rng;
use crate::search::TreeStat;
use std::path::Path;

/// The stream key of evaluation episode `k`'s tree (evaluation seeded `seed`).
fn tree_key(seed: u64, k: u64) -> u64 {
    rng::mix64(seed ^ (k + 1))
}

/// The seed of evaluation episode `k`'s start state.
fn start_seed(seed: u64, k: u64) -> u64 {
    rng::mix64(seed ^ 0xe5a1 ^ k)
}

/// Plays `episodes` episodes with the trained network of `run_dir` (search + network, no training,
/// c at the end of its schedule) and returns their returns (a game's: its outcome from the first
/// player's view, as `episodes.csv` records it).
pub fn evaluate(run_dir: &Path, episodes: usize, seed: u64) -> Result<Vec<f64>> {
    let cfg = TrainConfig::read_run(run_dir)?;
    if episodes == 0 {
        return Err(Error::config("--episodes must be at least 1"));
    }
    crate::init_threads(cfg.threads);
    let env = make_env(&cfg)?;
    let net = make_net(&cfg, env.as_ref())?;
    checkpoint::load_weights(
        &net,
        &run_dir.join(checkpoint::WEIGHTS),
        "the run writes it when its budget is spent: finish the run (`grove train --resume DIR`) \
         first, or give another run folder",
    )?;
    // The trained normalizer, carried over so Q is scaled as it was at the end of training.
    let normalizer = Checkpoint::read(run_dir)?.normalizer(run_dir)?;
    let mut search = cfg.search.clone();
    search.c = crate::search::CSchedule::constant(cfg.search.c.c_min);
    search.root_noise = None;
    let keys: Vec<u64> = (0..episodes as u64).map(|k| tree_key(seed, k)).collect();
    let mut planner = Planner::with_keys(env.clone(), Box::new(net), search, keys, cfg.threads)?;
    for dst in planner.stats_mut().trees.iter_mut() {
        *dst = TreeStat {
            key: dst.key,
            ..normalizer
        };
    }
    let s = env.state_size();
    // `[episodes, S]` the start states.
    let mut roots = vec![0.0f32; episodes * s];
    for k in 0..episodes {
        env.reset(start_seed(seed, k as u64), &mut roots[k * s..(k + 1) * s])?;
    }
    planner.set_roots(&roots)?;
    let mut returns = vec![0.0f64; episodes];
    let mut done = vec![false; episodes];
    let zero_sum = env.zero_sum();
    for step in 0..env.episode_limit() {
        crate::interrupt::check(|| "evaluation stopped before its episodes ended".into())?;
        planner.search()?;
        let actions = planner.results().action.clone();
        let tr = planner.advance(&actions)?;
        for k in 0..episodes {
            if !done[k] {
                returns[k] += if zero_sum {
                    first_player_sign(step) * tr.rewards[k] as f64
                } else {
                    tr.rewards[k] as f64
                };
                done[k] = tr.terminated[k];
            }
        }
        if done.iter().all(|&d| d) {
            break;
        }
    }
    Ok(returns)
}

//! 2048 planned with chance nodes against a plain MCTS that samples the next state, at equal
//! simulations: `cargo run --release --example game2048 -- [GAMES] [SIMS] [OUT.json]` (defaults 64
//! games, n = 32, `game2048.json`).
//!
//! Both arms search the same games (same start boards, the same spawn draws on the same board) with
//! the `muzero` preset (no root noise, gamma 1), uniform priors over the legal moves and value 0,
//! so each search maximizes the merges it can see. The chance arm's spawns are chance nodes
//! (Stochastic MuZero's outcome rule, expectimax backup); the sampled arm draws one spawn per
//! expanded edge and keeps it. Prints, and writes to OUT.json, each arm's mean score with its 95%
//! t interval and the difference with Welch's test; every game's record is in the file.

use grove::eval::UniformEvaluator;
use grove::model::{ChanceEnvModel, SampledChanceModel};
use grove::report::stats;
use grove::search::{SearchConfig, Simulations};
use grove::{Planner, env::game2048};
use std::sync::Arc;

fn main() -> grove::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: usize| -> grove::Result<usize> {
        args.get(i).map_or(Ok(default), |s| {
            s.parse().map_err(|_| {
                grove::Error::config(format!("argument {} `{s}`: want a number", i + 1))
            })
        })
    };
    let (games, sims) = (arg(0, 64)?, arg(1, 32)? as u32);
    let out = args
        .get(2)
        .cloned()
        .unwrap_or_else(|| "game2048.json".into());
    let report = compare(games, sims, 20_000)?;
    std::fs::write(&out, serde_json::to_string_pretty(&report).expect("json"))
        .map_err(|e| grove::Error::config(format!("writing {out}: {e}")))?;
    println!("{}", report["summary"].as_str().unwrap_or_default());
    println!("records: {out}");
    Ok(())
}

/// Plays `games` games with each arm at n = `sims` and compares their scores.
fn compare(games: usize, sims: u32, max_moves: u32) -> grove::Result<serde_json::Value> {
    let config = SearchConfig {
        root_noise: None,
        gamma: 1.0,
        tree_reuse: false,
        simulations: Simulations::Fixed { n: sims },
        ..SearchConfig::preset("muzero")?
    };
    let keys: Vec<u64> = (0..games as u64).collect();
    let env = Arc::new(game2048::Game2048);
    let seed = 2048;
    let mut arms = Vec::new();
    for arm in ["chance", "sampled"] {
        let mut planner = match arm {
            "chance" => Planner::for_stochastic(
                Box::new(ChanceEnvModel::new(env.clone(), Box::new(UniformEvaluator))),
                config.clone(),
                keys.clone(),
                0,
            )?,
            _ => Planner::for_model(
                Box::new(SampledChanceModel::new(
                    env.clone(),
                    Box::new(UniformEvaluator),
                )),
                config.clone(),
                keys.clone(),
                0,
            )?,
        };
        let start = std::time::Instant::now();
        let trees = planner.trees();
        let choose = |roots: &[f32]| Ok(planner.plan(roots)?.action.clone());
        let records = game2048::play(trees, choose, seed, max_moves, |moves, running| {
            if moves % 200 == 0 {
                eprintln!("{arm}: move {moves}, {running} of {games} games running");
            }
        })?;
        let seconds = start.elapsed().as_secs_f64();
        let scores: Vec<f64> = records.iter().map(|r| r.score).collect();
        arms.push((arm, scores, records, seconds));
    }
    let interval = |x: &[f64]| {
        let h =
            stats::t_quantile(0.975, x.len() as f64 - 1.0) * stats::sd(x) / (x.len() as f64).sqrt();
        (stats::mean(x) - h, stats::mean(x) + h)
    };
    let (a, b) = (&arms[0].1, &arms[1].1);
    let w = stats::welch(a, b);
    let (lo, hi) = stats::welch_ci(a, b, 0.95);
    let mut summary = String::new();
    for (arm, scores, records, seconds) in &arms {
        let (l, h) = interval(scores);
        let tiles = records.iter().filter(|r| r.max_tile >= 1024).count();
        summary += &format!(
            "{arm:>8}: mean score {:.0} [{l:.0}, {h:.0}] over {} games; 1024 or more in {tiles}; {seconds:.1} s\n",
            stats::mean(scores),
            scores.len()
        );
    }
    summary += &format!(
        "chance - sampled: {:+.0} [{lo:.0}, {hi:.0}] (95%, Welch), p = {:.3}, n = {sims} simulations per move",
        w.diff, w.p
    );
    let arm_json =
        |(arm, scores, records, seconds): &(&str, Vec<f64>, Vec<game2048::GameRecord>, f64)| {
            let (l, h) = interval(scores);
            serde_json::json!({
                "arm": arm, "mean": stats::mean(scores), "ci95": [l, h], "seconds": seconds,
                "games": records,
            })
        };
    Ok(serde_json::json!({
        "games": games, "simulations": sims, "seed": 2048, "preset": "muzero (no noise, gamma 1)",
        "evaluator": "uniform priors over legal moves, value 0",
        "arms": arms.iter().map(arm_json).collect::<Vec<_>>(),
        "difference": { "chance_minus_sampled": w.diff, "ci95": [lo, hi], "welch_p": w.p, "df": w.df },
        "summary": summary,
    }))
}

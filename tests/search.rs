//! The search against exact values, the thesis's failure modes, adaptive search and tree reuse.

mod common;

use common::TableEnv;
use grove::eval::{RolloutEvaluator, UniformEvaluator};
use grove::forest::NONE;
use grove::search::stats::{adaptive_simulations, adaptive_tau, update_baseline, variance_ratio};
use grove::search::{
    Baseline, CSchedule, Formula, QInit, QNorm, SearchConfig, Simulations, Temperature, TieBreak,
    TreeStat,
};
use grove::{BatchEnv, Planner, env};
use std::sync::Arc;

fn config(preset: &str, sims: u32) -> SearchConfig {
    SearchConfig {
        simulations: Simulations::Fixed { n: sims },
        ..SearchConfig::preset(preset).unwrap()
    }
}

fn planner(env: Arc<dyn BatchEnv>, cfg: SearchConfig, trees: usize) -> Planner {
    Planner::new(env, Box::new(UniformEvaluator), cfg, trees).unwrap()
}

/// Every formula and modification, as the presets name them.
fn all_variants() -> Vec<(&'static str, SearchConfig)> {
    ["original", "no-bias", "parent-init", "thesis", "uct"]
        .into_iter()
        .map(|p| (p, SearchConfig::preset(p).unwrap()))
        .collect()
}

#[test]
fn chain_q_values_are_exact_for_every_formula() {
    // Costs (negative rewards), so every variant tries every root action; action 2 is the cheapest.
    // Leaves are valued by the exact V*, so every backed-up return is exact from the first visit.
    let env = TableEnv::chains(&[3, 2, 4], &[-1.0, -0.5, -0.2], &[0.0, -1.0, 0.3]);
    let gamma = 0.9;
    for (name, base) in all_variants() {
        let cfg = SearchConfig {
            gamma,
            eta: 1.0,
            simulations: Simulations::Fixed { n: 3000 },
            capacity: 4000,
            ..base
        };
        let oracle = common::Oracle {
            env: env.clone(),
            gamma: gamma as f64,
        };
        let mut p = Planner::new(Arc::new(env.clone()), Box::new(oracle), cfg, 1).unwrap();
        let r = p.plan(&[0.0]).unwrap().tree(0);
        let exact: Vec<f64> = (0..3).map(|a| env.q_star(0, a, gamma as f64, 10)).collect();
        for (a, &q_star) in exact.iter().enumerate() {
            assert!(r.visits[a] > 0, "{name}: action {a} never tried");
            assert!(
                (r.q[a] as f64 - q_star).abs() < 1e-3,
                "{name}: Q(root, {a}) = {} but exact {q_star}",
                r.q[a]
            );
        }
        let best = (0..3)
            .max_by(|&x, &y| exact[x].total_cmp(&exact[y]))
            .unwrap();
        assert_eq!(
            r.action as usize, best,
            "{name}: chose {} (visits {:?}), best is {best}",
            r.action, r.visits
        );
    }
}

#[test]
fn branching_tree_converges_to_the_optimal_value() {
    // A binary tree of depth 3 with distinct edge rewards; Q* by exhaustive recursion.
    let reward = |node: usize, a: usize| (((node * 7 + a * 3) % 5) as f32 - 2.0) * 0.5;
    let env = TableEnv::full_tree(2, 3, reward);
    let gamma = 0.95;
    for (name, base) in all_variants() {
        let cfg = SearchConfig {
            gamma,
            eta: 1.0,
            c: CSchedule::constant(0.1),
            simulations: Simulations::Fixed { n: 100_000 },
            capacity: 64,
            ..base
        };
        let mut p = planner(Arc::new(env.clone()), cfg, 1);
        let r = p.plan(&[0.0]).unwrap().tree(0);
        let exact: Vec<f64> = (0..2).map(|a| env.q_star(0, a, gamma as f64, 10)).collect();
        let best = if exact[0] >= exact[1] { 0 } else { 1 };
        assert_eq!(
            r.action as usize, best,
            "{name}: visits {:?}, exact {exact:?}",
            r.visits
        );
        assert!(
            (r.q[best] as f64 - exact[best]).abs() < 1e-3,
            "{name}: Q(root, best) = {} but Q* = {}",
            r.q[best],
            exact[best]
        );
        // A mean of sampled returns never exceeds the optimum (beyond the first truncated leaves).
        let other = 1 - best;
        assert!(
            r.q[other] as f64 <= exact[other] + 1e-3,
            "{name}: Q(root, other) above Q*"
        );
        assert!(
            (r.root_value as f64 - exact[best]).abs() < 2e-3,
            "{name}: V(root) = {}",
            r.root_value
        );
    }
}

#[test]
fn original_on_cartpole_expands_one_root_action() {
    // Fig. 3-1a: step reward +1 and zero-initialized Q make the first expanded action look best forever.
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let mut roots = vec![0.0; 16 * 4];
    env.reset(0, &mut roots).unwrap();
    let mut p = planner(env, config("original", 32), 16);
    let res = p.plan(&roots).unwrap();
    for t in 0..16 {
        let v = &res.tree(t).visits;
        assert!(
            v.contains(&0),
            "tree {t}: both root actions expanded: {v:?}"
        );
        assert_eq!(v.iter().sum::<u32>(), 32);
    }
}

#[test]
fn original_on_mountain_car_expands_every_root_child() {
    // Fig. 3-1b: step reward -1 makes every unvisited (zero) edge look better than any visited one.
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("mountaincar").unwrap());
    let mut roots = vec![0.0; 16 * 2];
    env.reset(0, &mut roots).unwrap();
    let mut p = planner(env, config("original", 32), 16);
    p.plan(&roots).unwrap();
    let f = p.forest().unwrap();
    let n = f.shape().capacity;
    for t in 0..16 {
        // Breadth-first: a non-terminal node visited v times has expanded min(v - 1, A) children
        // (every unvisited, zero-valued edge beats any visited, negative one).
        let used = f.next_free()[t] as usize;
        let full = (0..used)
            .filter(|&node| f.terminal()[t * n + node] == 0)
            .all(|node| {
                let v = f.node_visits()[t * n + node] as usize;
                let expanded = (0..3)
                    .filter(|&a| f.child()[(t * n + node) * 3 + a] != NONE)
                    .count();
                expanded == (v - 1).min(3)
            });
        assert!(full, "tree {t} is not breadth-first");
        assert!(p.results().tree(t).visits.iter().all(|&v| v > 0));
    }
}

#[test]
fn thesis_normalization_makes_root_bounds_overlap_early() {
    // Fig. 3-8: with moment normalization the confidence bounds of both CartPole actions overlap in
    // the first searches; with the original algorithm they do not.
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let mut roots = vec![0.0; 8 * 4];
    env.reset(3, &mut roots).unwrap();
    let overlaps = |preset: &str| {
        let mut p = planner(env.clone(), config(preset, 32), 8);
        let res = p.plan(&roots).unwrap();
        (0..8)
            .filter(|&t| {
                let r = res.tree(t);
                let lo = |a: usize| r.q_norm[a] - r.explore[a];
                let hi = |a: usize| r.q_norm[a] + r.explore[a];
                lo(0) <= hi(1) && lo(1) <= hi(0)
            })
            .count()
    };
    assert_eq!(overlaps("thesis"), 8);
    assert_eq!(overlaps("original"), 0);
}

#[test]
fn adaptive_simulations_follow_4_1_exactly() {
    let variances = [4.0f32, 1.0, 9.0, 0.5, 20.0, 3.0, 0.0, 100.0];
    let (n_min, n_max) = (8u32, 64u32);
    let mut stat = TreeStat::new(0);
    let mut window = [];
    let mut roll = 0.0f64;
    for (t, &v) in variances.iter().enumerate() {
        let t1 = (t + 1) as f64;
        roll = (t1 - 1.0) / t1 * roll + v as f64 / t1; // (4-1), all history
        let got_roll = update_baseline(&mut stat, &mut window, Baseline::AllHistory, v);
        assert!((got_roll as f64 - roll).abs() < 1e-5 * roll.max(1.0));
        let ratio = variance_ratio(v, got_roll);
        let expect = (n_min as f64 * v as f64 / roll)
            .clamp(n_min as f64, n_max as f64)
            .round() as u32;
        let (n_adt, extra) = adaptive_simulations(ratio, n_min, n_max);
        assert_eq!(n_adt, expect, "decision {t}");
        assert_eq!(
            extra,
            if (v as f64) > roll { expect } else { 0 },
            "decision {t}"
        );
        // (4-2)
        let tau = adaptive_tau(ratio);
        let expect_tau = if (v as f64 / roll) < 1.0 {
            (1.0 - v as f64 / roll).exp()
        } else {
            1.0
        };
        assert!((tau as f64 - expect_tau).abs() < 1e-5);
    }
}

#[test]
fn windowed_and_exponential_baselines() {
    let mut stat = TreeStat::new(0);
    let mut window = [0.0f32; 3];
    let seq = [3.0f32, 6.0, 9.0, 12.0];
    let got: Vec<f32> = seq
        .iter()
        .map(|&v| update_baseline(&mut stat, &mut window, Baseline::Window { k: 3 }, v))
        .collect();
    assert_eq!(got, vec![3.0, 4.5, 6.0, 9.0]);
    let mut stat = TreeStat::new(0);
    let got: Vec<f32> = seq
        .iter()
        .map(|&v| update_baseline(&mut stat, &mut [], Baseline::Exponential { rate: 0.5 }, v))
        .collect();
    assert_eq!(got, vec![3.0, 4.5, 6.75, 9.375]);
}

#[test]
fn adaptive_search_runs_n_base_plus_n_adt() {
    // CartPole with random rollouts: failures make the root returns' variance differ from
    // decision to decision (MountainCar's all -1 rewards give the same variance every time).
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let cfg = SearchConfig {
        simulations: Simulations::Adaptive {
            n_base: 16,
            n_min: 8,
            n_max: 64,
            baseline: Baseline::AllHistory,
        },
        temperature: Temperature::Adaptive {
            baseline: Baseline::AllHistory,
        },
        ..SearchConfig::preset("thesis").unwrap()
    };
    let rollout = RolloutEvaluator::new(env.clone(), 30, 1.0, 1);
    let mut p = Planner::new(env.clone(), Box::new(rollout), cfg, 32).unwrap();
    let mut roots = vec![0.0; 32 * 4];
    env.reset(5, &mut roots).unwrap();
    p.set_roots(&roots).unwrap();
    let mut extended = 0;
    for _ in 0..6 {
        let res = p.search().unwrap();
        for t in 0..32 {
            let r = res.tree(t);
            assert_eq!(r.simulations, 16 + r.n_adt, "tree {t}");
            assert!(r.n_adt == 0 || (8..=64).contains(&r.n_adt));
            assert_eq!(r.n_adt > 0, r.variance_ratio > 1.0);
            let expect_tau = if r.variance_ratio < 1.0 {
                (1.0 - r.variance_ratio).exp()
            } else {
                1.0
            };
            assert!((r.tau - expect_tau).abs() < 1e-6);
            extended += (r.n_adt > 0) as u32;
        }
        let actions = res.action.clone();
        let tr = p.advance(&actions).unwrap();
        let done: Vec<usize> = (0..32).filter(|&t| tr.terminated[t]).collect();
        for t in done {
            p.reset_tree(t, &[0.0; 4]).unwrap();
        }
    }
    assert!(extended > 0, "no tree ever ran additional simulations");
}

#[test]
fn tree_reuse_keeps_the_child_counts() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("mountaincar").unwrap());
    let mut roots = vec![0.0; 4 * 2];
    env.reset(1, &mut roots).unwrap();
    let mut p = planner(env, config("thesis", 64), 4);
    p.plan(&roots).unwrap();
    let n = p.forest().unwrap().shape().capacity;
    let before: Vec<(u32, Vec<u32>)> = (0..4)
        .map(|t| {
            let f = p.forest().unwrap();
            let a = p.results().action[t] as usize;
            let child = f.child()[t * n * 3 + a] as usize;
            let visits = f.node_visits()[t * n + child];
            let edges = f.edge_visits()[(t * n + child) * 3..(t * n + child) * 3 + 3].to_vec();
            (visits, edges)
        })
        .collect();
    let actions = p.results().action.clone();
    p.advance(&actions).unwrap();
    for (t, (visits, edges)) in before.into_iter().enumerate() {
        let f = p.forest().unwrap();
        assert_eq!(f.node_visits()[t * n], visits);
        assert_eq!(&f.edge_visits()[t * n * 3..t * n * 3 + 3], &edges[..]);
        assert_eq!(f.parent()[t * n], NONE);
    }
    // The next search adds exactly its simulations to the carried-over root visits.
    let carried: Vec<u32> = (0..4)
        .map(|t| p.forest().unwrap().node_visits()[t * n])
        .collect();
    p.search().unwrap();
    for (t, c) in carried.into_iter().enumerate() {
        assert_eq!(p.forest().unwrap().node_visits()[t * n], c + 64);
        assert_eq!(p.results().tree(t).visits.iter().sum::<u32>() + 1, c + 64);
    }
}

#[test]
fn thousand_step_episode_reclaims_capacity() {
    let env: Arc<dyn BatchEnv> = Arc::from(
        env::make_with(
            "mountaincar",
            grove::EnvOptions {
                episode_limit: Some(1000),
            },
        )
        .unwrap(),
    );
    let mut roots = vec![0.0; 2 * 2];
    env.reset(2, &mut roots).unwrap();
    let mut p = planner(env, config("thesis", 32), 2);
    p.set_roots(&roots).unwrap();
    let cap = p.forest().unwrap().shape().capacity as u32;
    for step in 0..1000 {
        let res = p.search().unwrap();
        assert!(
            res.overflow.iter().all(|&o| o == 0),
            "overflow at step {step}"
        );
        assert!(res.tree_nodes.iter().all(|&k| k <= cap));
        let actions = res.action.clone();
        let tr = p.advance(&actions).unwrap();
        // MountainCar may reach the goal under planning: start that tree again.
        let done: Vec<usize> = (0..2).filter(|&t| tr.terminated[t]).collect();
        for t in done {
            p.reset_tree(t, &[-0.5, 0.0]).unwrap();
        }
    }
}

#[test]
fn default_capacity_holds_one_search_and_grows_for_kept_subtrees() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let adaptive = Simulations::Adaptive {
        n_base: 16,
        n_min: 1,
        n_max: 48,
        baseline: Baseline::AllHistory,
    };
    // (tree reuse, simulations, first capacity, whether these 30 decisions outgrow it)
    for (reuse, sims, want, grows) in [
        (false, Simulations::Fixed { n: 32 }, 33, false),
        (true, Simulations::Fixed { n: 16 }, 34, true),
        (true, adaptive, 130, false),
    ] {
        // A small c concentrates the search, so kept subtrees outgrow 2 (n + 1).
        let cfg = SearchConfig {
            tree_reuse: reuse,
            simulations: sims,
            c: CSchedule::constant(0.05),
            ..config("thesis", 32)
        };
        assert_eq!(cfg.resolved_capacity(), want);
        assert_eq!(cfg.kept_max(want), usize::MAX, "a growing forest keeps all");
        let mut p = planner(env.clone(), cfg, 8);
        let mut roots = vec![0.0; 8 * 4];
        env.reset(4, &mut roots).unwrap();
        p.set_roots(&roots).unwrap();
        let mut trimmed = 0;
        for step in 0..30 {
            let res = p.search().unwrap();
            assert!(res.overflow.iter().all(|&o| o == 0), "overflow at {step}");
            let actions = res.action.clone();
            let tr = p.advance(&actions).unwrap();
            trimmed += tr.trimmed.iter().sum::<u32>();
            let done = tr.terminated.clone();
            let capacity = p.shape().capacity;
            assert!(
                p.forest()
                    .unwrap()
                    .next_free()
                    .iter()
                    .all(|&k| k as usize <= capacity)
            );
            for t in (0..8).filter(|&t| done[t]) {
                p.reset_tree(t, &[0.0; 4]).unwrap();
            }
        }
        // capacity = 0 grows instead of dropping kept nodes; without reuse one search always fits
        assert_eq!(trimmed, 0, "reuse {reuse}");
        if grows {
            assert!(p.shape().capacity > want, "never grew from {want}");
        } else {
            assert_eq!(p.shape().capacity, want, "reuse {reuse}");
        }
    }
}

#[test]
fn full_tree_searches_on_and_counts_overflow() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let cfg = SearchConfig {
        capacity: 8,
        ..config("thesis", 50)
    };
    let mut p = planner(env, cfg, 3);
    let roots = vec![0.01; 12];
    let res = p.plan(&roots).unwrap();
    for t in 0..3 {
        let r = res.tree(t);
        assert_eq!(r.simulations, 50);
        assert_eq!(r.tree_nodes, 8);
        assert_eq!(
            r.overflow,
            50 - 7,
            "every simulation after the 7th found the tree full"
        );
        assert_eq!(r.visits.iter().sum::<u32>(), 50);
    }
}

#[test]
fn batch_results_equal_single_tree_results() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("acrobot").unwrap());
    let b = 6;
    let mut roots = vec![0.0; b * 4];
    env.reset(9, &mut roots).unwrap();
    let cfg = SearchConfig {
        tie_break: TieBreak::Random,
        root_noise: Some(grove::search::RootNoise {
            alpha: 0.3,
            fraction: 0.25,
        }),
        ..config("thesis", 24)
    };
    let run = |keys: Vec<u64>, roots: &[f32]| {
        let eval = RolloutEvaluator::new(env.clone(), 10, 1.0, 3);
        let mut p = Planner::with_keys(env.clone(), Box::new(eval), cfg.clone(), keys, 2).unwrap();
        p.set_roots(roots).unwrap();
        let mut rows = vec![];
        for _ in 0..3 {
            let res = p.search().unwrap();
            rows.push((0..res.trees).map(|t| res.tree(t)).collect::<Vec<_>>());
            let actions = res.action.clone();
            p.advance(&actions).unwrap();
        }
        rows
    };
    let together = run((0..b as u64).collect(), &roots);
    for t in 0..b {
        let alone = run(vec![t as u64], &roots[t * 4..(t + 1) * 4]);
        for step in 0..3 {
            assert_eq!(
                together[step][t], alone[step][0],
                "tree {t}, decision {step}"
            );
        }
    }
}

#[test]
fn c_decays_linearly_over_decisions() {
    let s = CSchedule {
        c_max: 0.8,
        c_min: 0.05,
        decay_steps: 500,
        per: grove::search::DecayUnit::Decisions,
    };
    assert_eq!(s.at(0), 0.8);
    assert!((s.at(250) - 0.425).abs() < 1e-6);
    assert!((s.at(500) - 0.05).abs() < 1e-6);
    assert_eq!(s.at(10_000), s.at(500));
    assert_eq!(s.at_tree(250, 7), s.at(250));
    let per_episode = CSchedule {
        per: grove::search::DecayUnit::Episodes,
        ..s
    };
    assert_eq!(per_episode.at_tree(250, 7), s.at(7));
}

/// With c decaying per episode, a tree's c moves with its episodes (`Planner::reset_tree`), not
/// its decisions; the default config's text does not change.
#[test]
fn c_decays_per_episode_where_asked() {
    use grove::search::{DecayUnit, SearchConfig, Simulations};
    let env: std::sync::Arc<dyn grove::BatchEnv> =
        std::sync::Arc::from(grove::env::make("cartpole").unwrap());
    let decisions = SearchConfig::preset("grove").unwrap();
    let text = serde_json::to_string(&decisions).unwrap();
    assert!(
        !text.contains("\"per\""),
        "the default unit is not written: {text}"
    );
    let mut cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 4 },
        ..decisions
    };
    cfg.c = CSchedule {
        c_max: 1.0,
        c_min: 0.0,
        decay_steps: 10,
        per: DecayUnit::Episodes,
    };
    let mut p =
        grove::Planner::new(env.clone(), Box::new(grove::eval::UniformEvaluator), cfg, 2).unwrap();
    let mut roots = vec![0.0; 2 * 4];
    env.reset(1, &mut roots).unwrap();
    p.plan(&roots).unwrap();
    p.plan(&roots).unwrap();
    assert_eq!(
        p.stats().trees[0].c,
        1.0,
        "two decisions, no new episode: c stays"
    );
    p.reset_tree(0, &roots[..4]).unwrap();
    p.reset_tree(0, &roots[..4]).unwrap();
    p.search().unwrap();
    assert!(
        (p.stats().trees[0].c - 0.8).abs() < 1e-6,
        "two episodes of ten"
    );
    assert_eq!(
        p.stats().trees[1].c,
        1.0,
        "the other tree started no episode"
    );
    let back: SearchConfig =
        serde_json::from_str(&serde_json::to_string(&p.config()).unwrap()).unwrap();
    assert_eq!(back.c.per, DecayUnit::Episodes);
}

#[test]
fn bad_configs_are_errors() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let bad = [
        SearchConfig {
            gamma: 1.5,
            ..Default::default()
        },
        SearchConfig {
            simulations: Simulations::Fixed { n: 0 },
            ..Default::default()
        },
        SearchConfig {
            simulations: Simulations::Adaptive {
                n_base: 4,
                n_min: 10,
                n_max: 5,
                baseline: Baseline::AllHistory,
            },
            ..Default::default()
        },
        SearchConfig {
            capacity: 1,
            ..Default::default()
        },
    ];
    for cfg in bad {
        let err = Planner::new(env.clone(), Box::new(UniformEvaluator), cfg, 1)
            .err()
            .expect("must fail");
        assert!(matches!(err, grove::Error::Config(_)), "{err}");
    }
    assert!(
        SearchConfig::preset("nope")
            .unwrap_err()
            .to_string()
            .contains("original, no-bias")
    );
    let mut p = planner(env, SearchConfig::default(), 2);
    assert!(p.search().is_err(), "search before roots");
    assert!(p.plan(&[0.0; 7]).is_err(), "wrong root shape");
    p.plan(&[0.0; 8]).unwrap();
    assert!(matches!(
        p.advance(&[0, 2]).unwrap_err(),
        grove::Error::InvalidAction { .. }
    ));
}

#[test]
fn non_finite_evaluations_are_errors() {
    struct Nan;
    impl grove::Evaluator for Nan {
        fn name(&self) -> &str {
            "nan"
        }
        fn evaluate(
            &mut self,
            _l: grove::eval::Leaves<'_>,
            p: &mut [f32],
            v: &mut [f32],
        ) -> grove::Result<()> {
            p.fill(0.5);
            v.fill(f32::NAN);
            Ok(())
        }
    }
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let mut p = Planner::new(env, Box::new(Nan), SearchConfig::default(), 2).unwrap();
    let err = p.plan(&[0.0; 8]).unwrap_err();
    assert!(matches!(err, grove::Error::NonFinite(_)));
    assert!(err.to_string().contains("tree 0"), "{err}");
}

#[test]
fn unused_variants_compile() {
    // Every enum value is reachable from configuration files.
    let cfg = SearchConfig {
        formula: Formula::Uct,
        q_init: QInit::ParentValue,
        q_norm: QNorm::MinMax,
        ..Default::default()
    };
    cfg.validate().unwrap();
    let json = serde_json::to_string(&cfg).unwrap();
    let back: SearchConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cfg);
    assert!(
        serde_json::from_str::<SearchConfig>(r#"{"gama": 0.9}"#).is_err(),
        "unknown keys are errors"
    );
}

/// Per-tree budgets: each tree runs its own number of simulations (0: the config's), with either
/// tree policy, and a tree's search does not depend on its neighbours' budgets.
#[test]
fn per_tree_budgets_set_each_trees_simulations() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let mut roots = vec![0.0; 5 * 4];
    env.reset(1, &mut roots).unwrap();
    for preset in ["thesis", "gumbel"] {
        let mut p = planner(env.clone(), config(preset, 16), 5);
        p.set_budgets(&[1, 0, 7, 40, 3]).unwrap();
        let r = p.plan(&roots).unwrap().clone();
        assert_eq!(r.simulations, [1, 16, 7, 40, 3], "{preset}");
        for t in 0..5 {
            let visits: u32 = r.visits[t * 2..t * 2 + 2].iter().sum();
            assert_eq!(visits, r.simulations[t], "{preset} tree {t}");
        }
        // Tree 3 alone, with its budget as the config's n_MCTS, searches alike.
        let mut alone = Planner::with_keys(
            env.clone(),
            Box::new(UniformEvaluator),
            config(preset, 40),
            vec![3],
            1,
        )
        .unwrap();
        let a = alone.plan(&roots[12..16]).unwrap();
        assert_eq!(a.visits, r.visits[6..8], "{preset}");
        // The budgets carry over; zeros give the config's back.
        p.set_budgets(&[0; 5]).unwrap();
        assert_eq!(p.plan(&roots).unwrap().simulations, [16; 5]);
    }
    let mut p = planner(env, config("thesis", 16), 5);
    let err = p.set_budgets(&[1, 2]).unwrap_err().to_string();
    assert!(err.contains("budgets") && err.contains("[5]"), "{err}");
    let err = p.set_budgets(&[u32::MAX; 5]).unwrap_err().to_string();
    assert!(err.contains("limit"), "{err}");
}

/// `Results::copy_rows` (how an executor gathers rows filled in parallel) keeps every field of
/// every row: an adaptive run, so that n_adt, the variances and the baseline are set too.
#[test]
fn copied_result_rows_keep_every_field() {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole-norm").unwrap());
    let cfg = SearchConfig {
        simulations: Simulations::Adaptive {
            n_base: 8,
            n_min: 4,
            n_max: 16,
            baseline: Baseline::AllHistory,
        },
        ..SearchConfig::preset("thesis").unwrap()
    };
    let b = 5;
    let mut p = planner(env.clone(), cfg, b);
    let mut roots = vec![0.0; b * 4];
    env.reset(1, &mut roots).unwrap();
    p.plan(&roots).unwrap();
    let full = p.plan(&roots).unwrap().clone();
    let mut whole = grove::search::Results::new(b, 2);
    for (start, len) in [(0, 2), (2, 3)] {
        let mut part = grove::search::Results::new(len, 2);
        for t in 0..len {
            // Each row of the part from the full results (through `tree`, which names every
            // field), so a field `copy_rows` forgets stays zero in `whole`.
            let r = full.tree(start + t);
            part.action[t] = r.action;
            part.policy[t * 2..t * 2 + 2].copy_from_slice(&r.policy);
            part.visits[t * 2..t * 2 + 2].copy_from_slice(&r.visits);
            part.q[t * 2..t * 2 + 2].copy_from_slice(&r.q);
            part.q_norm[t * 2..t * 2 + 2].copy_from_slice(&r.q_norm);
            part.explore[t * 2..t * 2 + 2].copy_from_slice(&r.explore);
            part.prior[t * 2..t * 2 + 2].copy_from_slice(&r.prior);
            part.network_value[t] = r.network_value;
            part.root_value[t] = r.root_value;
            part.return_mean[t] = r.return_mean;
            part.return_var[t] = r.return_var;
            part.simulations[t] = r.simulations;
            part.n_adt[t] = r.n_adt;
            part.variance[t] = r.variance;
            part.baseline[t] = r.baseline;
            part.variance_ratio[t] = r.variance_ratio;
            part.tau[t] = r.tau;
            part.c[t] = r.c;
            part.entropy[t] = r.entropy;
            part.overflow[t] = r.overflow;
            part.tree_nodes[t] = r.tree_nodes;
            assert_eq!(part.tree(t), r);
        }
        whole.copy_rows(start, &mut part);
    }
    for t in 0..b {
        assert_eq!(whole.tree(t), full.tree(t), "tree {t}");
    }
    assert!(full.variance.iter().any(|&v| v > 0.0));
}

/// An executor with a largest capacity (a software GPU adapter's loop limit): a growing forest
/// grows up to it and no further, and once there keeps what a fixed forest of that size keeps.
#[test]
fn a_growing_forest_stops_at_the_executors_largest_capacity() {
    let cfg = config("thesis", 16); // capacity 0: grows
    assert_eq!(cfg.grown_capacity(34, 30, 16, 1000), Some(51));
    assert_eq!(cfg.grown_capacity(34, 30, 16, 40), Some(40));
    assert_eq!(cfg.grown_capacity(40, 38, 16, 40), None, "at the most");
    assert_eq!(cfg.grown_capacity(34, 10, 16, 40), None, "fits");
    assert_eq!(cfg.kept_max_within(34, usize::MAX), usize::MAX);
    assert_eq!(
        cfg.kept_max_within(34, 40),
        24,
        "what fits the next search at the most"
    );
    assert_eq!(cfg.kept_max_within(40, 40), 24);
    let fixed = SearchConfig {
        capacity: 40,
        ..cfg.clone()
    };
    assert_eq!(fixed.grown_capacity(40, 38, 16, usize::MAX), None);
    assert_eq!(fixed.kept_max_within(40, usize::MAX), 24);
}

/// `Planner::restart(seed)` makes a used planner search as a new one made with that seed (root
/// noise and tie-breaks included), without allocating again.
#[test]
fn a_restarted_planner_searches_as_a_new_one() {
    use grove::search::{RootNoise, SearchConfig, Simulations};
    let env: std::sync::Arc<dyn grove::BatchEnv> =
        std::sync::Arc::from(grove::env::make("acrobot").unwrap());
    let cfg = |seed| SearchConfig {
        simulations: Simulations::Fixed { n: 24 },
        root_noise: Some(RootNoise {
            alpha: 0.3,
            fraction: 0.5,
        }),
        seed,
        ..SearchConfig::preset("grove").unwrap()
    };
    let mut roots = vec![0.0; 8 * env.state_size()];
    env.reset(3, &mut roots).unwrap();
    let uniform = || Box::new(grove::eval::UniformEvaluator);
    let mut used = grove::Planner::new(env.clone(), uniform(), cfg(1), 8).unwrap();
    for _ in 0..3 {
        used.plan(&roots).unwrap();
    }
    used.restart(9);
    let again = used.plan(&roots).unwrap().clone();
    let mut fresh = grove::Planner::new(env.clone(), uniform(), cfg(9), 8).unwrap();
    let want = fresh.plan(&roots).unwrap().clone();
    assert_eq!(again.visits, want.visits);
    assert_eq!(again.action, want.action);
    let mut other = grove::Planner::new(env, uniform(), cfg(1), 8).unwrap();
    assert_ne!(
        other.plan(&roots).unwrap().visits,
        want.visits,
        "the seed matters here"
    );
}

/// The depth (edges below the root) of every used node of tree `t` in `arrays`, -1 where unused.
fn node_depths(arrays: &grove::tree::TreeArrays, t: usize) -> Vec<i32> {
    let n = arrays.nodes;
    let parents = &arrays.parents[t * n..(t + 1) * n];
    let mut depth = vec![-1; n];
    depth[0] = 0;
    // Children are allocated after their parents, so one pass in index order suffices.
    for k in 1..n {
        if parents[k] >= 0 && depth[parents[k] as usize] >= 0 {
            depth[k] = depth[parents[k] as usize] + 1;
        }
    }
    depth
}

/// A search that knows the steps left ends every path at the episode limit: with 3 steps left
/// no node lies deeper than 3, each node at depth 3 is terminal (discount 0), and with V = 0 and
/// CartPole's reward of 1 per step every root Q is at most 3. After `advance` the limit is one
/// step nearer; without the option the tree grows past it. The option is refused on a model
/// planner and is not written to a default config.
#[test]
fn a_search_that_knows_the_steps_left_stops_at_the_episode_limit() {
    use grove::search::{SearchConfig, Simulations};
    let opts = grove::env::EnvOptions {
        episode_limit: Some(10),
    };
    let env: std::sync::Arc<dyn grove::BatchEnv> =
        std::sync::Arc::from(grove::env::make_with("cartpole", opts).unwrap());
    let base = SearchConfig {
        simulations: Simulations::Fixed { n: 200 },
        ..SearchConfig::preset("uct").unwrap()
    };
    assert!(!serde_json::to_string(&base).unwrap().contains("steps_left"));
    let knows = SearchConfig {
        knows_steps_left: true,
        ..base.clone()
    };
    let mut roots = vec![0.0; 2 * 4];
    env.reset(3, &mut roots).unwrap();
    // The deepest node of tree t, and whether every node there entered with discount 0.
    let deepest = |p: &grove::Planner, t: usize| {
        let arrays = p.tree().unwrap();
        let depth = node_depths(&arrays, t);
        let (n, a) = (arrays.nodes, arrays.actions);
        let most = *depth.iter().max().unwrap();
        let ended = depth
            .iter()
            .enumerate()
            .filter(|&(_, &d)| d == most)
            .all(|(k, _)| {
                let parent = arrays.parents[t * n + k] as usize;
                let edge = (t * n + parent) * a + arrays.action_from_parent[t * n + k] as usize;
                arrays.children_discounts[edge] == 0.0
            });
        (most, ended)
    };
    let mut p = grove::Planner::new(
        env.clone(),
        Box::new(grove::eval::UniformEvaluator),
        knows.clone(),
        2,
    )
    .unwrap();
    p.set_roots(&roots).unwrap();
    p.set_episode_steps(&[7, 0]).unwrap();
    let res = p.search().unwrap().clone();
    assert_eq!(
        deepest(&p, 0),
        (3, true),
        "3 steps left: the episode ends at depth 3"
    );
    assert!(deepest(&p, 1).0 > 3, "10 steps left: the tree grows deeper");
    assert!(
        res.q[..2].iter().all(|&q| q <= 3.0 + 1e-5),
        "root Q {:?} with 3 steps left",
        &res.q[..2]
    );
    assert!(
        res.root_value[0] > 2.5 && res.root_value[1] > 3.5,
        "{:?}",
        res.root_value
    );
    // One step later, with the kept subtree: 2 steps left in tree 0.
    p.advance(&res.action).unwrap();
    assert_eq!(p.stats().trees[0].episode_steps, 8);
    p.search().unwrap();
    assert_eq!(deepest(&p, 0), (2, true), "2 steps left after advance");
    let q0 = &p.results().q[..2];
    assert!(q0.iter().all(|&q| q <= 2.0 + 1e-5), "root Q {q0:?}");

    let mut blind = grove::Planner::new(
        env.clone(),
        Box::new(grove::eval::UniformEvaluator),
        base,
        2,
    )
    .unwrap();
    blind.set_roots(&roots).unwrap();
    blind.set_episode_steps(&[7, 0]).unwrap();
    blind.search().unwrap();
    assert!(
        deepest(&blind, 0).0 > 3,
        "a search that does not know grows past the limit"
    );

    let table = grove::model::TableModel {
        actions: 1,
        next: vec![0],
        reward: vec![0.0],
        discount: vec![1.0],
        logits: vec![0.0],
        value: vec![0.0],
        legal: vec![],
    };
    let err = grove::Planner::for_model(Box::new(table), knows, vec![0], 1)
        .err()
        .expect("a model has no episode limit");
    assert!(err.to_string().contains("knows_steps_left"), "{err}");
}

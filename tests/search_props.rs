//! Invariants of the forest after searches, over random small MDPs and configurations.

mod common;

use common::TableEnv;
use grove::eval::UniformEvaluator;
use grove::forest::NONE;
use grove::search::{CSchedule, Formula, QInit, QNorm, SearchConfig, Simulations, TieBreak};
use grove::{BatchEnv, Planner};
use proptest::prelude::*;
use std::sync::Arc;

fn config_strategy() -> impl Strategy<Value = SearchConfig> {
    (
        prop_oneof![
            Just(Formula::Uct),
            Just(Formula::AlphaZero),
            Just(Formula::Gumbel)
        ],
        any::<bool>(),
        prop_oneof![Just(QInit::Zero), Just(QInit::ParentValue)],
        prop_oneof![Just(QNorm::None), Just(QNorm::Moments), Just(QNorm::MinMax)],
        (1u32..80, 2u32..64, 1u32..6),
        (
            0.5f32..1.0,
            0.0f32..3.0,
            any::<bool>(),
            any::<bool>(),
            any::<u64>(),
        ),
    )
        .prop_map(
            |(
                formula,
                bias,
                q_init,
                q_norm,
                (sims, cap, depth),
                (gamma, c, reuse, random, seed),
            )| SearchConfig {
                formula,
                exploration_bias: bias,
                q_init,
                q_norm,
                gamma,
                c: CSchedule::constant(c),
                simulations: Simulations::Fixed { n: sims },
                capacity: cap,
                max_depth: depth,
                tree_reuse: reuse,
                tie_break: if random {
                    TieBreak::Random
                } else {
                    TieBreak::Lowest
                },
                seed,
                ..SearchConfig::preset("original").unwrap()
            },
        )
}

fn mdp_strategy() -> impl Strategy<Value = TableEnv> {
    (
        2usize..4,
        1usize..5,
        prop::collection::vec(-2.0f32..2.0, 64),
    )
        .prop_map(|(a, depth, rewards)| {
            TableEnv::full_tree(a, depth, move |node, act| {
                rewards[(node * 5 + act * 11) % rewards.len()]
            })
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn forest_invariants_hold(env in mdp_strategy(), cfg in config_strategy(), trees in 1usize..5, decisions in 1usize..4) {
        let a = env.actions;
        let env: Arc<dyn BatchEnv> = Arc::new(env);
        let sims = match cfg.simulations { Simulations::Fixed { n } => n, _ => unreachable!() };
        let mut p = Planner::new(env, Box::new(UniformEvaluator), cfg.clone(), trees).unwrap();
        p.set_roots(&vec![0.0; trees]).unwrap();
        // A simulation that finds the tree full visits an edge without storing its child, and tree
        // reuse may drop kept nodes that do not fit (`trimmed`); once either happened, a child
        // created later starts behind its edge's count.
        let mut overflowed = vec![false; trees];
        for decision in 0..decisions {
            let n = p.forest().unwrap().shape().capacity;
            let before: Vec<u32> = (0..trees)
                .map(|t| p.forest().unwrap().edge_visits()[t * n * a..t * n * a + a].iter().sum())
                .collect();
            let root_before: Vec<u32> = (0..trees).map(|t| p.forest().unwrap().node_visits()[t * n].max(1)).collect();
            let edges_before: Vec<u32> = p.forest().unwrap().edge_visits().to_vec();
            p.search().unwrap();
            let (res, f) = (p.results().clone(), p.forest().unwrap());
            for t in 0..trees {
                let r = res.tree(t);
                prop_assert_eq!(r.simulations, sims);
                overflowed[t] |= r.overflow > 0;
                let root_terminal = f.terminal()[t * n] != 0;
                if !root_terminal {
                    // Root visits = simulations run plus what reuse carried over.
                    prop_assert_eq!(r.visits.iter().sum::<u32>(), before[t] + sims);
                    prop_assert_eq!(f.node_visits()[t * n], root_before[t] + sims);
                }
                let used = f.next_free()[t] as usize;
                prop_assert!(used <= n);
                let sum: f32 = r.policy.iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-5, "pi_hat sums to {}", sum);
                prop_assert!(r.policy.iter().all(|&x| x >= 0.0));
                if cfg.formula == Formula::Gumbel {
                    // Sequential Halving's survivor: most visited in this search (reuse aside).
                    let this: Vec<u32> = (0..a).map(|k| r.visits[k] - edges_before[t * n * a + k]).collect();
                    prop_assert!(this[r.action as usize] == *this.iter().max().unwrap(), "{:?}", this);
                } else {
                    prop_assert!(r.visits[r.action as usize] == *r.visits.iter().max().unwrap());
                }
                // Each edge's visits equal its child's; nodes count their edges and their creation.
                let mut depth = vec![0u32; used];
                for node in 0..used {
                    let g = t * n + node;
                    if node > 0 {
                        let parent = f.parent()[g];
                        prop_assert!(parent >= 0 && (parent as usize) < node);
                        depth[node] = depth[parent as usize] + 1;
                    }
                    let mut edge_sum = 0;
                    for k in 0..a {
                        let e = g * a + k;
                        edge_sum += f.edge_visits()[e];
                        let c = f.child()[e];
                        if c != NONE && !overflowed[t] {
                            prop_assert_eq!(f.edge_visits()[e], f.node_visits()[t * n + c as usize]);
                            prop_assert_eq!(f.parent()[t * n + c as usize], node as i32);
                        }
                    }
                    // Terminal and depth-limit leaves count revisits without edges; with reuse, a node
                    // that was a depth-limit leaf may now sit higher up.
                    let fresh = decision == 0 || !cfg.tree_reuse;
                    if f.terminal()[g] == 0 && depth[node] < cfg.max_depth && fresh {
                        prop_assert_eq!(f.node_visits()[g], 1 + edge_sum);
                    } else {
                        prop_assert!(f.node_visits()[g] >= edge_sum);
                    }
                }
            }
            let actions = res.action.clone();
            let tr = p.advance(&actions).unwrap();
            let (trimmed, terminated) = (tr.trimmed.clone(), tr.terminated.clone());
            let f = p.forest().unwrap();
            let keep = cfg.kept_max(f.shape().capacity);
            for t in 0..trees {
                overflowed[t] |= trimmed[t] > 0;
                prop_assert!(f.next_free()[t] as usize <= keep);
            }
            let done: Vec<usize> = (0..trees).filter(|&t| terminated[t]).collect();
            for t in done {
                p.reset_tree(t, &[0.0]).unwrap();
            }
        }
    }
}

//! Chance nodes on the CPU executor: exact values of small stochastic MDPs worked out by hand, the
//! convergence of the root's values to expectimax on random ones (an independent recursion here),
//! both outcome rules and both backups, and bad outcome distributions.

use grove::Planner;
use grove::model::TableChanceModel;
use grove::search::config::{ChanceBackup, ChanceConfig, ChanceSelect};
use grove::search::{Results, SearchConfig, Simulations};

/// The `muzero` preset without root noise, n simulations, gamma 1, and `chance`.
fn config(n: u32, chance: ChanceConfig) -> SearchConfig {
    SearchConfig {
        root_noise: None,
        simulations: Simulations::Fixed { n },
        gamma: 1.0,
        chance,
        ..SearchConfig::preset("muzero").unwrap()
    }
}

/// State 0: action 0 is safe (reward 0.5, then the episode ends), action 1 a gamble (afterstate 1:
/// reward 2 with p = 0.3, 0 with p = 0.7, then the end). Expectimax: Q(0) = 0.5, Q(1) = 0.6. Three
/// outcomes (C = 3 > A = 2), the third impossible everywhere. State 2 is a second root with only
/// the safe afterstate. `bad` replaces afterstate 1's distribution.
fn gamble(bad: Option<[f32; 3]>) -> TableChanceModel {
    TableChanceModel {
        actions: 2,
        outcomes: 3,
        // [K = 3, A]: state 0 (root), 1 (terminal sink), 2 (a root with the safe action only).
        after: vec![0, 1, 0, 0, 0, 0],
        reward: vec![0.5, 0.0, 0.0, 0.0, 0.5, 0.5],
        // [K_after = 2, C]
        chance: [
            vec![1.0, 0.0, 0.0],
            bad.map_or(vec![0.3, 0.7, 0.0], |b| b.to_vec()),
        ]
        .concat(),
        chance_logits: false,
        next: vec![1; 6],
        outcome_reward: vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0],
        discount: vec![0.0; 6],
        logits: vec![0.0; 6],
        value: vec![0.0; 3],
        after_value: vec![0.0; 2],
    }
}

fn plan(model: TableChanceModel, cfg: SearchConfig, roots: &[f32]) -> Results {
    let keys = (0..roots.len() as u64).collect();
    let mut p = Planner::for_stochastic(Box::new(model), cfg, keys, 1).unwrap();
    p.plan(roots).unwrap().clone()
}

#[test]
fn expectimax_values_the_gamble_exactly() {
    for select in [ChanceSelect::Lagging, ChanceSelect::Sample] {
        let chance = ChanceConfig {
            select,
            backup: ChanceBackup::Expectimax,
        };
        let r = plan(gamble(None), config(200, chance), &[0.0]);
        assert_eq!(
            r.actions, 2,
            "results over the A actions, not W = max(A, C)"
        );
        assert!(
            (r.q[0] - 0.5).abs() < 1e-6,
            "{select:?}: Q(safe) {}",
            r.q[0]
        );
        assert!(
            (r.q[1] - 0.6).abs() < 1e-6,
            "{select:?}: Q(gamble) {}",
            r.q[1]
        );
        assert_eq!(r.action[0], 1, "{select:?}: the gamble is worth more");
        assert_eq!(r.visits[0] + r.visits[1], 200);
    }
}

#[test]
fn the_lagging_rule_follows_the_probabilities_under_mean_backup() {
    let chance = ChanceConfig {
        select: ChanceSelect::Lagging,
        backup: ChanceBackup::Mean,
    };
    let mut p =
        Planner::for_stochastic(Box::new(gamble(None)), config(400, chance), vec![0], 1).unwrap();
    // Only the gamble: every simulation passes its chance node.
    let r = p.plan_legal(&[0.0], &[false, true]).unwrap();
    let n = r.visits[1] as f32;
    // Q(gamble) = 2 * (visits to the win) / n, and the rule keeps the win's share within one
    // visit of 0.3 (the chance node's first visit is its creation, worth V = 0).
    assert_eq!(n, 400.0);
    assert!(
        (r.q[1] - 0.6).abs() <= 2.0 * 2.0 / n,
        "Q(gamble) {} after {n} visits",
        r.q[1]
    );
}

/// A random two-decision stochastic MDP: root 0, M middle states, a terminal sink; A actions and
/// C outcomes with random probabilities (some zero) and rewards in [0, 1).
struct Layered {
    model: TableChanceModel,
    m: usize,
}

fn layered(seed: u64, m: usize, a: usize, c: usize) -> Layered {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next_u = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f32 / (1u64 << 53) as f32
    };
    let k = m + 2; // 0 root, 1..=m middle, m + 1 sink
    let sink = (m + 1) as u32;
    let (mut after, mut reward) = (vec![0u32; k * a], vec![0.0f32; k * a]);
    let ka = (m + 1) * a; // afterstates of the root and the middle states
    let mut chance = vec![0.0f32; ka * c];
    let mut next = vec![sink; ka * c];
    let mut outcome_reward = vec![0.0f32; ka * c];
    let mut discount = vec![0.0f32; ka * c];
    for s in 0..=m {
        for act in 0..a {
            let e = s * a + act;
            after[e] = e as u32;
            reward[e] = next_u() * 0.5;
            let row = &mut chance[e * c..(e + 1) * c];
            for p in row.iter_mut() {
                *p = if next_u() < 0.3 { 0.0 } else { next_u() + 0.05 };
            }
            if row.iter().all(|&p| p == 0.0) {
                row[0] = 1.0;
            }
            let sum: f32 = row.iter().sum();
            row.iter_mut().for_each(|p| *p /= sum);
            for o in 0..c {
                outcome_reward[e * c + o] = next_u();
                if s == 0 {
                    next[e * c + o] = 1 + (next_u() * m as f32) as u32 % m as u32;
                    discount[e * c + o] = 1.0;
                }
            }
        }
    }
    // The sink's actions lead to afterstate 0 (never reached: the sink is terminal).
    Layered {
        model: TableChanceModel {
            actions: a,
            outcomes: c,
            after,
            reward,
            chance,
            chance_logits: false,
            next,
            outcome_reward,
            discount,
            logits: vec![0.0; k * a],
            value: vec![0.0; k],
            after_value: vec![0.0; ka],
        },
        m,
    }
}

/// Expectimax by recursion over the tables: Q*(s, a) = r(s, a) + sum_o p(o) (r(o) + d(o) V*(s')).
fn expectimax_q(t: &TableChanceModel, s: usize, sink: usize) -> Vec<f64> {
    let (a, c) = (t.actions, t.outcomes);
    (0..a)
        .map(|act| {
            let e = s * a + act;
            let after = t.after[e] as usize;
            let mut q = t.reward[e] as f64;
            for o in 0..c {
                let k = after * c + o;
                let p = t.chance[k] as f64;
                if p == 0.0 {
                    continue;
                }
                let n = t.next[k] as usize;
                let v = if t.discount[k] == 0.0 || n == sink {
                    0.0
                } else {
                    expectimax_q(t, n, sink)
                        .into_iter()
                        .fold(f64::MIN, f64::max)
                };
                q += p * (t.outcome_reward[k] as f64 + t.discount[k] as f64 * v);
            }
            q
        })
        .collect()
}

/// With many simulations the best root Q approaches the expectimax value from below (the
/// decision nodes average what exploration tried), within 0.03 on returns of about 2, and the
/// action of the best Q is worth within 0.03 of the best: on 12 random MDPs.
#[test]
fn root_values_converge_to_expectimax() {
    let (a, c) = (3, 4);
    let mut worst = 0.0f64;
    for seed in 0..12 {
        let l = layered(seed, 5, a, c);
        let q_star = expectimax_q(&l.model, 0, l.m + 1);
        let v_star = q_star.iter().cloned().fold(f64::MIN, f64::max);
        let r = plan(
            l.model.clone(),
            config(6000, ChanceConfig::default()),
            &[0.0],
        );
        let best = r.q[..a].iter().cloned().fold(f32::MIN, f32::max) as f64;
        let argmax = (0..a).max_by(|&x, &y| r.q[x].total_cmp(&r.q[y])).unwrap();
        let chosen = q_star[argmax];
        worst = worst.max(v_star - best);
        assert!(
            (best - v_star).abs() < 0.03,
            "seed {seed}: best root Q {best} against V* {v_star} (Q* {q_star:?}, Q {:?})",
            &r.q[..a]
        );
        assert!(
            v_star - chosen < 0.03,
            "seed {seed}: the best Q is action {argmax}'s, worth {chosen}; V* {v_star}"
        );
    }
    eprintln!("largest V* - max Q over 12 MDPs: {worst:.4}");
}

#[test]
fn bad_outcome_distributions_are_refused_and_the_planner_goes_on() {
    for (bad, says) in [
        ([0.5, 0.6, 0.0], "sum to"),
        ([1.2, -0.2, 0.0], "probability -0.2"),
        ([f32::NAN, 1.0, 0.0], "NaN"),
    ] {
        let mut p = Planner::for_stochastic(
            Box::new(gamble(Some(bad))),
            config(50, ChanceConfig::default()),
            vec![0],
            1,
        )
        .unwrap();
        let err = p.plan(&[0.0]).expect_err("a bad distribution").to_string();
        assert!(err.contains(says) && err.contains("tree 0"), "{err}");
        // A root whose actions reach only the good afterstate plans as before.
        let r = p.plan(&[2.0]).unwrap();
        assert!((r.q[0] - 0.5).abs() < 1e-6, "{:?}", r.q);
    }
}

#[test]
fn root_masks_cover_the_decision_actions_only() {
    let mut p = Planner::for_stochastic(
        Box::new(gamble(None)),
        config(100, ChanceConfig::default()),
        vec![0],
        1,
    )
    .unwrap();
    let r = p.plan_legal(&[0.0], &[true, false]).unwrap();
    assert_eq!((r.action[0], r.visits[1]), (0, 0), "the gamble is masked");
    let err = p
        .plan_legal(&[0.0], &[true, false, true])
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("[B, A] = [1, 2]"), "{err}");
}

#[derive(serde::Deserialize)]
struct MctxCase {
    simulations: u32,
    table: TableChanceModel,
    roots: Vec<u32>,
    visits: Vec<Vec<u32>>,
}

/// grove against mctx's `stochastic_muzero_policy` on hashed stochastic MDPs
/// (`scripts/mctx-check.py` writes them into `stochastic/` of tests/data/mctx, or of the folder
/// `GROVE_MCTX_CASES` names, as CI regenerates them): the `muzero` preset with mctx's chance
/// rule and mean backup, root visit for root visit. As in tests/mctx.rs, near-ties that mctx's
/// 1e-7 tie-break noise decides may split a root differently: at most 2% of the roots.
#[test]
fn matches_mctx_stochastic_muzero_policy() {
    let dir = std::env::var_os("GROVE_MCTX_CASES")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/mctx")
        })
        .join("stochastic");
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    assert!(
        paths.len() >= 3,
        "the stochastic mctx cases are missing in {}",
        dir.display()
    );
    let (mut bad, mut roots) = (Vec::new(), 0);
    for path in paths {
        let case: MctxCase = serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        case.table.validate().unwrap();
        let chance = ChanceConfig {
            select: ChanceSelect::Lagging,
            backup: ChanceBackup::Mean,
        };
        let cfg = SearchConfig {
            max_depth: 2 * case.simulations + 2,
            tree_reuse: false,
            ..config(case.simulations, chance)
        };
        let states: Vec<f32> = case.roots.iter().map(|&r| r as f32).collect();
        let r = plan(case.table.clone(), cfg, &states);
        let a = r.actions;
        for (t, want) in case.visits.iter().enumerate() {
            let got = &r.visits[t * a..(t + 1) * a];
            if got != want.as_slice() {
                bad.push(format!(
                    "{} root {t}: grove {got:?}, mctx {want:?}",
                    path.display()
                ));
            }
        }
        roots += case.roots.len();
    }
    for line in &bad {
        eprintln!("{line}");
    }
    eprintln!(
        "stochastic muzero: {} of {roots} roots differ from mctx",
        bad.len()
    );
    assert!(
        bad.len() <= roots / 50,
        "{} of {roots} roots differ",
        bad.len()
    );
}

/// Tree reuse under the outcome that happened: the grandchild (action, then outcome) becomes the
/// root with its statistics; an outcome the tree never expanded starts afresh from the given
/// state; bad paths are refused by name.
#[test]
fn advance_model_keeps_the_subtree_under_the_outcome() {
    let l = layered(3, 5, 3, 4);
    let cfg = SearchConfig {
        tree_reuse: true,
        ..config(400, ChanceConfig::default())
    };
    let mut p = Planner::for_stochastic(Box::new(l.model.clone()), cfg, vec![0, 1], 1).unwrap();
    let r = p.plan(&[0.0, 0.0]).unwrap().clone();
    let tree = p.tree().unwrap();
    let (n, w) = (tree.nodes, tree.actions);
    // Tree 0: the most visited outcome under its action; tree 1: an impossible outcome.
    let a0 = r.action[0] as usize;
    let chance = tree.children_index[a0] as usize;
    let o0 = (0..w)
        .max_by_key(|&o| tree.children_visits[chance * w + o])
        .unwrap();
    let grandchild = tree.children_index[chance * w + o0] as usize;
    let carried = tree.node_visits[grandchild];
    let state = tree.embeddings[grandchild];
    let a1 = r.action[1] as usize;
    let chance1 = tree.children_index[n * w + a1] as usize;
    let impossible = (0..4)
        .find(|&o| tree.children_prior[(n + chance1) * w + o] == 0.0)
        .map(|o| o as u32);
    let o1 = impossible.unwrap_or(0);
    let kept = p
        .advance_model(
            &[a0 as u32, a1 as u32],
            Some(&[o0 as u32, o1]),
            &[state, 3.0],
        )
        .unwrap();
    assert!(kept[0], "the outcome's subtree is kept");
    if impossible.is_some() {
        assert!(!kept[1], "an impossible outcome has no subtree");
    }
    let after = p.tree().unwrap();
    assert_eq!(after.node_visits[0], carried, "the kept root's visits");
    assert_eq!(after.embeddings[0], state);
    if !kept[1] {
        assert_eq!(
            after.embeddings[after.nodes], 3.0,
            "a fresh root from the given state"
        );
    }
    let r2 = p.search().unwrap();
    let visits: u32 = r2.visits[..3].iter().sum();
    assert_eq!(
        visits + 1,
        carried as u32 + 400,
        "carried visits plus this search's"
    );
    for (outcomes, says) in [
        (None, "give advance_model the outcome"),
        (Some(&[9u32, 0][..]), "outcome 9 for tree 0 is out of range"),
    ] {
        let err = p
            .advance_model(&[0, 0], outcomes, &[0.0, 0.0])
            .err()
            .unwrap();
        assert!(err.to_string().contains(says), "{err}");
    }
}

/// 2048 with chance nodes and with sampled spawns: every game is played to its end, the same start
/// boards meet both planners, a game's record is the same when played again, and the chance
/// search never picks a move that does not change the board (`play` refuses one).
#[test]
fn game2048_plays_to_the_end_with_either_search() {
    use grove::env::game2048::{self, Game2048};
    use grove::eval::UniformEvaluator;
    use grove::model::{ChanceEnvModel, SampledChanceModel};
    let env = std::sync::Arc::new(Game2048);
    let cfg = SearchConfig {
        tree_reuse: false,
        ..config(8, ChanceConfig::default())
    };
    let keys: Vec<u64> = (0..6).collect();
    let chance = || {
        Planner::for_stochastic(
            Box::new(ChanceEnvModel::new(env.clone(), Box::new(UniformEvaluator))),
            cfg.clone(),
            keys.clone(),
            1,
        )
        .unwrap()
    };
    let play = |planner: &mut Planner| {
        let b = planner.trees();
        game2048::play(
            b,
            |roots| Ok(planner.plan(roots)?.action.clone()),
            7,
            5000,
            |_, _| {},
        )
        .unwrap()
    };
    let a = play(&mut chance());
    let again = play(&mut chance());
    assert_eq!(a, again, "a seeded game is the same game");
    let mut sampled = Planner::for_model(
        Box::new(SampledChanceModel::new(
            env.clone(),
            Box::new(UniformEvaluator),
        )),
        cfg.clone(),
        keys.clone(),
        1,
    )
    .unwrap();
    let b = play(&mut sampled);
    for r in a.iter().chain(&b) {
        assert!(r.over && r.moves > 20 && r.score > 0.0, "{r:?}");
        assert!(r.max_tile >= 64, "{r:?}");
    }
}

/// Stochastic MuZero's five networks search as a stochastic model: every chance node's outcome
/// distribution is the softmax of psi's chance logits at its afterstate (computed here through
/// the model's own calls), the visits add up, and save/load carries the networks over.
#[test]
fn stochastic_muzero_model_searches_with_its_chance_head() {
    use grove::model::StochasticModel;
    use grove::model::stochastic_muzero::{StochasticMuZeroModel, StochasticMuZeroShape};
    let shape = StochasticMuZeroShape {
        obs: 4,
        embedding: 8,
        hidden: 16,
        actions: 3,
        outcomes: 5,
        discount: 0.99,
    };
    let model = StochasticMuZeroModel::new(shape, 7).unwrap();
    let obs: Vec<f32> = (0..8).map(|k| (k as f32 * 0.37).sin()).collect();
    let roots = model.represent(&obs).unwrap();
    let cfg = config(64, ChanceConfig::default());
    let mut p = Planner::for_stochastic(Box::new(model), cfg, vec![0, 1], 1).unwrap();
    let r = p.plan(&roots).unwrap().clone();
    assert_eq!(r.visits[..3].iter().sum::<u32>(), 64);
    assert!(r.q.iter().all(|q| q.is_finite()));
    let tree = p.tree().unwrap();
    let (n, w, e) = (tree.nodes, tree.actions, shape.embedding);
    let mut twin = StochasticMuZeroModel::new(shape, 7).unwrap();
    for t in 0..2 {
        for a in 0..3 {
            let c = tree.children_index[t * n * w + a];
            if c < 0 {
                continue;
            }
            let c = c as usize;
            let (mut after, mut reward, mut sigma, mut value) =
                (vec![0.0; e], vec![0.0], vec![0.0; 5], vec![0.0]);
            twin.afterstate(
                &roots[t * e..(t + 1) * e],
                &[a as u32],
                &[0],
                grove::model::AfterOut {
                    afterstates: &mut after,
                    rewards: &mut reward,
                    chance: &mut sigma,
                    values: &mut value,
                },
            )
            .unwrap();
            let max = sigma.iter().cloned().fold(f32::MIN, f32::max);
            let sum: f32 = sigma.iter().map(|x| (x - max).exp()).sum();
            for (o, &x) in sigma.iter().enumerate() {
                let want = (x - max).exp() / sum;
                let got = tree.children_prior[(t * n + c) * w + o];
                assert!(
                    (got - want).abs() < 1e-5,
                    "tree {t} action {a} outcome {o}: {got} vs {want}"
                );
            }
            assert_eq!(
                &tree.embeddings[(t * n + c) * e..(t * n + c + 1) * e],
                &after[..]
            );
        }
    }
    let dir = std::env::temp_dir().join(format!("grove-smz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("smz.safetensors");
    twin.save(&path).unwrap();
    let other = StochasticMuZeroModel::new(shape, 99).unwrap();
    assert_ne!(other.represent(&obs).unwrap(), roots);
    other.load(&path).unwrap();
    assert_eq!(other.represent(&obs).unwrap(), roots, "loaded networks");
    std::fs::remove_dir_all(&dir).ok();
}

/// The other tree policies over chance nodes: Gumbel at the root (its Sequential Halving over the
/// decision actions only, the W - A padding edges never considered) picks the gamble, and
/// adaptive n_MCTS (4-1) adds simulations by the root returns' variance, on the CPU as on any
/// decision problem.
#[test]
fn gumbel_and_adaptive_simulations_run_over_chance_nodes() {
    use grove::search::{Baseline, Formula};
    let gumbel = SearchConfig {
        formula: Formula::Gumbel,
        simulations: Simulations::Fixed { n: 64 },
        gamma: 1.0,
        root_noise: None,
        ..SearchConfig::preset("gumbel").unwrap()
    };
    let r = plan(gamble(None), gumbel, &[0.0]);
    assert_eq!(r.action[0], 1, "Gumbel picks the gamble: {:?}", r.q);
    assert!(
        (r.q[1] - 0.6).abs() < 1e-6 && (r.q[0] - 0.5).abs() < 1e-6,
        "{:?}",
        r.q
    );
    assert_eq!(r.policy.len(), 2);
    let adaptive = SearchConfig {
        simulations: Simulations::Adaptive {
            n_base: 16,
            n_min: 8,
            n_max: 64,
            baseline: Baseline::AllHistory,
        },
        ..config(16, ChanceConfig::default())
    };
    let mut p = Planner::for_stochastic(Box::new(gamble(None)), adaptive, vec![0], 1).unwrap();
    // The safe root first: every return is 0.5, variance 0. Then the gamble's returns vary, the
    // all-history baseline is half their variance, and (4-1) grants n_min * 2 more.
    let r = p.plan(&[2.0]).unwrap();
    assert_eq!((r.variance[0], r.n_adt[0]), (0.0, 0));
    let r = p.plan(&[0.0]).unwrap();
    assert!(r.variance[0] > 0.0, "the gamble's returns vary");
    assert!(
        (r.variance_ratio[0] - 2.0).abs() < 1e-5,
        "{}",
        r.variance_ratio[0]
    );
    assert_eq!((r.n_adt[0], r.simulations[0]), (16, 32));
}

/// Stochastic MuZero learns a coin flip from its outcomes: from the start, action 0 flips a coin
/// (heads, p = 0.3, pays 1; tails pays 0), action 1 pays 0.5 for sure. After training on sampled
/// one-step unrolls, the encoder gives heads and tails codes of their own, the chance head puts
/// about 0.3 and 0.7 on them, the dynamics predicts each code's reward, and a search over the
/// learned model prefers the sure 0.5 to the coin's 0.3.
#[test]
fn stochastic_muzero_learns_a_coin_flip() {
    use grove::model::stochastic_muzero::{
        ChanceUnroll, StochasticMuZeroModel, StochasticMuZeroShape, StochasticMuZeroTrainer,
    };
    let shape = StochasticMuZeroShape {
        obs: 4,
        embedding: 8,
        hidden: 32,
        actions: 2,
        outcomes: 4,
        discount: 0.0,
    };
    let model = StochasticMuZeroModel::new(shape, 3).unwrap();
    // No commitment: with beta 0.02 to 0.25 both outcomes' observations kept the code they started
    // with (the same one) and the codes collapsed; the straight-through reward gradient alone
    // separates them.
    let mut trainer = StochasticMuZeroTrainer::new(&model, 1e-2, 0.0).unwrap();
    let (start, heads, tails, safe) = (
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    );
    let mut x = 12345u64;
    let mut uniform = move || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 40) as f32 / (1u64 << 24) as f32
    };
    let m = 64;
    let mut last = Default::default();
    for _ in 0..600 {
        let mut batch = ChanceUnroll {
            steps: 1,
            ..Default::default()
        };
        for _ in 0..m {
            let a = (uniform() < 0.5) as u32;
            let (next, r): ([f32; 4], f32) = if a == 1 {
                (safe, 0.5)
            } else if uniform() < 0.3 {
                (heads, 1.0)
            } else {
                (tails, 0.0)
            };
            batch.obs.extend(start.iter().chain(&next));
            batch.actions.push(a);
            batch.rewards.push(r);
            batch.values.extend([0.0, 0.0]);
            batch.policies.extend([0.5; 4]);
        }
        last = trainer.step(&model, &batch).unwrap();
    }
    eprintln!("last loss {last:?}");
    let codes = model.encode(&[heads, tails].concat()).unwrap();
    let argmax = |p: &[f32]| (0..4).max_by(|&i, &j| p[i].total_cmp(&p[j])).unwrap();
    let (ch, ct) = (argmax(&codes[..4]), argmax(&codes[4..]));
    assert_ne!(ch, ct, "heads and tails get codes of their own: {codes:?}");
    let root = model.represent(&start).unwrap();
    let cfg = SearchConfig {
        tree_reuse: false,
        ..config(400, ChanceConfig::default())
    };
    let mut p = Planner::for_stochastic(Box::new(model), cfg, vec![0], 1).unwrap();
    let r = p.plan(&root).unwrap().clone();
    let tree = p.tree().unwrap();
    let w = tree.actions;
    let chance = tree.children_index[0] as usize;
    let (ph, pt) = (
        tree.children_prior[chance * w + ch],
        tree.children_prior[chance * w + ct],
    );
    assert!(
        (ph - 0.3).abs() < 0.1 && (pt - 0.7).abs() < 0.1,
        "chance head: heads {ph}, tails {pt}"
    );
    let reward = |code: usize| tree.children_rewards[chance * w + code];
    assert!(
        (reward(ch) - 1.0).abs() < 0.15 && reward(ct).abs() < 0.15,
        "rewards {} {}",
        reward(ch),
        reward(ct)
    );
    assert_eq!(r.action[0], 1, "the sure 0.5 over the coin: Q {:?}", r.q);
    assert!(
        (r.q[0] - 0.3).abs() < 0.1 && (r.q[1] - 0.5).abs() < 0.1,
        "{:?}",
        r.q
    );
}

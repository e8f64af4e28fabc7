//! The Gumbel tree policy through the planner: Sequential Halving, completed Q and the improved
//! policy by hand on small MDPs with the noise off, policy improvement over random bandits, and
//! determinism. (`search::gumbel`'s unit tests check the formulas alone; tests/gpu.rs checks the
//! GPU executor against the CPU.)

mod common;

use common::TableEnv;
use grove::eval::{Evaluator, Inputs, Leaves};
use grove::search::{Formula, GumbelParams, SearchConfig, Simulations};
use grove::{BatchEnv, Planner};
use proptest::prelude::*;
use std::sync::Arc;

/// Fixed priors for every state and V = `value`.
struct FixedPrior {
    prior: Vec<f32>,
    value: f32,
}

impl Evaluator for FixedPrior {
    fn name(&self) -> &str {
        "fixed-prior"
    }

    fn inputs(&self) -> Inputs {
        Inputs {
            states: false,
            obs: false,
        }
    }

    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> grove::Result<()> {
        for row in priors.chunks_exact_mut(self.prior.len()) {
            row.copy_from_slice(&self.prior);
        }
        values.fill(self.value);
        debug_assert_eq!(values.len(), leaves.len());
        Ok(())
    }
}

fn gumbel(n: u32, noise_scale: f32) -> SearchConfig {
    SearchConfig {
        simulations: Simulations::Fixed { n },
        gumbel: GumbelParams {
            noise_scale,
            ..GumbelParams::default()
        },
        tree_reuse: false,
        ..SearchConfig::preset("gumbel").unwrap()
    }
}

/// A one-step bandit: root action a pays `rewards[a]` and ends the episode, so one visit gives
/// Q(root, a) exactly.
fn bandit(rewards: &[f32]) -> TableEnv {
    let r = rewards.to_vec();
    TableEnv::full_tree(r.len(), 1, move |_, a| r[a])
}

fn planner(env: TableEnv, prior: Vec<f32>, cfg: SearchConfig, trees: usize) -> Planner {
    let env: Arc<dyn BatchEnv> = Arc::new(env);
    let keys: Vec<u64> = (0..trees as u64).collect();
    let mut p = Planner::with_keys(
        env,
        Box::new(FixedPrior { prior, value: 0.0 }),
        cfg,
        keys,
        1,
    )
    .unwrap();
    p.set_roots(&vec![0.0; trees]).unwrap();
    p
}

/// Three arms, uniform priors, no noise, n = 6 (m = 3, ceil log2 3 = 2). By hand: round 1 gives
/// each arm max(1, 6 / 6) = 1 visit in index order (equal scores, lowest first); round 2 keeps
/// k = 2 arms, one visit each to the two best by sigma (1, then 2); the last simulation goes to
/// the best of the arms with 2 visits. Visits (1, 3, 2); the action is arm 1.
#[test]
fn sequential_halving_on_a_bandit_by_hand() {
    let rewards = [0.2f32, 1.0, 0.5];
    let mut p = planner(bandit(&rewards), vec![1.0 / 3.0; 3], gumbel(6, 0.0), 1);
    let r = p.search().unwrap().clone();
    assert_eq!(r.visits, [1, 3, 2]);
    assert_eq!(r.action, [1]);
    // Completed Q: every arm visited, so Q itself; sigma = (50 + 3) (q - 0.2) / 0.8.
    assert_eq!(r.q, rewards);
    // The improved policy: softmax(ln(1/3) + sigma), the 1/3 cancelling.
    let sigma: Vec<f64> = rewards
        .iter()
        .map(|&q| 53.0 * (q as f64 - 0.2) / 0.8)
        .collect();
    let z: f64 = sigma.iter().map(|l| (l - 53.0).exp()).sum();
    for (k, s) in sigma.iter().enumerate() {
        assert!((r.q_norm[k] as f64 - s).abs() < 1e-4, "{:?}", r.q_norm);
        let want = (s - 53.0).exp() / z;
        assert!((r.policy[k] as f64 - want).abs() < 1e-6, "{:?}", r.policy);
    }
    assert_eq!(r.simulations, [6]);
}

/// Below the root the deterministic rule of eq. 14 by hand. With m = 1 the root sends every
/// simulation down one action to node 1, whose two actions pay 0 and 1 and end the episode;
/// priors (0.6, 0.4) everywhere. Node 1 then follows argmax pi'(a) - n(a) / (1 + sum n).
#[test]
fn interior_selection_by_hand() {
    // Root: one action (reward 0) into node 1; node 1: two actions paying 0 and 1, then terminal.
    let env = TableEnv {
        next: vec![vec![1, 1], vec![2, 3], vec![2, 2], vec![3, 3]],
        reward: vec![vec![0.0, 0.0], vec![0.0, 1.0], vec![0.0; 2], vec![0.0; 2]],
        terminal: vec![false, false, true, true],
        actions: 2,
    };
    // m = 1: considered_visit(1, n, i) = i, so only the action with every earlier visit competes.
    let cfg = SearchConfig {
        gumbel: GumbelParams {
            max_considered: 1,
            noise_scale: 0.0,
            ..GumbelParams::default()
        },
        ..gumbel(5, 0.0)
    };
    let mut p = planner(env, vec![0.6, 0.4], cfg, 1);
    let r = p.search().unwrap().clone();
    // m = 1: the root sends all 5 simulations to action 0 (prior 0.6 > 0.4, both score
    // ln pi + sigma(v_mix) = ln pi before any visit; then action 0's Q decides, and it stays).
    assert_eq!(r.visits, [5, 0]);
    let f = p.forest().unwrap();
    let node = f.child()[0] as usize; // tree 0: node index = global index
    let below = [f.edge_visits()[node * 2], f.edge_visits()[node * 2 + 1]];
    // By hand. Visit 1 enters node 1 fresh (its own visit). Visit 2 at node 1 (sum n = 0): all
    // completed values equal (v_mix = V = 0), pi' = pi, scores 0.6, 0.4: action 0 (Q = 0).
    // Visit 3 (n = (1, 0)): v_mix = (0 + 1 * 0) / 2 = 0, so both completed values are 0: pi' = pi;
    // scores 0.6 - 1/2 = 0.1, 0.4 - 0 = 0.4: action 1 (Q = 1). Visit 4 (n = (1, 1)): Q = (0, 1),
    // sigma = (51 (0), 51 (1)), pi' ~ (0.6, 0.4 e^51) ~ (0, 1); scores 0 - 1/3, 1 - 1/3: action 1.
    // Visit 5 (n = (1, 2)): sigma = 52 (0, 1): 0 - 1/4 against ~1 - 2/4: action 1.
    assert_eq!(below, [1, 3]);
}

/// The planner's Gumbel search on either thread count and batch gives the same results (the noise
/// comes from each tree's key), and runs are repeatable.
#[test]
fn gumbel_search_is_deterministic_and_batch_independent() {
    let env: Arc<dyn BatchEnv> = Arc::from(grove::env::make("acrobot").unwrap());
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 24 },
        seed: 9,
        ..SearchConfig::preset("gumbel").unwrap()
    };
    let run = |keys: Vec<u64>, threads: usize| {
        let b = keys.len();
        let mut p = Planner::with_keys(
            env.clone(),
            Box::new(grove::eval::UniformEvaluator),
            cfg.clone(),
            keys,
            threads,
        )
        .unwrap();
        let mut roots = vec![0.0; b * env.state_size()];
        env.reset(4, &mut roots).unwrap();
        p.set_roots(&roots).unwrap();
        let mut out = vec![];
        for _ in 0..3 {
            let r = p.search().unwrap().clone();
            out.push(r.clone());
            p.advance(&r.action).unwrap();
        }
        out
    };
    let a = env.num_actions();
    let big = run((0..40).collect(), 2);
    let again = run((0..40).collect(), 1);
    let one = run(vec![17], 1);
    for d in 0..3 {
        assert_eq!(big[d].visits, again[d].visits);
        assert_eq!(big[d].policy, again[d].policy);
        assert_eq!(big[d].visits[17 * a..18 * a], one[d].visits[..]);
        assert_eq!(big[d].action[17], one[d].action[0]);
    }
    // Different noise across trees: not every tree searches alike.
    let distinct: std::collections::HashSet<Vec<u32>> = (0..40)
        .map(|t| big[0].visits[t * a..(t + 1) * a].to_vec())
        .collect();
    assert!(distinct.len() > 1);
}

#[test]
fn gumbel_settings_are_validated() {
    let bad = |f: &dyn Fn(&mut SearchConfig)| {
        let mut cfg = SearchConfig::preset("gumbel").unwrap();
        f(&mut cfg);
        cfg.validate().unwrap_err().to_string()
    };
    assert!(bad(&|c| c.gumbel.max_considered = 0).contains("max_considered"));
    assert!(bad(&|c| c.gumbel.c_scale = 0.0).contains("c_scale"));
    assert!(bad(&|c| c.gumbel.noise_scale = f32::NAN).contains("noise_scale"));
    assert!(
        bad(&|c| c.root_noise = Some(grove::search::RootNoise {
            alpha: 0.3,
            fraction: 0.25
        }))
        .contains("root_noise")
    );
    assert!(
        bad(&|c| c.temperature = grove::search::Temperature::Fixed { tau: 2.0 })
            .contains("temperature")
    );
    let cfg: SearchConfig =
        toml::from_str("formula = \"gumbel\"\n[gumbel]\nmax_considered = 4\nc_visit = 10.0\n")
            .unwrap();
    assert_eq!(cfg.formula, Formula::Gumbel);
    assert_eq!(cfg.gumbel.max_considered, 4);
    assert_eq!(cfg.gumbel.c_scale, 1.0);
    cfg.validate().unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(
        std::env::var("GROVE_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(24)
    ))]

    /// Policy improvement (the paper's Theorem 1) on random deterministic bandits: over the
    /// Gumbel noise of 1024 trees, the mean true Q of the chosen action is at least the prior's
    /// expected Q, E_pi[q], less 4 standard errors; and for every tree the improved policy's
    /// expected completed Q is at least the prior's.
    #[test]
    fn gumbel_improves_on_the_prior(
        rewards in prop::collection::vec(-1.0f32..1.0, 2..9),
        weights in prop::collection::vec(0.05f32..1.0, 9),
        n in prop_oneof![Just(2u32), Just(3), Just(4), Just(8), Just(16)],
        seed in any::<u64>(),
    ) {
        let a = rewards.len();
        let total: f32 = weights[..a].iter().sum();
        let prior: Vec<f32> = weights[..a].iter().map(|w| w / total).collect();
        let b = 1024;
        let cfg = SearchConfig { seed, ..gumbel(n, 1.0) };
        let mut p = planner(bandit(&rewards), prior.clone(), cfg, b);
        let r = p.search().unwrap().clone();
        let chosen: Vec<f64> = r.action.iter().map(|&x| rewards[x as usize] as f64).collect();
        let mean = chosen.iter().sum::<f64>() / b as f64;
        let sd = (chosen.iter().map(|q| (q - mean).powi(2)).sum::<f64>() / (b - 1) as f64).sqrt();
        let baseline: f64 = (0..a).map(|k| prior[k] as f64 * rewards[k] as f64).sum();
        prop_assert!(
            mean >= baseline - 4.0 * sd / (b as f64).sqrt() - 1e-9,
            "E[q(chosen)] = {mean} below E_pi[q] = {baseline} (sd {sd})"
        );
        for t in 0..b {
            let row = t * a..(t + 1) * a;
            let (pi, q) = (&r.policy[row.clone()], &r.q[row]);
            let improved: f64 = (0..a).map(|k| pi[k] as f64 * q[k] as f64).sum();
            let before: f64 = (0..a).map(|k| prior[k] as f64 * q[k] as f64).sum();
            prop_assert!(improved >= before - 1e-5, "tree {t}: {improved} < {before}");
        }
    }
}

//! The search trees as mctx's arrays (`grove::tree::TreeArrays`) against the search's own
//! results and mctx's identities: root visits n + 1, Q(s, a) = r + d V(child), the root's value
//! the mean of its returns, masks as `root_invalid_actions`.

use grove::model::TableModel;
use grove::search::{SearchConfig, Simulations};
use grove::{Planner, env};

/// A hashed 6-state, 3-action two-player table (discount -1 on the moves that go on).
fn table() -> TableModel {
    let (n_states, a) = (6usize, 3usize);
    let h = |i: usize, k: u64| grove::rng::mix64(i as u64 * 7919 + k);
    TableModel {
        actions: a as u32 as usize,
        next: (0..n_states * a)
            .map(|i| (h(i, 1) % n_states as u64) as u32)
            .collect(),
        reward: (0..n_states * a)
            .map(|i| (h(i, 2) % 100) as f32 / 100.0 - 0.5)
            .collect(),
        discount: (0..n_states * a)
            .map(|i| if h(i, 3) % 5 == 0 { 0.0 } else { -1.0 })
            .collect(),
        logits: (0..n_states * a)
            .map(|i| (h(i, 4) % 100) as f32 / 50.0)
            .collect(),
        value: (0..n_states)
            .map(|i| (h(i, 5) % 100) as f32 / 100.0 - 0.5)
            .collect(),
        legal: vec![],
    }
}

#[test]
fn tree_arrays_hold_the_search_in_mctx_layout() {
    let n = 40;
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n },
        root_noise: None,
        tree_reuse: false,
        gamma: 1.0,
        ..SearchConfig::preset("muzero").unwrap()
    };
    let b = 4;
    let mut p = Planner::for_model(Box::new(table()), cfg, (0..b as u64).collect(), 1).unwrap();
    let legal = [
        true, true, true, false, true, true, true, true, false, true, true, true,
    ];
    let r = p.plan_legal(&[0.0, 1.0, 2.0, 3.0], &legal).unwrap().clone();
    let t = p.tree().unwrap();
    let (nn, a) = (t.nodes, t.actions);
    assert_eq!((t.trees, a, t.state_size), (b, 3, 1));
    assert!(nn > 1 && nn <= n as usize + 1);
    for tree in 0..b {
        let root = tree * nn;
        assert_eq!(t.node_visits[root], n as i32 + 1, "root visits n + 1");
        assert_eq!(t.parents[root], -1);
        assert_eq!(t.action_from_parent[root], -1);
        let visits: i32 = t.children_visits[root * a..(root + 1) * a].iter().sum();
        assert_eq!(visits, n as i32);
        for k in 0..a {
            assert_eq!(
                t.children_visits[root * a + k] as u32,
                r.visits[tree * a + k]
            );
            assert_eq!(t.root_invalid_actions[tree * a + k], !legal[tree * a + k]);
        }
        assert!((t.node_values[root] - r.root_value[tree]).abs() < 1e-5);
        // Every expanded edge: its child points back, and Q = r + d V(child) (mctx's qvalues).
        for node in 0..nn {
            let g = tree * nn + node;
            if t.node_visits[g] == 0 {
                assert_eq!(t.parents[g], -1, "padding past the tree's last node");
                continue;
            }
            for k in 0..a {
                let c = t.children_index[g * a + k];
                if c < 0 {
                    continue;
                }
                let gc = tree * nn + c as usize;
                assert_eq!(t.parents[gc], node as i32);
                assert_eq!(t.action_from_parent[gc], k as i32);
                let q = t.children_rewards[g * a + k]
                    + t.children_discounts[g * a + k] * t.children_values[g * a + k];
                assert!(
                    (q - t.children_q[g * a + k]).abs() < 1e-5,
                    "tree {tree} node {node} action {k}: r + d V = {q}, Q = {}",
                    t.children_q[g * a + k]
                );
            }
            let p: f32 = t.children_prior[g * a..(g + 1) * a].iter().sum();
            // Expanded nodes have priors that sum to 1; terminal ones (never evaluated) none.
            let terminal = node > 0 && {
                let parent = tree * nn + t.parents[g] as usize;
                t.children_discounts[parent * a + t.action_from_parent[g] as usize] == 0.0
            };
            let want = if terminal { 0.0 } else { 1.0 };
            assert!(
                (p - want).abs() < 1e-5,
                "tree {tree} node {node}: priors sum to {p}"
            );
        }
    }
    let json = t.to_json().unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["node_visits"].as_array().unwrap().len(), b * nn);
}

/// An environment's trees export too (the state as the embedding).
#[test]
fn an_environment_search_exports_its_states() {
    let env: std::sync::Arc<dyn grove::BatchEnv> =
        std::sync::Arc::from(env::make("cartpole").unwrap());
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 8 },
        ..SearchConfig::preset("grove").unwrap()
    };
    let mut p = Planner::new(env, Box::new(grove::eval::UniformEvaluator), cfg, 2).unwrap();
    let roots = [0.01, 0.02, 0.03, 0.04, -0.01, -0.02, -0.03, -0.04];
    p.plan(&roots).unwrap();
    let t = p.tree().unwrap();
    assert_eq!(&t.embeddings[..4], &roots[..4]);
    assert_eq!(&t.embeddings[t.nodes * 4..t.nodes * 4 + 4], &roots[4..]);
}

/// `grove tree`'s library call: one search of fresh roots, written as JSON.
#[test]
fn grove_tree_writes_one_search_as_json() {
    let spec = grove::eval::EvaluatorSpec::new(grove::eval::EvaluatorKind::Uniform);
    let t = grove::planner::search_env("acrobot", "gumbel", 16, &spec, 3, 5).unwrap();
    assert_eq!((t.trees, t.actions, t.state_size), (3, 3, 4));
    for tree in 0..3 {
        assert_eq!(t.node_visits[tree * t.nodes], 17);
    }
    let v: serde_json::Value = serde_json::from_str(&t.to_json().unwrap()).unwrap();
    assert_eq!(
        v["children_visits"].as_array().unwrap().len(),
        3 * t.nodes * 3
    );
    let e = grove::planner::search_env("nope", "grove", 8, &spec, 1, 0).unwrap_err();
    assert!(e.to_string().contains("valid names"), "{e}");
}

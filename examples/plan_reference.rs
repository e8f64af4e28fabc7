//! Plans the roots a JSON request on stdin names with `grove::Planner` and prints every decision's
//! results as JSON: the Rust side that the Python bindings' tests (`python/tests/test_planner.py`)
//! compare `grove.Planner` against, bit for bit.
//!
//! `cargo run --release --example plan_reference < request.json`, with a request such as
//!
//! ```json
//! {"env": "cartpole", "preset": "thesis", "simulations": 32, "evaluator": "mlp", "hidden": 32,
//!  "net_seed": 3, "rollout_depth": 20, "keys": [0, 1], "roots": [[0.01, 0, 0, 0], [0, 0, 0.02, 0]],
//!  "decisions": 3}
//! ```
//!
//! Each decision is one search (the first from the roots, the next from the reused subtrees)
//! followed by `advance` with the chosen actions.

use grove::eval::{EvaluatorKind, EvaluatorSpec};
use grove::search::{SearchConfig, Simulations};
use grove::{BatchEnv, Planner, env};
use serde::Deserialize;
use serde_json::json;
use std::io::Read;
use std::sync::Arc;

#[derive(Deserialize)]
struct Request {
    env: String,
    preset: String,
    simulations: u32,
    evaluator: String,
    #[serde(default)]
    hidden: usize,
    #[serde(default)]
    net_seed: u64,
    #[serde(default)]
    rollout_depth: usize,
    keys: Vec<u64>,
    roots: Vec<Vec<f32>>,
    decisions: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text)?;
    let req: Request = serde_json::from_str(&text)?;
    let env: Arc<dyn BatchEnv> = Arc::from(env::make(&req.env)?);
    let config = SearchConfig {
        simulations: Simulations::Fixed { n: req.simulations },
        ..SearchConfig::preset(&req.preset)?
    };
    let spec = EvaluatorSpec {
        kind: req.evaluator.parse()?,
        hidden: Some(req.hidden),
        net_seed: req.net_seed,
        rollout_depth: req.rollout_depth,
        ..EvaluatorSpec::new(EvaluatorKind::Uniform)
    };
    let evaluator = spec.build(&env, config.gamma, config.seed)?;
    let mut planner = Planner::with_keys(env.clone(), evaluator, config, req.keys, 0)?;
    let roots: Vec<f32> = req.roots.concat();
    planner.set_roots(&roots)?;
    let (b, a, s) = (planner.trees(), env.num_actions(), env.state_size());
    let rows = |v: &[f32], w: usize| v.chunks(w).map(<[f32]>::to_vec).collect::<Vec<_>>();
    let mut decisions = Vec::with_capacity(req.decisions);
    for _ in 0..req.decisions {
        let r = planner.search()?.clone();
        let step = planner.advance(&r.action)?;
        decisions.push(json!({
            "action": r.action,
            "visits": r.visits.chunks(a).map(<[u32]>::to_vec).collect::<Vec<_>>(),
            "policy": rows(&r.policy, a),
            "q": rows(&r.q, a),
            "prior": rows(&r.prior, a),
            "root_value": r.root_value,
            "simulations": r.simulations,
            "next_states": rows(&step.next_states, s),
            "rewards": step.rewards,
            "terminated": step.terminated,
            "reused": step.reused,
        }));
    }
    println!("{}", json!({"trees": b, "decisions": decisions}));
    Ok(())
}

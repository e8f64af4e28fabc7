//! Each search phase on its own, on one thread, so a regression shows where it happened
//! (`cargo bench --bench phases`). CartPole, B = 1024 trees searched to n_MCTS = 32 first (thesis
//! preset, uniform evaluator), so select and backup walk real tree shapes:
//!
//! - `select`: the tree policy from every root down to a leaf (`TreePolicy::select`), B trees;
//! - `expand`: the batched environment step and observation of B leaf states (the part of expand
//!   that does not depend on the tree; node creation is cheap beside it);
//! - `evaluate`: the MLP (h = 256) on B leaves, the fused forward against candle's op-by-op forward
//!   (its reference), and the uniform evaluator;
//! - `backup`: one backup per tree along the selected paths.
//!
//! Throughput is in trees (leaves) per second.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use grove::eval::{Activation, Leaves, Mlp, MlpShape, UniformEvaluator};
use grove::search::{SearchConfig, Simulations, TreePolicy, backup, gumbel::RootPlan};
use grove::{BatchEnv, Evaluator, Planner, env};
use std::sync::Arc;

const B: usize = 1024;

fn phases(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 32 },
        ..SearchConfig::preset("thesis").unwrap()
    };
    let mut planner = Planner::with_keys(
        env.clone(),
        Box::new(UniformEvaluator),
        cfg.clone(),
        (0..B as u64).collect(),
        1,
    )
    .unwrap();
    let (s, o, a) = (env.state_size(), env.obs_size(), env.num_actions());
    let mut roots = vec![0.0; B * s];
    env.reset(0, &mut roots).unwrap();
    planner.plan(&roots).unwrap();
    let mut forest = planner.forest().unwrap().into_owned();
    let mut stats = planner.stats().clone();

    let mut group = c.benchmark_group("phase/cartpole/B=1024");
    group.throughput(Throughput::Elements(B as u64));

    let mut leaves = Vec::with_capacity(B);
    group.bench_function("select", |bench| {
        bench.iter(|| {
            leaves.clear();
            let mut trees = forest.trees_mut();
            for t in 0..B {
                let stat = &stats.trees[t];
                leaves.push(TreePolicy::new(&cfg, stat).select(&trees.tree(t), 1, RootPlan::NONE));
            }
        })
    });

    let mut states = vec![0.0; B * s];
    for (t, leaf) in leaves.iter().enumerate() {
        let n = forest.shape().capacity;
        let node = t * n + leaf.node as usize;
        states[t * s..(t + 1) * s].copy_from_slice(&forest.state()[node * s..(node + 1) * s]);
    }
    let actions: Vec<u32> = leaves.iter().map(|l| l.action).collect();
    let (mut next, mut reward, mut done, mut obs) = (
        vec![0.0; B * s],
        vec![0.0; B],
        vec![false; B],
        vec![0.0; B * o],
    );
    group.bench_function("expand (env step + observe)", |bench| {
        bench.iter(|| {
            env.step_unchecked(&states, &actions, &mut next, &mut reward, &mut done);
            env.observe_unchecked(&next, &mut obs);
        })
    });

    let keys = vec![0u64; B];
    let (mut priors, mut values) = (vec![0.0; B * a], vec![0.0; B]);
    let leaves_in = Leaves {
        states: &next,
        obs: &obs,
        keys: &keys,
    };
    let mut mlp = Mlp::new(
        MlpShape {
            obs: o,
            hidden: 256,
            actions: a,
            activation: Activation::Elu,
        },
        0,
    )
    .unwrap();
    group.bench_function("evaluate mlp h=256 (fused)", |bench| {
        bench.iter(|| {
            pool.install(|| mlp.evaluate(leaves_in, &mut priors, &mut values))
                .unwrap()
        })
    });
    group.bench_function("evaluate mlp h=256 (candle reference)", |bench| {
        bench.iter(|| {
            pool.install(|| mlp.predict(&obs, &mut priors, &mut values))
                .unwrap()
        })
    });
    group.bench_function("evaluate uniform", |bench| {
        bench.iter(|| {
            UniformEvaluator
                .evaluate(leaves_in, &mut priors, &mut values)
                .unwrap()
        })
    });

    group.bench_function("backup", |bench| {
        bench.iter(|| {
            let mut trees = forest.trees_mut();
            for (t, leaf) in leaves.iter().enumerate() {
                backup::backup(
                    &mut trees.tree(t),
                    &mut stats.trees[t],
                    leaf,
                    None,
                    0.5,
                    cfg.gamma,
                    Some(cfg.gamma),
                    false,
                    None,
                );
            }
        })
    });
    group.finish();
}

criterion_group!(benches, phases);
criterion_main!(benches);

//! The two halves of a training cell, on one thread (`cargo bench --bench train`):
//! - `train_step`: one training step (forward, loss 2-14, backward, Adam) of the two-headed MLP at
//!   Table A-1's minibatch of 16, fused against candle, at h = 128 and 256 (CartPole: O = 4,
//!   A = 2); throughput in steps per second. A cell trains about 312 such steps after every
//!   episode (one epoch over a replay of 5,000);
//! - `decision`: one decision of the thesis's setting (one tree, n_MCTS = 16, the MLP at h = 256,
//!   tree reuse, preset `chapter4`) on CartPole; throughput in decisions per second.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use grove::eval::mlp::{Adam, Mlp, MlpShape};
use grove::eval::{Activation, FusedTrainer};

const M: usize = 16;

fn batch(shape: MlpShape, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let u = |s: u64, k: usize| grove::rng::uniform_in(seed, s, k as u64, -1.0, 1.0);
    let obs = (0..M * shape.obs).map(|k| u(1, k)).collect();
    let pi = (0..M * shape.actions)
        .map(|k| 0.5 + 0.25 * u(2, k))
        .collect::<Vec<f32>>();
    let v = (0..M).map(|k| 10.0 * u(3, k)).collect();
    (obs, pi, v)
}

fn train_step(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut group = c.benchmark_group("train_step/cartpole/M=16");
    group.throughput(Throughput::Elements(1));
    for hidden in [128, 256] {
        let shape = MlpShape {
            obs: 4,
            hidden,
            actions: 2,
            activation: Activation::Elu,
        };
        let (obs, pi, v) = batch(shape, hidden as u64);
        let net = Mlp::new(shape, 1).unwrap();
        let mut adam = Adam::new(net.vars(), 1e-4, 1e-4).unwrap();
        let mut fused = FusedTrainer::new(&net, 1).unwrap();
        group.bench_function(format!("fused/h={hidden}"), |b| {
            b.iter(|| fused.step(&mut adam, &obs, &pi, &v).unwrap())
        });
        let net = Mlp::new(shape, 1).unwrap();
        let mut adam = Adam::new(net.vars(), 1e-4, 1e-4).unwrap();
        group.bench_function(format!("candle/h={hidden}"), |b| {
            b.iter(|| {
                pool.install(|| {
                    let (loss, _) = net.loss(&obs, &pi, &v).unwrap();
                    adam.step(&net, &loss).unwrap();
                })
            })
        });
    }
    group.finish();
}

fn decision(c: &mut Criterion) {
    use grove::{BatchEnv, Planner, env, search::SearchConfig, search::Simulations};
    let env: std::sync::Arc<dyn BatchEnv> = std::sync::Arc::from(env::make("cartpole").unwrap());
    let net = Mlp::new(
        MlpShape {
            obs: env.obs_size(),
            hidden: 256,
            actions: env.num_actions(),
            activation: Activation::Elu,
        },
        3,
    )
    .unwrap();
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 16 },
        ..SearchConfig::preset("chapter4").unwrap()
    };
    let mut planner = Planner::with_keys(env.clone(), Box::new(net), cfg, vec![1], 1).unwrap();
    let mut root = vec![0.0; env.state_size()];
    let mut group = c.benchmark_group("decision/cartpole/B=1");
    group.throughput(Throughput::Elements(1));
    let mut episode = 0u64;
    let mut done = true;
    group.bench_function("n=16/mlp h=256", |b| {
        b.iter(|| {
            if done {
                episode += 1;
                env.reset(episode, &mut root).unwrap();
                planner.set_roots(&root).unwrap();
            }
            planner.search().unwrap();
            let a = planner.results().action.clone();
            done = planner.advance(&a).unwrap().terminated[0];
        })
    });
    group.finish();
}

criterion_group!(benches, train_step, decision);
criterion_main!(benches);

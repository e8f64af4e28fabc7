//! Steps per second of each batched environment, at B = 1, 256 and 4096, on one core.
//!
//! Buffers are allocated once; the states are valid random states (from `reset`, then a few random
//! steps so that they are not all near the start) and the actions are random valid actions. Each
//! iteration is one `step_unchecked` call over the whole batch (what the search calls), and the
//! throughput is reported per state stepped.
//!
//! `cargo bench --bench envs -- --warm-up-time 1 --measurement-time 3`

use criterion::{BenchmarkId, Criterion, Throughput, black_box, criterion_group, criterion_main};
use grove::env::{BatchEnv, make};
use grove::rng;

const BATCHES: [usize; 3] = [1, 256, 4096];
const ENVS: [&str; 4] = ["cartpole", "mountaincar", "acrobot", "racecar"];

/// Valid, spread-out states: reset, then up to 8 random steps (restarting terminated states).
fn states_for(env: &dyn BatchEnv, b: usize) -> (Vec<f32>, Vec<u32>) {
    let s = env.state_size();
    let a = env.num_actions() as u32;
    let mut states = vec![0.0; b * s];
    env.reset(1, &mut states).unwrap();
    let mut fresh = vec![0.0; b * s];
    env.reset(2, &mut fresh).unwrap();
    let mut next = vec![0.0; b * s];
    let mut rewards = vec![0.0; b];
    let mut done = vec![false; b];
    for round in 0..8u64 {
        let actions: Vec<u32> = (0..b as u64).map(|i| rng::below(3, i, round, a)).collect();
        env.step(&states, &actions, &mut next, &mut rewards, &mut done)
            .unwrap();
        for i in 0..b {
            let src = if done[i] { &fresh } else { &next };
            states[i * s..(i + 1) * s].copy_from_slice(&src[i * s..(i + 1) * s]);
        }
    }
    let actions = (0..b as u64).map(|i| rng::below(4, i, 0, a)).collect();
    (states, actions)
}

fn bench_envs(c: &mut Criterion) {
    for name in ENVS {
        let env = make(name).unwrap();
        let mut group = c.benchmark_group(format!("step/{name}"));
        for b in BATCHES {
            group.throughput(Throughput::Elements(b as u64));
            group.bench_function(BenchmarkId::from_parameter(b), |bench| {
                // Set up here, not outside: criterion only calls this for benchmarks that match the
                // command line's filter. The setup is not timed.
                let (states, actions) = states_for(env.as_ref(), b);
                let mut next = vec![0.0; states.len()];
                let mut rewards = vec![0.0; b];
                let mut done = vec![false; b];
                bench.iter(|| {
                    env.step_unchecked(
                        black_box(&states),
                        black_box(&actions),
                        &mut next,
                        &mut rewards,
                        &mut done,
                    );
                    black_box((&next, &rewards, &done));
                })
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench_envs);
criterion_main!(benches);

//! Simulations per second of the CPU search (summed over trees), CartPole, uniform evaluator:
//! search and environment cost alone. `cargo bench --bench search`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use grove::eval::UniformEvaluator;
use grove::search::{SearchConfig, Simulations};
use grove::{BatchEnv, Planner, env};
use std::sync::Arc;

fn search(c: &mut Criterion) {
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let mut group = c.benchmark_group("search/cpu/cartpole/uniform");
    for &b in &[1usize, 64, 1024] {
        for &n in &[16u32, 32, 64] {
            let cfg = SearchConfig {
                simulations: Simulations::Fixed { n },
                ..SearchConfig::preset("thesis").unwrap()
            };
            let mut planner =
                Planner::new(env.clone(), Box::new(UniformEvaluator), cfg, b).unwrap();
            let mut roots = vec![0.0; b * env.state_size()];
            env.reset(0, &mut roots).unwrap();
            group.throughput(Throughput::Elements(b as u64 * n as u64));
            group.bench_function(
                BenchmarkId::new(format!("B={b}"), format!("n={n}")),
                |bench| {
                    bench.iter(|| {
                        planner.plan(&roots).unwrap();
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, search);
criterion_main!(benches);

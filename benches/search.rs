//! Simulations per second of the CPU search (summed over trees), CartPole, uniform evaluator:
//! search and environment cost alone. `cargo bench --bench search`.
//!
//! Then the GPU backend on the adapter wgpu picks (Mesa llvmpipe where there is no GPU) against the
//! CPU backend in the same run: simulations per second at B = 256, 1024, 4096 and n_MCTS = 32 with the
//! uniform evaluator and the MLP (4-64-64, ELU), and their ratio. `cargo bench --bench search -- gpu`
//! runs only this part; `GROVE_BENCH_GPU_B=256,1024,4096,65536` sets the tree counts.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group};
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

/// Mean simulations per second of `run` (one search of `sims` simulations), timed over at least
/// `min_secs` after one warm-up search.
fn sims_per_sec(sims: u64, min_secs: f64, mut run: impl FnMut()) -> f64 {
    run();
    let start = std::time::Instant::now();
    let mut k = 0u64;
    while k == 0 || start.elapsed().as_secs_f64() < min_secs {
        run();
        k += 1;
    }
    (sims * k) as f64 / start.elapsed().as_secs_f64()
}

fn gpu_vs_cpu() {
    use grove::Backend;
    use grove::backend::gpu::{AdapterChoice, GpuContext, INSTALL_HINT};
    use grove::eval::{EvaluatorKind, EvaluatorSpec};
    let ctx = match GpuContext::new(AdapterChoice::Auto) {
        Ok(c) => Arc::new(c),
        Err(e) => {
            println!("search/gpu: skipped, no adapter ({e}); {INSTALL_HINT}");
            return;
        }
    };
    println!("search/gpu: adapter {}", ctx.adapter);
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let sizes: Vec<usize> = std::env::var("GROVE_BENCH_GPU_B")
        .ok()
        .map(|v| v.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![256, 1024, 4096]);
    let n = 32u32;
    let spec = |kind| EvaluatorSpec {
        hidden: Some(64),
        ..EvaluatorSpec::new(kind)
    };
    let mlp = spec(EvaluatorKind::Mlp).mlp(env.as_ref()).unwrap();
    for evaluator in ["uniform", "mlp"] {
        for &b in &sizes {
            let cfg = SearchConfig {
                simulations: Simulations::Fixed { n },
                ..SearchConfig::preset("thesis").unwrap()
            };
            let mut roots = vec![0.0; b * env.state_size()];
            env.reset(0, &mut roots).unwrap();
            let keys: Vec<u64> = (0..b as u64).collect();
            let make = || -> Box<dyn grove::Evaluator> {
                match evaluator.parse::<EvaluatorKind>().unwrap() {
                    EvaluatorKind::Mlp => Box::new(mlp.clone()),
                    kind => spec(kind).build(&env, cfg.gamma, cfg.seed).unwrap(),
                }
            };
            let [mut cpu, mut gpu] = [Backend::Cpu, Backend::Device(ctx.clone())].map(|backend| {
                Planner::on(backend, env.clone(), make(), cfg.clone(), keys.clone(), 0).unwrap()
            });
            let sims = (b as u64) * n as u64;
            let c = sims_per_sec(sims, 1.0, || {
                cpu.plan(&roots).unwrap();
            });
            let g = sims_per_sec(sims, 1.0, || {
                gpu.plan(&roots).unwrap();
            });
            println!(
                "search/gpu/cartpole/{evaluator}/B={b}/n={n}: CPU ({} threads) {:.3e} sims/s, GPU {:.3e} sims/s, GPU/CPU {:.3}",
                cpu_threads(),
                c,
                g,
                g / c
            );
        }
    }
}

fn cpu_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

criterion_group!(benches, search);

fn main() {
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let only_gpu = filter.iter().any(|f| f == "gpu");
    if !only_gpu {
        benches();
        Criterion::default().configure_from_args().final_summary();
    }
    if filter.is_empty() || only_gpu {
        gpu_vs_cpu();
    }
}

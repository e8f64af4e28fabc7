//! Plans 1024 CartPole roots at once with the rollout evaluator and prints a summary and the
//! throughput: `cargo run --release --example plan_batch`.

use grove::eval::RolloutEvaluator;
use grove::search::{SearchConfig, Simulations};
use grove::{BatchEnv, Planner, env};
use std::sync::Arc;
use std::time::Instant;

fn main() -> grove::Result<()> {
    let trees = 1024;
    let sims = 64;
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole")?);
    let config = SearchConfig {
        simulations: Simulations::Fixed { n: sims },
        ..SearchConfig::preset("uct")?
    };
    let evaluator = RolloutEvaluator::new(env.clone(), 50, config.gamma, 7);
    let mut planner = Planner::new(env.clone(), Box::new(evaluator), config, trees)?;
    let mut roots = vec![0.0; trees * env.state_size()];
    env.reset(42, &mut roots)?;

    let start = Instant::now();
    let results = planner.plan(&roots)?;
    let seconds = start.elapsed().as_secs_f64();

    let pushes_right = results.action.iter().filter(|&&a| a == 1).count();
    let mean_value = results.root_value.iter().sum::<f32>() / trees as f32;
    let mean_entropy = results.entropy.iter().sum::<f32>() / trees as f32;
    // The pole leans right (theta > 0) on about half the roots; pushing right is the correct answer.
    let agree = (0..trees)
        .filter(|&t| (roots[t * 4 + 2] + 0.5 * roots[t * 4 + 3] > 0.0) == (results.action[t] == 1))
        .count();
    println!(
        "planned {trees} CartPole roots with {sims} simulations each (UCT, rollout evaluator, depth 50)"
    );
    println!(
        "  push right: {pushes_right} / {trees}; agrees with the lean of the pole: {agree} / {trees}"
    );
    println!(
        "  mean root value: {mean_value:.2} (return of the next <= 50 steps); mean H(pi_hat): {mean_entropy:.3} nats"
    );
    println!(
        "  {:.3} s, {:.0} simulations/s ({} threads)",
        seconds,
        (trees * sims as usize) as f64 / seconds,
        rayon::current_num_threads()
    );
    println!(
        "  tree 0: visits {:?}, Q {:?}",
        results.tree(0).visits,
        results.tree(0).q
    );
    Ok(())
}
